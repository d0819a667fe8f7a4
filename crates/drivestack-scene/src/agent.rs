//! Traffic participants and objects, in NAVSIM's classes.

use crate::geom::{OrientedBox, Point2, Pose2};
use serde::{Deserialize, Serialize};

/// Object class, as OpenScene's `gt_names`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentKind {
    Vehicle,
    Pedestrian,
    Bicycle,
    TrafficCone,
    Barrier,
    CzoneSign,
    GenericObject,
}

impl AgentKind {
    pub const ALL: [AgentKind; 7] = [
        AgentKind::Vehicle,
        AgentKind::Pedestrian,
        AgentKind::Bicycle,
        AgentKind::TrafficCone,
        AgentKind::Barrier,
        AgentKind::CzoneSign,
        AgentKind::GenericObject,
    ];
    /// OpenScene's name (`gt_names`).
    pub fn name(self) -> &'static str {
        match self {
            AgentKind::Vehicle => "vehicle",
            AgentKind::Pedestrian => "pedestrian",
            AgentKind::Bicycle => "bicycle",
            AgentKind::TrafficCone => "traffic_cone",
            AgentKind::Barrier => "barrier",
            AgentKind::CzoneSign => "czone_sign",
            AgentKind::GenericObject => "generic_object",
        }
    }
    /// Whether nuPlan treats it as a moving agent (vehicle, pedestrian, bicycle) rather than a static object.
    pub fn is_dynamic(self) -> bool {
        matches!(self, AgentKind::Vehicle | AgentKind::Pedestrian | AgentKind::Bicycle)
    }
}

/// One object in one frame, in the global frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Agent {
    /// Stable over the log (OpenScene's `track_token`).
    pub track_token: String,
    pub kind: AgentKind,
    /// Box centre pose, global frame.
    pub pose: Pose2,
    pub length: f64,
    pub width: f64,
    pub height: f64,
    /// Velocity in the global frame, m/s.
    pub velocity: Point2,
}

impl Agent {
    pub fn oriented_box(&self) -> OrientedBox {
        OrientedBox::new(self.pose, self.length, self.width)
    }
    pub fn speed(&self) -> f64 {
        self.velocity.norm()
    }
}
