//! Compares codebook designs and sizes by reconstruction ADE / FDE on a dataset's test split (fitted on its
//! train split). Prints a Markdown table (the README's comparison).
//!
//! `cargo run --release -p drivestack-tokenizer --example compare_codebooks -- DATASET_DIR [DESIGN:BINNING:N:K[:KDISK_TOL] ...]`

use drivestack_scene::dataset::Dataset;
use drivestack_tokenizer::data::expert_trajectories;
use drivestack_tokenizer::eval::reconstruction_stats;
use drivestack_tokenizer::{fit, FitConfig};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = args.next().ok_or("usage: compare_codebooks DATASET_DIR [DESIGN:BINNING:N:K[:KDISK_TOL] ...]")?;
    let mut configs: Vec<String> = args.collect();
    if configs.is_empty() {
        configs = [
            "kmeans:quantile:32:128",
            "kmeans:quantile:64:256",
            "kmeans:quantile:128:512",
            "kmeans:log:128:512",
            "kmeans:linear:128:512",
            "kdisk:quantile:64:256",
            "kdisk:quantile:128:512",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
    }
    let ds = Dataset::open(&dir)?;
    let train: Vec<_> = expert_trajectories(&ds, Some("train"))?.into_iter().map(|(_, t)| t).collect();
    let test: Vec<_> = expert_trajectories(&ds, Some("test"))?.into_iter().map(|(_, t)| t).collect();
    println!("train {} trajectories, test {}", train.len(), test.len());
    println!(
        "| design | scales | N | K | codes | test ADE (m) | test FDE (m) | ADE p95 | FDE max | train ADE | fit s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for c in configs {
        let p: Vec<&str> = c.split(':').collect();
        if p.len() != 4 && p.len() != 5 {
            return Err(format!("bad config {c:?}").into());
        }
        let cfg = FitConfig {
            design: p[0].parse()?,
            binning: p[1].parse()?,
            scales: p[2].parse()?,
            codes: p[3].parse()?,
            kdisk_tolerance: p.get(4).map(|t| t.parse()).transpose()?.unwrap_or(FitConfig::default().kdisk_tolerance),
            ..FitConfig::default()
        };
        let t0 = Instant::now();
        let (cb, report) = fit(&train, &cfg)?;
        let secs = t0.elapsed().as_secs_f64();
        let te = reconstruction_stats(&cb, &test)?;
        let tr = reconstruction_stats(&cb, &train)?;
        println!(
            "| {}{} | {} | {} | {} | {} | {:.4} | {:.4} | {:.4} | {:.3} | {:.4} | {:.1} |",
            p[0],
            p.get(4).map(|t| format!(" (tol {t})")).unwrap_or_default(),
            p[1],
            cfg.scales,
            cfg.codes,
            report.codes,
            te.ade,
            te.fde,
            te.ade_p95,
            te.fde_max,
            tr.ade,
            secs
        );
    }
    Ok(())
}
