//! `drivestack`: the command line of DriveStack. It parses arguments, shows progress and prints results; the
//! logic lives in the library crates.

mod bench;
mod cli;
mod commands;
// The demo pipeline's report and curves (it needs the model).
#[cfg(feature = "model")]
mod plot;
#[cfg(feature = "model")]
mod report;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = cli::Cli::parse();
    let filter = match cli.verbose {
        0 => "warn",
        1 => "info",
        2 => "debug",
        _ => "trace",
    };
    let env = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(filter));
    tracing_subscriber::fmt().with_env_filter(env).with_writer(std::io::stderr).init();
    match commands::run(cli.command) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
