//! Bird's-eye-view plots of scenes for people: map layers, lights, agents, the ego with its history and the
//! expert future, extra trajectories, a legend panel and a header.
//!
//! Everything is drawn in the current frame's ego frame (rear axle at the origin, x forward = up in the image,
//! y left = left). Map objects whose bounds miss the view are culled before they are transformed.

mod header;
mod layout;
mod legend;
mod map_layers;
mod options;
mod painter;
mod scene_layers;
mod style;

pub use header::header_lines;
pub use layout::{BevLayout, MAX_TEXT_SCALE, MAX_VIEW_PX};
pub use legend::{LegendEntry, Swatch};
pub use options::{BevExtent, BevPlotOptions};
pub use style::BevStyle;

use crate::canvas::Canvas;
use drivestack_scene::{Map, Pose2, Scene};
use image::RgbImage;
use painter::Painter;

/// A rendered BEV plot with the legend entries it shows.
#[derive(Debug, Clone)]
pub struct BevPlot {
    pub image: RgbImage,
    /// Every colour the view used, in drawing order (also drawn in the legend panel when it is on).
    pub legend: Vec<LegendEntry>,
    pub layout: BevLayout,
}

/// Renders `scene` over `map` as an ego-centred BEV plot (see the module docs and [`BevPlotOptions`]).
/// The image is [`BevLayout::new`]`(opts)` sized. A scene without a current frame renders the map around the
/// global origin with a header that says so.
pub fn render_scene_bev(scene: &Scene, map: &Map, opts: &BevPlotOptions) -> RgbImage {
    render_scene_bev_plot(scene, map, opts).image
}

/// Like [`render_scene_bev`], also returning the legend entries and the layout (for callers that annotate the
/// picture further or check what it shows).
pub fn render_scene_bev_plot(scene: &Scene, map: &Map, opts: &BevPlotOptions) -> BevPlot {
    let layout = BevLayout::new(opts);
    let style = &opts.style;
    let current = scene.frames.get(scene.current_index());
    let origin = current.map(|f| f.ego.pose).filter(|p| p.is_finite()).unwrap_or(Pose2::IDENTITY);
    let mut p = Painter::new(&layout, style, origin);
    map_layers::draw_map(&mut p, map, opts);
    if let Some(frame) = current {
        scene_layers::draw_lights(&mut p, map, frame);
        scene_layers::draw_agents(&mut p, frame, opts.velocity_arrows);
        scene_layers::draw_ego(&mut p);
        if opts.ego_history {
            let history = scene.history_trajectory();
            scene_layers::draw_trajectory(&mut p, &history, false, style.ego_history, "ego history");
        }
        if opts.expert_future {
            let future = scene.future_trajectory();
            scene_layers::draw_trajectory(&mut p, &future, true, style.expert_future, "expert future");
        }
    }
    for (label, t, color) in &opts.trajectories {
        scene_layers::draw_trajectory(&mut p, t, true, *color, label);
    }
    let scale = layout.text_scale;
    if opts.scale_bar {
        scene_layers::draw_scale_bar(&mut p, scale);
    }
    let entries = p.legend.clone().into_entries();
    let view = p.canvas.into_image();

    let mut canvas = Canvas::new(layout.width, layout.height, style.panel);
    canvas.blit(&view, 0, layout.header_height as i64);
    if opts.header {
        header::draw_header(&mut canvas, layout.header_height, scene, style, scale);
    }
    if opts.legend && layout.legend_width > 0 {
        let rect = (
            layout.view_width as i64,
            layout.header_height as i64,
            layout.legend_width as i64,
            layout.view_height as i64,
        );
        legend::draw_legend(&mut canvas, rect, &entries, style, scale);
    }
    BevPlot { image: canvas.into_image(), legend: entries, layout }
}
