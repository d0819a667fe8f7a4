//! Turns a [`Layout`] into map layers and the simulation data of a [`GeneratedMap`].

use super::config::MapConfig;
use super::ids::{Ids, Layer};
use super::layout::{JunctionPlan, Layout, RoadPlan, ARM_ANGLES};
use super::path::{RefPath, Sampled, Seg};
use super::signals::{SignalPhase, SignalPlan};
use super::{turn_priority, ConnectorConflict, Crossing, GeneratedMap};
use drivestack_scene::map::{
    Area, Boundary, BoundaryKind, Intersection, Lane, LaneConnector, Roadblock, RoadblockConnector, StopLine,
    StopLineKind, TurnType,
};
use drivestack_scene::{MapId, MapLayers, Point2, Polygon, Polyline, Pose2};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::f64::consts::{FRAC_PI_2, PI};

/// How far the intersection polygon reaches into each arm past the lane ends.
const MOUTH_OVERLAP: f64 = 0.25;
/// How far the intersection polygon of a T reaches past the far-side curb, so that vehicles turning left out of
/// the stem into a single narrow lane have room for their front corner (the far-side walkway starts there).
const T_APRON: f64 = 1.0;
/// Lateral narrowing per side of connector polygons for the conflict test.
const CONFLICT_INSET: f64 = 0.1;
/// Inner control-point distance of left-turn Béziers, as a fraction of the distance to the corner where the
/// entry and exit lines meet.
const LEFT_CONTROL: f64 = 0.75;
/// Parking spot size.
const SPOT_W: f64 = 2.6;
const SPOT_L: f64 = 5.2;
/// How far roadblocks and road segments run on past the lane ends at the map's outer ends, so that a vehicle
/// entering or leaving the map is on drivable ground with its whole body (Pacifica: 4.05 m ahead of the rear
/// axle, 1.13 m behind).
const RUN_OUT: f64 = 6.0;
/// Half-width of the carpark driveway.
const DRIVEWAY_HALF: f64 = 3.5;

/// A roadblock id and its lane ids, leftmost first.
type Block = (MapId, Vec<MapId>);

/// The two roadblocks of a road piece.
#[derive(Debug, Clone)]
struct RoadBuilt {
    /// Forward (right of the reference, driving from s0 to s1).
    fwd: Block,
    /// Backward (left of the reference, driving from s1 to s0).
    bwd: Block,
}

struct Builder<'a> {
    cfg: &'a MapConfig,
    ids: Ids,
    l: MapLayers,
    lane_index: BTreeMap<MapId, usize>,
    rb_index: BTreeMap<MapId, usize>,
    sidewalk_paths: Vec<Polyline>,
    shoulder_spots: Vec<Pose2>,
    parking_spots: Vec<Pose2>,
    crossings: Vec<Crossing>,
    signals: Vec<SignalPlan>,
    conflicts: Vec<ConnectorConflict>,
    priorities: BTreeMap<MapId, u8>,
}

fn ring(left: Vec<Point2>, right: Vec<Point2>) -> Polygon {
    let mut pts = left;
    pts.extend(right.into_iter().rev());
    Polygon::new(pts)
}

fn boundary_kind(j: u32, n: u32) -> BoundaryKind {
    if j == 0 {
        BoundaryKind::Median
    } else if j == n {
        BoundaryKind::RoadEdge
    } else {
        BoundaryKind::LaneDivider
    }
}

pub(crate) fn build(cfg: &MapConfig, name: &str, layout: &Layout, rng: &mut ChaCha8Rng) -> GeneratedMap {
    let mut b = Builder {
        cfg,
        ids: Ids::default(),
        l: MapLayers { name: name.to_string(), ..MapLayers::default() },
        lane_index: BTreeMap::new(),
        rb_index: BTreeMap::new(),
        sidewalk_paths: Vec::new(),
        shoulder_spots: Vec::new(),
        parking_spots: Vec::new(),
        crossings: Vec::new(),
        signals: Vec::new(),
        conflicts: Vec::new(),
        priorities: BTreeMap::new(),
    };
    let built: Vec<RoadBuilt> = layout.roads.iter().map(|r| b.road(r)).collect();
    for (ri, r) in layout.roads.iter().enumerate() {
        let carpark_here = layout.carpark.as_ref().filter(|c| c.road == ri).map(|c| (c.station, c.side));
        b.shoulders(r, carpark_here, rng);
    }
    for jp in &layout.junctions {
        b.junction(jp, layout, &built, rng);
    }
    if let Some(c) = &layout.carpark {
        b.carpark(&layout.roads[c.road], c);
    }
    GeneratedMap {
        layers: b.l,
        signals: b.signals,
        crossings: b.crossings,
        sidewalk_paths: b.sidewalk_paths,
        parking_spots: b.parking_spots,
        shoulder_spots: b.shoulder_spots,
        conflicts: b.conflicts,
        priorities: b.priorities,
    }
}

impl Builder<'_> {
    fn area(&mut self, layer: Layer, polygon: Polygon) -> MapId {
        let a = Area { id: self.ids.next(layer), polygon };
        let id = a.id;
        match layer {
            Layer::Crosswalk => self.l.crosswalks.push(a),
            Layer::Walkway => self.l.walkways.push(a),
            Layer::CarparkArea => self.l.carpark_areas.push(a),
            Layer::GenericDrivable => self.l.generic_drivable_areas.push(a),
            Layer::RoadSegment => self.l.road_segments.push(a),
            other => unreachable!("{other:?} is not an area layer"),
        }
        id
    }

    /// One road piece: road segment, two roadblocks with lanes and boundaries, walkways, sidewalk paths.
    fn road(&mut self, r: &RoadPlan) -> RoadBuilt {
        let w = self.cfg.lane_width;
        let sw = self.cfg.sidewalk_width;
        let n = r.lanes;
        let half = n as f64 * w;
        let grid = r.path.grid(r.s0, r.s1, half + sw, self.cfg.vertex_spacing);
        let rgrid: Vec<f64> = grid.iter().rev().copied().collect();
        // Offset line in forward order, extended straight by the run-out at dead ends.
        let edge = |d: f64| {
            let mut pts = r.path.line(&grid, d);
            if r.dead_start {
                let dir = Point2::from_angle(r.path.pose_at(r.s0).heading);
                pts.insert(0, r.path.point(r.s0, d) - dir * RUN_OUT);
            }
            if r.dead_end {
                let dir = Point2::from_angle(r.path.pose_at(r.s1).heading);
                pts.push(r.path.point(r.s1, d) + dir * RUN_OUT);
            }
            pts
        };
        let rev = |mut v: Vec<Point2>| {
            v.reverse();
            v
        };
        self.area(Layer::RoadSegment, ring(edge(half), edge(-half)));
        let mut dirs = Vec::with_capacity(2);
        for (g, sign) in [(&grid, -1.0), (&rgrid, 1.0)] {
            let rb_id = self.ids.next(Layer::Roadblock);
            let bounds: Vec<MapId> = (0..=n)
                .map(|j| {
                    let id = self.ids.next(Layer::Boundary);
                    let line = Polyline::new(r.path.line(g, sign * j as f64 * w));
                    self.l.boundaries.push(Boundary { id, kind: boundary_kind(j, n), line });
                    id
                })
                .collect();
            let lane_ids: Vec<MapId> = (0..n).map(|_| self.ids.next(Layer::Lane)).collect();
            for i in 0..n {
                let d = |k: f64| sign * k * w;
                let lane = Lane {
                    id: lane_ids[i as usize],
                    roadblock_id: rb_id,
                    index: i,
                    polygon: ring(r.path.line(g, d(i as f64)), r.path.line(g, d(i as f64 + 1.0))),
                    baseline: Polyline::new(r.path.line(g, d(i as f64 + 0.5))),
                    speed_limit_mps: Some(r.speed),
                    left_boundary_id: bounds[i as usize],
                    right_boundary_id: bounds[i as usize + 1],
                    left_neighbor: i.checked_sub(1).map(|k| lane_ids[k as usize]),
                    right_neighbor: (i + 1 < n).then(|| lane_ids[i as usize + 1]),
                    outgoing_connectors: Vec::new(),
                    incoming_connectors: Vec::new(),
                };
                self.lane_index.insert(lane.id, self.l.lanes.len());
                self.l.lanes.push(lane);
            }
            let polygon = if sign < 0.0 { ring(edge(0.0), edge(-half)) } else { ring(rev(edge(0.0)), rev(edge(half))) };
            self.rb_index.insert(rb_id, self.l.roadblocks.len());
            self.l.roadblocks.push(Roadblock {
                id: rb_id,
                polygon,
                lane_ids: lane_ids.clone(),
                incoming: Vec::new(),
                outgoing: Vec::new(),
            });
            dirs.push((rb_id, lane_ids));
        }
        for side in [1.0, -1.0] {
            let inner = r.path.line(&grid, side * half);
            let outer = r.path.line(&grid, side * (half + sw));
            self.area(Layer::Walkway, ring(inner, outer));
            self.sidewalk_paths.push(Polyline::new(r.path.line(&grid, side * (half + sw / 2.0))));
        }
        let bwd = dirs.pop().expect("two directions");
        let fwd = dirs.pop().expect("two directions");
        RoadBuilt { fwd, bwd }
    }

    /// Shoulder spots along both road edges, every 10–20 m, 5 m clear of the piece ends and 8 m of a driveway.
    fn shoulders(&mut self, r: &RoadPlan, carpark: Option<(f64, f64)>, rng: &mut ChaCha8Rng) {
        let half = r.lanes as f64 * self.cfg.lane_width;
        for side in [-1.0, 1.0] {
            let mut s = r.s0 + 5.0 + rng.random_range(0.0..5.0);
            while s < r.s1 - 5.0 {
                let near_driveway = carpark.is_some_and(|(cs, cside)| cside == side && (s - cs).abs() < 8.0);
                if !near_driveway {
                    let p = r.path.point(s, side * (half + 0.5));
                    let h = r.path.pose_at(s).heading + if side > 0.0 { PI } else { 0.0 };
                    self.shoulder_spots.push(Pose2::new(p.x, p.y, drivestack_scene::geom::normalize_angle(h)));
                }
                s += rng.random_range(10.0..20.0);
            }
        }
    }

    fn lane(&self, id: MapId) -> &Lane {
        &self.l.lanes[self.lane_index[&id]]
    }

    fn junction(&mut self, jp: &JunctionPlan, layout: &Layout, built: &[RoadBuilt], rng: &mut ChaCha8Rng) {
        let cfg = self.cfg;
        let w = cfg.lane_width;
        let m = cfg.intersection_margin;
        let sw = cfg.sidewalk_width;
        let frame = jp.pose;
        let arm_pt = |a: usize, x: f64, y: f64| frame.transform_point(Point2::new(x, y).rotate(ARM_ANGLES[a]));
        let present: Vec<usize> = (0..4).filter(|&a| jp.arms[a].is_some()).collect();
        let next_present = |a: usize| (1..4).map(|k| (a + k) % 4).find(|b| jp.arms[*b].is_some()).expect("≥2 arms");
        let (h, wh) = (jp.mouth, jp.half_width);

        // Fillet arc between arm a and the next arm a+1 (counter-clockwise): centre, then points from a's curb
        // end to (a+1)'s curb end.
        let fillet = |a: usize| -> (Point2, Vec<Point2>) {
            let b = (a + 1) % 4;
            let c = arm_pt(a, h[a], h[b]);
            let n = ((m * FRAC_PI_2) / cfg.vertex_spacing).ceil().max(4.0) as usize;
            let base = frame.heading + ARM_ANGLES[a];
            let pts = (0..=n)
                .map(|k| {
                    let ang = base - FRAC_PI_2 - FRAC_PI_2 * k as f64 / n as f64;
                    c + Point2::from_angle(ang) * m
                })
                .collect();
            (c, pts)
        };

        // Intersection polygon.
        let mut poly = Vec::new();
        for &a in &present {
            poly.push(arm_pt(a, h[a], -wh[a]));
            poly.push(arm_pt(a, h[a] + MOUTH_OVERLAP, -wh[a]));
            poly.push(arm_pt(a, h[a] + MOUTH_OVERLAP, wh[a]));
            poly.push(arm_pt(a, h[a], wh[a]));
            let b = next_present(a);
            if b == (a + 1) % 4 {
                let (_, arc) = fillet(a);
                poly.extend(arc[1..arc.len() - 1].iter().copied());
            } else {
                poly.push(arm_pt(a, h[a], wh[a] + T_APRON));
                poly.push(arm_pt(b, h[b], -(wh[b] + T_APRON)));
            }
        }
        let int_id = self.ids.next(Layer::Intersection);
        self.l.intersections.push(Intersection { id: int_id, polygon: Polygon::new(poly), signalized: true });

        // Corner pads, far-side strips and corner sidewalk paths.
        let c_off = cfg.crosswalk_center_offset();
        for &a in &present {
            let b = next_present(a);
            if b == (a + 1) % 4 {
                let (c, arc) = fillet(a);
                let mut pad = vec![c];
                pad.extend(arc);
                self.area(Layer::Walkway, Polygon::new(pad));
            } else {
                let strip = vec![
                    arm_pt(a, h[a], wh[a] + T_APRON),
                    arm_pt(b, h[b], -(wh[b] + T_APRON)),
                    arm_pt(b, h[b], -(wh[b] + T_APRON + sw)),
                    arm_pt(a, h[a], wh[a] + T_APRON + sw),
                ];
                self.area(Layer::Walkway, Polygon::new(strip));
            }
            let y = sw / 2.0;
            self.sidewalk_paths.push(Polyline::new(vec![
                arm_pt(a, h[a], wh[a] + y),
                arm_pt(a, h[a] - c_off, wh[a] + y),
                arm_pt(b, h[b] - c_off, -(wh[b] + y)),
                arm_pt(b, h[b], -(wh[b] + y)),
            ]));
        }

        // Inbound / outbound roadblocks per arm.
        let ends = |a: usize| -> (&Block, &Block) {
            let arm = jp.arms[a].expect("present arm");
            let rb = &built[arm.road];
            if arm.at_start {
                (&rb.bwd, &rb.fwd)
            } else {
                (&rb.fwd, &rb.bwd)
            }
        };

        // Stop lines per inbound lane.
        let mut stop_of_lane: BTreeMap<MapId, usize> = BTreeMap::new();
        for &a in &present {
            let (inb, _) = ends(a);
            for (i, &lane) in inb.1.iter().enumerate() {
                let (y0, y1) = (i as f64 * w, (i + 1) as f64 * w);
                let x0 = h[a] - cfg.stop_line_depth;
                let polygon =
                    Polygon::new(vec![arm_pt(a, h[a], y0), arm_pt(a, h[a], y1), arm_pt(a, x0, y1), arm_pt(a, x0, y0)]);
                let id = self.ids.next(Layer::StopLine);
                stop_of_lane.insert(lane, self.l.stop_lines.len());
                self.l.stop_lines.push(StopLine {
                    id,
                    polygon,
                    kind: StopLineKind::TrafficLight,
                    lane_connector_ids: Vec::new(),
                });
            }
        }

        // Crosswalks and their walking paths.
        let mut crosswalk_of_arm = [None; 4];
        for &a in &present {
            let x1 = h[a] - cfg.stop_line_depth - 0.5;
            let x0 = x1 - cfg.crosswalk_width;
            let polygon = Polygon::new(vec![
                arm_pt(a, x1, -wh[a]),
                arm_pt(a, x1, wh[a]),
                arm_pt(a, x0, wh[a]),
                arm_pt(a, x0, -wh[a]),
            ]);
            let id = self.area(Layer::Crosswalk, polygon);
            crosswalk_of_arm[a] = Some(self.l.crosswalks.len() - 1);
            let start = arm_pt(a, h[a] - c_off, -(wh[a] + sw / 2.0));
            let end = arm_pt(a, h[a] - c_off, wh[a] + sw / 2.0);
            let path = Polyline::new(vec![start, end]).resample(cfg.vertex_spacing);
            self.crossings.push(Crossing { crosswalk_id: id, intersection_id: int_id, path, connectors: Vec::new() });
        }

        // Lane connectors, one roadblock connector per (from, to) roadblock pair.
        struct Made {
            id: MapId,
            from_lane: MapId,
            to_lane: MapId,
            sp: Sampled,
            phase: usize,
        }
        let mut made: Vec<Made> = Vec::new();
        for &a in &present {
            for &bb in &present {
                if a == bb {
                    continue;
                }
                let turn = match (bb + 4 - a) % 4 {
                    2 => TurnType::Straight,
                    3 => TurnType::Left,
                    _ => TurnType::Right,
                };
                let (inb, _) = ends(a);
                let (_, outb) = ends(bb);
                let (na, nb) = (inb.1.len(), outb.1.len());
                let pairs: Vec<(usize, usize)> = match turn {
                    TurnType::Straight => (0..na.min(nb)).map(|i| (i, i)).collect(),
                    TurnType::Left => vec![(0, 0)],
                    TurnType::Right => vec![(na - 1, nb - 1)],
                };
                let rbc_id = self.ids.next(Layer::RoadblockConnector);
                let speed = match turn {
                    TurnType::Straight => {
                        if jp.arms[a].is_some_and(|r| layout.roads[r.road].arterial) {
                            cfg.arterial_speed_limit
                        } else {
                            cfg.cross_speed_limit
                        }
                    }
                    _ => cfg.turn_speed_limit.min(cfg.cross_speed_limit.max(cfg.arterial_speed_limit)),
                };
                let first = made.len();
                for (i, j) in pairs {
                    let (from_lane, to_lane) = (inb.1[i], outb.1[j]);
                    let p0 = Point2::new(h[a], (i as f64 + 0.5) * w).rotate(ARM_ANGLES[a]);
                    let p3 = Point2::new(h[bb], -(j as f64 + 0.5) * w).rotate(ARM_ANGLES[bb]);
                    let h0 = ARM_ANGLES[a] + PI;
                    let (u0, u3) = (Point2::from_angle(h0), Point2::from_angle(ARM_ANGLES[bb]));
                    let start_pose = frame.compose(Pose2::new(p0.x, p0.y, h0));
                    let (din, dout) = ((p3 - p0).dot(u0), (p3 - p0).dot(u3));
                    let sp = match turn {
                        TurnType::Straight => Sampled::from_ref(
                            &RefPath::new(start_pose, [Seg::Straight(din)]),
                            cfg.vertex_spacing,
                            w / 2.0,
                        ),
                        TurnType::Right => {
                            // A quarter circle about the fillet centre (din = dout = m + w/2 for the rightmost lanes).
                            let r = din.min(dout);
                            let segs = [
                                Seg::Straight(din - r),
                                Seg::Arc { length: r * FRAC_PI_2, curvature: -1.0 / r },
                                Seg::Straight(dout - r),
                            ];
                            Sampled::from_ref(&RefPath::new(start_pose, segs), cfg.vertex_spacing, w / 2.0)
                        }
                        TurnType::Left => {
                            // A cubic Bézier whose curvature vanishes towards both ends, so the body is aligned
                            // with the exit lane before its front corner reaches the far curb.
                            let end = frame.transform_point(p3);
                            let end_h = frame.heading + ARM_ANGLES[bb];
                            Sampled::bezier(
                                start_pose,
                                end,
                                end_h,
                                LEFT_CONTROL * din,
                                LEFT_CONTROL * dout,
                                cfg.vertex_spacing,
                                w / 2.0,
                            )
                        }
                    };
                    let mut base = sp.pts.clone();
                    let (start, end) = (
                        self.lane(from_lane).baseline.last().expect("lane baseline"),
                        self.lane(to_lane).baseline.first().expect("lane baseline"),
                    );
                    let nb_pts = base.len();
                    base[0] = start;
                    base[nb_pts - 1] = end;
                    let polygon = ring(sp.line(w / 2.0), sp.line(-w / 2.0));
                    let id = self.ids.next(Layer::LaneConnector);
                    let stop = stop_of_lane[&from_lane];
                    self.l.stop_lines[stop].lane_connector_ids.push(id);
                    let stop_id = self.l.stop_lines[stop].id;
                    self.l.lane_connectors.push(LaneConnector {
                        id,
                        roadblock_connector_id: rbc_id,
                        from_lane,
                        to_lane,
                        turn,
                        polygon,
                        baseline: Polyline::new(base),
                        speed_limit_mps: Some(speed),
                        intersection_id: Some(int_id),
                        stop_line_ids: vec![stop_id],
                    });
                    let fl = self.lane_index[&from_lane];
                    self.l.lanes[fl].outgoing_connectors.push(id);
                    let tl = self.lane_index[&to_lane];
                    self.l.lanes[tl].incoming_connectors.push(id);
                    self.priorities.insert(id, turn_priority(turn));
                    let phase = if a == 0 || a == 2 { 0 } else { 1 };
                    made.push(Made { id, from_lane, to_lane, sp, phase });
                }
                let (lm, rm) = (&made[first], &made[made.len() - 1]);
                let polygon = ring(lm.sp.line(w / 2.0), rm.sp.line(-w / 2.0));
                self.l.roadblock_connectors.push(RoadblockConnector {
                    id: rbc_id,
                    polygon,
                    from_roadblock: inb.0,
                    to_roadblock: outb.0,
                    intersection_id: Some(int_id),
                    lane_connector_ids: made[first..].iter().map(|c| c.id).collect(),
                });
                let fi = self.rb_index[&inb.0];
                self.l.roadblocks[fi].outgoing.push(rbc_id);
                let ti = self.rb_index[&outb.0];
                self.l.roadblocks[ti].incoming.push(rbc_id);
            }
        }

        // Conflicts between connectors from different lanes.
        let inset = w / 2.0 - CONFLICT_INSET;
        let narrow: Vec<Polygon> = made.iter().map(|c| ring(c.sp.line(inset), c.sp.line(-inset))).collect();
        for i in 0..made.len() {
            for j in i + 1..made.len() {
                if made[i].from_lane != made[j].from_lane && narrow[i].intersects(&narrow[j]) {
                    let (a, b) = (made[i].id.min(made[j].id), made[i].id.max(made[j].id));
                    let merge = made[i].to_lane == made[j].to_lane;
                    self.conflicts.push(ConnectorConflict { intersection_id: int_id, a, b, merge });
                }
            }
        }

        // Connectors crossing each crosswalk.
        let first_crossing = self.crossings.len() - present.len();
        for (k, &a) in present.iter().enumerate() {
            let cw = &self.l.crosswalks[crosswalk_of_arm[a].expect("crosswalk per arm")].polygon;
            let conns: Vec<MapId> = made
                .iter()
                .filter(|c| self.l.lane_connectors.iter().any(|lc| lc.id == c.id && lc.polygon.intersects(cw)))
                .map(|c| c.id)
                .collect();
            self.crossings[first_crossing + k].connectors = conns;
        }

        // Signal plan: phase 0 = arterial (arms east/west), phase 1 = cross street; pedestrians cross the red
        // arms.
        let mut phases = Vec::with_capacity(2);
        for phase in 0..2 {
            let mut green: Vec<MapId> = made.iter().filter(|c| c.phase == phase).map(|c| c.id).collect();
            green.sort_unstable();
            let walk_arms: &[usize] = if phase == 0 { &[1, 3] } else { &[0, 2] };
            let mut walk: Vec<MapId> =
                walk_arms.iter().filter_map(|&a| crosswalk_of_arm[a].map(|i| self.l.crosswalks[i].id)).collect();
            walk.sort_unstable();
            let range = if phase == 0 { cfg.arterial_green_s } else { cfg.green_s };
            let green_s = if range[1] > range[0] { rng.random_range(range[0]..range[1]) } else { range[0] };
            phases.push(SignalPhase {
                green_connectors: green,
                walk_crosswalks: walk,
                green_s,
                yellow_s: cfg.yellow_s,
                all_red_s: cfg.all_red_s,
            });
        }
        let cycle: f64 = phases.iter().map(|p| p.green_s + p.yellow_s + p.all_red_s).sum();
        let offset_s = rng.random_range(0.0..cycle);
        self.signals.push(SignalPlan { intersection_id: int_id, offset_s, phases });
    }

    fn carpark(&mut self, host: &RoadPlan, c: &super::layout::CarparkPlan) {
        let frame = host.path.pose_at(c.station);
        let half = host.lanes as f64 * self.cfg.lane_width;
        let near = half + c.setback;
        let at = |x: f64, lat: f64| frame.transform_point(Point2::new(x, c.side * lat));
        let rect =
            |x0: f64, x1: f64, l0: f64, l1: f64| Polygon::new(vec![at(x0, l0), at(x1, l0), at(x1, l1), at(x0, l1)]);
        let hl = c.length / 2.0;
        self.area(Layer::CarparkArea, rect(-hl, hl, near, near + c.depth));
        self.area(Layer::GenericDrivable, rect(-DRIVEWAY_HALF, DRIVEWAY_HALF, half - 0.5, near + 0.5));
        let n = ((c.length - 3.0) / SPOT_W).floor() as usize;
        let x_start = -(n as f64) * SPOT_W / 2.0 + SPOT_W / 2.0;
        for row in 0..2 {
            let (lat, heading) = if row == 0 {
                (near + 1.0 + SPOT_L / 2.0, -c.side * FRAC_PI_2)
            } else {
                (near + c.depth - 1.0 - SPOT_L / 2.0, c.side * FRAC_PI_2)
            };
            for k in 0..n {
                let x = x_start + k as f64 * SPOT_W;
                if row == 0 && x.abs() < DRIVEWAY_HALF + SPOT_W / 2.0 {
                    continue;
                }
                let p = at(x, lat);
                let hdg = drivestack_scene::geom::normalize_angle(frame.heading + heading);
                self.parking_spots.push(Pose2::new(p.x, p.y, hdg));
            }
        }
    }
}
