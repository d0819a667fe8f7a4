//! Multi-part map geometries, in GeoPackages written from scratch in a temporary directory: MultiPolygon features
//! of polygon-only layers keep every part (as nuplan-devkit keeps the whole geometry), boundaries split into
//! their parts, and the cases navsim cannot handle, or the scene crate cannot hold, are errors naming file,
//! layer and feature.

use drivestack_navsim::map::{boundary_kind, ProjectedMap};
use drivestack_navsim::tmerc::TransverseMercator;
use drivestack_navsim::NavsimError;
use drivestack_scene::geom::Point2;
use drivestack_scene::map::BoundaryKind;
use drivestack_scene::Map;
use std::path::{Path, PathBuf};

type Ring = Vec<[f64; 2]>;

/// A WKB geometry (little endian, 2-D).
enum Wkb {
    LineString(Ring),
    Polygon(Vec<Ring>),
    MultiLineString(Vec<Ring>),
    MultiPolygon(Vec<Vec<Ring>>),
}

fn put_points(out: &mut Vec<u8>, pts: &[[f64; 2]]) {
    out.extend((pts.len() as u32).to_le_bytes());
    for p in pts {
        out.extend(p[0].to_le_bytes());
        out.extend(p[1].to_le_bytes());
    }
}

fn wkb(g: &Wkb) -> Vec<u8> {
    let mut out = vec![1u8];
    match g {
        Wkb::LineString(l) => {
            out.extend(2u32.to_le_bytes());
            put_points(&mut out, l);
        }
        Wkb::Polygon(rings) => {
            out.extend(3u32.to_le_bytes());
            out.extend((rings.len() as u32).to_le_bytes());
            for r in rings {
                put_points(&mut out, r);
            }
        }
        Wkb::MultiLineString(ls) => {
            out.extend(5u32.to_le_bytes());
            out.extend((ls.len() as u32).to_le_bytes());
            for l in ls {
                out.extend(wkb(&Wkb::LineString(l.clone())));
            }
        }
        Wkb::MultiPolygon(ps) => {
            out.extend(6u32.to_le_bytes());
            out.extend((ps.len() as u32).to_le_bytes());
            for p in ps {
                out.extend(wkb(&Wkb::Polygon(p.clone())));
            }
        }
    }
    out
}

/// GeoPackage binary: magic, version 0, flags 0x01 (little endian, no envelope), srs 4326, WKB.
fn gpkg_blob(g: &Wkb) -> Vec<u8> {
    let mut b = vec![b'G', b'P', 0, 0x01];
    b.extend(4326i32.to_le_bytes());
    b.extend(wkb(g));
    b
}

/// One feature: fid, geometry, integer properties.
struct Row {
    fid: i64,
    geom: Wkb,
    props: Vec<(&'static str, i64)>,
}

/// Writes a GeoPackage with a `meta` table (UTM 19N) and the given feature layers.
fn write_gpkg(dir: &Path, layers: Vec<(&str, Vec<Row>)>) -> PathBuf {
    let path = dir.join("map.gpkg");
    let conn = rusqlite::Connection::open(&path).unwrap();
    conn.execute_batch(
        "CREATE TABLE gpkg_contents (table_name TEXT PRIMARY KEY, data_type TEXT);
         CREATE TABLE gpkg_geometry_columns (table_name TEXT, column_name TEXT, geometry_type_name TEXT);
         CREATE TABLE meta (fid INTEGER PRIMARY KEY, key TEXT, value TEXT);
         INSERT INTO gpkg_contents VALUES ('meta', 'attributes');
         INSERT INTO meta (key, value) VALUES ('geographicCoordSystem', 'epsg:4326');
         INSERT INTO meta (key, value) VALUES ('projectedCoordSystem', 'epsg:32619');",
    )
    .unwrap();
    for (name, rows) in layers {
        let mut cols: Vec<&str> = rows.iter().flat_map(|r| r.props.iter().map(|p| p.0)).collect();
        cols.sort();
        cols.dedup();
        let decl: String = cols.iter().map(|c| format!(", {c} INTEGER")).collect();
        conn.execute_batch(&format!(
            "CREATE TABLE {name} (fid INTEGER PRIMARY KEY, geom BLOB{decl});
             INSERT INTO gpkg_contents VALUES ('{name}', 'features');
             INSERT INTO gpkg_geometry_columns VALUES ('{name}', 'geom', 'GEOMETRY');"
        ))
        .unwrap();
        for r in rows {
            let names: String = r.props.iter().map(|p| format!(", {}", p.0)).collect();
            let values: String = r.props.iter().map(|p| format!(", {}", p.1)).collect();
            conn.execute(&format!("INSERT INTO {name} (fid, geom{names}) VALUES (?1, ?2{values})"), {
                rusqlite::params![r.fid, gpkg_blob(&r.geom)]
            })
            .unwrap();
        }
    }
    path
}

/// A closed lon / lat rectangle.
fn rect(lon0: f64, lat0: f64, lon1: f64, lat1: f64) -> Ring {
    vec![[lon0, lat0], [lon1, lat0], [lon1, lat1], [lon0, lat1], [lon0, lat0]]
}

const LAT0: f64 = 42.3600;
const LAT1: f64 = 42.3608;
/// Two parts with a gap of about 80 m between them.
fn two_parts() -> Vec<Vec<Ring>> {
    vec![vec![rect(-71.0610, LAT0, -71.0600, LAT1)], vec![rect(-71.0590, LAT0, -71.0580, LAT1)]]
}

fn utm(lon: f64, lat: f64) -> Point2 {
    let (e, n) = TransverseMercator::from_crs_name("epsg:32619").unwrap().forward(lon, lat);
    Point2::new(e, n)
}

/// Centre of part A, centre of part B, a point in the gap.
fn probes() -> [Point2; 3] {
    let lat = (LAT0 + LAT1) / 2.0;
    [utm(-71.0605, lat), utm(-71.0585, lat), utm(-71.0595, lat)]
}

#[test]
fn polygon_only_layers_keep_every_part_of_a_multipolygon() {
    let tmp = tempfile::tempdir().unwrap();
    let parts = || Wkb::MultiPolygon(two_parts());
    let gpkg = write_gpkg(
        tmp.path(),
        vec![
            ("intersections", vec![Row { fid: 70001, geom: parts(), props: vec![("intersection_type_fid", 1)] }]),
            ("carpark_areas", vec![Row { fid: 74001, geom: parts(), props: vec![] }]),
            ("crosswalks", vec![Row { fid: 72001, geom: parts(), props: vec![] }]),
            ("walkways", vec![Row { fid: 73001, geom: parts(), props: vec![] }]),
            ("generic_drivable_areas", vec![Row { fid: 75001, geom: parts(), props: vec![] }]),
            (
                "road_segments",
                vec![
                    Row { fid: 76001, geom: parts(), props: vec![] },
                    // A plain polygon next to it stays one record.
                    Row { fid: 76002, geom: Wkb::Polygon(vec![rect(-71.0570, LAT0, -71.0560, LAT1)]), props: vec![] },
                ],
            ),
            ("stop_polygons", vec![Row { fid: 71001, geom: parts(), props: vec![("stop_polygon_type_fid", 1)] }]),
        ],
    );
    let layers = ProjectedMap::read(&gpkg).unwrap().to_layers("test").unwrap();
    assert_eq!(layers.intersections.iter().map(|a| a.id).collect::<Vec<_>>(), vec![70001, 70001]);
    assert!(layers.intersections.iter().all(|a| a.signalized));
    assert_eq!(layers.carpark_areas.iter().map(|a| a.id).collect::<Vec<_>>(), vec![74001, 74001]);
    assert_eq!(layers.crosswalks.iter().map(|a| a.id).collect::<Vec<_>>(), vec![72001, 72001]);
    assert_eq!(layers.walkways.iter().map(|a| a.id).collect::<Vec<_>>(), vec![73001, 73001]);
    assert_eq!(layers.generic_drivable_areas.iter().map(|a| a.id).collect::<Vec<_>>(), vec![75001, 75001]);
    assert_eq!(layers.road_segments.iter().map(|a| a.id).collect::<Vec<_>>(), vec![76001, 76001, 76002]);
    assert_eq!(layers.stop_lines.iter().map(|a| a.id).collect::<Vec<_>>(), vec![71001, 71001]);

    // Parts in file order; each part is its own projected rectangle.
    let [a, b, gap] = probes();
    let inter = &layers.intersections;
    assert!(inter[0].polygon.contains(a) && !inter[0].polygon.contains(b));
    assert!(inter[1].polygon.contains(b) && !inter[1].polygon.contains(a));
    // The whole geometry answers like shapely's MultiPolygon.contains: both parts, not the gap.
    let map = Map::new(layers.clone());
    assert_eq!(map.intersection_at(a), Some(70001));
    assert_eq!(map.intersection_at(b), Some(70001));
    assert_eq!(map.intersection_at(gap), None);
    assert!(map.is_drivable(a) && map.is_drivable(b) && !map.is_drivable(gap));
    // Keeping only the larger part (the old behaviour) would have lost one of the two.
    let ea = layers.carpark_areas[0].polygon.area();
    let eb = layers.carpark_areas[1].polygon.area();
    assert!((ea - eb).abs() / ea < 0.01 && ea > 5000.0, "{ea} {eb}");
}

/// A lane layer whose lane polygon is `lane`, with its baseline.
fn lane_gpkg(dir: &Path, lane: Wkb, baseline: Wkb) -> PathBuf {
    write_gpkg(
        dir,
        vec![
            (
                "lanes_polygons",
                vec![Row { fid: 20001, geom: lane, props: vec![("lane_fid", 20001), ("lane_group_fid", 10001)] }],
            ),
            ("baseline_paths", vec![Row { fid: 60001, geom: baseline, props: vec![("lane_fid", 20001)] }]),
        ],
    )
}

#[test]
fn lane_graph_multipolygons_and_multipart_baselines_are_named_errors() {
    let mid = (LAT0 + LAT1) / 2.0;
    let baseline = || Wkb::LineString(vec![[-71.0610, mid], [-71.0600, mid]]);

    // A one-part MultiPolygon lane is that polygon.
    let tmp = tempfile::tempdir().unwrap();
    let one = Wkb::MultiPolygon(vec![two_parts().remove(0)]);
    let layers = ProjectedMap::read(lane_gpkg(tmp.path(), one, baseline())).unwrap().to_layers("t").unwrap();
    assert_eq!(layers.lanes.len(), 1);
    assert!(layers.lanes[0].polygon.contains(probes()[0]));
    assert!(!layers.lanes[0].polygon.contains(probes()[1]));

    // Two parts: the lane type holds one polygon, so this is an error naming file, layer and fid.
    let tmp = tempfile::tempdir().unwrap();
    let gpkg = lane_gpkg(tmp.path(), Wkb::MultiPolygon(two_parts()), baseline());
    let e = ProjectedMap::read(&gpkg).unwrap().to_layers("t").unwrap_err();
    match &e {
        NavsimError::Geometry { path, layer, fid, message } => {
            assert_eq!((path.as_path(), layer.as_str(), *fid), (gpkg.as_path(), "lanes_polygons", 20001));
            assert!(message.contains("MultiPolygon of 2 parts"), "{message}");
        }
        other => panic!("{other}"),
    }
    assert!(e.to_string().contains("map.gpkg: layer `lanes_polygons` feature 20001"), "{e}");

    // A MultiLineString baseline fails in navsim (no `.coords`): an error naming it.
    let tmp = tempfile::tempdir().unwrap();
    let multi =
        Wkb::MultiLineString(vec![vec![[-71.0610, mid], [-71.0605, mid]], vec![[-71.0605, mid], [-71.0600, mid]]]);
    let gpkg = lane_gpkg(tmp.path(), Wkb::Polygon(two_parts().remove(0)), multi);
    let e = ProjectedMap::read(&gpkg).unwrap().to_layers("t").unwrap_err();
    match &e {
        NavsimError::Geometry { layer, fid, message, .. } => {
            assert_eq!((layer.as_str(), *fid), ("baseline_paths", 60001));
            assert!(message.contains("MultiLineString baseline of 2 parts"), "{message}");
        }
        other => panic!("{other}"),
    }
}

#[test]
fn boundaries_split_multilinestrings_and_map_their_type_codes() {
    let tmp = tempfile::tempdir().unwrap();
    let gpkg = write_gpkg(
        tmp.path(),
        vec![(
            "boundaries",
            vec![
                Row {
                    fid: 50001,
                    geom: Wkb::MultiLineString(vec![
                        vec![[-71.0610, LAT0], [-71.0600, LAT0]],
                        vec![[-71.0590, LAT0], [-71.0580, LAT0], [-71.0570, LAT0]],
                    ]),
                    props: vec![("boundary_type_fid", 0)],
                },
                Row {
                    fid: 50002,
                    geom: Wkb::LineString(vec![[-71.0610, LAT1], [-71.0600, LAT1]]),
                    props: vec![("boundary_type_fid", 2)],
                },
                Row {
                    fid: 50003,
                    geom: Wkb::LineString(vec![[-71.0590, LAT1], [-71.0580, LAT1]]),
                    props: vec![("boundary_type_fid", 3)],
                },
            ],
        )],
    );
    let layers = ProjectedMap::read(&gpkg).unwrap().to_layers("t").unwrap();
    let got: Vec<(u64, BoundaryKind, usize)> =
        layers.boundaries.iter().map(|b| (b.id, b.kind, b.line.points().len())).collect();
    assert_eq!(
        got,
        vec![
            (50001, BoundaryKind::LaneDivider, 2),
            (50001, BoundaryKind::LaneDivider, 3),
            (50002, BoundaryKind::RoadEdge, 2),
            (50003, BoundaryKind::RoadEdge, 2),
        ]
    );
    // The parts are not joined: the first ends where the second does not begin (an 80 m gap).
    let (p, q) = (layers.boundaries[0].line.points()[1], layers.boundaries[1].line.points()[0]);
    assert!((q - p).norm() > 70.0);
    assert_eq!(boundary_kind(None), BoundaryKind::RoadEdge);
    assert_eq!(boundary_kind(Some(1)), BoundaryKind::RoadEdge);
}
