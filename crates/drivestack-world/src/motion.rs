//! Longitudinal motion along a path of pieces: the Intelligent Driver Model and the search for the nearest
//! obstacle in a path's corridor.

use crate::simmap::{piece_off_tracking, project, SimMap};
use drivestack_scene::geom::normalize_angle;
use drivestack_scene::{AgentKind, MapId, OrientedBox, Point2, Pose2};

/// IDM parameters (Treiber et al.).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Idm {
    /// Maximum acceleration, m/s².
    pub a_max: f64,
    /// Comfortable deceleration, m/s².
    pub b: f64,
    /// Time headway, s.
    pub headway: f64,
    /// Jam distance, m.
    pub s0: f64,
}

impl Idm {
    /// Acceleration at speed `v` towards desired speed `v0`, with an optional leader (gap from the front bumper,
    /// leader speed along the path).
    pub fn accel(&self, v: f64, v0: f64, leader: Option<(f64, f64)>) -> f64 {
        let v0 = v0.max(0.1);
        let free = 1.0 - (v / v0).powi(4);
        match leader {
            None => self.a_max * free,
            Some((gap, vl)) => {
                let s_star =
                    self.s0 + (v * self.headway + v * (v - vl) / (2.0 * (self.a_max * self.b).sqrt())).max(0.0);
                let g = gap.max(0.05);
                self.a_max * (free - (s_star / g).powi(2))
            }
        }
    }
}

/// Something that occupies space in the world: the ego, a vehicle, cyclist, pedestrian or static object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// Mover id, stable over the log (0 is the ego).
    pub id: u32,
    pub kind: AgentKind,
    pub center: Point2,
    pub heading: f64,
    pub length: f64,
    pub width: f64,
    pub velocity: Point2,
    pub height: f64,
    /// Pedestrian: its position predicted 2 s ahead counts too (unless it keeps to a sidewalk).
    pub pedestrian: bool,
    /// A walker keeping to its sidewalk path: it does not step onto the road, so it counts where it is, not
    /// where a straight line would take it (at a corner, the tangent of its path leads across the road, and
    /// movers turning there stopped for walkers who never came).
    pub sidewalk: bool,
    /// The lane or connector a simulated vehicle drives on (its target lane during a lane change).
    pub lane: Option<MapId>,
}

impl Body {
    pub fn oriented_box(&self) -> OrientedBox {
        OrientedBox::new(Pose2::new(self.center.x, self.center.y, self.heading), self.length, self.width)
    }
    pub fn radius(&self) -> f64 {
        (self.length / 2.0).hypot(self.width / 2.0)
    }
}

/// The nearest obstacle ahead: gap from the front bumper and its speed along the path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Hit {
    pub gap: f64,
    pub speed: f64,
    pub id: u32,
}

/// A corridor along a path: from the front bumper at station `front` of `path[0]` for `lookahead` metres,
/// laterally `[lat_lo, lat_hi]` around the baselines.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Corridor {
    pub front: f64,
    /// Station of the mover's rear on `path[0]` (obstacles behind it are ignored).
    pub rear: f64,
    pub lookahead: f64,
    pub lat_lo: f64,
    pub lat_hi: f64,
    /// How far the mover's corners reach ahead of its reference point: on a curved piece the corridor widens
    /// on the outside by the off-tracking this gives ([`piece_off_tracking`]).
    pub reach: f64,
}

/// The nearest body in the corridor (by gap along the path), ignoring `me`.
pub(crate) fn nearest_in_corridor<'a>(
    map: &SimMap,
    path: &[MapId],
    c: &Corridor,
    me: u32,
    bodies: impl Iterator<Item = &'a Body>,
    origin: Point2,
) -> Option<Hit> {
    let mut best: Option<Hit> = None;
    let reach = c.lookahead + (c.front - c.rear) + 8.0;
    for b in bodies {
        let r = reach + b.radius();
        if b.id == me || dist2(b.center, origin) > r * r {
            continue;
        }
        let mut points = [Some(b.center), None];
        if b.pedestrian && !b.sidewalk {
            // Where a walker will be in 2 s counts while it walks towards the path's baseline (about to enter);
            // one walking away counts where it is.
            let ahead = b.center + b.velocity * 2.0;
            let toward = path.first().is_some_and(|id| {
                let piece = map.p(*id);
                project(piece, ahead).lateral.abs() < project(piece, b.center).lateral.abs()
            });
            if toward {
                points[1] = Some(ahead);
            }
        }
        for p in points.into_iter().flatten() {
            if let Some(h) = locate(map, path, c, b, p) {
                if best.is_none_or(|x| h.gap < x.gap) {
                    best = Some(h);
                }
            }
        }
    }
    best
}

/// Where `p` (the centre of body `b`, or a predicted one) lies in the corridor, if it does.
fn locate(map: &SimMap, path: &[MapId], c: &Corridor, b: &Body, p: Point2) -> Option<Hit> {
    let mut offset = 0.0;
    let margin = 6.0;
    for (k, id) in path.iter().enumerate() {
        let piece = map.p(*id);
        if offset > c.front + c.lookahead {
            break;
        }
        let start = offset;
        offset += piece.length;
        if p.x < piece.lo.x - margin
            || p.x > piece.hi.x + margin
            || p.y < piece.lo.y - margin
            || p.y > piece.hi.y + margin
        {
            continue;
        }
        let q = project(piece, p);
        let first = k == 0;
        let last = k + 1 == path.len();
        if (q.station < 0.0 && !first) || (q.station > piece.length && !last) {
            continue;
        }
        let dth = normalize_angle(b.heading - q.heading);
        let (s, co) = dth.sin_cos();
        let half_lat = (b.length / 2.0 * s).abs() + (b.width / 2.0 * co).abs();
        let half_lon = (b.length / 2.0 * co).abs() + (b.width / 2.0 * s).abs();
        let (extra_left, extra_right) = piece_off_tracking(piece, c.reach);
        if q.lateral + half_lat < c.lat_lo - extra_right || q.lateral - half_lat > c.lat_hi + extra_left {
            continue;
        }
        let station = start + q.station;
        if station + half_lon < c.rear || station - half_lon > c.front + c.lookahead {
            continue;
        }
        let gap = (station - half_lon - c.front).max(0.0);
        let along = Point2::from_angle(q.heading);
        return Some(Hit { gap, speed: b.velocity.dot(along).max(0.0), id: b.id });
    }
    None
}

/// Below this speed (m/s) a mover's lateral motion (a lane change, drifting back to the baseline) pauses: a car
/// does not move sideways while standing.
pub(crate) const LATERAL_MIN_SPEED: f64 = 0.5;

/// Half width of a lane for occupancy tests (the generator's default lane is 3.5 m wide).
pub(crate) const LANE_HALF_WIDTH: f64 = 1.75;
/// Id of the ego among the bodies.
pub const EGO_ID: u32 = 0;

/// The IDM that gap checks assume for the vehicles around.
const CHECK_IDM: Idm = Idm { a_max: 1.5, b: 2.0, headway: 1.2, s0: 2.0 };

/// Whether a mover of `length` whose centre would sit at station `s` of `lane` with speed `v` can move into that
/// lane: no body beside it, enough room to the one ahead, and the one behind need not brake harder than
/// 1.5 m/s². Bodies count as in the lane when they overlap it now or in 1.5 s, or when they drive on it.
/// Returns the gap to the nearest body ahead (infinite when none) when the move is safe.
#[allow(clippy::too_many_arguments)]
pub(crate) fn lane_change_gap(
    map: &SimMap,
    lane: MapId,
    s: f64,
    length: f64,
    v: f64,
    me: u32,
    origin: Point2,
    bodies: &[Body],
) -> Option<f64> {
    let piece = map.p(lane);
    let mut lead = f64::INFINITY;
    for b in bodies {
        if b.id == me || dist2(b.center, origin) > 90.0 * 90.0 {
            continue;
        }
        let mut in_lane = b.lane == Some(lane);
        let mut station = None;
        for p in [b.center, b.center + b.velocity * 1.5] {
            let q = project(piece, p);
            if q.station < -80.0 || q.station > piece.length + 80.0 {
                continue;
            }
            let dth = normalize_angle(b.heading - q.heading);
            let half_lat = (b.length / 2.0 * dth.sin()).abs() + (b.width / 2.0 * dth.cos()).abs();
            if q.lateral.abs() - half_lat < LANE_HALF_WIDTH - 0.1 {
                in_lane = true;
            }
            station.get_or_insert(q.station);
        }
        let Some(st) = station else { continue };
        if !in_lane {
            continue;
        }
        if b.pedestrian {
            return None;
        }
        let half = b.length / 2.0;
        let vb = b.velocity.norm();
        if st >= s {
            let gap = st - half - (s + length / 2.0);
            if gap < (0.8 * v).max(6.0) || CHECK_IDM.accel(v, v, Some((gap, vb))) < -2.0 {
                return None;
            }
            lead = lead.min(gap);
        } else {
            let gap = (s - length / 2.0) - (st + half);
            let mut need = (vb * 1.2 + (vb - v).max(0.0) * 1.5).max(6.0);
            if b.id == EGO_ID {
                need = need.max(12.0).max(vb * 2.0);
            }
            if gap < need || CHECK_IDM.accel(vb, vb, Some((gap, v))) < -1.5 {
                return None;
            }
        }
    }
    Some(lead)
}

/// Seconds to cover `dist` from speed `v`, accelerating at `a` up to `v_cap` and cruising after (a faster start
/// is taken at `v_cap`). The inverse of [`distance_in`].
pub(crate) fn time_to_cover(dist: f64, v: f64, a: f64, v_cap: f64) -> f64 {
    let v = v.min(v_cap).max(0.0);
    let ramp = (v_cap * v_cap - v * v) / (2.0 * a);
    if dist <= ramp {
        (-v + (v * v + 2.0 * a * dist).sqrt()) / a
    } else {
        (v_cap - v) / a + (dist - ramp) / v_cap
    }
}

/// Distance covered in `t` seconds from speed `v`, accelerating at `a` up to `v_cap` and cruising after (a
/// faster start is taken at `v_cap`). The inverse of [`time_to_cover`].
pub(crate) fn distance_in(t: f64, v: f64, a: f64, v_cap: f64) -> f64 {
    let v = v.min(v_cap).max(0.0);
    let ramp_t = (v_cap - v) / a;
    if t <= ramp_t {
        v * t + 0.5 * a * t * t
    } else {
        (v + v_cap) / 2.0 * ramp_t + v_cap * (t - ramp_t)
    }
}

/// Smooth 0 → 1 ramp (cubic smoothstep) for lateral lane-change motion.
pub(crate) fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Its derivative.
pub(crate) fn smoothstep_rate(x: f64) -> f64 {
    if !(0.0..=1.0).contains(&x) {
        return 0.0;
    }
    6.0 * x * (1.0 - x)
}

/// Squared distance (cheaper than `Point2::distance`, which calls `hypot`).
#[inline]
pub(crate) fn dist2(a: Point2, b: Point2) -> f64 {
    let d = a - b;
    d.x * d.x + d.y * d.y
}
