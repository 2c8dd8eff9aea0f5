//! `hemifarm-bench`: the project's measurements, apart from the farm it measures, so the
//! `hemifarm` and `hemifarm-worker` binaries carry no chart library and no FLIP build.
//!
//! `hemifarm bench …` and `hemifarm bench-farm …` run the `hemifarm-bench` binary beside
//! `hemifarm` with the same arguments (`hemifarm_coordinator::cli::external`); it can also be
//! run directly: `hemifarm-bench bench --quick`.
//!
//! # Layout
//! `hemifarm bench`: speed against accuracy, every method and its peers on the same scenes.
//! One invocation plans a list of renders (scene × method × setting × budget), renders each in
//! this process, times it, scores it against a reference, and writes a CSV row per run. Peers
//! (Mitsuba and Cycles in the same run via our scripts, or a peer CSV) and the traversal
//! benchmark run in the same process, so every speed claim is a ratio measured side by side.
//! - [`cmd`]: its flags; [`run`]: the stages in order; [`stages`]: what each stage did.
//! - [`plan`]: which runs, with which settings (default set and `--quick`).
//! - [`runner`]: renders one planned run and scores it; finds or renders references.
//! - [`score`]: metrics glue — relMSE/RMSE/luminance (the renderer's), FLIP, seam bands, CSV rows.
//! - [`peers`]: peer CSVs and the same-run Mitsuba and Cycles scripts.
//! - [`traversal`]: the renderer's BVH queries against bare obvhs on the same rays.
//! - [`production`]: generated 1M/5M-triangle textured scenes: load + BVH time (and the
//!   build's steps), memory per triangle and texel, peak RSS, traversal against bare obvhs.
//! - [`charts`]: plotters SVG and PNG charts; [`csvfile`]: the CSV files, through `csv` + serde.
//! - [`hd`]: `--only-hd`, 1280×720 final frames against cached Mitsuba references.
//! - [`time_limits`]: `--only-time-limits`, whether `time_limit` frames end within 1.1× the limit.
//! - [`consistency`]: `--only-consistency`, N hemicache passes against a long path mean.
//! - [`flicker`]: `--only-flicker`, how much each integrator flickers on the animated scenes.
//! - [`procfs`]: memory and CPU seconds of a process, from `/proc`.
//! - [`readings`]: values read off a log-log curve (error at a time, time to an error).
//! - [`report`]: `BENCHMARKS.md`, every number from this run's rows.
//! - [`goals`]: the denoised methods against Cycles + OIDN: time to each relMSE target, 8×8
//!   error at equal time, mean luminance (issue 14's goals table); [`goals_hemicache`]: the
//!   hemicache against Mitsuba (issue 10's).
//!
//! `hemifarm bench-farm`: [`farm`] (the farm over loopback, the scheduler with fake workers,
//! many frames with locality, the HTTP API with a deep queue); it drives the coordinator's
//! library, which is why this crate depends on it (and not the other way round).
//!
//! Not here: correctness tests (those live in `render`, `coordinator` and `tests`).

pub mod charts;
pub mod cmd;
pub mod consistency;
pub mod csvfile;
pub mod farm;
pub mod flicker;
pub mod goals;
pub mod goals_hemicache;
pub mod hd;
pub mod peers;
pub mod plan;
pub mod procfs;
pub mod production;
pub mod readings;
pub mod report;
pub mod run;
pub mod runner;
pub mod score;
pub mod size;
pub mod stages;
pub mod time_limits;
pub mod traversal;

use clap::{Parser, Subcommand};

/// The `hemifarm-bench` command line: the subcommands keep their `hemifarm` names, so
/// `hemifarm bench ARGS` runs `hemifarm-bench bench ARGS` unchanged.
#[derive(Parser, Debug)]
#[command(name = "hemifarm-bench", version, about = "hemifarm's benchmarks: speed against accuracy, and the farm")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Speed against accuracy: render, time and score every method and peer; CSV, charts, report.
    Bench(cmd::BenchCmd),
    /// Benchmark the farm: loopback overhead against a local render, and the scheduler alone.
    BenchFarm(farm::BenchFarmCmd),
}

pub fn main_with(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Bench(c) => run::run(c),
        Command::BenchFarm(c) => farm::run(c),
    }
}
