//! Scoring planners over many scenes, as navsim's one-stage evaluation does (`run_pdm_score`): one metric cache
//! per scene, every planner's 8-pose plan scored with EPDMS (v2) — and PDMS (v1) where the scene has 5 s of
//! agent futures — with extended comfort (EC) pairing each scene with the scene of its log's previous frame,
//! then the mean of every column and navsim's per-token CSV.
//!
//! A planner is handed each scene's observation (history and current frame, [`Observation`]) and map in a
//! [`PlanInput`], never the future, the metric cache or the expert's plan; only a planner that reads the logged
//! future by definition (the expert) says so with [`ScenePlanner::requires_scene`] and gets the whole scene.
//!
//! This is the evaluation loop behind `drivestack score --dataset`, `benchmark`, `tokenizer eval` and the
//! demo; the training crate's evaluation uses it too, with the policy as a [`ScenePlanner`].

pub use crate::baselines::BaselinePlanner;
use crate::cache::MetricCache;
use crate::error::PdmError;
use crate::score::{simulate_for_cache, PreparedCache, V2Options, V2Result};
use crate::state::State;
use crate::two_stage::StageScores;
use drivestack_scene::dataset::Dataset;
use drivestack_scene::{Map, Observation, Scene};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// What a planner is handed for one scene: the observation (history and current frame, never the future), the
/// map it is on and, for a planner whose [`ScenePlanner::requires_scene`] is true, the whole scene.
#[derive(Debug, Clone, Copy)]
pub struct PlanInput<'a> {
    /// What the planner sees of the scene.
    pub observation: &'a Observation,
    /// The map the scene is on.
    pub map: &'a Map,
    /// The whole scene, future included: `Some` only for a planner that [requires it](ScenePlanner::requires_scene).
    pub scene: Option<&'a Scene>,
}

impl<'a> PlanInput<'a> {
    /// The input of `planner` for `scene`, whose observation is `observation`: the scene is handed over only
    /// when the planner requires it. The one place that decides what a planner under evaluation receives.
    pub fn for_planner(
        planner: &dyn ScenePlanner,
        scene: &'a Scene,
        observation: &'a Observation,
        map: &'a Map,
    ) -> PlanInput<'a> {
        PlanInput { observation, map, scene: planner.requires_scene().then_some(scene) }
    }

    /// The whole scene, or an error saying that only a planner that requires the scene gets it.
    pub fn full_scene(&self) -> Result<&'a Scene, PdmError> {
        self.scene.ok_or(PdmError::SceneNotGiven)
    }
}

/// Something that plans an 8-pose ego-local trajectory (`[x, y, heading]` at 0.5 … 4.0 s) for a scene, from
/// what it is handed in a [`PlanInput`]: an observation of the scene's history and current frame and the map,
/// never the scene's future, its metric cache or the expert's plan (the scorer alone reads those).
pub trait ScenePlanner: Sync {
    /// The name shown in tables and file names.
    fn name(&self) -> String;
    /// Whether the planner must be handed the whole scene, its logged future included (navsim's
    /// `AbstractAgent.requires_scene`). False for every planner under evaluation; true only for a planner that
    /// reads the logged future by definition, such as the expert (navsim's `HumanAgent`), which is a
    /// reference, not a result.
    fn requires_scene(&self) -> bool {
        false
    }
    /// The plan for the scene of `input`. A planner whose failure is not a [`PdmError`] of its own passes it
    /// through as a [`PdmError::Planner`] ([`PdmError::planner`]); any other error is attributed to the planner
    /// by the evaluation ([`PdmError::for_planner`]).
    fn plan(&self, input: &PlanInput<'_>) -> Result<Vec<[f64; 3]>, PdmError>;
}

/// The plan of `planner` for `scene` on `map`: builds the scene's observation and hands the planner what it may
/// see ([`PlanInput::for_planner`]).
pub fn plan_scene(planner: &dyn ScenePlanner, scene: &Scene, map: &Map) -> Result<Vec<[f64; 3]>, PdmError> {
    let observation = scene.observation();
    planner.plan(&PlanInput::for_planner(planner, scene, &observation, map))
}

/// One scene's result for one planner.
#[derive(Debug, Clone)]
pub struct SceneScore {
    /// The scene token.
    pub token: String,
    /// The plan that was scored (empty when planning failed).
    pub trajectory: Vec<[f64; 3]>,
    /// EPDMS and its sub-scores; `None` when the scene could not be scored (see `error`).
    pub v2: Option<V2Result>,
    /// PDMS (v1) and its sub-scores, when the scene has 5 s of agent futures (10 future frames).
    pub v1: Option<V1Scores>,
    /// Why the scene was not scored.
    pub error: Option<String>,
}

impl SceneScore {
    /// PDMS (v1), when the scene has 5 s of agent futures.
    pub fn pdms_v1(&self) -> Option<f64> {
        self.v1.map(|v| v.pdms)
    }
}

/// One scene's PDMS (v1) and its sub-scores (navsim v1.1's `PDMResults`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct V1Scores {
    pub nc: f64,
    pub dac: f64,
    pub ep: f64,
    pub ttc: f64,
    /// Comfort of the 41 simulated states.
    pub c: f64,
    /// Driving direction compliance (weight 0 in v1).
    pub ddc: f64,
    pub pdms: f64,
}

impl From<&crate::V1Result> for V1Scores {
    fn from(r: &crate::V1Result) -> Self {
        V1Scores { nc: r.nc, dac: r.dac, ep: r.ep, ttc: r.ttc, c: r.c, ddc: r.ddc, pdms: r.pdms }
    }
}

impl V1Scores {
    /// The values in the order of [`V1Scores::NAMES`].
    pub fn columns(&self) -> [f64; 7] {
        [self.nc, self.dac, self.ep, self.ttc, self.c, self.ddc, self.pdms]
    }

    /// navsim v1.1's per-token CSV columns after `token, valid`.
    pub const NAMES: [&'static str; 7] = [
        "no_at_fault_collisions",
        "drivable_area_compliance",
        "ego_progress",
        "time_to_collision_within_bound",
        "comfort",
        "driving_direction_compliance",
        "score",
    ];
}

/// Every scene's result for one planner.
#[derive(Debug, Clone)]
pub struct PlannerScores {
    /// [`ScenePlanner::name`].
    pub planner: String,
    /// One row per scene, in the order of the scenes given.
    pub rows: Vec<SceneScore>,
}

/// Scenes of one split with the maps they are on, loaded once for scoring.
#[derive(Debug, Clone)]
pub struct SceneSet {
    /// The scenes, in the dataset's token order.
    pub scenes: Vec<Scene>,
    /// Every map a scene names, by name.
    pub maps: BTreeMap<String, Map>,
}

impl SceneSet {
    /// Loads every scene of `split` (all scenes when `None`) and the maps they use.
    pub fn load(ds: &Dataset, split: Option<&str>) -> Result<SceneSet, PdmError> {
        let tokens: Vec<String> = ds.scene_tokens(split)?.into_iter().map(String::from).collect();
        let mut maps: BTreeMap<String, Map> = BTreeMap::new();
        let mut scenes = Vec::with_capacity(tokens.len());
        for t in &tokens {
            let s = ds.scene(t)?;
            if !maps.contains_key(&s.map_name) {
                let layers = ds
                    .load_map(&s.map_name)
                    .map_err(|e| PdmError::Map { map: s.map_name.clone(), error: Box::new(e) })?;
                maps.insert(s.map_name.clone(), Map::new(layers));
            }
            scenes.push(s);
        }
        Ok(SceneSet { scenes, maps })
    }
}

/// Scores every planner on every scene. `progress` is called once per scene for the caches and once per scene
/// and planner for the scores (`scenes × (1 + planners)` calls in all). A scene whose cache cannot be built, or
/// that a planner cannot plan, is a row with an `error`; the others are still scored.
pub fn evaluate(
    set: &SceneSet,
    planners: &[&dyn ScenePlanner],
    opts: V2Options,
    progress: &(dyn Fn() + Sync),
) -> Vec<PlannerScores> {
    evaluate_with_caches(set, &metric_caches(set, progress), planners, opts, progress)
}

/// Every scene's metric cache, in scene order (`progress` once per scene): what [`evaluate_with_caches`] scores
/// against, built once for a caller that also scores against the caches itself.
pub fn metric_caches(set: &SceneSet, progress: &(dyn Fn() + Sync)) -> Vec<Result<MetricCache, PdmError>> {
    set.scenes
        .par_iter()
        .map(|s| {
            let r = match set.maps.get(&s.map_name) {
                None => Err(PdmError::UnknownMap { map: s.map_name.clone() }),
                Some(m) => MetricCache::from_scene(s, m).map_err(|e| PdmError::MetricCache { error: Box::new(e) }),
            };
            progress();
            r
        })
        .collect()
}

/// [`evaluate`] against caches from [`metric_caches`] of the same set (`progress` once per scene and planner).
///
/// # Panics
/// When `caches` does not hold one entry per scene of `set`.
pub fn evaluate_with_caches(
    set: &SceneSet,
    caches: &[Result<MetricCache, PdmError>],
    planners: &[&dyn ScenePlanner],
    opts: V2Options,
    progress: &(dyn Fn() + Sync),
) -> Vec<PlannerScores> {
    let scenes = &set.scenes;
    assert_eq!(caches.len(), scenes.len(), "evaluate_with_caches: one cache per scene");
    // What the planners see of each scene, built once for all of them.
    let observations: Vec<Observation> = scenes.par_iter().map(Scene::observation).collect();
    // EC pairs each scene with the scene of the previous frame of its log, when the set has it.
    let index: BTreeMap<&str, usize> = scenes.iter().enumerate().map(|(i, s)| (s.token.as_str(), i)).collect();
    let prev_of: Vec<Option<usize>> = scenes
        .iter()
        .map(|s| {
            let ci = s.current_index();
            ci.checked_sub(1).and_then(|p| index.get(s.frames[p].token.as_str()).copied())
        })
        .collect();
    // Every planner's plans, simulated: EC of scene i reads the simulated plan of scene `prev_of[i]`.
    let states: Vec<Vec<PlanStates<'_>>> = planners
        .iter()
        .map(|planner| {
            scenes
                .par_iter()
                .zip(caches)
                .zip(&observations)
                .map(|((s, c), obs)| {
                    let c = c.as_ref().map_err(|e| (SceneError::Cache(e), None))?;
                    // A scene whose cache was built has its map.
                    let map = set
                        .maps
                        .get(&s.map_name)
                        .ok_or_else(|| (SceneError::Own(PdmError::UnknownMap { map: s.map_name.clone() }), None))?;
                    let input = PlanInput::for_planner(*planner, s, obs, map);
                    let plan =
                        planner.plan(&input).map_err(|e| (SceneError::Own(e.for_planner(planner.name())), None))?;
                    match simulate_for_cache(c, &plan) {
                        Ok(st) => Ok((plan, st)),
                        Err(e) => Err((SceneError::Own(e), Some(plan))),
                    }
                })
                .collect()
        })
        .collect();
    // One preparation per scene, shared by every planner.
    let by_scene: Vec<Vec<SceneScore>> = (0..scenes.len())
        .into_par_iter()
        .map(|i| {
            let prepared = caches[i]
                .as_ref()
                .map_err(SceneError::Cache)
                .and_then(|c| PreparedCache::new(c).map(|p| (c, p)).map_err(SceneError::Own));
            states
                .iter()
                .map(|per_scene| {
                    let row = score_row(&scenes[i].token, &prepared, per_scene, caches, i, prev_of[i], opts);
                    progress();
                    row
                })
                .collect()
        })
        .collect();
    let mut out: Vec<PlannerScores> =
        planners.iter().map(|p| PlannerScores { planner: p.name(), rows: Vec::with_capacity(scenes.len()) }).collect();
    for rows in by_scene {
        for (scores, row) in out.iter_mut().zip(rows) {
            scores.rows.push(row);
        }
    }
    out
}

/// A planner's plan for one scene and its 41 simulated states, or the error (with the plan when it was made).
type PlanStates<'c> = Result<(Vec<[f64; 3]>, Vec<State>), (SceneError<'c>, Option<Vec<[f64; 3]>>)>;

/// Why a scene is not scored: the error of its metric cache (one for every planner) or one of its own.
#[derive(Debug)]
enum SceneError<'c> {
    /// The scene's metric cache could not be built.
    Cache(&'c PdmError),
    /// Planning, simulating or preparing the scene failed.
    Own(PdmError),
}

impl std::fmt::Display for SceneError<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SceneError::Cache(e) => e.fmt(f),
            SceneError::Own(e) => e.fmt(f),
        }
    }
}

/// Scene `i`'s row for one planner: EPDMS (and PDMS v1 where the horizon allows), with the previous frame's
/// simulated plan for EC when that frame was planned too. A previous frame that failed only drops EC.
fn score_row(
    token: &str,
    prepared: &Result<(&MetricCache, PreparedCache), SceneError<'_>>,
    states: &[PlanStates<'_>],
    caches: &[Result<MetricCache, PdmError>],
    i: usize,
    prev: Option<usize>,
    opts: V2Options,
) -> SceneScore {
    let failed = |e: String, trajectory: Vec<[f64; 3]>| SceneScore {
        token: token.to_string(),
        trajectory,
        v2: None,
        v1: None,
        error: Some(e),
    };
    let (plan, st) = match &states[i] {
        Ok((plan, st)) => (plan, st),
        Err((e, plan)) => return failed(e.to_string(), plan.clone().unwrap_or_default()),
    };
    let (cache, prepared) = match prepared {
        Ok((c, p)) => (c, p),
        Err(e) => return failed(e.to_string(), plan.clone()),
    };
    let prev = prev.and_then(|j| {
        let gap = cache.t0_us - caches[j].as_ref().ok()?.t0_us;
        Some((states[j].as_ref().ok()?.1.as_slice(), gap))
    });
    let v1 = match cache.has_v1_horizon().then(|| prepared.score_v1_states(st.clone())).transpose() {
        Ok(v1) => v1.as_ref().map(V1Scores::from),
        Err(e) => return failed(e.to_string(), plan.clone()),
    };
    let v2 = prepared.score_v2_states_with_prev(st.clone(), prev, opts);
    SceneScore { token: token.to_string(), trajectory: plan.clone(), v2: Some(v2), v1, error: None }
}

/// The mean of every column over the scored scenes (navsim's summary row).
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Scenes given.
    pub scenes: usize,
    /// Scenes with an EPDMS.
    pub scored: usize,
    /// Mean NC, DAC, DDC, TLC, EP, TTC, LK, HC, EC, EPDMS, in [`StageScores::NAMES`] order. EC is the mean
    /// over the `scored_ec` scenes that have a previous frame; a column with no scene is NaN.
    pub means: StageScores,
    /// Scenes with an EC value.
    pub scored_ec: usize,
    /// Mean PDMS (v1) over the `scored_v1` scenes with 5 s of agent futures.
    pub pdms_v1: Option<f64>,
    /// Scenes with a PDMS (v1).
    pub scored_v1: usize,
}

impl PlannerScores {
    /// The summary row.
    pub fn summary(&self) -> Summary {
        let mut sums = [0.0f64; 10];
        let (mut n, mut n_ec) = (0usize, 0usize);
        for v in self.rows.iter().filter_map(|r| r.v2.as_ref()) {
            let s = &v.scores;
            for (acc, x) in sums.iter_mut().zip([s.nc, s.dac, s.ddc, s.tlc, s.ep, s.ttc, s.lk, s.hc]) {
                *acc += x;
            }
            if let Some(ec) = v.ec {
                sums[8] += ec;
                n_ec += 1;
            }
            sums[9] += v.epdms;
            n += 1;
        }
        let mean = |sum: f64, k: usize| if k == 0 { f64::NAN } else { sum / k as f64 };
        let means = StageScores::from_columns(std::array::from_fn(|i| mean(sums[i], if i == 8 { n_ec } else { n })));
        let v1: Vec<f64> = self.rows.iter().filter_map(SceneScore::pdms_v1).collect();
        let pdms_v1 = (!v1.is_empty()).then(|| v1.iter().sum::<f64>() / v1.len() as f64);
        Summary { scenes: self.rows.len(), scored: n, means, scored_ec: n_ec, pdms_v1, scored_v1: v1.len() }
    }

    /// navsim's per-token CSV of a one-stage EPDMS run (`token, valid`, then [`StageScores::NAMES`]); an
    /// unscored scene is `False` with empty cells, an absent EC an empty cell.
    pub fn to_csv(&self) -> String {
        self.per_token_csv(&StageScores::NAMES, |r| {
            r.v2.as_ref().map(|v| {
                let s = &v.scores;
                let cells = [s.nc, s.dac, s.ddc, s.tlc, s.ep, s.ttc, s.lk, s.hc].map(|x| x.to_string()).join(",");
                let ec = v.ec.map(|e| e.to_string()).unwrap_or_default();
                format!("{cells},{ec},{}", v.epdms)
            })
        })
    }

    /// navsim v1.1's per-token CSV of a PDMS run (`token, valid`, then [`V1Scores::NAMES`]); a scene without a
    /// PDMS (unscored, or without 5 s of agent futures) is `False` with empty cells.
    pub fn to_csv_v1(&self) -> String {
        self.per_token_csv(&V1Scores::NAMES, |r| r.v1.map(|v| v.columns().map(|x| x.to_string()).join(",")))
    }

    /// A per-token CSV: `token, valid` and `names`; `cells` gives a scored row's cells, `None` writes `False`
    /// with empty cells.
    fn per_token_csv(&self, names: &[&str], cells: impl Fn(&SceneScore) -> Option<String>) -> String {
        let mut csv = ["token", "valid"].iter().chain(names).copied().collect::<Vec<_>>().join(",");
        csv.push('\n');
        for r in &self.rows {
            match cells(r) {
                Some(c) => csv += &format!("{},True,{c}\n", r.token),
                None => csv += &format!("{},False{}\n", r.token, ",".repeat(names.len())),
            }
        }
        csv
    }
}

/// The summary columns, in the order of the paper's Table I.
pub const SUMMARY_COLUMNS: [&str; 10] = ["NC", "DAC", "DDC", "TLC", "EP", "TTC", "LK", "HC", "EC", "EPDMS"];

/// The paper's Table I layout: one line per planner with every sub-score and EPDMS in percent, then PDMS (v1)
/// where the scenes have 5 s of agent futures, and notes on what each mean is over.
pub fn summary_table(rows: &[(&str, &Summary)]) -> String {
    let mut t = format!(
        "{:<18}{}{:>8}\n",
        "Method",
        SUMMARY_COLUMNS.iter().map(|k| format!("{k:>7}")).collect::<String>(),
        "PDMS"
    );
    for (name, s) in rows {
        let cells: String = s.means.columns().iter().map(|x| format!("{:>7.1}", 100.0 * x)).collect();
        let pdms = s.pdms_v1.map_or_else(|| "-".to_string(), |p| format!("{:.1}", 100.0 * p));
        t += &format!("{name:<18}{cells}{pdms:>8}\n");
    }
    if let Some((_, s)) = rows.first() {
        match s.pdms_v1 {
            None => t += "(PDMS v1 needs 5 s of agent futures: scenes with 10 future frames; these have fewer.)\n",
            Some(_) => t += &format!("(PDMS v1 over the {} scenes with 5 s of agent futures.)\n", s.scored_v1),
        }
        t += &format!("(EC over the {} scenes with a previous frame.)\n", s.scored_ec);
    }
    for (name, s) in rows.iter().filter(|(_, s)| s.scored < s.scenes) {
        t += &format!(
            "({name}: {} of {} scenes scored; the others failed to plan or score: valid = False in its CSV.)\n",
            s.scored, s.scenes
        );
    }
    t
}

#[cfg(test)]
mod tests {
    use super::{summary_table, Summary};
    use crate::two_stage::StageScores;

    fn summary(scenes: usize, scored: usize) -> Summary {
        let m = StageScores {
            nc: 1.0,
            dac: 1.0,
            ddc: 1.0,
            tlc: 1.0,
            ep: 0.5,
            ttc: 1.0,
            lk: 1.0,
            hc: 1.0,
            ec: 1.0,
            score: 0.9,
        };
        Summary { scenes, scored, means: m, scored_ec: 0, pdms_v1: None, scored_v1: 0 }
    }

    #[test]
    fn the_table_says_when_a_planner_left_scenes_unscored() {
        let (all, some) = (summary(4, 4), summary(4, 3));
        let t = summary_table(&[("a", &all), ("b", &some)]);
        assert!(t.contains("(b: 3 of 4 scenes scored;"), "{t}");
        assert!(!t.contains("(a:"), "{t}");
        assert!(t.lines().nth(1).is_some_and(|l| l.starts_with("a ") && l.contains("90.0")), "{t}");
    }
}
