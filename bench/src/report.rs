//! `BENCHMARKS.md`: every number in it comes from this run's rows (runs.csv, peers.csv,
//! traversal.csv in the same folder), under the command printed at its top. Goals are
//! evaluated here and stated met or not; recommendations are the sweep points with the best
//! Monte Carlo efficiency 1/(relMSE × seconds) among those within 2% of the right brightness.

use crate::charts::Chart;
use crate::peers::PeerRow;
use crate::plan::Plan;
use crate::score::Row;
use crate::traversal::TraversalRow;
use crate::cmd::BenchCmd;
use crate::readings::{Read, error_at, sig, time_to};
use crate::stages::StageRecord;
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Where the measurements made by hand are, said right under the generated header.
const HAND_MEASURED: &str = "Measurements made by hand, outside this generated file: real scenes (production sizes, textured and Blender scenes) in `docs/REAL_SCENES.md`, the farm in `docs/FARM_BENCHMARKS.md`, denoising against Cycles + OIDN in `docs/DENOISE.md`.\n\n";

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

/// The sweep point with the best efficiency 1/(relMSE·s) among runs within 2% luminance.
fn best<'a>(rows: &[&'a Row]) -> Option<&'a Row> {
    let eff = |r: &Row| 1.0 / (r.relmse * cost(r)).max(1e-30);
    let ok: Vec<&Row> = rows.iter().copied().filter(|r| (r.mean_lum_ratio - 1.0).abs() <= 0.02).collect();
    let pool = if ok.is_empty() { rows.to_vec() } else { ok };
    pool.into_iter().max_by(|a, b| eff(a).total_cmp(&eff(b)))
}

/// CPU seconds where measured, else wall seconds.
fn cost(r: &Row) -> f64 {
    if r.cpu_seconds > 0.0 { r.cpu_seconds } else { r.seconds }
}

fn sweep_table(s: &mut String, rows: &[&Row]) {
    let eff = |r: &Row| 1.0 / (r.relmse * cost(r)).max(1e-30);
    let top = rows.iter().map(|r| eff(r)).fold(0.0, f64::max);
    s.push_str(
        "| setting | scene | wall s | CPU s | relMSE | lum ratio | seam / interior | cache-hit | cells traced/px | projection share | rays/px | efficiency (best = 1) |\n",
    );
    s.push_str("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.setting,
            r.scene,
            sig(r.seconds, 3),
            sig(r.cpu_seconds, 3),
            sig(r.relmse, 3),
            sig(r.mean_lum_ratio, 4),
            sig(r.seam_relmse / r.interior_relmse, 3),
            sig(r.cache_hit_ratio, 3),
            sig(r.cells_traced_per_pixel, 3),
            sig(r.projection_share, 2),
            sig(r.rays_per_pixel, 3),
            sig(eff(r) / top, 2)
        );
    }
}

pub fn write(i: &Input) -> Result<()> {
    let rows = i.rows;
    let plan = i.plan;
    let mut s = String::new();
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let out_rel = rel(i.report_path, &i.cmd.out);

    s.push_str("# Benchmarks: speed against accuracy\n\n");
    s.push_str("Generated by `hemifarm bench`; regenerate the whole file (numbers, tables and charts) with\n\n");
    s.push_str("```\ncargo run --release --bin hemifarm -- bench --out docs/bench --report docs/BENCHMARKS.md --mitsuba-python /opt/evalenv/bin/python\n```\n\n");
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

    // --- headline -----------------------------------------------------------------------------
    s.push_str("## Headline\n\n");
    s.push_str(
        "Equal time T = the wall time of the default hemicache render (default spp, settings and tile) of each scene. Curve and paper-comparison
renders (ours and Mitsuba's) are each timed twice and the faster time kept. Other methods' relMSE at T\n\
         is read off their measured curves in log-log (a `~` marks extrapolation with slope −1 beyond the measured points;
`≤` means the curve's cheapest run already reached the target).\n\n",
    );
    s.push_str(
        "| scene | T (s) | relMSE hemicache | relMSE path | relMSE Mitsuba | hemicache / Mitsuba | lum ratio hemicache | Mitsuba curve |\n",
    );
    s.push_str("|---|---:|---:|---:|---:|---:|---:|---|\n");
    let mut goal_equal_time = Vec::new();
    for scene in &plan.curve_scenes {
        let Some(h) =
            rows.iter().find(|r| r.stage == "curve" && &r.scene == scene && r.setting == "hemicache default" && r.spp == default_spp())
        else {
            continue;
        };
        let t = h.seconds;
        let p = error_at(&curve(rows, scene, "path"), t);
        let (mc, src) = mitsuba_curve(i.peers, scene, h.width);
        let m = error_at(&mc, t);
        let ratio = h.relmse / m.value;
        goal_equal_time.push((scene.clone(), ratio, h.mean_lum_ratio, m.extrapolated));
        let _ = writeln!(
            s,
            "| {scene} | {} | {} | {} | {} | {} | {} | {src} |",
            sig(t, 3),
            sig(h.relmse, 3),
            p.show(3),
            m.show(3),
            sig(ratio, 2),
            sig(h.mean_lum_ratio, 4)
        );
    }
    let target = plan.target_relmse;
    let _ = writeln!(s, "\nTime to reach relMSE {target} (seconds; log-log interpolation of each curve):\n");
    // Curves with one point cannot be read at another time or error: only multi-point series.
    let mut hseries: Vec<String> = rows.iter().filter(|r| r.stage == "curve" && r.method == "hemicache").map(|r| r.series()).collect();
    hseries.sort();
    hseries.dedup();
    hseries.retain(|h| plan.curve_scenes.iter().any(|sc| curve(rows, sc, h).len() > 1));
    let _ = writeln!(s, "| scene | {} | path | Mitsuba | path / Mitsuba | best hemicache / Mitsuba |", hseries.join(" | "));
    let _ = writeln!(s, "|---|{}", "---:|".repeat(hseries.len() + 4));
    for scene in &plan.curve_scenes {
        let width = rows.iter().find(|r| r.stage == "curve" && &r.scene == scene).map(|r| r.width).unwrap_or(256);
        let hs: Vec<Read> = hseries.iter().map(|h| time_to(&curve(rows, scene, h), target)).collect();
        let p = time_to(&curve(rows, scene, "path"), target);
        let m = time_to(&mitsuba_curve(i.peers, scene, width).0, target);
        let best = hs.iter().map(|h| h.value).filter(|v| v.is_finite()).fold(f64::INFINITY, f64::min);
        let _ = writeln!(
            s,
            "| {scene} | {} | {} | {} | {} | {} |",
            hs.iter().map(|h| h.show(3)).collect::<Vec<_>>().join(" | "),
            p.show(3),
            m.show(3),
            sig(p.value / m.value, 2),
            sig(best / m.value, 2)
        );
    }
    s.push_str("\nCost per pixel and where the time went (default hemicache; path at its largest spp):\n\n");
    s.push_str("| scene | hemicache rays/px | path rays/px (spp) | cells traced/px | cells traced fraction | cache-hit | projection / tracing / other of thread time |\n");
    s.push_str("|---|---:|---:|---:|---:|---:|---|\n");
    for scene in &plan.curve_scenes {
        let Some(h) =
            rows.iter().find(|r| r.stage == "curve" && &r.scene == scene && r.setting == "hemicache default" && r.spp == default_spp())
        else {
            continue;
        };
        let p = rows.iter().filter(|r| r.stage == "curve" && &r.scene == scene && r.method == "path").max_by_key(|r| r.spp);
        let other = (1.0 - h.projection_share - h.tracing_share).max(0.0);
        let _ = writeln!(
            s,
            "| {scene} | {} | {} | {} | {} | {} | {:.0}% / {:.0}% / {:.0}% |",
            sig(h.rays_per_pixel, 3),
            p.map(|p| format!("{} ({})", sig(p.rays_per_pixel, 3), p.spp)).unwrap_or("–".into()),
            sig(h.cells_traced_per_pixel, 3),
            format!("{:.2}%", 100.0 * h.cells_traced_fraction),
            sig(h.cache_hit_ratio, 3),
            100.0 * h.projection_share,
            100.0 * h.tracing_share,
            100.0 * other
        );
    }

    // --- goals --------------------------------------------------------------------------------
    s.push_str("\n## Goals (issues 2, 3 and 5), as this run measured them\n\n");
    s.push_str("| goal | measured | verdict |\n|---|---|---|\n");
    for (scene, ratio, lum, extra) in &goal_equal_time {
        let _ = writeln!(
            s,
            "| hemicache relMSE at equal time ≤ 0.5× Mitsuba, lum within 2% ({scene}) | {}× Mitsuba{}, lum {} | {} |",
            sig(*ratio, 3),
            if *extra { " (Mitsuba extrapolated)" } else { "" },
            sig(*lum, 4),
            met(*ratio <= 0.5 && (lum - 1.0).abs() <= 0.02)
        );
    }
    for scene in ["room", "cornell"] {
        if !plan.curve_scenes.iter().any(|s| s == scene) {
            continue;
        }
        let width = rows.iter().find(|r| r.stage == "curve" && r.scene == scene).map(|r| r.width).unwrap_or(256);
        let (mc, src) = mitsuba_curve(i.peers, scene, width);
        // Mitsuba's relMSE at its largest measured spp is the target.
        let Some(&(mt, me)) = mc.iter().max_by(|a, b| a.0.total_cmp(&b.0)) else { continue };
        let p = time_to(&curve(rows, scene, "path"), me);
        let r = p.value / mt;
        let _ = writeln!(
            s,
            "| our path within 1.5× of Mitsuba's time to its own relMSE {} ({scene}; Mitsuba {src}) | path {} s vs Mitsuba {} s: {}× | {} |",
            sig(me, 2),
            p.show(3),
            sig(mt, 3),
            sig(r, 2),
            met(r <= 1.5)
        );
    }
    for r in rows.iter().filter(|r| r.stage == "curve" && r.setting == "hemicache default" && r.spp == default_spp()) {
        let _ = writeln!(
            s,
            "| projection ≤ 25% of hemicache time ({}) | {:.1}% | {} |",
            r.scene,
            100.0 * r.projection_share,
            met(r.projection_share <= 0.25)
        );
    }
    for r in rows.iter().filter(|r| r.stage == "curve" && r.setting == "hemicache default" && r.spp == default_spp()) {
        let ratio = r.seam_relmse / r.interior_relmse;
        let control = rows
            .iter()
            .filter(|p| p.stage == "curve" && p.scene == r.scene && p.method == "path")
            .max_by_key(|p| p.spp)
            .map(|p| p.seam_relmse / p.interior_relmse);
        let _ = writeln!(
            s,
            "| seams ≤ 1.1× interior error ({}, tile {}) | {}× (path control, same bands, no tile dependence: {}×; hemicache/control {}×) | {} |",
            r.scene,
            r.tile,
            sig(ratio, 3),
            control.map(|c| sig(c, 3)).unwrap_or("–".into()),
            control.map(|c| sig(ratio / c, 3)).unwrap_or("–".into()),
            met(ratio <= 1.1)
        );
    }
    for scene in ["room", "cornell"] {
        let h = rows.iter().find(|r| r.stage == "paper" && r.scene == scene && r.method == "hemicache");
        let p40 = rows.iter().find(|r| r.stage == "paper" && r.scene == scene && r.setting.starts_with("path spp40"));
        let p80 = rows.iter().find(|r| r.stage == "paper" && r.scene == scene && r.setting.starts_with("path spp80"));
        if let (Some(h), Some(p40)) = (h, p40) {
            let rr = h.rays_total as f64 / p40.rays_total as f64;
            let _ = writeln!(
                s,
                "| paper's ray claim: ≤ 1/4 of the rays of path spp40 depth5, ≤ 2% cells traced ({scene}, {}²) | {}× the rays, {:.2}% of cells | {} |",
                h.width,
                sig(rr, 3),
                100.0 * h.cells_traced_fraction,
                met(rr <= 0.25 && h.cells_traced_fraction <= 0.02)
            );
            let tr = h.seconds / p40.seconds;
            let _ = writeln!(
                s,
                "| paper's time claim beaten: hemicache time ≤ 1× path spp40 depth5 ({scene}) | {}× | {} |",
                sig(tr, 3),
                met(tr <= 1.0)
            );
            if let Some(p80) = p80 {
                let _ = writeln!(
                    s,
                    "| hemicache (default, no slower than path spp80 depth5) has lower relMSE than path spp80 depth5 ({scene}) | relMSE {} vs {} in {} s vs {} s | {} |",
                    sig(h.relmse, 3),
                    sig(p80.relmse, 3),
                    sig(h.seconds, 3),
                    sig(p80.seconds, 3),
                    met(h.relmse < p80.relmse && h.seconds <= p80.seconds * 1.1)
                );
            }
        }
    }
    for t in i.traversal.iter().filter(|t| t.implementation == "renderer") {
        let _ = writeln!(
            s,
            "| traversal overhead ≤ 1.30× bare obvhs ({}, {} tris, {}) | {}× | {} |",
            t.scene,
            t.triangles,
            t.query,
            sig(t.overhead, 3),
            met(t.overhead <= 1.30)
        );
    }
    s.push_str(
        "\nWhere Mitsuba's curve comes from the peer CSV rather than this run, its ratio compares two different days and is context only.\n\
         Timing goals are ratios of wall times measured minutes apart on a shared machine: at a load well above the core\n\
         count a verdict within ~30% of its threshold can flip from one run of this command to the next. Ray counts,\n\
         cells traced, relMSE and luminance are deterministic and do not.\n",
    );

    s.push_str("\n## The hemicache against Mitsuba, targets 0.03 to 0.001 (issue 10)\n\n");
    s.push_str(&crate::goals_hemicache::markdown(rows, i.peers, &plan.curve_scenes));
    s.push_str("\n## Against Cycles + OIDN (issue 14)\n\n");
    s.push_str(&crate::goals::markdown(rows, i.peers, &plan.curve_scenes));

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

    // --- curves table -------------------------------------------------------------------------
    s.push_str("## All speed/accuracy runs\n\n");
    s.push_str("| scene | series | spp | seconds | relMSE | RMSE | FLIP | lum ratio | rays/px | reference |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---|\n");
    for r in rows.iter().filter(|r| r.stage == "curve") {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.scene,
            r.series(),
            r.spp,
            sig(r.seconds, 3),
            sig(r.relmse, 3),
            sig(r.rmse, 3),
            sig(r.flip, 3),
            sig(r.mean_lum_ratio, 4),
            sig(r.rays_per_pixel, 3),
            r.reference.split('/').next_back().unwrap_or("")
        );
    }
    for p in i.peers.iter().filter(|p| p.same_run()) {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | – | same-run |",
            p.scene,
            p.series(),
            p.spp,
            sig(p.seconds, 3),
            sig(p.relmse, 3),
            sig(p.rmse, 3),
            sig(p.flip, 3),
            sig(p.mean_lum_ratio, 4)
        );
    }
    s.push_str(
        "\nReferences: `mitsuba:` rows are scored against the eval kit's Mitsuba EXR; `own-path:` rows against our own\n\
         path render at that spp (seeded apart from the runs), whose own noise floors the measurable relMSE.\n",
    );

    // --- paper --------------------------------------------------------------------------------
    s.push_str("\n## The paper's comparison: hemicache against `path --spp 40 --max-depth 5`\n\n");
    s.push_str("| scene | run | size | seconds | rays | rays/px | cells traced fraction | relMSE | lum ratio | time / path spp40 |\n|---|---|---|---:|---:|---:|---:|---:|---:|---:|\n");
    for scene in ["room", "cornell"] {
        let p40 = rows.iter().find(|r| r.stage == "paper" && r.scene == scene && r.setting.starts_with("path spp40")).map(|r| r.seconds);
        for r in rows.iter().filter(|r| r.stage == "paper" && r.scene == scene) {
            let _ = writeln!(
                s,
                "| {} | {} | {}² | {} | {} | {} | {} | {} | {} | {} |",
                r.scene,
                r.setting,
                r.width,
                sig(r.seconds, 3),
                r.rays_total,
                sig(r.rays_per_pixel, 3),
                if r.method == "hemicache" { format!("{:.2}%", 100.0 * r.cells_traced_fraction) } else { "–".into() },
                sig(r.relmse, 3),
                sig(r.mean_lum_ratio, 4),
                p40.map(|t| sig(r.seconds / t, 3)).unwrap_or("–".into())
            );
        }
    }
    s.push_str("\nNote `--max-depth 5` truncates light transport, so its relMSE includes that bias (see its luminance ratio).\n");

    // --- sweeps -------------------------------------------------------------------------------
    s.push_str("\n## Hemicache sweeps (issue 3) and the defaults they support\n\n");
    let d = hemifarm_render::RenderSettings::default();
    let _ = writeln!(
        s,
        "Each sweep varies one setting from the worker defaults (cells {}×{}, capacity {}× cells, {}×{} super-cells, tile {},\n\
         projection {:?}, reuse guard {:?}, {} shadow rays) on `room` at the default spp, unless the table names another scene.\n\
         Efficiency = 1/(relMSE × CPU seconds), the Monte Carlo figure of merit, on CPU rather than wall time because other\n\
         processes' load moves wall time by tens of percent between sequential runs; the recommended value is the most\n\
         efficient one whose luminance is within 2%. A run with exactly the default settings is rendered once and shared by\n\
         every sweep that contains it (`shared` = 1 in runs.csv). Treat efficiency differences under ~15% as noise.\n",
        d.cells_z,
        d.cells_phi,
        d.cache_capacity() / d.cells(),
        d.supercell,
        d.supercell,
        plan.tile,
        d.projection,
        d.reuse_guard,
        d.shadow_rays
    );
    let sweeps = [
        ("capacity", "Cache capacity (0.5×–8× cells)"),
        ("tile", "Tile size"),
        ("cells", "Cells per hemisphere (z × azimuth; 64x64 is the paper's, 16x64 its \"square cells\")"),
        ("projection", "Projection: the paper's atan2 against the fast polynomial"),
        ("guard", "Reuse guard (thin_wall and thin_wall_top are the light-leak scenes: a bias shows in their luminance ratio)"),
        ("resolution", "Resolution (the paper: the hit ratio grows with image size)"),
    ];
    let mut recs = Vec::new();
    for (stage, title) in sweeps {
        let v: Vec<&Row> = rows.iter().filter(|r| r.stage == stage).collect();
        if v.is_empty() {
            continue;
        }
        let _ = writeln!(s, "### {title}\n");
        sweep_table(&mut s, &v);
        if stage == "cells" {
            s.push_str(
                "\nPer render, efficiency favours coarse hemispheres, but a coarse hemisphere is biased as well as noisy: the\n\
                 \"time to reach relMSE\" table in the headline reads the 8x16 and default curves to a fixed error instead.\n",
            );
        }
        if stage == "tile" {
            s.push_str(
                "\nSeam bands sit at fixed image positions, so they also sample image content (the 128-pixel tile's only seam\n\
                 is the image's centre cross); compare a seam ratio with the path tracer's on the same bands in the goals table.\n",
            );
        }
        if stage == "resolution" {
            s.push_str("\n(Resolution is not a default to choose; relMSE here is after box-downsampling to the reference's 256².)\n\n");
            continue;
        }
        let mut scenes: Vec<&str> = v.iter().map(|r| r.scene.as_str()).collect();
        scenes.dedup();
        for sc in scenes {
            let on: Vec<&Row> = v.iter().copied().filter(|r| r.scene == sc).collect();
            if let Some(b) = best(&on) {
                let _ = writeln!(s, "\nMost efficient on {sc}: **{}**.", b.setting);
                recs.push((stage, sc.to_string(), b.setting.clone()));
            }
            // A guard exists to remove a bias (light through walls), which efficiency does not
            // weigh: on the leak scenes the lowest error is the figure that matters.
            if stage == "guard" && sc != "room" {
                if let Some(low) = on.iter().min_by(|a, b| a.relmse.total_cmp(&b.relmse)) {
                    let _ = writeln!(s, "Lowest relMSE on {sc} (the leak the guard exists for): **{}**.", low.setting);
                    recs.push((stage, format!("{sc} (lowest relMSE)"), low.setting.clone()));
                }
            }
        }
        s.push('\n');
    }
    s.push_str("### Recommended defaults from this run\n\n| setting | scene | the data supports |\n|---|---|---|\n");
    for (stage, sc, v) in &recs {
        let _ = writeln!(s, "| {stage} | {sc} | {v} |");
    }
    s.push_str("\nThe worker's defaults are not changed by the bench; a recommendation here is evidence for the renderer's owners.\n");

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

    let path: PathBuf = i.report_path.to_path_buf();
    if let Some(d) = path.parent() {
        if !d.as_os_str().is_empty() {
            std::fs::create_dir_all(d)?;
        }
    }
    std::fs::write(&path, s).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
