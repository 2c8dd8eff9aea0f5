//! `hemifarm`: the render farm's one binary. Every subcommand lives in
//! [`hemifarm_coordinator::cli`]; this file only parses and reports the outcome.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = hemifarm_coordinator::cli::Cli::parse();
    match hemifarm_coordinator::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
