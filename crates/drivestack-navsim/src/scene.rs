//! navsim's `SceneFilter` and `SceneLoader` windows over OpenScene logs, and their conversion to the scene
//! crate's [`Scene`] (global agents built the way navsim's `NavSimScenario` builds its tracked objects).
//!
//! Windows are `[i, i + num_frames)` every `frame_interval` frames, dropped when shorter than `num_frames` or
//! (with `has_route`) when the current frame has no route; the scene token is the current (last history)
//! frame's token.

use crate::error::{NavsimError, Result};
use crate::log::{read_log, LogCamera, LogFrame};
use drivestack_scene::geom::{normalize_angle, Point2, Pose2, Pose3};
use drivestack_scene::{
    Agent, AgentKind, Camera, CameraName, DrivingCommand, EgoStatus, Frame, LightState, Scene, TrafficLightStatus,
};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// navsim's `SceneFilter` (the fields its split yaml files set).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneFilter {
    pub num_history_frames: usize,
    pub num_future_frames: usize,
    pub frame_interval: usize,
    pub has_route: bool,
    pub max_scenes: Option<usize>,
    pub log_names: Option<Vec<String>>,
    pub tokens: Option<Vec<String>>,
}

impl SceneFilter {
    /// navtest: 4 history + 10 future frames, every frame, with a route.
    pub fn navtest() -> Self {
        SceneFilter {
            num_history_frames: 4,
            num_future_frames: 10,
            frame_interval: 1,
            has_route: true,
            max_scenes: None,
            log_names: None,
            tokens: None,
        }
    }
    /// navhard: 4 history + 8 future frames.
    pub fn navhard() -> Self {
        SceneFilter { num_future_frames: 8, ..Self::navtest() }
    }
    pub fn num_frames(&self) -> usize {
        self.num_history_frames + self.num_future_frames
    }

    /// Reads a navsim split yaml (`scene_filter/*.yaml`): scalar fields and the `log_names` / `tokens` lists.
    /// Only the YAML subset these files use is understood (`key: value`, `- item` block lists, flow lists of
    /// plain or quoted scalars `[a, 'b']`, comments); anything else given to a list key is an error.
    pub fn read_yaml(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| NavsimError::io(path, e))?;
        Self::parse_yaml(&text).map_err(|e| e.in_file(path))
    }

    /// [`SceneFilter::read_yaml`] on text. The list keys follow YAML: a key with no value and no items,
    /// `null` or `~` is null (no filter: `None`); `[]` is an empty list (selects nothing: `Some([])`). An error
    /// is a [`NavsimError::Filter`] without a path, naming the line and the key where it can.
    pub fn parse_yaml(text: &str) -> Result<Self> {
        let mut f = SceneFilter::navtest();
        // A list key whose value is on the following `- item` lines: (key, items).
        let mut block: Option<(String, Vec<String>)> = None;
        let unquote = |s: &str| s.trim().trim_matches('\'').trim_matches('"').to_string();
        let set = |f: &mut SceneFilter, key: &str, v: Option<Vec<String>>| match key {
            "log_names" => f.log_names = v,
            _ => f.tokens = v,
        };
        let flush = |f: &mut SceneFilter, block: &mut Option<(String, Vec<String>)>| {
            if let Some((k, v)) = block.take() {
                // A key without items is YAML null.
                set(f, &k, (!v.is_empty()).then_some(v));
            }
        };
        for (no, raw) in text.lines().enumerate() {
            let line = raw.split(" #").next().unwrap_or("");
            if line.trim_start().starts_with('#') || line.trim().is_empty() {
                continue;
            }
            if let Some(item) = line.trim_start().strip_prefix("- ") {
                match block.as_mut() {
                    Some((_, v)) => v.push(unquote(item)),
                    None => return Err(filter_error(Some(no + 1), None, "list item outside a list")),
                }
                continue;
            }
            flush(&mut f, &mut block);
            let Some((k, v)) = line.split_once(':') else {
                return Err(filter_error(Some(no + 1), None, "expected `key: value`"));
            };
            let (k, v) = (k.trim(), v.trim());
            let int = |v: &str| {
                v.parse::<usize>()
                    .map_err(|_| filter_error(Some(no + 1), Some(k), format!("expected an integer, found {v:?}")))
            };
            let null = v.is_empty() || v == "null" || v == "~";
            match k {
                "num_history_frames" => f.num_history_frames = int(v)?,
                "num_future_frames" => f.num_future_frames = int(v)?,
                "frame_interval" => f.frame_interval = int(v)?,
                "has_route" => f.has_route = matches!(v, "true" | "True"),
                "max_scenes" => f.max_scenes = if null { None } else { Some(int(v)?) },
                "log_names" | "tokens" if v.is_empty() => block = Some((k.to_string(), Vec::new())),
                "log_names" | "tokens" if null => set(&mut f, k, None),
                "log_names" | "tokens" => {
                    let items = parse_flow_list(v, no + 1, k)?;
                    set(&mut f, k, Some(items));
                }
                _ => {}
            }
        }
        flush(&mut f, &mut block);
        if f.num_history_frames == 0 || f.frame_interval == 0 {
            return Err(filter_error(None, None, "num_history_frames and frame_interval must be positive"));
        }
        Ok(f)
    }
}

/// A [`NavsimError::Filter`] of text without a file.
fn filter_error(line: Option<usize>, key: Option<&str>, message: impl Into<String>) -> NavsimError {
    NavsimError::Filter { path: None, line, key: key.map(str::to_string), message: message.into() }
}

/// A one-line YAML flow list of scalars (`[a, 'b', "c"]`, `[]`): its items, unquoted. Nested collections,
/// quoted commas and anything that is not a bracketed list are refused (errors name `line` and `key`).
fn parse_flow_list(v: &str, line: usize, key: &str) -> Result<Vec<String>> {
    let err = |message: String| filter_error(Some(line), Some(key), message);
    let inner = v
        .strip_prefix('[')
        .and_then(|r| r.strip_suffix(']'))
        .ok_or_else(|| err(format!("expected `null`, a `- item` list or a flow list `[a, b]`, found {v:?}")))?;
    if inner.trim().is_empty() {
        return Ok(Vec::new());
    }
    inner
        .split(',')
        .map(|item| {
            let t = item.trim();
            let quoted = t.len() >= 2
                && ((t.starts_with('\'') && t.ends_with('\'')) || (t.starts_with('"') && t.ends_with('"')));
            let body = if quoted { &t[1..t.len() - 1] } else { t };
            if body.is_empty() && !quoted {
                return Err(err(format!("empty item in flow list {v:?}")));
            }
            if body.contains(['[', ']', '{', '}', '\'', '"']) {
                return Err(err(format!("unsupported item {t:?} in flow list {v:?} (nested or partly quoted)")));
            }
            Ok(body.to_string())
        })
        .collect()
}

/// Width and height of the image at a log's camera `data_path` (`None`: unknown, NAVSIM's 1920 × 1080 is used).
pub type ImageSizeFn<'a> = dyn Fn(&str) -> Option<(u32, u32)> + 'a;

/// navsim's `SceneMetadata`.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneMetadata {
    pub log_name: String,
    pub scene_token: String,
    pub map_name: String,
    pub initial_token: String,
    pub num_history_frames: usize,
    pub num_future_frames: usize,
}

/// One scene window: its frames as read from the log.
#[derive(Debug, Clone, PartialEq)]
pub struct NavsimScene {
    pub metadata: SceneMetadata,
    pub frames: Vec<LogFrame>,
}

/// navsim's `EgoStatus` of an `AgentInput`: pose relative to the current frame, cast to float32 like navsim.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalEgoStatus {
    pub pose: [f32; 3],
    pub velocity: [f32; 2],
    pub acceleration: [f32; 2],
    pub driving_command: [i64; 4],
}

/// navsim's `convert_absolute_to_relative_se2_array`: [`Pose2::relative`] of each pose. Bit-identical to
/// navsim's rotation by `-origin[2]` since `sin(-h) == -sin(h)` exactly.
pub fn absolute_to_relative(origin: [f64; 3], poses: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let origin = Pose2::from(origin);
    poses.iter().map(|&p| origin.relative(Pose2::from(p)).into()).collect()
}

/// navsim's `convert_relative_to_absolute_se2_array`. Kept apart from [`Pose2::compose`], which adds the
/// origin first (`x + (c·u − s·v)` vs navsim's `(u·c − v·s) + x`) and so differs in the last bit.
pub fn relative_to_absolute(origin: [f64; 3], poses: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let (s, c) = origin[2].sin_cos();
    poses
        .iter()
        .map(|p| {
            [(p[0] * c + p[1] * -s) + origin[0], (p[0] * s + p[1] * c) + origin[1], normalize_angle(p[2] + origin[2])]
        })
        .collect()
}

/// The driving command of a one-hot vector (all zeros or several ones: unknown).
pub fn driving_command(one_hot: [i64; 4]) -> DrivingCommand {
    match one_hot {
        [1, 0, 0, 0] => DrivingCommand::Left,
        [0, 1, 0, 0] => DrivingCommand::Straight,
        [0, 0, 1, 0] => DrivingCommand::Right,
        _ => DrivingCommand::Unknown,
    }
}

/// The nuPlan map location of a log's `map_location` (navsim renames `las_vegas`; the others are nuPlan's names).
pub fn nuplan_location(map_location: &str) -> &str {
    match map_location {
        "las_vegas" => "us-nv-las-vegas-strip",
        other => other,
    }
}

/// The class of an OpenScene `gt_names` entry.
pub fn agent_kind(name: &str) -> Option<AgentKind> {
    AgentKind::ALL.into_iter().find(|k| k.name() == name)
}

impl NavsimScene {
    pub fn token(&self) -> &str {
        &self.metadata.initial_token
    }
    pub fn current(&self) -> &LogFrame {
        &self.frames[self.metadata.num_history_frames - 1]
    }
    /// `AgentInput.ego_statuses`: the history frames relative to the current one, float32.
    pub fn agent_input(&self) -> Vec<LocalEgoStatus> {
        let h = self.metadata.num_history_frames;
        let global: Vec<[f64; 3]> = self.frames[..h].iter().map(LogFrame::global_pose).collect();
        let local = absolute_to_relative(global[h - 1], &global);
        self.frames[..h]
            .iter()
            .zip(local)
            .map(|(f, p)| LocalEgoStatus {
                pose: p.map(|x| x as f32),
                velocity: [f.ego_dynamic_state[0] as f32, f.ego_dynamic_state[1] as f32],
                acceleration: [f.ego_dynamic_state[2] as f32, f.ego_dynamic_state[3] as f32],
                driving_command: f.driving_command,
            })
            .collect()
    }
    /// `Scene.get_future_trajectory(n)` (default: all future frames), ego-local float64.
    pub fn future_trajectory(&self, n: Option<usize>) -> Vec<[f64; 3]> {
        let start = self.metadata.num_history_frames - 1;
        let n = n.unwrap_or(self.metadata.num_future_frames).min(self.frames.len() - 1 - start);
        let global: Vec<[f64; 3]> = self.frames[start..=start + n].iter().map(LogFrame::global_pose).collect();
        absolute_to_relative(global[0], &global[1..])
    }
    /// `Scene.get_history_trajectory()`, ego-local float64.
    pub fn history_trajectory(&self) -> Vec<[f64; 3]> {
        let h = self.metadata.num_history_frames;
        let global: Vec<[f64; 3]> = self.frames[..h].iter().map(LogFrame::global_pose).collect();
        absolute_to_relative(global[h - 1], &global)
    }

    /// The scene crate's [`Scene`]: global ego poses (pyquaternion yaw), float32 velocities / accelerations,
    /// global agents (navsim's annotation → tracked-object transform), lights, route, and the current frame's
    /// camera calibration (`width` × `height` per camera from `image_size`, e.g. the JPEG header; 1920 × 1080
    /// when it gives `None`).
    pub fn to_scene(&self, image_size: &ImageSizeFn<'_>) -> Result<Scene> {
        let frames = self.frames.iter().map(frame_to_scene).collect::<Result<Vec<_>>>()?;
        let cur = self.current();
        let cameras = cur
            .cams
            .iter()
            .map(|(&name, c)| {
                let (width, height) = image_size(&c.data_path).unwrap_or((1920, 1080));
                camera_to_scene(name, c, width, height)
            })
            .collect();
        Ok(Scene {
            token: self.metadata.initial_token.clone(),
            log_name: self.metadata.log_name.clone(),
            map_name: self.metadata.map_name.clone(),
            num_history_frames: self.metadata.num_history_frames,
            num_future_frames: self.metadata.num_future_frames,
            frames,
            cameras,
            situations: Vec::new(),
        })
    }
}

/// One OpenScene camera as a scene-crate [`Camera`] of `width` × `height` pixels. `sensor_to_ego` is
/// `sensor2lidar_*` unchanged, as navsim uses it: OpenScene stores nuPlan's camera → ego extrinsic under that
/// name, so the frame's `lidar2ego` is not composed in (see [`LogCamera::sensor2lidar_rotation`]).
pub fn camera_to_scene(name: CameraName, c: &LogCamera, width: u32, height: u32) -> Camera {
    Camera {
        name,
        width,
        height,
        intrinsics: c.intrinsics,
        distortion: c.distortion,
        sensor_to_ego: Pose3 { rotation: c.sensor2lidar_rotation, translation: c.sensor2lidar_translation },
    }
}

/// One OpenScene frame as a scene-crate [`Frame`] (no images).
pub fn frame_to_scene(f: &LogFrame) -> Result<Frame> {
    let err = |m: String| NavsimError::Scene { token: f.token.clone(), message: m };
    let pose = f.global_pose();
    let a = &f.anns;
    let local: Vec<[f64; 3]> = a.boxes.iter().map(|b| [b[0], b[1], b[6]]).collect();
    let global = relative_to_absolute(pose, &local);
    let mut agents = Vec::with_capacity(a.boxes.len());
    for (i, b) in a.boxes.iter().enumerate() {
        let kind = agent_kind(&a.names[i]).ok_or_else(|| err(format!("unknown object class {:?}", a.names[i])))?;
        let v = a.velocity_3d[i];
        let velocity = if kind.is_dynamic() { Point2::new(v[0], v[1]).rotate(pose[2]) } else { Point2::default() };
        agents.push(Agent {
            track_token: a.track_tokens[i].clone(),
            kind,
            pose: Pose2::from(global[i]),
            length: b[3],
            width: b[4],
            height: b[5],
            velocity,
        });
    }
    let mut traffic_lights: Vec<TrafficLightStatus> = f
        .traffic_lights
        .iter()
        .map(|&(id, red)| TrafficLightStatus {
            lane_connector_id: id.max(0) as u64,
            state: if red { LightState::Red } else { LightState::Green },
        })
        .collect();
    traffic_lights.sort_by_key(|l| l.lane_connector_id);
    let roadblock_ids = f
        .roadblock_ids
        .iter()
        .map(|r| r.parse::<u64>().map_err(|_| err(format!("roadblock id {r:?} is not an integer"))))
        .collect::<Result<Vec<_>>>()?;
    let d = f.ego_dynamic_state;
    Ok(Frame {
        token: f.token.clone(),
        timestamp_us: f.timestamp_us,
        ego: EgoStatus {
            pose: Pose2::from(pose),
            velocity: Point2::new(d[0] as f32 as f64, d[1] as f32 as f64),
            acceleration: Point2::new(d[2] as f32 as f64, d[3] as f32 as f64),
            driving_command: driving_command(f.driving_command),
        },
        agents,
        traffic_lights,
        roadblock_ids,
        images: Default::default(),
        teacher_images: Default::default(),
    })
}

/// navsim's `filter_scenes` over the logs of a directory (`*.pkl`, in file-name order), in log order.
pub fn load_scenes(logs_dir: &Path, filter: &SceneFilter) -> Result<Vec<NavsimScene>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(logs_dir)
        .map_err(|e| NavsimError::io(logs_dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "pkl"))
        .collect();
    files.sort();
    if let Some(names) = &filter.log_names {
        let names: BTreeSet<&str> = names.iter().map(|s| s.as_str()).collect();
        files.retain(|p| p.file_stem().and_then(|s| s.to_str()).is_some_and(|s| names.contains(s)));
    }
    let tokens: Option<BTreeSet<&str>> = filter.tokens.as_ref().map(|t| t.iter().map(|s| s.as_str()).collect());
    let mut out = Vec::new();
    for path in files {
        let frames = read_log(&path)?;
        for scene in windows(&frames, filter) {
            if tokens.as_ref().is_some_and(|t| !t.contains(scene.token())) {
                continue;
            }
            out.push(scene);
            if filter.max_scenes.is_some_and(|m| out.len() >= m) {
                return Ok(out);
            }
        }
    }
    Ok(out)
}

/// The scene windows of one log (before any token filter).
pub fn windows(frames: &[LogFrame], filter: &SceneFilter) -> Vec<NavsimScene> {
    let n = filter.num_frames();
    let h = filter.num_history_frames;
    (0..frames.len())
        .step_by(filter.frame_interval.max(1))
        .filter_map(|i| {
            let w = frames.get(i..i + n)?;
            if filter.has_route && w[h - 1].roadblock_ids.is_empty() {
                return None;
            }
            let cur = &w[h - 1];
            Some(NavsimScene {
                metadata: SceneMetadata {
                    log_name: cur.log_name.clone(),
                    scene_token: cur.scene_token.clone(),
                    map_name: nuplan_location(&cur.map_location).to_string(),
                    initial_token: cur.token.clone(),
                    num_history_frames: h,
                    num_future_frames: filter.num_future_frames,
                },
                frames: w.to_vec(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> SceneFilter {
        SceneFilter::parse_yaml(text).unwrap()
    }

    #[test]
    fn yaml_null_list_keys_mean_no_filter() {
        for v in ["", " ~", " null"] {
            let f = parse(&format!("log_names:{v}\ntokens:{v}\nmax_scenes: 3\n"));
            assert_eq!((f.log_names, f.tokens, f.max_scenes), (None, None, Some(3)), "value {v:?}");
        }
        // A key without items at the end of the file is null too.
        assert_eq!(parse("tokens: ['a']\nlog_names:\n").log_names, None);
    }

    #[test]
    fn yaml_empty_flow_list_selects_nothing() {
        let f = parse("log_names: []\ntokens: [ ]\n");
        assert_eq!(f.log_names, Some(Vec::new()));
        assert_eq!(f.tokens, Some(Vec::new()));
    }

    #[test]
    fn yaml_block_and_flow_lists_give_the_same_items() {
        let block = parse("log_names:\n  - 'log_a'\n  - \"log_b\" # comment\n  - log_c\ntokens:\n- t1\n");
        let flow = parse("log_names: ['log_a', \"log_b\", log_c] # comment\ntokens: [t1]\n");
        let want = Some(vec!["log_a".to_string(), "log_b".to_string(), "log_c".to_string()]);
        assert_eq!(block.log_names, want);
        assert_eq!(flow.log_names, want);
        assert_eq!(block.tokens, Some(vec!["t1".to_string()]));
        assert_eq!(flow.tokens, block.tokens);
    }

    #[test]
    fn yaml_unsupported_list_values_are_errors_naming_the_key() {
        for v in ["[a, [b]]", "[a, 'b, c']", "[a,, b]", "log_a", "[a, b"] {
            let err = SceneFilter::parse_yaml(&format!("num_future_frames: 8\nlog_names: {v}\n")).unwrap_err();
            assert!(
                matches!(&err, NavsimError::Filter { path: None, line: Some(2), key: Some(k), .. } if k == "log_names"),
                "{v}: {err:?}"
            );
            let err = err.to_string();
            assert!(err.contains("line 2") && err.contains("`log_names`"), "{v}: {err}");
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("split.yaml");
        std::fs::write(&path, "tokens: [a, {b: c}]\n").unwrap();
        let err = SceneFilter::read_yaml(&path).unwrap_err().to_string();
        assert!(err.contains("split.yaml") && err.contains("`tokens`"), "{err}");
        let err = SceneFilter::parse_yaml("frame_interval: often\n").unwrap_err().to_string();
        assert_eq!(err, "scene filter: line 1: `frame_interval`: expected an integer, found \"often\"");
    }
}
