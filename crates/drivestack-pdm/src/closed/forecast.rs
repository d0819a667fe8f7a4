//! PDM-Closed's own observation (`PDMObservation.update`, sample resolution 2): the current tracked objects
//! within the map radius (the nearest 50 vehicles, 25 pedestrians, 10 bicycles and 50 static objects),
//! moved at constant velocity along their heading, plus the red lights of on-route lane connectors. Occupancy
//! map `k` holds the objects at `2k · 0.1 s`; step `t` reads map `t / 2`.

use super::geometry::centroid;
use super::{PdmClosedConfig, PdmClosedInput};
use crate::cache::AgentType;
use crate::context::{map_polygon, ObsObject, Observation, TrackInfo};
use crate::state::{idx, NUM_STATES};
use drivestack_scene::geom::{normalize_angle, OrientedBox, Point2, Polygon, Pose2};
use drivestack_scene::PACIFICA;
use std::f64::consts::{FRAC_PI_2, PI};

const MAX_VEHICLES: usize = 50;
const MAX_PEDESTRIANS: usize = 25;
const MAX_BICYCLES: usize = 10;
const MAX_STATIC: usize = 50;
/// Observation sample resolution (steps per occupancy map).
const RES: usize = 2;
/// Occupancy maps for the 5 s trajectory horizon (t = 0, 0.2, …, 5.0 s).
pub const NUM_MAPS: usize = 26;

/// One obstacle of the forecast.
#[derive(Debug, Clone)]
pub struct ForecastObject {
    pub token: String,
    /// `None` for a red light.
    pub kind: Option<AgentType>,
    /// Box at t = 0 (agents and static objects).
    pub bbox: Option<OrientedBox>,
    /// Heading of the box and speed |v| (for the leading-agent velocity).
    pub heading: f64,
    pub speed: f64,
    /// Constant-velocity displacement per second (zero for static objects and lights).
    pub dxy: Point2,
    /// Polygon per occupancy map.
    pub polygons: Vec<Polygon>,
    /// Centroid per occupancy map.
    pub centroids: Vec<Point2>,
    /// Overlaps the ego at t = 0 (`collided_track_ids`): ignored by NC, TTC and the leading-agent search.
    pub collided: bool,
}

impl ForecastObject {
    pub fn is_red_light(&self) -> bool {
        self.kind.is_none()
    }
    /// Map index of step `t`.
    pub fn map_of(t: usize) -> usize {
        (t / RES).min(NUM_MAPS - 1)
    }
}

/// The forecast: objects in navsim's token order (static, vehicles, pedestrians, bicycles, red lights).
#[derive(Debug, Clone)]
pub struct Forecast {
    pub objects: Vec<ForecastObject>,
}

fn delta_t(map: usize) -> f64 {
    (map * RES) as f64 * 0.1
}

impl Forecast {
    pub fn new(input: &PdmClosedInput, config: &PdmClosedConfig) -> Self {
        let ego = &input.ego;
        let ego_pose = Pose2::new(ego[idx::X], ego[idx::Y], ego[idx::HEADING]);
        let ego_box = PACIFICA.footprint(ego_pose);
        let ego_center = ego_box.center.position();
        let dist = |x: f64, y: f64| ((x - ego_center.x).powi(2) + (y - ego_center.y).powi(2)).sqrt();

        let mut groups: [Vec<(f64, usize)>; 4] = Default::default();
        for (i, o) in input.objects.iter().enumerate() {
            let d = dist(o.x, o.y);
            if d > config.map_radius {
                continue;
            }
            let g = match o.kind {
                AgentType::Vehicle => 1,
                AgentType::Pedestrian => 2,
                AgentType::Bicycle => 3,
                _ => 0,
            };
            groups[g].push((d, i));
        }
        let caps = [MAX_STATIC, MAX_VEHICLES, MAX_PEDESTRIANS, MAX_BICYCLES];
        let mut objects = Vec::new();
        for (g, cap) in groups.iter_mut().zip(caps) {
            g.sort_by(|a, b| a.0.total_cmp(&b.0));
            for &(_, i) in g.iter().take(cap) {
                let o = &input.objects[i];
                let bbox = OrientedBox::new(Pose2::new(o.x, o.y, o.heading), o.length, o.width);
                let speed = o.vx.hypot(o.vy);
                let dxy = if o.kind.is_agent() {
                    let forward = normalize_angle(o.heading - o.vy.atan2(o.vx)).abs() < FRAC_PI_2;
                    let th = if forward { o.heading } else { normalize_angle(o.heading + PI) };
                    Point2::new(th.cos() * speed, th.sin() * speed)
                } else {
                    Point2::default()
                };
                let corners = bbox.corners();
                let polygons: Vec<Polygon> = (0..NUM_MAPS)
                    .map(|k| {
                        let dt = delta_t(k);
                        Polygon::new(corners.iter().map(|&c| c + dxy * dt).collect())
                    })
                    .collect();
                let centroids = polygons.iter().map(centroid).collect();
                let collided = bbox.intersects(&ego_box);
                objects.push(ForecastObject {
                    token: o.token.clone(),
                    kind: Some(o.kind),
                    bbox: Some(bbox),
                    heading: o.heading,
                    speed,
                    dxy,
                    polygons,
                    centroids,
                    collided,
                });
            }
        }
        let ego_poly = ego_box.polygon();
        for id in &input.red_lane_connectors {
            if !input.route_lane_ids.contains(id) {
                continue;
            }
            let Some(m) = input.map.iter().find(|m| &m.token == id && m.kind.is_lane()) else { continue };
            let poly = map_polygon(m);
            // `ego_polygon.within(light)`: every ego corner inside the light's polygon.
            let collided = ego_poly.exterior.iter().all(|&c| poly.covers(c))
                && ego_poly.exterior.iter().any(|&c| poly.contains(c));
            let c = centroid(&poly);
            objects.push(ForecastObject {
                token: format!("red_light_{id}"),
                kind: None,
                bbox: None,
                heading: 0.0,
                speed: 0.0,
                dxy: Point2::default(),
                polygons: vec![poly; NUM_MAPS],
                centroids: vec![c; NUM_MAPS],
                collided,
            });
        }
        Self { objects }
    }

    /// The scorer's view (41 steps): every object but the collided agents, red lights as obstacles.
    pub fn observation(&self) -> Observation {
        let mut steps: Vec<Vec<ObsObject>> = vec![Vec::new(); NUM_STATES];
        let mut tracks = Vec::new();
        let mut dropped = Vec::new();
        for o in &self.objects {
            match (o.kind, o.bbox) {
                (Some(kind), Some(b)) => {
                    if o.collided {
                        dropped.push(o.token.clone());
                        continue;
                    }
                    let ti = tracks.len() as u32;
                    tracks.push(TrackInfo {
                        token: o.token.clone(),
                        kind,
                        stopped: !kind.is_agent() || o.speed <= 0.05,
                    });
                    for (t, step) in steps.iter_mut().enumerate() {
                        let dt = delta_t(ForecastObject::map_of(t));
                        let c = b.center;
                        let moved = OrientedBox::new(
                            Pose2::new(c.x + o.dxy.x * dt, c.y + o.dxy.y * dt, c.heading),
                            b.length,
                            b.width,
                        );
                        step.push(ObsObject::agent(ti, moved));
                    }
                }
                _ => {
                    for step in steps.iter_mut() {
                        step.push(ObsObject::red_light(o.polygons[0].clone()));
                    }
                }
            }
        }
        Observation { steps, tracks, dropped }
    }
}
