//! The fixture of real-format NAVSIM data (tests/fixtures, a copy of the reference): frames, scenes, map layers
//! and metric caches equal the official outputs.

use drivestack_navsim::gpkg::Geometry;
use drivestack_navsim::log::read_log;
use drivestack_navsim::map::{gpkg_path, ProjectedMap};
use drivestack_navsim::scene::{load_scenes, SceneFilter};
use serde_json::Value;
use std::path::PathBuf;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}
fn json(rel: &str) -> Value {
    let p = fixtures().join(rel);
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
}
fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}
fn close(a: f64, b: f64, tol: f64, what: &str) {
    assert!((a - b).abs() <= tol, "{what}: {a} vs {b} (diff {})", (a - b).abs());
}
fn scenes() -> Vec<drivestack_navsim::NavsimScene> {
    let filter = SceneFilter::read_yaml(fixtures().join("scene_filter/navsim_fixture.yaml")).unwrap();
    load_scenes(&fixtures().join("navsim_logs/test"), &filter).unwrap()
}

#[test]
fn frames_equal_expected() {
    let frames = read_log(fixtures().join("navsim_logs/test/2021.08.17.16.57.11_veh-99_00016_00056.pkl")).unwrap();
    assert_eq!(frames.len(), 40);
    let expected = json("expected/frames.json");
    let expected = expected.as_array().unwrap();
    assert_eq!(expected.len(), 38);
    for (fr, e) in frames.iter().zip(expected) {
        assert_eq!(fr.token, e["token"].as_str().unwrap());
        assert_eq!(fr.timestamp_us, e["timestamp"].as_i64().unwrap());
        let rb: Vec<&str> = e["roadblock_ids"].as_array().unwrap().iter().map(|x| x.as_str().unwrap()).collect();
        assert_eq!(fr.roadblock_ids, rb);
        let tl: Vec<(i64, bool)> = e["traffic_lights"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| (x[0].as_i64().unwrap(), x[1].as_bool().unwrap()))
            .collect();
        assert_eq!(fr.traffic_lights, tl);
        let es = &e["ego_status"];
        let pose = fr.global_pose();
        for i in 0..3 {
            close(pose[i], f(&es["ego_pose"][i]), 1e-15 * f(&es["ego_pose"][i]).abs().max(1.0), "ego_pose");
        }
        for i in 0..2 {
            assert_eq!(fr.ego_dynamic_state[i] as f32 as f64, f(&es["ego_velocity"][i]));
            assert_eq!(fr.ego_dynamic_state[2 + i] as f32 as f64, f(&es["ego_acceleration"][i]));
        }
        let dc: Vec<i64> = es["driving_command"].as_array().unwrap().iter().map(|x| x.as_i64().unwrap()).collect();
        assert_eq!(fr.driving_command.to_vec(), dc);
        let a = &e["annotations"];
        assert_eq!(fr.anns.boxes.len(), a["boxes"].as_array().unwrap().len());
        for (b, eb) in fr.anns.boxes.iter().zip(a["boxes"].as_array().unwrap()) {
            for k in 0..7 {
                assert_eq!(b[k], f(&eb[k]));
            }
        }
        for (v, ev) in fr.anns.velocity_3d.iter().zip(a["velocity_3d"].as_array().unwrap()) {
            for k in 0..3 {
                assert_eq!(v[k], f(&ev[k]));
            }
        }
        let strs = |k: &str| -> Vec<String> {
            a[k].as_array().unwrap().iter().map(|x| x.as_str().unwrap().to_string()).collect()
        };
        assert_eq!(fr.anns.names, strs("names"));
        assert_eq!(fr.anns.instance_tokens, strs("instance_tokens"));
        assert_eq!(fr.anns.track_tokens, strs("track_tokens"));
    }
    // Calibration of the first frame's front camera and the lidar path.
    let cam = &frames[0].cams[&drivestack_scene::CameraName::F0];
    assert_eq!(cam.intrinsics[0][0], 51.5);
    assert_eq!(cam.sensor2lidar_translation, [1.7, 0.0, 1.52]);
    assert!(frames[0].lidar_path.as_deref().unwrap().ends_with("MergedPointCloud/3a821b193cca7192.pcd"));
    assert_eq!(frames[0].sample_prev, None);
    assert_eq!(frames[0].sample_next.as_deref(), Some(frames[1].token.as_str()));
}

#[test]
fn scenes_equal_expected() {
    let scenes = scenes();
    let summary = json("expected/scores_summary.json");
    let tokens: Vec<&str> = summary["tokens"].as_array().unwrap().iter().map(|t| t.as_str().unwrap()).collect();
    assert_eq!(scenes.iter().map(|s| s.token()).collect::<Vec<_>>(), tokens);
    for s in &scenes {
        let e = json(&format!("expected/scenes/{}.json", s.token()));
        let md = &e["scene_metadata"];
        assert_eq!(s.metadata.log_name, md["log_name"].as_str().unwrap());
        assert_eq!(s.metadata.scene_token, md["scene_token"].as_str().unwrap());
        assert_eq!(s.metadata.map_name, md["map_name"].as_str().unwrap());
        assert_eq!(s.metadata.num_future_frames, 10);
        let ft: Vec<&str> = e["frame_tokens"].as_array().unwrap().iter().map(|t| t.as_str().unwrap()).collect();
        assert_eq!(s.frames.iter().map(|f| f.token.as_str()).collect::<Vec<_>>(), ft);
        let (input, expected_input) = (s.agent_input(), e["agent_input"]["ego_statuses"].as_array().unwrap());
        assert_eq!(input.len(), expected_input.len(), "agent_input length");
        for (st, es) in input.iter().zip(expected_input) {
            for i in 0..3 {
                // float32 values: equal, or one float32 step apart when the float64 sits on a rounding edge.
                let ulp = (f(&es["ego_pose"][i]) as f32).abs().max(1e-30) * f32::EPSILON;
                close(st.pose[i] as f64, f(&es["ego_pose"][i]), ulp as f64, "agent_input pose");
            }
            assert_eq!(
                st.velocity.map(|x| x as f64).to_vec(),
                vec![f(&es["ego_velocity"][0]), f(&es["ego_velocity"][1])]
            );
        }
        for (key, got) in
            [("future_trajectory", s.future_trajectory(None)), ("history_trajectory", s.history_trajectory())]
        {
            let poses = e[key]["poses"].as_array().unwrap();
            assert_eq!(got.len(), poses.len());
            for (p, ep) in got.iter().zip(poses) {
                for i in 0..3 {
                    close(p[i], f(&ep[i]), 1e-9, key);
                }
            }
        }
        let human = s.future_trajectory(Some(8));
        let expected_human = e["trajectories"]["human"]["poses"].as_array().unwrap();
        assert_eq!((human.len(), expected_human.len()), (8, 8), "human length");
        for (p, ep) in human.iter().zip(expected_human) {
            for i in 0..3 {
                close(p[i], f(&ep[i]), 1e-9, "human");
            }
        }
    }
}

#[test]
fn map_layers_equal_expected_utm() {
    let path = gpkg_path(&fixtures().join("maps"), "us-ma-boston").unwrap();
    let m = ProjectedMap::read(path).unwrap();
    let e = json("expected/map_layers_utm.json");
    assert_eq!(m.projected_crs, e["projected_crs"].as_str().unwrap());
    let mut checked = 0;
    for (name, el) in e["layers"].as_object().unwrap() {
        let feats = &m.layers[name];
        let efeats = el["features"].as_array().unwrap();
        assert_eq!(feats.len(), efeats.len(), "{name}");
        for (ft, ef) in feats.iter().zip(efeats) {
            assert_eq!(ft.fid.to_string(), ef["fid"].as_str().unwrap());
            let Some(g) = &ft.geometry else { continue };
            let coords: Vec<[f64; 2]> = match g {
                Geometry::Point(p) => vec![*p],
                Geometry::LineString(l) => l.clone(),
                Geometry::Polygon(r) => r.iter().flatten().copied().collect(),
                other => panic!("{name}: unexpected {other:?}"),
            };
            let flat = |v: &Value| -> Vec<[f64; 2]> {
                fn go(v: &Value, out: &mut Vec<[f64; 2]>) {
                    if let Some(o) = v.as_object() {
                        go(&o["exterior"], out);
                        if let Some(h) = o.get("interiors") {
                            go(h, out);
                        }
                        return;
                    }
                    let a = v.as_array().unwrap();
                    if a.len() >= 2 && a[0].is_number() {
                        out.push([a[0].as_f64().unwrap(), a[1].as_f64().unwrap()]);
                    } else {
                        for x in a {
                            go(x, out);
                        }
                    }
                }
                let mut out = Vec::new();
                go(v, &mut out);
                out
            };
            let ec = flat(&ef["coordinates"]);
            assert_eq!(coords.len(), ec.len(), "{name} {}", ft.fid);
            for (p, q) in coords.iter().zip(&ec) {
                close(p[0], q[0], 1e-6, name);
                close(p[1], q[1], 1e-6, name);
                checked += 1;
            }
        }
    }
    assert!(checked > 1000, "{checked}");
    let layers = m.to_layers("us-ma-boston").unwrap();
    assert_eq!(layers.lanes.len(), 12);
    assert_eq!(layers.lane_connectors.len(), 14);
    let c = layers.lane_connectors.iter().find(|c| c.id == 30003).unwrap();
    assert_eq!(c.roadblock_connector_id, 40002);
    assert_eq!(c.turn, drivestack_scene::map::TurnType::Left);

    // The lane graph's indexes equal plain scans over the layers, order included.
    let conn_ids = |keep: &dyn Fn(&drivestack_scene::map::LaneConnector) -> bool| -> Vec<u64> {
        layers.lane_connectors.iter().filter(|c| keep(c)).map(|c| c.id).collect()
    };
    let mut linked = 0;
    for l in &layers.lanes {
        assert_eq!(l.outgoing_connectors, conn_ids(&|c| c.from_lane == l.id), "lane {}", l.id);
        assert_eq!(l.incoming_connectors, conn_ids(&|c| c.to_lane == l.id), "lane {}", l.id);
        linked += l.outgoing_connectors.len() + l.incoming_connectors.len();
    }
    assert!(linked > 0);
    for r in &layers.roadblock_connectors {
        assert_eq!(r.lane_connector_ids, conn_ids(&|c| c.roadblock_connector_id == r.id), "rbc {}", r.id);
    }
    for b in &layers.roadblocks {
        let mut members: Vec<_> = layers.lanes.iter().filter(|l| l.roadblock_id == b.id).collect();
        members.sort_by_key(|l| (l.index, l.id));
        assert_eq!(b.lane_ids, members.iter().map(|l| l.id).collect::<Vec<_>>(), "roadblock {}", b.id);
        let rbcs = |keep: &dyn Fn(&drivestack_scene::map::RoadblockConnector) -> bool| -> Vec<u64> {
            layers.roadblock_connectors.iter().filter(|c| keep(c)).map(|c| c.id).collect()
        };
        assert_eq!(b.incoming, rbcs(&|c| c.to_roadblock == b.id), "roadblock {}", b.id);
        assert_eq!(b.outgoing, rbcs(&|c| c.from_roadblock == b.id), "roadblock {}", b.id);
    }
    for s in &layers.stop_lines {
        assert_eq!(s.lane_connector_ids, conn_ids(&|c| c.stop_line_ids.contains(&s.id)), "stop line {}", s.id);
    }
}
