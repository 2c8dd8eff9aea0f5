//! `hemifarm`: the render farm's one binary.
//!
//! # Layout
//! - `render` ([`render_cmd`]), `compare` ([`compare_cmd`]): one frame on this machine.
//! - `serve` ([`serve_cmd`]): the coordinator — [`api`] (HTTP), [`grpc`] (workers),
//!   [`scheduler`] and [`lease`] (who renders what), [`store`] (SQLite + files),
//!   [`stitch`] (tiles → EXR), [`job`] (a job's state and status JSON), [`farm`] (all of it
//!   opened from a data dir).
//! - `submit` ([`submit_cmd`]), `status` ([`status_cmd`]): the client ([`client`]).
//! - `bench` ([`bench`]): speed against accuracy of the methods.
//! - `bench-farm` ([`bench_farm_cmd`]): the farm's overhead and the scheduler's throughput.
//! - `bench` ([`bench`]): speed against accuracy, every method and peer on the same scenes.
//!
//! The renderer itself lives in the `worker` crate; this binary schedules, stores and serves.

mod api;
mod bench;
mod bench_farm_cmd;
mod client;
mod compare_cmd;
mod dashboard;
mod farm;
mod grpc;
mod job;
mod lease;
mod metrics;
mod openapi;
mod ops_routes;
#[cfg(test)]
mod ops_tests;
mod render_args;
mod render_cmd;
mod scheduler;
mod serve_cmd;
mod status_cmd;
mod stitch;
mod store;
mod submit_cmd;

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
    /// Run the coordinator (HTTP API, worker endpoint, job store) with in-process workers.
    Serve(serve_cmd::ServeCmd),
    /// Submit a scene to a farm; optionally wait for it and download the EXR.
    Submit(submit_cmd::SubmitCmd),
    /// Show a farm's jobs, or one job.
    Status(status_cmd::StatusCmd),
    /// Benchmark the farm: loopback overhead against a local render, and the scheduler alone.
    BenchFarm(bench_farm_cmd::BenchFarmCmd),
}

/// Logs to stderr; `RUST_LOG` overrides the default level (info).
pub fn init_logging() {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .try_init();
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Render(c) => render_cmd::run(c),
        Command::Compare(c) => compare_cmd::run(c),
        Command::Bench(c) => bench::run(c),
        Command::Serve(c) => serve_cmd::run(c),
        Command::Submit(c) => submit_cmd::run(c),
        Command::Status(c) => status_cmd::run(c),
        Command::BenchFarm(c) => bench_farm_cmd::run(c),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
