//! Per-proposal sub-metrics on the 41 simulated states (PDMS.md §4; navsim `PDMScorer`): ego areas, NC, DAC,
//! DDC, TLC, raw progress, TTC, LK and comfort. Everything here is independent of the other proposals of a
//! scoring call; only EP's normalisation couples them (see [`crate::score`]).

use crate::box_shape::{corners_at, BoxShape};
use crate::centerline::Centerline;
use crate::comfort::{comfort_checks, comfort_checks_v1};
use crate::context::{ego_footprint, DrivableMap, EgoArea, Observation, Version};
use crate::savgol::hypot;
use crate::state::{idx, State, DT, NUM_STATES};
use drivestack_scene::geom::{OrientedBox, Point2, Pose2};

/// Thresholds (`get_collision_type`, `PDMScorerConfig`).
const STOPPED_SPEED_COLLISION: f64 = 5e-2;
const STOPPED_SPEED_TTC: f64 = 5e-3;
const TTC_OFFSETS: [usize; 4] = [0, 3, 6, 9];
const DDC_HORIZON: usize = 10;
const DDC_COMPLIANCE: f64 = 2.0;
const DDC_VIOLATION: f64 = 6.0;
const LK_DEVIATION: f64 = 0.5;
const LK_WINDOW: usize = 20;

/// Everything the scorer computes for one proposal before EP normalisation and aggregation.
#[derive(Debug, Clone, PartialEq)]
pub struct ProposalEval {
    /// No at-fault collision: 0, 0.5 (static object) or 1.
    pub nc: f64,
    pub dac: f64,
    /// Driving direction compliance: 0, 0.5 or 1.
    pub ddc: f64,
    /// Traffic light compliance (v2; 1 in v1, which has no lights).
    pub tlc: f64,
    pub ttc: f64,
    /// Lane keeping (v2 only; computed for v1 too but unused there).
    pub lk: f64,
    /// v2: history comfort (14 history + 41 states, 1 without history); v1: comfort C on the 41 states.
    pub comfort: f64,
    /// Centerline progress of the footprint centre, clipped at 0 (m).
    pub progress_raw: f64,
    /// First step of an at-fault collision.
    pub at_fault_collision_step: Option<usize>,
    /// First ego step of a TTC violation.
    pub ttc_violation_step: Option<usize>,
    pub ego_areas: Vec<EgoArea>,
    pub centers: Vec<Point2>,
    /// (step, track token index) of every agent box touching the footprint (red lights excluded).
    pub contacts: Vec<(usize, u32)>,
    /// The six comfort checks on the 41 states (v1.1's variant for v1, see [`crate::comfort`]).
    pub comfort_checks_41: [bool; 6],
    /// The six checks on history + states (v2 with history).
    pub comfort_checks_history: Option<[bool; 6]>,
}

impl ProposalEval {
    /// Product of the multiplicative metrics that mask progress (v1 NC·DAC, v2 NC·DAC·DDC·TLC).
    pub fn multiplicative(&self, version: Version) -> f64 {
        match version {
            Version::V1 => self.nc * self.dac,
            Version::V2 => self.nc * self.dac * self.ddc * self.tlc,
        }
    }
}

/// Relative angle of `agent` seen from the rear-axle `ego` pose (`get_agent_relative_angle`): NaN for a
/// zero-length vector, as in numpy.
fn relative_angle(ego: Pose2, agent: Point2) -> f64 {
    let (ax, ay) = (agent.x - ego.x, agent.y - ego.y);
    let n = ax.hypot(ay);
    let (s, c) = ego.heading.sin_cos();
    (c * (ax / n) + s * (ay / n)).acos()
}

fn pose(s: &State) -> Pose2 {
    Pose2::new(s[idx::X], s[idx::Y], s[idx::HEADING])
}

/// Evaluates one simulated proposal (41 states). `history` = the 14 HC history states (v2).
pub fn evaluate(
    states: &[State],
    map: &DrivableMap,
    obs: &Observation,
    centerline: &Centerline,
    history: Option<&[State]>,
    version: Version,
) -> ProposalEval {
    debug_assert_eq!(states.len(), NUM_STATES);
    let (boxes, shapes): (Vec<OrientedBox>, Vec<BoxShape>) = states.iter().map(ego_footprint).unzip();
    let centers: Vec<Point2> = boxes.iter().map(|b| b.center.position()).collect();
    let ego_areas: Vec<EgoArea> = shapes
        .iter()
        .zip(&centers)
        .zip(states)
        .map(|((b, &c), s)| map.ego_area(&b.corners, c, Point2::new(s[idx::X], s[idx::Y])))
        .collect();
    let speeds: Vec<f64> = states.iter().map(|s| hypot(s[idx::VX], s[idx::VY])).collect();
    let n_tracks = obs.tracks.len();

    // NC and TLC (§4.3, §4.6).
    let mut nc: f64 = 1.0;
    let mut tlc = 1.0;
    let mut at_fault = None;
    let mut ignored = vec![false; n_tracks];
    let mut contacts = Vec::new();
    for t in 0..NUM_STATES {
        let shape = &shapes[t];
        for o in &obs.steps[t] {
            if !(o.overlaps_bounds(shape.lo, shape.hi) && o.touches(shape)) {
                continue;
            }
            if o.is_red_light() {
                tlc = 0.0;
                continue;
            }
            contacts.push((t, o.track));
            let ti = o.track as usize;
            if ignored[ti] {
                continue;
            }
            let track = &obs.tracks[ti];
            let area = ego_areas[t];
            let lateral_at_fault = area.multiple_lanes || area.non_drivable;
            // get_collision_type
            let at_fault_here = if speeds[t] <= STOPPED_SPEED_COLLISION {
                false // STOPPED_EGO
            } else if track.stopped {
                true // STOPPED_TRACK
            } else if relative_angle(pose(&states[t]), o.centroid()) > 150f64.to_radians() {
                false // ACTIVE_REAR
            } else {
                let (fl, fr) = (shape.corners[0], shape.corners[3]);
                // ACTIVE_FRONT, else ACTIVE_LATERAL (at fault only outside the own lane).
                o.polygon.intersects_segment(fl, fr) || lateral_at_fault
            };
            if at_fault_here {
                nc = nc.min(if track.kind.is_agent() { 0.0 } else { 0.5 });
                at_fault = Some(at_fault.map_or(t, |s: usize| s.min(t)));
            } else {
                ignored[ti] = true;
            }
        }
    }
    if version == Version::V1 {
        tlc = 1.0;
    }

    // DAC (§4.4).
    let dac = if ego_areas.iter().any(|a| a.non_drivable) { 0.0 } else { 1.0 };

    // DDC (§4.5).
    let mut progress = vec![0.0; NUM_STATES];
    for t in 1..NUM_STATES {
        let d = centers[t] - centers[t - 1];
        let exempt = version == Version::V2 && ego_areas[t].center_in_intersection;
        if ego_areas[t].oncoming && !exempt {
            progress[t] = (d.x * d.x + d.y * d.y).sqrt();
        }
    }
    let max_window = (0..NUM_STATES)
        .map(|t| crate::savgol::np_sum(&progress[t.saturating_sub(DDC_HORIZON)..=t]))
        .fold(0.0f64, f64::max);
    let ddc = if max_window < DDC_COMPLIANCE {
        1.0
    } else if max_window < DDC_VIOLATION {
        0.5
    } else {
        0.0
    };

    // Raw progress (§4.7).
    let p0 = centerline.project(centers[0]);
    let p1 = centerline.project(centers[NUM_STATES - 1]);
    let progress_raw = (p1 - p0).max(0.0);

    // TTC (§4.8).
    let last_t = match version {
        Version::V1 => NUM_STATES - 1,
        Version::V2 => NUM_STATES - 1 - TTC_OFFSETS[3],
    };
    let mut ttc = 1.0;
    let mut ttc_step = None;
    let mut ttc_ignored = vec![false; n_tracks];
    'time: for t in 0..=last_t {
        let s = &states[t];
        let (sh, ch) = s[idx::HEADING].sin_cos();
        let dxy = Point2::new(ch * speeds[t], sh * speeds[t]);
        let ego_pose = pose(s);
        for &off in &TTC_OFFSETS {
            let step = t + off;
            let Some(objects) = obs.steps.get(step) else { continue };
            let dt = off as f64 * DT;
            let shift = dxy * dt;
            let b = &boxes[t];
            let (lo, hi) = (shapes[t].lo + shift, shapes[t].hi + shift);
            // The footprint moved by `shift` (corners as `OrientedBox::new(moved centre).corners()`), built on
            // the first object whose bounds meet the moved bounds.
            let mut moved: Option<BoxShape> = None;
            let axes = shapes[t].axes;
            for o in objects {
                if o.is_red_light() || !o.overlaps_bounds(lo, hi) {
                    continue;
                }
                let m = moved.get_or_insert_with(|| {
                    let c = Point2::new(b.center.x + shift.x, b.center.y + shift.y);
                    BoxShape { corners: corners_at(c, axes[0], b.length, b.width), axes, lo, hi }
                });
                if !o.touches(m) {
                    continue;
                }
                let ti = o.track as usize;
                if ttc_ignored[ti] || speeds[t] < STOPPED_SPEED_TTC {
                    continue;
                }
                let area = ego_areas[t];
                let angle = relative_angle(ego_pose, o.centroid());
                let ahead = angle < 30f64.to_radians();
                let behind = angle > 150f64.to_radians();
                let risky = area.multiple_lanes || area.non_drivable || area.rear_axle_in_intersection;
                if ahead || (risky && !behind) {
                    ttc = 0.0;
                    ttc_step = Some(t);
                    break 'time;
                }
                ttc_ignored[ti] = true;
            }
        }
    }

    // LK (§4.11).
    let mut lk = 1.0;
    let mut count = 0usize;
    for t in 0..NUM_STATES {
        if ego_areas[t].center_in_intersection {
            continue;
        }
        if centerline.farther_than(centers[t], LK_DEVIATION) {
            count += 1;
        } else {
            count = 0;
        }
        if count >= LK_WINDOW {
            lk = 0.0;
            break;
        }
    }

    // Comfort (§4.9).
    let comfort_checks_41 = match version {
        Version::V1 => comfort_checks_v1(states),
        Version::V2 => comfort_checks(states),
    };
    let all = |c: &[bool; 6]| if c.iter().all(|&b| b) { 1.0 } else { 0.0 };
    let (comfort, comfort_checks_history) = match (version, history) {
        (Version::V1, _) => (all(&comfort_checks_41), None),
        (Version::V2, None) => (1.0, None),
        (Version::V2, Some(h)) => {
            let padded: Vec<State> = h.iter().chain(states.iter()).copied().collect();
            let checks = comfort_checks(&padded);
            (all(&checks), Some(checks))
        }
    };

    ProposalEval {
        nc,
        dac,
        ddc,
        tlc,
        ttc,
        lk,
        comfort,
        progress_raw,
        at_fault_collision_step: at_fault,
        ttc_violation_step: ttc_step,
        ego_areas,
        centers,
        contacts,
        comfort_checks_41,
        comfort_checks_history,
    }
}
