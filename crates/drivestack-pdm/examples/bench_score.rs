//! Prints the scorer's benchmark figures: `cargo run --release -p drivestack-pdm --example bench_score`.
fn main() -> Result<(), drivestack_pdm::PdmError> {
    for f in drivestack_pdm::bench::bench_cases(2.0)? {
        println!("{:<28} {:>12.3} {}", f.name, f.value, f.unit);
    }
    Ok(())
}
