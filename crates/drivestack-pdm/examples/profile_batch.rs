//! Profiling and bit-identity driver for scorer optimisations (not a benchmark of record: that is
//! `bench_score`).
//!
//! - `profile_batch time [reps]`: wall and process CPU time per proposal of batch scoring on the bench cache,
//!   for straight and for curved proposals (run with `RAYON_NUM_THREADS=1` under a profiler);
//! - `profile_batch dump FILE`: the `Debug` form of every v2 (filter on / off) and v1 result of 129 proposals
//!   on the bench cache and on every reference scenario. An optimisation that keeps the results exact leaves
//!   the dump byte-identical (compare checksums before and after).
use drivestack_pdm::{bench, MetricCache, PreparedCache, V2Options};

fn curved(n: usize) -> Vec<Vec<[f64; 3]>> {
    (0..n)
        .map(|i| {
            let v = 1.0 + 13.0 * ((i * 37) % 101) as f64 / 100.0;
            let k = -0.08 + 0.16 * ((i * 53) % 97) as f64 / 96.0;
            (1..=8)
                .map(|j| {
                    let s = v * j as f64 * 0.5;
                    let h = k * s;
                    if k.abs() < 1e-9 {
                        [s, 0.0, 0.0]
                    } else {
                        [h.sin() / k, (1.0 - h.cos()) / k, h]
                    }
                })
                .collect()
        })
        .collect()
}

/// Process CPU time (user + system, all threads) in seconds, from /proc (Linux; 0 elsewhere).
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<f64> = rest.split_whitespace().map(|x| x.parse().unwrap_or(0.0)).collect();
    if f.len() > 13 {
        (f[11] + f[12]) / 100.0
    } else {
        0.0
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let mode = args.get(1).map(String::as_str).unwrap_or("time");
    let cache = bench::bench_cache();
    let straight = bench::bench_proposals(256);
    let curvy = curved(256);
    if mode == "dump" {
        use std::fmt::Write;
        let mut out = String::new();
        let mut caches = vec![("bench".to_string(), cache.clone())];
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/reference/scenarios");
        let mut names: Vec<std::path::PathBuf> =
            std::fs::read_dir(dir)?.map(|e| e.map(|e| e.path())).collect::<Result<_, _>>()?;
        names.sort();
        for p in names {
            let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            caches.push((name, MetricCache::read(&p)?));
        }
        for (name, c) in &caches {
            let p = PreparedCache::new(c)?;
            writeln!(out, "== {name} pdm {:?} human {:?}", p.pdm_eval_v2(), p.human_scores())?;
            let mut all: Vec<Vec<[f64; 3]>> = vec![c.trajectory.clone()];
            all.extend(straight.iter().step_by(4).cloned());
            all.extend(curvy.iter().step_by(4).cloned());
            for hf in [true, false] {
                for (i, r) in p.score_v2_batch(&all, V2Options { human_filter: hf })?.iter().enumerate() {
                    writeln!(out, "{name} v2 hf={hf} {i} {r:?}")?;
                }
            }
            if let Ok(v1) = p.score_v1_batch(&all) {
                for (i, r) in v1.iter().enumerate() {
                    writeln!(out, "{name} v1 {i} {r:?}")?;
                }
            }
        }
        let path = args.get(2).ok_or("usage: profile_batch dump FILE")?;
        std::fs::write(path, out)?;
        return Ok(());
    }
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20);
    let p = PreparedCache::new(&cache)?;
    for (label, props) in [("straight", &straight), ("curved", &curvy)] {
        let t = std::time::Instant::now();
        let c0 = cpu_s();
        let mut n = 0;
        for _ in 0..reps {
            n += p.score_v2_batch(props, V2Options { human_filter: true })?.len();
        }
        let el = t.elapsed().as_secs_f64();
        let cpu = cpu_s() - c0;
        let t2 = std::time::Instant::now();
        for _ in 0..reps {
            for tr in props.iter() {
                std::hint::black_box(p.simulate(tr)?);
            }
        }
        let sim = t2.elapsed().as_secs_f64();
        println!(
            "{label}: batch {:.1} us/proposal wall, {:.1} us cpu; simulate {:.1} us wall",
            el * 1e6 / n as f64,
            cpu * 1e6 / n as f64,
            sim * 1e6 / n as f64
        );
    }
    let t3 = std::time::Instant::now();
    for _ in 0..20 {
        std::hint::black_box(PreparedCache::new(&cache)?);
    }
    println!("prepare {:.3} ms", t3.elapsed().as_secs_f64() / 20.0 * 1e3);
    Ok(())
}
