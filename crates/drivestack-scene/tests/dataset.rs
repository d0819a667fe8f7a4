//! The on-disk dataset format: round trip, determinism, error messages, the checker and the statistics.

use drivestack_scene::dataset::{check, stats, Dataset, DatasetError, DatasetWriter, MANIFEST_FILE};
use drivestack_scene::geom::{Polygon, Polyline};
use drivestack_scene::map::{Boundary, BoundaryKind, Lane, LaneConnector, Roadblock, RoadblockConnector, TurnType};
use drivestack_scene::scene::{LightState, TrafficLightStatus, NUM_FUTURE_FRAMES, NUM_HISTORY_FRAMES};
use drivestack_scene::{
    navsim_rig, Agent, AgentKind, CameraName, DrivingCommand, EgoStatus, Frame, MapLayers, Point2, Pose2, Scene,
    Situation,
};
use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Polygon {
    Polygon::rectangle(Point2::new(x0, y0), Point2::new(x1, y1))
}

fn line(a: (f64, f64), b: (f64, f64)) -> Polyline {
    Polyline::new(vec![Point2::new(a.0, a.1), Point2::new(b.0, b.1)])
}

/// A straight road (roadblock 1 with lane 2) into a connector (roadblock connector 4 with lane connector 3).
fn tiny_map(name: &str) -> MapLayers {
    MapLayers {
        name: name.into(),
        roadblocks: vec![Roadblock {
            id: 1,
            polygon: rect(0.0, -2.0, 100.0, 2.0),
            lane_ids: vec![2],
            incoming: vec![],
            outgoing: vec![4],
        }],
        roadblock_connectors: vec![RoadblockConnector {
            id: 4,
            polygon: rect(100.0, -2.0, 120.0, 2.0),
            from_roadblock: 1,
            to_roadblock: 1,
            intersection_id: None,
            lane_connector_ids: vec![3],
        }],
        lanes: vec![Lane {
            id: 2,
            roadblock_id: 1,
            index: 0,
            polygon: rect(0.0, -2.0, 100.0, 2.0),
            baseline: line((0.0, 0.0), (100.0, 0.0)),
            speed_limit_mps: Some(13.9),
            left_boundary_id: 5,
            right_boundary_id: 6,
            left_neighbor: None,
            right_neighbor: None,
            outgoing_connectors: vec![3],
            incoming_connectors: vec![],
        }],
        lane_connectors: vec![LaneConnector {
            id: 3,
            roadblock_connector_id: 4,
            from_lane: 2,
            to_lane: 2,
            turn: TurnType::Straight,
            polygon: rect(100.0, -2.0, 120.0, 2.0),
            baseline: line((100.0, 0.0), (120.0, 0.0)),
            speed_limit_mps: None,
            intersection_id: None,
            stop_line_ids: vec![],
        }],
        boundaries: vec![
            Boundary { id: 5, kind: BoundaryKind::RoadEdge, line: line((0.0, 2.0), (100.0, 2.0)) },
            Boundary { id: 6, kind: BoundaryKind::RoadEdge, line: line((0.0, -2.0), (100.0, -2.0)) },
        ],
        ..MapLayers::default()
    }
}

/// Frame token of frame `i` of log `log_id` (16 hex digits).
fn frame_token(log_id: u64, i: i64) -> String {
    format!("{:08x}{:08x}", log_id, i)
}

/// Scene `k` of a log: frames k … k+13 (4 history + 10 future) of a drive along x at `speed` m/s, with a car ahead and a pedestrian.
fn scene(log: &str, log_id: u64, map: &str, k: i64, speed: f64) -> Scene {
    let n = (NUM_HISTORY_FRAMES + NUM_FUTURE_FRAMES) as i64;
    let frames = (k..k + n)
        .map(|i| {
            let t = i as f64 * 0.5;
            Frame {
                token: frame_token(log_id, i),
                timestamp_us: 1_000_000 + i * 500_000,
                ego: EgoStatus {
                    pose: Pose2::new(speed * t, 0.1, 0.0),
                    velocity: Point2::new(speed, 0.0),
                    acceleration: Point2::new(0.0, 0.0),
                    driving_command: DrivingCommand::Straight,
                },
                agents: vec![
                    Agent {
                        track_token: "car-1".into(),
                        kind: AgentKind::Vehicle,
                        pose: Pose2::new(speed * t + 20.0, 0.0, 0.0),
                        length: 4.5,
                        width: 1.9,
                        height: 1.6,
                        velocity: Point2::new(speed, 0.0),
                    },
                    Agent {
                        track_token: "ped-1".into(),
                        kind: AgentKind::Pedestrian,
                        pose: Pose2::new(30.0, 5.0, -1.2),
                        length: 0.6,
                        width: 0.6,
                        height: 1.7,
                        velocity: Point2::new(0.0, -1.1),
                    },
                ],
                traffic_lights: vec![TrafficLightStatus { lane_connector_id: 3, state: LightState::Green }],
                roadblock_ids: vec![1, 4],
                images: BTreeMap::new(),
                teacher_images: Default::default(),
            }
        })
        .collect::<Vec<_>>();
    Scene {
        token: frames[NUM_HISTORY_FRAMES - 1].token.clone(),
        log_name: log.into(),
        map_name: map.into(),
        num_history_frames: NUM_HISTORY_FRAMES,
        num_future_frames: NUM_FUTURE_FRAMES,
        frames,
        cameras: navsim_rig().into_iter().take(2).collect(),
        situations: vec![Situation::Following],
    }
}

/// A 1 × 1 PNG (signature, IHDR, IDAT, IEND), valid enough for the signature and trailer checks.
fn tiny_png(seed: u8) -> Vec<u8> {
    let mut v = vec![0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];
    v.extend_from_slice(&[0, 0, 0, 13, b'I', b'H', b'D', b'R', 0, 0, 0, 1, 0, 0, 0, 1, 8, 0, 0, 0, 0, seed, 0, 0, 0]);
    v.extend_from_slice(&[0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xae, 0x42, 0x60, 0x82]);
    v
}

/// Two logs (train: 3 scenes, test: 1 scene) on one map, and an image on the test scene's current frame.
fn example_scenes() -> Vec<(&'static str, Scene)> {
    vec![
        ("train", scene("log-0001", 1, "tiny", 0, 5.0)),
        ("train", scene("log-0001", 1, "tiny", 4, 5.0)),
        ("train", scene("log-0001", 1, "tiny", 8, 5.0)),
        ("test", scene("log-0002", 2, "tiny", 0, 21.0)),
    ]
}

fn write_example(dir: &Path, order: &[usize]) -> Vec<(&'static str, Scene)> {
    let w = DatasetWriter::create(dir, serde_json::json!({"world": "tiny", "logs": 2}), Some(7), false).unwrap();
    let mut scenes = example_scenes();
    let rel = w.write_image("log-0002", CameraName::F0, &scenes[3].1.token, &tiny_png(1)).unwrap();
    scenes[3].1.frames[NUM_HISTORY_FRAMES - 1].images.insert(CameraName::F0, rel);
    for &i in order {
        let (split, s) = &scenes[i];
        w.write_scene(split, s).unwrap();
    }
    w.write_map(&tiny_map("tiny")).unwrap();
    w.finish().unwrap();
    scenes
}

fn all_files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().to_string_lossy().into_owned(), fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn round_trip_write_then_read() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let scenes = write_example(&dir, &[0, 1, 2, 3]);
    let ds = Dataset::open(&dir).unwrap();
    let m = ds.manifest();
    assert_eq!(m.counts.logs, 2);
    assert_eq!(m.counts.scenes, 4);
    assert_eq!(m.counts.scenes_per_split["train"], 3);
    assert_eq!(m.counts.scenes_per_split["test"], 1);
    let n = NUM_HISTORY_FRAMES + NUM_FUTURE_FRAMES;
    assert_eq!(m.counts.frames, 4 * n);
    // log-0001 scenes 0, 4, 8 cover frames 0 … 8 + n - 1; log-0002 frames 0 … n - 1.
    assert_eq!(m.counts.unique_frames, (8 + n) + n);
    assert_eq!(m.counts.images, 1);
    assert_eq!(m.seed, Some(7));
    assert_eq!(m.generator["world"], "tiny");
    assert_eq!(m.splits["train"], vec!["log-0001".to_string()]);
    assert_eq!(m.logs["log-0002"].map, "tiny");
    assert_eq!(m.maps, vec!["tiny".to_string()]);
    // 4 scenes + 1 map + 1 image.
    assert_eq!(m.files.len(), 6);

    assert_eq!(ds.load_map("tiny").unwrap(), tiny_map("tiny"));
    for (_, s) in &scenes {
        assert_eq!(&ds.scene(&s.token).unwrap(), s);
    }
    let train: Vec<Scene> = ds.scenes(Some("train")).map(|s| s.unwrap()).collect();
    assert_eq!(train.len(), 3);
    assert_eq!(train.iter().map(|s| s.token.as_str()).collect::<Vec<_>>(), ds.scene_tokens(Some("train")).unwrap());
    assert_eq!(train[0], scenes[0].1, "time order within a log");
    assert_eq!(train[2], scenes[2].1);
    assert_eq!(ds.scenes(None).count(), 4);
    let img = &scenes[3].1.current_frame().images[&CameraName::F0];
    assert_eq!(img, &format!("sensors/log-0002/CAM_F0/{}.png", scenes[3].1.token));
    assert_eq!(fs::read(ds.resolve(img).unwrap()).unwrap(), tiny_png(1));
    assert!(ds.resolve("../escape.png").is_none());

    // Unknown names.
    let e = ds.scenes(Some("val")).next().unwrap().unwrap_err();
    assert!(matches!(e, DatasetError::UnknownSplit { .. }), "{e}");
    assert!(e.to_string().contains("no split named `val`") && e.to_string().contains("test, train"), "{e}");
    assert!(matches!(ds.scene("nope"), Err(DatasetError::UnknownScene { .. })));
    assert!(matches!(ds.load_map("nope"), Err(DatasetError::UnknownMap { .. })));

    let report = check(&dir);
    assert!(report.is_ok(), "{report}");
    assert_eq!((report.scenes_checked, report.maps_checked, report.images_checked), (4, 1, 1));
    assert_eq!(report.files_checked, 7, "manifest, map, 4 scenes, image");
}

#[test]
fn same_input_gives_byte_identical_files_whatever_the_write_order_or_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, c) = (tmp.path().join("a"), tmp.path().join("b"), tmp.path().join("c"));
    write_example(&a, &[0, 1, 2, 3]);
    write_example(&b, &[3, 2, 0, 1]);
    // From threads, each writing scenes as it goes.
    {
        let w = DatasetWriter::create(&c, serde_json::json!({"world": "tiny", "logs": 2}), Some(7), false).unwrap();
        let mut scenes = example_scenes();
        let rel = w.write_image("log-0002", CameraName::F0, &scenes[3].1.token, &tiny_png(1)).unwrap();
        scenes[3].1.frames[NUM_HISTORY_FRAMES - 1].images.insert(CameraName::F0, rel);
        std::thread::scope(|s| {
            for (split, sc) in scenes.iter().rev() {
                let w = &w;
                s.spawn(move || w.write_scene(split, sc).unwrap());
            }
            s.spawn(|| w.write_map(&tiny_map("tiny")).unwrap());
        });
        w.finish().unwrap();
    }
    let fa = all_files(&a);
    assert_eq!(fa.len(), 7);
    assert!(fa.contains_key(MANIFEST_FILE));
    for other in [&b, &c] {
        let fo = all_files(other);
        assert_eq!(fa.keys().collect::<Vec<_>>(), fo.keys().collect::<Vec<_>>());
        for (k, v) in &fa {
            assert!(v == &fo[k], "{k} differs");
        }
    }
    let manifest = String::from_utf8(fa[MANIFEST_FILE].clone()).unwrap();
    assert!(manifest.contains("\"format\": \"drivestack-dataset\"") && manifest.contains("\"format_version\": 1"));
    let scene_file = fa.keys().find(|k| k.starts_with("scenes/")).unwrap();
    assert!(fa[scene_file].starts_with(b"{\"format\":\"drivestack-scene\",\"format_version\":1,\"scene\":{"));
}

/// Writes the example and returns (dir, path of the test scene relative to dir, its token).
fn example_dir(tmp: &Path) -> (std::path::PathBuf, String, String) {
    let dir = tmp.join("ds");
    let scenes = write_example(&dir, &[0, 1, 2, 3]);
    let token = scenes[3].1.token.clone();
    (dir, format!("scenes/log-0002/{token}.json"), token)
}

fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_slice(&fs::read(path).unwrap()).unwrap();
    f(&mut v);
    fs::write(path, serde_json::to_vec(&v).unwrap()).unwrap();
}

#[test]
fn a_missing_field_names_the_file_and_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let (dir, rel, token) = example_dir(tmp.path());
    edit_json(&dir.join(&rel), |v| {
        v["scene"]["frames"][2].as_object_mut().unwrap().remove("token");
    });
    let e = Dataset::open(&dir).unwrap().scene(&token).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains(&rel), "{msg}");
    assert!(msg.contains("field `scene.frames[2].token`") && msg.contains("missing field `token`"), "{msg}");
    assert_eq!(e.field(), Some("scene.frames[2].token"));
    assert!(e.path().ends_with(&rel));
    let report = check(&dir);
    let p: Vec<_> = report.problems_of(&rel).collect();
    assert!(p.iter().any(|p| p.field.as_deref() == Some("scene.frames[2].token")), "{report}");
}

#[test]
fn a_wrong_type_names_the_nested_field() {
    let tmp = tempfile::tempdir().unwrap();
    let (dir, rel, token) = example_dir(tmp.path());
    edit_json(&dir.join(&rel), |v| v["scene"]["frames"][1]["ego"]["pose"] = serde_json::json!("north"));
    let msg = Dataset::open(&dir).unwrap().scene(&token).unwrap_err().to_string();
    assert!(msg.contains(&rel) && msg.contains("field `scene.frames[1].ego.pose`: invalid type"), "{msg}");
}

#[test]
fn a_wrong_format_version_is_refused_with_both_versions() {
    let tmp = tempfile::tempdir().unwrap();
    let (dir, rel, token) = example_dir(tmp.path());
    edit_json(&dir.join(&rel), |v| v["format_version"] = serde_json::json!(7));
    let e = Dataset::open(&dir).unwrap().scene(&token).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, DatasetError::WrongVersion { found: 7, supported: 1, .. }), "{msg}");
    assert!(
        msg.contains(&rel) && msg.contains("field `format_version`: format_version 7, this build reads 1"),
        "{msg}"
    );
    // A future version whose payload changed shape still gets the version error, not a field error.
    edit_json(&dir.join(&rel), |v| v["scene"] = serde_json::json!({"renamed": true}));
    let e = Dataset::open(&dir).unwrap().scene(&token).unwrap_err();
    assert!(matches!(e, DatasetError::WrongVersion { found: 7, .. }), "{e}");
    // The manifest too.
    edit_json(&dir.join(MANIFEST_FILE), |v| v["format_version"] = serde_json::json!(2));
    let msg = Dataset::open(&dir).unwrap_err().to_string();
    assert!(msg.contains(MANIFEST_FILE) && msg.contains("format_version 2, this build reads 1"), "{msg}");
}

#[test]
fn a_truncated_file_is_called_truncated_with_file_and_field() {
    let tmp = tempfile::tempdir().unwrap();
    let (dir, rel, token) = example_dir(tmp.path());
    let path = dir.join(&rel);
    let bytes = fs::read(&path).unwrap();
    let cut = bytes.len() / 2;
    fs::write(&path, &bytes[..cut]).unwrap();
    let e = Dataset::open(&dir).unwrap().scene(&token).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains(&rel), "{msg}");
    assert!(msg.contains("the file looks truncated"), "{msg}");
    assert!(msg.contains(&format!("unexpected end of file at line 1 column {cut}")), "{msg}");
    let field = e.field().unwrap();
    assert!(field.starts_with("scene.frames["), "the field where the file ends: {field}");
    assert!(matches!(e, DatasetError::Parse { truncated: true, .. }));
    // An empty file too.
    fs::write(&path, b"").unwrap();
    let msg = Dataset::open(&dir).unwrap().scene(&token).unwrap_err().to_string();
    assert!(msg.contains(&rel) && msg.contains("truncated"), "{msg}");
}

#[test]
fn a_file_of_another_kind_is_refused_by_kind() {
    let tmp = tempfile::tempdir().unwrap();
    let (dir, rel, token) = example_dir(tmp.path());
    fs::copy(dir.join("maps/tiny.json"), dir.join(&rel)).unwrap();
    let e = Dataset::open(&dir).unwrap().scene(&token).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, DatasetError::WrongFormat { .. }), "{msg}");
    assert!(
        msg.contains(&rel) && msg.contains("field `format`: expected \"drivestack-scene\", found \"drivestack-map\""),
        "{msg}"
    );
}

#[test]
fn check_reports_every_problem_at_once() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let scenes = write_example(&dir, &[0, 1, 2, 3]);
    let rel = |i: usize| format!("scenes/{}/{}.json", scenes[i].1.log_name, scenes[i].1.token);
    // 1. A deleted scene file.
    fs::remove_file(dir.join(rel(0))).unwrap();
    // 2. An extra file.
    fs::write(dir.join("scenes/log-0001/stray.json"), b"{}").unwrap();
    // 3. A corrupt (truncated) file.
    let p = dir.join(rel(1));
    let b = fs::read(&p).unwrap();
    fs::write(&p, &b[..b.len() - 40]).unwrap();
    // 4. A token that does not match the file name (and the current frame).
    edit_json(&dir.join(rel(2)), |v| v["scene"]["token"] = serde_json::json!("ffffffffffffffff"));
    // 5. A roadblock id the map does not have.
    edit_json(&dir.join(rel(3)), |v| v["scene"]["frames"][0]["roadblock_ids"][1] = serde_json::json!(99));

    let report = check(&dir);
    let text = report.to_string();
    let has = |file: &str, field: Option<&str>, needle: &str| {
        report.problems.iter().any(|p| p.file == file && p.field.as_deref() == field && p.message.contains(needle))
    };
    assert!(has(&rel(0), None, "missing (listed in the manifest)"), "{text}");
    assert!(has("scenes/log-0001/stray.json", None, "extra file"), "{text}");
    assert!(report.problems_of(&rel(1)).any(|p| p.message.contains("truncated")), "{text}");
    assert!(has(&rel(1), None, "changed after writing"), "{text}");
    assert!(has(&rel(2), Some("scene.token"), "differs from the file name"), "{text}");
    assert!(has(&rel(2), Some("scene.token"), "differs from the current frame's token"), "{text}");
    assert!(has(&rel(2), None, "changed after writing"), "{text}");
    assert!(has(&rel(3), Some("scene.frames[0].roadblock_ids[1]"), "99 is not a roadblock"), "{text}");
    // Every problem on its own line, then a summary.
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), report.problems.len() + 1);
    assert!(lines.last().unwrap().starts_with("FAILED"), "{text}");
    assert!(lines.iter().any(|l| l.starts_with(&format!("{}: field `scene.token`: ", rel(2)))), "{text}");
    // The stray file is checked as a scene too (it lacks every field).
    assert!(has("scenes/log-0001/stray.json", Some("format"), "missing field `format`"), "{text}");
}

#[test]
fn check_reports_images_and_frame_token_conflicts() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let scenes = write_example(&dir, &[0, 1, 2, 3]);
    let img = scenes[3].1.current_frame().images[&CameraName::F0].clone();
    let b = fs::read(dir.join(&img)).unwrap();
    fs::write(dir.join(&img), &b[..b.len() - 4]).unwrap();
    // Scene 3 (log-0002) reuses a frame token of log-0001 at another time.
    let rel3 = format!("scenes/log-0002/{}.json", scenes[3].1.token);
    edit_json(&dir.join(&rel3), |v| v["scene"]["frames"][0]["token"] = serde_json::json!(frame_token(1, 5)));
    let report = check(&dir);
    let text = report.to_string();
    assert!(report.problems_of(&img).any(|p| p.message.contains("IEND")), "{text}");
    assert!(
        report.problems_of(&rel3).any(|p| p.field.as_deref() == Some("scene.frames[0].token")
            && p.message.contains("names a frame of log \"log-0002\"")),
        "{text}"
    );
    // A same-size edit is caught by the checksum.
    let rel0 = format!("scenes/log-0001/{}.json", scenes[0].1.token);
    let text0 = fs::read_to_string(dir.join(&rel0)).unwrap().replacen("\"length\":4.5", "\"length\":4.6", 1);
    fs::write(dir.join(&rel0), text0).unwrap();
    // A leftover temporary file of an interrupted write.
    fs::write(dir.join("scenes/log-0001/.x.json.1.0.tmp"), b"{").unwrap();
    let report = check(&dir);
    assert!(report.problems_of(&rel0).any(|p| p.message.contains("checksum differs")), "{report}");
    assert_eq!(report.problems_of(&rel0).count(), 1, "{report}");
    assert!(report.problems_of("scenes/log-0001/.x.json.1.0.tmp").any(|p| p.message.contains("leftover")), "{report}");
    // A missing image is reported where it is referenced.
    fs::remove_file(dir.join(&img)).unwrap();
    let report = check(&dir);
    let field = format!("scene.frames[{}].images.CAM_F0", NUM_HISTORY_FRAMES - 1);
    assert!(report.problems_of(&rel3).any(|p| p.field.as_deref() == Some(&field)), "{report}");
}

#[test]
fn writer_refuses_a_non_empty_dir_unless_overwrite() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    write_example(&dir, &[0, 1, 2, 3]);
    let e = DatasetWriter::create(&dir, serde_json::Value::Null, None, false).unwrap_err();
    assert!(matches!(e, DatasetError::NotEmpty { .. }) && e.to_string().contains("not empty"), "{e}");
    fs::write(dir.join("notes.txt"), b"keep me").unwrap();
    let w = DatasetWriter::create(&dir, serde_json::Value::Null, None, true).unwrap();
    assert!(!dir.join(MANIFEST_FILE).exists(), "overwrite removes the manifest first");
    assert!(!dir.join("scenes/log-0001").exists());
    w.write_map(&tiny_map("tiny")).unwrap();
    w.write_scene("val", &scene("log-0009", 9, "tiny", 0, 3.0)).unwrap();
    let m = w.finish().unwrap();
    assert_eq!(m.counts.scenes, 1);
    assert_eq!(fs::read(dir.join("notes.txt")).unwrap(), b"keep me");
    let report = check(&dir);
    assert!(report.is_ok(), "{report}");
}

#[test]
fn an_unfinished_write_leaves_no_manifest() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    {
        let w = DatasetWriter::create(&dir, serde_json::Value::Null, None, false).unwrap();
        w.write_map(&tiny_map("tiny")).unwrap();
        w.write_scene("train", &scene("log-0001", 1, "tiny", 0, 5.0)).unwrap();
        // dropped without finish
    }
    assert!(!dir.join(MANIFEST_FILE).exists());
    assert!(dir.join(format!("scenes/log-0001/{}.json", frame_token(1, 3))).exists());
    let e = Dataset::open(&dir).unwrap_err();
    assert!(matches!(e, DatasetError::MissingManifest { .. }) && e.to_string().contains("did not finish"), "{e}");
    let report = check(&dir);
    assert!(report.problems_of(MANIFEST_FILE).any(|p| p.message.contains("incomplete")), "{report}");
    assert_eq!(report.scenes_checked, 1, "the scene files are still checked: {report}");
    assert!(stats(&dir).is_err());
    // No temporary file is left behind by completed writes.
    assert!(all_files(&dir).keys().all(|k| !k.ends_with(".tmp")));
}

#[test]
fn writer_refuses_invalid_scenes_and_maps() {
    let tmp = tempfile::tempdir().unwrap();
    let w = DatasetWriter::create(tmp.path().join("ds"), serde_json::Value::Null, None, false).unwrap();
    let mut s = scene("log-0001", 1, "tiny", 0, 5.0);
    s.frames[2].ego.pose.x = f64::NAN;
    s.frames[5].timestamp_us += 300_000;
    let msg = w.write_scene("train", &s).unwrap_err().to_string();
    assert!(msg.contains("field `scene.frames[2].ego.pose`: non-finite"), "{msg}");
    assert!(msg.contains("field `scene.frames[5].timestamp_us`: 800000 µs after frames[4]"), "{msg}");
    assert!(msg.contains("field `scene.frames[6].timestamp_us`: 200000 µs"), "{msg}");

    let mut s = scene("log-0001", 1, "tiny", 0, 5.0);
    s.token = frame_token(1, 0);
    s.frames.pop();
    let msg = w.write_scene("train", &s).unwrap_err().to_string();
    assert!(msg.contains("differs from the current frame's token"), "{msg}");
    let (h, f) = (NUM_HISTORY_FRAMES, NUM_FUTURE_FRAMES);
    let expected = format!(
        "field `scene.frames`: {} frames, but num_history_frames + num_future_frames = {h} + {f} = {}",
        h + f - 1,
        h + f
    );
    assert!(msg.contains(&expected), "{msg}");

    let s = scene("log-0001", 1, "tiny", 0, 5.0);
    w.write_scene("train", &s).unwrap();
    let msg = w.write_scene("train", &s).unwrap_err().to_string();
    assert!(msg.contains("already written"), "{msg}");
    let msg = w.write_scene("test", &scene("log-0001", 1, "tiny", 4, 5.0)).unwrap_err().to_string();
    assert!(msg.contains("is in split \"train\", not \"test\""), "{msg}");
    let bad_log = scene("../evil", 1, "tiny", 0, 5.0);
    assert!(w.write_scene("train", &bad_log).unwrap_err().to_string().contains("not a safe file name"));

    let mut m = tiny_map("tiny");
    m.lanes[0].id = 1;
    let msg = w.write_map(&m).unwrap_err().to_string();
    assert!(msg.contains("field `map.lanes[0].id`: id 1 already used by map.roadblocks[0].id"), "{msg}");
    assert!(w.write_image("log-0001", CameraName::F0, "x", b"GIF89a").is_err());
    let rel = w.write_image("log-0001", CameraName::B0, "abc", &tiny_png(2)).unwrap();
    assert_eq!(w.write_image("log-0001", CameraName::B0, "abc", &tiny_png(2)).unwrap(), rel, "same bytes again");
    assert!(w.write_image("log-0001", CameraName::B0, "abc", &tiny_png(3)).is_err(), "other bytes");
    // The map of log-0001 was never written.
    let msg = w.finish().unwrap_err().to_string();
    assert!(msg.contains(MANIFEST_FILE) && msg.contains("map \"tiny\" was never written"), "{msg}");
}

#[test]
fn stats_count_splits_commands_speeds_and_agents() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    write_example(&dir, &[0, 1, 2, 3]);
    let st = stats(&dir).unwrap();
    let n = NUM_HISTORY_FRAMES + NUM_FUTURE_FRAMES;
    assert_eq!((st.logs, st.scenes, st.maps, st.frames, st.images), (2, 4, 1, 4 * n, 1));
    assert_eq!(st.logs_per_split["train"], 1);
    assert_eq!(st.scenes_per_split["train"], 3);
    assert_eq!(st.scenes_per_split["test"], 1);
    assert_eq!(st.scenes_per_command["straight"], 4);
    assert_eq!(st.scenes_per_command["left"], 0);
    assert_eq!(st.situations["following"], 4);
    assert_eq!(st.situations["stopped"], 0);
    assert_eq!(st.ego_speed_histogram.len(), 11);
    assert_eq!(st.ego_speed_histogram[2].count, 3, "5 m/s is in [4, 6)");
    assert_eq!((st.ego_speed_histogram[2].lo, st.ego_speed_histogram[2].hi), (4.0, Some(6.0)));
    assert_eq!(st.ego_speed_histogram[10].count, 1, "21 m/s is in the open bin");
    assert_eq!(st.ego_speed_histogram[10].hi, None);
    assert_eq!(st.agents_per_scene["vehicle"].mean, 1.0);
    assert_eq!(st.agents_per_scene["all"].max, 2);
    assert_eq!(st.agents_per_scene["bicycle"].max, 0);
    assert!((st.mean_scene_duration_s - 0.5 * (n - 1) as f64).abs() < 1e-12, "n - 1 intervals of 0.5 s");
    let text = st.to_string();
    assert!(text.contains("2 logs, 4 scenes, 1 maps"), "{text}");
    assert!(text.lines().any(|l| l.starts_with("≥ 20") && l.contains(" 1 ")), "{text}");
    let json = serde_json::to_value(&st).unwrap();
    assert_eq!(json["scenes_per_split"]["train"], 3);
}

#[test]
fn check_reports_manifest_inconsistencies_and_missing_maps() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let scenes = write_example(&dir, &[0, 1, 2, 3]);
    edit_json(&dir.join(MANIFEST_FILE), |v| {
        v["counts"]["scenes"] = serde_json::json!(5);
        v["counts"]["scenes_per_split"]["test"] = serde_json::json!(0);
        v["splits"]["train"] = serde_json::json!(["log-0001", "log-0002"]);
    });
    fs::remove_file(dir.join("maps/tiny.json")).unwrap();
    let report = check(&dir);
    let text = report.to_string();
    let has = |file: &str, field: &str, needle: &str| {
        report
            .problems
            .iter()
            .any(|p| p.file == file && p.field.as_deref() == Some(field) && p.message.contains(needle))
    };
    assert!(has(MANIFEST_FILE, "counts.scenes", "5, but logs list 4 scenes"), "{text}");
    assert!(has(MANIFEST_FILE, "counts.scenes_per_split.test", "0, but logs list 1"), "{text}");
    assert!(has(MANIFEST_FILE, "splits.train", "log \"log-0002\" is not a log of this split"), "{text}");
    assert!(report.problems_of("maps/tiny.json").any(|p| p.message.contains("missing")), "{text}");
    let rel = format!("scenes/log-0001/{}.json", scenes[0].1.token);
    assert!(has(&rel, "scene.map_name", "map \"tiny\" does not exist"), "{text}");
    // The manifest was edited after writing, the scenes were not.
    assert_eq!(report.problems_of(&rel).count(), 1, "{text}");
}

#[test]
fn reader_and_writer_can_be_shared_across_threads() {
    fn assert_sync<T: Sync + Send>() {}
    assert_sync::<Dataset>();
    assert_sync::<DatasetWriter>();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let scenes = write_example(&dir, &[0, 1, 2, 3]);
    let ds = Dataset::open(&dir).unwrap();
    let loaded: Vec<Scene> = std::thread::scope(|s| {
        let handles: Vec<_> = scenes.iter().map(|(_, sc)| s.spawn(|| ds.scene(&sc.token).unwrap())).collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(loaded, scenes.into_iter().map(|(_, s)| s).collect::<Vec<_>>());
}

#[test]
fn scenes_with_eight_or_ten_future_frames_validate_and_give_eight_trajectory_poses() {
    let tmp = tempfile::tempdir().unwrap();
    let w = DatasetWriter::create(tmp.path().join("ds"), serde_json::Value::Null, None, false).unwrap();
    // The default cut (navtest): 10 future frames, of which the trajectory is the first 8 (4 s).
    let s = scene("log-0001", 1, "tiny", 0, 5.0);
    assert_eq!((s.num_future_frames, s.frames.len()), (10, 14));
    let t = s.future_trajectory();
    assert_eq!(t.poses.len(), drivestack_scene::trajectory::TRAJECTORY_POSES);
    assert!((t.poses[7].x - 5.0 * 4.0).abs() < 1e-9, "pose 8 is t = 4.0 s, not 5.0 s: {:?}", t.poses[7]);
    w.write_scene("train", &s).unwrap();
    // An 8-future-frame cut of the same log is valid too: the count is checked against the scene's own numbers.
    let mut short = scene("log-0001", 1, "tiny", 1, 5.0);
    short.frames.truncate(NUM_HISTORY_FRAMES + 8);
    short.num_future_frames = 8;
    assert_eq!(short.future_trajectory().poses.len(), 8);
    w.write_scene("train", &short).unwrap();
    // Claiming 8 future frames while holding 10 is refused.
    let mut wrong = scene("log-0001", 1, "tiny", 2, 5.0);
    wrong.num_future_frames = 8;
    let msg = w.write_scene("train", &wrong).unwrap_err().to_string();
    assert!(msg.contains("14 frames, but num_history_frames + num_future_frames = 4 + 8 = 12"), "{msg}");
}
