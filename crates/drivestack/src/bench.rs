//! The benchmark harness of `drivestack bench`: warm-up, repeated runs, the median, and ARCHITECTURE.md §7's
//! JSON-lines output (`{"bench", "value", "unit", "runs", …}`).

use serde::Serialize;
use std::time::Instant;

/// One benchmark result.
#[derive(Debug, Clone, Serialize)]
pub struct Measurement {
    pub bench: String,
    /// The median over `runs`.
    pub value: f64,
    pub unit: String,
    pub runs: usize,
    pub min: f64,
    pub max: f64,
    /// Extra context (threads, sizes, …).
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// Runs `f` `warmup` times unmeasured, then `runs` times, and returns the wall time of each measured run in
/// seconds.
pub fn time_runs<E>(warmup: usize, runs: usize, mut f: impl FnMut() -> Result<(), E>) -> Result<Vec<f64>, E> {
    for _ in 0..warmup {
        f()?;
    }
    let mut out = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t = Instant::now();
        f()?;
        out.push(t.elapsed().as_secs_f64());
    }
    Ok(out)
}

/// The median of a non-empty sample (mean of the two middle values for an even count).
pub fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

impl Measurement {
    /// A measurement from per-run values already converted to `unit`.
    pub fn from_values(bench: &str, unit: &str, values: &[f64]) -> Self {
        Measurement {
            bench: bench.to_string(),
            value: median(values),
            unit: unit.to_string(),
            runs: values.len(),
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            extra: serde_json::Map::new(),
        }
    }
    pub fn with(mut self, key: &str, value: impl Into<serde_json::Value>) -> Self {
        self.extra.insert(key.to_string(), value.into());
        self
    }
    /// Prints one JSON line, or a human-readable line.
    pub fn print(&self, json: bool) {
        if json {
            println!("{}", serde_json::to_string(self).unwrap_or_default());
        } else {
            println!(
                "{:<28} {:>10.3} {:<10} (median of {}, min {:.3}, max {:.3})",
                self.bench, self.value, self.unit, self.runs, self.min, self.max
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_samples() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
    }

    #[test]
    fn time_runs_counts_and_propagates_errors() {
        let mut calls = 0;
        let t = time_runs::<()>(2, 3, || {
            calls += 1;
            Ok(())
        })
        .unwrap();
        assert_eq!((t.len(), calls), (3, 5));
        assert!(time_runs(0, 3, || Err::<(), _>("boom")).is_err());
        let m = Measurement::from_values("x", "s", &[1.0, 3.0, 2.0]).with("threads", 2);
        let j: serde_json::Value = serde_json::from_str(&serde_json::to_string(&m).unwrap()).unwrap();
        assert_eq!(j["bench"], "x");
        assert_eq!(j["value"], 2.0);
        assert_eq!(j["runs"], 3);
        assert_eq!(j["threads"], 2);
    }
}
