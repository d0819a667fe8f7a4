//! The world configuration: a TOML file whose every key has a documented default.
//!
//! ```toml
//! log_duration_s = 60.0   # simulated seconds per log, after the warm-up
//! warmup_s = 20.0         # seconds simulated before the first frame, so traffic is populated
//! maps = 4                # distinct maps; log i drives on map i % maps
//! stride = 1              # frames between consecutive scenes
//! num_future_frames = 10  # future frames per scene (NAVSIM navtest: 10 = 5 s; 8 = the 4 s trajectory only)
//! expert = "pdm-closed"   # who drives the ego: "pdm-closed" or "rule-based"
//!
//! [traffic]
//! vehicles = 50
//! cyclists = 3
//! pedestrians = 36
//! parked_cars = 8
//! static_objects = 10
//!
//! [split]
//! val = 0.1
//! test = 0.2
//! stratify = 0.05          # stratified test split: each perception situation up to this share
//!
//! [events]                  # situations staged near the ego, each a rate per simulated minute
//! blocked_lane_per_min = 4.0
//! cyclist_per_min = 3.0
//! lead_braking_per_min = 4.0
//! cut_in_per_min = 4.0
//! pedestrian_step_out_per_min = 4.0
//! min_gap_s = 2.5
//! yellow_light_share = 0.15 # logs whose ego start is timed to meet a yellow at its first signal
//!
//! [filter]                  # the navtest-style scene filter (see `filter`)
//! train = false
//! val = true
//! test = true
//! cv_pdms_max = 0.8
//! metric = "epdms"          # or "pdms": judge constant velocity by PDMS v1 (no traffic-light term)
//! drop_expert_label_errors = true
//! stationary_share = 0.1
//! ```

use crate::roadnet::{MapConfig, MapConfigError};
use serde::{Deserialize, Serialize};

/// Errors of configuration parsing and validation.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("world config: {0}")]
    Parse(#[from] toml::de::Error),
    #[error("world config: [map] {0}")]
    Map(#[from] MapConfigError),
    #[error("world config: `{key}` = {value}: {why}")]
    Invalid { key: &'static str, value: String, why: &'static str },
}

/// Everything that shapes the generated world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// Simulated seconds per log after the warm-up (default 60). A log ends earlier when the ego's route runs
    /// out of map.
    pub log_duration_s: f64,
    /// Seconds simulated before the first recorded frame, so that traffic has spread over the map (default 20).
    pub warmup_s: f64,
    /// Number of distinct maps (default 4); log `i` drives on map `i % maps`.
    pub maps: usize,
    /// Frames (at 2 Hz) between the current frames of consecutive scenes (default 1, NAVSIM's densest cut).
    pub stride: usize,
    /// Radius around the ego within which agents are recorded in a frame, metres (default 70).
    pub agent_radius_m: f64,
    /// Minimum number of intersections the ego's route crosses (default 1).
    pub route_min_intersections: usize,
    /// Maximum number of intersections the ego's route crosses (default 3).
    pub route_max_intersections: usize,
    /// How much likelier the ego's route turns left at an intersection than it takes each other way out
    /// (default 2: permissive lefts across oncoming traffic are a situation the benchmark wants).
    pub route_left_weight: f64,
    /// Future frames (at 2 Hz) per scene (default 10, NAVSIM's navtest cut: t = 0.5 … 5.0 s, which gives the v1
    /// scorer its 5 s of agent futures); the expert trajectory is always the first 8 (4 s). Allowed 8..=20; 8 cuts
    /// the shorter 4 s scenes (v2 scoring only).
    pub num_future_frames: usize,
    /// Who drives the ego (default "pdm-closed"): "pdm-closed" (PDM-Closed replanning at 2 Hz within the
    /// rule-based layer's stop/go decisions, see `PdmClosedExpert`) or "rule-based" (`RuleBasedExpert` alone).
    pub expert: ExpertKind,
    /// The road-network generator's settings.
    pub map: MapConfig,
    pub traffic: TrafficConfig,
    pub split: SplitConfig,
    pub events: EventConfig,
    pub filter: FilterConfig,
}

/// Situations staged near the ego (see `events`): each kind is attempted at a rate per simulated minute while
/// no other staged event runs; an attempt that finds no fitting place (no next lane, no vehicle ahead, …) is
/// dropped. They make up the situations that only perception solves, next to the ones that arise by
/// themselves (route lane changes, unprotected lefts, yellow lights, curves).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EventConfig {
    /// A double-parked car or a construction barrier in the ego's lane 40–65 m ahead, on roads with a next
    /// lane the ego can pass in (default 4 per minute).
    pub blocked_lane_per_min: f64,
    /// A slow cyclist in the ego's rightmost lane ahead (default 3 per minute).
    pub cyclist_per_min: f64,
    /// The vehicle ahead of the ego in its lane brakes at 3.5–5 m/s² for 1.5–3 s (default 4 per minute).
    pub lead_braking_per_min: f64,
    /// A vehicle in the next lane ahead of the ego (an existing one, or one placed 72 m ahead and slower)
    /// cuts into its lane once the ego is 3–22 m behind it (default 4 per minute).
    pub cut_in_per_min: f64,
    /// A pedestrian steps onto the road 25–45 m ahead of the ego away from any crosswalk, half of them from
    /// between parked cars (default 4 per minute).
    pub pedestrian_step_out_per_min: f64,
    /// Seconds after a staged event starts before the next may start (default 2.5: places to stage are
    /// scarce, a wider gap lost most of them).
    pub min_gap_s: f64,
    /// Share of the logs whose ego starts where, driving freely, it reaches its first signal 1.5–4 s after
    /// that light turns yellow: a stop-or-go decision (default 0.15; the ego meets a yellow on its own in
    /// 1.6–3.1 % of the scenes of five 50-log worlds).
    pub yellow_light_share: f64,
}

/// The score by which the filter judges the constant-velocity plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FilterMetric {
    /// PDMS v1 (EPDMS for scenes too short for v1): NAVSIM's navtest rule. It has no traffic-light term, so a
    /// constant-velocity plan through a light that turns red scores as if the light stayed green, and the
    /// filter drops nearly every yellow-light decision.
    Pdms,
    /// EPDMS (v2) for every scene, the default: the benchmark is judged by EPDMS, whose traffic-light
    /// compliance reads each future frame's red lights, so yellow-light scenes that constant velocity would
    /// drive through on red are kept (a plan that runs a red light has not scored well).
    #[default]
    Epdms,
}

/// The navtest-style scene filter that `generate` applies (NAVSIM builds navtrain / navtest this way; see
/// `filter`). Scenes are dropped from the chosen splits; the manifest records the settings and the counts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Filter the train split (default false: training keeps every scene).
    pub train: bool,
    /// Filter the validation split (default true).
    pub val: bool,
    /// Filter the test split (default true).
    pub test: bool,
    /// Drop scenes where the constant-velocity plan scores a PDMS (EPDMS for 4 s scenes) of at least this
    /// (default 0.8, NAVSIM's threshold for near-trivial scenes).
    pub cv_pdms_max: f64,
    /// The score compared with `cv_pdms_max` (default `epdms`, which keeps the scenes where constant velocity
    /// would run a red light, so yellow-light decisions survive; `pdms`: NAVSIM's navtest rule).
    pub metric: FilterMetric,
    /// Drop scenes whose logged expert plan breaks a multiplier (NC, DAC, DDC or TLC below 1, before the
    /// human filter): a label error (default true).
    pub drop_expert_label_errors: bool,
    /// Largest share of stationary scenes (ego below 0.2 m/s) among the kept scenes of a split; a seeded
    /// choice of them is kept (default 0.1).
    pub stationary_share: f64,
}

impl Default for EventConfig {
    fn default() -> Self {
        Self {
            blocked_lane_per_min: 4.0,
            cyclist_per_min: 3.0,
            lead_braking_per_min: 4.0,
            cut_in_per_min: 4.0,
            pedestrian_step_out_per_min: 4.0,
            min_gap_s: 2.5,
            yellow_light_share: 0.15,
        }
    }
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            train: false,
            val: true,
            test: true,
            cv_pdms_max: 0.8,
            metric: FilterMetric::Epdms,
            drop_expert_label_errors: true,
            stationary_share: 0.1,
        }
    }
}

impl FilterConfig {
    /// Whether the filter applies to a split ("train", "val" or "test").
    pub fn applies_to(&self, split: &str) -> bool {
        match split {
            "train" => self.train,
            "val" => self.val,
            "test" => self.test,
            _ => false,
        }
    }
}

/// The ego's driver (the config key `expert`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExpertKind {
    /// `PdmClosedExpert`: PDM-Closed plans, the rule-based layer decides where to stop and guards the step.
    PdmClosed,
    /// `RuleBasedExpert`: IDM and rules only.
    RuleBased,
}

impl ExpertKind {
    /// The config spelling.
    pub fn name(self) -> &'static str {
        match self {
            ExpertKind::PdmClosed => "pdm-closed",
            ExpertKind::RuleBased => "rule-based",
        }
    }
}

/// Numbers of traffic participants per map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrafficConfig {
    /// Moving vehicles kept on the map (default 50): spawned at map entries when fewer remain.
    pub vehicles: usize,
    /// Cyclists kept on the map (default 3); they ride in the rightmost lane.
    pub cyclists: usize,
    /// Pedestrians (default 36): some walk sidewalks, some cross at crosswalks.
    pub pedestrians: usize,
    /// Parked cars in carparks and curbside spots (default 8).
    pub parked_cars: usize,
    /// Cones, barriers, construction-zone signs and generic objects at shoulder spots (default 10).
    pub static_objects: usize,
    /// Spread of the vehicles' desired speed as a fraction of the speed limit: each vehicle draws a factor
    /// in [1 - spread, 1] (default 0.25).
    pub speed_spread: f64,
}

/// Fractions of logs in the validation and test splits; the rest is train.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SplitConfig {
    /// Default 0.1. With three logs or more, at least one log is validation.
    pub val: f64,
    /// Default 0.2 (10 of 50 logs: about 200 scenes after the filter, so that each situation's share of the
    /// test split does not hang on one or two logs, as it did with 6). With three logs or more, at least one
    /// log is test.
    pub test: f64,
    /// Stratified test split: the test logs are picked one at a time (from the seeded shuffle), each the log
    /// that most raises the sum over the perception situations ([`drivestack_scene::Situation::PERCEPTION`]) of
    /// their shares of the picked logs' simulated scenes (before the filter), each share counted up to this
    /// target (default 0.05; 0: the seeded shuffle alone). A greedy pick: it aims at the target, it does not
    /// promise it. The situations are staged where the ego's road allows it, so they gather in a few logs of
    /// each world (each of them in 8–24 of the 50 logs of seed 1), and a test split of ten logs drawn at random
    /// had some of them in one log or none.
    pub stratify: f64,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            log_duration_s: 60.0,
            warmup_s: 20.0,
            maps: 4,
            stride: 1,
            agent_radius_m: 70.0,
            route_min_intersections: 1,
            route_max_intersections: 3,
            route_left_weight: 2.0,
            num_future_frames: drivestack_scene::scene::NUM_FUTURE_FRAMES,
            expert: ExpertKind::PdmClosed,
            map: MapConfig::default(),
            traffic: TrafficConfig::default(),
            split: SplitConfig::default(),
            events: EventConfig::default(),
            filter: FilterConfig::default(),
        }
    }
}

impl Default for TrafficConfig {
    fn default() -> Self {
        Self { vehicles: 50, cyclists: 3, pedestrians: 36, parked_cars: 8, static_objects: 10, speed_spread: 0.25 }
    }
}

impl Default for SplitConfig {
    fn default() -> Self {
        Self { val: 0.1, test: 0.2, stratify: 0.05 }
    }
}

fn invalid(key: &'static str, value: impl ToString, why: &'static str) -> ConfigError {
    ConfigError::Invalid { key, value: value.to_string(), why }
}

impl WorldConfig {
    /// Parses and validates a TOML document.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let cfg: WorldConfig = toml::from_str(text)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The configuration as TOML (what a run writes next to its outputs).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a world config always serializes")
    }

    /// Checks every value's range; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(drivestack_scene::trajectory::TRAJECTORY_POSES..=20).contains(&self.num_future_frames) {
            return Err(invalid("num_future_frames", self.num_future_frames, "must lie in [8, 20]"));
        }
        let scene_s = 0.5 * (drivestack_scene::scene::NUM_HISTORY_FRAMES + self.num_future_frames) as f64;
        if !(self.log_duration_s.is_finite() && self.log_duration_s >= scene_s && self.log_duration_s <= 3600.0) {
            return Err(invalid(
                "log_duration_s",
                self.log_duration_s,
                "must lie in [one scene (history + future frames at 0.5 s), 3600] seconds",
            ));
        }
        if !(self.warmup_s.is_finite() && (0.0..=600.0).contains(&self.warmup_s)) {
            return Err(invalid("warmup_s", self.warmup_s, "must lie in [0, 600] seconds"));
        }
        if self.maps == 0 || self.maps > 10_000 {
            return Err(invalid("maps", self.maps, "must lie in [1, 10000]"));
        }
        if self.stride == 0 || self.stride > 1000 {
            return Err(invalid("stride", self.stride, "must lie in [1, 1000]"));
        }
        if !(self.agent_radius_m.is_finite() && self.agent_radius_m > 0.0 && self.agent_radius_m <= 500.0) {
            return Err(invalid("agent_radius_m", self.agent_radius_m, "must lie in (0, 500] metres"));
        }
        if self.route_min_intersections == 0 || self.route_min_intersections > 20 {
            return Err(invalid("route_min_intersections", self.route_min_intersections, "must lie in [1, 20]"));
        }
        if self.route_max_intersections < self.route_min_intersections || self.route_max_intersections > 20 {
            return Err(invalid(
                "route_max_intersections",
                self.route_max_intersections,
                "must lie in [route_min_intersections, 20]",
            ));
        }
        if !(self.route_left_weight.is_finite() && (0.0..=20.0).contains(&self.route_left_weight)) {
            return Err(invalid("route_left_weight", self.route_left_weight, "must lie in [0, 20]"));
        }
        let t = &self.traffic;
        if t.vehicles > 500 {
            return Err(invalid("traffic.vehicles", t.vehicles, "must be at most 500"));
        }
        if t.cyclists > 100 {
            return Err(invalid("traffic.cyclists", t.cyclists, "must be at most 100"));
        }
        if t.pedestrians > 500 {
            return Err(invalid("traffic.pedestrians", t.pedestrians, "must be at most 500"));
        }
        if t.parked_cars > 500 {
            return Err(invalid("traffic.parked_cars", t.parked_cars, "must be at most 500"));
        }
        if t.static_objects > 500 {
            return Err(invalid("traffic.static_objects", t.static_objects, "must be at most 500"));
        }
        if !(t.speed_spread.is_finite() && (0.0..=0.6).contains(&t.speed_spread)) {
            return Err(invalid("traffic.speed_spread", t.speed_spread, "must lie in [0, 0.6]"));
        }
        let s = &self.split;
        for (key, v) in [("split.val", s.val), ("split.test", s.test), ("split.stratify", s.stratify)] {
            if !(v.is_finite() && (0.0..=0.5).contains(&v)) {
                return Err(invalid(key, v, "must lie in [0, 0.5]"));
            }
        }
        let e = &self.events;
        for (key, v) in [
            ("events.blocked_lane_per_min", e.blocked_lane_per_min),
            ("events.cyclist_per_min", e.cyclist_per_min),
            ("events.lead_braking_per_min", e.lead_braking_per_min),
            ("events.cut_in_per_min", e.cut_in_per_min),
            ("events.pedestrian_step_out_per_min", e.pedestrian_step_out_per_min),
        ] {
            if !(v.is_finite() && (0.0..=30.0).contains(&v)) {
                return Err(invalid(key, v, "must lie in [0, 30] events per minute"));
            }
        }
        if !(e.yellow_light_share.is_finite() && (0.0..=1.0).contains(&e.yellow_light_share)) {
            return Err(invalid("events.yellow_light_share", e.yellow_light_share, "must lie in [0, 1]"));
        }
        if !(e.min_gap_s.is_finite() && (0.0..=600.0).contains(&e.min_gap_s)) {
            return Err(invalid("events.min_gap_s", e.min_gap_s, "must lie in [0, 600] seconds"));
        }
        let f = &self.filter;
        if !(f.cv_pdms_max.is_finite() && (0.0..=1.0).contains(&f.cv_pdms_max)) {
            return Err(invalid("filter.cv_pdms_max", f.cv_pdms_max, "must lie in [0, 1]"));
        }
        if !(f.stationary_share.is_finite() && (0.0..=1.0).contains(&f.stationary_share)) {
            return Err(invalid("filter.stationary_share", f.stationary_share, "must lie in [0, 1]"));
        }
        if s.val + s.test >= 1.0 {
            return Err(invalid("split.test", s.test, "val + test must leave logs for train"));
        }
        self.map.validate()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_through_toml() {
        let cfg = WorldConfig::default();
        cfg.validate().expect("defaults are valid");
        let back = WorldConfig::from_toml(&cfg.to_toml()).expect("parses");
        assert_eq!(back, cfg);
    }

    #[test]
    fn partial_files_take_defaults_and_unknown_keys_fail() {
        let cfg = WorldConfig::from_toml("log_duration_s = 30.0\n[traffic]\nvehicles = 12\n").expect("parses");
        assert_eq!(cfg.log_duration_s, 30.0);
        assert_eq!(cfg.traffic.vehicles, 12);
        assert_eq!(cfg.traffic.pedestrians, TrafficConfig::default().pedestrians);
        assert!(WorldConfig::from_toml("log_duration = 30.0\n").is_err());
        assert!(WorldConfig::from_toml("[traffic]\ncars = 3\n").is_err());
    }

    #[test]
    fn validation_names_the_key() {
        let err = WorldConfig::from_toml("stride = 0\n").expect_err("invalid");
        assert!(err.to_string().contains("stride"), "{err}");
        let err = WorldConfig::from_toml("[split]\nval = 0.5\ntest = 0.5\n").expect_err("invalid");
        assert!(err.to_string().contains("split.test"), "{err}");
        let err = WorldConfig::from_toml("[map]\nlane_width = 9.0\n").expect_err("invalid");
        assert!(err.to_string().contains("lane_width"), "{err}");
        let err = WorldConfig::from_toml("route_min_intersections = 3\nroute_max_intersections = 2\n").expect_err("x");
        assert!(err.to_string().contains("route_max_intersections"), "{err}");
        let err = WorldConfig::from_toml("num_future_frames = 7\n").expect_err("invalid");
        assert!(err.to_string().contains("num_future_frames"), "{err}");
        // 10 future + 4 history frames need 7 s; 6 s is enough for the 8-frame cut.
        let err = WorldConfig::from_toml("log_duration_s = 6.0\n").expect_err("invalid");
        assert!(err.to_string().contains("log_duration_s"), "{err}");
        WorldConfig::from_toml("log_duration_s = 6.0\nnum_future_frames = 8\n").expect("valid");
        assert!(WorldConfig::from_toml("expert = \"human\"\n").is_err());
    }

    #[test]
    fn expert_and_horizon_defaults_follow_navtest() {
        let cfg = WorldConfig::default();
        assert_eq!((cfg.num_future_frames, cfg.expert), (10, ExpertKind::PdmClosed));
        let cfg = WorldConfig::from_toml("expert = \"rule-based\"\nnum_future_frames = 8\n").expect("valid");
        assert_eq!((cfg.num_future_frames, cfg.expert), (8, ExpertKind::RuleBased));
        assert!(cfg.to_toml().contains("expert = \"rule-based\""));
    }
}
