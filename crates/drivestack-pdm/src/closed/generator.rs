//! `PDMGenerator` + `BatchIDMPolicy`: every (path, IDM policy) proposal unrolled at 10 Hz along its path,
//! with the leading obstacle searched in the path's driving corridor every second step (at odd steps the
//! previous lead is kept, so step 1 sees navsim's zero-initialised lead at progress 0).

use super::forecast::{Forecast, ForecastObject};
use super::geometry::{polygon_distance, Corridor};
use super::path::PdmPath;
use super::PdmClosedConfig;
use drivestack_scene::geom::{normalize_angle, Pose2};
use drivestack_scene::PACIFICA;

/// IDM acceleration exponent (navsim's hard-coded 10).
const ACCEL_EXPONENT: f64 = 10.0;
/// Steps between leading-agent searches.
const LEAD_UPDATE: usize = 2;
const DT: f64 = 0.1;

/// Lead state: progress, velocity, rear length.
type Lead = [f64; 3];

/// The unrolled proposals: `se2[p][t]` for t = 0 … 50 (only 0 … 40 until [`Generator::extend`]).
pub struct Generator<'a> {
    paths: &'a [PdmPath],
    forecast: &'a Forecast,
    config: &'a PdmClosedConfig,
    target_velocity: Vec<f64>,
    corridors: Vec<Option<Corridor>>,
    pub se2: Vec<Vec<[f64; 3]>>,
    /// (progress, velocity) per proposal and step.
    pub idm: Vec<Vec<[f64; 2]>>,
    lead: Vec<Vec<Lead>>,
    horizon: usize,
}

impl<'a> Generator<'a> {
    /// Proposal `p` follows path `p / n_policies` with policy `p % n_policies`.
    pub fn new(
        paths: &'a [PdmPath],
        forecast: &'a Forecast,
        config: &'a PdmClosedConfig,
        speed_limit: Option<f64>,
        horizon: usize,
    ) -> Self {
        let target_velocity = config
            .speed_limit_fractions
            .iter()
            .map(|f| f * speed_limit.unwrap_or(config.fallback_target_velocity))
            .collect();
        let n = paths.len() * config.speed_limit_fractions.len();
        Self {
            paths,
            forecast,
            config,
            target_velocity,
            corridors: vec![None; paths.len()],
            se2: vec![vec![[0.0; 3]; horizon + 1]; n],
            idm: vec![vec![[0.0; 2]; horizon + 1]; n],
            lead: vec![vec![[0.0; 3]; horizon + 1]; n],
            horizon,
        }
    }

    fn n_policies(&self) -> usize {
        self.config.speed_limit_fractions.len()
    }

    /// Unrolls every proposal to step `steps` (40) from the rear-axle pose and longitudinal speed of the ego.
    pub fn generate(&mut self, ego: Pose2, ego_velocity: f64, steps: usize) {
        let k = self.n_policies();
        for lateral in 0..self.paths.len() {
            let batch: Vec<usize> = (lateral * k..(lateral + 1) * k).collect();
            let path = &self.paths[lateral];
            let progress = path.project(ego.position());
            let s0 = path.interpolate(progress);
            for &p in &batch {
                self.idm[p][0] = [progress, ego_velocity];
                self.se2[p][0] = s0;
            }
            for t in 1..=steps {
                self.step(&batch, t);
            }
        }
    }

    /// Continues proposal `p` from step `from` to the full horizon (50).
    pub fn extend(&mut self, p: usize, from: usize) {
        for t in from..=self.horizon {
            self.step(&[p], t);
        }
    }

    fn step(&mut self, batch: &[usize], t: usize) {
        self.update_leads(batch, t);
        for &p in batch {
            let [x, v] = self.idm[p][t - 1];
            let [x_lead, v_lead, l_rear] = self.lead[p][t];
            let target = self.target_velocity[p % self.n_policies()];
            let c = self.config;
            let s_star = c.min_gap_to_lead_agent
                + v * c.headway_time
                + (v * (v - v_lead)) / (2.0 * (c.accel_max * c.decel_max).sqrt());
            let s_alpha = (x_lead - x - l_rear).max(c.min_gap_to_lead_agent);
            let ratio = s_star / s_alpha;
            let v_dot = c.accel_max * (1.0 - (v / target).powf(ACCEL_EXPONENT) - ratio * ratio);
            let v_dot = v_dot.clamp(-c.decel_max, c.accel_max);
            self.idm[p][t] = [x + DT * v, v + DT * v_dot];
            let path = &self.paths[p / self.n_policies()];
            self.se2[p][t] = path.interpolate(self.idm[p][t][0]);
        }
    }

    fn corridor(&mut self, p: usize) -> &Corridor {
        let lateral = p / self.n_policies();
        if self.corridors[lateral].is_none() {
            let max_v = self.target_velocity.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let start = self.idm[p][0][0];
            let end = start + max_v.abs() * self.horizon as f64 * DT;
            let line = self.paths[lateral].substring(start, end);
            self.corridors[lateral] = Some(Corridor::new(line, PACIFICA.width / 2.0));
        }
        self.corridors[lateral].as_ref().expect("corridor built above")
    }

    fn update_leads(&mut self, batch: &[usize], t: usize) {
        if !t.is_multiple_of(LEAD_UPDATE) {
            for &p in batch {
                self.lead[p][t] = self.lead[p][t - 1];
            }
            return;
        }
        let dummy = batch[0];
        let path = &self.paths[dummy / self.n_policies()];
        let map = ForecastObject::map_of(t);
        let forecast = self.forecast;
        let corridor = self.corridor(dummy).clone();
        let candidates: Vec<(usize, f64)> = forecast
            .objects
            .iter()
            .enumerate()
            .filter(|(_, o)| corridor.intersects(&o.polygons[map]) && !o.collided)
            .map(|(i, o)| (i, path.project(o.centroids[map])))
            .collect();
        for &p in batch {
            let current = self.idm[p][t - 1][0];
            let ahead: Vec<usize> = candidates.iter().filter(|c| c.1 > current).map(|c| c.0).collect();
            let lead = if ahead.is_empty() {
                [path.length(), 0.0, PACIFICA.length() / 2.0]
            } else {
                let s = self.se2[p][t - 1];
                let ego_poly = PACIFICA.footprint(Pose2::new(s[0], s[1], s[2])).polygon();
                let mut best = (f64::INFINITY, ahead[0]);
                for &i in &ahead {
                    let d = polygon_distance(&ego_poly, &forecast.objects[i].polygons[map]);
                    if d < best.0 {
                        best = (d, i);
                    }
                }
                let o = &forecast.objects[best.1];
                let velocity = match o.kind {
                    Some(k) if k.is_agent() => o.speed * normalize_angle(o.heading - s[2]).cos(),
                    _ => 0.0,
                };
                [current + best.0, velocity, 0.0]
            };
            self.lead[p][t] = lead;
        }
    }
}
