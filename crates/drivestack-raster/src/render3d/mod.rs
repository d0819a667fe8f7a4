//! The software 3-D rasterizer: ego-frame primitives → one camera's pixels.
//!
//! 1. [`CameraView`]: the scene's calibration ([`drivestack_scene::Camera`]) fitted to the output size, with an
//!    optional virtual-camera offset, near / far planes and frustum culling.
//! 2. [`DrawList`]: 3-D primitives (ground polygons with holes, thick polylines, flat convex markings, depth-tested
//!    faces, [`Cuboid`]s with per-face colours), clipped at the near plane in camera space (never mirrored) and
//!    projected once.
//! 3. [`Rasterizer`]: integer scanline fills into an [`image::RgbImage`] with a z-buffer (perspective-correct
//!    inverse depth), in bands of rows rendered in parallel; optional anti-aliasing.
//!
//! Ground primitives are drawn without depth test in list order (they lie on z = 0 under everything); faces and
//! cuboids are z-buffered among themselves and drawn over the ground.

mod clip;
pub(crate) use clip::clip_segment;
mod draw_list;
mod raster;
mod view;

pub use draw_list::{Cuboid, DrawList, Fade, CUBOID_FACES, MAX_SEGMENT_M};
pub(crate) use raster::Band;
pub use raster::Rasterizer;
pub use view::CameraView;

#[cfg(test)]
mod tests;
