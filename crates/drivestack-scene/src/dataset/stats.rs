//! `dataset stats`: what a dataset holds, by split, driving command, situation, speed and agent kind.

use super::reader::Dataset;
use super::Result;
use crate::agent::AgentKind;
use crate::scene::{DrivingCommand, Situation};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

/// Width of an ego-speed bin, m/s.
pub const SPEED_BIN_MPS: f64 = 2.0;
/// Speeds at or above this fall in the last, open bin.
pub const SPEED_TOP_MPS: f64 = 20.0;

/// Summary statistics of a dataset. `Display` prints readable tables; `Serialize` gives the `--json` form.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DatasetStats {
    pub logs: usize,
    pub scenes: usize,
    pub maps: usize,
    /// Logs of each split.
    pub logs_per_split: BTreeMap<String, usize>,
    /// Scenes of each split.
    pub scenes_per_split: BTreeMap<String, usize>,
    /// Scenes by the current frame's driving command (every command appears, in `DrivingCommand::ALL` order
    /// of names: a `BTreeMap`, so sorted by name).
    pub scenes_per_command: BTreeMap<String, usize>,
    /// Scenes tagged with each situation (every situation appears; a scene may carry several).
    pub situations: BTreeMap<String, usize>,
    /// Current-frame ego speed, 2 m/s bins from 0 to 20 m/s and one open bin above.
    pub ego_speed_histogram: Vec<SpeedBin>,
    /// Agents in the current frame per scene, by kind (every kind appears) and `"all"`.
    pub agents_per_scene: BTreeMap<String, AgentCount>,
    /// Mean time from the first to the last frame of a scene, seconds.
    pub mean_scene_duration_s: f64,
    /// Frames summed over scenes.
    pub frames: usize,
    /// Image files referenced by frames (counted once per scene and camera).
    pub images: usize,
}

/// One bin of the speed histogram: `lo ≤ v < hi` (`hi` is `None` for the last bin).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SpeedBin {
    pub lo: f64,
    pub hi: Option<f64>,
    pub count: usize,
}

/// Agents per scene of one kind.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct AgentCount {
    pub mean: f64,
    pub max: usize,
}

/// Reads every scene of the dataset in `dir` (streaming, one file at a time) and summarises it. Stops at the
/// first unreadable scene (run [`super::check`] to list every problem).
pub fn stats(dir: impl AsRef<Path>) -> Result<DatasetStats> {
    let ds = Dataset::open(dir)?;
    let m = ds.manifest();
    let mut logs_per_split: BTreeMap<String, usize> = m.splits.keys().map(|s| (s.clone(), 0)).collect();
    for log in m.logs.values() {
        *logs_per_split.entry(log.split.clone()).or_default() += 1;
    }
    let mut scenes_per_split: BTreeMap<String, usize> = m.splits.keys().map(|s| (s.clone(), 0)).collect();
    let mut scenes_per_command: BTreeMap<String, usize> =
        DrivingCommand::ALL.iter().map(|c| (c.name().to_string(), 0)).collect();
    let mut situations: BTreeMap<String, usize> = Situation::ALL.iter().map(|s| (s.name().to_string(), 0)).collect();
    let bins = (SPEED_TOP_MPS / SPEED_BIN_MPS).round() as usize;
    let mut hist = vec![0usize; bins + 1];
    let mut agent_sum: BTreeMap<AgentKind, (usize, usize)> = AgentKind::ALL.iter().map(|k| (*k, (0, 0))).collect();
    let mut all_agents = (0usize, 0usize);
    let (mut scenes, mut frames, mut images) = (0usize, 0usize, 0usize);
    let mut duration_sum = 0.0;
    for scene in ds.scenes(None) {
        let scene = scene?;
        scenes += 1;
        frames += scene.frames.len();
        images += scene.frames.iter().map(|f| f.images.len()).sum::<usize>();
        if let Some(log) = m.logs.get(&scene.log_name) {
            *scenes_per_split.entry(log.split.clone()).or_default() += 1;
        }
        if let (Some(a), Some(b)) = (scene.frames.first(), scene.frames.last()) {
            duration_sum += (b.timestamp_us as f64 - a.timestamp_us as f64) / 1e6;
        }
        for s in &scene.situations {
            *situations.entry(s.name().to_string()).or_default() += 1;
        }
        let Some(cur) = scene.frames.get(scene.current_index()) else { continue };
        *scenes_per_command.entry(cur.ego.driving_command.name().to_string()).or_default() += 1;
        let v = cur.ego.velocity.norm();
        let bin = if v.is_finite() { ((v / SPEED_BIN_MPS).floor().max(0.0) as usize).min(bins) } else { bins };
        hist[bin] += 1;
        let mut per_kind: BTreeMap<AgentKind, usize> = BTreeMap::new();
        for a in &cur.agents {
            *per_kind.entry(a.kind).or_default() += 1;
        }
        for (k, (sum, max)) in agent_sum.iter_mut() {
            let n = per_kind.get(k).copied().unwrap_or(0);
            *sum += n;
            *max = (*max).max(n);
        }
        all_agents.0 += cur.agents.len();
        all_agents.1 = all_agents.1.max(cur.agents.len());
    }
    let mean = |sum: usize| if scenes == 0 { 0.0 } else { sum as f64 / scenes as f64 };
    let mut agents_per_scene: BTreeMap<String, AgentCount> =
        agent_sum.iter().map(|(k, &(s, mx))| (k.name().to_string(), AgentCount { mean: mean(s), max: mx })).collect();
    agents_per_scene.insert("all".into(), AgentCount { mean: mean(all_agents.0), max: all_agents.1 });
    let ego_speed_histogram = hist
        .iter()
        .enumerate()
        .map(|(i, &count)| SpeedBin {
            lo: i as f64 * SPEED_BIN_MPS,
            hi: (i < bins).then(|| (i + 1) as f64 * SPEED_BIN_MPS),
            count,
        })
        .collect();
    Ok(DatasetStats {
        logs: m.logs.len(),
        scenes,
        maps: m.maps.len(),
        logs_per_split,
        scenes_per_split,
        scenes_per_command,
        situations,
        ego_speed_histogram,
        agents_per_scene,
        mean_scene_duration_s: if scenes == 0 { 0.0 } else { duration_sum / scenes as f64 },
        frames,
        images,
    })
}

impl fmt::Display for DatasetStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} logs, {} scenes, {} maps, {} frames, {} images; mean scene duration {:.2} s",
            self.logs, self.scenes, self.maps, self.frames, self.images, self.mean_scene_duration_s
        )?;
        let pct = |n: usize| if self.scenes == 0 { 0.0 } else { 100.0 * n as f64 / self.scenes as f64 };
        writeln!(f, "\n{:<22} {:>8} {:>8}", "split", "logs", "scenes")?;
        for (s, n) in &self.scenes_per_split {
            writeln!(f, "{:<22} {:>8} {:>8}", s, self.logs_per_split.get(s).copied().unwrap_or(0), n)?;
        }
        writeln!(f, "\n{:<22} {:>8} {:>7}", "driving command", "scenes", "%")?;
        for (c, n) in &self.scenes_per_command {
            writeln!(f, "{:<22} {:>8} {:>6.1}%", c, n, pct(*n))?;
        }
        writeln!(f, "\n{:<22} {:>8} {:>7}", "situation", "scenes", "%")?;
        for (s, n) in &self.situations {
            writeln!(f, "{:<22} {:>8} {:>6.1}%", s, n, pct(*n))?;
        }
        writeln!(f, "\n{:<22} {:>8} {:>7}", "ego speed (m/s)", "scenes", "%")?;
        for b in &self.ego_speed_histogram {
            let label = match b.hi {
                Some(hi) => format!("[{:.0}, {:.0})", b.lo, hi),
                None => format!("≥ {:.0}", b.lo),
            };
            writeln!(f, "{:<22} {:>8} {:>6.1}%", label, b.count, pct(b.count))?;
        }
        writeln!(f, "\n{:<22} {:>8} {:>8}", "agents per scene", "mean", "max")?;
        for (k, a) in &self.agents_per_scene {
            writeln!(f, "{:<22} {:>8.2} {:>8}", k, a.mean, a.max)?;
        }
        Ok(())
    }
}
