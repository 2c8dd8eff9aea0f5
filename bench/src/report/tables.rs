//! The report's tables of runs: every speed/accuracy run, the paper's comparison, the
//! hemicache sweeps and the defaults the data supports.

use super::Input;
use crate::readings::sig;
use crate::score::Row;
use std::fmt::Write as _;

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

pub(super) fn runs(s: &mut String, i: &Input) {
    let rows = i.rows;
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
}

pub(super) fn paper(s: &mut String, i: &Input) {
    let rows = i.rows;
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
}

pub(super) fn sweeps(s: &mut String, i: &Input) {
    let (rows, plan) = (i.rows, i.plan);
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
        sweep_table(s, &v);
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
}
