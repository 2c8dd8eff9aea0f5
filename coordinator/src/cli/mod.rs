//! The `hemifarm` command line: one module per subcommand; `bench` and `bench-farm` run the
//! `hemifarm-bench` binary ([`external`]).

pub mod certs;
pub mod client;
pub mod compare;
pub mod control;
pub mod external;
pub mod first_token;
pub mod private_file;
pub mod render;
pub mod serve;
pub mod status;
pub mod submit;
pub mod token;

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
    /// Make a private CA and the coordinator's and a worker's certificates for TLS.
    Certs(certs::CertsCmd),
    /// A farm's API users: create, list and revoke named tokens with roles (admins only).
    Token(token::TokenCmd),
    /// Pause a job: leased tiles finish, no new ones (its owner or an admin).
    Pause(control::JobCmd),
    /// Resume a paused job.
    Resume(control::JobCmd),
    /// Render one frame of a job again.
    Requeue(control::RequeueCmd),
    /// Drain a worker: it finishes its tiles and takes no new ones (an admin).
    Drain(control::WorkerCmd),
    /// End a worker's drain.
    Undrain(control::WorkerCmd),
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
        Command::Certs(c) => certs::run(c),
        Command::Token(c) => token::run(c),
        Command::Pause(c) => control::job(c, "pause"),
        Command::Resume(c) => control::job(c, "resume"),
        Command::Requeue(c) => control::requeue(c),
        Command::Drain(c) => control::worker(c, "drain"),
        Command::Undrain(c) => control::worker(c, "undrain"),
    }
}
