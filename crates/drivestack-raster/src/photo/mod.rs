//! The photo style: camera images of synthetic scenes that look like photographs rather than like the teacher
//! render — same scene, another domain (the gap that Render-Teacher Alignment closes).
//!
//! The scene is rasterized once into a material buffer (per pixel: material, face lighting, instance) with the
//! same rasterizer and z-buffer as the teacher, then a shading pass turns materials into colours: a sky gradient
//! with clouds, terrain, asphalt, sidewalk and marking textures from world-anchored value noise, painted lane
//! markings (dashed dividers, double yellow medians, stop lines, zebra crosswalks), curbs, vehicles as shaded
//! bodies with a glass cabin, wheels and lamps, pedestrians with legs, torso and head, traffic-light poles whose
//! lamp of the current state is lit, contact shadows; then fog, sun glare, exposure, white balance, vignetting, a
//! slight optical blur and sensor noise. A [`Weather`] drawn from the seed sets time of day, exposure, glare,
//! fog and noise; the same seed gives the same bytes.

mod geometry;
mod noise;
mod shade;

pub use shade::{Material, TimeOfDay, Weather};

use crate::render3d::{CameraView, DrawList, Rasterizer};
use drivestack_scene::{Map, Scene};
use geometry::Prim3;
use image::RgbImage;

/// Options of the photo style.
#[derive(Debug, Clone, PartialEq)]
pub struct PhotoStyle {
    /// Far plane, metres: nothing farther is drawn (fog and the horizon take over).
    pub far_m: f64,
    /// Map objects farther than this from the ego are not extracted, metres.
    pub map_radius_m: f64,
    /// A fixed look; `None` draws one from the seed.
    pub weather: Option<Weather>,
    /// Lane divider dash and gap lengths, metres.
    pub dash_m: f64,
    pub gap_m: f64,
    /// Painted line width, metres.
    pub marking_width_m: f64,
    /// Curb height, metres.
    pub curb_height_m: f64,
}

impl Default for PhotoStyle {
    fn default() -> Self {
        PhotoStyle {
            far_m: 250.0,
            map_radius_m: 200.0,
            weather: None,
            dash_m: 3.0,
            gap_m: 6.0,
            marking_width_m: 0.15,
            curb_height_m: 0.15,
        }
    }
}

/// One frame's scene for the photo style: ego-frame primitives and the weather.
#[derive(Debug, Clone)]
pub struct PhotoScene {
    prims: Vec<Prim3>,
    pub weather: Weather,
    seed: u64,
    /// The ego pose (global), to anchor ground textures in the world.
    ego: drivestack_scene::Pose2,
}

impl PhotoScene {
    /// Extracts the current frame of `scene` over `map`; `seed` draws the weather unless the style fixes it.
    pub fn new(scene: &Scene, map: &Map, style: &PhotoStyle, seed: u64) -> Self {
        let ego = scene.frames.get(scene.current_index()).map(|f| f.ego.pose).unwrap_or_default();
        let weather = style.weather.clone().unwrap_or_else(|| Weather::sample(seed));
        let sun = weather.sun_direction_ego(ego.heading);
        let prims = geometry::build(scene, map, style, sun);
        PhotoScene { prims, weather, seed, ego }
    }

    /// Renders one camera into `image` (its size fixes the view's size).
    pub fn render(&self, view: &CameraView, list: &mut DrawList, raster: &mut Rasterizer, image: &mut RgbImage) {
        list.clear();
        for p in &self.prims {
            p.draw(view, list);
        }
        raster.antialias = false;
        let shader = shade::Shader::new(view, &self.weather, self.ego, self.seed);
        raster.render_with(list, image, crate::color::Color::BLACK, |band| shader.shade_band(band));
        shade::finish(image, &self.weather, self.seed ^ view_hash(view));
    }
}

/// A per-camera hash so that sensor noise differs between cameras of one frame.
fn view_hash(view: &CameraView) -> u64 {
    let r = view.camera_to_ego.rotation;
    let t = view.camera_to_ego.translation;
    let mut h = 0u64;
    for v in [r[0][2], r[1][2], r[2][2], t[0], t[1], t[2]] {
        h = noise::hash3(h as i64, (v * 1.0e6).round() as i64, 7, 11);
    }
    h
}
