//! `hemifarm`: the render farm's one binary.
//!
//! # Layout
//! - `render`: one frame on this machine ([`render_cmd`]).
//! - `serve`, `submit`, `status`: the coordinator and its client (the farm).
//! - `bench`: speed against accuracy.
//!
//! The renderer itself lives in the `worker` crate; this binary schedules, stores and serves.

mod bench;
mod compare_cmd;
mod render_args;
mod render_cmd;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(name = "hemifarm", version, about = "A distributed render farm for the hemisphere-cache renderer")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Render one frame locally and write a linear EXR.
    Render(render_cmd::RenderCmd),
    /// Score an EXR against a reference: relMSE, RMSE, mean-luminance ratio.
    Compare(compare_cmd::CompareCmd),
    /// Speed against accuracy: render, time and score every method and peer; CSV, charts, report.
    Bench(bench::BenchCmd),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Render(c) => render_cmd::run(c),
        Command::Compare(c) => compare_cmd::run(c),
        Command::Bench(c) => bench::run(c),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
