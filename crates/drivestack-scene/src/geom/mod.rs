//! Geometry in nuPlan / NAVSIM conventions: metres, radians, x forward, y left, heading counter-clockwise.
//!
//! One home for every geometric primitive of the project (ARCHITECTURE.md §2): the scorer, the rasterizer and the
//! world all use these, never copies of them.

mod angle;
mod index;
mod obb;
mod point;
mod polygon;
mod polyline;
mod se2;
mod se3;
mod simplify;

pub use angle::{interpolate_heading, normalize_angle, principal_value, unwrap_angles};
pub use index::{IndexedPolygon, PolygonIndex};
pub use obb::{box_corners, project_corners, OrientedBox};
pub use point::Point2;
pub use polygon::{segments_intersect, Polygon, Ring};
pub use polyline::{Polyline, PolylineProjection};
pub use se2::Pose2;
pub use se3::{Mat3, Pose3, Quaternion};
pub use simplify::{simplify_polyline, simplify_ring};
