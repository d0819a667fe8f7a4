//! The map skeleton: the arterial's reference path, intersections along it, cross-street arms and the carpark,
//! drawn from the rng and checked for clearance before any map layer is built.

use super::config::MapConfig;
use super::path::{RefPath, Seg};
use drivestack_scene::{Point2, Pose2};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Straight stretch of the arterial kept on both sides of an intersection box, before any curve.
pub(crate) const LEAD: f64 = 20.0;
/// Arm directions in an intersection's local frame (x along the arterial's forward direction), in
/// counter-clockwise order: east (downstream arterial), north (left cross arm), west (upstream arterial),
/// south (right cross arm).
pub(crate) const ARM_ANGLES: [f64; 4] = [0.0, FRAC_PI_2, PI, -FRAC_PI_2];

/// Which road meets an intersection arm, and at which end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ArmRef {
    /// Index into [`Layout::roads`].
    pub road: usize,
    /// Whether the road's station `s0` (true) or `s1` (false) lies at the intersection.
    pub at_start: bool,
}

/// One road piece between two nodes: one roadblock per direction.
#[derive(Debug, Clone)]
pub(crate) struct RoadPlan {
    pub path: RefPath,
    pub s0: f64,
    pub s1: f64,
    pub lanes: u32,
    pub speed: f64,
    /// Whether this is a piece of the arterial (else a cross-street arm).
    pub arterial: bool,
    /// Whether the `s0` / `s1` end is an outer end of the map (no intersection there).
    pub dead_start: bool,
    pub dead_end: bool,
}

/// An intersection of the arterial.
#[derive(Debug, Clone)]
pub(crate) struct JunctionPlan {
    /// Centre pose, heading = the arterial's forward direction.
    pub pose: Pose2,
    /// Station on the arterial.
    pub station: f64,
    /// Arms in [`ARM_ANGLES`] order; east and west always exist.
    pub arms: [Option<ArmRef>; 4],
    /// Mouth distance (box half-size) per arm direction: east/west = cross half-width + margin, north/south =
    /// arterial half-width + margin.
    pub mouth: [f64; 4],
    /// Road half-width per arm direction.
    pub half_width: [f64; 4],
}

/// A carpark rectangle beside the arterial.
#[derive(Debug, Clone)]
pub(crate) struct CarparkPlan {
    /// Index of the arterial road piece it sits beside.
    pub road: usize,
    /// Station (on that road's path) of the carpark's centre along the road.
    pub station: f64,
    /// +1 left of the arterial's forward direction, −1 right.
    pub side: f64,
    /// Extent along the road and depth away from it.
    pub length: f64,
    pub depth: f64,
    /// Gap between the road edge and the carpark (the driveway's length).
    pub setback: f64,
}

#[derive(Debug, Clone)]
pub(crate) struct Layout {
    pub roads: Vec<RoadPlan>,
    pub junctions: Vec<JunctionPlan>,
    pub carpark: Option<CarparkPlan>,
}

fn uniform(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

fn uniform_u(rng: &mut ChaCha8Rng, r: [u32; 2]) -> u32 {
    rng.random_range(r[0]..=r[1])
}

/// A random curve: arc length and signed curvature.
fn curve(rng: &mut ChaCha8Rng, radius: [f64; 2], max_deg: f64) -> Seg {
    let r = uniform(rng, radius);
    let ang = uniform(rng, [10.0, max_deg.max(10.0)]).to_radians();
    let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    Seg::Arc { length: r * ang, curvature: sign / r }
}

/// Draws a layout; up to 24 tries with curves, then a straight one (which always clears).
pub(crate) fn draw(cfg: &MapConfig, rng: &mut ChaCha8Rng) -> Layout {
    let origin_heading = if cfg.random_heading { rng.random_range(0.0..TAU) } else { 0.0 };
    for _ in 0..24 {
        let l = draw_once(cfg, rng, origin_heading, true);
        if clears(cfg, &l) {
            return l;
        }
    }
    let l = draw_once(cfg, rng, origin_heading, false);
    if clears(cfg, &l) {
        return l;
    }
    Layout { carpark: None, ..l }
}

fn draw_once(cfg: &MapConfig, rng: &mut ChaCha8Rng, heading: f64, curvy: bool) -> Layout {
    let w = cfg.lane_width;
    let m = cfg.intersection_margin;
    let na = uniform_u(rng, cfg.arterial_lanes);
    let wa = na as f64 * w;
    let nj = uniform_u(rng, cfg.intersections) as usize;
    let curve_p = if curvy { cfg.arterial_curve_probability } else { 0.0 };
    let arm_curve_p = if curvy { cfg.arm_curve_probability } else { 0.0 };

    // Per junction: cross lanes and which arms exist.
    struct J {
        nc: u32,
        north: bool,
        south: bool,
    }
    let js: Vec<J> = (0..nj)
        .map(|_| {
            let nc = uniform_u(rng, cfg.cross_lanes);
            let (north, south) = if rng.random_bool(cfg.t_junction_probability) {
                if rng.random_bool(0.5) {
                    (true, false)
                } else {
                    (false, true)
                }
            } else {
                (true, true)
            };
            J { nc, north, south }
        })
        .collect();

    // The arterial: approach, [curve], per junction a straight section, links, [curve], tail.
    let mut segs = Vec::new();
    let approach = rng.random_range(80.0..130.0);
    segs.push(Seg::Straight(approach));
    if rng.random_bool(curve_p) {
        segs.push(curve(rng, cfg.arterial_curve_radius, cfg.curve_angle_max_deg));
        segs.push(Seg::Straight(rng.random_range(20.0..50.0)));
    }
    let mut stations = Vec::with_capacity(nj);
    let mut s: f64 = segs.iter().map(seg_len).sum();
    for (k, j) in js.iter().enumerate() {
        let hx = j.nc as f64 * w + m;
        segs.push(Seg::Straight(LEAD + hx));
        s += LEAD + hx;
        stations.push(s);
        segs.push(Seg::Straight(hx + LEAD));
        s += hx + LEAD;
        if k + 1 < nj {
            let hx_next = js[k + 1].nc as f64 * w + m;
            let spacing = cfg.intersection_spacing + rng.random_range(0.0..80.0);
            let mut link = (spacing - 2.0 * LEAD - hx - hx_next).max(10.0);
            if rng.random_bool(curve_p) {
                let c = curve(rng, cfg.arterial_curve_radius, cfg.curve_angle_max_deg);
                link = link.max(seg_len(&c) + 10.0);
                let before = rng.random_range(0.0..(link - seg_len(&c)));
                let after = link - seg_len(&c) - before;
                segs.extend([Seg::Straight(before), c, Seg::Straight(after)]);
            } else {
                segs.push(Seg::Straight(link));
            }
            s += link;
        }
    }
    if rng.random_bool(curve_p) {
        segs.push(Seg::Straight(rng.random_range(10.0..40.0)));
        segs.push(curve(rng, cfg.arterial_curve_radius, cfg.curve_angle_max_deg));
    }
    let tail = rng.random_range(80.0..130.0);
    segs.push(Seg::Straight(tail));
    let start = Pose2::new(0.0, 0.0, heading);
    let arterial = RefPath::new(start, segs);

    // Arterial pieces between nodes.
    let mut roads = Vec::new();
    let mut prev_end = 0.0;
    for (k, j) in js.iter().enumerate() {
        let hx = j.nc as f64 * w + m;
        roads.push(RoadPlan {
            path: arterial.clone(),
            s0: prev_end,
            s1: stations[k] - hx,
            lanes: na,
            speed: cfg.arterial_speed_limit,
            arterial: true,
            dead_start: k == 0,
            dead_end: false,
        });
        prev_end = stations[k] + hx;
    }
    roads.push(RoadPlan {
        path: arterial.clone(),
        s0: prev_end,
        s1: arterial.length(),
        lanes: na,
        speed: cfg.arterial_speed_limit,
        arterial: true,
        dead_start: nj == 0,
        dead_end: true,
    });

    // Junctions and their cross arms.
    let mut junctions = Vec::with_capacity(nj);
    for (k, j) in js.iter().enumerate() {
        let pose = arterial.pose_at(stations[k]);
        let wc = j.nc as f64 * w;
        let (hx, hy) = (wc + m, wa + m);
        let mut arms = [None; 4];
        arms[0] = Some(ArmRef { road: k + 1, at_start: true });
        arms[2] = Some(ArmRef { road: k, at_start: false });
        for (slot, present) in [(1usize, j.north), (3usize, j.south)] {
            if !present {
                continue;
            }
            let theta = ARM_ANGLES[slot];
            let mouth = pose.compose(Pose2::new(hy * theta.cos(), hy * theta.sin(), theta));
            let len = uniform(rng, cfg.arm_length);
            let arm_segs = if rng.random_bool(arm_curve_p) && len > cfg.arm_straight + 20.0 {
                let c = curve(rng, cfg.arm_curve_radius, cfg.curve_angle_max_deg);
                let c = match c {
                    Seg::Arc { length, curvature } => {
                        Seg::Arc { length: length.min(len - cfg.arm_straight - 10.0), curvature }
                    }
                    s => s,
                };
                vec![Seg::Straight(cfg.arm_straight), c, Seg::Straight(len - cfg.arm_straight - seg_len(&c))]
            } else {
                vec![Seg::Straight(len)]
            };
            let path = RefPath::new(mouth, arm_segs);
            let s1 = path.length();
            arms[slot] = Some(ArmRef { road: roads.len(), at_start: true });
            roads.push(RoadPlan {
                path,
                s0: 0.0,
                s1,
                lanes: j.nc,
                speed: cfg.cross_speed_limit,
                arterial: false,
                dead_start: false,
                dead_end: true,
            });
        }
        junctions.push(JunctionPlan {
            pose,
            station: stations[k],
            arms,
            mouth: [hx, hy, hx, hy],
            half_width: [wa, wc, wa, wc],
        });
    }

    // Carpark beside the approach or the tail straight.
    let carpark = if rng.random_bool(cfg.carpark_probability) {
        let at_tail = rng.random_bool(0.5);
        let length = rng.random_range(30.0..45.0);
        let depth = rng.random_range(20.0..30.0);
        let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let (road, station) = if at_tail { (nj, arterial.length() - tail / 2.0) } else { (0, approach / 2.0) };
        Some(CarparkPlan { road, station, side, length, depth, setback: cfg.sidewalk_width + 1.0 })
    } else {
        None
    };
    Layout { roads, junctions, carpark }
}

fn seg_len(s: &Seg) -> f64 {
    match *s {
        Seg::Straight(l) => l,
        Seg::Arc { length, .. } => length,
    }
}

/// A sampled centre-line point for the clearance check.
struct Sample {
    p: Point2,
    /// Road identity: `usize::MAX` for the arterial (all its pieces share one path), else the arm's road index.
    road: usize,
    /// Station on its path.
    s: f64,
    /// Road half-width plus sidewalk.
    reach: f64,
    /// Junction of an arm (for arms only).
    junction: Option<usize>,
}

/// Whether no two roads (nor a road and the carpark) come closer than their widths and sidewalks allow, apart
/// from where they meet by design.
fn clears(cfg: &MapConfig, l: &Layout) -> bool {
    const STEP: f64 = 4.0;
    const GAP: f64 = 6.0;
    let sw = cfg.sidewalk_width;
    let mut samples = Vec::new();
    let arm_junction =
        |road: usize| l.junctions.iter().position(|j| j.arms[1..].iter().step_by(2).flatten().any(|a| a.road == road));
    for (ri, r) in l.roads.iter().enumerate() {
        let reach = r.lanes as f64 * cfg.lane_width + sw;
        let n = ((r.s1 - r.s0) / STEP).ceil().max(1.0) as usize;
        for i in 0..=n {
            let s = r.s0 + (r.s1 - r.s0) * i as f64 / n as f64;
            let (road, junction) = if r.arterial { (usize::MAX, None) } else { (ri, arm_junction(ri)) };
            samples.push(Sample { p: r.path.point(s, 0.0), road, s, reach, junction });
        }
    }
    for (i, a) in samples.iter().enumerate() {
        for b in &samples[i + 1..] {
            if a.road == b.road {
                if (a.s - b.s).abs() < 120.0 {
                    continue;
                }
            } else if let (Some(ja), Some(jb)) = (a.junction, b.junction) {
                if ja == jb {
                    continue;
                }
            } else {
                // Arm vs arterial near its own junction.
                let (arm, art) = if a.junction.is_some() { (a, b) } else { (b, a) };
                if let Some(j) = arm.junction {
                    let jp = &l.junctions[j];
                    if arm.s < 45.0 && (art.s - jp.station).abs() < jp.mouth[0] + LEAD + 40.0 {
                        continue;
                    }
                }
            }
            let need = a.reach + b.reach + GAP + STEP;
            if a.p.distance(b.p) < need {
                return false;
            }
        }
    }
    if let Some(c) = &l.carpark {
        let host = &l.roads[c.road];
        let frame = host.path.pose_at(c.station);
        let half_w = host.lanes as f64 * cfg.lane_width;
        let near = half_w + c.setback;
        for smp in &samples {
            if smp.road == usize::MAX && (smp.s - c.station).abs() < c.length / 2.0 + 60.0 {
                continue;
            }
            let q = frame.inverse_transform_point(smp.p);
            let lat = q.y * c.side;
            let dx = (q.x.abs() - c.length / 2.0).max(0.0);
            let dy = if lat < near {
                near - lat
            } else if lat > near + c.depth {
                lat - near - c.depth
            } else {
                0.0
            };
            if dx.hypot(dy) < smp.reach + GAP + STEP {
                return false;
            }
        }
    }
    true
}
