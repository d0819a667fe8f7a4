//! The colours and line widths of the BEV plot, in one place so that every picture of the project looks alike.

use crate::color::Color;
use drivestack_scene::{AgentKind, LightState};

/// Colours of a BEV plot. [`BevStyle::default`] is the house palette; every field may be changed.
#[derive(Debug, Clone, PartialEq)]
pub struct BevStyle {
    pub background: Color,
    pub walkway: Color,
    pub carpark: Color,
    /// Road segments, roadblocks (and roadblock connectors), generic drivable areas.
    pub drivable: Color,
    pub intersection: Color,
    /// The light stripes of crosswalks; the dark stripes keep the colour below.
    pub crosswalk_stripe: Color,
    pub lane_outline: Color,
    pub lane_connector: Color,
    pub lane_divider: Color,
    pub median: Color,
    pub road_edge: Color,
    pub stop_line: Color,
    pub light_red: Color,
    pub light_yellow: Color,
    pub light_green: Color,
    pub vehicle: Color,
    pub pedestrian: Color,
    pub bicycle: Color,
    /// Traffic cones, barriers, construction-zone signs and generic objects.
    pub static_object: Color,
    /// The dark line of agent boxes and the heading tick.
    pub box_outline: Color,
    pub ego: Color,
    pub ego_history: Color,
    pub expert_future: Color,
    pub text: Color,
    pub panel: Color,
    pub panel_border: Color,
}

impl Default for BevStyle {
    fn default() -> Self {
        Self {
            background: Color::rgb(240, 240, 236),
            walkway: Color::rgb(216, 208, 192),
            carpark: Color::rgb(198, 196, 204),
            drivable: Color::rgb(180, 182, 186),
            intersection: Color::rgb(166, 168, 178),
            crosswalk_stripe: Color::rgb(248, 248, 248),
            lane_outline: Color::rgba(110, 112, 120, 150),
            lane_connector: Color::rgba(70, 100, 170, 110),
            lane_divider: Color::rgb(255, 255, 255),
            median: Color::rgb(232, 172, 16),
            road_edge: Color::rgb(64, 64, 70),
            stop_line: Color::rgb(252, 252, 252),
            light_red: Color::rgb(222, 28, 28),
            light_yellow: Color::rgb(250, 205, 0),
            light_green: Color::rgb(26, 168, 60),
            vehicle: Color::rgb(242, 132, 40),
            pedestrian: Color::rgb(198, 40, 170),
            bicycle: Color::rgb(0, 158, 190),
            static_object: Color::rgb(136, 98, 66),
            box_outline: Color::rgb(30, 30, 34),
            ego: Color::rgb(40, 100, 230),
            ego_history: Color::rgb(84, 84, 84),
            expert_future: Color::rgb(118, 46, 204),
            text: Color::rgb(20, 20, 20),
            panel: Color::rgb(255, 255, 255),
            panel_border: Color::rgb(160, 160, 160),
        }
    }
}

impl BevStyle {
    /// The colour and legend label of an agent class.
    pub fn agent(&self, kind: AgentKind) -> (Color, &'static str) {
        match kind {
            AgentKind::Vehicle => (self.vehicle, "vehicle"),
            AgentKind::Pedestrian => (self.pedestrian, "pedestrian"),
            AgentKind::Bicycle => (self.bicycle, "bicycle"),
            AgentKind::TrafficCone | AgentKind::Barrier | AgentKind::CzoneSign | AgentKind::GenericObject => {
                (self.static_object, "static object")
            }
        }
    }
    /// The colour and legend label of a light state.
    pub fn light(&self, state: LightState) -> (Color, &'static str) {
        match state {
            LightState::Red => (self.light_red, "red light"),
            LightState::Yellow => (self.light_yellow, "yellow light"),
            LightState::Green => (self.light_green, "green light"),
        }
    }
}
