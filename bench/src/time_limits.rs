//! `hemifarm bench --only-time-limits`: does `--time-limit S` end within 1.1 S, with and
//! without `--denoise` (issue 20's goal 4)? A measurement, not a timed test: the wall time of
//! each limited frame (passes + denoise, scene loading excluded as in `hemifarm render`'s own
//! timing) against its limit, on this machine under its load, written with the load average.
//!
//! The denoise is [`denoise::denoise_film_uncached`]: a one-frame `hemifarm render --denoise`
//! builds OIDN's pipeline in its fresh process, so the limit must hold with that cost paid.
//! Each row also says the samples per pixel the passes added up to (a time-limited frame's
//! passes ramp up from 1 spp: `hemifarm_render::passes::schedule`) and the renderer's warning
//! when the limit was below the frame's minimum.

use anyhow::{Context as _, Result};
use hemifarm_render::{FrameOptions, LoadOptions, Method, RenderSettings, Scene, denoise, render_frame};
use std::fmt::Write as _;
use std::path::Path;

pub use crate::size::Size;
use std::time::Instant;

/// The bound the goal sets: a limited frame ends within this factor of its limit.
pub const BOUND: f64 = 1.1;

/// One limited frame.
#[derive(Clone, Debug, serde::Serialize)]
pub struct LimitRow {
    pub scene: String,
    pub method: String,
    pub size: String,
    pub limit: f64,
    pub denoise: bool,
    pub passes: u32,
    /// Samples per pixel of the passes together.
    pub spp: u64,
    pub seconds: f64,
    pub denoise_seconds: f64,
    pub ratio: f64,
    /// The renderer's warning (a limit below the frame's minimum), or empty.
    pub warning: String,
}

/// Every (scene, method, size, limit, denoise) combination, in that order.
pub fn run(scene_dir: &Path, scenes: &[String], sizes: &[Size], limits: &[f64], threads: usize) -> Result<Vec<LimitRow>> {
    let mut rows = Vec::new();
    for name in scenes {
        let p = scene_dir.join(format!("{name}.gltf"));
        let scene = Scene::load(&p, &LoadOptions::default()).with_context(|| format!("{}", p.display()))?;
        for method in [Method::Path, Method::Hemicache] {
            for &size in sizes {
                for &limit in limits {
                    for dn in [false, true] {
                        let s = RenderSettings {
                            method,
                            width: Some(size.width),
                            height: Some(size.height),
                            time_limit: Some(limit),
                            denoise: dn,
                            ..Default::default()
                        };
                        let opts = FrameOptions { threads, ..Default::default() };
                        let t = Instant::now();
                        let mut frame = render_frame(&scene, &s, &opts, &|_, _| {})?;
                        let dn_s = crate::runner::denoise_timed(&mut frame.film, dn, threads, false)?;
                        let seconds = t.elapsed().as_secs_f64();
                        let pixels = size.width as u64 * size.height as u64;
                        let row = LimitRow {
                            scene: name.clone(),
                            method: method.name().into(),
                            size: size_label(size),
                            limit,
                            denoise: dn,
                            passes: frame.passes,
                            spp: frame.stats.samples / pixels,
                            seconds,
                            denoise_seconds: dn_s,
                            ratio: seconds / limit,
                            warning: frame.warning.clone().unwrap_or_default(),
                        };
                        eprintln!(
                            "bench: time-limit {name} {} {} {limit} s denoise {dn}: {seconds:.2} s ({:.3}×), {} passes, {} spp",
                            row.method, row.size, row.ratio, row.passes, row.spp
                        );
                        rows.push(row);
                    }
                }
            }
        }
    }
    Ok(rows)
}

/// `256²` or `1280×720`, as the table shows a size.
fn size_label(s: Size) -> String {
    if s.width == s.height { format!("{}²", s.width) } else { format!("{}×{}", s.width, s.height) }
}

/// The Markdown table, the command and the load average next to it.
pub fn markdown(rows: &[LimitRow], command: &str, load: (&str, &str)) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "```\n{command}\n```\n");
    let _ = writeln!(s, "Load average before: {}; after: {}.\n", load.0, load.1);
    let _ = writeln!(
        s,
        "| scene | method | size | limit s | denoise | passes | spp in all | wall s | of which denoise s | wall / limit | ≤ {BOUND} |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---|---:|---:|---:|---:|---:|---|");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.3} | {} |",
            r.scene,
            r.method,
            r.size,
            r.limit,
            if r.denoise { "yes" } else { "no" },
            r.passes,
            r.spp,
            r.seconds,
            r.denoise_seconds,
            r.ratio,
            if r.ratio <= BOUND { "yes" } else { "**no**" }
        );
    }
    let held = rows.iter().filter(|r| r.ratio <= BOUND).count();
    let _ = writeln!(s, "\n{held} of {} limited frames ended within {BOUND} × their limit.", rows.len());
    for r in rows.iter().filter(|r| !r.warning.is_empty()) {
        let dn = if r.denoise { "with" } else { "without" };
        let _ = writeln!(s, "\nThe renderer warned ({} {} {} {} s {dn} the denoise): {}", r.scene, r.method, r.size, r.limit, r.warning);
    }
    s
}

/// `--only-time-limits`: the runs, OUT/time_limits.md and OUT/time_limits.csv.
pub fn run_cmd(cmd: &crate::cmd::BenchCmd) -> Result<String> {
    if cmd.time_limits.iter().any(|&t| !(t > 0.0 && t.is_finite())) {
        anyhow::bail!("--time-limits: every limit must be a positive number of seconds, got {:?}", cmd.time_limits);
    }
    denoise::check_available()?;
    let scenes = cmd.scenes.clone().unwrap_or_else(|| vec!["room".into()]);
    let load = crate::procfs::load_average;
    let before = load();
    let rows = run(&cmd.scene_dir, &scenes, &cmd.time_limit_sizes, &cmd.time_limits, cmd.threads)?;
    let list = |v: &[f64]| v.iter().map(f64::to_string).collect::<Vec<_>>().join(",");
    let sizes: Vec<String> = cmd.time_limit_sizes.iter().map(Size::to_string).collect();
    let command = format!(
        "hemifarm bench --only-time-limits --scenes {} --time-limits {} --time-limit-sizes {} --threads {} --out {}",
        scenes.join(","),
        list(&cmd.time_limits),
        sizes.join(","),
        cmd.threads,
        cmd.out.display()
    );
    let md = markdown(&rows, &command, (&before, &load()));
    std::fs::write(cmd.out.join("time_limits.md"), &md)?;
    crate::csvfile::write(&cmd.out.join("time_limits.csv"), &rows)?;
    Ok(md)
}
