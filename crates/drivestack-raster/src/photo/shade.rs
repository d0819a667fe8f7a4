//! Materials, the seeded [`Weather`], and the shading pass that turns the material buffer into a photo.

use super::noise::{hash3, unit, value_noise};
use crate::render3d::{Band, CameraView};
use drivestack_scene::{Point2, Pose2};
use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What a pixel of the material buffer shows (its first byte). The second byte is the face's sun lighting
/// (0–255), the third an instance number that picks paint and clothes colours.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u8)]
pub enum Material {
    /// Nothing drawn: sky above the horizon, terrain below.
    Empty = 0,
    Asphalt,
    IntersectionAsphalt,
    Sidewalk,
    Carpark,
    MarkingWhite,
    MarkingYellow,
    Crosswalk,
    Shadow,
    Curb,
    Body,
    Glass,
    Tyre,
    HeadLamp,
    TailLamp,
    Clothes,
    Skin,
    Pole,
    Housing,
    LampRed,
    LampYellow,
    LampGreen,
    LampOff,
    Cone,
    Barrier,
    Generic,
}

impl Material {
    /// Lies on the ground (shaded by the ground's lighting, distance from the ground-plane ray).
    fn is_ground(m: u8) -> bool {
        (Material::Asphalt as u8..=Material::Shadow as u8).contains(&m)
    }
}

/// Time of day of a photo.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeOfDay {
    Noon,
    Afternoon,
    Overcast,
    Dusk,
    Night,
}

/// The look of a photo: light, sky, exposure, glare, fog and sensor noise. Colours are 0–255 sRGB-ish scales.
#[derive(Debug, Clone, PartialEq)]
pub struct Weather {
    pub time_of_day: TimeOfDay,
    /// Sun direction in the global frame: azimuth (CCW from +x) and elevation, radians.
    pub sun_azimuth: f64,
    pub sun_elevation: f64,
    pub sky_zenith: [f32; 3],
    pub sky_horizon: [f32; 3],
    /// Ambient and direct-sun light multipliers per channel (1 = full).
    pub ambient: [f32; 3],
    pub sun_light: [f32; 3],
    /// Cloud cover in [0, 1].
    pub clouds: f32,
    pub exposure: f32,
    /// Strength of the veiling glare and halo around the sun.
    pub glare: f32,
    /// Fog extinction per metre (0 = clear air; a small haze always remains).
    pub fog_density: f32,
    pub fog_color: [f32; 3],
    /// Standard deviation of sensor noise, grey levels.
    pub noise_sigma: f32,
    pub white_balance: [f32; 3],
    /// Vehicle lamps and the ego's headlights are on.
    pub lamps_on: bool,
}

fn jitter(rng: &mut ChaCha8Rng, c: [f32; 3], amount: f32) -> [f32; 3] {
    c.map(|v| (v * (1.0 + rng.random_range(-amount..=amount))).clamp(0.0, 255.0))
}

impl Weather {
    /// A look drawn from `seed` (ChaCha8): noon 35 %, afternoon 25 %, overcast 20 %, dusk 12 %, night 8 %.
    pub fn sample(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_F57A_1E00);
        let r: f64 = rng.random();
        let tod = match r {
            r if r < 0.35 => TimeOfDay::Noon,
            r if r < 0.60 => TimeOfDay::Afternoon,
            r if r < 0.80 => TimeOfDay::Overcast,
            r if r < 0.92 => TimeOfDay::Dusk,
            _ => TimeOfDay::Night,
        };
        let deg = std::f64::consts::PI / 180.0;
        let (elev, zen, hor, amb, sun, clouds, lamps) = match tod {
            TimeOfDay::Noon => (
                rng.random_range(45.0..70.0) * deg,
                [60.0, 120.0, 205.0],
                [175.0, 200.0, 225.0],
                [0.55, 0.57, 0.62],
                [0.62, 0.6, 0.55],
                rng.random_range(0.0..0.4),
                false,
            ),
            TimeOfDay::Afternoon => (
                rng.random_range(8.0..25.0) * deg,
                [80.0, 115.0, 175.0],
                [235.0, 195.0, 150.0],
                [0.45, 0.43, 0.45],
                [0.7, 0.55, 0.38],
                rng.random_range(0.0..0.5),
                false,
            ),
            TimeOfDay::Overcast => (
                rng.random_range(30.0..60.0) * deg,
                [150.0, 155.0, 162.0],
                [190.0, 192.0, 195.0],
                [0.78, 0.79, 0.82],
                [0.08, 0.08, 0.08],
                rng.random_range(0.75..1.0),
                false,
            ),
            TimeOfDay::Dusk => (
                rng.random_range(0.5..5.0) * deg,
                [35.0, 45.0, 90.0],
                [215.0, 120.0, 85.0],
                [0.3, 0.27, 0.3],
                [0.45, 0.28, 0.18],
                rng.random_range(0.1..0.6),
                true,
            ),
            TimeOfDay::Night => (
                -rng.random_range(15.0..40.0) * deg,
                [6.0, 8.0, 18.0],
                [22.0, 24.0, 35.0],
                [0.1, 0.1, 0.13],
                [0.0, 0.0, 0.0],
                rng.random_range(0.0..0.5),
                true,
            ),
        };
        let fog =
            if rng.random_bool(0.25) { rng.random_range(0.006f32..0.03) } else { rng.random_range(0.0005f32..0.002) };
        let sky_zenith = jitter(&mut rng, zen, 0.08);
        let sky_horizon = jitter(&mut rng, hor, 0.06);
        let fog_color = if tod == TimeOfDay::Night { [30.0, 32.0, 40.0] } else { sky_horizon.map(|v| v * 0.95 + 8.0) };
        Weather {
            time_of_day: tod,
            sun_azimuth: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            sun_elevation: elev,
            sky_zenith,
            sky_horizon,
            ambient: amb,
            sun_light: sun,
            clouds,
            exposure: rng.random_range(0.8..1.25),
            glare: if elev > 0.0 { rng.random_range(0.0..0.7) } else { 0.0 },
            fog_density: fog,
            fog_color,
            noise_sigma: rng.random_range(1.5..(if lamps { 9.0 } else { 5.0 })),
            white_balance: [rng.random_range(0.94..1.06), 1.0, rng.random_range(0.94..1.06)],
            lamps_on: lamps,
        }
    }

    /// Unit vector towards the sun in the ego frame of an ego with global heading `ego_heading`.
    pub fn sun_direction_ego(&self, ego_heading: f64) -> [f64; 3] {
        let az = self.sun_azimuth - ego_heading;
        let (se, ce) = self.sun_elevation.sin_cos();
        [ce * az.cos(), ce * az.sin(), se]
    }
}

/// Paint colours picked by instance.
const PAINT: [[f32; 3]; 10] = [
    [200.0, 202.0, 206.0],
    [28.0, 28.0, 32.0],
    [232.0, 232.0, 230.0],
    [150.0, 22.0, 26.0],
    [28.0, 48.0, 112.0],
    [92.0, 96.0, 102.0],
    [24.0, 72.0, 44.0],
    [182.0, 152.0, 96.0],
    [60.0, 62.0, 66.0],
    [215.0, 215.0, 218.0],
];
const CLOTHES: [[f32; 3]; 8] = [
    [40.0, 40.0, 48.0],
    [150.0, 30.0, 35.0],
    [35.0, 60.0, 120.0],
    [200.0, 190.0, 170.0],
    [70.0, 90.0, 50.0],
    [220.0, 140.0, 40.0],
    [110.0, 60.0, 130.0],
    [20.0, 20.0, 22.0],
];
const SKIN: [[f32; 3]; 4] = [[225.0, 185.0, 160.0], [190.0, 140.0, 105.0], [140.0, 95.0, 65.0], [95.0, 62.0, 45.0]];

/// The per-pixel shading of one camera.
pub(crate) struct Shader<'a> {
    view: &'a CameraView,
    w: &'a Weather,
    ego: Pose2,
    seed: u64,
    sun: [f64; 3],
}

#[inline]
fn mul(c: [f32; 3], k: [f32; 3]) -> [f32; 3] {
    [c[0] * k[0], c[1] * k[1], c[2] * k[2]]
}
#[inline]
fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}
#[inline]
fn scale(c: [f32; 3], k: f32) -> [f32; 3] {
    [c[0] * k, c[1] * k, c[2] * k]
}

impl<'a> Shader<'a> {
    pub(crate) fn new(view: &'a CameraView, w: &'a Weather, ego: Pose2, seed: u64) -> Self {
        Shader { view, w, ego, seed, sun: w.sun_direction_ego(ego.heading) }
    }

    fn light(&self, lambert: f32) -> [f32; 3] {
        let a = self.w.ambient;
        let s = self.w.sun_light;
        [a[0] + s[0] * lambert, a[1] + s[1] * lambert, a[2] + s[2] * lambert]
    }

    fn sky(&self, r: [f64; 3]) -> [f32; 3] {
        let w = self.w;
        let e = r[2].max(0.0) as f32;
        let t = (e / 0.4).min(1.0).powf(0.6);
        let mut c = mix(w.sky_horizon, w.sky_zenith, t);
        if e > 0.005 {
            // Clouds on a layer 1 km up.
            let k = 1000.0 / r[2];
            let (gx, gy) = (r[0] * k, r[1] * k);
            let n = 0.6 * value_noise(gx / 400.0, gy / 400.0, self.seed ^ 31)
                + 0.4 * value_noise(gx / 90.0, gy / 90.0, self.seed ^ 37);
            let cover = ((n - (1.0 - w.clouds)) * 3.0).clamp(0.0, 1.0);
            let cloud = if w.time_of_day == TimeOfDay::Night {
                [18.0, 19.0, 26.0]
            } else {
                mix(w.sky_horizon, [245.0, 245.0, 245.0], 0.6)
            };
            c = mix(c, cloud, cover * (0.4 + 0.6 * t));
        }
        c
    }

    /// Colour of a ground material at global point `g` (ego-frame `p`), before fog.
    fn ground(&self, m: u8, g: Point2, p: [f64; 3]) -> [f32; 3] {
        let s = self.seed;
        let fine = value_noise(g.x / 0.35, g.y / 0.35, s ^ 1);
        let coarse = value_noise(g.x / 6.0, g.y / 6.0, s ^ 2);
        let base: [f32; 3] = match m {
            x if x == Material::Asphalt as u8 => [64.0, 64.0, 68.0],
            x if x == Material::IntersectionAsphalt as u8 => [72.0, 71.0, 74.0],
            x if x == Material::Sidewalk as u8 => {
                let (fx, fy) = ((g.x / 1.5).rem_euclid(1.0), (g.y / 1.5).rem_euclid(1.0));
                if fx < 0.04 || fy < 0.04 {
                    [112.0, 110.0, 105.0]
                } else {
                    [152.0, 149.0, 142.0]
                }
            }
            x if x == Material::Carpark as u8 => [82.0, 82.0, 85.0],
            x if x == Material::MarkingWhite as u8 || x == Material::Crosswalk as u8 => {
                // Worn paint: asphalt shows through in patches.
                let wear = value_noise(g.x / 0.8, g.y / 0.8, s ^ 3);
                mix([214.0, 214.0, 208.0], [90.0, 90.0, 92.0], ((wear - 0.7) * 2.5).clamp(0.0, 0.8))
            }
            x if x == Material::MarkingYellow as u8 => [208.0, 168.0, 44.0],
            x if x == Material::Shadow as u8 => [26.0, 26.0, 29.0],
            _ => {
                // Terrain: grass and dry patches.
                let patch = value_noise(g.x / 14.0, g.y / 14.0, s ^ 4);
                mix([78.0, 100.0, 50.0], [128.0, 116.0, 82.0], (patch * 1.6 - 0.4).clamp(0.0, 1.0))
            }
        };
        let tex = 0.82 + 0.22 * fine + 0.14 * coarse;
        let mut c = mul(scale(base, tex), self.light((self.sun[2].max(0.0)) as f32));
        if self.w.lamps_on && p[0] > 0.0 {
            // The ego's headlights.
            let spread = 2.0 + 0.35 * p[0];
            let k = 0.9 * (-(p[0] / 28.0)).exp() * (-(p[1] / spread).powi(2)).exp();
            c = [c[0] + base[0] * k as f32, c[1] + base[1] * k as f32 * 0.97, c[2] + base[2] * k as f32 * 0.85];
        }
        c
    }

    fn object(&self, m: u8, lambert: f32, inst: u8, x: usize, y: usize) -> [f32; 3] {
        let pick = |t: &[[f32; 3]]| t[inst as usize % t.len()];
        let lit = |c: [f32; 3]| mul(c, self.light(lambert));
        let grain = 0.94 + 0.08 * unit(hash3(x as i64 / 2, y as i64 / 2, inst as u64, self.seed ^ 5));
        let c = match m {
            x if x == Material::Curb as u8 => lit([168.0, 165.0, 158.0]),
            x if x == Material::Body as u8 => lit(pick(&PAINT)),
            x if x == Material::Glass as u8 => {
                // Dark glass with a sky reflection.
                mix(lit([24.0, 32.0, 42.0]), scale(self.w.sky_horizon, 0.6), 0.25 * lambert + 0.1)
            }
            x if x == Material::Tyre as u8 => lit([20.0, 20.0, 21.0]),
            x if x == Material::HeadLamp as u8 => {
                if self.w.lamps_on {
                    [255.0, 250.0, 225.0]
                } else {
                    lit([205.0, 205.0, 195.0])
                }
            }
            x if x == Material::TailLamp as u8 => {
                if self.w.lamps_on {
                    [255.0, 45.0, 35.0]
                } else {
                    lit([150.0, 20.0, 22.0])
                }
            }
            x if x == Material::Clothes as u8 => lit(pick(&CLOTHES)),
            x if x == Material::Skin as u8 => lit(pick(&SKIN)),
            x if x == Material::Pole as u8 => lit([112.0, 114.0, 117.0]),
            x if x == Material::Housing as u8 => lit([28.0, 28.0, 26.0]),
            x if x == Material::LampRed as u8 => [255.0, 40.0, 28.0],
            x if x == Material::LampYellow as u8 => [255.0, 190.0, 40.0],
            x if x == Material::LampGreen as u8 => [60.0, 255.0, 130.0],
            x if x == Material::LampOff as u8 => lit([38.0, 38.0, 36.0]),
            x if x == Material::Cone as u8 => lit([236.0, 108.0, 22.0]),
            x if x == Material::Barrier as u8 => lit([218.0, 216.0, 210.0]),
            _ => lit([118.0, 100.0, 80.0]),
        };
        scale(c, grain)
    }

    /// Shades one band of the material buffer in place.
    pub(crate) fn shade_band(&self, band: Band<'_>) {
        let v = self.view;
        let w = self.w;
        let eye = v.position_ego();
        let (sx, sy, sz) = (self.sun[0], self.sun[1], self.sun[2]);
        let glare_on = w.glare > 0.0 && sz > -0.05;
        for row in 0..band.rows {
            let y = band.y0 + row;
            let vv = y as f64 + 0.5;
            for x in 0..band.width {
                let i = row * band.width + x;
                let px = &mut band.color[i * 3..i * 3 + 3];
                let (m, lambert, inst) = (px[0], px[1] as f32 / 255.0, px[2]);
                let uu = x as f64 + 0.5;
                let r = v.ray_ego(uu, vv);
                let rn = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                let (mut c, dist) = if m == Material::Empty as u8 || Material::is_ground(m) {
                    if r[2] < -1e-9 {
                        let t = -eye[2] / r[2];
                        let p = [eye[0] + t * r[0], eye[1] + t * r[1], 0.0];
                        let g = self.ego.transform_point(Point2::new(p[0], p[1]));
                        (self.ground(m, g, p), (t * rn) as f32)
                    } else if m == Material::Empty as u8 {
                        (self.sky([r[0] / rn, r[1] / rn, r[2] / rn]), f32::INFINITY)
                    } else {
                        (self.ground(m, Point2::new(uu, vv), [0.0; 3]), 1.0e4)
                    }
                } else {
                    let inv = band.inv_depth[i];
                    let d = if inv > 0.0 { rn as f32 / inv } else { 1.0e4 };
                    (self.object(m, lambert, inst, x, y), d)
                };
                if dist.is_finite() {
                    let f = 1.0 - (-(w.fog_density * dist)).exp();
                    c = mix(c, w.fog_color, f);
                }
                if glare_on {
                    let cosang = ((r[0] * sx + r[1] * sy + r[2] * sz) / rn).max(0.0) as f32;
                    let g = w.glare * (0.35 * cosang.powi(8) + 1.2 * cosang.powi(300))
                        + if cosang > 0.99995 { 3.0 } else { 0.0 };
                    c = [c[0] + 255.0 * g, c[1] + 245.0 * g, c[2] + 215.0 * g];
                }
                let e = w.exposure;
                px[0] = (c[0] * e * w.white_balance[0]).clamp(0.0, 255.0) as u8;
                px[1] = (c[1] * e * w.white_balance[1]).clamp(0.0, 255.0) as u8;
                px[2] = (c[2] * e * w.white_balance[2]).clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// The camera's last steps: a slight optical blur, vignetting and sensor noise.
pub(crate) fn finish(image: &mut RgbImage, w: &Weather, seed: u64) {
    let (wd, ht) = (image.width() as usize, image.height() as usize);
    if wd < 3 || ht < 3 {
        return;
    }
    let src = image.as_raw().clone();
    let at = |x: usize, y: usize, c: usize| src[(y * wd + x) * 3 + c] as f32;
    let (cx, cy) = (wd as f32 / 2.0, ht as f32 / 2.0);
    let norm = 1.0 / (cx * cx + cy * cy);
    let out: &mut [u8] = image;
    for y in 0..ht {
        let (y0, y1) = (y.saturating_sub(1), (y + 1).min(ht - 1));
        for x in 0..wd {
            let (x0, x1) = (x.saturating_sub(1), (x + 1).min(wd - 1));
            let dx = x as f32 + 0.5 - cx;
            let dy = y as f32 + 0.5 - cy;
            let vignette = 1.0 - 0.28 * (dx * dx + dy * dy) * norm;
            let h = hash3(x as i64, y as i64, 0, seed);
            // Roughly Gaussian luminance noise (sum of two uniforms) plus a little chroma noise.
            let n = (unit(h) + unit(h.rotate_left(21)) - 1.0) * 2.45 * w.noise_sigma;
            for c in 0..3 {
                let b = (4.0 * at(x, y, c)
                    + 2.0 * (at(x0, y, c) + at(x1, y, c) + at(x, y0, c) + at(x, y1, c))
                    + at(x0, y0, c)
                    + at(x1, y0, c)
                    + at(x0, y1, c)
                    + at(x1, y1, c))
                    / 16.0;
                let chroma = (unit(h.rotate_left(7 + 13 * c as u32)) - 0.5) * 0.6 * w.noise_sigma;
                out[(y * wd + x) * 3 + c] = (b * vignette + n + chroma).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}
