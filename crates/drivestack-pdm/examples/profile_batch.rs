//! Temporary profiling / bitwise-regression driver.
//! `profile_batch time [reps]` times batch scoring; `profile_batch dump FILE` writes the Debug form of every
//! result over many caches and proposals (diff two dumps to check bit-identity).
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
                    if k.abs() < 1e-9 { [s, 0.0, 0.0] } else { [h.sin() / k, (1.0 - h.cos()) / k, h] }
                })
                .collect()
        })
        .collect()
}

fn main() -> Result<(), drivestack_pdm::PdmError> {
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
        let mut names: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
        names.sort();
        for p in names {
            caches.push((p.display().to_string(), MetricCache::read(&p)?));
        }
        for (name, c) in &caches {
            let p = PreparedCache::new(c)?;
            writeln!(out, "== {name} pdm {:?} human {:?}", p.pdm_eval_v2(), p.human_scores()).unwrap();
            let mut all: Vec<Vec<[f64; 3]>> = vec![c.trajectory.clone()];
            all.extend(straight.iter().step_by(4).cloned());
            all.extend(curvy.iter().step_by(4).cloned());
            for hf in [true, false] {
                for (i, r) in p.score_v2_batch(&all, V2Options { human_filter: hf })?.iter().enumerate() {
                    writeln!(out, "{name} v2 hf={hf} {i} {r:?}").unwrap();
                }
            }
            if let Ok(v1) = p.score_v1_batch(&all) {
                for (i, r) in v1.iter().enumerate() {
                    writeln!(out, "{name} v1 {i} {r:?}").unwrap();
                }
            }
        }
        std::fs::write(&args[2], out).unwrap();
        return Ok(());
    }
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20);
    let p = PreparedCache::new(&cache)?;
    for (label, props) in [("straight", &straight), ("curved", &curvy)] {
        let t = std::time::Instant::now();
        let mut n = 0;
        for _ in 0..reps {
            n += p.score_v2_batch(props, V2Options { human_filter: true })?.len();
        }
        let el = t.elapsed().as_secs_f64();
        let t2 = std::time::Instant::now();
        for _ in 0..reps {
            for tr in props.iter() {
                std::hint::black_box(p.simulate(tr)?);
            }
        }
        let sim = t2.elapsed().as_secs_f64();
        println!("{label}: batch {:.1} us/proposal (wall), simulate {:.1} us", el * 1e6 / n as f64, sim * 1e6 / n as f64);
    }
    let t3 = std::time::Instant::now();
    for _ in 0..20 {
        std::hint::black_box(PreparedCache::new(&cache)?);
    }
    println!("prepare {:.3} ms", t3.elapsed().as_secs_f64() / 20.0 * 1e3);
    Ok(())
}
