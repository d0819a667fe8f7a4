//! Shortest routes over the lane graph (lanes → lane connectors → lanes) and over the roadblock graph
//! (roadblocks → roadblock connectors → roadblocks, the level of NAVSIM's route roadblock ids), weighted by
//! baseline length.

use drivestack_scene::{MapId, MapLayers};
use std::cmp::Ordering;
use std::collections::{BTreeMap, BinaryHeap};

#[derive(PartialEq)]
struct Item(f64, MapId);
impl Eq for Item {}
impl Ord for Item {
    fn cmp(&self, o: &Self) -> Ordering {
        // Min-heap on cost, ties by id for determinism.
        o.0.total_cmp(&self.0).then_with(|| o.1.cmp(&self.1))
    }
}
impl PartialOrd for Item {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// Dijkstra over `graph`: id → (cost of traversing the id, successors).
fn dijkstra(graph: &BTreeMap<MapId, (f64, Vec<MapId>)>, from: MapId, to: MapId) -> Option<Vec<MapId>> {
    if !graph.contains_key(&from) || !graph.contains_key(&to) {
        return None;
    }
    let mut dist: BTreeMap<MapId, f64> = BTreeMap::new();
    let mut prev: BTreeMap<MapId, MapId> = BTreeMap::new();
    let mut heap = BinaryHeap::new();
    dist.insert(from, 0.0);
    heap.push(Item(0.0, from));
    while let Some(Item(d, id)) = heap.pop() {
        if id == to {
            let mut route = vec![to];
            let mut cur = to;
            while let Some(&p) = prev.get(&cur) {
                route.push(p);
                cur = p;
            }
            route.reverse();
            return Some(route);
        }
        if dist.get(&id).is_some_and(|&best| d > best) {
            continue;
        }
        let Some((len, next)) = graph.get(&id) else { continue };
        for &n in next {
            let nd = d + len;
            if graph.contains_key(&n) && dist.get(&n).is_none_or(|&best| nd < best) {
                dist.insert(n, nd);
                prev.insert(n, id);
                heap.push(Item(nd, n));
            }
        }
    }
    None
}

/// The shortest sequence of lane and lane-connector ids from lane (or connector) `from` to `to`, both included,
/// without lane changes; the cost of an element is its baseline length. `None` when `to` cannot be reached
/// that way or an id is unknown. (Left turns leave from the leftmost lane only, right turns from the rightmost:
/// plan at roadblock level with [`roadblock_route`] when lane changes are allowed.)
pub fn shortest_route(layers: &MapLayers, from: MapId, to: MapId) -> Option<Vec<MapId>> {
    let mut g: BTreeMap<MapId, (f64, Vec<MapId>)> = BTreeMap::new();
    for l in &layers.lanes {
        g.insert(l.id, (l.baseline.length(), l.outgoing_connectors.clone()));
    }
    for c in &layers.lane_connectors {
        g.insert(c.id, (c.baseline.length(), vec![c.to_lane]));
    }
    dijkstra(&g, from, to)
}

/// The shortest alternating sequence of roadblock and roadblock-connector ids from roadblock `from` to `to`
/// (both included), costed by their first lane's / lane connector's baseline length.
pub fn roadblock_route(layers: &MapLayers, from: MapId, to: MapId) -> Option<Vec<MapId>> {
    let lane_len: BTreeMap<MapId, f64> = layers.lanes.iter().map(|l| (l.id, l.baseline.length())).collect();
    let conn_len: BTreeMap<MapId, f64> = layers.lane_connectors.iter().map(|c| (c.id, c.baseline.length())).collect();
    let mut g: BTreeMap<MapId, (f64, Vec<MapId>)> = BTreeMap::new();
    for r in &layers.roadblocks {
        let len = r.lane_ids.first().and_then(|id| lane_len.get(id)).copied().unwrap_or(0.0);
        g.insert(r.id, (len, r.outgoing.clone()));
    }
    for r in &layers.roadblock_connectors {
        let len = r.lane_connector_ids.first().and_then(|id| conn_len.get(id)).copied().unwrap_or(0.0);
        g.insert(r.id, (len, vec![r.to_roadblock]));
    }
    dijkstra(&g, from, to)
}

/// Total baseline length of a route of lane and connector ids (unknown ids count 0).
pub fn route_length(layers: &MapLayers, route: &[MapId]) -> f64 {
    let len: BTreeMap<MapId, f64> = layers
        .lanes
        .iter()
        .map(|l| (l.id, l.baseline.length()))
        .chain(layers.lane_connectors.iter().map(|c| (c.id, c.baseline.length())))
        .collect();
    route.iter().filter_map(|id| len.get(id)).sum()
}
