//! Expert trajectories from a dataset split: what fitting and evaluation read.

use drivestack_scene::dataset::{Dataset, DatasetError};
use drivestack_scene::Trajectory;

/// The expert future (8 ego-local poses) of every scene of `split` (all scenes with `None`), with its scene
/// token, in the dataset's scene order.
pub fn expert_trajectories(dataset: &Dataset, split: Option<&str>) -> Result<Vec<(String, Trajectory)>, DatasetError> {
    dataset.scenes(split).map(|s| s.map(|s| (s.token.clone(), s.future_trajectory()))).collect()
}
