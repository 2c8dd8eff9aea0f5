//! `hemifarm bench-farm`: what the farm costs and how far its scheduler goes.
//!
//! - [`loopback`]: the farm (embedded, or remote worker processes over loopback) against
//!   `hemifarm render` on the same machine, at one size or a sweep; [`loopback_run`]: one run.
//! - [`scheduler`]: the real scheduler, store and stitching with in-process fake workers.
//! - [`frames`]: frame-major order, per-frame locality and chunked dispatch on a 48-frame job.
//! - [`api_load`]: the HTTP API with a deep queue.
//! - [`procs`]: the binaries beside this one, loopback ports, a child killed when dropped.

pub mod api_load;
pub mod frames;
pub mod loopback;
pub mod loopback_run;
pub mod procs;
pub mod scheduler;

use anyhow::Result;
use clap::{Args, Subcommand};

#[derive(Args, Debug)]
pub struct BenchFarmCmd {
    #[command(subcommand)]
    pub which: Which,
}

#[derive(Subcommand, Debug)]
pub enum Which {
    /// Farm over loopback vs `hemifarm render`.
    Loopback(loopback::LoopbackArgs),
    /// The scheduler, store and stitching with in-process fake workers.
    Scheduler(scheduler::SchedulerArgs),
    /// The HTTP API with a deep queue: submissions/s, status and list latency, memory.
    Api(api_load::ApiArgs),
    /// Locality against frame-major dispatch on a job of many frames, really rendered.
    Frames(frames::FramesArgs),
}

pub fn run(cmd: BenchFarmCmd) -> Result<()> {
    match cmd.which {
        Which::Loopback(a) => loopback::loopback(a),
        Which::Scheduler(a) => scheduler::scheduler(a),
        Which::Api(a) => api_load::api(a),
        Which::Frames(a) => frames::frames(a),
    }
}
