//! `hemifarm-bench`: the benchmarks' binary; `hemifarm bench` and `hemifarm bench-farm` run it.

use clap::Parser;

fn main() -> std::process::ExitCode {
    match hemifarm_bench::main_with(hemifarm_bench::Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
