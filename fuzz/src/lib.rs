//! Mutational fuzzing of the three decoders that take bytes from the network: the glTF loader
//! (`Scene::from_gltf_slice`, then one tiny tile rendered from what it accepts), the settings
//! parser (JSON → `RenderSettings` → `validate`) and the tile decoder (`wire::decode_film`).
//!
//! cargo-fuzz needs a nightly compiler; this runs on stable. It is not coverage-guided: the
//! feedback is the *outcome* — which error (digits stripped) or which kind of success an input
//! produced — and an input with a new outcome joins the working corpus, so mutation moves past
//! one check to the next. Mutations are byte-level (flips, interesting integers, cut, splice,
//! repeat) and, for JSON inputs, structural (replace a number by an edge value, drop a key,
//! duplicate an array element, swap a subtree from another corpus file).
//!
//! A finding is a panic, or an input taking longer than [`SLOW`]; both are saved to a
//! directory with the target's name so they can be replayed (`hemifarm-fuzz replay FILE`).

pub mod mutate;
pub mod targets;

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// An input taking more CPU time than this is a finding (the loader's limits are meant to keep
/// every input far below it).
pub const SLOW: Duration = Duration::from_secs(5);

/// Largest input the mutator produces, in bytes.
pub const MAX_INPUT: usize = 256 * 1024;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    Gltf,
    Settings,
    Tile,
}

impl Target {
    pub const ALL: [Target; 3] = [Target::Gltf, Target::Settings, Target::Tile];

    pub fn name(self) -> &'static str {
        match self {
            Target::Gltf => "gltf",
            Target::Settings => "settings",
            Target::Tile => "tile",
        }
    }

    pub fn parse(s: &str) -> Option<Target> {
        Target::ALL.into_iter().find(|t| t.name() == s)
    }

    /// Runs one input; returns its outcome class (the feedback), or panics on a bug.
    pub fn run(self, data: &[u8]) -> String {
        match self {
            Target::Gltf => targets::gltf(data),
            Target::Settings => targets::settings(data),
            Target::Tile => targets::tile(data),
        }
    }

    /// Whether inputs are JSON (structural mutations apply).
    fn json(self) -> bool {
        !matches!(self, Target::Tile)
    }
}

/// A finding: the input, and what happened.
#[derive(Debug)]
pub struct Finding {
    pub input: Vec<u8>,
    pub what: String,
}

/// Runs `data` on `target`, catching a panic as a finding.
pub fn run_one(target: Target, data: &[u8]) -> Result<String, String> {
    quiet_panics_in_targets();
    let t = Cpu::now();
    IN_TARGET.with(|f| f.set(true));
    let r = std::panic::catch_unwind(|| target.run(data));
    IN_TARGET.with(|f| f.set(false));
    let took = t.elapsed();
    match r {
        Ok(_) if took > SLOW => Err(format!("slow: {took:.1?} of CPU time (more than {SLOW:?})")),
        Ok(outcome) => Ok(outcome),
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "non-string panic".into());
            Err(format!("panic: {msg}"))
        }
    }
}

/// This thread's CPU time where Linux reports it (`/proc/thread-self/schedstat`, nanoseconds on
/// the CPU), else wall-clock time. A fuzzer niced on a busy machine waits seconds for the CPU;
/// only the time an input spends running says it is slow.
struct Cpu {
    wall: Instant,
    cpu: Option<u64>,
}

impl Cpu {
    fn read() -> Option<u64> {
        std::fs::read_to_string("/proc/thread-self/schedstat").ok()?.split_whitespace().next()?.parse().ok()
    }

    fn now() -> Cpu {
        Cpu { wall: Instant::now(), cpu: Cpu::read() }
    }

    fn elapsed(&self) -> Duration {
        match (self.cpu, Cpu::read()) {
            (Some(a), Some(b)) => Duration::from_nanos(b.saturating_sub(a)),
            _ => self.wall.elapsed(),
        }
    }
}

thread_local! {
    static IN_TARGET: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// A caught panic of a target is a finding, reported once by the caller; the default hook would
/// print it (and a backtrace) for every one. Panics anywhere else still print as usual.
fn quiet_panics_in_targets() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !IN_TARGET.with(|f| f.get()) {
                default(info);
            }
        }));
    });
}

/// Files of a directory, sorted by name (missing directory: none).
pub fn files_in(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> =
        std::fs::read_dir(dir).map(|rd| rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_file()).collect()).unwrap_or_default();
    v.sort();
    v
}

/// Totals of one fuzzing run.
#[derive(Debug, Default)]
pub struct Report {
    pub execs: u64,
    pub outcomes: usize,
    pub corpus: usize,
    pub findings: Vec<Finding>,
    pub new_inputs: Vec<Vec<u8>>,
}

/// Fuzzes `target` from `seeds` for `duration` (deterministic for a given `seed` and machine
/// speed only in the inputs tried, not in how many). Stops early after `max_findings`.
pub fn fuzz(target: Target, seeds: &[Vec<u8>], duration: Duration, seed: u64, max_findings: usize) -> Report {
    let mut rng = mutate::Rng::new(seed);
    let mut corpus: Vec<Vec<u8>> = Vec::new();
    let mut seen: HashSet<String> = HashSet::new();
    let mut report = Report::default();
    let mut record = |input: Vec<u8>, res: Result<String, String>, corpus: &mut Vec<Vec<u8>>, report: &mut Report, is_seed: bool| {
        report.execs += 1;
        match res {
            Ok(outcome) => {
                if seen.insert(outcome) {
                    if !is_seed {
                        report.new_inputs.push(input.clone());
                    }
                    corpus.push(input);
                } else if is_seed {
                    corpus.push(input);
                }
            }
            Err(what) => report.findings.push(Finding { input, what }),
        }
    };
    for s in seeds {
        let r = run_one(target, s);
        record(s.clone(), r, &mut corpus, &mut report, true);
    }
    if corpus.is_empty() {
        corpus.push(b"{}".to_vec());
    }
    let start = Instant::now();
    while start.elapsed() < duration && report.findings.len() < max_findings {
        let base = &corpus[rng.below(corpus.len())];
        let other = &corpus[rng.below(corpus.len())];
        let input = mutate::mutate(&mut rng, base, other, target.json());
        let r = run_one(target, &input);
        record(input, r, &mut corpus, &mut report, false);
    }
    report.outcomes = seen.len();
    report.corpus = corpus.len();
    report
}

/// The seed inputs of a target: its committed corpus, plus for glTF the repository's scenes.
pub fn seeds(root: &Path, target: Target) -> Vec<Vec<u8>> {
    let mut files = files_in(&root.join("fuzz/corpus").join(target.name()));
    if target == Target::Gltf {
        files.extend(files_in(&root.join("tests/scenes")).into_iter().filter(|p| p.extension().is_some_and(|e| e == "gltf")));
        files.extend(files_in(&root.join("tests/scenes/blender")));
    }
    files.iter().filter_map(|p| std::fs::read(p).ok()).collect()
}

/// A stable short name for an input (FNV-1a), for file names.
pub fn digest(data: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in data {
        h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}
