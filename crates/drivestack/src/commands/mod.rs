//! One module per verb.

pub mod bench;
pub mod benchmark;
pub mod dataset;
pub mod demo;
pub mod generate;
#[cfg(feature = "model")]
pub mod inspect;
pub mod navsim;
#[cfg(feature = "model")]
pub mod pipeline;
#[cfg(feature = "model")]
pub mod plan;
pub mod render;
pub mod render_camera;
pub mod score;
pub mod tokenizer;
#[cfg(feature = "model")]
pub mod train;

use crate::cli::{BenchCommand, Command, DatasetCommand, RenderCommand};
use anyhow::Result;
use std::process::ExitCode;

/// Runs a parsed command.
pub fn run(command: Command) -> Result<ExitCode> {
    match command {
        Command::Demo(a) => demo::run(&a),
        Command::Generate(a) => generate::run(&a),
        Command::Dataset(DatasetCommand::Check { dir, json }) => dataset::check(&dir, json),
        Command::Dataset(DatasetCommand::Stats { dir, json }) => dataset::stats(&dir, json),
        Command::Render(RenderCommand::Bev(a)) => render::bev(&a),
        Command::Render(RenderCommand::Camera(a)) => render_camera::camera(&a),
        Command::Bench(BenchCommand::Render(a)) => render_camera::bench(&a),
        Command::Bench(BenchCommand::Generate(a)) => bench::generate(&a),
        Command::Bench(BenchCommand::Score(a)) => score::bench(&a),
        Command::Score(a) => score::run(&a),
        Command::Benchmark(a) => benchmark::run(&a),
        Command::Tokenizer(c) => tokenizer::run(&c),
        Command::Navsim(c) => navsim::run(&c),
        #[cfg(feature = "model")]
        Command::Train(c) => train::run(&c),
        #[cfg(feature = "model")]
        Command::Eval(a) => train::eval(&a),
        #[cfg(feature = "model")]
        Command::Plan(a) => plan::run(&a),
        #[cfg(feature = "model")]
        Command::Inspect(c) => inspect::run(&c),
        #[cfg(feature = "model")]
        Command::Bench(BenchCommand::Model(a)) => inspect::bench_model(&a),
        #[cfg(feature = "model")]
        Command::Bench(BenchCommand::Actor(a)) => inspect::bench_actor(&a),
        #[cfg(feature = "model")]
        Command::Bench(BenchCommand::Plan(a)) => inspect::bench_plan(&a),
        #[cfg(feature = "model")]
        Command::Bench(BenchCommand::Train(a)) => train::bench(&a),
    }
}
