//! Plots over camera images: a trajectory projected onto the ground, and an attention heat map.

use crate::canvas::Canvas;
use crate::color::Color;
use crate::error::RasterError;
use crate::render3d::CameraView;
use drivestack_scene::{Camera, Point2, Trajectory};
use image::RgbImage;

/// Draws an ego-local trajectory (rear-axle poses on the ground, z = 0) from the ego's origin onto `image`, as
/// `camera` (the scene's calibration, fitted to the image size, no virtual offset) sees it: an anti-aliased line
/// `width_px` wide with a dot at each pose. Segments are clipped at the near plane; poses behind the camera are
/// not drawn. Returns how many poses were visible.
pub fn draw_trajectory_on_camera(
    image: &mut RgbImage,
    camera: &Camera,
    trajectory: &Trajectory,
    color: Color,
    width_px: f64,
) -> usize {
    let view = CameraView::new(camera, image.width(), image.height(), [0.0; 3]).with_planes(0.5, 1.0e4);
    let mut pts = vec![[0.0, 0.0, 0.0]];
    pts.extend(trajectory.poses.iter().filter(|p| p.is_finite()).map(|p| [p.x, p.y, 0.0]));
    let mut canvas = Canvas::from_image(std::mem::take(image));
    let mut visible = 0;
    for seg in pts.windows(2) {
        let (a, b) = (view.to_camera(seg[0]), view.to_camera(seg[1]));
        if let Some((a, b)) = crate::render3d::clip_segment(a, b, view.near) {
            let (pa, pb) = (view.project_camera(a), view.project_camera(b));
            canvas.stroke_polyline(&[Point2::new(pa.0, pa.1), Point2::new(pb.0, pb.1)], width_px, color);
        }
    }
    for p in &pts[1..] {
        if let Some((u, v, _)) = view.project(*p) {
            if u >= 0.0 && v >= 0.0 && u < canvas.width() as f64 && v < canvas.height() as f64 {
                visible += 1;
            }
            canvas.fill_circle(Point2::new(u, v), width_px * 1.2, color);
        }
    }
    *image = canvas.into_image();
    visible
}

/// The colour of a heat value in [0, 1]: dark blue → cyan → yellow → red (clamped; NaN is 0).
pub fn heat_color(v: f32) -> Color {
    let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) } as f64;
    const STOPS: [(f64, Color); 5] = [
        (0.0, Color::rgb(20, 20, 120)),
        (0.3, Color::rgb(0, 170, 220)),
        (0.6, Color::rgb(240, 230, 40)),
        (0.85, Color::rgb(240, 90, 20)),
        (1.0, Color::rgb(200, 0, 0)),
    ];
    for w in STOPS.windows(2) {
        if v <= w[1].0 {
            return w[0].1.lerp(w[1].1, (v - w[0].0) / (w[1].0 - w[0].0));
        }
    }
    STOPS[4].1
}

/// An attention heat map over a camera image: `weights` is a `grid_w × grid_h` row-major grid (e.g. one weight
/// per vision token), min–max normalised, bilinearly upsampled to the image and blended with opacity
/// `alpha × (0.25 + 0.75 v)`, so that hot places stand out and cold ones stay visible.
pub fn attention_overlay(
    image: &RgbImage,
    weights: &[f32],
    grid_w: usize,
    grid_h: usize,
    alpha: f32,
) -> Result<RgbImage, RasterError> {
    if grid_w == 0 || grid_h == 0 || weights.len() != grid_w * grid_h {
        return Err(RasterError::Shape { what: "attention grid", expected: grid_w * grid_h, got: weights.len() });
    }
    let finite = weights.iter().copied().filter(|v| v.is_finite());
    let lo = finite.clone().fold(f32::INFINITY, f32::min);
    let hi = finite.fold(f32::NEG_INFINITY, f32::max);
    let span = if hi > lo { hi - lo } else { 1.0 };
    let norm = |v: f32| if v.is_finite() && lo.is_finite() { (v - lo) / span } else { 0.0 };
    let (w, h) = image.dimensions();
    let mut out = image.clone();
    let a = alpha.clamp(0.0, 1.0);
    for (x, y, px) in out.enumerate_pixels_mut() {
        // Sample position in grid cells (cell centres at k + 0.5).
        let gx = ((x as f32 + 0.5) / w as f32 * grid_w as f32 - 0.5).clamp(0.0, (grid_w - 1) as f32);
        let gy = ((y as f32 + 0.5) / h as f32 * grid_h as f32 - 0.5).clamp(0.0, (grid_h - 1) as f32);
        let (x0, y0) = (gx.floor() as usize, gy.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(grid_w - 1), (y0 + 1).min(grid_h - 1));
        let (tx, ty) = (gx - x0 as f32, gy - y0 as f32);
        let g = |i: usize, j: usize| norm(weights[j * grid_w + i]);
        let v = (g(x0, y0) * (1.0 - tx) + g(x1, y0) * tx) * (1.0 - ty) + (g(x0, y1) * (1.0 - tx) + g(x1, y1) * tx) * ty;
        let c = heat_color(v);
        let k = a * (0.25 + 0.75 * v);
        let mix = |d: u8, s: u8| (d as f32 + (s as f32 - d as f32) * k).round() as u8;
        px.0 = [mix(px.0[0], c.r), mix(px.0[1], c.g), mix(px.0[2], c.b)];
    }
    Ok(out)
}
