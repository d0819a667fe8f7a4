//! The benchmark card of a dataset split: what the split holds (scenes, situations, driving commands, the
//! stationary share) and what the baselines score on it (expert, constant velocity, PDM-Closed and `ego-knn`
//! fitted on the train split), as one JSON object and a Markdown page. `drivestack benchmark` writes both.
//!
//! ```no_run
//! use drivestack_pdm::benchmark::{BenchmarkInputs, BenchmarkCard};
//! use drivestack_scene::dataset::Dataset;
//! let ds = Dataset::open("data/world")?;
//! let inputs = BenchmarkInputs::load(&ds, "test").map_err(|e| e.to_string())?;
//! let card = BenchmarkCard::run(&inputs, 5, Default::default(), &|| ()).map_err(|e| e.to_string())?;
//! card.write(ds.dir())?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::baselines::{train_scenes, Baseline, EgoKnnError};
use crate::error::PdmError;
use crate::evaluate::{evaluate, summary_table, SceneSet, Summary};
use crate::score::V2Options;
use drivestack_scene::dataset::{atomic_write, Dataset, DatasetError};
use drivestack_scene::{DrivingCommand, Scene, Situation};
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The format stamp of `benchmark.json`.
pub const BENCHMARK_FORMAT: &str = "drivestack-benchmark-1";
/// File names of the card in its output directory.
pub const BENCHMARK_JSON: &str = "benchmark.json";
pub const BENCHMARK_MD: &str = "benchmark.md";
/// A scene is stationary when the ego's current speed is below this (m/s): the threshold of the world's
/// `stopped` situation, applied to every dataset (also those without situation tags).
pub const STATIONARY_SPEED_MPS: f64 = 0.2;

/// Why the benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchmarkError {
    /// The dataset could not be read.
    #[error("{0}")]
    Dataset(#[from] DatasetError),
    /// A split's scenes or maps could not be loaded.
    #[error("{}: {error}", dir.display())]
    Load { dir: PathBuf, error: PdmError },
    /// The split has no scene.
    #[error("split `{split}` of {} has no scenes", dir.display())]
    EmptySplit { dir: PathBuf, split: String },
    /// `ego-knn` could not be fitted.
    #[error("{}: {source}", dir.display())]
    EgoKnn {
        dir: PathBuf,
        #[source]
        source: EgoKnnError,
    },
}

/// What the benchmark reads: the evaluated split with its maps and the train split's scenes (for `ego-knn`).
#[derive(Debug, Clone)]
pub struct BenchmarkInputs {
    /// The dataset directory.
    pub dir: PathBuf,
    /// The evaluated split's name.
    pub split: String,
    /// The evaluated split's scenes and maps.
    pub set: SceneSet,
    /// The train split's scenes.
    pub train: Vec<Scene>,
}

impl BenchmarkInputs {
    /// Loads `split` and the train split of `ds`. Errors when `split` has no scene or the train split cannot
    /// be read.
    pub fn load(ds: &Dataset, split: &str) -> Result<BenchmarkInputs, BenchmarkError> {
        let dir = ds.dir().to_path_buf();
        let set = SceneSet::load(ds, Some(split)).map_err(|error| BenchmarkError::Load { dir: dir.clone(), error })?;
        if set.scenes.is_empty() {
            return Err(BenchmarkError::EmptySplit { dir, split: split.to_string() });
        }
        let train = train_scenes(ds).map_err(|source| BenchmarkError::EgoKnn { dir: dir.clone(), source })?;
        Ok(BenchmarkInputs { dir, split: split.to_string(), set, train })
    }

    /// The number of `progress` calls of [`BenchmarkCard::run`].
    pub fn progress_steps(&self) -> u64 {
        (self.set.scenes.len() * (1 + Baseline::ALL.len())) as u64
    }
}

/// The benchmark card of one split.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchmarkCard {
    pub split: String,
    /// Neighbours of `ego-knn`.
    pub knn: usize,
    /// Scenes of the train split (what `ego-knn` was fitted on).
    pub train_scenes: usize,
    /// Scenes of the split.
    pub scenes: usize,
    /// Scenes whose current ego speed is below [`STATIONARY_SPEED_MPS`].
    pub stationary: usize,
    /// Scenes per situation tag, for every [`Situation::ALL`] (a scene may carry several tags, or none).
    pub situations: Vec<(Situation, usize)>,
    /// Scenes per current driving command, for every [`DrivingCommand::ALL`].
    pub commands: Vec<(DrivingCommand, usize)>,
    /// Every baseline's summary, in [`Baseline::ALL`] order.
    pub baselines: Vec<(Baseline, Summary)>,
}

impl BenchmarkCard {
    /// Scores every baseline on the split (`ego-knn` fitted on the train split with `knn` neighbours) and counts
    /// what the split holds. `progress` is called [`BenchmarkInputs::progress_steps`] times.
    pub fn run(
        inputs: &BenchmarkInputs,
        knn: usize,
        opts: V2Options,
        progress: &(dyn Fn() + Sync),
    ) -> Result<BenchmarkCard, BenchmarkError> {
        let planners = Baseline::ALL
            .iter()
            .map(|b| b.planner(&inputs.train, knn))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|source| BenchmarkError::EgoKnn { dir: inputs.dir.clone(), source })?;
        let refs: Vec<&dyn crate::evaluate::ScenePlanner> = planners.iter().map(|p| p.as_ref()).collect();
        let scores = evaluate(&inputs.set, &refs, opts, progress);
        let scenes = &inputs.set.scenes;
        let count = |f: &dyn Fn(&Scene) -> bool| scenes.iter().filter(|s| f(s)).count();
        let current = |s: &Scene| s.frames.get(s.current_index()).map(|f| f.ego);
        Ok(BenchmarkCard {
            split: inputs.split.clone(),
            knn,
            train_scenes: inputs.train.len(),
            scenes: scenes.len(),
            stationary: count(&|s| current(s).is_some_and(|e| e.velocity.norm() < STATIONARY_SPEED_MPS)),
            situations: Situation::ALL.iter().map(|&sit| (sit, count(&|s| s.situations.contains(&sit)))).collect(),
            commands: DrivingCommand::ALL
                .iter()
                .map(|&c| (c, count(&|s| current(s).is_some_and(|e| e.driving_command == c))))
                .collect(),
            baselines: Baseline::ALL.iter().copied().zip(scores.iter().map(|s| s.summary())).collect(),
        })
    }

    fn share(&self, n: usize) -> f64 {
        if self.scenes == 0 {
            0.0
        } else {
            n as f64 / self.scenes as f64
        }
    }

    /// The card as one JSON object: `format`, `split`, `knn`, `train_scenes`, `scenes`, `stationary_share`,
    /// `situations` and `commands` (name → share of the split's scenes), and `baselines` (name → `epdms pdms nc
    /// dac ddc tlc ep ttc lk hc ec scenes scored`; a mean over no scene, e.g. `pdms` without 5 s futures, is
    /// null).
    pub fn to_json(&self) -> Value {
        let situations: serde_json::Map<String, Value> =
            self.situations.iter().map(|(s, n)| (s.name().to_string(), json!(self.share(*n)))).collect();
        let commands: serde_json::Map<String, Value> =
            self.commands.iter().map(|(c, n)| (c.name().to_string(), json!(self.share(*n)))).collect();
        let finite = |x: f64| if x.is_finite() { json!(x) } else { Value::Null };
        let baselines: serde_json::Map<String, Value> = self
            .baselines
            .iter()
            .map(|(b, s)| {
                let m = &s.means;
                let v = json!({
                    "epdms": finite(m.score), "pdms": s.pdms_v1.map_or(Value::Null, finite),
                    "nc": finite(m.nc), "dac": finite(m.dac), "ddc": finite(m.ddc), "tlc": finite(m.tlc),
                    "ep": finite(m.ep), "ttc": finite(m.ttc), "lk": finite(m.lk), "hc": finite(m.hc),
                    "ec": finite(m.ec), "scenes": s.scenes, "scored": s.scored,
                });
                (b.cli_name().to_string(), v)
            })
            .collect();
        json!({
            "format": BENCHMARK_FORMAT,
            "split": self.split,
            "knn": self.knn,
            "train_scenes": self.train_scenes,
            "scenes": self.scenes,
            "stationary_share": self.share(self.stationary),
            "situations": situations,
            "commands": commands,
            "baselines": baselines,
        })
    }

    /// The card as a Markdown page: the split's make-up, then the baselines' table (in percent).
    pub fn to_markdown(&self) -> String {
        let mut md = format!("# Benchmark card: split `{}`\n\n", self.split);
        let pct = |n: usize| 100.0 * self.share(n);
        let _ = writeln!(
            md,
            "{} scenes; stationary (ego speed < {STATIONARY_SPEED_MPS} m/s): {} ({:.1} %).\n",
            self.scenes,
            self.stationary,
            pct(self.stationary)
        );
        let _ = writeln!(md, "| situation | scenes | share |\n|---|---:|---:|");
        for (s, n) in &self.situations {
            let _ = writeln!(md, "| {} | {n} | {:.1} % |", s.name(), pct(*n));
        }
        let _ = writeln!(md, "\n| driving command | scenes | share |\n|---|---:|---:|");
        for (c, n) in &self.commands {
            let _ = writeln!(md, "| {} | {n} | {:.1} % |", c.name(), pct(*n));
        }
        let rows: Vec<(&str, &Summary)> = self.baselines.iter().map(|(b, s)| (b.cli_name(), s)).collect();
        let _ = writeln!(
            md,
            "\nBaselines (EPDMS and its sub-scores, PDMS v1; in percent; `ego-knn`: k = {}, fitted on the {} scenes \
             of the train split):\n\n```\n{}```",
            self.knn,
            self.train_scenes,
            summary_table(&rows)
        );
        md
    }

    /// Writes `benchmark.json` and `benchmark.md` into `dir` atomically; returns their paths.
    pub fn write(&self, dir: &Path) -> Result<[PathBuf; 2], DatasetError> {
        let json_path = dir.join(BENCHMARK_JSON);
        let md_path = dir.join(BENCHMARK_MD);
        let mut text = serde_json::to_string_pretty(&self.to_json()).expect("a JSON value serializes");
        text.push('\n');
        atomic_write(&json_path, text.as_bytes())?;
        atomic_write(&md_path, self.to_markdown().as_bytes())?;
        Ok([json_path, md_path])
    }
}
