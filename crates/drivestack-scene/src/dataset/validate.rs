//! Rules one scene or one map must follow, shared by the writer (which refuses violations) and the checker
//! (which reports them). Each problem is `(field path, message)`, field paths as in the file
//! (`scene.frames[2].ego.pose`).

use crate::geom::{Point2, Polygon, Polyline, Pose2, Pose3};
use crate::map::MapLayers;
use crate::scene::Scene;
use std::collections::{BTreeMap, BTreeSet};

/// Seconds between frames: NAVSIM's 2 Hz.
pub(crate) const FRAME_INTERVAL_US: i64 = 500_000;
/// Accepted deviation of a frame interval (real logs jitter by a few milliseconds).
pub(crate) const FRAME_INTERVAL_TOLERANCE_US: i64 = 100_000;

pub(crate) type FieldProblems = Vec<(String, String)>;

/// Whether `s` can be a file name in a dataset: non-empty, at most 200 bytes, only ASCII letters, digits, `-`,
/// `_` and `.`, not starting with `.` (log names, map names, scene and frame tokens, split names).
pub fn is_safe_name(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 200
        && !s.starts_with('.')
        && s.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_' || b == b'.')
}

/// Whether a path relative to the dataset root is made of safe names (no `..`, no absolute paths).
pub(crate) fn is_safe_rel_path(s: &str) -> bool {
    !s.is_empty() && s.split('/').all(is_safe_name)
}

fn name_problem(out: &mut FieldProblems, field: &str, value: &str) {
    if !is_safe_name(value) {
        out.push((
            field.to_string(),
            format!("{value:?} is not a safe file name (ASCII letters, digits, '-', '_', '.'; not starting with '.')"),
        ));
    }
}

fn finite(out: &mut FieldProblems, field: impl FnOnce() -> String, values: &[f64]) {
    if values.iter().any(|v| !v.is_finite()) {
        out.push((field(), format!("non-finite number in {values:?}")));
    }
}

fn pose(out: &mut FieldProblems, field: impl FnOnce() -> String, p: Pose2) {
    finite(out, field, &[p.x, p.y, p.heading]);
}

fn point(out: &mut FieldProblems, field: impl FnOnce() -> String, p: Point2) {
    finite(out, field, &[p.x, p.y]);
}

fn pose3(out: &mut FieldProblems, field: &str, p: &Pose3) {
    let mut v: Vec<f64> = p.rotation.iter().flatten().copied().collect();
    v.extend(p.translation);
    finite(out, || field.to_string(), &v);
}

/// Every rule a scene breaks on its own (without the map or the rest of the dataset).
pub(crate) fn scene_problems(scene: &Scene) -> FieldProblems {
    let mut out = FieldProblems::new();
    name_problem(&mut out, "scene.token", &scene.token);
    name_problem(&mut out, "scene.log_name", &scene.log_name);
    name_problem(&mut out, "scene.map_name", &scene.map_name);
    let expected = scene.num_history_frames + scene.num_future_frames;
    if scene.num_history_frames == 0 {
        out.push(("scene.num_history_frames".into(), "must be at least 1 (the current frame is the last one)".into()));
    }
    if scene.frames.len() != expected {
        out.push((
            "scene.frames".into(),
            format!(
                "{} frames, but num_history_frames + num_future_frames = {} + {} = {expected}",
                scene.frames.len(),
                scene.num_history_frames,
                scene.num_future_frames
            ),
        ));
    }
    let current = scene.current_index();
    if scene.num_history_frames >= 1 {
        match scene.frames.get(current) {
            Some(f) if f.token != scene.token => out.push((
                "scene.token".into(),
                format!("{:?} differs from the current frame's token {:?} (frames[{current}])", scene.token, f.token),
            )),
            _ => {}
        }
    }
    let mut tokens: BTreeMap<&str, usize> = BTreeMap::new();
    for (i, f) in scene.frames.iter().enumerate() {
        let at = |s: &str| format!("scene.frames[{i}].{s}");
        name_problem(&mut out, &at("token"), &f.token);
        if let Some(j) = tokens.insert(f.token.as_str(), i) {
            out.push((at("token"), format!("token {:?} also used by frames[{j}]", f.token)));
        }
        if i > 0 {
            let dt = f.timestamp_us.saturating_sub(scene.frames[i - 1].timestamp_us);
            if dt.saturating_sub(FRAME_INTERVAL_US).saturating_abs() > FRAME_INTERVAL_TOLERANCE_US {
                out.push((
                    at("timestamp_us"),
                    format!(
                        "{} µs after frames[{}]; frames must be {} ± {} µs apart",
                        dt,
                        i - 1,
                        FRAME_INTERVAL_US,
                        FRAME_INTERVAL_TOLERANCE_US
                    ),
                ));
            }
        }
        pose(&mut out, || at("ego.pose"), f.ego.pose);
        point(&mut out, || at("ego.velocity"), f.ego.velocity);
        point(&mut out, || at("ego.acceleration"), f.ego.acceleration);
        for (k, a) in f.agents.iter().enumerate() {
            let at = |s: &str| format!("scene.frames[{i}].agents[{k}].{s}");
            pose(&mut out, || at("pose"), a.pose);
            point(&mut out, || at("velocity"), a.velocity);
            for (name, v) in [("length", a.length), ("width", a.width), ("height", a.height)] {
                if !(v.is_finite() && v >= 0.0) {
                    out.push((at(name), format!("{v} is not a finite size ≥ 0")));
                }
            }
        }
        for (cam, rel) in &f.images {
            if !is_safe_rel_path(rel) {
                out.push((
                    format!("scene.frames[{i}].images.{cam}"),
                    format!("{rel:?} is not a path relative to the dataset root made of safe names"),
                ));
            }
        }
    }
    let mut cams = BTreeSet::new();
    for (i, c) in scene.cameras.iter().enumerate() {
        let at = |s: &str| format!("scene.cameras[{i}].{s}");
        if !cams.insert(c.name) {
            out.push((at("name"), format!("camera {} listed twice", c.name)));
        }
        if c.width == 0 || c.height == 0 {
            out.push((at("width"), format!("image size {} × {} is empty", c.width, c.height)));
        }
        let k: Vec<f64> = c.intrinsics.iter().flatten().copied().collect();
        finite(&mut out, || at("intrinsics"), &k);
        finite(&mut out, || at("distortion"), &c.distortion);
        pose3(&mut out, &at("sensor_to_ego"), &c.sensor_to_ego);
    }
    out
}

fn polygon(out: &mut FieldProblems, field: impl Fn() -> String, p: &Polygon) {
    if !p.is_valid() {
        out.push((field(), "a ring with fewer than 3 vertices or a non-finite coordinate".into()));
    }
}

fn polyline(out: &mut FieldProblems, field: impl Fn() -> String, l: &Polyline) {
    if l.len() < 2 || l.points().iter().any(|p| !p.is_finite()) {
        out.push((field(), format!("{} points; a line needs at least 2 finite points", l.len())));
    }
}

/// Every rule a map breaks on its own: a safe name, valid polygons and lines, finite speed limits, ids unique
/// across all layers.
pub(crate) fn map_problems(map: &MapLayers) -> FieldProblems {
    let mut out = FieldProblems::new();
    name_problem(&mut out, "map.name", &map.name);
    let mut ids: BTreeMap<u64, String> = BTreeMap::new();
    let mut id = |out: &mut FieldProblems, field: String, v: u64| {
        if let Some(prev) = ids.get(&v) {
            out.push((field, format!("id {v} already used by {prev}")));
        } else {
            ids.insert(v, field);
        }
    };
    let speed = |out: &mut FieldProblems, field: String, v: Option<f64>| {
        if let Some(v) = v.filter(|v| !(v.is_finite() && *v >= 0.0)) {
            out.push((field, format!("{v} is not a finite speed ≥ 0")));
        }
    };
    for (i, x) in map.roadblocks.iter().enumerate() {
        id(&mut out, format!("map.roadblocks[{i}].id"), x.id);
        polygon(&mut out, || format!("map.roadblocks[{i}].polygon"), &x.polygon);
    }
    for (i, x) in map.roadblock_connectors.iter().enumerate() {
        id(&mut out, format!("map.roadblock_connectors[{i}].id"), x.id);
        polygon(&mut out, || format!("map.roadblock_connectors[{i}].polygon"), &x.polygon);
    }
    for (i, x) in map.lanes.iter().enumerate() {
        id(&mut out, format!("map.lanes[{i}].id"), x.id);
        polygon(&mut out, || format!("map.lanes[{i}].polygon"), &x.polygon);
        polyline(&mut out, || format!("map.lanes[{i}].baseline"), &x.baseline);
        speed(&mut out, format!("map.lanes[{i}].speed_limit_mps"), x.speed_limit_mps);
    }
    for (i, x) in map.lane_connectors.iter().enumerate() {
        id(&mut out, format!("map.lane_connectors[{i}].id"), x.id);
        polygon(&mut out, || format!("map.lane_connectors[{i}].polygon"), &x.polygon);
        polyline(&mut out, || format!("map.lane_connectors[{i}].baseline"), &x.baseline);
        speed(&mut out, format!("map.lane_connectors[{i}].speed_limit_mps"), x.speed_limit_mps);
    }
    for (i, x) in map.intersections.iter().enumerate() {
        id(&mut out, format!("map.intersections[{i}].id"), x.id);
        polygon(&mut out, || format!("map.intersections[{i}].polygon"), &x.polygon);
    }
    for (i, x) in map.stop_lines.iter().enumerate() {
        id(&mut out, format!("map.stop_lines[{i}].id"), x.id);
        polygon(&mut out, || format!("map.stop_lines[{i}].polygon"), &x.polygon);
    }
    let areas = [
        ("crosswalks", &map.crosswalks),
        ("walkways", &map.walkways),
        ("carpark_areas", &map.carpark_areas),
        ("generic_drivable_areas", &map.generic_drivable_areas),
        ("road_segments", &map.road_segments),
    ];
    for (layer, v) in areas {
        for (i, x) in v.iter().enumerate() {
            id(&mut out, format!("map.{layer}[{i}].id"), x.id);
            polygon(&mut out, || format!("map.{layer}[{i}].polygon"), &x.polygon);
        }
    }
    for (i, x) in map.boundaries.iter().enumerate() {
        id(&mut out, format!("map.boundaries[{i}].id"), x.id);
        polyline(&mut out, || format!("map.boundaries[{i}].line"), &x.line);
    }
    out
}
