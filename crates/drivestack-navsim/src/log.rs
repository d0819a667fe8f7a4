//! OpenScene v1.1 log pickles (`navsim_logs/<split>/<log>.pkl`, PDMS.md §8.1): a list of one dict per 2 Hz key
//! frame, decoded into [`LogFrame`]s with every key navsim reads (and the calibration it passes on).
//!
//! A key navsim reads that is missing or has the wrong type is an error naming the file, the frame and the key.
//! Keys navsim never reads (`can_bus`, `occ_gt_final_path`, …) are ignored.

use crate::error::{NavsimError, Result};
use crate::pickle::{self, ArrayData, Value};
use drivestack_scene::geom::Quaternion;
use drivestack_scene::CameraName;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One camera of one frame (OpenScene `cams[CAM_*]`).
#[derive(Debug, Clone, PartialEq)]
pub struct LogCamera {
    /// Image path relative to `sensor_blobs/<split>/`.
    pub data_path: String,
    /// Camera → ego rotation (row-major), despite the key's name. OpenScene's `get_cam_info_from_lidar_pc`
    /// copies nuPlan's per-log camera extrinsic (`camera.rotation` / `camera.translation`, the camera pose in
    /// the ego frame) into `sensor2lidar_*` without going through `lidar2ego`; navsim's `Camera` carries the
    /// values unchanged, and its camera visualisation projects the ego-frame annotation boxes with them
    /// directly. Composing [`LogFrame::lidar2ego_rotation`] in would apply the lidar mounting twice.
    pub sensor2lidar_rotation: [[f64; 3]; 3],
    /// Camera → ego translation (metres); see `sensor2lidar_rotation`.
    pub sensor2lidar_translation: [f64; 3],
    pub intrinsics: [[f64; 3]; 3],
    pub distortion: [f64; 5],
}

/// OpenScene annotations of one frame, in the ego frame (OpenScene's conventions, README §3.1 of the fixture).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LogAnnotations {
    /// x, y, z, length, width, height, yaw (ego frame; yaw not wrapped).
    pub boxes: Vec<[f64; 7]>,
    pub names: Vec<String>,
    pub velocity_3d: Vec<[f64; 3]>,
    pub instance_tokens: Vec<String>,
    pub track_tokens: Vec<String>,
}

/// One OpenScene key frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LogFrame {
    pub token: String,
    pub frame_idx: i64,
    pub timestamp_us: i64,
    pub log_name: String,
    pub log_token: String,
    pub scene_name: String,
    pub scene_token: String,
    pub map_location: String,
    pub vehicle_name: String,
    pub roadblock_ids: Vec<String>,
    pub lidar_path: Option<String>,
    /// Lidar → ego translation (OpenScene `lidar2ego_translation`, nuPlan's `lidar` extrinsic); `None` when
    /// the frame has no such key. navsim never reads it, and camera extrinsics do not use it (see
    /// [`LogCamera::sensor2lidar_rotation`]).
    pub lidar2ego_translation: Option<[f64; 3]>,
    /// Lidar → ego rotation, quaternion w, x, y, z (OpenScene `lidar2ego_rotation`); `None` when absent.
    pub lidar2ego_rotation: Option<[f64; 4]>,
    /// Rear-axle position, global (UTM).
    pub ego2global_translation: [f64; 3],
    /// Quaternion w, x, y, z.
    pub ego2global_rotation: [f64; 4],
    /// vx, vy, ax, ay in the body frame.
    pub ego_dynamic_state: [f64; 4],
    /// (lane connector id, is red).
    pub traffic_lights: Vec<(i64, bool)>,
    /// One-hot (left, straight, right, unknown).
    pub driving_command: [i64; 4],
    pub cams: BTreeMap<CameraName, LogCamera>,
    pub sample_prev: Option<String>,
    pub sample_next: Option<String>,
    pub anns: LogAnnotations,
}

/// pyquaternion's `Quaternion(w, x, y, z).yaw_pitch_roll[0]`: [`Quaternion::yaw`] (normalised only when
/// |1 − Σq²| ≥ 1e-14, then `atan2(2(w·z − x·y), 1 − 2(y² + z²))` — note the minus sign, README §3.1 of the
/// fixture; a zero quaternion, which pyquaternion leaves unnormalised, has yaw 0), for a `[w, x, y, z]` array.
pub fn pyquaternion_yaw(q: [f64; 4]) -> f64 {
    Quaternion { w: q[0], x: q[1], y: q[2], z: q[3] }.yaw()
}

impl LogFrame {
    /// Global rear-axle pose `[x, y, heading]` as navsim builds it (float64, pyquaternion yaw).
    pub fn global_pose(&self) -> [f64; 3] {
        [self.ego2global_translation[0], self.ego2global_translation[1], pyquaternion_yaw(self.ego2global_rotation)]
    }
}

/// Reads one log pickle.
pub fn read_log(path: impl AsRef<Path>) -> Result<Vec<LogFrame>> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| NavsimError::io(path, e))?;
    parse_log(&bytes, path)
}

/// Decodes the bytes of a log pickle (`path` is only used in errors).
pub fn parse_log(bytes: &[u8], path: &Path) -> Result<Vec<LogFrame>> {
    let value = pickle::from_slice(bytes).map_err(|source| NavsimError::Pickle { path: path.to_path_buf(), source })?;
    let Value::List(items) = value else {
        return Err(NavsimError::Log {
            path: path.to_path_buf(),
            message: format!("expected a list of frame dicts, found a {}", value.type_name()),
        });
    };
    items.iter().enumerate().map(|(i, v)| FrameCtx { path, frame: i, v }.frame()).collect()
}

struct FrameCtx<'a> {
    path: &'a Path,
    frame: usize,
    v: &'a Value,
}

impl FrameCtx<'_> {
    fn err(&self, key: &str, message: impl Into<String>) -> NavsimError {
        NavsimError::LogField {
            path: PathBuf::from(self.path),
            frame: self.frame,
            key: key.into(),
            message: message.into(),
        }
    }
    fn get(&self, key: &str) -> Result<&Value> {
        if !matches!(self.v, Value::Dict(_)) {
            return Err(self.err(key, format!("the frame is a {}, not a dict", self.v.type_name())));
        }
        self.v.get(key).ok_or_else(|| self.err(key, "missing"))
    }
    fn string(&self, key: &str) -> Result<String> {
        match self.get(key)? {
            Value::Str(s) => Ok(s.clone()),
            v => Err(self.err(key, format!("expected str, found {}", v.type_name()))),
        }
    }
    fn opt_string(&self, key: &str) -> Result<Option<String>> {
        match self.v.get(key) {
            None | Some(Value::None) => Ok(None),
            Some(Value::Str(s)) => Ok(Some(s.clone())),
            Some(v) => Err(self.err(key, format!("expected str or None, found {}", v.type_name()))),
        }
    }
    fn int(&self, key: &str) -> Result<i64> {
        match self.get(key)? {
            Value::Int(i) => Ok(*i),
            v => Err(self.err(key, format!("expected int, found {}", v.type_name()))),
        }
    }
    fn floats<const N: usize>(&self, key: &str, v: &Value) -> Result<[f64; N]> {
        let xs = floats_of(v).ok_or_else(|| self.err(key, format!("expected numbers, found {}", v.type_name())))?;
        xs.try_into().map_err(|xs: Vec<f64>| self.err(key, format!("expected {N} numbers, found {}", xs.len())))
    }
    /// Numbers of an optional key: `None` when it is absent or `None`, an error when it holds something else.
    fn opt_floats<const N: usize>(&self, key: &str) -> Result<Option<[f64; N]>> {
        match self.v.get(key) {
            None | Some(Value::None) => Ok(None),
            Some(v) => self.floats(key, v).map(Some),
        }
    }
    fn frame(&self) -> Result<LogFrame> {
        let roadblock_ids = match self.get("roadblock_ids")? {
            Value::List(l) | Value::Tuple(l) => l
                .iter()
                .map(|x| match x {
                    Value::Str(s) => Ok(s.clone()),
                    Value::Int(i) => Ok(i.to_string()),
                    v => Err(self.err("roadblock_ids", format!("expected str items, found {}", v.type_name()))),
                })
                .collect::<Result<Vec<_>>>()?,
            Value::None => Vec::new(),
            v => return Err(self.err("roadblock_ids", format!("expected a list, found {}", v.type_name()))),
        };
        let traffic_lights = match self.get("traffic_lights")? {
            Value::List(l) | Value::Tuple(l) => l
                .iter()
                .map(|x| match x {
                    Value::Tuple(p) | Value::List(p) if p.len() == 2 => match (&p[0], &p[1]) {
                        (Value::Int(id), Value::Bool(red)) => Ok((*id, *red)),
                        (Value::Int(id), Value::Int(red)) => Ok((*id, *red != 0)),
                        _ => Err(self.err("traffic_lights", "expected (int, bool) pairs")),
                    },
                    _ => Err(self.err("traffic_lights", "expected (int, bool) pairs")),
                })
                .collect::<Result<Vec<_>>>()?,
            v => return Err(self.err("traffic_lights", format!("expected a list, found {}", v.type_name()))),
        };
        let dc = self.get("driving_command")?;
        let driving_command: [f64; 4] = self.floats("driving_command", dc)?;
        let cams = self.cams()?;
        Ok(LogFrame {
            token: self.string("token")?,
            frame_idx: self
                .v
                .get("frame_idx")
                .and_then(|v| if let Value::Int(i) = v { Some(*i) } else { None })
                .unwrap_or(0),
            timestamp_us: self.int("timestamp")?,
            log_name: self.string("log_name")?,
            log_token: self.opt_string("log_token")?.unwrap_or_default(),
            scene_name: self.opt_string("scene_name")?.unwrap_or_default(),
            scene_token: self.string("scene_token")?,
            map_location: self.string("map_location")?,
            vehicle_name: self.opt_string("vehicle_name")?.unwrap_or_default(),
            roadblock_ids,
            lidar_path: self.opt_string("lidar_path")?,
            lidar2ego_translation: self.opt_floats("lidar2ego_translation")?,
            lidar2ego_rotation: self.opt_floats("lidar2ego_rotation")?,
            ego2global_translation: self.floats("ego2global_translation", self.get("ego2global_translation")?)?,
            ego2global_rotation: self.floats("ego2global_rotation", self.get("ego2global_rotation")?)?,
            ego_dynamic_state: self.floats("ego_dynamic_state", self.get("ego_dynamic_state")?)?,
            traffic_lights,
            driving_command: driving_command.map(|x| x as i64),
            cams,
            sample_prev: self.opt_string("sample_prev")?,
            sample_next: self.opt_string("sample_next")?,
            anns: self.anns()?,
        })
    }
    fn cams(&self) -> Result<BTreeMap<CameraName, LogCamera>> {
        let mut out = BTreeMap::new();
        let Value::Dict(items) = self.get("cams")? else {
            return Err(self.err("cams", "expected a dict"));
        };
        for (k, v) in items {
            let Value::Str(name) = k else {
                return Err(self.err("cams", "camera names must be strings"));
            };
            let Some(cam) = CameraName::parse(name) else {
                continue;
            };
            let key = format!("cams.{name}");
            let sub = FrameCtx { path: self.path, frame: self.frame, v };
            let field = |f: &str| sub.get(f).map_err(|_| self.err(&format!("{key}.{f}"), "missing"));
            let mat = |f: &str| -> Result<[[f64; 3]; 3]> {
                let m: [f64; 9] = self.floats(&format!("{key}.{f}"), field(f)?)?;
                Ok([[m[0], m[1], m[2]], [m[3], m[4], m[5]], [m[6], m[7], m[8]]])
            };
            let data_path = match field("data_path")? {
                Value::Str(s) => s.clone(),
                _ => return Err(self.err(&format!("{key}.data_path"), "expected str")),
            };
            out.insert(
                cam,
                LogCamera {
                    data_path,
                    sensor2lidar_rotation: mat("sensor2lidar_rotation")?,
                    sensor2lidar_translation: self
                        .floats(&format!("{key}.sensor2lidar_translation"), field("sensor2lidar_translation")?)?,
                    intrinsics: mat("cam_intrinsic")?,
                    distortion: match sub.v.get("distortion") {
                        Some(d) => self.floats(&format!("{key}.distortion"), d)?,
                        None => [0.0; 5],
                    },
                },
            );
        }
        Ok(out)
    }
    fn anns(&self) -> Result<LogAnnotations> {
        let a = self.get("anns")?;
        let sub = FrameCtx { path: self.path, frame: self.frame, v: a };
        let rows = |key: &str, width: usize| -> Result<Vec<Vec<f64>>> {
            let v = sub.get(key).map_err(|_| self.err(&format!("anns.{key}"), "missing"))?;
            let xs = floats_of(v).ok_or_else(|| self.err(&format!("anns.{key}"), "expected a numeric array"))?;
            if xs.len() % width != 0 {
                return Err(self.err(&format!("anns.{key}"), format!("{} numbers is not N × {width}", xs.len())));
            }
            Ok(xs.chunks_exact(width).map(|c| c.to_vec()).collect())
        };
        let strings = |key: &str| -> Result<Vec<String>> {
            let v = sub.get(key).map_err(|_| self.err(&format!("anns.{key}"), "missing"))?;
            strings_of(v).ok_or_else(|| self.err(&format!("anns.{key}"), "expected a list of strings"))
        };
        let boxes: Vec<[f64; 7]> =
            rows("gt_boxes", 7)?.into_iter().map(|r| r.try_into().expect("rows have 7 columns")).collect();
        let velocity_3d: Vec<[f64; 3]> =
            rows("gt_velocity_3d", 3)?.into_iter().map(|r| r.try_into().expect("rows have 3 columns")).collect();
        let names = strings("gt_names")?;
        let instance_tokens = strings("instance_tokens")?;
        let track_tokens = strings("track_tokens")?;
        let n = boxes.len();
        for (k, len) in [
            ("gt_names", names.len()),
            ("gt_velocity_3d", velocity_3d.len()),
            ("instance_tokens", instance_tokens.len()),
            ("track_tokens", track_tokens.len()),
        ] {
            if len != n {
                return Err(self.err(&format!("anns.{k}"), format!("{len} entries for {n} boxes")));
            }
        }
        Ok(LogAnnotations { boxes, names, velocity_3d, instance_tokens, track_tokens })
    }
}

/// Numbers of a list, tuple or numeric numpy array (flattened).
fn floats_of(v: &Value) -> Option<Vec<f64>> {
    match v {
        Value::Array(a) => a.to_f64(),
        Value::List(l) | Value::Tuple(l) => {
            let mut out = Vec::new();
            for x in l {
                match x {
                    Value::Float(f) => out.push(*f),
                    Value::Int(i) => out.push(*i as f64),
                    Value::Bool(b) => out.push(*b as i64 as f64),
                    other => out.extend(floats_of(other)?),
                }
            }
            Some(out)
        }
        _ => None,
    }
}

fn strings_of(v: &Value) -> Option<Vec<String>> {
    match v {
        Value::Array(a) => match &a.data {
            ArrayData::Str(s) => Some(s.clone()),
            _ if a.is_empty() => Some(Vec::new()),
            _ => None,
        },
        Value::List(l) | Value::Tuple(l) => {
            l.iter().map(|x| if let Value::Str(s) = x { Some(s.clone()) } else { None }).collect()
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pyquaternion_yaw_normalises_like_pyquaternion() {
        // 90° about +z, not unit length: normalised first.
        let q = [2.0, 0.0, 0.0, 2.0];
        assert!((pyquaternion_yaw(q) - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        // 180° about +z: π; 180° about +x (roll only): 0.
        assert_eq!(pyquaternion_yaw([0.0, 0.0, 0.0, 1.0]), std::f64::consts::PI);
        assert_eq!(pyquaternion_yaw([0.0, 1.0, 0.0, 0.0]), 0.0);
        // The zero quaternion stays unnormalised (pyquaternion skips a zero norm): yaw 0, not NaN.
        assert_eq!(pyquaternion_yaw([0.0; 4]), 0.0);
    }
}
