//! Summary statistics of a set of scenes: scenes per driving command, a histogram of the ego's current speed,
//! situation counts and agents per frame.

use drivestack_scene::{AgentKind, DrivingCommand, Scene, Situation};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;

/// Width of a speed-histogram bin, m/s.
pub const SPEED_BIN_MPS: f64 = 2.0;
/// Number of bins; the last one holds every faster scene.
pub const SPEED_BINS: usize = 9;

/// What [`summarize`] counts.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct WorldStats {
    pub scenes: usize,
    /// Scenes per driving command of the current frame.
    pub commands: BTreeMap<DrivingCommand, usize>,
    /// Scenes per bin of the current ego speed: bin `i` holds [2i, 2i + 2) m/s, the last bin everything above.
    pub speed_histogram: Vec<usize>,
    /// Scenes tagged with each situation.
    pub situations: BTreeMap<Situation, usize>,
    /// Mean number of agents of each kind in a current frame.
    pub agents_per_frame: BTreeMap<AgentKind, f64>,
}

/// Counts commands, speeds, situations and agents over `scenes`.
pub fn summarize<'a>(scenes: impl IntoIterator<Item = &'a Scene>) -> WorldStats {
    let mut st = WorldStats { speed_histogram: vec![0; SPEED_BINS], ..WorldStats::default() };
    for c in DrivingCommand::ALL {
        st.commands.insert(c, 0);
    }
    for s in Situation::ALL {
        st.situations.insert(s, 0);
    }
    let mut agents: BTreeMap<AgentKind, usize> = BTreeMap::new();
    for scene in scenes {
        if scene.frames.is_empty() {
            continue;
        }
        st.scenes += 1;
        let f = scene.current_frame();
        *st.commands.entry(f.ego.driving_command).or_default() += 1;
        let v = f.ego.velocity.norm();
        let bin = ((v / SPEED_BIN_MPS).floor().max(0.0) as usize).min(SPEED_BINS - 1);
        st.speed_histogram[bin] += 1;
        for s in &scene.situations {
            *st.situations.entry(*s).or_default() += 1;
        }
        for a in &f.agents {
            *agents.entry(a.kind).or_default() += 1;
        }
    }
    for k in AgentKind::ALL {
        let n = agents.get(&k).copied().unwrap_or(0);
        st.agents_per_frame.insert(k, if st.scenes > 0 { n as f64 / st.scenes as f64 } else { 0.0 });
    }
    st
}

impl fmt::Display for WorldStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let pct = |n: usize| if self.scenes > 0 { 100.0 * n as f64 / self.scenes as f64 } else { 0.0 };
        writeln!(f, "scenes: {}", self.scenes)?;
        writeln!(f, "{:<22} {:>8} {:>7}", "driving command", "scenes", "%")?;
        for (c, n) in &self.commands {
            writeln!(f, "  {:<20} {:>8} {:>6.1}%", c.name(), n, pct(*n))?;
        }
        writeln!(f, "{:<22} {:>8} {:>7}", "situation", "scenes", "%")?;
        for (s, n) in &self.situations {
            writeln!(f, "  {:<20} {:>8} {:>6.1}%", s.name(), n, pct(*n))?;
        }
        writeln!(f, "{:<22} {:>8} {:>7}", "ego speed (m/s)", "scenes", "%")?;
        for (i, n) in self.speed_histogram.iter().enumerate() {
            let lo = i as f64 * SPEED_BIN_MPS;
            let label = if i + 1 == self.speed_histogram.len() {
                format!("≥ {lo:.0}")
            } else {
                format!("{lo:.0} – {:.0}", lo + SPEED_BIN_MPS)
            };
            writeln!(f, "  {:<20} {:>8} {:>6.1}%", label, n, pct(*n))?;
        }
        writeln!(f, "{:<22} {:>8}", "agents per frame", "mean")?;
        for (k, m) in &self.agents_per_frame {
            writeln!(f, "  {:<20} {:>8.1}", k.name(), m)?;
        }
        Ok(())
    }
}
