//! The reference planners of every benchmark table: the expert (navsim's `HumanAgent`), constant velocity
//! (navsim's `ConstantVelocityAgent`), PDM-Closed, and `ego-knn` — the mean expert plan of the training scenes
//! nearest in ego state, what the ego state alone is worth.
//!
//! All of them plan from the observation of a scene ([`PlanInput`]) except the expert, the one labelled
//! exception: it *is* the logged future, so it [requires the scene](ScenePlanner::requires_scene).

use crate::closed::{ego_local_plan, plan, PdmClosedConfig};
use crate::error::PdmError;
use crate::evaluate::{PlanInput, ScenePlanner};
use crate::scene_cache::pdm_closed_input;
use drivestack_scene::dataset::Dataset;
use drivestack_scene::geom::normalize_angle;
use drivestack_scene::trajectory::TRAJECTORY_POSES;
use drivestack_scene::{DrivingCommand, Observation, Scene};

/// The planners navsim ships for reference that need no fitting (`HumanAgent`, `ConstantVelocityAgent`,
/// PDM-Closed).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BaselinePlanner {
    /// The logged expert future (navsim's `HumanAgent`): privileged by definition, it requires the scene.
    Expert,
    /// Straight ahead at the current speed (navsim's `ConstantVelocityAgent`).
    ConstantVelocity,
    /// PDM-Closed on the current frame (its objects, red lights and route), sampled at 0.5 … 4.0 s: the metric
    /// cache's `pdm_reference`, computed from the observation.
    PdmClosed,
}

impl BaselinePlanner {
    /// The planner's command-line name.
    pub fn cli_name(self) -> &'static str {
        match self {
            BaselinePlanner::ConstantVelocity => "constant-velocity",
            BaselinePlanner::PdmClosed => "pdm-closed",
            BaselinePlanner::Expert => "expert",
        }
    }
}

/// navsim's `ConstantVelocityAgent`: straight ahead at `speed` (the current speed norm), 8 poses at 0.5 s.
pub fn constant_velocity_plan(speed: f64) -> Vec<[f64; 3]> {
    (1..=TRAJECTORY_POSES).map(|k| [speed * 0.5 * k as f64, 0.0, 0.0]).collect()
}

impl ScenePlanner for BaselinePlanner {
    fn name(&self) -> String {
        self.cli_name().to_string()
    }

    /// Only the expert: it reads the logged future.
    fn requires_scene(&self) -> bool {
        *self == BaselinePlanner::Expert
    }

    fn plan(&self, input: &PlanInput<'_>) -> Result<Vec<[f64; 3]>, PdmError> {
        let current = input.observation.current().ok_or(PdmError::NoCurrentFrame)?;
        match self {
            BaselinePlanner::Expert => {
                let scene = input.full_scene()?;
                Ok(scene.future_trajectory().poses.iter().map(|p| [p.x, p.y, p.heading]).collect())
            }
            BaselinePlanner::ConstantVelocity => {
                Ok(constant_velocity_plan(current.ego.velocity.x.hypot(current.ego.velocity.y)))
            }
            BaselinePlanner::PdmClosed => {
                let pdm_input = pdm_closed_input(current, input.map)?;
                let out = plan(&pdm_input, &PdmClosedConfig::default())?;
                ego_local_plan(&out.trajectory, current.ego.pose)
            }
        }
    }
}

/// Every baseline of the benchmark, by command-line name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Baseline {
    Expert,
    ConstantVelocity,
    PdmClosed,
    EgoKnn,
}

impl Baseline {
    /// The benchmark table's rows, in order.
    pub const ALL: [Baseline; 4] =
        [Baseline::Expert, Baseline::ConstantVelocity, Baseline::PdmClosed, Baseline::EgoKnn];

    /// The command-line name (and the planner's [`ScenePlanner::name`]).
    pub fn cli_name(self) -> &'static str {
        match self {
            Baseline::Expert => BaselinePlanner::Expert.cli_name(),
            Baseline::ConstantVelocity => BaselinePlanner::ConstantVelocity.cli_name(),
            Baseline::PdmClosed => BaselinePlanner::PdmClosed.cli_name(),
            Baseline::EgoKnn => EgoKnn::NAME,
        }
    }

    /// The planner; `ego-knn` is fitted on `train` with `k` neighbours (the others ignore both).
    pub fn planner(self, train: &[Scene], k: usize) -> Result<Box<dyn ScenePlanner>, EgoKnnError> {
        Ok(match self {
            Baseline::Expert => Box::new(BaselinePlanner::Expert),
            Baseline::ConstantVelocity => Box::new(BaselinePlanner::ConstantVelocity),
            Baseline::PdmClosed => Box::new(BaselinePlanner::PdmClosed),
            Baseline::EgoKnn => Box::new(EgoKnn::fit(train, k)?),
        })
    }
}

/// Why `ego-knn` could not be fitted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EgoKnnError {
    /// No training scene (with a current frame and an 8-pose expert future) to fit on.
    #[error("ego-knn needs training scenes: the train split has no scene with an 8-pose expert future")]
    NoTrainingScenes,
    /// `k` is 0.
    #[error("ego-knn needs k >= 1 neighbours")]
    ZeroK,
    /// The training split could not be read.
    #[error("ego-knn: reading the train split: {0}")]
    Dataset(String),
}

/// The ego-state features of `ego-knn`, in [`EgoKnn::FEATURES`] order.
pub type EgoFeatures = [f64; 4];

/// `ego-knn`: the pose-wise mean expert plan (8 × `[x, y, heading]`, ego-local) of the `k` training scenes
/// nearest in ego state — speed, longitudinal and lateral acceleration and yaw rate, each scaled by its
/// standard deviation over the training scenes — among those with the same driving command (among all when
/// fewer than `k` share it). It sees the ego state and command only: what a policy gets from them alone.
#[derive(Debug, Clone)]
pub struct EgoKnn {
    k: usize,
    /// Per-feature scale (the training standard deviation; 1 where it is 0 or not finite).
    scale: EgoFeatures,
    /// One entry per training scene: command, features, expert plan.
    train: Vec<(DrivingCommand, EgoFeatures, Vec<[f64; 3]>)>,
}

impl EgoKnn {
    /// The planner's name.
    pub const NAME: &'static str = "ego-knn";
    /// Neighbours by default.
    pub const DEFAULT_K: usize = 5;
    /// The features, in [`EgoFeatures`] order.
    pub const FEATURES: [&'static str; 4] = ["speed", "longitudinal_acceleration", "lateral_acceleration", "yaw_rate"];

    /// The features of an observation: the current speed (norm of the rear-axle velocity), the body-frame
    /// acceleration (x, y) and the yaw rate over the last history step (0 without a previous frame); `None`
    /// without a current frame.
    pub fn features(observation: &Observation) -> Option<EgoFeatures> {
        let cur = observation.current()?;
        let e = &cur.ego;
        let yaw_rate = observation
            .previous()
            .and_then(|p| {
                let dt = (cur.timestamp_us - p.timestamp_us) as f64 / 1e6;
                (dt > 0.0).then(|| normalize_angle(e.pose.heading - p.ego.pose.heading) / dt)
            })
            .unwrap_or(0.0);
        Some([e.velocity.x.hypot(e.velocity.y), e.acceleration.x, e.acceleration.y, yaw_rate])
    }

    /// Fits on `train` (the train split's scenes; each one's expert plan is its logged future). Scenes without
    /// a current frame or an 8-pose future are skipped; errors when none is left or `k` is 0.
    pub fn fit(train: &[Scene], k: usize) -> Result<EgoKnn, EgoKnnError> {
        if k == 0 {
            return Err(EgoKnnError::ZeroK);
        }
        let entries: Vec<(DrivingCommand, EgoFeatures, Vec<[f64; 3]>)> = train
            .iter()
            .filter_map(|s| {
                let obs = s.observation();
                let f = Self::features(&obs)?;
                let plan: Vec<[f64; 3]> = s.future_trajectory().poses.iter().map(|p| [p.x, p.y, p.heading]).collect();
                let finite = f.iter().all(|x| x.is_finite()) && plan.iter().flatten().all(|x| x.is_finite());
                let command = obs.driving_command()?;
                (plan.len() == TRAJECTORY_POSES && finite).then_some((command, f, plan))
            })
            .collect();
        if entries.is_empty() {
            return Err(EgoKnnError::NoTrainingScenes);
        }
        let n = entries.len() as f64;
        let scale = std::array::from_fn(|j| {
            let mean = entries.iter().map(|e| e.1[j]).sum::<f64>() / n;
            let std = (entries.iter().map(|e| (e.1[j] - mean).powi(2)).sum::<f64>() / n).sqrt();
            if std.is_finite() && std > 1e-12 {
                std
            } else {
                1.0
            }
        });
        Ok(EgoKnn { k, scale, train: entries })
    }

    /// Fits on the `train` split of a dataset.
    pub fn fit_dataset(ds: &Dataset, k: usize) -> Result<EgoKnn, EgoKnnError> {
        Self::fit(&train_scenes(ds)?, k)
    }

    /// The number of neighbours.
    pub fn k(&self) -> usize {
        self.k
    }

    /// The number of training scenes fitted on.
    pub fn train_len(&self) -> usize {
        self.train.len()
    }

    /// The per-feature scales (training standard deviations).
    pub fn scale(&self) -> EgoFeatures {
        self.scale
    }

    /// The indices (into the fitted training scenes) of the neighbours of `features` with `command`, nearest
    /// first (ties in training order).
    pub fn neighbours(&self, features: &EgoFeatures, command: DrivingCommand) -> Vec<usize> {
        let same: Vec<usize> = (0..self.train.len()).filter(|&i| self.train[i].0 == command).collect();
        let pool: Vec<usize> = if same.len() >= self.k { same } else { (0..self.train.len()).collect() };
        let distance = |i: usize| -> f64 {
            let f = &self.train[i].1;
            (0..f.len()).map(|j| ((f[j] - features[j]) / self.scale[j]).powi(2)).sum()
        };
        let mut by_distance: Vec<(f64, usize)> = pool.into_iter().map(|i| (distance(i), i)).collect();
        by_distance.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        by_distance.into_iter().take(self.k).map(|(_, i)| i).collect()
    }

    /// The plan for an observation: the pose-wise mean of its neighbours' expert plans.
    pub fn predict(&self, observation: &Observation) -> Result<Vec<[f64; 3]>, PdmError> {
        let f = Self::features(observation).ok_or(PdmError::NoCurrentFrame)?;
        let command = observation.driving_command().ok_or(PdmError::NoCurrentFrame)?;
        let near = self.neighbours(&f, command);
        let w = 1.0 / near.len() as f64;
        let mut plan = vec![[0.0f64; 3]; TRAJECTORY_POSES];
        for &i in &near {
            for (acc, p) in plan.iter_mut().zip(&self.train[i].2) {
                for (a, x) in acc.iter_mut().zip(p) {
                    *a += w * x;
                }
            }
        }
        Ok(plan)
    }
}

impl ScenePlanner for EgoKnn {
    fn name(&self) -> String {
        Self::NAME.to_string()
    }

    fn plan(&self, input: &PlanInput<'_>) -> Result<Vec<[f64; 3]>, PdmError> {
        self.predict(input.observation)
    }
}

/// The scenes of a dataset's `train` split.
pub fn train_scenes(ds: &Dataset) -> Result<Vec<Scene>, EgoKnnError> {
    let tokens = ds.scene_tokens(Some("train")).map_err(|e| EgoKnnError::Dataset(e.to_string()))?;
    tokens.into_iter().map(|t| ds.scene(t).map_err(|e| EgoKnnError::Dataset(e.to_string()))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use drivestack_scene::geom::{Point2, Pose2};
    use drivestack_scene::{EgoStatus, Frame};
    use std::collections::BTreeMap;

    /// A scene of 2 history and 8 future frames at constant `speed` (straight ahead), with `command`; its expert
    /// plan is `[speed · t, offset, 0]` (a lateral `offset` tells the scenes apart).
    fn scene(i: usize, speed: f64, command: DrivingCommand, offset: f64) -> Scene {
        let frames = (0..10)
            .map(|k| {
                let t = (k as f64 - 1.0) * 0.5;
                let y = if k >= 2 { offset } else { 0.0 };
                Frame {
                    token: format!("{:016x}", i * 100 + k),
                    timestamp_us: (k as i64) * 500_000,
                    ego: EgoStatus {
                        pose: Pose2::new(speed * t, y, 0.0),
                        velocity: Point2::new(speed, 0.0),
                        acceleration: Point2::default(),
                        driving_command: command,
                    },
                    agents: Vec::new(),
                    traffic_lights: Vec::new(),
                    roadblock_ids: Vec::new(),
                    images: BTreeMap::new(),
                    teacher_images: BTreeMap::new(),
                }
            })
            .collect();
        Scene {
            token: format!("{:016x}", i * 100 + 1),
            log_name: "log".into(),
            map_name: "map".into(),
            num_history_frames: 2,
            num_future_frames: 8,
            frames,
            cameras: Vec::new(),
            situations: Vec::new(),
        }
    }

    #[test]
    fn ego_knn_is_the_mean_plan_of_the_nearest_scenes_with_the_same_command() {
        use DrivingCommand::{Left, Straight};
        // Straight scenes at 1, 2, 3, 10 m/s and a left one at 2.1 m/s (nearest in speed, other command).
        let train = vec![
            scene(0, 1.0, Straight, 0.1),
            scene(1, 2.0, Straight, 0.2),
            scene(2, 3.0, Straight, 0.3),
            scene(3, 10.0, Straight, 0.4),
            scene(4, 2.1, Left, 0.5),
        ];
        let knn = EgoKnn::fit(&train, 2).expect("fit");
        assert_eq!((knn.k(), knn.train_len()), (2, 5));
        // At 2.2 m/s going straight: the 2 and 3 m/s scenes (the left one is not a candidate).
        let query = scene(9, 2.2, Straight, 0.0).observation();
        let f = EgoKnn::features(&query).expect("current frame");
        assert_eq!(knn.neighbours(&f, Straight), vec![1, 2]);
        let plan = knn.predict(&query).expect("plan");
        assert_eq!(plan.len(), 8);
        for (k, p) in plan.iter().enumerate() {
            let t = 0.5 * (k + 1) as f64;
            assert!((p[0] - 2.5 * t).abs() < 1e-9, "pose {k}: {p:?}");
            assert!((p[1] - 0.25).abs() < 1e-9 && p[2].abs() < 1e-12, "pose {k}: {p:?}");
        }
        // Fewer than k scenes turn left: all scenes are candidates, the left one (2.1 m/s) and the 2 m/s one nearest.
        let left = scene(9, 2.08, Left, 0.0).observation();
        assert_eq!(knn.neighbours(&EgoKnn::features(&left).unwrap(), Left), vec![4, 1]);
        // Through the planner trait, from the observation alone.
        let planner = Baseline::EgoKnn.planner(&train, 2).expect("fit");
        assert!(!planner.requires_scene());
        assert_eq!(planner.name(), "ego-knn");
    }

    #[test]
    fn ego_knn_needs_training_scenes_and_neighbours() {
        assert_eq!(EgoKnn::fit(&[], 5).unwrap_err(), EgoKnnError::NoTrainingScenes);
        assert!(EgoKnnError::NoTrainingScenes.to_string().contains("train split"));
        let mut short = scene(0, 1.0, DrivingCommand::Straight, 0.0);
        short.frames.truncate(5);
        assert_eq!(EgoKnn::fit(&[short], 5).unwrap_err(), EgoKnnError::NoTrainingScenes);
        assert_eq!(EgoKnn::fit(&[scene(0, 1.0, DrivingCommand::Straight, 0.0)], 0).unwrap_err(), EgoKnnError::ZeroK);
    }

    #[test]
    fn only_the_expert_requires_the_scene() {
        for b in Baseline::ALL {
            let p = b.planner(&[scene(0, 1.0, DrivingCommand::Straight, 0.0)], 1).expect("planner");
            assert_eq!(p.requires_scene(), b == Baseline::Expert, "{b:?}");
            assert_eq!(p.name(), b.cli_name());
        }
    }
}
