//! The `hemifarm` command line: one module per subcommand; `bench` and `bench-farm` run the
//! `hemifarm-bench` binary ([`external`]).

pub mod client;
pub mod compare;
pub mod external;
pub mod render;
pub mod serve;
pub mod status;
pub mod submit;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(name = "hemifarm", version, about = "A distributed render farm for the hemisphere-cache renderer")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Render one frame locally and write a linear EXR.
    Render(render::RenderCmd),
    /// Score an EXR against a reference: relMSE, RMSE, mean-luminance ratio.
    Compare(compare::CompareCmd),
    /// Speed against accuracy: render, time and score every method and peer; CSV, charts, report.
    Bench(external::PassThrough),
    /// Run the coordinator (HTTP API, worker endpoint, job store) with in-process workers.
    Serve(serve::ServeCmd),
    /// Submit a scene to a farm; optionally wait for it and download the EXR.
    Submit(submit::SubmitCmd),
    /// Show a farm's jobs, or one job.
    Status(status::StatusCmd),
    /// Benchmark the farm: loopback overhead against a local render, and the scheduler alone.
    BenchFarm(external::PassThrough),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Render(c) => render::run(c),
        Command::Compare(c) => compare::run(c),
        Command::Bench(c) => external::run("bench", c),
        Command::Serve(c) => serve::run(c),
        Command::Submit(c) => submit::run(c),
        Command::Status(c) => status::run(c),
        Command::BenchFarm(c) => external::run("bench-farm", c),
    }
}
