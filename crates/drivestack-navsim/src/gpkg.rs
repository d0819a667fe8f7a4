//! GeoPackage reading (SQLite): feature layers with GeoPackage-binary geometries (ISO / extended WKB: Point,
//! LineString, Polygon with holes and their Multi* forms, 2-D or with Z / M dropped) and attribute tables, as
//! nuPlan's maps store them. Coordinates stay as stored (WGS84 lon / lat); [`crate::map`] projects them.

use crate::error::{BlobError, NavsimError, Result};
use rusqlite::types::ValueRef;
use rusqlite::{Connection, OpenFlags};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A decoded geometry: points are `[x, y]` (lon, lat in nuPlan's files).
#[derive(Debug, Clone, PartialEq)]
pub enum Geometry {
    Point([f64; 2]),
    LineString(Vec<[f64; 2]>),
    /// Exterior ring, then holes; rings closed as stored.
    Polygon(Vec<Vec<[f64; 2]>>),
    MultiPoint(Vec<[f64; 2]>),
    MultiLineString(Vec<Vec<[f64; 2]>>),
    MultiPolygon(Vec<Vec<Vec<[f64; 2]>>>),
}

impl Geometry {
    /// Applies `f` to every coordinate.
    pub fn map_coords(&self, f: &impl Fn([f64; 2]) -> [f64; 2]) -> Geometry {
        let line = |l: &Vec<[f64; 2]>| l.iter().map(|&p| f(p)).collect::<Vec<_>>();
        let poly = |p: &Vec<Vec<[f64; 2]>>| p.iter().map(line).collect::<Vec<_>>();
        match self {
            Geometry::Point(p) => Geometry::Point(f(*p)),
            Geometry::LineString(l) => Geometry::LineString(line(l)),
            Geometry::Polygon(p) => Geometry::Polygon(poly(p)),
            Geometry::MultiPoint(l) => Geometry::MultiPoint(line(l)),
            Geometry::MultiLineString(ls) => Geometry::MultiLineString(ls.iter().map(line).collect()),
            Geometry::MultiPolygon(ps) => Geometry::MultiPolygon(ps.iter().map(poly).collect()),
        }
    }
    /// The OGC type name.
    pub fn type_name(&self) -> &'static str {
        match self {
            Geometry::Point(_) => "Point",
            Geometry::LineString(_) => "LineString",
            Geometry::Polygon(_) => "Polygon",
            Geometry::MultiPoint(_) => "MultiPoint",
            Geometry::MultiLineString(_) => "MultiLineString",
            Geometry::MultiPolygon(_) => "MultiPolygon",
        }
    }
}

/// A column value of a feature.
#[derive(Debug, Clone, PartialEq)]
pub enum Prop {
    Null,
    Int(i64),
    Real(f64),
    Text(String),
}

impl Prop {
    /// The value as an integer id (ints, integral reals and numeric text; NULL / NaN → `None`).
    pub fn as_i64(&self) -> Option<i64> {
        match self {
            Prop::Int(i) => Some(*i),
            Prop::Real(r) if r.is_finite() && r.fract() == 0.0 => Some(*r as i64),
            Prop::Text(s) => s.trim().parse().ok(),
            _ => None,
        }
    }
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Prop::Int(i) => Some(*i as f64),
            Prop::Real(r) if !r.is_nan() => Some(*r),
            Prop::Text(s) => s.trim().parse().ok(),
            _ => None,
        }
    }
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Prop::Text(s) => Some(s),
            _ => None,
        }
    }
}

/// One feature (row) of a layer.
#[derive(Debug, Clone, PartialEq)]
pub struct Feature {
    pub fid: i64,
    pub geometry: Option<Geometry>,
    pub properties: BTreeMap<String, Prop>,
}

/// An open GeoPackage.
pub struct GeoPackage {
    path: PathBuf,
    conn: Connection,
}

impl GeoPackage {
    /// Opens a GeoPackage read-only.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        if !path.is_file() {
            return Err(NavsimError::Map { path, message: "no such GeoPackage file".into() });
        }
        let conn =
            Connection::open_with_flags(&path, OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX)
                .map_err(|source| NavsimError::Sqlite { path: path.clone(), source })?;
        Ok(GeoPackage { path, conn })
    }

    fn sql(&self, e: rusqlite::Error) -> NavsimError {
        NavsimError::Sqlite { path: self.path.clone(), source: e }
    }

    /// Layer names of `gpkg_contents` (features and attributes), sorted.
    pub fn layers(&self) -> Result<Vec<String>> {
        let mut st =
            self.conn.prepare("SELECT table_name FROM gpkg_contents ORDER BY table_name").map_err(|e| self.sql(e))?;
        let names = st.query_map([], |r| r.get::<_, String>(0)).map_err(|e| self.sql(e))?;
        names.collect::<std::result::Result<Vec<_>, _>>().map_err(|e| self.sql(e))
    }

    /// The geometry column of a feature layer (`None` for attribute tables).
    fn geometry_column(&self, layer: &str) -> Result<Option<String>> {
        let mut st = self
            .conn
            .prepare("SELECT column_name FROM gpkg_geometry_columns WHERE table_name = ?1")
            .map_err(|e| self.sql(e))?;
        let mut rows = st.query([layer]).map_err(|e| self.sql(e))?;
        match rows.next().map_err(|e| self.sql(e))? {
            Some(r) => Ok(Some(r.get(0).map_err(|e| self.sql(e))?)),
            None => Ok(None),
        }
    }

    /// Reads every feature of a layer, ordered by fid. Geometry blobs that cannot be decoded are errors naming
    /// the layer and the feature.
    pub fn read_layer(&self, layer: &str) -> Result<Vec<Feature>> {
        if !layer.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(NavsimError::Map { path: self.path.clone(), message: format!("unsafe layer name {layer:?}") });
        }
        let geom_col = self.geometry_column(layer)?;
        let mut st = self.conn.prepare(&format!("SELECT * FROM \"{layer}\" ORDER BY fid")).map_err(|e| self.sql(e))?;
        let cols: Vec<String> = st.column_names().iter().map(|s| s.to_string()).collect();
        let mut rows = st.query([]).map_err(|e| self.sql(e))?;
        let mut out = Vec::new();
        while let Some(row) = rows.next().map_err(|e| self.sql(e))? {
            let mut fid = None;
            let mut geometry = None;
            let mut properties = BTreeMap::new();
            for (i, c) in cols.iter().enumerate() {
                let v = row.get_ref(i).map_err(|e| self.sql(e))?;
                if c == "fid" {
                    fid = match v {
                        ValueRef::Integer(x) => Some(x),
                        _ => None,
                    };
                    continue;
                }
                if Some(c) == geom_col.as_ref() {
                    if let ValueRef::Blob(b) = v {
                        let f = fid.unwrap_or(-1);
                        geometry = Some(decode_gpkg_blob(b).map_err(|error| NavsimError::GeometryBlob {
                            path: self.path.clone(),
                            layer: layer.to_string(),
                            fid: f,
                            error,
                        })?);
                    }
                    continue;
                }
                let p = match v {
                    ValueRef::Null => Prop::Null,
                    ValueRef::Integer(x) => Prop::Int(x),
                    ValueRef::Real(x) => Prop::Real(x),
                    ValueRef::Text(t) => Prop::Text(String::from_utf8_lossy(t).into_owned()),
                    ValueRef::Blob(_) => Prop::Null,
                };
                properties.insert(c.clone(), p);
            }
            let fid = fid.ok_or_else(|| NavsimError::Map {
                path: self.path.clone(),
                message: format!("layer `{layer}` has a row without an integer fid"),
            })?;
            out.push(Feature { fid, geometry, properties });
        }
        Ok(out)
    }

    /// `key → value` of the `meta` attribute table.
    pub fn meta(&self) -> Result<BTreeMap<String, String>> {
        Ok(self
            .read_layer("meta")?
            .into_iter()
            .filter_map(|f| {
                let k = f.properties.get("key")?.as_str()?.to_string();
                let v = f.properties.get("value")?.as_str()?.to_string();
                Some((k, v))
            })
            .collect())
    }
}

/// Decodes a GeoPackage binary geometry (header + WKB).
pub fn decode_gpkg_blob(b: &[u8]) -> std::result::Result<Geometry, BlobError> {
    if b.len() < 8 || &b[0..2] != b"GP" {
        return Err(BlobError::NotGeoPackage);
    }
    let flags = b[3];
    let envelope = match (flags >> 1) & 0x07 {
        0 => 0,
        1 => 32,
        2 | 3 => 48,
        4 => 64,
        indicator => return Err(BlobError::Envelope { indicator }),
    };
    let start = 8 + envelope;
    if b.len() < start {
        return Err(BlobError::TruncatedHeader);
    }
    let mut r = Wkb { b: &b[start..], pos: 0 };
    let g = r.geometry()?;
    Ok(g)
}

struct Wkb<'a> {
    b: &'a [u8],
    pos: usize,
}

impl Wkb<'_> {
    fn take(&mut self, n: usize) -> std::result::Result<&[u8], BlobError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or(BlobError::Truncated { at: self.pos, wanted: n })?;
        let s = &self.b[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u32(&mut self, le: bool) -> std::result::Result<u32, BlobError> {
        let a: [u8; 4] = self.take(4)?.try_into().expect("4 bytes");
        Ok(if le { u32::from_le_bytes(a) } else { u32::from_be_bytes(a) })
    }
    fn f64(&mut self, le: bool) -> std::result::Result<f64, BlobError> {
        let a: [u8; 8] = self.take(8)?.try_into().expect("8 bytes");
        Ok(if le { f64::from_le_bytes(a) } else { f64::from_be_bytes(a) })
    }
    fn count(&mut self, le: bool, item_bytes: usize) -> std::result::Result<usize, BlobError> {
        let n = self.u32(le)? as usize;
        if n.saturating_mul(item_bytes) > self.b.len() - self.pos {
            return Err(BlobError::Count { count: n });
        }
        Ok(n)
    }
    fn points(&mut self, le: bool, dims: usize) -> std::result::Result<Vec<[f64; 2]>, BlobError> {
        let n = self.count(le, 8 * dims)?;
        (0..n).map(|_| self.point(le, dims)).collect()
    }
    fn point(&mut self, le: bool, dims: usize) -> std::result::Result<[f64; 2], BlobError> {
        let x = self.f64(le)?;
        let y = self.f64(le)?;
        for _ in 2..dims {
            self.f64(le)?;
        }
        Ok([x, y])
    }
    fn rings(&mut self, le: bool, dims: usize) -> std::result::Result<Vec<Vec<[f64; 2]>>, BlobError> {
        let n = self.count(le, 4)?;
        (0..n).map(|_| self.points(le, dims)).collect()
    }
    /// Byte order and (base type 1–7, coordinate dimensions) of the next geometry.
    fn header(&mut self) -> std::result::Result<(bool, u32, usize), BlobError> {
        let le = match self.take(1)?[0] {
            0 => false,
            1 => true,
            byte => return Err(BlobError::ByteOrder { byte }),
        };
        let t = self.u32(le)?;
        // EWKB flags (PostGIS) or ISO thousands.
        let (ewkb_z, ewkb_m) = (t & 0x8000_0000 != 0, t & 0x4000_0000 != 0);
        let t = t & 0x0fff_ffff;
        let (base, iso_dims) = (t % 1000, t / 1000);
        let dims = match iso_dims {
            0 => 2 + ewkb_z as usize + ewkb_m as usize,
            1 | 2 => 3,
            3 => 4,
            _ => return Err(BlobError::UnknownType { code: t }),
        };
        Ok((le, base, dims))
    }
    fn geometry(&mut self) -> std::result::Result<Geometry, BlobError> {
        let (le, base, dims) = self.header()?;
        Ok(match base {
            1 => Geometry::Point(self.point(le, dims)?),
            2 => Geometry::LineString(self.points(le, dims)?),
            3 => Geometry::Polygon(self.rings(le, dims)?),
            4..=6 => {
                let n = self.count(le, 5)?;
                let parts: Vec<Geometry> = (0..n).map(|_| self.geometry()).collect::<std::result::Result<_, _>>()?;
                let want = base - 3;
                let mismatch = || BlobError::MixedMulti { multi: base };
                match want {
                    1 => Geometry::MultiPoint(
                        parts
                            .into_iter()
                            .map(|g| if let Geometry::Point(p) = g { Ok(p) } else { Err(mismatch()) })
                            .collect::<std::result::Result<_, _>>()?,
                    ),
                    2 => Geometry::MultiLineString(
                        parts
                            .into_iter()
                            .map(|g| if let Geometry::LineString(p) = g { Ok(p) } else { Err(mismatch()) })
                            .collect::<std::result::Result<_, _>>()?,
                    ),
                    _ => Geometry::MultiPolygon(
                        parts
                            .into_iter()
                            .map(|g| if let Geometry::Polygon(p) = g { Ok(p) } else { Err(mismatch()) })
                            .collect::<std::result::Result<_, _>>()?,
                    ),
                }
            }
            7 => return Err(BlobError::GeometryCollection),
            code => return Err(BlobError::UnknownType { code }),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blob(wkb: &[u8]) -> Vec<u8> {
        let mut b = vec![b'G', b'P', 0, 0x01];
        b.extend(4326i32.to_le_bytes());
        b.extend(wkb);
        b
    }

    #[test]
    fn decodes_polygon_with_hole_and_multipolygon() {
        let ring = |pts: &[[f64; 2]]| {
            let mut v = (pts.len() as u32).to_le_bytes().to_vec();
            for p in pts {
                v.extend(p[0].to_le_bytes());
                v.extend(p[1].to_le_bytes());
            }
            v
        };
        let outer = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0], [0.0, 0.0]];
        let hole = [[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 1.0]];
        let mut poly = vec![1u8];
        poly.extend(3u32.to_le_bytes());
        poly.extend(2u32.to_le_bytes());
        poly.extend(ring(&outer));
        poly.extend(ring(&hole));
        let g = decode_gpkg_blob(&blob(&poly)).unwrap();
        assert_eq!(g, Geometry::Polygon(vec![outer.to_vec(), hole.to_vec()]));
        let mut multi = vec![1u8];
        multi.extend(6u32.to_le_bytes());
        multi.extend(2u32.to_le_bytes());
        multi.extend(&poly);
        multi.extend(&poly);
        match decode_gpkg_blob(&blob(&multi)).unwrap() {
            Geometry::MultiPolygon(ps) => assert_eq!(ps.len(), 2),
            g => panic!("{g:?}"),
        }
    }

    #[test]
    fn rejects_unknown_types_and_truncation() {
        let mut wkb = vec![1u8];
        wkb.extend(17u32.to_le_bytes());
        let e = decode_gpkg_blob(&blob(&wkb)).unwrap_err();
        assert!(e.to_string().contains("unknown WKB geometry type 17"), "{e}");
        let mut gc = vec![1u8];
        gc.extend(7u32.to_le_bytes());
        gc.extend(0u32.to_le_bytes());
        let e = decode_gpkg_blob(&blob(&gc)).unwrap_err();
        assert_eq!(e, BlobError::GeometryCollection);
        assert!(e.to_string().contains("GeometryCollection"), "{e}");
        let mut ls = vec![1u8];
        ls.extend(2u32.to_le_bytes());
        ls.extend(1000u32.to_le_bytes());
        assert_eq!(decode_gpkg_blob(&blob(&ls)), Err(BlobError::Count { count: 1000 }));
        assert_eq!(decode_gpkg_blob(b"XX"), Err(BlobError::NotGeoPackage));
        assert_eq!(decode_gpkg_blob(&blob(&[1u8, 2, 0])), Err(BlobError::Truncated { at: 1, wanted: 4 }));
    }
}
