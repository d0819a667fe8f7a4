//! BEV semantic rasters: binary channel planes around the ego (what a BEV encoder or a planner's auxiliary
//! loss reads), at a configurable range and resolution.
//!
//! The grid is ego-centred on the current frame's rear axle: row 0 is the forward edge (x = +range), column 0
//! the left edge (y = +range), as in the BEV plot (x forward = up, y left = left). A pixel is set when its centre
//! lies inside a shape (no anti-aliasing). Channels:
//! - `drivable_area`: roadblocks, roadblock connectors, lanes, lane connectors, intersections, carpark areas,
//!   generic drivable areas and road segments;
//! - `lanes`: lane and lane-connector centre lines (0.5 m wide, at least one pixel);
//! - `boundaries`: every boundary line (lane dividers, medians, road edges; 0.3 m, at least one pixel);
//! - `crosswalks`: crosswalk polygons;
//! - `vehicles`: boxes of vehicles and bicycles; `pedestrians`: boxes of pedestrians;
//! - `red_lights`: the polygons of lane connectors whose light is red in the current frame.

use crate::canvas::{Canvas, FillRule};
use crate::color::Color;
use drivestack_scene::{AgentKind, Map, Point2, Polygon, Pose2, Scene};
use image::RgbImage;

/// Range and resolution of a BEV raster.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BevRasterConfig {
    /// Half the side of the square grid, metres.
    pub half_range_m: f64,
    pub metres_per_pixel: f64,
}

impl Default for BevRasterConfig {
    fn default() -> Self {
        BevRasterConfig { half_range_m: 32.0, metres_per_pixel: 0.25 }
    }
}

impl BevRasterConfig {
    /// The grid side in pixels (at least 1, at most 8192; bad values fall back to the defaults).
    pub fn size_px(&self) -> u32 {
        let (r, m) = self.sane();
        ((2.0 * r / m).round() as u32).clamp(1, 8192)
    }
    fn sane(&self) -> (f64, f64) {
        let r = if self.half_range_m.is_finite() && self.half_range_m > 0.0 { self.half_range_m } else { 32.0 };
        let m =
            if self.metres_per_pixel.is_finite() && self.metres_per_pixel > 0.0 { self.metres_per_pixel } else { 0.25 };
        (r, m)
    }
    /// Pixel position (column, row as f64, pixel (i, j) covering [i, i+1) × [j, j+1)) of an ego-frame point.
    pub fn pixel_of(&self, p: Point2) -> Point2 {
        let (r, m) = self.sane();
        Point2::new((r - p.y) / m, (r - p.x) / m)
    }
}

/// One binary channel, row-major, values 0 or 1.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plane {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl Plane {
    /// The value at column `x`, row `y` (0 outside).
    pub fn get(&self, x: u32, y: u32) -> u8 {
        if x < self.width && y < self.height {
            self.data[(y * self.width + x) as usize]
        } else {
            0
        }
    }
    /// Number of set pixels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&v| v != 0).count()
    }
}

/// The semantic channels of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct BevRaster {
    pub config: BevRasterConfig,
    pub drivable_area: Plane,
    pub lanes: Plane,
    pub boundaries: Plane,
    pub crosswalks: Plane,
    pub vehicles: Plane,
    pub pedestrians: Plane,
    pub red_lights: Plane,
}

/// Channel names in [`BevRaster::channels`] order.
pub const BEV_CHANNELS: [&str; 7] =
    ["drivable_area", "lanes", "boundaries", "crosswalks", "vehicles", "pedestrians", "red_lights"];

struct Drawer {
    cfg: BevRasterConfig,
    ego: Pose2,
    canvas: Canvas,
}

impl Drawer {
    fn new(cfg: BevRasterConfig, ego: Pose2) -> Self {
        let n = cfg.size_px();
        let mut canvas = Canvas::new(n, n, Color::BLACK);
        canvas.set_antialias(false);
        Drawer { cfg, ego, canvas }
    }
    fn px(&self, g: Point2) -> Point2 {
        self.cfg.pixel_of(self.ego.inverse_transform_point(g))
    }
    fn near(&self, pts: &[Point2], margin: f64) -> bool {
        let r = self.cfg.sane().0 * std::f64::consts::SQRT_2 + margin;
        crate::teacher::near_points(pts, self.ego.position(), r)
    }
    fn polygon(&mut self, poly: &Polygon) {
        if !self.near(&poly.exterior, 0.0) {
            return;
        }
        let mut rings = vec![poly.exterior.iter().map(|&p| self.px(p)).collect::<Vec<_>>()];
        rings.extend(poly.holes.iter().map(|h| h.iter().map(|&p| self.px(p)).collect::<Vec<_>>()));
        self.canvas.fill_rings(&rings, FillRule::EvenOdd, Color::WHITE);
    }
    fn line(&mut self, pts: &[Point2], width_m: f64) {
        if !self.near(pts, width_m) {
            return;
        }
        let px: Vec<Point2> = pts.iter().map(|&p| self.px(p)).collect();
        let w = (width_m / self.cfg.sane().1).max(1.0);
        self.canvas.stroke_polyline(&px, w, Color::WHITE);
    }
    fn finish(self) -> Plane {
        let (w, h) = (self.canvas.width(), self.canvas.height());
        Plane { width: w, height: h, data: self.canvas.image().pixels().map(|p| u8::from(p.0[0] > 127)).collect() }
    }
}

impl BevRaster {
    /// Rasterizes the current frame of `scene` over `map`.
    pub fn render(scene: &Scene, map: &Map, config: &BevRasterConfig) -> Self {
        let frame = scene.frames.get(scene.current_index());
        let ego = frame.map(|f| f.ego.pose).unwrap_or_default();
        let cfg = *config;
        let l = &map.layers;
        let mut d = Drawer::new(cfg, ego);
        let areas = l
            .roadblocks
            .iter()
            .map(|x| &x.polygon)
            .chain(l.roadblock_connectors.iter().map(|x| &x.polygon))
            .chain(l.lanes.iter().map(|x| &x.polygon))
            .chain(l.lane_connectors.iter().map(|x| &x.polygon))
            .chain(l.intersections.iter().map(|x| &x.polygon))
            .chain(l.carpark_areas.iter().map(|x| &x.polygon))
            .chain(l.generic_drivable_areas.iter().map(|x| &x.polygon))
            .chain(l.road_segments.iter().map(|x| &x.polygon));
        for p in areas {
            d.polygon(p);
        }
        let drivable_area = d.finish();
        let mut d = Drawer::new(cfg, ego);
        for b in l.lanes.iter().map(|x| &x.baseline).chain(l.lane_connectors.iter().map(|x| &x.baseline)) {
            d.line(b.points(), 0.5);
        }
        let lanes = d.finish();
        let mut d = Drawer::new(cfg, ego);
        for b in &l.boundaries {
            d.line(b.line.points(), 0.3);
        }
        let boundaries = d.finish();
        let mut d = Drawer::new(cfg, ego);
        for c in &l.crosswalks {
            d.polygon(&c.polygon);
        }
        let crosswalks = d.finish();
        let (mut dv, mut dp, mut dr) = (Drawer::new(cfg, ego), Drawer::new(cfg, ego), Drawer::new(cfg, ego));
        if let Some(f) = frame {
            for a in &f.agents {
                let target = match a.kind {
                    AgentKind::Vehicle | AgentKind::Bicycle => &mut dv,
                    AgentKind::Pedestrian => &mut dp,
                    _ => continue,
                };
                if a.pose.is_finite() {
                    target.polygon(&a.oriented_box().polygon());
                }
            }
            for light in f.traffic_lights.iter().filter(|t| t.is_red()) {
                if let Some(c) = map.connector(light.lane_connector_id) {
                    dr.polygon(&c.polygon);
                }
            }
        }
        BevRaster {
            config: cfg,
            drivable_area,
            lanes,
            boundaries,
            crosswalks,
            vehicles: dv.finish(),
            pedestrians: dp.finish(),
            red_lights: dr.finish(),
        }
    }

    /// The planes in [`BEV_CHANNELS`] order.
    pub fn channels(&self) -> [&Plane; 7] {
        [
            &self.drivable_area,
            &self.lanes,
            &self.boundaries,
            &self.crosswalks,
            &self.vehicles,
            &self.pedestrians,
            &self.red_lights,
        ]
    }

    /// The channels stacked as `[channel][row][column]` bytes (0 / 1), for tensors.
    pub fn to_chw(&self) -> Vec<u8> {
        self.channels().iter().flat_map(|p| p.data.iter().copied()).collect()
    }

    /// A picture of the channels (later channels on top): drivable grey, crosswalks orange, lanes blue,
    /// boundaries white, red lights red, vehicles green, pedestrians yellow.
    pub fn to_image(&self) -> RgbImage {
        let p = &self.drivable_area;
        let mut img = RgbImage::new(p.width, p.height);
        let layers: [(&Plane, [u8; 3]); 7] = [
            (&self.drivable_area, [70, 70, 70]),
            (&self.crosswalks, [206, 131, 63]),
            (&self.lanes, [98, 183, 249]),
            (&self.boundaries, [235, 235, 235]),
            (&self.red_lights, [220, 30, 30]),
            (&self.vehicles, [40, 200, 90]),
            (&self.pedestrians, [250, 220, 40]),
        ];
        for (plane, c) in layers {
            for (px, &v) in img.pixels_mut().zip(&plane.data) {
                if v != 0 {
                    px.0 = c;
                }
            }
        }
        img
    }
}
