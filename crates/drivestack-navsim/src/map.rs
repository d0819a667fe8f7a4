//! nuPlan GPKG maps → the scene crate's [`MapLayers`] (PDMS.md §8.3): every vector layer is read, re-projected
//! from WGS84 lon / lat to the UTM zone of `meta.projectedCoordSystem` ([`crate::tmerc`]), and the semantic
//! layers are assembled with nuplan-devkit's conventions: lane id = `lane_fid`, predecessor = `exit_lane_fid`,
//! successor = `entry_lane_fid`, lane_index 0 = leftmost, connector polygons from
//! `gen_lane_connectors_scaled_width_polygons`, baselines from `baseline_paths`, stop lines from the comma list.
//!
//! Multi-part geometries follow nuplan-devkit, which keeps each feature's geometry whole: a MultiPolygon of a
//! polygon-only layer (intersections, stop polygons, crosswalks, walkways, carpark areas, generic drivable
//! areas, road segments) becomes one record per part sharing the feature id, so containment / intersection
//! by id is the whole geometry's; boundaries split a MultiLineString the same way. A MultiLineString baseline
//! path is an error, as in navsim (shapely has no `.coords` for it). Partial: a MultiPolygon of several parts
//! in a lane-graph layer (lanes, lane connector polygons, roadblocks, roadblock connectors) is an error naming
//! the feature, because those scene-crate types hold one polygon. Boundary kinds: see [`boundary_kind`].

use crate::error::{NavsimError, Result};
use crate::gpkg::{Feature, GeoPackage, Geometry, Prop};
use crate::tmerc::TransverseMercator;
use drivestack_scene::geom::{Point2, Polygon, Polyline};
use drivestack_scene::map::{
    Area, Boundary, BoundaryKind, Intersection, Lane, LaneConnector, MapId, Roadblock, RoadblockConnector, StopLine,
    StopLineKind, TurnType,
};
use drivestack_scene::MapLayers;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// An id -> ids index of the lane graph, each list in the order its source layer (or list) is read.
type Multimap = BTreeMap<MapId, Vec<MapId>>;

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

    /// Every polygon of a polygon feature: its one Polygon, or each part of a MultiPolygon in file order.
    /// nuplan-devkit keeps a feature's geometry whole (`map_object.polygon` is the GeoDataFrame row's geometry)
    /// and only asks it `contains` / `intersects`, which for a MultiPolygon means "any part".
    fn polygon_parts(&self, layer: &str, f: &Feature) -> Result<Vec<Polygon>> {
        let parts: Vec<&Vec<Vec<[f64; 2]>>> = match &f.geometry {
            Some(Geometry::Polygon(r)) => vec![r],
            Some(Geometry::MultiPolygon(ps)) if !ps.is_empty() => ps.iter().collect(),
            Some(Geometry::MultiPolygon(_)) => return Err(self.err(layer, f.fid, "empty MultiPolygon")),
            Some(g) => return Err(self.err(layer, f.fid, format!("expected a Polygon, found {}", g.type_name()))),
            None => return Err(self.err(layer, f.fid, "no geometry")),
        };
        let to_ring = |r: &Vec<[f64; 2]>| r.iter().map(|p| Point2::new(p[0], p[1])).collect::<Vec<_>>();
        parts
            .into_iter()
            .map(|rings| {
                let mut it = rings.iter();
                let ext = it.next().ok_or_else(|| self.err(layer, f.fid, "polygon without rings"))?;
                Ok(Polygon::with_holes(to_ring(ext), it.map(to_ring).collect()))
            })
            .collect()
    }

    /// The one polygon of a lane-graph feature (lane, lane connector, roadblock, roadblock connector), whose
    /// scene-crate type holds a single polygon. A one-part MultiPolygon is that part; a MultiPolygon of several
    /// parts is an error naming the feature: navsim would use the whole geometry, and keeping any one part
    /// (or duplicating the graph node) would be silently wrong.
    fn single_polygon(&self, layer: &str, f: &Feature, what: &str) -> Result<Polygon> {
        let mut parts = self.polygon_parts(layer, f)?;
        match parts.len() {
            1 => Ok(parts.remove(0)),
            n => Err(self.err(
                layer,
                f.fid,
                format!(
                    "a MultiPolygon of {n} parts: navsim uses the whole geometry, but a {what} holds one polygon \
                     (unsupported, rather than keeping one part)"
                ),
            )),
        }
    }

    /// A baseline path. nuplan-devkit reads its vertices with `linestring.coords`
    /// (`extract_discrete_polyline`), which shapely refuses for multi-part geometries, so a MultiLineString
    /// baseline fails in navsim too: it is an error here, naming the feature.
    fn baseline(&self, layer: &str, f: &Feature) -> Result<Polyline> {
        match &f.geometry {
            Some(Geometry::LineString(l)) => Ok(to_polyline(l)),
            Some(Geometry::MultiLineString(ls)) => Err(self.err(
                layer,
                f.fid,
                format!(
                    "a MultiLineString baseline of {} parts: nuplan-devkit reads baseline vertices with `.coords`, \
                     which multi-part geometries do not have (navsim fails on it too)",
                    ls.len()
                ),
            )),
            Some(g) => Err(self.err(layer, f.fid, format!("expected a LineString, found {}", g.type_name()))),
            None => Err(self.err(layer, f.fid, "no geometry")),
        }
    }

    /// Every line of a line feature that navsim never reads (`boundaries`): its LineString, or each part of a
    /// MultiLineString in file order.
    fn line_parts(&self, layer: &str, f: &Feature) -> Result<Vec<Polyline>> {
        match &f.geometry {
            Some(Geometry::LineString(l)) => Ok(vec![to_polyline(l)]),
            Some(Geometry::MultiLineString(ls)) if !ls.is_empty() => Ok(ls.iter().map(|l| to_polyline(l)).collect()),
            Some(Geometry::MultiLineString(_)) => Err(self.err(layer, f.fid, "empty MultiLineString")),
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
            let line = self.baseline("baseline_paths", f)?;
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
        // Lane id -> connectors leaving / entering it, in layer order (built once: a city map has tens of
        // thousands of lanes and connectors).
        let (mut conns_from_lane, mut conns_to_lane) = (Multimap::new(), Multimap::new());
        for c in conn_feats {
            if let Some(l) = id(c, "exit_lane_fid") {
                conns_from_lane.entry(l).or_default().push(fid(c));
            }
            if let Some(l) = id(c, "entry_lane_fid") {
                conns_to_lane.entry(l).or_default().push(fid(c));
            }
        }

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
                polygon: self.single_polygon("lanes_polygons", f, "lane")?,
                baseline,
                speed_limit_mps: speed(f),
                left_boundary_id: id(f, "left_boundary_fid").unwrap_or(0),
                right_boundary_id: id(f, "right_boundary_fid").unwrap_or(0),
                left_neighbor: None,
                right_neighbor: None,
                outgoing_connectors: conns_from_lane.get(&lane_id).cloned().unwrap_or_default(),
                incoming_connectors: conns_to_lane.get(&lane_id).cloned().unwrap_or_default(),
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
                Some(p) => self.single_polygon("gen_lane_connectors_scaled_width_polygons", p, "lane connector")?,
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
                None => self.baseline("lane_connectors", f)?,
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

        let mut conns_of_rbc = Multimap::new();
        for c in &lane_connectors {
            conns_of_rbc.entry(c.roadblock_connector_id).or_default().push(c.id);
        }
        let mut roadblock_connectors = Vec::new();
        for f in rbc_feats {
            let rid = fid(f);
            roadblock_connectors.push(RoadblockConnector {
                id: rid,
                polygon: self.single_polygon("lane_group_connectors", f, "roadblock connector")?,
                from_roadblock: id(f, "from_lane_group_fid").unwrap_or(0),
                to_roadblock: id(f, "to_lane_group_fid").unwrap_or(0),
                intersection_id: id(f, "intersection_fid"),
                lane_connector_ids: conns_of_rbc.get(&rid).cloned().unwrap_or_default(),
            });
        }

        let mut lanes_of_block: BTreeMap<MapId, Vec<&Lane>> = BTreeMap::new();
        for l in &lanes {
            lanes_of_block.entry(l.roadblock_id).or_default().push(l);
        }
        let (mut rbcs_into, mut rbcs_from) = (Multimap::new(), Multimap::new());
        for c in &roadblock_connectors {
            rbcs_into.entry(c.to_roadblock).or_default().push(c.id);
            rbcs_from.entry(c.from_roadblock).or_default().push(c.id);
        }
        let mut roadblocks = Vec::new();
        for f in self.layer("lane_groups_polygons") {
            let rid = fid(f);
            let mut members: Vec<&Lane> = lanes_of_block.get(&rid).cloned().unwrap_or_default();
            members.sort_by_key(|l| (l.index, l.id));
            roadblocks.push(Roadblock {
                id: rid,
                polygon: self.single_polygon("lane_groups_polygons", f, "roadblock")?,
                lane_ids: members.iter().map(|l| l.id).collect(),
                incoming: rbcs_into.get(&rid).cloned().unwrap_or_default(),
                outgoing: rbcs_from.get(&rid).cloned().unwrap_or_default(),
            });
        }

        // Polygon-only layers: a MultiPolygon feature becomes one record per part, all with the feature's id, so
        // that "some record of this id contains / intersects" is shapely's answer for the whole geometry.
        let mut intersections = Vec::new();
        for f in self.layer("intersections") {
            for polygon in self.polygon_parts("intersections", f)? {
                intersections.push(Intersection {
                    id: fid(f),
                    polygon,
                    signalized: id(f, "intersection_type_fid") == Some(1),
                });
            }
        }

        // Stop polygon id -> the connectors naming it (each connector once), in connector order.
        let mut conns_of_stop = Multimap::new();
        for c in &lane_connectors {
            let named: BTreeSet<MapId> = c.stop_line_ids.iter().copied().collect();
            for sid in named {
                conns_of_stop.entry(sid).or_default().push(c.id);
            }
        }
        let mut stop_lines = Vec::new();
        for f in self.layer("stop_polygons") {
            let sid = fid(f);
            let kind = match id(f, "stop_polygon_type_fid") {
                Some(0) => StopLineKind::PedCrossing,
                Some(1) => StopLineKind::StopSign,
                Some(3) => StopLineKind::TurnStop,
                Some(4) => StopLineKind::Yield,
                _ => StopLineKind::TrafficLight,
            };
            let lane_connector_ids: Vec<MapId> = conns_of_stop.get(&sid).cloned().unwrap_or_default();
            for polygon in self.polygon_parts("stop_polygons", f)? {
                stop_lines.push(StopLine { id: sid, polygon, kind, lane_connector_ids: lane_connector_ids.clone() });
            }
        }

        let areas = |layer: &str| -> Result<Vec<Area>> {
            let mut out = Vec::new();
            for f in self.layer(layer) {
                out.extend(self.polygon_parts(layer, f)?.into_iter().map(|polygon| Area { id: fid(f), polygon }));
            }
            Ok(out)
        };
        let mut boundaries = Vec::new();
        for f in self.layer("boundaries") {
            let kind = boundary_kind(id(f, "boundary_type_fid"));
            boundaries.extend(self.line_parts("boundaries", f)?.into_iter().map(|line| Boundary {
                id: fid(f),
                kind,
                line,
            }));
        }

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

/// The kind of a `boundaries` feature from its `boundary_type_fid`.
///
/// nuplan-devkit defines no enum for this column and navsim never reads the layer. What is known comes from
/// public converters of the real nuPlan maps (ScenarioNet / MetaDrive, py123d, tactics2d), which agree on
/// 0 = dashed white line, 2 = solid white line, 3 = unknown (no painted line); ScenarioNet's converter raises
/// on any other code for the lane boundaries it converts, which suggests the real maps use only these three.
/// nuPlan has no yellow (direction-separating) code, so no boundary is a [`BoundaryKind::Median`]. Mapping:
/// 0 → lane divider (dashed), 2 → road edge (the solid edge line), 3 and any other code → road edge (an
/// unpainted lane-group edge, usually a curb). Partial: the scene crate has no "unpainted" kind.
pub fn boundary_kind(boundary_type_fid: Option<MapId>) -> BoundaryKind {
    match boundary_type_fid {
        Some(0) => BoundaryKind::LaneDivider,
        _ => BoundaryKind::RoadEdge,
    }
}

fn to_polyline(l: &[[f64; 2]]) -> Polyline {
    Polyline::new(l.iter().map(|p| Point2::new(p[0], p[1])).collect())
}

/// Reads the map of a location under a nuPlan maps root and returns its semantic layers, named `location`.
pub fn load_map(maps_root: &Path, location: &str) -> Result<MapLayers> {
    let path = gpkg_path(maps_root, location)?;
    ProjectedMap::read(path)?.to_layers(location)
}
