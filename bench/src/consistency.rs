//! `hemifarm bench --only-consistency`: the measured side of goal 3 (issue 20), on every scene
//! and the paper and control reuse modes, including where the test (`render/tests/consistency.rs`) does not
//! assert because it does not hold: the mean of N hemicache passes against a long path-traced
//! mean at the same small size, beside the noise both carry (their passes' own variance
//! estimates). relMSE − variances is what is left: the hemicache's bias² (and the noise of
//! that difference); the test's bound is relMSE ≤ 2 × (var(H_N) + var(P)).

use anyhow::{Context as _, Result};
use hemifarm_render::image_metrics::compare;
use hemifarm_render::settings::Reuse;
use hemifarm_render::{FrameOptions, LoadOptions, Method, RenderSettings, Scene, render_frame};
use std::fmt::Write as _;
use std::path::Path;

/// One scene × reuse mode.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ConsistencyRow {
    pub scene: String,
    pub reuse: String,
    pub passes: u32,
    pub relmse: f64,
    pub var_hemicache: f64,
    pub var_path: f64,
    pub bound: f64,
}

/// Measures every scene at `size`² with `passes` hemicache passes against 4 × `path_spp` spp.
pub fn run(scene_dir: &Path, scenes: &[String], size: u32, passes: u32, path_spp: u32, threads: usize) -> Result<Vec<ConsistencyRow>> {
    let opts = FrameOptions { threads, tile_size: 16, reverse_order: false };
    let base = RenderSettings { width: Some(size), height: Some(size), seed: 7, ..Default::default() };
    let mut rows = Vec::new();
    for name in scenes {
        let p = scene_dir.join(format!("{name}.gltf"));
        let scene = Scene::load(&p, &LoadOptions::default()).with_context(|| format!("{}", p.display()))?;
        // A seed apart from the hemicache's, so the two share no samples.
        let ps = RenderSettings { method: Method::Path, spp: Some(path_spp), passes: Some(4), seed: 1_000_003, ..base.clone() };
        let path = render_frame(&scene, &ps, &opts, &|_, _| {})?;
        let var_path = path.estimated_relmse.unwrap_or(f64::NAN);
        for reuse in [Reuse::Paper, Reuse::Control] {
            let hs = RenderSettings { method: Method::Hemicache, reuse, passes: Some(passes), ..base.clone() };
            let h = render_frame(&scene, &hs, &opts, &|_, _| {})?;
            let var_hemicache = h.estimated_relmse.unwrap_or(f64::NAN) - h.estimated_bias.unwrap_or(0.0);
            let relmse = compare(&h.film, &path.film)?.relmse;
            let row = ConsistencyRow {
                scene: name.clone(),
                reuse: format!("{reuse:?}").to_lowercase(),
                passes,
                relmse,
                var_hemicache,
                var_path,
                bound: 2.0 * (var_hemicache + var_path),
            };
            eprintln!("bench: consistency {name} {}: relMSE {relmse:.6} bound {:.6}", row.reuse, row.bound);
            rows.push(row);
        }
    }
    Ok(rows)
}

pub fn markdown(rows: &[ConsistencyRow], command: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "```\n{command}\n```\n");
    let _ = writeln!(
        s,
        "| scene | reuse | passes | relMSE vs path mean | var(H_N) | var(P) | relMSE − variances (≈ bias²) | bound 2·(var + var) | holds |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|---:|---|");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.6} | {:.6} | {:.6} | {:.6} | {:.6} | {} |",
            r.scene,
            r.reuse,
            r.passes,
            r.relmse,
            r.var_hemicache,
            r.var_path,
            r.relmse - r.var_hemicache - r.var_path,
            r.bound,
            if r.relmse <= r.bound { "yes" } else { "**no**" }
        );
    }
    s
}

/// `--only-consistency`: OUT/consistency.md and OUT/consistency.csv.
pub fn run_cmd(cmd: &crate::cmd::BenchCmd) -> Result<String> {
    let scenes = cmd.scenes.clone().unwrap_or_else(|| {
        ["room", "cornell", "hall", "mirror", "thin_wall", "thin_wall_top", "corners", "tiny_light", "point_light"]
            .map(String::from)
            .to_vec()
    });
    let (size, passes, path_spp) = (48, 16, 256);
    let rows = run(&cmd.scene_dir, &scenes, size, passes, path_spp, cmd.threads)?;
    let command =
        format!("hemifarm bench --only-consistency --scenes {} --threads {} --out {}", scenes.join(","), cmd.threads, cmd.out.display());
    let md = format!(
        "{size}×{size}, {passes} hemicache passes (default settings but the reuse) against 4 × {path_spp} spp of path tracing.\n\n{}",
        markdown(&rows, &command)
    );
    std::fs::write(cmd.out.join("consistency.md"), &md)?;
    crate::csvfile::write(&cmd.out.join("consistency.csv"), &rows)?;
    Ok(md)
}
