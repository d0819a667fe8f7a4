//! Camera images of a scene: [`render_camera`] for one camera, [`CameraRenderer`] for many cameras and frames
//! with reused buffers.

use crate::photo::{PhotoScene, PhotoStyle};
use crate::render3d::{CameraView, DrawList, Rasterizer};
use crate::teacher::{TeacherScene, TeacherStyle};
use drivestack_scene::{Camera, Map, Scene};
use image::RgbImage;
use rayon::prelude::*;

/// How a camera image is drawn.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraStyle {
    /// RAP's rasterized twin (black background, flat colours, depth fade).
    Teacher(TeacherStyle),
    /// A photo-like image of a synthetic scene (textures, shading, weather); its look varies with the seed.
    Photo(PhotoStyle),
}

impl CameraStyle {
    pub fn teacher() -> Self {
        CameraStyle::Teacher(TeacherStyle::default())
    }
    pub fn photo() -> Self {
        CameraStyle::Photo(PhotoStyle::default())
    }
    /// The virtual-camera offset of this style (ego frame, metres).
    pub fn camera_offset(&self) -> [f64; 3] {
        match self {
            CameraStyle::Teacher(t) => t.virtual_offset_m,
            CameraStyle::Photo(_) => [0.0; 3],
        }
    }
}

/// RAP's render size (NAVSIM's 1920 × 1080 cameras padded to 1120 rows).
pub const RAP_SIZE: (u32, u32) = (1920, 1120);

/// Renders the current frame of `scene` over `map` as seen by `camera` (the scene's calibration, fitted to
/// `size` = (width, height) without distorting pixels). `seed` varies the photo style's look (time of day,
/// weather, noise) and is ignored by the teacher. Deterministic: the same inputs give the same bytes.
pub fn render_camera(
    scene: &Scene,
    map: &Map,
    camera: &Camera,
    style: &CameraStyle,
    size: (u32, u32),
    seed: u64,
) -> RgbImage {
    let mut r = CameraRenderer::default();
    let mut out = Vec::new();
    r.render(scene, map, std::slice::from_ref(camera), style, size, seed, &mut out);
    out.pop().unwrap_or_else(|| RgbImage::new(size.0.max(1), size.1.max(1)))
}

/// [`render_camera`] for several cameras of one frame, in parallel; images in `cameras` order.
pub fn render_cameras(
    scene: &Scene,
    map: &Map,
    cameras: &[Camera],
    style: &CameraStyle,
    size: (u32, u32),
    seed: u64,
) -> Vec<RgbImage> {
    let mut out = Vec::new();
    CameraRenderer::default().render(scene, map, cameras, style, size, seed, &mut out);
    out
}

/// Renders frames for a set of cameras, keeping draw lists, z-buffers and images between calls (what a loop
/// over many scenes should use: no allocation per frame once warm).
#[derive(Debug, Default)]
pub struct CameraRenderer {
    slots: Vec<(DrawList, Rasterizer)>,
}

impl CameraRenderer {
    /// Renders `cameras` into `out` (resized to one image per camera, each `size`; existing images of that
    /// size are reused). The scene is extracted once; cameras are projected and rasterized in parallel.
    #[allow(clippy::too_many_arguments)]
    pub fn render(
        &mut self,
        scene: &Scene,
        map: &Map,
        cameras: &[Camera],
        style: &CameraStyle,
        size: (u32, u32),
        seed: u64,
        out: &mut Vec<RgbImage>,
    ) {
        let (w, h) = (size.0.max(1), size.1.max(1));
        out.truncate(cameras.len());
        for img in out.iter_mut() {
            if img.dimensions() != (w, h) {
                *img = RgbImage::new(w, h);
            }
        }
        while out.len() < cameras.len() {
            out.push(RgbImage::new(w, h));
        }
        self.slots.resize_with(cameras.len().max(self.slots.len()), Default::default);
        let offset = style.camera_offset();
        match style {
            CameraStyle::Teacher(t) => {
                let ts = TeacherScene::new(scene, map, t);
                self.slots.par_iter_mut().zip(cameras).zip(out.par_iter_mut()).for_each(|(((list, r), cam), img)| {
                    let view = CameraView::new(cam, w, h, offset).with_planes(0.05, t.max_depth_m);
                    list.clear();
                    ts.draw(&view, t, list);
                    r.antialias = t.antialias;
                    r.render(list, img, t.background);
                });
            }
            CameraStyle::Photo(p) => {
                let ps = PhotoScene::new(scene, map, p, seed);
                self.slots.par_iter_mut().zip(cameras).zip(out.par_iter_mut()).for_each(|(((list, r), cam), img)| {
                    let view = CameraView::new(cam, w, h, offset).with_planes(0.05, p.far_m);
                    ps.render(&view, list, r, img);
                });
            }
        }
    }
}
