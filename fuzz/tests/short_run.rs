//! The fuzzers in CI: every committed corpus input replays without a finding, and each target
//! runs a few seconds of fresh mutations without one.

use hemifarm_fuzz::{Target, files_in, fuzz, run_one, seeds};
use std::path::PathBuf;
use std::time::Duration;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[test]
fn the_committed_corpus_replays_clean() {
    for t in Target::ALL {
        let files = files_in(&root().join("fuzz/corpus").join(t.name()));
        assert!(!files.is_empty(), "fuzz/corpus/{} is empty", t.name());
        for f in files {
            let data = std::fs::read(&f).unwrap();
            if let Err(e) = run_one(t, &data) {
                panic!("{}: {e}", f.display());
            }
        }
    }
}

#[test]
fn a_short_fuzz_run_finds_nothing() {
    for t in Target::ALL {
        let seeds = seeds(&root(), t);
        // A different seed each day, so CI keeps exploring; printed to replay a failure.
        let seed = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs() / 86_400;
        let r = fuzz(t, &seeds, Duration::from_secs(3), seed, 1);
        eprintln!("{}: seed {seed}, {} inputs, {} outcome classes", t.name(), r.execs, r.outcomes);
        assert!(r.execs > seeds.len() as u64, "{}: no mutated input ran", t.name());
        if let Some(f) = r.findings.first() {
            let p = std::env::temp_dir().join(format!("hemifarm-fuzz-{}-finding", t.name()));
            std::fs::write(&p, &f.input).unwrap();
            panic!("{}: {} (input saved to {}; seed {seed})", t.name(), f.what, p.display());
        }
    }
}
