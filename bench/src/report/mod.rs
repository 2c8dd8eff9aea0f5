//! `BENCHMARKS.md`: every number in it comes from this run's rows (runs.csv, peers.csv,
//! traversal.csv in the same folder), under the command printed at its top. Goals are
//! evaluated here and stated met or not; recommendations are the sweep points with the best
//! Monte Carlo efficiency 1/(relMSE × seconds) among those within 2% of the right brightness.
//!
//! One function per part of the report, in its order: the header and machine here, the
//! headline and goals in [`summary`], the run, paper and sweep tables in [`tables`], the
//! traversal and stages here.

mod summary;
mod tables;

use crate::charts::Chart;
use crate::cmd::BenchCmd;
use crate::peers::PeerRow;
use crate::plan::Plan;
use crate::readings::sig;
use crate::score::Row;
use crate::stages::StageRecord;
use crate::traversal::TraversalRow;
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Where the measurements made by hand are, said right under the generated header.
const HAND_MEASURED: &str = "Measurements made by hand, outside this generated file: real scenes (production sizes, textured and Blender scenes) in `docs/REAL_SCENES.md`, the farm in `docs/FARM_BENCHMARKS.md`, denoising against Cycles + OIDN in `docs/DENOISE.md`. Measured by the bench's own single-stage modes, each file with its command and load average: 1280×720 final frames against Mitsuba (`--only-hd`) in `docs/bench/hd.md`, time limits with and without the denoise (`--only-time-limits`) in `docs/bench/time_limits.md`, the hemicache's consistency (`--only-consistency`) in `docs/bench/consistency.md`, flicker and ghosting on the animated scenes (`--only-flicker`) in `docs/bench/flicker.md`.\n\n";

/// The machine as the run saw it.
#[derive(Clone, Debug)]
pub struct Machine {
    pub nproc: usize,
    pub cpu: String,
    /// /proc/loadavg: 1, 5, 15 minute load.
    pub load: String,
    pub utc: String,
}

impl Machine {
    pub fn probe() -> Machine {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| s.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split(':').nth(1)).map(|s| s.trim().to_string()))
            .unwrap_or_else(|| "unknown".into());
        let load = std::fs::read_to_string("/proc/loadavg")
            .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
            .unwrap_or_else(|_| "unknown".into());
        let utc = std::process::Command::new("date")
            .args(["-u", "+%Y-%m-%d %H:%M:%S UTC"])
            .output()
            .ok()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_default();
        Machine { nproc: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1), cpu, load, utc }
    }
}

pub struct Input<'a> {
    pub cmd: &'a BenchCmd,
    pub plan: &'a Plan,
    pub rows: &'a [Row],
    pub peers: &'a [PeerRow],
    pub traversal: &'a [TraversalRow],
    pub production: &'a [crate::production::ProductionRow],
    pub charts: &'a [Chart],
    pub stages: &'a [StageRecord],
    pub machine_before: &'a Machine,
    pub machine_after: &'a Machine,
    pub total_seconds: f64,
    pub report_path: &'a Path,
    pub farm: Option<&'a [(u32, f64)]>,
}

/// The worker's default samples per pixel for hemicache.
fn default_spp() -> u32 {
    hemifarm_render::RenderSettings { method: hemifarm_render::settings::Method::Hemicache, ..Default::default() }.spp()
}

fn met(ok: bool) -> &'static str {
    if ok { "**met**" } else { "**not met**" }
}

fn curve(rows: &[Row], scene: &str, series: &str) -> Vec<(f64, f64)> {
    rows.iter().filter(|r| r.stage == "curve" && r.scene == scene && r.series() == series).map(|r| (r.seconds, r.relmse)).collect()
}

/// The Mitsuba curve for a scene: this run's when timed, else the CSV's (flagged).
fn mitsuba_curve(peers: &[PeerRow], scene: &str, width: u32) -> (Vec<(f64, f64)>, &'static str) {
    let same: Vec<(f64, f64)> = peers
        .iter()
        .filter(|p| p.renderer == "mitsuba" && p.same_run() && p.scene == scene && p.width == width)
        .map(|p| (p.seconds, p.relmse))
        .collect();
    if !same.is_empty() {
        return (same, "this run");
    }
    let csv = peers
        .iter()
        .filter(|p| p.renderer == "mitsuba" && !p.same_run() && p.scene == scene && p.width == width)
        .map(|p| (p.seconds, p.relmse))
        .collect();
    (csv, "peer CSV, another run")
}

/// Path of `target` relative to the report's folder, for Markdown links.
fn rel(report: &Path, target: &Path) -> String {
    let dir = report.parent().unwrap_or(Path::new("."));
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (d, t) = (abs(dir), abs(target));
    match t.strip_prefix(&d) {
        Ok(r) if r.as_os_str().is_empty() => ".".into(),
        Ok(r) => r.display().to_string(),
        Err(_) => t.display().to_string(),
    }
}

pub fn write(i: &Input) -> Result<()> {
    let mut s = String::new();
    header(&mut s, i);
    summary::headline_and_goals(&mut s, i);
    charts(&mut s, i);
    tables::runs(&mut s, i);
    tables::paper(&mut s, i);
    tables::sweeps(&mut s, i);
    traversal_and_stages(&mut s, i);
    let path: PathBuf = i.report_path.to_path_buf();
    if let Some(d) = path.parent() {
        if !d.as_os_str().is_empty() {
            std::fs::create_dir_all(d)?;
        }
    }
    std::fs::write(&path, s).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

fn header(s: &mut String, i: &Input) {
    let (rows, plan) = (i.rows, i.plan);
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let out_rel = rel(i.report_path, &i.cmd.out);

    s.push_str("# Benchmarks: speed against accuracy\n\n");
    s.push_str("Generated by `hemifarm bench`; regenerate the whole file (numbers, tables and charts) with\n\n");
    s.push_str("```\ncargo run --release -p hemifarm-bench -- bench --out docs/bench --report docs/BENCHMARKS.md --mitsuba-python /opt/evalenv/bin/python\n```\n\n");
    let _ = writeln!(
        s,
        "This file came from `hemifarm {}`{}.",
        argv.join(" "),
        if plan.quick { " (**--quick**: tiny images, a smoke test, not results)" } else { "" }
    );
    let _ = writeln!(
        s,
        "Every number below is read from `{out_rel}/runs.csv`, `{out_rel}/peers.csv` and `{out_rel}/traversal.csv` of that run; nothing is typed in by hand."
    );
    // Hand measurements live in their own files, so regenerating this one loses none of them.
    s.push_str(HAND_MEASURED);
    // --- machine ------------------------------------------------------------------------------
    s.push_str("## Machine\n\n");
    let (b, a) = (i.machine_before, i.machine_after);
    let _ = writeln!(s, "- CPU: {} × {} (`nproc` = {})", b.nproc, b.cpu, b.nproc);
    let _ = writeln!(s, "- load average (1, 5, 15 min) at start: {}; at end: {}", b.load, a.load);
    let _ = writeln!(s, "- started {}; the whole bench took {:.0} s", b.utc, i.total_seconds);
    let _ = writeln!(
        s,
        "- render threads: {} ({}); the traversal benchmark is single-threaded",
        rows.first().map(|r| r.threads).unwrap_or(0),
        if plan.threads == 0 { "all cores" } else { "--threads" }
    );
    s.push_str(
        "\nThe machine is shared with other builds and renders, so absolute times are noisy: compare\n\
         ratios between rows of this one run (same process, same minutes), not against other days.\n\
         A load above the core count means every timing here is inflated by roughly load/cores.\n\n",
    );
}

fn charts(s: &mut String, i: &Input) {
    // --- charts -------------------------------------------------------------------------------
    s.push_str("\n## Charts\n\n");
    s.push_str("Each chart is also in the output folder as SVG. Peers are dashed.\n\n");
    for c in i.charts {
        let png = rel(i.report_path, &i.cmd.out.join(format!("{}.png", c.name)));
        let _ = writeln!(s, "### {}\n\n![{}]({png})\n", c.title, c.title);
    }
    if i.farm.is_none() {
        s.push_str("### Farm wall time against workers\n\nNot drawn: no farm benchmark CSV was given (`--farm-csv`). The farm measures its own scaling in [FARM_BENCHMARKS.md](FARM_BENCHMARKS.md) (a CSV of workers, seconds passed as `--farm-csv` would be charted here).\n\n");
    }
}

fn traversal_and_stages(s: &mut String, i: &Input) {
    // --- traversal ----------------------------------------------------------------------------
    s.push_str("\n## Traversal (issue 2): the renderer's BVH queries against bare obvhs\n\n");
    s.push_str(
        "Same CWBVH, same rays (one camera ray per pixel and one cosine bounce per hit), one thread, A/B alternated per\n\
         block of 2048 rays; `best s` sums each block's fastest repeat (robust to preemption), `median s` is the median\n\
         whole pass. `renderer` = `hemifarm_render::bvh::Bvh::intersect`/`occluded` (ray construction and hit wrapping\n\
         included); `bare-obvhs` = `CwBvh::ray_traverse`/`ray_traverse_miss` + `RtTriangle::intersect` on pre-built rays.\n\n",
    );
    s.push_str("| scene | triangles | rays | query | implementation | best s | median s | Mrays/s/thread | overhead |\n|---|---:|---:|---|---|---:|---:|---:|---:|\n");
    for t in i.traversal {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            t.scene,
            t.triangles,
            t.rays,
            t.query,
            t.implementation,
            sig(t.best_seconds, 3),
            sig(t.median_seconds, 3),
            sig(t.rays_per_second / 1e6, 3),
            sig(t.overhead, 3)
        );
    }

    // --- production-sized scenes (this run's; the hand-measured ones are in docs/REAL_SCENES.md) ----------------------------------------------------------------
    if !i.production.is_empty() {
        s.push('\n');
        s.push_str(&crate::production::markdown(i.production, "this run's production stage"));
    }

    // --- stages -------------------------------------------------------------------------------
    s.push_str("\n## Stages of this run\n\n| stage | status | seconds | note |\n|---|---|---:|---|\n");
    for st in i.stages {
        let _ = writeln!(s, "| {} | {} | {:.1} | {} |", st.name, st.status, st.seconds, st.note.replace('|', "\\|"));
    }
    s.push_str("\nFLIP is the mean LDR-FLIP (`nv-flip` crate) after the eval kit's fixed tone map, computed on the image at the reference's size.\n");
}
