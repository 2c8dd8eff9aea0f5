//! `hemifarm-fuzz`: runs a fuzz target for a while, or replays inputs.
//!
//!   hemifarm-fuzz run gltf --seconds 600 [--seed N] [--save]   # from the repository root
//!   hemifarm-fuzz replay gltf FILE...
//!
//! `--save` adds the 40 smallest inputs with a new outcome to `fuzz/corpus/TARGET/`; findings
//! (panics, slow inputs) are written to `fuzz/findings/TARGET-DIGEST` and make the exit status 1.

use hemifarm_fuzz::{Target, digest, fuzz, run_one, seeds};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Inputs saved to the committed corpus must be at most this large.
const SAVE_MAX: usize = 16 * 1024;
/// At most this many inputs are added to the corpus per run.
const SAVE_COUNT: usize = 40;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: hemifarm-fuzz run TARGET [--seconds N] [--seed N] [--save] | replay TARGET FILE... (TARGET: gltf, settings, tile)";
    let (Some(cmd), Some(target)) = (args.first(), args.get(1).and_then(|t| Target::parse(t))) else {
        eprintln!("{usage}");
        return ExitCode::from(2);
    };
    let root = PathBuf::from(".");
    match cmd.as_str() {
        "run" => {
            let opt = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).and_then(|v| v.parse::<u64>().ok());
            let seconds = opt("--seconds").unwrap_or(60);
            let seed = opt("--seed").unwrap_or(1);
            let save = args.iter().any(|a| a == "--save");
            let seeds = seeds(&root, target);
            if seeds.is_empty() {
                eprintln!("no seeds found: run from the repository root (fuzz/corpus/{}/)", target.name());
                return ExitCode::from(2);
            }
            let r = fuzz(target, &seeds, Duration::from_secs(seconds), seed, 20);
            if save {
                let dir = root.join("fuzz/corpus").join(target.name());
                std::fs::create_dir_all(&dir).unwrap();
                // The smallest few: the committed corpus stays small enough to replay in CI.
                let mut small: Vec<&Vec<u8>> = r.new_inputs.iter().filter(|i| i.len() <= SAVE_MAX).collect();
                small.sort_by_key(|i| i.len());
                for input in small.into_iter().take(SAVE_COUNT) {
                    std::fs::write(dir.join(digest(input)), input).unwrap();
                }
            }
            if !r.findings.is_empty() {
                let dir = root.join("fuzz/findings");
                std::fs::create_dir_all(&dir).unwrap();
                for f in &r.findings {
                    let p = dir.join(format!("{}-{}", target.name(), digest(&f.input)));
                    std::fs::write(&p, &f.input).unwrap();
                    println!("FINDING {}: {}", p.display(), f.what);
                }
            }
            println!(
                "{}: {seconds} s, seed {seed}: {} inputs, {} outcome classes, corpus {} ({} new), {} findings",
                target.name(),
                r.execs,
                r.outcomes,
                r.corpus,
                r.new_inputs.len(),
                r.findings.len()
            );
            if r.findings.is_empty() { ExitCode::SUCCESS } else { ExitCode::FAILURE }
        }
        "replay" => {
            let mut bad = 0;
            for f in &args[2..] {
                let data = std::fs::read(f).unwrap_or_else(|e| panic!("{f}: {e}"));
                match run_one(target, &data) {
                    Ok(o) => println!("{f}: {o}"),
                    Err(e) => {
                        bad += 1;
                        println!("{f}: FINDING {e}");
                    }
                }
            }
            if bad == 0 { ExitCode::SUCCESS } else { ExitCode::FAILURE }
        }
        _ => {
            eprintln!("{usage}");
            ExitCode::from(2)
        }
    }
}
