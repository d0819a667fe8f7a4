//! The road-network generator's configuration, with documented defaults and validation.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// What kind of maps [`super::generate_map`] draws. Every field has a default (see [`MapConfig::default`]);
/// TOML / JSON files may give any subset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapConfig {
    /// Lane width in metres (default 3.5).
    pub lane_width: f64,
    /// Lanes per direction on the arterial, drawn uniformly from `[min, max]` (default 2..=3, so that the ego can
    /// change lanes and pass on it; allowed 1..=3).
    pub arterial_lanes: [u32; 2],
    /// Lanes per direction on each cross street (default 1..=2; allowed 1..=2).
    pub cross_lanes: [u32; 2],
    /// Number of intersections along the arterial (default 2..=4; allowed 1..=6).
    pub intersections: [u32; 2],
    /// Probability that an intersection is a T (one cross arm) instead of a 4-way (default 0.3).
    pub t_junction_probability: f64,
    /// Cross-street arm length from the intersection box edge, metres (default 140..220).
    pub arm_length: [f64; 2],
    /// Probability that an arm curves after its first straight stretch (default 0.5).
    pub arm_curve_probability: f64,
    /// Straight stretch of an arm before it may curve, metres (default 40).
    pub arm_straight: f64,
    /// Radius range of arm curves, metres (default 60..150).
    pub arm_curve_radius: [f64; 2],
    /// Probability of a curve on each arterial link (before, between and after intersections; default 0.6).
    pub arterial_curve_probability: f64,
    /// Radius range of arterial curves, metres (default 150..400).
    pub arterial_curve_radius: [f64; 2],
    /// Largest turning angle of one curve (arterial or arm), degrees (default 35; smallest drawn is 10).
    pub curve_angle_max_deg: f64,
    /// Minimum distance between the centres of neighbouring intersections along the arterial (default 240: long
    /// enough links that the ego drives, and meets staged situations, between its stops at lights).
    pub intersection_spacing: f64,
    /// Distance from a cross street's curb to the end of the lanes that meet it, which is also the curb fillet
    /// radius of the intersection's corners (default 8, as in the nuPlan-format fixture map).
    pub intersection_margin: f64,
    /// Depth of a stop line just inside the intersection box (default 1.0).
    pub stop_line_depth: f64,
    /// Crosswalk width along the road (default 3.5); crosswalks start 0.5 m behind the stop line.
    pub crosswalk_width: f64,
    /// Sidewalk (walkway) width outside the road edge (default 3.0; at least 2.5, so that sidewalk paths at its
    /// middle stay clear of the 1 m far-side apron of T junctions).
    pub sidewalk_width: f64,
    /// Vertex spacing of baselines and polygons, metres (default 1.0).
    pub vertex_spacing: f64,
    /// Probability that the map has a carpark beside the arterial (default 0.5).
    pub carpark_probability: f64,
    /// Speed limit of the arterial, m/s (default 15.6 ≈ 56 km/h).
    pub arterial_speed_limit: f64,
    /// Speed limit of cross streets, m/s (default 11.1 ≈ 40 km/h).
    pub cross_speed_limit: f64,
    /// Speed limit of turning lane connectors, m/s (default 8.3 ≈ 30 km/h).
    pub turn_speed_limit: f64,
    /// Green time range of the cross streets' signal phase, seconds (default 12..25).
    pub green_s: [f64; 2],
    /// Green time range of the arterial's signal phase, seconds (default 25..40: arterials get the longer
    /// green, as in signal plans that favour the main road, so that the ego cruises between its stops).
    pub arterial_green_s: [f64; 2],
    /// Yellow time of a phase, seconds (default 4).
    pub yellow_s: f64,
    /// All-red time after a phase, seconds (default 2).
    pub all_red_s: f64,
    /// Whether the whole map is rotated by a random heading (default true); off, the arterial starts heading +x.
    pub random_heading: bool,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            lane_width: 3.5,
            arterial_lanes: [2, 3],
            cross_lanes: [1, 2],
            intersections: [2, 4],
            t_junction_probability: 0.3,
            arm_length: [140.0, 220.0],
            arm_curve_probability: 0.5,
            arm_straight: 40.0,
            arm_curve_radius: [60.0, 150.0],
            arterial_curve_probability: 0.6,
            arterial_curve_radius: [150.0, 400.0],
            curve_angle_max_deg: 35.0,
            intersection_spacing: 240.0,
            intersection_margin: 8.0,
            stop_line_depth: 1.0,
            crosswalk_width: 3.5,
            sidewalk_width: 3.0,
            vertex_spacing: 1.0,
            carpark_probability: 0.5,
            arterial_speed_limit: 15.6,
            cross_speed_limit: 11.1,
            turn_speed_limit: 8.3,
            green_s: [12.0, 25.0],
            arterial_green_s: [25.0, 40.0],
            yellow_s: 4.0,
            all_red_s: 2.0,
            random_heading: true,
        }
    }
}

/// Why a [`MapConfig`] was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MapConfigError {
    #[error("`{field}` = {value} is outside the allowed range {allowed}")]
    OutOfRange { field: &'static str, value: String, allowed: &'static str },
    #[error("`{field}`: minimum {min} is larger than maximum {max}")]
    EmptyRange { field: &'static str, min: String, max: String },
    #[error(
        "intersection_margin {margin} is too small for the stop line, crosswalk and sidewalk corner \
         (needs at least {needed:.2})"
    )]
    MarginTooSmall { margin: f64, needed: f64 },
}

fn check_f(field: &'static str, v: f64, lo: f64, hi: f64, allowed: &'static str) -> Result<(), MapConfigError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(MapConfigError::OutOfRange { field, value: v.to_string(), allowed })
    }
}

fn check_range_f(
    field: &'static str,
    r: [f64; 2],
    lo: f64,
    hi: f64,
    allowed: &'static str,
) -> Result<(), MapConfigError> {
    check_f(field, r[0], lo, hi, allowed)?;
    check_f(field, r[1], lo, hi, allowed)?;
    if r[0] > r[1] {
        return Err(MapConfigError::EmptyRange { field, min: r[0].to_string(), max: r[1].to_string() });
    }
    Ok(())
}

fn check_range_u(
    field: &'static str,
    r: [u32; 2],
    lo: u32,
    hi: u32,
    allowed: &'static str,
) -> Result<(), MapConfigError> {
    for v in r {
        if v < lo || v > hi {
            return Err(MapConfigError::OutOfRange { field, value: v.to_string(), allowed });
        }
    }
    if r[0] > r[1] {
        return Err(MapConfigError::EmptyRange { field, min: r[0].to_string(), max: r[1].to_string() });
    }
    Ok(())
}

impl MapConfig {
    /// Checks every field; the generator assumes a validated config.
    pub fn validate(&self) -> Result<(), MapConfigError> {
        check_f("lane_width", self.lane_width, 3.0, 5.0, "[3.0, 5.0]")?;
        check_range_u("arterial_lanes", self.arterial_lanes, 1, 3, "1..=3")?;
        check_range_u("cross_lanes", self.cross_lanes, 1, 2, "1..=2")?;
        check_range_u("intersections", self.intersections, 1, 6, "1..=6")?;
        check_f("t_junction_probability", self.t_junction_probability, 0.0, 1.0, "[0, 1]")?;
        check_range_f("arm_length", self.arm_length, 60.0, 1000.0, "[60, 1000]")?;
        check_f("arm_curve_probability", self.arm_curve_probability, 0.0, 1.0, "[0, 1]")?;
        check_f("arm_straight", self.arm_straight, 20.0, 200.0, "[20, 200]")?;
        check_range_f("arm_curve_radius", self.arm_curve_radius, 40.0, 5000.0, "[40, 5000]")?;
        check_f("arterial_curve_probability", self.arterial_curve_probability, 0.0, 1.0, "[0, 1]")?;
        check_range_f("arterial_curve_radius", self.arterial_curve_radius, 80.0, 5000.0, "[80, 5000]")?;
        check_f("curve_angle_max_deg", self.curve_angle_max_deg, 10.0, 60.0, "[10, 60]")?;
        check_f("intersection_spacing", self.intersection_spacing, 100.0, 2000.0, "[100, 2000]")?;
        check_f("stop_line_depth", self.stop_line_depth, 0.2, 3.0, "[0.2, 3]")?;
        check_f("crosswalk_width", self.crosswalk_width, 2.0, 6.0, "[2, 6]")?;
        check_f("sidewalk_width", self.sidewalk_width, 2.5, 6.0, "[2.5, 6]")?;
        check_f("vertex_spacing", self.vertex_spacing, 0.25, 5.0, "[0.25, 5]")?;
        check_f("carpark_probability", self.carpark_probability, 0.0, 1.0, "[0, 1]")?;
        check_f("arterial_speed_limit", self.arterial_speed_limit, 2.0, 40.0, "[2, 40]")?;
        check_f("cross_speed_limit", self.cross_speed_limit, 2.0, 40.0, "[2, 40]")?;
        check_f("turn_speed_limit", self.turn_speed_limit, 2.0, 40.0, "[2, 40]")?;
        check_range_f("green_s", self.green_s, 3.0, 120.0, "[3, 120]")?;
        check_range_f("arterial_green_s", self.arterial_green_s, 3.0, 120.0, "[3, 120]")?;
        check_f("yellow_s", self.yellow_s, 1.0, 10.0, "[1, 10]")?;
        check_f("all_red_s", self.all_red_s, 0.5, 10.0, "[0.5, 10]")?;
        check_f("intersection_margin", self.intersection_margin, 0.0, 30.0, "[0, 30]")?;
        let needed = self.min_margin();
        if self.intersection_margin < needed {
            return Err(MapConfigError::MarginTooSmall { margin: self.intersection_margin, needed });
        }
        Ok(())
    }

    /// Distance from the box edge to the centre of its crosswalk.
    pub(crate) fn crosswalk_center_offset(&self) -> f64 {
        self.stop_line_depth + 0.5 + self.crosswalk_width / 2.0
    }

    /// The smallest margin that fits stop line, crosswalk and a sidewalk corner whose walking path end stays
    /// 0.3 m inside the fillet: `hypot(c, m − sw/2) ≤ m − 0.3` with `c` the crosswalk centre offset.
    fn min_margin(&self) -> f64 {
        let c = self.crosswalk_center_offset();
        let half_sw = self.sidewalk_width / 2.0;
        // hypot(c, m − a) ≤ m − 0.3  ⇔  c² + (m − a)² ≤ (m − 0.3)²  ⇔  m ≥ (c² + a² − 0.09) / (2(a − 0.3)).
        let by_corner = (c * c + half_sw * half_sw - 0.09) / (2.0 * (half_sw - 0.3));
        let by_crosswalk = self.stop_line_depth + 0.5 + self.crosswalk_width + 1.0;
        by_corner.max(by_crosswalk).max(6.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_bad_values_are_named() {
        assert_eq!(MapConfig::default().validate(), Ok(()));
        let c = MapConfig { lane_width: 9.0, ..MapConfig::default() };
        assert!(matches!(c.validate(), Err(MapConfigError::OutOfRange { field: "lane_width", .. })));
        let c = MapConfig { intersections: [4, 2], ..MapConfig::default() };
        assert!(matches!(c.validate(), Err(MapConfigError::EmptyRange { field: "intersections", .. })));
        let c = MapConfig { intersection_margin: 5.0, ..MapConfig::default() };
        assert!(matches!(c.validate(), Err(MapConfigError::MarginTooSmall { .. })));
        let c = MapConfig { green_s: [f64::NAN, 3.0], ..MapConfig::default() };
        assert!(c.validate().is_err());
    }

    #[test]
    fn partial_toml_fills_defaults() {
        let c: MapConfig = toml::from_str("lane_width = 3.2\nintersections = [3, 3]\n").expect("valid toml");
        assert_eq!(c.lane_width, 3.2);
        assert_eq!(c.intersections, [3, 3]);
        assert_eq!(c.sidewalk_width, 3.0);
        assert!(toml::from_str::<MapConfig>("lane_widht = 3.2").is_err(), "unknown fields are refused");
    }
}
