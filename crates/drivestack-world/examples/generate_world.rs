//! Generates a world and prints its size, the time it took, its summary statistics and its safety counters:
//! `cargo run --release -p drivestack-world --example generate_world -- [LOGS] [SEED] [CONFIG.toml]`.

use drivestack_world::{generate_world, summarize, WorldConfig};
use std::time::Instant;

fn main() {
    let mut args = std::env::args().skip(1);
    let logs: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(10);
    let seed: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(1);
    let cfg = match args.next() {
        Some(path) => {
            let parsed = std::fs::read_to_string(&path)
                .map_err(|e| e.to_string())
                .and_then(|text| WorldConfig::from_toml(&text).map_err(|e| e.to_string()));
            match parsed {
                Ok(c) => c,
                Err(e) => {
                    eprintln!("error: {path}: {e}");
                    std::process::exit(2);
                }
            }
        }
        None => WorldConfig::default(),
    };
    let start = Instant::now();
    let world = match generate_world(&cfg, seed, logs, |_| {}) {
        Ok(w) => w,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let secs = start.elapsed().as_secs_f64();
    let scenes = world.scenes().count();
    println!(
        "{logs} logs, {scenes} scenes in {secs:.2} s on {} threads ({:.0} scenes/s)",
        rayon::current_num_threads(),
        scenes as f64 / secs
    );
    println!("{}", summarize(world.scenes()));
    println!("violations: {:?}", world.violations());
}
