//! # drivestack-raster
//!
//! Pictures of scenes. This first version holds the 2-D drawing layer and the BEV plot; the software 3-D
//! rasterizer (teacher renders, photo-style camera images, BEV semantic rasters) will join it as further modules
//! on top of the same [`canvas`].
//!
//! - [`canvas`]: [`Canvas`], an RGB image with anti-aliased scanline fills of polygons with holes (even-odd or
//!   non-zero rule), thick and dashed polylines, circles, arrows, rectangles, all alpha-blended ([`Color`]).
//! - [`text`]: font8x8 bitmap text at integer scales ([`draw_text`], [`text_size`], [`wrap_text`]).
//! - [`bev_plot`]: [`render_scene_bev`] — an ego-centred bird's-eye view of a [`drivestack_scene::Scene`] over
//!   its [`drivestack_scene::Map`] with a legend panel and a header, configured by [`BevPlotOptions`].
//! - [`grid()`]: contact sheets of several images.
//! - [`save_png`]: atomic PNG writing (temporary file, fsync, rename); [`encode_png`] for bytes.
//!
//! ```no_run
//! use drivestack_raster::{render_scene_bev, save_png, score_color, BevPlotOptions};
//! # fn demo(scene: &drivestack_scene::Scene, map: &drivestack_scene::Map, candidate: drivestack_scene::Trajectory)
//! # -> Result<(), drivestack_raster::RasterError> {
//! let mut opts = BevPlotOptions::default(); // ±40 m at 0.1 m/px, legend and header on
//! opts.trajectories.push(("candidate 0.87".into(), candidate, score_color(0.87)));
//! let image = render_scene_bev(scene, map, &opts);
//! save_png("scene.png", &image)?;
//! # Ok(()) }
//! ```
//!
//! Pixel coordinates throughout are `f64` with pixel `(i, j)` covering `[i, i+1) × [j, j+1)`; y grows down.

// `!(x > 0.0)` is used on purpose throughout: it rejects NaN along with non-positive values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bev_plot;
pub mod bev_raster;
pub mod camera_plot;
pub mod canvas;
mod color;
mod error;
pub mod grid;
mod jpeg;
pub mod photo;
mod png;
mod render;
pub mod render3d;
pub mod synthetic;
pub mod teacher;
pub mod text;

pub use bev_plot::{render_scene_bev, render_scene_bev_plot, BevExtent, BevLayout, BevPlot, BevPlotOptions, BevStyle};
pub use camera_plot::{attention_overlay, draw_trajectory_on_camera, heat_color};
pub use canvas::{Canvas, FillRule};
pub use color::{score_color, Color};
pub use error::RasterError;
pub use grid::grid;
pub use jpeg::{encode_jpeg, DEFAULT_JPEG_QUALITY};
pub use photo::{PhotoScene, PhotoStyle, Weather};
pub use png::{encode_png, save_png};
pub use render::{render_camera, render_cameras, CameraRenderer, CameraStyle, RAP_SIZE};
pub use teacher::{TeacherScene, TeacherStyle};
pub use text::{draw_text, text_size, wrap_text};
