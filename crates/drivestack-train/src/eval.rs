//! Evaluation of a run's checkpoint: the actor plans every scene of a split greedily from its observation (the
//! current frame's sensors, the command and the ego state; never the scene's future or its metric cache), the
//! plans are scored by the NAVSIM scorer next to the benchmark's baselines (expert, constant velocity,
//! PDM-Closed, `ego-knn` fitted on the train split), and the table, a per-scene CSV and a JSON summary are
//! written.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use drivestack_model::actor::checkpoint::load_tokenizer;
use drivestack_model::actor::{ActionDecoding, Actor};
use drivestack_model::cpu_device;
use drivestack_pdm::baselines::Baseline;
use drivestack_pdm::evaluate::{evaluate, summary_table, PlanInput, PlannerScores, ScenePlanner, SceneSet, Summary};
use drivestack_pdm::score::V2Options;
use drivestack_pdm::PdmError;
use drivestack_raster::CameraRenderer;
use drivestack_scene::dataset::atomic_write;
use drivestack_scene::Scene;
use drivestack_tokenizer::ActionTokenizer;

use crate::error::{Result, TrainError};
use crate::observe::{observe, trajectory_of, weather_of, ImageRoot, ObservationSpec};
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
    if path.join(ACTOR_DIR).is_dir() {
        return Ok(path.to_path_buf());
    }
    let latest = path.join(CHECKPOINTS_DIR).join("latest");
    let name = std::fs::read_to_string(&latest).map_err(|e| {
        TrainError::Input(format!(
            "{}: neither a checkpoint (no {ACTOR_DIR}/) nor a run directory with a checkpoint ({}: {e})",
            path.display(),
            latest.display()
        ))
    })?;
    Ok(path.join(CHECKPOINTS_DIR).join(name.trim()))
}

/// The codebook of the run a checkpoint belongs to (`RUN/codebook`, two levels above `RUN/checkpoints/step-N`).
fn run_codebook(checkpoint: &Path) -> Result<ActionTokenizer> {
    let candidates = [checkpoint.join(CODEBOOK_DIR), checkpoint.join("../..").join(CODEBOOK_DIR)];
    let dir = candidates.iter().find(|d| d.is_dir()).ok_or_else(|| {
        TrainError::Input(format!("{}: no codebook/ next to the checkpoint or in its run", checkpoint.display()))
    })?;
    ActionTokenizer::load(dir).map_err(|e| TrainError::file(dir, e.to_string()))
}

/// Plans computed beforehand (the actor is not `Sync`), by scene token.
struct Precomputed {
    name: String,
    plans: BTreeMap<String, std::result::Result<Vec<[f64; 3]>, Arc<TrainError>>>,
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

/// The scores of one evaluation.
pub struct EvalReport {
    /// The evaluated checkpoint.
    pub checkpoint: PathBuf,
    /// The actor's scores, then the baselines' in [`Baseline::ALL`] order.
    pub scores: Vec<PlannerScores>,
    /// Their summaries, same order.
    pub summaries: Vec<Summary>,
}

impl EvalReport {
    /// The actor's summary.
    pub fn actor(&self) -> &Summary {
        &self.summaries[0]
    }

    /// The Table-I-style sub-score table, the actor first.
    pub fn table(&self) -> String {
        let rows: Vec<(&str, &Summary)> =
            self.scores.iter().zip(&self.summaries).map(|(p, s)| (p.planner.as_str(), s)).collect();
        summary_table(&rows)
    }

    /// Writes `eval.csv` (the actor's per-scene sub-scores, navsim's layout) and `eval.txt` (the table) into
    /// `dir`, atomically.
    pub fn write(&self, dir: &Path) -> Result<[PathBuf; 2]> {
        std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
        let csv = dir.join("eval.csv");
        atomic_write(&csv, self.scores[0].to_csv().as_bytes())?;
        let txt = dir.join("eval.txt");
        atomic_write(&txt, self.table().as_bytes())?;
        Ok([csv, txt])
    }
}

/// The actor's name in tables.
pub const ACTOR_NAME: &str = "actor (greedy)";

/// What an evaluation plans and scores.
pub struct EvalInputs<'a> {
    /// The split's scenes and maps.
    pub set: &'a SceneSet,
    /// The train split's scenes (`ego-knn` is fitted on them).
    pub train: &'a [Scene],
    /// The world seed behind drawn photos' per-log weather.
    pub world_seed: Option<u64>,
    /// The dataset root of stored images (`None`: every image is drawn).
    pub images: Option<&'a Path>,
}

/// Evaluates `checkpoint` on `inputs` (`ego-knn` with k = `knn`; `opts` the scorer's options, e.g. the human
/// filter). `progress` is called once per planned scene and once per scored scene and planner.
pub fn evaluate_checkpoint(
    checkpoint: &Path,
    inputs: &EvalInputs<'_>,
    knn: usize,
    opts: V2Options,
    progress: &(dyn Fn() + Sync),
) -> Result<EvalReport> {
    let EvalInputs { set, train, world_seed, images } = *inputs;
    let ck = resolve_checkpoint(checkpoint)?;
    let actor_dir = ck.join(ACTOR_DIR);
    let actor = Actor::load_dir(&actor_dir, &cpu_device())?;
    let tok = load_tokenizer(&actor_dir)?
        .ok_or_else(|| TrainError::file(&actor_dir, "no tokenizer.json: the actor cannot write its prompt"))?;
    let codebook = run_codebook(&ck)?;
    let spec = ObservationSpec::of(&actor.config, false);
    let mut renderer = CameraRenderer::default();
    let mut plans = BTreeMap::new();
    for scene in &set.scenes {
        let map = set.maps.get(&scene.map_name).ok_or_else(|| {
            TrainError::Input(format!("scene {}: map `{}` is not loaded", scene.token, scene.map_name))
        })?;
        let root = images.map(ImageRoot);
        let obs = observe(scene, map, &spec, weather_of(world_seed, &scene.log_name), root, &mut renderer)?;
        let prefix = actor.prefill(&tok, &obs)?;
        let ids = actor.decode_actions(&prefix, ActionDecoding::Greedy)?.tokens.into_iter().next().unwrap_or_default();
        let plan = trajectory_of(&codebook, &ids)
            .map(|t| t.poses.iter().map(|p| [p.x, p.y, p.heading]).collect::<Vec<_>>())
            .map_err(Arc::new);
        plans.insert(scene.token.clone(), plan);
        progress();
    }
    let actor_planner = Precomputed { name: ACTOR_NAME.into(), plans };
    let baselines = Baseline::ALL
        .iter()
        .map(|b| b.planner(train, knn))
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| TrainError::Input(format!("fitting ego-knn on the train split: {e}")))?;
    let mut planners: Vec<&dyn ScenePlanner> = vec![&actor_planner];
    planners.extend(baselines.iter().map(|b| b.as_ref()));
    let scores = evaluate(set, &planners, opts, progress);
    let summaries = scores.iter().map(|s| s.summary()).collect();
    Ok(EvalReport { checkpoint: ck, scores, summaries })
}
