//! Bad inputs give clear errors: malformed pickles, GPKG files with unknown geometry types, missing sensor
//! files. Broken copies are made in temporary directories.

use drivestack_navsim::import::{import_dataset, ImportOptions};
use drivestack_navsim::log::{parse_log, read_log};
use drivestack_navsim::map::ProjectedMap;
use drivestack_navsim::pickle::PickleError;
use drivestack_navsim::scene::SceneFilter;
use drivestack_navsim::sensors::{read_pcd, LazyImage};
use drivestack_navsim::{BlobError, NavsimError};
use std::path::{Path, PathBuf};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}
const LOG: &str = "navsim_logs/test/2021.08.17.16.57.11_veh-99_00016_00056.pkl";

#[test]
fn malformed_pickles() {
    let bytes = std::fs::read(fixtures().join(LOG)).unwrap();
    let p = Path::new("x.pkl");
    // Truncated in the middle.
    let e = parse_log(&bytes[..bytes.len() / 2], p).unwrap_err();
    assert!(matches!(e, NavsimError::Pickle { source: PickleError::Truncated(_), .. }), "{e}");
    assert!(e.to_string().starts_with("x.pkl: not a readable pickle"), "{e}");
    // Not a list: a pickled dict {}.
    let e = parse_log(&[0x80, 2, b'}', b'.'], p).unwrap_err();
    assert!(e.to_string().contains("expected a list of frame dicts, found a dict"), "{e}");
    // A frame without its keys: [{}].
    let e = parse_log(&[0x80, 2, b']', b'(', b'}', b'e', b'.'], p).unwrap_err();
    match &e {
        NavsimError::LogField { frame: 0, key, message, .. } => {
            assert_eq!(message, "missing", "{key}");
        }
        other => panic!("{other}"),
    }
    // A key with the wrong type: [{'roadblock_ids': 5}].
    let mut wrong = vec![0x80, 2, b']', b'(', b'}', 0x8c, 13];
    wrong.extend(b"roadblock_ids");
    wrong.extend([b'K', 5, b's', b'e', b'.']);
    let e = parse_log(&wrong, p).unwrap_err();
    assert!(e.to_string().contains("frame 0: key `roadblock_ids`: expected a list, found int"), "{e}");
    // An opcode outside the implemented set is reported with its position.
    let needle = b"\x8c\x05token\x94\x8c\x10";
    let at = bytes.windows(needle.len()).position(|w| w == needle).unwrap();
    let mut bad = bytes.clone();
    bad[at + needle.len() - 2] = 0xfe;
    let e = parse_log(&bad, p).unwrap_err();
    assert!(
        matches!(e, NavsimError::Pickle { source: PickleError::UnsupportedOpcode { op: 0xfe, pos }, .. } if pos == at + needle.len() - 2),
        "{e}"
    );
    // A missing file names its path.
    let e = read_log("/nonexistent/log.pkl").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/log.pkl"), "{e}");
}

#[test]
fn gpkg_with_unknown_geometry_type() {
    let tmp = tempfile::tempdir().unwrap();
    let gpkg = tmp.path().join("map.gpkg");
    std::fs::copy(fixtures().join("maps/us-ma-boston/synthetic-1.0/map.gpkg"), &gpkg).unwrap();
    let mut perms = std::fs::metadata(&gpkg).unwrap().permissions();
    #[allow(clippy::permissions_set_readonly_false)]
    perms.set_readonly(false);
    std::fs::set_permissions(&gpkg, perms).unwrap();
    {
        let conn = rusqlite::Connection::open(&gpkg).unwrap();
        // GeoPackage header without envelope + WKB of type 17 (not an OGC type).
        let mut blob = vec![b'G', b'P', 0, 0x01];
        blob.extend(4326i32.to_le_bytes());
        blob.push(1);
        blob.extend(17u32.to_le_bytes());
        // The rtree triggers of a GPKG call functions plain SQLite lacks: drop them for the edit.
        let triggers: Vec<String> = conn
            .prepare("SELECT name FROM sqlite_master WHERE type = 'trigger'")
            .unwrap()
            .query_map([], |r| r.get(0))
            .unwrap()
            .map(|r| r.unwrap())
            .collect();
        for t in triggers {
            conn.execute(&format!("DROP TRIGGER \"{t}\""), []).unwrap();
        }
        conn.execute("UPDATE crosswalks SET geom = ?1 WHERE fid = 72002", [blob]).unwrap();
    }
    let e = ProjectedMap::read(&gpkg).unwrap_err();
    match &e {
        NavsimError::GeometryBlob { layer, fid, error, .. } => {
            assert_eq!((layer.as_str(), *fid), ("crosswalks", 72002));
            assert_eq!(*error, BlobError::UnknownType { code: 17 });
        }
        other => panic!("{other}"),
    }
    assert!(e.to_string().contains("map.gpkg: layer `crosswalks` feature 72002: unknown WKB geometry type 17"), "{e}");
    // A file that is not a GeoPackage at all.
    let junk = tmp.path().join("junk.gpkg");
    std::fs::write(&junk, b"not sqlite").unwrap();
    assert!(ProjectedMap::read(&junk).unwrap_err().to_string().contains("junk.gpkg"));
}

#[test]
fn sensor_files_load_lazily_and_missing_ones_are_named() {
    let root = fixtures().join("sensor_blobs/test");
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixtures().join("expected/sensors.json")).unwrap()).unwrap();
    let f0 = &expected["cameras"]["cam_f0"];
    let img = LazyImage::new(&root, f0["camera_path"].as_str().unwrap());
    assert_eq!(img.dimensions().unwrap(), (64, 36));
    let rgb = img.load().unwrap();
    assert_eq!((rgb.width, rgb.height, rgb.pixels.len()), (64, 36, 64 * 36 * 3));
    // Another JPEG decoder than PIL's may differ by a few levels per pixel.
    for (m, e) in rgb.mean_rgb().iter().zip(f0["mean_rgb_pil_decode"].as_array().unwrap()) {
        assert!((m - e.as_f64().unwrap()).abs() < 3.0, "{m} vs {e}");
    }
    let missing = LazyImage::new(&root, "nolog/CAM_F0/0000.jpg");
    let e = missing.load().unwrap_err();
    assert!(e.to_string().contains("nolog/CAM_F0/0000.jpg"), "{e}");

    // Import with an empty sensor directory: the first missing image is named.
    let tmp = tempfile::tempdir().unwrap();
    let opts = ImportOptions {
        logs: fixtures().join("navsim_logs/test"),
        maps: fixtures().join("maps"),
        sensors: Some(tmp.path().join("empty")),
        filter: SceneFilter { max_scenes: Some(1), ..SceneFilter::navtest() },
        split: None,
    };
    let e = import_dataset(&opts, &tmp.path().join("ds"), false).unwrap_err();
    assert!(matches!(e, NavsimError::Sensor { .. }), "{e}");
    assert!(e.to_string().contains("empty/2021.08.17.16.57.11_veh-99_00016_00056/CAM_"), "{e}");
}

#[test]
fn lidar_point_cloud_equals_expected_and_bad_pcd_is_named() {
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixtures().join("expected/sensors.json")).unwrap()).unwrap();
    let l = &expected["lidar"];
    let pc = read_pcd(&fixtures().join("sensor_blobs/test").join(l["lidar_path"].as_str().unwrap())).unwrap();
    assert_eq!(pc.fields, ["x", "y", "z", "intensity", "ring", "lidar_info"]);
    assert_eq!([pc.rows.len(), pc.len()], [6, l["shape"][1].as_u64().unwrap() as usize]);
    // `points` lists the first points, each with its 6 fields.
    for (i, p) in l["points"].as_array().unwrap().iter().enumerate() {
        for (f, v) in p.as_array().unwrap().iter().enumerate() {
            assert_eq!(pc.rows[f][i] as f64, v.as_f64().unwrap(), "point {i} field {f}");
        }
    }
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad.pcd");
    std::fs::write(&bad, "VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nPOINTS 3\nDATA binary\n\0\0")
        .unwrap();
    let e = read_pcd(&bad).unwrap_err();
    assert!(e.to_string().contains("bad.pcd") && e.to_string().contains("fewer than 3 points"), "{e}");
    assert!(read_pcd(&tmp.path().join("missing.pcd")).unwrap_err().to_string().contains("missing.pcd"));
}
