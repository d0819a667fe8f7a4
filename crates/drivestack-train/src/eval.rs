//! Evaluation of a run's checkpoint: the actor plans every scene of a split greedily from its observation (the
//! current frame's sensors, the command and the ego state; never the scene's future or its metric cache) — or,
//! for a critic run, the critic planner chooses among K candidates ([`crate::planner`]) — the plans are scored by
//! the NAVSIM scorer next to the benchmark's baselines (expert, constant velocity, PDM-Closed, `ego-knn` fitted
//! on the train split), and the table, a per-scene CSV and a JSON summary are written.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use drivestack_model::actor::checkpoint::load_tokenizer;
use drivestack_model::actor::{ActionDecoding, Actor};
use drivestack_model::cpu_device;
use drivestack_pdm::baselines::Baseline;
use drivestack_pdm::evaluate::{
    evaluate_with_caches, metric_caches, summary_table, PlanInput, PlannerScores, ScenePlanner, SceneSet, Summary,
};
use drivestack_pdm::score::V2Options;
use drivestack_pdm::{MetricCache, PdmError, PreparedCache};
use drivestack_raster::CameraRenderer;
use drivestack_scene::dataset::atomic_write;
use drivestack_scene::Scene;
use drivestack_tokenizer::ActionTokenizer;

use crate::error::{Result, TrainError};
use crate::grpo::{candidate_plan, driving_reward, driving_scores, DrivingTerms};
use crate::observe::{observe, plan_of, weather_of, ImageRoot, ObservationSpec};
use crate::run::{ACTOR_DIR, CHECKPOINTS_DIR, CODEBOOK_DIR};

/// The checkpoint of a run with the lowest validation cross-entropy (`val.jsonl`) among those still on disk.
pub fn best_checkpoint(run: &Path) -> Result<PathBuf> {
    let val = run.join(crate::run::VAL_FILE);
    let text = std::fs::read_to_string(&val).map_err(|e| {
        TrainError::Input(format!("{}: no validation results to choose the best checkpoint by ({e})", val.display()))
    })?;
    let mut best: Option<(f64, PathBuf)> = None;
    for (i, line) in text.lines().enumerate() {
        let r: crate::sft::ValRecord = serde_json::from_str(line)
            .map_err(|e| TrainError::file(&val, format!("line {}: not a validation record: {e}", i + 1)))?;
        let ck = run.join(CHECKPOINTS_DIR).join(crate::run::checkpoint_name(r.step));
        if ck.join(ACTOR_DIR).is_dir() && best.as_ref().is_none_or(|(ce, _)| r.ce < *ce) {
            best = Some((r.ce, ck));
        }
    }
    best.map(|(_, ck)| ck).ok_or_else(|| {
        TrainError::Input(format!("{}: no validated checkpoint of this run is still on disk", run.display()))
    })
}

/// A checkpoint to evaluate: a run directory (its newest checkpoint) or a checkpoint directory itself.
pub fn resolve_checkpoint(path: &Path) -> Result<PathBuf> {
    resolve_checkpoint_of(path, ACTOR_DIR)
}

/// A checkpoint holding `content` (`actor`, `critic`): `path` itself when it has that directory, else the newest
/// checkpoint of the run directory `path`.
pub fn resolve_checkpoint_of(path: &Path, content: &str) -> Result<PathBuf> {
    if path.join(content).is_dir() {
        return Ok(path.to_path_buf());
    }
    let latest = path.join(CHECKPOINTS_DIR).join("latest");
    let name = std::fs::read_to_string(&latest).map_err(|e| {
        TrainError::Input(format!(
            "{}: neither a checkpoint (no {content}/) nor a run directory with a checkpoint ({}: {e})",
            path.display(),
            latest.display()
        ))
    })?;
    Ok(path.join(CHECKPOINTS_DIR).join(name.trim()))
}

/// The codebook directory of the run a checkpoint belongs to (`RUN/codebook`, two levels above
/// `RUN/checkpoints/step-N`, or one inside the checkpoint).
pub(crate) fn codebook_dir(checkpoint: &Path) -> Result<PathBuf> {
    let candidates = [checkpoint.join(CODEBOOK_DIR), checkpoint.join("../..").join(CODEBOOK_DIR)];
    candidates.into_iter().find(|d| d.is_dir()).ok_or_else(|| {
        TrainError::Input(format!("{}: no codebook/ next to the checkpoint or in its run", checkpoint.display()))
    })
}

/// The codebook of the run a checkpoint belongs to.
fn run_codebook(checkpoint: &Path) -> Result<ActionTokenizer> {
    let dir = codebook_dir(checkpoint)?;
    ActionTokenizer::load(&dir).map_err(|e| TrainError::file(&dir, e.to_string()))
}

/// Plans computed beforehand (the actor is not `Sync`), by scene token.
pub(crate) struct Precomputed {
    pub(crate) name: String,
    pub(crate) plans: BTreeMap<String, std::result::Result<Vec<[f64; 3]>, Arc<TrainError>>>,
}

impl ScenePlanner for Precomputed {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn plan(&self, input: &PlanInput<'_>) -> std::result::Result<Vec<[f64; 3]>, PdmError> {
        let token = &input.observation.token;
        match self.plans.get(token) {
            Some(Ok(plan)) => Ok(plan.clone()),
            Some(Err(e)) => Err(PdmError::planner(&self.name, Arc::clone(e))),
            None => Err(PdmError::planner(&self.name, TrainError::Input(format!("no plan for scene {token}")))),
        }
    }
}

/// Sampled candidates next to the greedy plan (`eval --k`): what stage 2 raises and stage 3 chooses from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CandidateOptions {
    /// Candidates per scene (≥ 1): the greedy plan and K − 1 sampled ones, or K sampled with `sample_only`.
    pub k: usize,
    /// No greedy candidate.
    pub sample_only: bool,
    /// Sampling temperature (> 0).
    pub temperature: f32,
    /// Grammar-masked sampling (off: the whole vocabulary, so some candidates may not decode).
    pub grammar: bool,
    /// Seed of the sampling streams (mixed with the scene's index).
    pub seed: u64,
}

/// What the candidates of an evaluation scored.
pub struct CandidateReport {
    /// Candidates per scene.
    pub k: usize,
    /// The candidate with the best true EPDMS (one frame) per scene, scored like a planner: an oracle (the
    /// scene's future chooses), the upper bound a critic can reach and the quantity stage 2 should raise.
    pub best_of_k: PlannerScores,
    /// Its summary.
    pub best_of_k_summary: Summary,
    /// Mean r_driving = (NC + TTC + DAC)/3 (NAVSIM v1) over the sampled candidates, undecodable ones counting 0.
    pub sampled_driving_reward: f64,
    /// Share of the sampled candidates that do not decode.
    pub sampled_invalid_share: f64,
    /// The critic-free choices among the same candidates, scored like planners: the medoid (the candidate
    /// nearest, in summed ADE, to the others) and the pose-wise mean of the decodable candidates.
    pub consensus: Vec<(PlannerScores, Summary)>,
}

/// The scores of one evaluation.
pub struct EvalReport {
    /// The evaluated checkpoint.
    pub checkpoint: PathBuf,
    /// The actor's scores, then the baselines' in [`Baseline::ALL`] order.
    pub scores: Vec<PlannerScores>,
    /// Their summaries, same order.
    pub summaries: Vec<Summary>,
    /// With [`CandidateOptions`] or a critic: the candidates' scores.
    pub candidates: Option<CandidateReport>,
    /// With a critic: per scene what the planner did (`critic.csv`).
    pub choices: Vec<ChoiceRecord>,
    /// Per scene the evaluated plan (`plans.csv`), in the split's order.
    pub plans: Vec<PlanRecord>,
    /// With a BEV semantic head (an actor trained with `L_bev`; not for a critic run): its per-channel IoU over
    /// the split.
    pub bev_iou: Option<crate::bev_target::IouCounts>,
}

/// One scene's evaluated plan: what the planner wrote, to look at beside its scores.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRecord {
    /// The scene token.
    pub token: String,
    /// The greedy action tokens (empty for a critic's choice, which may be refined).
    pub tokens: Vec<u32>,
    /// The 8 ego-local poses `[x, y, heading]` (empty: the plan did not decode).
    pub poses: Vec<[f64; 3]>,
}

impl PlanRecord {
    /// The CSV of `records`: one line per scene, the tokens `;`-separated, the poses `x:y:heading;…`.
    pub fn csv(records: &[PlanRecord]) -> String {
        let mut out = String::from("token,tokens,poses\n");
        for r in records {
            let tokens: Vec<String> = r.tokens.iter().map(u32::to_string).collect();
            let poses: Vec<String> = r.poses.iter().map(|p| format!("{:.3}:{:.3}:{:.4}", p[0], p[1], p[2])).collect();
            out.push_str(&format!("{},{},{}\n", r.token, tokens.join(";"), poses.join(";")));
        }
        out
    }
}

/// One scene's record of the critic planner's choice.
#[derive(Debug, Clone, PartialEq)]
pub struct ChoiceRecord {
    /// The scene token.
    pub token: String,
    /// Decodable candidates.
    pub candidates: usize,
    /// The chosen candidate (0 is the greedy plan when it decodes).
    pub chosen: usize,
    /// Whether the choice was refined.
    pub refined: bool,
    /// The predicted scores, in candidate order.
    pub scores: Vec<f32>,
}

impl ChoiceRecord {
    /// The CSV of `records`: one line per scene, the scores `;`-separated.
    pub fn csv(records: &[ChoiceRecord]) -> String {
        let mut out = String::from("token,candidates,chosen,refined,scores\n");
        for r in records {
            let scores: Vec<String> = r.scores.iter().map(|s| format!("{s:.4}")).collect();
            out.push_str(&format!("{},{},{},{},{}\n", r.token, r.candidates, r.chosen, r.refined, scores.join(";")));
        }
        out
    }
}

impl EvalReport {
    /// The actor's summary.
    pub fn actor(&self) -> &Summary {
        &self.summaries[0]
    }

    /// The Table-I-style sub-score table, the actor first.
    pub fn table(&self) -> String {
        let mut rows: Vec<(&str, &Summary)> =
            self.scores.iter().zip(&self.summaries).map(|(p, s)| (p.planner.as_str(), s)).collect();
        if let Some(c) = &self.candidates {
            rows.insert(1, (c.best_of_k.planner.as_str(), &c.best_of_k_summary));
            for (j, (p, s)) in c.consensus.iter().enumerate() {
                rows.insert(2 + j, (p.planner.as_str(), s));
            }
        }
        let mut out = summary_table(&rows);
        if let Some(n) = &self.bev_iou {
            let cells: Vec<String> = n
                .iou()
                .into_iter()
                .map(|(name, v)| format!("{name} {}", v.map_or("-".into(), |x| format!("{x:.3}"))))
                .collect();
            out.push_str(&format!("\nBEV semantic head, IoU over the split (logit > 0): {}\n", cells.join(", ")));
        }
        out
    }

    /// Writes `eval.csv` (the planner's per-scene sub-scores, navsim's layout), `eval.txt` (the table),
    /// `plans.csv` (per scene the plan) and, with a critic, `critic.csv` (per scene the candidates, the choice
    /// and whether it was refined) into `dir`, atomically.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
        let csv = dir.join("eval.csv");
        atomic_write(&csv, self.scores[0].to_csv().as_bytes())?;
        let txt = dir.join("eval.txt");
        atomic_write(&txt, self.table().as_bytes())?;
        let plans = dir.join("plans.csv");
        atomic_write(&plans, PlanRecord::csv(&self.plans).as_bytes())?;
        let mut written = vec![csv, txt, plans];
        if !self.choices.is_empty() {
            let c = dir.join("critic.csv");
            atomic_write(&c, ChoiceRecord::csv(&self.choices).as_bytes())?;
            written.push(c);
        }
        Ok(written)
    }
}

/// The actor's name in tables.
pub const ACTOR_NAME: &str = "actor (greedy)";

/// What an evaluation plans and scores.
pub struct EvalInputs<'a> {
    /// The split's scenes and maps.
    pub set: &'a SceneSet,
    /// The train split's scenes (`ego-knn` is fitted on them; none: `ego-knn` is left out).
    pub train: &'a [Scene],
    /// The world seed behind drawn photos' per-log weather.
    pub world_seed: Option<u64>,
    /// The dataset root of stored images (`None`: every image is drawn).
    pub images: Option<&'a Path>,
    /// The planner's switches, used when the checkpoint is a critic run.
    pub planner: crate::planner::PlannerConfig,
}

/// The sampling seed of scene `index` of an evaluated split for base seed `base`: what `eval`, the sweep and the
/// demo's pictures use, so that they show the same candidates.
pub fn scene_seed(base: u64, index: usize) -> u64 {
    base ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// How many times [`evaluate_checkpoint`] calls its `progress` for `scenes` scenes: once per planned scene,
/// once per metric cache, and once per scene and scored planner (the actor, with candidates the oracle and the
/// two consensus choices, the greedy plan beside a critic's choice, the baselines).
pub fn progress_steps(scenes: usize, with_candidates: bool, with_critic: bool) -> u64 {
    let candidates = 3 * usize::from(with_candidates || with_critic);
    let planners = 1 + candidates + usize::from(with_critic) + Baseline::ALL.len();
    (scenes * (2 + planners)) as u64
}

/// Evaluates `checkpoint` on `inputs` (`ego-knn` with k = `knn`; `opts` the scorer's options, e.g. the human
/// filter; `candidates`: sampled candidates besides the greedy plan). `progress` is called once per planned
/// scene and once per scored scene and planner.
pub fn evaluate_checkpoint(
    checkpoint: &Path,
    inputs: &EvalInputs<'_>,
    knn: usize,
    opts: V2Options,
    candidates: Option<CandidateOptions>,
    progress: &(dyn Fn() + Sync),
) -> Result<EvalReport> {
    if let Some(c) = candidates {
        if c.k == 0 || !(c.temperature.is_finite() && c.temperature > 0.0) {
            return Err(TrainError::Input(format!(
                "candidates: k {} must be at least 1 and the temperature {} finite and > 0",
                c.k, c.temperature
            )));
        }
    }
    let EvalInputs { set, train, world_seed, images, planner } = *inputs;
    // A critic run plans with its critic: K candidates (the greedy plan and K - 1 sampled), scored and gated.
    let critic = if crate::planner::is_critic_run(checkpoint) {
        let k = candidates.map_or(planner.k, |c| c.k);
        Some(crate::planner::CriticPlanner::load(checkpoint, crate::planner::PlannerConfig { k, ..planner })?)
    } else {
        None
    };
    let candidates = match &critic {
        Some(p) => Some(CandidateOptions {
            k: p.config.k,
            sample_only: false,
            temperature: p.config.temperature,
            grammar: p.config.grammar,
            seed: candidates.map_or(0, |c| c.seed),
        }),
        None => candidates,
    };
    let owned;
    let (actor, tok, codebook, ck) = match &critic {
        Some(p) => (&p.actor, &p.tok, &p.codebook, p.critic_checkpoint.clone()),
        None => {
            let ck = resolve_checkpoint(checkpoint)?;
            let actor_dir = ck.join(ACTOR_DIR);
            let actor = Actor::load_dir(&actor_dir, &cpu_device())?;
            let tok = load_tokenizer(&actor_dir)?
                .ok_or_else(|| TrainError::file(&actor_dir, "no tokenizer.json: the actor cannot write its prompt"))?;
            owned = (actor, tok, run_codebook(&ck)?);
            (&owned.0, &owned.1, &owned.2, ck)
        }
    };
    let spec = ObservationSpec::of(&actor.config, false);
    let mut renderer = CameraRenderer::default();
    let (mut plans, mut greedy_plans, mut choices) = (BTreeMap::new(), BTreeMap::new(), Vec::new());
    let mut records = Vec::with_capacity(set.scenes.len());
    let end = codebook.vocabulary().end_id;
    let mut sampled: Vec<Vec<Vec<u32>>> = Vec::new();
    // Read off the actor's own prefill; a critic run prefills inside its planner, so it reports none.
    let mut bev_iou =
        actor.config.bev_semantic.filter(|_| critic.is_none()).map(|_| crate::bev_target::IouCounts::default());
    for (i, scene) in set.scenes.iter().enumerate() {
        let map = map_of(set, scene)?;
        let root = images.map(ImageRoot);
        let obs = observe(scene, map, &spec, weather_of(world_seed, &scene.log_name), root, &mut renderer)?;
        let seed = scene_seed(candidates.map_or(0, |c| c.seed), i);
        if let Some(p) = &critic {
            let missing = || Arc::new(TrainError::Input(format!("scene {}: no candidate decodes", scene.token)));
            let choice = p.plan(&obs, seed)?;
            match &choice {
                Some(c) => {
                    records.push(PlanRecord { token: scene.token.clone(), tokens: Vec::new(), poses: c.plan.clone() });
                    plans.insert(scene.token.clone(), Ok(c.plan.clone()));
                    let greedy = if c.greedy_decodes { Ok(c.candidates[0].clone()) } else { Err(missing()) };
                    greedy_plans.insert(scene.token.clone(), greedy);
                    sampled.push(c.tokens.clone());
                    choices.push(ChoiceRecord {
                        token: scene.token.clone(),
                        candidates: c.candidates.len(),
                        chosen: c.choice.index(),
                        refined: c.refined,
                        scores: c.scores.clone(),
                    });
                }
                None => {
                    records.push(PlanRecord { token: scene.token.clone(), tokens: Vec::new(), poses: Vec::new() });
                    plans.insert(scene.token.clone(), Err(missing()));
                    greedy_plans.insert(scene.token.clone(), Err(missing()));
                    sampled.push(Vec::new());
                }
            }
            progress();
            continue;
        }
        let prefix = actor.prefill(tok, &obs)?;
        // The head reads the BEV map the prefill encoded (no second encoder pass).
        if let (Some(counts), Some(head)) = (bev_iou.as_mut(), actor.config.bev_semantic) {
            if let Some(l) = prefix.bev.clone().and_then(|b| actor.bev_semantic_logits(b)) {
                let l = l.into_data().try_to_vec::<f32>().map_err(|e| TrainError::Input(format!("{e:?}")))?;
                let target = crate::bev_target::bev_target(scene, map, &actor.config.bev, head.sub)?;
                counts.add(&l, &target, head.sub)?;
            }
        }
        let ids = actor.decode_actions(&prefix, ActionDecoding::Greedy)?.tokens.into_iter().next().unwrap_or_default();
        if let Some(c) = candidates {
            let mut list = Vec::with_capacity(c.k);
            if !c.sample_only {
                list.push(ids.iter().copied().chain([end]).collect());
            }
            let n = c.k - list.len();
            if n > 0 {
                let decoding = ActionDecoding::Sample { temperature: c.temperature, seed };
                for mut t in actor.decode_candidates_with(&prefix, 0, n, decoding, c.grammar)?.tokens {
                    if c.grammar {
                        t.push(end);
                    }
                    list.push(t);
                }
            }
            sampled.push(list);
        }
        let plan = plan_of(codebook, &ids);
        let poses = plan.as_ref().map_or_else(|_| Vec::new(), Clone::clone);
        records.push(PlanRecord { token: scene.token.clone(), tokens: ids.clone(), poses });
        plans.insert(scene.token.clone(), plan.map_err(Arc::new));
        progress();
    }
    let name = match &critic {
        Some(p) => format!("actor + critic (K={})", p.config.k),
        None => ACTOR_NAME.into(),
    };
    let greedy_planner = critic.as_ref().map(|_| Precomputed { name: ACTOR_NAME.into(), plans: greedy_plans });
    let actor_planner = Precomputed { name, plans };
    let baselines = fit_baselines(train, knn)?;
    // One metric cache per scene, for choosing the best candidates and for scoring every planner.
    let caches = metric_caches(set, progress);
    // Each candidate decoded once, for the oracle and the consensus rows alike.
    let decoded = decode_lists(codebook, &sampled);
    let best = candidates.map(|c| best_candidates(set, &caches, &decoded, c, opts));
    let consensus = candidates.map(|c| consensus_plans(set, &decoded, c.k)).unwrap_or_default();
    let mut planners: Vec<&dyn ScenePlanner> = vec![&actor_planner];
    if let Some((oracle, ..)) = &best {
        planners.push(oracle);
    }
    planners.extend(consensus.iter().map(|p| p as &dyn ScenePlanner));
    if let Some(g) = &greedy_planner {
        planners.push(g);
    }
    planners.extend(baselines.iter().map(|b| b.as_ref()));
    let mut scores = evaluate_with_caches(set, &caches, &planners, opts, progress);
    let candidates = best.map(|(_, k, sampled_driving_reward, sampled_invalid_share)| {
        let best_of_k = scores.remove(1);
        let consensus = (0..consensus.len())
            .map(|_| {
                let s = scores.remove(1);
                let summary = s.summary();
                (s, summary)
            })
            .collect();
        CandidateReport {
            consensus,
            k,
            best_of_k_summary: best_of_k.summary(),
            best_of_k,
            sampled_driving_reward,
            sampled_invalid_share,
        }
    });
    let summaries = scores.iter().map(|s| s.summary()).collect();
    Ok(EvalReport { checkpoint: ck, scores, summaries, candidates, choices, plans: records, bev_iou })
}

/// The benchmark's baselines in [`Baseline::ALL`] order, `ego-knn` (k = `knn`) fitted on `train`. Without a
/// train split (an imported NAVSIM test split) there is nothing to fit it on: it is left out.
pub(crate) fn fit_baselines(train: &[Scene], knn: usize) -> Result<Vec<Box<dyn ScenePlanner>>> {
    Baseline::ALL
        .iter()
        .filter(|b| !(train.is_empty() && **b == Baseline::EgoKnn))
        .map(|b| b.planner(train, knn))
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| TrainError::Input(format!("fitting ego-knn on the train split: {e}")))
}

/// A decoded plan: ego-local `[x, y, heading]` per pose.
pub(crate) type Plan = Vec<[f64; 3]>;

/// Every scene's candidates decoded through the codebook (`None`: the candidate does not decode).
pub(crate) fn decode_lists(codebook: &ActionTokenizer, lists: &[Vec<Vec<u32>>]) -> Vec<Vec<Option<Plan>>> {
    lists.iter().map(|list| list.iter().map(|ids| candidate_plan(codebook, ids)).collect()).collect()
}

/// Mean distance between two plans' positions (ADE).
fn plan_distance(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    let n = a.len().min(b.len()).max(1);
    a.iter().zip(b).map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1])).sum::<f64>() / n as f64
}

/// The medoid of `plans`: the one with the least summed distance to the others (minimum Bayes risk under ADE;
/// the first of equals).
pub fn medoid(plans: &[Vec<[f64; 3]>]) -> Option<usize> {
    let cost = |i: usize| plans.iter().map(|q| plan_distance(&plans[i], q)).sum::<f64>();
    (0..plans.len()).min_by(|&i, &j| cost(i).total_cmp(&cost(j)))
}

/// The pose-wise mean of `plans` (headings averaged as unit vectors); `None` when empty.
pub fn mean_plan(plans: &[Vec<[f64; 3]>]) -> Option<Vec<[f64; 3]>> {
    let first = plans.first()?;
    let n = plans.len() as f64;
    Some(
        (0..first.len())
            .map(|t| {
                let (mut x, mut y, mut s, mut c) = (0.0, 0.0, 0.0, 0.0);
                for p in plans {
                    x += p[t][0];
                    y += p[t][1];
                    s += p[t][2].sin();
                    c += p[t][2].cos();
                }
                [x / n, y / n, s.atan2(c)]
            })
            .collect(),
    )
}

/// The critic-free choices among each scene's candidates: the medoid and the mean of the decodable ones. They
/// read only the candidates, never the scene.
pub(crate) fn consensus_plans(set: &SceneSet, decoded: &[Vec<Option<Plan>>], k: usize) -> Vec<Precomputed> {
    let (mut med, mut avg) = (BTreeMap::new(), BTreeMap::new());
    for (scene, list) in set.scenes.iter().zip(decoded) {
        let plans: Vec<Plan> = list.iter().flatten().cloned().collect();
        let none = || Arc::new(TrainError::Input(format!("scene {}: none of the {k} candidates decodes", scene.token)));
        med.insert(scene.token.clone(), medoid(&plans).map(|i| plans[i].clone()).ok_or_else(none));
        avg.insert(scene.token.clone(), mean_plan(&plans).ok_or_else(none));
    }
    vec![
        Precomputed { name: format!("medoid of {k}"), plans: med },
        Precomputed { name: format!("mean of {k}"), plans: avg },
    ]
}

/// The map of `scene`, which the set must have loaded.
pub(crate) fn map_of<'a>(set: &'a SceneSet, scene: &Scene) -> Result<&'a drivestack_scene::Map> {
    set.maps
        .get(&scene.map_name)
        .ok_or_else(|| TrainError::Input(format!("scene {}: map `{}` is not loaded", scene.token, scene.map_name)))
}

/// Every scene's candidates scored on their own against the scene's metric cache (one simulation each): the
/// best one by one-frame EPDMS becomes the oracle planner's plan (a scene without a cache or a decodable
/// candidate is its unscored row), and the sampled ones give the mean driving reward (NC + TTC + DAC)/3 and the
/// share that does not decode. Returns the oracle, K, the reward and the share.
pub(crate) fn best_candidates(
    set: &SceneSet,
    caches: &[std::result::Result<MetricCache, PdmError>],
    lists: &[Vec<Option<Plan>>],
    c: CandidateOptions,
    opts: V2Options,
) -> (Precomputed, usize, f64, f64) {
    use rayon::prelude::*;
    let first_sampled = usize::from(!c.sample_only);
    // Per scene the best plan, and per sampled candidate its driving reward (`None`: it does not decode).
    type SceneResult = Result<(Option<Vec<[f64; 3]>>, Vec<Option<f64>>)>;
    let per_scene: Vec<SceneResult> = set
        .scenes
        .par_iter()
        .zip(caches)
        .zip(lists)
        .map(|((scene, cache), list)| {
            let scoring = |e: &PdmError| TrainError::Input(format!("scene {}: {e}", scene.token));
            let cache = PreparedCache::new(cache.as_ref().map_err(scoring)?).map_err(|e| scoring(&e))?;
            let mut best: Option<(f64, Vec<[f64; 3]>)> = None;
            let mut sampled = Vec::new();
            for (j, plan) in list.iter().enumerate() {
                let scored = match plan {
                    Some(plan) => Some((driving_scores(&cache, plan, Some(opts))?, plan.clone())),
                    None => None,
                };
                if j >= first_sampled {
                    sampled.push(scored.as_ref().map(|(s, _)| driving_reward(DrivingTerms::NcTtcDac, s)));
                }
                if let Some((s, plan)) = scored {
                    let epdms = s.epdms.unwrap_or(0.0);
                    if best.as_ref().is_none_or(|(b, _)| epdms > *b) {
                        best = Some((epdms, plan));
                    }
                }
            }
            Ok((best.map(|b| b.1), sampled))
        })
        .collect();
    let mut plans = BTreeMap::new();
    let (mut sum, mut n, mut invalid) = (0.0, 0usize, 0usize);
    for (scene, r) in set.scenes.iter().zip(per_scene) {
        let plan = r.and_then(|(best, sampled)| {
            for d in sampled {
                sum += d.unwrap_or(0.0);
                n += 1;
                invalid += usize::from(d.is_none());
            }
            best.ok_or_else(|| {
                TrainError::Input(format!("scene {}: none of the {} candidates decodes", scene.token, c.k))
            })
        });
        plans.insert(scene.token.clone(), plan.map_err(Arc::new));
    }
    let mean = |x: f64| if n == 0 { 0.0 } else { x / n as f64 };
    (Precomputed { name: format!("best-of-{} oracle", c.k), plans }, c.k, mean(sum), mean(invalid as f64))
}

#[cfg(test)]
mod tests {
    use super::{mean_plan, medoid};

    fn line(y: f64) -> Vec<[f64; 3]> {
        (1..=8).map(|t| [t as f64, y * t as f64, 0.0]).collect()
    }

    #[test]
    fn the_medoid_is_the_plan_nearest_the_others_and_the_mean_averages_poses() {
        // Three plans bending left by 0, 0.1 and 1 m per pose: the middle one is nearest the other two.
        let plans = vec![line(0.0), line(1.0), line(0.1)];
        assert_eq!(medoid(&plans), Some(2));
        assert_eq!(medoid(&plans[..1]), Some(0));
        assert_eq!(medoid(&[]), None);
        let mean = mean_plan(&plans).expect("non-empty");
        assert!((mean[7][1] - 8.0 * 1.1 / 3.0).abs() < 1e-12 && (mean[7][0] - 8.0).abs() < 1e-12);
        // Headings average as directions: +170° and −170° give 180°, not 0°.
        let turn = |h: f64| vec![[0.0, 0.0, h.to_radians()]];
        let m = mean_plan(&[turn(170.0), turn(-170.0)]).expect("non-empty");
        assert!((m[0][2].abs() - std::f64::consts::PI).abs() < 1e-9, "{}", m[0][2]);
        assert!(mean_plan(&[]).is_none());
    }
}
