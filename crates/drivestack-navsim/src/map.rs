//! nuPlan GPKG maps → the scene crate's [`MapLayers`] (PDMS.md §8.3): every vector layer is read, re-projected
//! from WGS84 lon / lat to the UTM zone of `meta.projectedCoordSystem` ([`crate::tmerc`]), and the semantic
//! layers are assembled with nuplan-devkit's conventions: lane id = `lane_fid`, predecessor = `exit_lane_fid`,
//! successor = `entry_lane_fid`, lane_index 0 = leftmost, connector polygons from
//! `gen_lane_connectors_scaled_width_polygons`, baselines from `baseline_paths`, stop lines from the comma list.
//!
//! Partial: a MultiPolygon feature keeps its largest part (nuPlan's semantic layers hold single polygons);
//! boundary kinds are a best-effort mapping of `boundary_type_fid`.

use crate::error::{NavsimError, Result};
use crate::gpkg::{Feature, GeoPackage, Geometry, Prop};
use crate::tmerc::TransverseMercator;
use drivestack_scene::geom::{Point2, Polygon, Polyline};
use drivestack_scene::map::{
    Area, Boundary, BoundaryKind, Intersection, Lane, LaneConnector, MapId, Roadblock, RoadblockConnector, StopLine,
    StopLineKind, TurnType,
};
use drivestack_scene::MapLayers;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Name of nuPlan's map index file (navsim hard-codes `nuplan-maps-v1.0`).
pub const MAP_INDEX: &str = "nuplan-maps-v1.0.json";

/// The GPKG file of a location under a nuPlan maps root (`<root>/<location>/<version>/map.gpkg`, the version
/// from `nuplan-maps-v1.0.json`).
pub fn gpkg_path(maps_root: &Path, location: &str) -> Result<PathBuf> {
    let index = maps_root.join(MAP_INDEX);
    let text = std::fs::read_to_string(&index).map_err(|e| NavsimError::io(&index, e))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| NavsimError::Map { path: index.clone(), message: e.to_string() })?;
    let version = v.get(location).and_then(|l| l.get("version")).and_then(|s| s.as_str()).ok_or_else(|| {
        NavsimError::Map { path: index.clone(), message: format!("no version for location {location:?}") }
    })?;
    Ok(maps_root.join(location).join(version).join("map.gpkg"))
}

/// All vector layers of one GPKG after projection to UTM.
#[derive(Debug, Clone)]
pub struct ProjectedMap {
    pub path: PathBuf,
    /// e.g. `epsg:32619`.
    pub projected_crs: String,
    pub layers: BTreeMap<String, Vec<Feature>>,
}

impl ProjectedMap {
    /// Reads and projects every layer of a GPKG (the `meta` table is kept as read).
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let g = GeoPackage::open(&path)?;
        let meta = g.meta()?;
        let crs = meta.get("projectedCoordSystem").cloned().ok_or_else(|| NavsimError::Map {
            path: path.clone(),
            message: "meta has no projectedCoordSystem".into(),
        })?;
        let tm = TransverseMercator::from_crs_name(&crs).ok_or_else(|| NavsimError::Map {
            path: path.clone(),
            message: format!("unsupported projectedCoordSystem {crs:?} (UTM EPSG:326zz / 327zz only)"),
        })?;
        let project = |p: [f64; 2]| {
            let (e, n) = tm.forward(p[0], p[1]);
            [e, n]
        };
        let mut layers = BTreeMap::new();
        for name in g.layers()? {
            let mut feats = g.read_layer(&name)?;
            for f in feats.iter_mut() {
                f.geometry = f.geometry.as_ref().map(|geo| geo.map_coords(&project));
            }
            layers.insert(name, feats);
        }
        Ok(ProjectedMap { path, projected_crs: crs, layers })
    }

    fn layer(&self, name: &str) -> &[Feature] {
        self.layers.get(name).map(|v| v.as_slice()).unwrap_or(&[])
    }

    fn err(&self, layer: &str, fid: i64, message: impl Into<String>) -> NavsimError {
        NavsimError::Geometry { path: self.path.clone(), layer: layer.into(), fid, message: message.into() }
    }

    fn polygon(&self, layer: &str, f: &Feature) -> Result<Polygon> {
        let rings = match &f.geometry {
            Some(Geometry::Polygon(r)) => r.clone(),
            Some(Geometry::MultiPolygon(ps)) => ps
                .iter()
                .max_by(|a, b| ring_area(&a[0]).total_cmp(&ring_area(&b[0])))
                .cloned()
                .ok_or_else(|| self.err(layer, f.fid, "empty MultiPolygon"))?,
            Some(g) => return Err(self.err(layer, f.fid, format!("expected a Polygon, found {}", g.type_name()))),
            None => return Err(self.err(layer, f.fid, "no geometry")),
        };
        let to_ring = |r: &Vec<[f64; 2]>| r.iter().map(|p| Point2::new(p[0], p[1])).collect::<Vec<_>>();
        let mut it = rings.iter();
        let ext = it.next().ok_or_else(|| self.err(layer, f.fid, "polygon without rings"))?;
        Ok(Polygon::with_holes(to_ring(ext), it.map(to_ring).collect()))
    }

    fn line(&self, layer: &str, f: &Feature) -> Result<Polyline> {
        match &f.geometry {
            Some(Geometry::LineString(l)) => Ok(Polyline::new(l.iter().map(|p| Point2::new(p[0], p[1])).collect())),
            Some(Geometry::MultiLineString(ls)) => {
                Ok(Polyline::new(ls.iter().flatten().map(|p| Point2::new(p[0], p[1])).collect()))
            }
            Some(g) => Err(self.err(layer, f.fid, format!("expected a LineString, found {}", g.type_name()))),
            None => Err(self.err(layer, f.fid, "no geometry")),
        }
    }

    /// The semantic layers of the scene crate (ids are the GPKG fids).
    pub fn to_layers(&self, name: &str) -> Result<MapLayers> {
        let id = |f: &Feature, col: &str| f.properties.get(col).and_then(Prop::as_i64).map(|x| x as MapId);
        let fid = |f: &Feature| f.fid as MapId;
        let speed = |f: &Feature| f.properties.get("speed_limit_mps").and_then(Prop::as_f64);

        // Baselines by lane / lane connector id.
        let mut lane_baselines: BTreeMap<MapId, Polyline> = BTreeMap::new();
        let mut conn_baselines: BTreeMap<MapId, Polyline> = BTreeMap::new();
        for f in self.layer("baseline_paths") {
            let line = self.line("baseline_paths", f)?;
            if let Some(l) = id(f, "lane_fid") {
                lane_baselines.insert(l, line);
            } else if let Some(c) = id(f, "lane_connector_fid") {
                conn_baselines.insert(c, line);
            }
        }
        let conn_polys: BTreeMap<MapId, &Feature> = self
            .layer("gen_lane_connectors_scaled_width_polygons")
            .iter()
            .filter_map(|f| id(f, "lane_connector_fid").map(|c| (c, f)))
            .collect();

        let lane_feats = self.layer("lanes_polygons");
        let conn_feats = self.layer("lane_connectors");
        let rbc_feats = self.layer("lane_group_connectors");

        let mut lanes: Vec<Lane> = Vec::new();
        for f in lane_feats {
            let lane_id = id(f, "lane_fid").unwrap_or(fid(f));
            let baseline = lane_baselines
                .get(&lane_id)
                .cloned()
                .ok_or_else(|| self.err("lanes_polygons", f.fid, "no baseline path for the lane"))?;
            lanes.push(Lane {
                id: lane_id,
                roadblock_id: id(f, "lane_group_fid")
                    .ok_or_else(|| self.err("lanes_polygons", f.fid, "no lane_group_fid"))?,
                index: id(f, "lane_index").unwrap_or(0) as u32,
                polygon: self.polygon("lanes_polygons", f)?,
                baseline,
                speed_limit_mps: speed(f),
                left_boundary_id: id(f, "left_boundary_fid").unwrap_or(0),
                right_boundary_id: id(f, "right_boundary_fid").unwrap_or(0),
                left_neighbor: None,
                right_neighbor: None,
                outgoing_connectors: conn_feats
                    .iter()
                    .filter(|c| id(c, "exit_lane_fid") == Some(lane_id))
                    .map(fid)
                    .collect(),
                incoming_connectors: conn_feats
                    .iter()
                    .filter(|c| id(c, "entry_lane_fid") == Some(lane_id))
                    .map(fid)
                    .collect(),
            });
        }
        // Neighbours: adjacent lane_index in the same roadblock.
        let by_block: BTreeMap<(MapId, u32), MapId> = lanes.iter().map(|l| ((l.roadblock_id, l.index), l.id)).collect();
        for l in lanes.iter_mut() {
            l.left_neighbor = l.index.checked_sub(1).and_then(|i| by_block.get(&(l.roadblock_id, i)).copied());
            l.right_neighbor = by_block.get(&(l.roadblock_id, l.index + 1)).copied();
        }

        let mut lane_connectors = Vec::new();
        for f in conn_feats {
            let cid = fid(f);
            let polygon = match conn_polys.get(&cid) {
                Some(p) => self.polygon("gen_lane_connectors_scaled_width_polygons", p)?,
                None => {
                    return Err(self.err(
                        "lane_connectors",
                        f.fid,
                        "no polygon in gen_lane_connectors_scaled_width_polygons",
                    ))
                }
            };
            let baseline = match conn_baselines.get(&cid) {
                Some(b) => b.clone(),
                None => self.line("lane_connectors", f)?,
            };
            let stop_line_ids = f
                .properties
                .get("traffic_light_stop_line_fids")
                .map(|p| match p {
                    Prop::Text(s) => s.split(',').filter_map(|x| x.trim().parse().ok()).collect(),
                    p => p.as_i64().map(|x| vec![x as MapId]).unwrap_or_default(),
                })
                .unwrap_or_default();
            lane_connectors.push(LaneConnector {
                id: cid,
                roadblock_connector_id: id(f, "lane_group_connector_fid").unwrap_or(0),
                from_lane: id(f, "exit_lane_fid")
                    .ok_or_else(|| self.err("lane_connectors", f.fid, "no exit_lane_fid"))?,
                to_lane: id(f, "entry_lane_fid")
                    .ok_or_else(|| self.err("lane_connectors", f.fid, "no entry_lane_fid"))?,
                turn: match id(f, "turn_type_fid") {
                    Some(1) => TurnType::Left,
                    Some(2) => TurnType::Right,
                    _ => TurnType::Straight,
                },
                polygon,
                baseline,
                speed_limit_mps: speed(f),
                intersection_id: id(f, "intersection_fid"),
                stop_line_ids,
            });
        }

        let mut roadblock_connectors = Vec::new();
        for f in rbc_feats {
            let rid = fid(f);
            roadblock_connectors.push(RoadblockConnector {
                id: rid,
                polygon: self.polygon("lane_group_connectors", f)?,
                from_roadblock: id(f, "from_lane_group_fid").unwrap_or(0),
                to_roadblock: id(f, "to_lane_group_fid").unwrap_or(0),
                intersection_id: id(f, "intersection_fid"),
                lane_connector_ids: lane_connectors
                    .iter()
                    .filter(|c| c.roadblock_connector_id == rid)
                    .map(|c| c.id)
                    .collect(),
            });
        }

        let mut roadblocks = Vec::new();
        for f in self.layer("lane_groups_polygons") {
            let rid = fid(f);
            let mut members: Vec<&Lane> = lanes.iter().filter(|l| l.roadblock_id == rid).collect();
            members.sort_by_key(|l| (l.index, l.id));
            roadblocks.push(Roadblock {
                id: rid,
                polygon: self.polygon("lane_groups_polygons", f)?,
                lane_ids: members.iter().map(|l| l.id).collect(),
                incoming: roadblock_connectors.iter().filter(|c| c.to_roadblock == rid).map(|c| c.id).collect(),
                outgoing: roadblock_connectors.iter().filter(|c| c.from_roadblock == rid).map(|c| c.id).collect(),
            });
        }

        let intersections = self
            .layer("intersections")
            .iter()
            .map(|f| {
                Ok(Intersection {
                    id: fid(f),
                    polygon: self.polygon("intersections", f)?,
                    signalized: id(f, "intersection_type_fid") == Some(1),
                })
            })
            .collect::<Result<Vec<_>>>()?;

        let stop_lines = self
            .layer("stop_polygons")
            .iter()
            .map(|f| {
                let sid = fid(f);
                Ok(StopLine {
                    id: sid,
                    polygon: self.polygon("stop_polygons", f)?,
                    kind: match id(f, "stop_polygon_type_fid") {
                        Some(0) => StopLineKind::PedCrossing,
                        Some(1) => StopLineKind::StopSign,
                        Some(3) => StopLineKind::TurnStop,
                        Some(4) => StopLineKind::Yield,
                        _ => StopLineKind::TrafficLight,
                    },
                    lane_connector_ids: lane_connectors
                        .iter()
                        .filter(|c| c.stop_line_ids.contains(&sid))
                        .map(|c| c.id)
                        .collect(),
                })
            })
            .collect::<Result<Vec<_>>>()?;

        let areas = |layer: &str| -> Result<Vec<Area>> {
            self.layer(layer).iter().map(|f| Ok(Area { id: fid(f), polygon: self.polygon(layer, f)? })).collect()
        };
        let boundaries = self
            .layer("boundaries")
            .iter()
            .map(|f| {
                Ok(Boundary {
                    id: fid(f),
                    kind: match id(f, "boundary_type_fid") {
                        Some(0) => BoundaryKind::LaneDivider,
                        Some(1) => BoundaryKind::Median,
                        _ => BoundaryKind::RoadEdge,
                    },
                    line: self.line("boundaries", f)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;

        Ok(MapLayers {
            name: name.to_string(),
            roadblocks,
            roadblock_connectors,
            lanes,
            lane_connectors,
            intersections,
            stop_lines,
            crosswalks: areas("crosswalks")?,
            walkways: areas("walkways")?,
            carpark_areas: areas("carpark_areas")?,
            generic_drivable_areas: areas("generic_drivable_areas")?,
            road_segments: areas("road_segments")?,
            boundaries,
        })
    }
}

fn ring_area(r: &[[f64; 2]]) -> f64 {
    let n = r.len();
    (0..n).map(|i| r[i][0] * r[(i + 1) % n][1] - r[(i + 1) % n][0] * r[i][1]).sum::<f64>().abs() / 2.0
}

/// Reads the map of a location under a nuPlan maps root and returns its semantic layers, named `location`.
pub fn load_map(maps_root: &Path, location: &str) -> Result<MapLayers> {
    let path = gpkg_path(maps_root, location)?;
    ProjectedMap::read(path)?.to_layers(location)
}
