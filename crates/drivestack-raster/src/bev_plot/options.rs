//! What a BEV plot shows and how large it is.

use super::style::BevStyle;
use crate::color::Color;
use drivestack_scene::Trajectory;

/// The part of the ego frame a BEV plot shows, in metres from the current rear axle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BevExtent {
    pub forward_m: f64,
    pub backward_m: f64,
    pub left_m: f64,
    pub right_m: f64,
}

impl BevExtent {
    /// `half` metres in every direction.
    pub fn square(half: f64) -> Self {
        Self { forward_m: half, backward_m: half, left_m: half, right_m: half }
    }
}

impl Default for BevExtent {
    /// ±40 m.
    fn default() -> Self {
        Self::square(40.0)
    }
}

/// Options of [`super::render_scene_bev`].
#[derive(Debug, Clone, PartialEq)]
pub struct BevPlotOptions {
    /// The area shown (default ±40 m).
    pub extent: BevExtent,
    /// Metres per pixel (default 0.1, so ±40 m is 800 × 800 pixels).
    pub metres_per_pixel: f64,
    /// Draw the legend panel right of the view.
    pub legend: bool,
    /// Width of the legend panel in pixels; labels longer than it are cut.
    pub legend_width_px: u32,
    /// Draw the header (scene token, driving command, ego speed, situations) above the view.
    pub header: bool,
    /// Integer scale of the 8-pixel font in the header and legend.
    pub text_scale: u32,
    /// Draw lane polygon outlines.
    pub lane_outlines: bool,
    /// Draw lane-connector baselines (faint).
    pub lane_connectors: bool,
    /// Draw an arrow from each moving agent's centre to where its velocity takes it in one second (agents slower
    /// than 0.5 m/s get none).
    pub velocity_arrows: bool,
    /// Draw the ego history (the poses of the history frames).
    pub ego_history: bool,
    /// Draw the expert future (the poses of the future frames).
    pub expert_future: bool,
    /// Draw a 10 m scale bar in the view's lower-left corner.
    pub scale_bar: bool,
    /// Extra trajectories `(label, ego-local trajectory, colour)` drawn over the expert's, in order (e.g. model
    /// candidates coloured by [`crate::score_color`]). Each label becomes a legend entry.
    pub trajectories: Vec<(String, Trajectory, Color)>,
    pub style: BevStyle,
}

impl Default for BevPlotOptions {
    fn default() -> Self {
        Self {
            extent: BevExtent::default(),
            metres_per_pixel: 0.1,
            legend: true,
            legend_width_px: 320,
            header: true,
            text_scale: 2,
            lane_outlines: true,
            lane_connectors: true,
            velocity_arrows: false,
            ego_history: true,
            expert_future: true,
            scale_bar: true,
            trajectories: Vec::new(),
            style: BevStyle::default(),
        }
    }
}
