//! `hemifarm bench --only-consistency`: the measured side of goal 3 (issue 20), on every scene
//! and the paper and control reuse modes, including where the test (`render/tests/consistency.rs`) does not
//! assert because it does not hold: the mean of N hemicache passes against a long path-traced
//! mean at the same small size, beside the noise both carry (their passes' own variance
//! estimates). relMSE − variances is what is left: the hemicache's bias² (and the noise of
//! that difference); the test's bound is relMSE ≤ 2 × (var(H_N) + var(P)).

use anyhow::{Context as _, Result};
use hemifarm_render::consistency;
use hemifarm_render::settings::Reuse;
use hemifarm_render::{FrameOptions, LoadOptions, Method, RenderSettings, Scene};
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
        let path = consistency::path_mean(&scene, &base, path_spp, &opts)?;
        for reuse in [Reuse::Paper, Reuse::Control] {
            let hs = RenderSettings { method: Method::Hemicache, reuse, passes: Some(passes), ..base.clone() };
            let c = consistency::against(&scene, &hs, &path, &opts)?;
            let row = ConsistencyRow {
                scene: name.clone(),
                reuse: format!("{reuse:?}").to_lowercase(),
                passes,
                relmse: c.relmse,
                var_hemicache: c.var_candidate,
                var_path: c.var_path,
                bound: c.bound(),
            };
            eprintln!("bench: consistency {name} {}: relMSE {:.6} bound {:.6}", row.reuse, row.relmse, row.bound);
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
