//! The pickle reader on pickles written by real numpy (`tests/data/numpy/`, see its README): numpy 1.26
//! (`numpy.core.*` globals, as in the OpenScene logs) and numpy 2.4 (`numpy._core.*`), protocols 2, 4 and 5;
//! float64 / float32 / int64 / int32 / bool / unicode / big-endian arrays, 0-d, 2-d, empty and Fortran-ordered
//! arrays, numpy scalars. Also an OpenScene frame with a non-identity `lidar2ego`, whose camera extrinsics
//! must come through unchanged.

use drivestack_navsim::log::parse_log;
use drivestack_navsim::pickle::{from_slice, ArrayData, NdArray, Value};
use drivestack_navsim::scene::camera_to_scene;
use drivestack_scene::CameraName;
use std::path::PathBuf;

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/numpy").join(name)
}

fn array<'a>(v: &'a Value, key: &str) -> &'a NdArray {
    match v.get(key) {
        Some(Value::Array(a)) => a,
        other => panic!("{key}: {other:?}"),
    }
}

fn f64s(a: &NdArray) -> &[f64] {
    match &a.data {
        ArrayData::F64(v) => v,
        other => panic!("{other:?}"),
    }
}

fn check_arrays(v: &Value, what: &str) {
    let a = array(v, "f8_2d");
    assert_eq!(a.shape, vec![2, 3], "{what}");
    assert_eq!(f64s(a), &[0.25, 0.75, 1.25, 1.75, 2.25, 2.75], "{what}");

    let a = array(v, "f4_2d");
    assert_eq!(a.shape, vec![3, 2], "{what}");
    let want: Vec<f64> = (0..6).map(|i| (i as f32 / 3.0f32) as f64).collect();
    assert_eq!(f64s(a), want.as_slice(), "{what}");

    let a = array(v, "i8_1d");
    assert_eq!((a.shape.clone(), a.data.clone()), (vec![4], ArrayData::I64(vec![-3, 0, 7, 1 << 40])), "{what}");
    let a = array(v, "i4_1d");
    assert_eq!(a.data, ArrayData::I64(vec![-1, 5]), "{what}");

    // 0-d array: empty shape, one element.
    let a = array(v, "f8_0d");
    assert_eq!((a.shape.clone(), f64s(a).to_vec()), (vec![], vec![2.75]), "{what}");

    // Fortran-ordered arrays come out in C (row-major) order.
    let a = array(v, "f8_fortran");
    assert_eq!(a.shape, vec![2, 3], "{what}");
    assert_eq!(f64s(a), &[10.0, 11.0, 12.0, 13.0, 14.0, 15.0], "{what}");
    let a = array(v, "f4_fortran");
    assert_eq!(a.shape, vec![3, 4], "{what}");
    let want: Vec<f64> = (0..12).map(|i| i as f64 - 5.5).collect();
    assert_eq!(f64s(a), want.as_slice(), "{what}");

    assert_eq!(array(v, "bool_1d").data, ArrayData::Bool(vec![true, false, true]), "{what}");
    assert_eq!(
        array(v, "u_1d").data,
        ArrayData::Str(vec!["vehicle".into(), "pedestrian".into(), "bicycle".into()]),
        "{what}"
    );
    let a = array(v, "empty_boxes");
    assert_eq!((a.shape.clone(), a.is_empty()), (vec![0, 7], true), "{what}");
    // The decoded data itself is empty (and numeric), not just the shape.
    assert_eq!(a.to_f64(), Some(Vec::new()), "{what}");
    assert_eq!(f64s(array(v, "f8_be")), &[1.5, -2.0], "{what}");

    // numpy scalars decode to plain Python values (float32 widened exactly).
    assert_eq!(v.get("scalar_f8"), Some(&Value::Float(-1.25)), "{what}");
    assert_eq!(v.get("scalar_f4"), Some(&Value::Float(0.1f32 as f64)), "{what}");
    assert_eq!(v.get("scalar_i8"), Some(&Value::Int(-9)), "{what}");
    assert_eq!(v.get("scalar_bool"), Some(&Value::Bool(true)), "{what}");
}

#[test]
fn arrays_written_by_numpy_1_and_2_in_protocols_2_4_5() {
    for dir in ["numpy1", "numpy2"] {
        for proto in [2, 4, 5] {
            let name = format!("{dir}/arrays_p{proto}.pkl");
            let bytes = std::fs::read(data(&name)).unwrap();
            // Protocol 2 opens with PROTO 2, the others with PROTO 4 / 5: the files are what they claim.
            assert_eq!(&bytes[..2], &[0x80, proto as u8], "{name}");
            let v = from_slice(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
            check_arrays(&v, &name);
        }
    }
}

/// Rotation about z by `yaw`.
fn rot_z(yaw: f64) -> [[f64; 3]; 3] {
    let (s, c) = yaw.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

fn matmul(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

#[test]
fn openscene_frame_with_non_identity_lidar2ego_keeps_camera_extrinsics() {
    const CAMS: [&str; 8] = ["CAM_F0", "CAM_L0", "CAM_L1", "CAM_L2", "CAM_R0", "CAM_R1", "CAM_R2", "CAM_B0"];
    let optical = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]];
    for name in [
        "numpy1/frame_lidar2ego_p4.pkl",
        "numpy1/frame_lidar2ego_p5.pkl",
        "numpy2/frame_lidar2ego_p4.pkl",
        "numpy2/frame_lidar2ego_p5.pkl",
    ] {
        let path = data(name);
        let frames = parse_log(&std::fs::read(&path).unwrap(), &path).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(frames.len(), 1, "{name}");
        let f = &frames[0];
        assert_eq!(f.token, "aaaaaaaaaaaaaaaa");
        assert_eq!(f.timestamp_us, 1629219431350102);
        assert_eq!(f.roadblock_ids, vec!["10001", "40001"]);
        assert_eq!(f.traffic_lights, vec![(30001, true), (30002, false)]);
        assert_eq!(f.driving_command, [0, 1, 0, 0]);
        // A list of numpy float64 scalars.
        assert_eq!(f.ego_dynamic_state, [4.5, -0.1, 0.2, 0.0]);
        assert_eq!(f.ego2global_translation, [331000.0, 4691000.0, 12.0]);
        assert_eq!(f.anns.boxes, vec![[10.0, 2.0, 0.5, 4.5, 2.0, 1.6, 0.2]]);
        assert_eq!(f.anns.names, vec!["vehicle"]);
        // The lidar mounting is read (translation a numpy array, rotation a list of floats) ...
        assert_eq!(f.lidar2ego_translation, Some([1.5, -0.25, 1.8]));
        let q = f.lidar2ego_rotation.unwrap();
        assert_eq!(q, [0.05f64.cos(), 0.0, 0.0, 0.05f64.sin()]);
        // ... and not composed into the cameras: `sensor2lidar_*` is nuPlan's camera → ego extrinsic.
        assert_eq!(f.cams.len(), 8);
        for (i, cam) in CAMS.iter().enumerate() {
            let cname = CameraName::parse(cam).unwrap();
            let c = &f.cams[&cname];
            let want = matmul(rot_z(0.5 * i as f64), optical);
            let diff = (0..9).map(|n| (c.sensor2lidar_rotation[n / 3][n % 3] - want[n / 3][n % 3]).abs());
            assert!(diff.fold(0.0, f64::max) < 1e-15, "{name} {cam}");
            assert_eq!(c.sensor2lidar_translation, [1.0 + i as f64, 0.1 * i as f64, 1.6]);
            assert_eq!(c.intrinsics, [[1545.0, 0.0, 960.0], [0.0, 1545.0, 560.0], [0.0, 0.0, 1.0]]);
            assert_eq!(c.distortion, [-0.356, 0.172, -0.00213, 0.000538, -0.0431]);
            let sc = camera_to_scene(cname, c, 1920, 1080);
            assert_eq!(sc.sensor_to_ego.rotation, c.sensor2lidar_rotation, "{name} {cam}");
            assert_eq!(sc.sensor_to_ego.translation, c.sensor2lidar_translation, "{name} {cam}");
        }
    }
}
