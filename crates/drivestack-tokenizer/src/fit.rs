//! Fitting a codebook from expert trajectories, deterministically from a seed.
//!
//! Every training trajectory gives S segments (each in its start pose's frame). Their path lengths fit the N
//! scale levels; the shapes of the moving ones (path length ≥ [`crate::segment::MIN_SHAPE_LENGTH_M`]) fit the K codes. Two shape
//! designs:
//! - [`ShapeDesign::KMeans`]: weighted k-means (k-means++ seeding, Lloyd iterations) on the feature
//!   `(x0, y0, x1, y1, ψ0, ψ1)` of the normalized shape, positions weighted by the segment's squared path
//!   length and headings by the heading weight, so the objective is the absolute squared error of the decoded
//!   segment at the segment's own scale;
//! - [`ShapeDesign::KDisk`]: AutoVLA / SMART-style K-disk clustering: seeds drawn at random (the first is the
//!   straight constant-speed shape), each takes every remaining shape within `kdisk_tolerance` (RMS over the
//!   feature, normalized units) and stores their mean, until K codes or no shape is left.
//!
//! and three scale binnings: [`ScaleBinning::Log`] (log-spaced between the smallest level and the largest path
//! length), [`ScaleBinning::Linear`] and [`ScaleBinning::Quantile`] (1-D Lloyd–Max from quantile
//! initialization, the MSE-optimal levels for the training path lengths).

use crate::codebook::{Codebook, DEFAULT_BEAM_WIDTH, DEFAULT_HEADING_WEIGHT, MIN_SHAPE_SEPARATION};
use crate::error::{FitError, ParseChoiceError};
use crate::segment::{split, Shape};
use drivestack_scene::geom::normalize_angle;
use drivestack_scene::{Pose2, Trajectory};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How shape codes are clustered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShapeDesign {
    KMeans,
    KDisk,
}

/// How scale levels are placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ScaleBinning {
    Log,
    Linear,
    Quantile,
}

impl std::str::FromStr for ShapeDesign {
    type Err = ParseChoiceError;
    fn from_str(s: &str) -> Result<Self, ParseChoiceError> {
        match s {
            "kmeans" | "k-means" => Ok(ShapeDesign::KMeans),
            "kdisk" | "k-disk" => Ok(ShapeDesign::KDisk),
            _ => Err(ParseChoiceError::ShapeDesign { found: s.to_string() }),
        }
    }
}

impl std::str::FromStr for ScaleBinning {
    type Err = ParseChoiceError;
    fn from_str(s: &str) -> Result<Self, ParseChoiceError> {
        match s {
            "log" => Ok(ScaleBinning::Log),
            "linear" => Ok(ScaleBinning::Linear),
            "quantile" => Ok(ScaleBinning::Quantile),
            _ => Err(ParseChoiceError::ScaleBinning { found: s.to_string() }),
        }
    }
}

/// Fit settings; the defaults are the chosen design (see the crate README's comparison).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FitConfig {
    pub design: ShapeDesign,
    pub binning: ScaleBinning,
    /// Scale levels (N).
    pub scales: usize,
    /// Shape codes (K).
    pub codes: usize,
    pub seed: u64,
    /// Lloyd iterations of k-means (shapes and 1-D scales).
    pub iterations: usize,
    /// At most this many moving segments are clustered (a seeded subsample beyond it).
    pub max_segments: usize,
    /// Smallest scale level (m); shorter segments decode at this length.
    pub min_scale: f64,
    /// Encoder heading weight (m²/rad²), also the heading weight of the k-means feature.
    pub heading_weight: f64,
    /// Encoder beam width.
    pub beam_width: usize,
    /// K-disk radius (RMS over the 6 shape numbers, normalized units).
    pub kdisk_tolerance: f64,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            design: ShapeDesign::KMeans,
            binning: ScaleBinning::Quantile,
            scales: 64,
            codes: 256,
            seed: 0,
            iterations: 25,
            max_segments: 200_000,
            min_scale: 0.02,
            heading_weight: DEFAULT_HEADING_WEIGHT,
            beam_width: DEFAULT_BEAM_WIDTH,
            kdisk_tolerance: 0.01,
        }
    }
}

/// What a fit saw and produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    pub trajectories: usize,
    pub segments: usize,
    /// Segments long enough to have a shape.
    pub moving_segments: usize,
    /// Segments clustered (after subsampling).
    pub clustered_segments: usize,
    /// Codes produced (K-disk may stop early when the shapes run out; duplicates are dropped).
    pub codes: usize,
    pub scales: usize,
    /// Share of clustered shapes within the K-disk radius of their code (K-disk only).
    pub kdisk_coverage: Option<f64>,
}

/// Fits a codebook to expert trajectories.
pub fn fit(trajectories: &[Trajectory], cfg: &FitConfig) -> Result<(Codebook, FitReport), FitError> {
    check_config(cfg)?;
    if trajectories.is_empty() {
        return Err(FitError::Empty);
    }
    let mut lengths = Vec::with_capacity(trajectories.len() * 4);
    let mut moving: Vec<(Shape, f64)> = Vec::new();
    for (index, t) in trajectories.iter().enumerate() {
        let segs = split(t).map_err(|source| FitError::Trajectory { index, source })?;
        for s in segs {
            let m = s.path_length();
            lengths.push(m);
            if let Some(shape) = s.shape() {
                moving.push((shape, m));
            }
        }
    }
    let moving_segments = moving.len();
    if moving.len() < cfg.codes.min(16) || moving.is_empty() {
        return Err(FitError::TooFewSegments { moving: moving.len(), codes: cfg.codes });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    if moving.len() > cfg.max_segments {
        // Partial Fisher–Yates: a seeded uniform subsample, kept in its original order.
        let mut idx: Vec<usize> = (0..moving.len()).collect();
        for i in 0..cfg.max_segments {
            let j = rng.random_range(i..idx.len());
            idx.swap(i, j);
        }
        idx.truncate(cfg.max_segments);
        idx.sort_unstable();
        moving = idx.into_iter().map(|i| moving[i]).collect();
    }
    let scales = fit_scales(&lengths, cfg);
    let (shapes, kdisk_coverage) = match cfg.design {
        ShapeDesign::KMeans => (kmeans_shapes(&moving, cfg, &mut rng), None),
        ShapeDesign::KDisk => {
            let (s, cov) = kdisk_shapes(&moving, cfg, &mut rng);
            (s, Some(cov))
        }
    };
    let shapes = dedupe(shapes);
    let report = FitReport {
        trajectories: trajectories.len(),
        segments: lengths.len(),
        moving_segments,
        clustered_segments: moving.len(),
        codes: shapes.len(),
        scales: scales.len(),
        kdisk_coverage,
    };
    let codebook = Codebook::with_encoder(scales, shapes, cfg.heading_weight, cfg.beam_width)
        .map_err(|e| FitError::Config(format!("fit produced an invalid codebook: {e}")))?;
    Ok((codebook, report))
}

fn check_config(cfg: &FitConfig) -> Result<(), FitError> {
    let bad = |m: &str| Err(FitError::Config(m.to_string()));
    if cfg.scales < 2 || cfg.codes < 1 {
        return bad("needs at least 2 scales and 1 code");
    }
    if cfg.scales > 65_536 || cfg.codes > 65_536 {
        return bad("at most 65,536 scales and codes");
    }
    if !(cfg.min_scale.is_finite() && cfg.min_scale > 0.0) {
        return bad("min_scale must be positive");
    }
    if !(cfg.heading_weight.is_finite() && cfg.heading_weight >= 0.0) {
        return bad("heading_weight must be non-negative");
    }
    if !(cfg.kdisk_tolerance.is_finite() && cfg.kdisk_tolerance > 0.0) {
        return bad("kdisk_tolerance must be positive");
    }
    if cfg.beam_width == 0 || cfg.max_segments == 0 {
        return bad("beam_width and max_segments must be positive");
    }
    Ok(())
}

/// Scale levels: strictly increasing, the first at `min_scale`, the last at the largest path length.
fn fit_scales(lengths: &[f64], cfg: &FitConfig) -> Vec<f64> {
    let n = cfg.scales;
    let lo = cfg.min_scale;
    let hi = lengths.iter().copied().fold(lo * 2.0, f64::max);
    let mut levels: Vec<f64> = match cfg.binning {
        ScaleBinning::Log => {
            (0..n).map(|i| (lo.ln() + (hi.ln() - lo.ln()) * i as f64 / (n - 1) as f64).exp()).collect()
        }
        ScaleBinning::Linear => (0..n).map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64).collect(),
        ScaleBinning::Quantile => lloyd_max(lengths, n, lo, cfg.iterations.max(50)),
    };
    levels[0] = lo;
    // Keep the levels strictly increasing after rounding and clamping.
    for i in 1..levels.len() {
        let floor = levels[i - 1] * (1.0 + 1e-9) + 1e-12;
        if levels[i] < floor {
            levels[i] = floor;
        }
    }
    levels
}

/// 1-D Lloyd–Max quantizer of `values` with `n` levels, the first pinned at `lo`.
fn lloyd_max(values: &[f64], n: usize, lo: f64, iterations: usize) -> Vec<f64> {
    let mut v: Vec<f64> = values.iter().map(|&x| x.max(lo)).collect();
    v.sort_by(f64::total_cmp);
    // Prefix sums for O(n log m) centroid updates.
    let mut prefix = vec![0.0; v.len() + 1];
    for (i, x) in v.iter().enumerate() {
        prefix[i + 1] = prefix[i] + x;
    }
    let mut prefix2 = vec![0.0; v.len() + 1];
    for (i, x) in v.iter().enumerate() {
        prefix2[i + 1] = prefix2[i] + x * x;
    }
    let mean = |a: usize, b: usize| (prefix[b] - prefix[a]) / (b - a) as f64;
    let mut levels: Vec<f64> = (0..n).map(|i| v[((i as f64 + 0.5) / n as f64 * v.len() as f64) as usize]).collect();
    levels[0] = lo;
    dedupe_sorted(&mut levels, v[v.len() - 1]);
    for _ in 0..iterations {
        // Cells [start, end) of the sorted values, one per level.
        let mut cells = Vec::with_capacity(levels.len());
        let mut start = 0;
        for k in 0..levels.len() {
            let end = if k + 1 < levels.len() {
                v.partition_point(|&x| x < 0.5 * (levels[k] + levels[k + 1]))
            } else {
                v.len()
            };
            cells.push((start, end));
            start = end;
        }
        let mut next = levels.clone();
        let mut empty = Vec::new();
        for (k, &(a, b)) in cells.iter().enumerate() {
            if b == a {
                empty.push(k);
            } else if k > 0 {
                next[k] = mean(a, b);
            }
        }
        // An empty cell's level moves into the cell with the largest squared error (the pinned first cell's
        // error is measured from its pinned level), splitting it.
        for k in empty.into_iter().filter(|&k| k > 0) {
            let sse = |j: usize| {
                let (a, b) = cells[j];
                if b - a < 2 {
                    return 0.0;
                }
                let c = if j == 0 { lo } else { mean(a, b) };
                (prefix2[b] - prefix2[a]) - 2.0 * c * (prefix[b] - prefix[a]) + c * c * (b - a) as f64
            };
            let worst = (0..cells.len()).max_by(|&i, &j| sse(i).total_cmp(&sse(j))).unwrap_or(0);
            let (a, b) = cells[worst];
            if b - a < 2 || sse(worst) <= 0.0 {
                continue;
            }
            if worst == 0 {
                next[k] = mean(a, b);
            } else {
                let mid = (a + b) / 2;
                next[worst] = mean(a, mid);
                next[k] = mean(mid, b);
            }
            cells[worst] = (a, a); // split once per iteration
        }
        next[0] = lo;
        dedupe_sorted(&mut next, v[v.len() - 1]);
        if next == levels {
            break;
        }
        levels = next;
    }
    levels
}

/// Makes sorted levels strictly increasing, spreading ties up to `max`.
fn dedupe_sorted(levels: &mut [f64], max: f64) {
    levels.sort_by(f64::total_cmp);
    for i in 1..levels.len() {
        if levels[i] <= levels[i - 1] {
            levels[i] = levels[i - 1] + (max - levels[i - 1]).max(1e-6) * 1e-6;
        }
    }
}

/// The clustering feature of a shape with its per-dimension weights.
#[derive(Clone, Copy)]
struct Point {
    x: [f64; 6],
    w: [f64; 6],
}

fn feature(shape: &Shape) -> [f64; 6] {
    let [a, b] = shape.poses;
    [a.x, a.y, b.x, b.y, a.heading, b.heading]
}

fn points(moving: &[(Shape, f64)], heading_weight: f64) -> Vec<Point> {
    moving
        .iter()
        .map(|(s, m)| {
            let p = m * m;
            Point { x: feature(s), w: [p, p, p, p, heading_weight, heading_weight] }
        })
        .collect()
}

fn dist(p: &Point, c: &[f64; 6]) -> f64 {
    (0..6).map(|d| p.w[d] * (p.x[d] - c[d]) * (p.x[d] - c[d])).sum()
}

/// A cluster mean turned back into a unit-length shape (headings averaged on the circle).
fn to_shape(c: &[f64; 6]) -> Option<Shape> {
    let s =
        Shape { poses: [Pose2::new(c[0], c[1], normalize_angle(c[4])), Pose2::new(c[2], c[3], normalize_angle(c[5]))] };
    let len = s.path_length();
    (len.is_finite() && len > 1e-9)
        .then(|| Shape { poses: s.poses.map(|p| Pose2::new(p.x / len, p.y / len, p.heading)) })
}

fn weighted_mean(pts: &[Point], members: impl Iterator<Item = usize>) -> Option<[f64; 6]> {
    let mut num = [0.0; 6];
    let mut den = [0.0; 6];
    let (mut sin, mut cos) = ([0.0; 2], [0.0; 2]);
    let mut any = false;
    for i in members {
        let p = &pts[i];
        any = true;
        for d in 0..6 {
            num[d] += p.w[d] * p.x[d];
            den[d] += p.w[d];
        }
        for (k, d) in [4, 5].into_iter().enumerate() {
            sin[k] += p.x[d].sin();
            cos[k] += p.x[d].cos();
        }
    }
    if !any {
        return None;
    }
    let mut c = [0.0; 6];
    for d in 0..4 {
        c[d] = if den[d] > 0.0 { num[d] / den[d] } else { 0.0 };
    }
    c[4] = sin[0].atan2(cos[0]);
    c[5] = sin[1].atan2(cos[1]);
    Some(c)
}

fn nearest(p: &Point, centers: &[[f64; 6]]) -> (usize, f64) {
    let mut best = (0, f64::INFINITY);
    for (k, c) in centers.iter().enumerate() {
        let d = dist(p, c);
        if d < best.1 {
            best = (k, d);
        }
    }
    best
}

fn kmeans_shapes(moving: &[(Shape, f64)], cfg: &FitConfig, rng: &mut ChaCha8Rng) -> Vec<Shape> {
    let pts = points(moving, cfg.heading_weight);
    let k = cfg.codes.min(pts.len());
    // k-means++ seeding: the straight shape first, then proportional to the distance to the nearest seed.
    let mut centers: Vec<[f64; 6]> = vec![feature(&Shape::STRAIGHT)];
    let mut d2: Vec<f64> = pts.iter().map(|p| dist(p, &centers[0])).collect();
    while centers.len() < k {
        let total: f64 = d2.iter().sum();
        if total <= 0.0 {
            break;
        }
        let mut r = rng.random::<f64>() * total;
        let mut pick = pts.len() - 1;
        for (i, &d) in d2.iter().enumerate() {
            if r < d {
                pick = i;
                break;
            }
            r -= d;
        }
        let c = pts[pick].x;
        centers.push(c);
        d2.par_iter_mut().zip(&pts).for_each(|(d, p)| *d = d.min(dist(p, &c)));
    }
    for _ in 0..cfg.iterations {
        let assign: Vec<usize> = pts.par_iter().map(|p| nearest(p, &centers).0).collect();
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); centers.len()];
        for (i, &a) in assign.iter().enumerate() {
            members[a].push(i);
        }
        let mut changed = false;
        for (c, m) in centers.iter_mut().zip(&members) {
            // An empty cluster keeps its center (it stays a valid, if unused, code).
            if let Some(mean) = weighted_mean(&pts, m.iter().copied()) {
                if mean != *c {
                    changed = true;
                    *c = mean;
                }
            }
        }
        if !changed {
            break;
        }
    }
    centers.iter().filter_map(to_shape).collect()
}

fn kdisk_shapes(moving: &[(Shape, f64)], cfg: &FitConfig, rng: &mut ChaCha8Rng) -> (Vec<Shape>, f64) {
    // Unweighted normalized features: the disk radius is in units of the segment length.
    let pts: Vec<Point> = moving.iter().map(|(s, _)| Point { x: feature(s), w: [1.0; 6] }).collect();
    let r2 = 6.0 * cfg.kdisk_tolerance * cfg.kdisk_tolerance;
    let mut remaining: Vec<usize> = (0..pts.len()).collect();
    let mut centers: Vec<[f64; 6]> = Vec::new();
    let mut covered = 0usize;
    let mut seed_feature = Some(feature(&Shape::STRAIGHT));
    while centers.len() < cfg.codes && !remaining.is_empty() {
        let seed = match seed_feature.take() {
            Some(f) => f,
            None => pts[remaining[rng.random_range(0..remaining.len())]].x,
        };
        let probe = Point { x: seed, w: [1.0; 6] };
        let (inside, outside): (Vec<usize>, Vec<usize>) =
            remaining.iter().partition(|&&i| dist(&probe, &pts[i].x) <= r2);
        if inside.is_empty() {
            continue; // the straight seed may cover nothing; random seeds always cover themselves
        }
        covered += inside.len();
        if let Some(mean) = weighted_mean(&pts, inside.iter().copied()) {
            centers.push(mean);
        }
        remaining = outside;
    }
    (centers.iter().filter_map(to_shape).collect(), covered as f64 / pts.len().max(1) as f64)
}

/// Drops shapes that duplicate an earlier one (so decoding stays injective), keeping the order.
fn dedupe(shapes: Vec<Shape>) -> Vec<Shape> {
    let mut out: Vec<Shape> = Vec::with_capacity(shapes.len());
    for s in shapes {
        let a = s.to_array();
        let dup = out.iter().any(|o| {
            o.to_array().iter().zip(&a).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) <= 10.0 * MIN_SHAPE_SEPARATION
        });
        if !dup {
            out.push(s);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Arcs of several speeds, yaw rates and accelerations.
    pub(crate) fn synthetic(n: usize, seed: u64) -> Vec<Trajectory> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let v0: f64 = rng.random_range(0.0..15.0);
                let a: f64 = rng.random_range(-2.0..2.0);
                let w: f64 = rng.random_range(-0.4..0.4);
                let mut pose = Pose2::IDENTITY;
                let mut v = v0;
                let mut poses = Vec::new();
                for step in 1..=40 {
                    v = (v + a * 0.1).max(0.0);
                    pose = pose.compose(Pose2::new(v * 0.1, 0.0, w * 0.1 * (v / 10.0).min(1.0)));
                    if step % 5 == 0 {
                        poses.push(pose);
                    }
                }
                Trajectory::new(poses, 0.5)
            })
            .collect()
    }

    fn small(design: ShapeDesign, binning: ScaleBinning) -> FitConfig {
        FitConfig { design, binning, scales: 32, codes: 64, iterations: 10, ..FitConfig::default() }
    }

    #[test]
    fn design_and_binning_names_parse() {
        assert_eq!("k-disk".parse::<ShapeDesign>(), Ok(ShapeDesign::KDisk));
        assert_eq!("log".parse::<ScaleBinning>(), Ok(ScaleBinning::Log));
        let e = "kmedoids".parse::<ShapeDesign>().unwrap_err();
        assert_eq!(e.to_string(), "unknown shape design \"kmedoids\" (kmeans, kdisk)");
        let e = "sqrt".parse::<ScaleBinning>().unwrap_err();
        assert_eq!(e, ParseChoiceError::ScaleBinning { found: "sqrt".into() });
        assert_eq!(e.to_string(), "unknown scale binning \"sqrt\" (log, linear, quantile)");
    }

    #[test]
    fn fitting_is_deterministic_and_seed_dependent() {
        let data = synthetic(300, 1);
        let cfg = small(ShapeDesign::KMeans, ScaleBinning::Quantile);
        let (a, ra) = fit(&data, &cfg).expect("fit");
        let (b, _) = fit(&data, &cfg).expect("fit");
        assert_eq!(a, b);
        assert_eq!(ra.segments, 1200);
        let (c, _) = fit(&data, &FitConfig { seed: 9, ..cfg }).expect("fit");
        assert_ne!(a.shapes(), c.shapes());
        assert_eq!(a.scales(), c.scales(), "scale levels do not depend on the seed");
    }

    #[test]
    fn every_design_reconstructs_its_training_data() {
        let data = synthetic(300, 2);
        let test = synthetic(100, 3);
        for design in [ShapeDesign::KMeans, ShapeDesign::KDisk] {
            for binning in [ScaleBinning::Log, ScaleBinning::Linear, ScaleBinning::Quantile] {
                let (cb, report) = fit(&data, &small(design, binning)).expect("fit");
                assert!(report.codes > 8 && report.codes <= 64, "{design:?} {report:?}");
                assert_eq!(cb.num_scales(), 32);
                assert_eq!(cb.scales()[0], 0.02);
                assert!(cb.scales().windows(2).all(|w| w[1] > w[0]));
                let mut ade = 0.0;
                for t in &test {
                    let (a, _) = cb.reconstruct(t).expect("valid").displacement_errors(t);
                    ade += a / test.len() as f64;
                }
                assert!(ade < 0.5, "{design:?} {binning:?}: mean ADE {ade}");
            }
        }
    }

    #[test]
    fn lloyd_max_levels_fit_clusters_of_values() {
        let values: Vec<f64> = (0..300).map(|i| [1.0, 5.0, 9.0][i % 3]).collect();
        let levels = lloyd_max(&values, 4, 0.02, 50);
        assert_eq!(levels[0], 0.02);
        for v in [1.0, 5.0, 9.0] {
            assert!(levels.iter().any(|l| (l - v).abs() < 1e-9), "{levels:?}");
        }
    }

    #[test]
    fn bad_inputs_are_refused() {
        assert_eq!(fit(&[], &FitConfig::default()).unwrap_err(), FitError::Empty);
        let mut data = synthetic(20, 4);
        data[3].poses.pop();
        assert!(matches!(fit(&data, &FitConfig::default()).unwrap_err(), FitError::Trajectory { index: 3, .. }));
        let cfg = FitConfig { scales: 1, ..FitConfig::default() };
        assert!(matches!(fit(&synthetic(20, 4), &cfg).unwrap_err(), FitError::Config(_)));
    }
}
