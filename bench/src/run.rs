//! `hemifarm bench`: one run of every stage, in order, each recorded in [`Stages`].
//!
//! Renders (with each scene's same-run peers right after its curve runs), peer CSVs,
//! traversal, production-sized scenes, charts, the report; `--only-production` runs the
//! production stage alone.

use crate::cmd::BenchCmd;
use crate::stages::{StageRecord, Stages};
use crate::{charts, consistency, flicker, hd, peers, plan, production, report, runner, score, time_limits, traversal};
use anyhow::{Context, Result, bail};
use std::time::Instant;

/// A same-run peer's tally: (seconds, renders, the error that stopped it, whether it never
/// started); `None` when no Python was given for it.
type Peer = Option<(f64, usize, Option<String>, bool)>;

pub fn run(cmd: BenchCmd) -> Result<()> {
    let started = Instant::now();
    std::fs::create_dir_all(&cmd.out).with_context(|| format!("cannot create {}", cmd.out.display()))?;
    if cmd.only_flicker {
        let table = flicker::table(&cmd.scene_dir)?;
        std::fs::write(cmd.out.join("flicker.md"), &table)?;
        print!("{table}");
        eprintln!("bench: flicker done in {:.1} s; results in {}", started.elapsed().as_secs_f64(), cmd.out.display());
        return Ok(());
    }
    if cmd.only_consistency {
        print!("{}", consistency::run_cmd(&cmd)?);
        eprintln!("bench: consistency done in {:.1} s; results in {}", started.elapsed().as_secs_f64(), cmd.out.display());
        return Ok(());
    }
    if cmd.only_time_limits {
        print!("{}", time_limits::run_cmd(&cmd)?);
        eprintln!("bench: time limits done in {:.1} s; results in {}", started.elapsed().as_secs_f64(), cmd.out.display());
        return Ok(());
    }
    if cmd.only_hd {
        print!("{}", hd::run(&cmd)?);
        eprintln!("bench: HD done in {:.1} s; results in {}", started.elapsed().as_secs_f64(), cmd.out.display());
        return Ok(());
    }
    if cmd.only_production {
        let plan = plan::Plan::new(&cmd);
        let rows = production::run(&plan)?;
        production::write_csv(&cmd.out.join("production.csv"), &rows)?;
        let command = format!("hemifarm bench --only-production{} --out {}", if cmd.quick { " --quick" } else { "" }, cmd.out.display());
        std::fs::write(cmd.out.join("production.md"), production::markdown(&rows, &command))?;
        eprintln!("bench: production done in {:.1} s; results in {}", started.elapsed().as_secs_f64(), cmd.out.display());
        return Ok(());
    }
    if !cmd.scene_dir.is_dir() {
        bail!("--scene-dir {} is not a folder (run from the repository root, or pass --scene-dir)", cmd.scene_dir.display());
    }
    let machine_before = report::Machine::probe();
    let mut stages = Stages(Vec::new());

    let mut plan = plan::Plan::new(&cmd);
    // The denoised series need OIDN; without it they are left out and the stage says why.
    match hemifarm_render::denoise::check_available() {
        Ok(_) => stages.0.push(StageRecord {
            name: "denoise".into(),
            status: "ok".into(),
            note: format!("{} denoised runs (OIDN found)", plan.runs.iter().filter(|r| r.settings.denoise).count()),
            seconds: 0.0,
        }),
        Err(e) => {
            plan.runs.retain(|r| !r.settings.denoise);
            stages.skip("denoise", &format!("denoised series not run: {e}"));
        }
    }
    let planned: Vec<serde_json::Value> = plan
        .runs
        .iter()
        .map(|r| serde_json::json!({"stage": r.stage, "scene": r.scene, "setting": r.label, "spp": r.settings.spp(), "tile": r.tile}))
        .collect();
    std::fs::write(cmd.out.join("plan.json"), serde_json::to_string_pretty(&planned)?)?;
    let mut ctx = runner::Context::new(&cmd, &plan);

    // 1. Renders, and the peers beside them: each scene's curve runs are followed at once by
    // Mitsuba on the same scene (when a Python with it is given), so the two are timed minutes
    // apart under the same load; then the paper's comparison and the hemicache sweeps.
    let mut rows = Vec::new();
    let mut peer_rows = Vec::new();
    let mut render_seconds = 0.0;
    let mut mitsuba = match &cmd.mitsuba_python {
        Some(_) => Some((0.0f64, 0usize, None::<String>)),
        None => None,
    };
    // Cycles without bpy is reported as not run, not as a failed bench (CI has no bpy).
    let mut cycles: Peer = cmd.cycles_python.as_ref().map(|py| match peers::bpy_missing(py) {
        Some(why) => (0.0, 0, Some(format!("Cycles not run: bpy missing ({why})")), true),
        None => (0.0, 0, None, false),
    });
    let mut render_error = None;
    for scene in &plan.curve_scenes {
        let runs: Vec<plan::Run> = plan.runs.iter().filter(|r| r.stage == "curve" && &r.scene == scene).cloned().collect();
        let t = Instant::now();
        match ctx.run_all(&runs) {
            Ok(v) => rows.extend(v),
            Err(e) => render_error = Some(format!("{e:#}")),
        }
        render_seconds += t.elapsed().as_secs_f64();
        if let (Some(py), Some((secs, n, err))) = (&cmd.mitsuba_python, mitsuba.as_mut()) {
            if err.is_none() {
                let t = Instant::now();
                match peers::run_mitsuba(py, &plan, scene, &mut ctx) {
                    Ok(v) => {
                        *n += v.len();
                        peer_rows.extend(v);
                    }
                    Err(e) => *err = Some(format!("{e:#}")),
                }
                *secs += t.elapsed().as_secs_f64();
            }
        }
        if let (Some(py), Some((secs, n, err, _))) = (&cmd.cycles_python, cycles.as_mut()) {
            if err.is_none() {
                let t = Instant::now();
                match peers::run_cycles(py, &plan, scene, &mut ctx) {
                    Ok(v) => {
                        *n += v.len();
                        peer_rows.extend(v);
                    }
                    Err(e) => *err = Some(format!("{e:#}")),
                }
                *secs += t.elapsed().as_secs_f64();
            }
        }
    }
    if render_error.is_none() {
        let rest: Vec<plan::Run> = plan.runs.iter().filter(|r| r.stage != "curve").cloned().collect();
        let t = Instant::now();
        match ctx.run_all(&rest) {
            Ok(v) => rows.extend(v),
            Err(e) => render_error = Some(format!("{e:#}")),
        }
        render_seconds += t.elapsed().as_secs_f64();
    }
    score::write_csv(&cmd.out.join("runs.csv"), &rows)?;
    stages.0.push(StageRecord {
        name: "renders".into(),
        status: if render_error.is_some() { "failed" } else { "ok" }.into(),
        note: render_error.unwrap_or_else(|| format!("{} runs → runs.csv", rows.len())),
        seconds: render_seconds,
    });
    match mitsuba {
        Some((secs, n, err)) => stages.0.push(StageRecord {
            name: "peers-mitsuba".into(),
            status: if err.is_some() { "failed" } else { "ok" }.into(),
            note: err.unwrap_or_else(|| format!("{n} Mitsuba renders timed in this run, each scene right after our curve runs on it")),
            seconds: secs,
        }),
        None => stages.skip("peers-mitsuba", "no --mitsuba-python given; peer curves come from the CSVs only"),
    }
    match cycles {
        Some((_, _, Some(why), true)) => stages.skip("peers-cycles", &why),
        Some((secs, n, err, _)) => stages.0.push(StageRecord {
            name: "peers-cycles".into(),
            status: if err.is_some() { "failed" } else { "ok" }.into(),
            note: err.unwrap_or_else(|| {
                format!("{n} Cycles renders (plain and + OIDN) timed in this run, each scene right after our curve runs on it")
            }),
            seconds: secs,
        }),
        None => stages.skip("peers-cycles", "Cycles not run: no --cycles-python given"),
    }

    // 2. Peer curves from CSVs (another day's timings: context, not ratios).
    if let Some(v) = stages.record("peers-csv", || {
        let v = peers::read_csvs(&plan.peer_csvs, &plan.curve_scenes)?;
        let n = v.len();
        Ok((v, format!("{n} points from {} file(s)", plan.peer_csvs.len())))
    }) {
        peer_rows.extend(v);
    }
    peers::write_csv(&cmd.out.join("peers.csv"), &peer_rows)?;

    // 3. Traversal: the renderer's BVH wrapper against bare obvhs, single-threaded.
    let trav = if cmd.curves_only {
        stages.skip("traversal", "--curves-only");
        Vec::new()
    } else {
        stages
            .record("traversal", || {
                let t = traversal::run(&plan, &cmd.scene_dir)?;
                traversal::write_csv(&cmd.out.join("traversal.csv"), &t)?;
                let n = t.len();
                Ok((t, format!("{n} measurements → traversal.csv")))
            })
            .unwrap_or_default()
    };

    // 3b. Production-sized scenes: generated 1M/5M-triangle textured meshes.
    let production = if cmd.curves_only {
        stages.skip("production", "--curves-only");
        Vec::new()
    } else {
        stages
            .record("production", || {
                let p = production::run(&plan)?;
                production::write_csv(&cmd.out.join("production.csv"), &p)?;
                let n = p.len();
                Ok((p, format!("{n} sizes → production.csv")))
            })
            .unwrap_or_default()
    };

    // 4. Charts.
    let farm = match &cmd.farm_csv {
        Some(p) => stages.record("farm", || {
            let f = charts::read_farm_csv(p)?;
            Ok((f, format!("{}", p.display())))
        }),
        None => {
            stages.skip("farm", "no --farm-csv given; the farm's own scaling benchmark is docs/FARM_BENCHMARKS.md");
            None
        }
    };
    let chart_list = stages
        .record("charts", || {
            let c = charts::draw_all(&cmd.out, &rows, &peer_rows, farm.as_deref())?;
            let n = c.len();
            Ok((c, format!("{n} charts (SVG + PNG)")))
        })
        .unwrap_or_default();

    // 5. The report.
    let report_path = cmd.report.clone().unwrap_or_else(|| cmd.out.join("BENCHMARKS.md"));
    let machine_after = report::Machine::probe();
    let total = started.elapsed().as_secs_f64();
    let stage_snapshot = stages.0.clone();
    stages.record("report", || {
        let input = report::Input {
            cmd: &cmd,
            plan: &plan,
            rows: &rows,
            peers: &peer_rows,
            traversal: &trav,
            production: &production,
            charts: &chart_list,
            stages: &stage_snapshot,
            machine_before: &machine_before,
            machine_after: &machine_after,
            total_seconds: total,
            report_path: &report_path,
            farm: farm.as_deref(),
        };
        report::write(&input)?;
        Ok(((), format!("{}", report_path.display())))
    });

    let json = serde_json::to_string_pretty(&stages.0)?;
    std::fs::write(cmd.out.join("stages.json"), json)?;
    eprintln!("bench: done in {total:.1} s; results in {}", cmd.out.display());
    if let Some(f) = stages.0.iter().find(|s| s.status == "failed") {
        bail!("stage {} failed: {}", f.name, f.note);
    }
    Ok(())
}
