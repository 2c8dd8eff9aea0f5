//! `hemifarm bench`'s flags.

use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct BenchCmd {
    /// A small set that finishes in under a minute (CI): tiny images, two points per sweep.
    #[arg(long)]
    pub quick: bool,
    /// Output folder: runs.csv, peers.csv, traversal.csv, charts (SVG and PNG), stages.json.
    #[arg(long, default_value = "bench-out")]
    pub out: PathBuf,
    /// Where to write the Markdown report (default: OUT/BENCHMARKS.md). Chart links are relative to it.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Scenes for the speed/accuracy curves (names in --scene-dir, comma separated).
    #[arg(long, value_delimiter = ',')]
    pub scenes: Option<Vec<String>>,
    /// Folder of the scenes.
    #[arg(long, default_value = "tests/scenes")]
    pub scene_dir: PathBuf,
    /// Folder of reference EXRs (<scene>.exr); scenes without one are scored against our own
    /// high-spp path render, cached in OUT/refs.
    #[arg(long, default_value = "tests/ref")]
    pub ref_dir: PathBuf,
    /// Samples per pixel of our own reference where no EXR is given.
    #[arg(long)]
    pub own_ref_spp: Option<u32>,
    /// Peer curves in the eval kit's format (repeatable).
    #[arg(long = "peer-csv")]
    pub peer_csv: Vec<PathBuf>,
    /// A Python with Mitsuba 3 (e.g. /opt/evalenv/bin/python): time Mitsuba in this same run
    /// with tools/eval/peer_mitsuba.py.
    #[arg(long)]
    pub mitsuba_python: Option<PathBuf>,
    /// A Python with Blender as a module (pip `bpy`, e.g. /opt/bpyenv/bin/python): time Cycles,
    /// plain and + OIDN, in this same run with tools/eval/peer_cycles.py. Without bpy the bench
    /// says "Cycles not run: bpy missing" and goes on.
    #[arg(long)]
    pub cycles_python: Option<PathBuf>,
    /// Mitsuba's spp for the same-run curves (default 4,16,64; 1,4 with --quick). Its curve must
    /// go as low as the targets you read off it: 256 or 1024 for relMSE 0.001.
    #[arg(long, value_delimiter = ',')]
    pub mitsuba_spp: Option<Vec<u32>>,
    /// Only the speed/accuracy curves and their peers, each timed once: no paper comparison,
    /// sweeps, traversal or production stages (the short same-run comparison of docs/DENOISE.md).
    #[arg(long)]
    pub curves_only: bool,
    /// A farm benchmark CSV (workers, seconds) to chart wall time and efficiency against workers.
    #[arg(long)]
    pub farm_csv: Option<PathBuf>,
    /// Render threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Run only the production-sized scenes stage (1M and 5M triangles; 20k with --quick):
    /// OUT/production.csv and OUT/production.md.
    #[arg(long)]
    pub only_production: bool,
    /// Run only the flicker measurement on the animated scenes in --scene-dir (docs/ANIMATION.md):
    /// OUT/flicker.md.
    #[arg(long)]
    pub only_flicker: bool,
    /// Run only the 1280×720 final frames (docs/bench/hd.md): path + OIDN, hemicache +
    /// OIDN, hemicache and (with --mitsuba-python) Mitsuba on --scenes (default room, hall),
    /// scored against Mitsuba references cached in OUT/refs/hd: OUT/hd.md and OUT/hd.csv.
    #[arg(long)]
    pub only_hd: bool,
    /// Mitsuba spp of an HD reference not cached yet (rendered at nice 19, once).
    #[arg(long, default_value_t = 1024)]
    pub hd_ref_spp: u32,
    /// Time limit in seconds per HD reference (it stops at an even number of passes after it).
    #[arg(long, default_value_t = 1500.0)]
    pub hd_ref_seconds: f64,
    /// spp of the HD path + OIDN runs.
    #[arg(long, value_delimiter = ',', default_value = "1,4,16")]
    pub hd_path_spp: Vec<u32>,
    /// Passes of the HD hemicache + OIDN runs.
    #[arg(long, value_delimiter = ',', default_value = "1,4")]
    pub hd_hemi_oidn_passes: Vec<u32>,
    /// Passes of the HD hemicache runs.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    pub hd_hemi_passes: Vec<u32>,
    /// spp of the HD Mitsuba runs (each rendered three times: warm-up and best of two).
    #[arg(long, value_delimiter = ',', default_value = "4,16")]
    pub hd_mitsuba_spp: Vec<u32>,
    /// Run only the time-limit measurement (issue 20's goal 4): path and hemicache with
    /// `time_limit` at each --time-limits value, with and without the denoise, on --scenes
    /// (default room) at --time-limit-sizes: OUT/time_limits.md and OUT/time_limits.csv.
    #[arg(long)]
    pub only_time_limits: bool,
    /// The limits in seconds for --only-time-limits.
    #[arg(long, value_delimiter = ',', default_value = "3,10")]
    pub time_limits: Vec<f64>,
    /// Image sizes for --only-time-limits: N (N×N) or WxH (1280x720).
    #[arg(long, value_delimiter = ',', default_value = "256")]
    pub time_limit_sizes: Vec<crate::size::Size>,
    /// Run only the consistency measurement (issue 20's goal 3): the mean of 16 hemicache
    /// passes, paper and control reuse, against a long path-traced mean at 48², on --scenes:
    /// OUT/consistency.md and OUT/consistency.csv.
    #[arg(long)]
    pub only_consistency: bool,
}
