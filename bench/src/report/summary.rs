//! The report's headline (each scene's errors at the default hemicache's time) and the goals
//! of issues 2, 3, 5, 10 and 14, as this run measured them.

use super::{Input, curve, default_spp, met, mitsuba_curve};
use crate::readings::{Read, error_at, sig, time_to};
use std::fmt::Write as _;

pub(super) fn headline_and_goals(s: &mut String, i: &Input) {
    let (rows, plan) = (i.rows, i.plan);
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
}
