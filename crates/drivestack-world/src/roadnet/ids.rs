//! nuPlan-style integer ids, one numeric range per layer (as in the nuPlan-format fixture map: roadblocks
//! 10001…, lanes 20001…, lane connectors 30001…), so ids are unique across all layers.

use drivestack_scene::MapId;

/// The layers that receive ids.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Layer {
    Roadblock,
    Lane,
    LaneConnector,
    RoadblockConnector,
    Boundary,
    Intersection,
    StopLine,
    Crosswalk,
    Walkway,
    CarparkArea,
    GenericDrivable,
    RoadSegment,
}

impl Layer {
    /// First id and capacity of the layer's range.
    fn range(self) -> (MapId, MapId) {
        match self {
            Layer::Roadblock => (10_001, 9_999),
            Layer::Lane => (20_001, 9_999),
            Layer::LaneConnector => (30_001, 9_999),
            Layer::RoadblockConnector => (40_001, 9_999),
            Layer::Boundary => (50_001, 19_999),
            Layer::Intersection => (70_001, 999),
            Layer::StopLine => (71_001, 999),
            Layer::Crosswalk => (72_001, 999),
            Layer::Walkway => (73_001, 999),
            Layer::CarparkArea => (74_001, 999),
            Layer::GenericDrivable => (75_001, 999),
            Layer::RoadSegment => (76_001, 999),
        }
    }
}

/// Hands out ids layer by layer, in generation order (deterministic).
#[derive(Debug, Default)]
pub(crate) struct Ids {
    used: [MapId; 12],
}

impl Ids {
    pub(crate) fn next(&mut self, layer: Layer) -> MapId {
        let (base, cap) = layer.range();
        let k = layer as usize;
        assert!(self.used[k] < cap, "id range of {layer:?} exhausted; the config validation bounds prevent this");
        let id = base + self.used[k];
        self.used[k] += 1;
        id
    }
}
