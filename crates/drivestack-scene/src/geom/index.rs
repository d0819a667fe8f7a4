//! An R-tree over map polygons for point and polygon queries.

use super::point::Point2;
use super::polygon::Polygon;
use rstar::{RTree, RTreeObject, AABB};

/// One polygon in the index, with a caller-chosen key (a map id, an index into a layer…).
#[derive(Debug, Clone)]
pub struct IndexedPolygon<K> {
    pub key: K,
    pub polygon: Polygon,
    envelope: AABB<[f64; 2]>,
}

impl<K> RTreeObject for IndexedPolygon<K> {
    type Envelope = AABB<[f64; 2]>;
    fn envelope(&self) -> Self::Envelope {
        self.envelope
    }
}

/// A bulk-loaded R-tree of polygons.
#[derive(Debug, Clone)]
pub struct PolygonIndex<K> {
    tree: RTree<IndexedPolygon<K>>,
}

impl<K: Clone> PolygonIndex<K> {
    pub fn new(items: impl IntoIterator<Item = (K, Polygon)>) -> Self {
        let objs = items
            .into_iter()
            .map(|(key, polygon)| {
                let (lo, hi) = polygon.bounds();
                IndexedPolygon { key, envelope: AABB::from_corners([lo.x, lo.y], [hi.x, hi.y]), polygon }
            })
            .collect();
        Self { tree: RTree::bulk_load(objs) }
    }

    pub fn len(&self) -> usize {
        self.tree.size()
    }
    pub fn is_empty(&self) -> bool {
        self.tree.size() == 0
    }

    /// Polygons that strictly contain `p`.
    pub fn containing(&self, p: Point2) -> impl Iterator<Item = &IndexedPolygon<K>> {
        self.tree.locate_in_envelope_intersecting(&AABB::from_point([p.x, p.y])).filter(move |o| o.polygon.contains(p))
    }

    /// Whether some polygon strictly contains `p`.
    pub fn any_contains(&self, p: Point2) -> bool {
        self.containing(p).next().is_some()
    }

    /// Polygons that intersect `poly` (boundaries included).
    pub fn intersecting<'a>(&'a self, poly: &'a Polygon) -> impl Iterator<Item = &'a IndexedPolygon<K>> + 'a {
        let (lo, hi) = poly.bounds();
        self.tree
            .locate_in_envelope_intersecting(&AABB::from_corners([lo.x, lo.y], [hi.x, hi.y]))
            .filter(move |o| o.polygon.intersects(poly))
    }

    /// Polygons whose bounding boxes meet the axis-aligned box [lo, hi].
    pub fn in_bounds(&self, lo: Point2, hi: Point2) -> impl Iterator<Item = &IndexedPolygon<K>> {
        self.tree.locate_in_envelope_intersecting(&AABB::from_corners([lo.x, lo.y], [hi.x, hi.y]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_queries_are_strict() {
        let idx = PolygonIndex::new(vec![
            (1u64, Polygon::rectangle(Point2::new(0.0, 0.0), Point2::new(2.0, 2.0))),
            (2u64, Polygon::rectangle(Point2::new(2.0, 0.0), Point2::new(4.0, 2.0))),
        ]);
        let keys: Vec<u64> = idx.containing(Point2::new(1.0, 1.0)).map(|o| o.key).collect();
        assert_eq!(keys, vec![1]);
        assert!(!idx.any_contains(Point2::new(2.0, 1.0)), "on the shared edge: in neither");
        let q = Polygon::rectangle(Point2::new(1.5, 0.5), Point2::new(2.5, 1.0));
        let mut hit: Vec<u64> = idx.intersecting(&q).map(|o| o.key).collect();
        hit.sort();
        assert_eq!(hit, vec![1, 2]);
    }
}
