//! `hemifarm bench --only-hd`: final frames at 1280×720 (issue 20 item 6) — path + OIDN (the
//! anchor), hemicache + OIDN, the hemicache alone, and Mitsuba, timed in this one run and
//! scored against Mitsuba references made once and cached.
//!
//! References: `tools/eval/reference.py --size 1280x720 --halves` (Mitsuba's path tracer,
//! independent passes split into halves A and B), run at `nice -n 19` when OUT/refs/hd has no
//! image for the scene, so its cost is paid once. A modest spp leaves the reference noisy, so
//! its floor is measured and subtracted: with R = (A + B)/2 and a candidate X independent of
//! it, E[relMSE(X, R)] ≈ relMSE(X, truth) + floor with floor ≈ relMSE(A, B)/4 (A − B has
//! four times R's noise variance). The table shows both the raw and the floor-subtracted
//! values; times to a target are read off the subtracted curve ([`crate::readings::time_to`]).

use crate::readings::{self, sig};
use crate::score;
use anyhow::{Context as _, Result, bail};
use hemifarm_render::film::Film;
use hemifarm_render::image_metrics::compare;
use hemifarm_render::{FrameOptions, LoadOptions, Method, RenderSettings, Scene, denoise, render_frame};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

pub const WIDTH: u32 = 1280;
pub const HEIGHT: u32 = 720;
/// The relMSE targets of issue 20's goals.
pub const TARGETS: [f64; 3] = [0.01, 0.003, 0.001];

/// What the HD stage renders and how its references are made.
#[derive(Clone, Debug)]
pub struct HdPlan {
    pub scenes: Vec<String>,
    pub path_oidn_spp: Vec<u32>,
    pub hemi_oidn_passes: Vec<u32>,
    pub hemi_passes: Vec<u32>,
    pub mitsuba_spp: Vec<u32>,
    /// Mitsuba's spp for a reference that is not cached yet, and its time limit per scene.
    pub ref_spp: u32,
    pub ref_seconds: f64,
    pub threads: usize,
}

/// A Mitsuba reference at 1280×720 and its own noise.
pub struct HdReference {
    pub film: Film,
    /// relMSE(A, B)/4 at full resolution and after the 8×8 downsample.
    pub floor: f64,
    pub floor_8x8: f64,
    pub spp: u32,
}

/// One timed, scored render.
#[derive(Clone, Debug, serde::Serialize)]
pub struct HdRow {
    pub scene: String,
    pub method: String,
    /// spp (path, Mitsuba) or passes (hemicache).
    pub amount: u32,
    pub seconds: f64,
    pub denoise_seconds: f64,
    pub relmse: f64,
    pub relmse_minus_floor: f64,
    pub relmse_8x8: f64,
    pub relmse_8x8_minus_floor: f64,
    pub mean_lum_ratio: f64,
}

/// The reference images of `scene` in `dir`: beauty, halves A and B.
fn reference_files(dir: &Path, scene: &str) -> [PathBuf; 3] {
    [dir.join(format!("{scene}.exr")), dir.join(format!("{scene}_a.exr")), dir.join(format!("{scene}_b.exr"))]
}

/// The cached reference of `scene`, rendered first by Mitsuba (low priority) if missing.
pub fn reference(plan: &HdPlan, python: Option<&Path>, scene_path: &Path, dir: &Path, scene: &str) -> Result<HdReference> {
    let files = reference_files(dir, scene);
    if !files.iter().all(|f| f.exists()) {
        let Some(py) = python else {
            bail!("no cached HD reference {} and no --mitsuba-python to render it", files[0].display());
        };
        std::fs::create_dir_all(dir)?;
        let script = crate::peers::script_path("reference.py")?;
        eprintln!(
            "bench: rendering the {WIDTH}×{HEIGHT} Mitsuba reference of {scene} ({} spp, ≤ {} s, nice 19)",
            plan.ref_spp, plan.ref_seconds
        );
        let o = Command::new("nice")
            .args(["-n", "19"])
            .arg(py)
            .arg(&script)
            .arg(scene_path)
            .args(["--size", &format!("{WIDTH}x{HEIGHT}"), "--halves", "--pass-spp", "32"])
            .args(["--spp", &plan.ref_spp.to_string(), "--time-limit", &plan.ref_seconds.to_string()])
            .env("EVAL_REF_DIR", dir)
            .output()
            .with_context(|| format!("cannot run {} {}", py.display(), script.display()))?;
        if !o.status.success() {
            bail!("{} failed on {scene}: {}", script.display(), String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or(""));
        }
    }
    let read = |p: &PathBuf| Film::read_exr(p).with_context(|| format!("HD reference {}", p.display()));
    let (film, a, b) = (read(&files[0])?, read(&files[1])?, read(&files[2])?);
    if (film.rect.w, film.rect.h) != (WIDTH, HEIGHT) {
        bail!("{} is {}×{}, not {WIDTH}×{HEIGHT}", files[0].display(), film.rect.w, film.rect.h);
    }
    let floor = compare(&a, &b)?.relmse / 4.0;
    let floor_8x8 = score::relmse_blocks(&a, &b) / 4.0;
    let meta: serde_json::Value =
        std::fs::read_to_string(dir.join("meta.json")).ok().and_then(|t| serde_json::from_str(&t).ok()).unwrap_or_default();
    let spp = meta[scene]["spp"].as_u64().unwrap_or(0) as u32;
    Ok(HdReference { film, floor, floor_8x8, spp })
}

fn scored(scene: &str, method: &str, amount: u32, seconds: f64, denoise_seconds: f64, film: &Film, r: &HdReference) -> Result<HdRow> {
    let m = compare(film, &r.film)?;
    let b = score::relmse_blocks(film, &r.film);
    Ok(HdRow {
        scene: scene.into(),
        method: method.into(),
        amount,
        seconds,
        denoise_seconds,
        relmse: m.relmse,
        relmse_minus_floor: m.relmse - r.floor,
        relmse_8x8: b,
        relmse_8x8_minus_floor: b - r.floor_8x8,
        mean_lum_ratio: m.mean_lum_ratio,
    })
}

/// Renders (and denoises, timed together, as a `--denoise` render is) one of our methods.
fn ours(scene: &Scene, s: &RenderSettings, threads: usize) -> Result<(Film, f64, f64)> {
    let opts = FrameOptions { threads, tile_size: 32, reverse_order: false };
    let t = Instant::now();
    let mut frame = render_frame(scene, s, &opts, &|_, _| {})?;
    let dn = crate::runner::denoise_timed(&mut frame.film, s.denoise, threads, true)?;
    Ok((frame.film, t.elapsed().as_secs_f64(), dn))
}

/// Every HD run on one scene.
pub fn run_scene(plan: &HdPlan, python: Option<&Path>, scene_path: &Path, name: &str, r: &HdReference) -> Result<Vec<HdRow>> {
    let scene = Scene::load(scene_path, &LoadOptions::default()).with_context(|| format!("{}", scene_path.display()))?;
    let size = |m: Method| RenderSettings { method: m, width: Some(WIDTH), height: Some(HEIGHT), ..Default::default() };
    // Warm the thread pool and OIDN's pipeline for this size, so the first timed run is not
    // charged for them (a farm coordinator or an animation pays that once).
    ours(&scene, &RenderSettings { spp: Some(1), denoise: true, ..size(Method::Path) }, plan.threads)?;
    let mut runs: Vec<(&str, u32, RenderSettings)> = Vec::new();
    for &spp in &plan.path_oidn_spp {
        runs.push(("path + OIDN", spp, RenderSettings { spp: Some(spp), denoise: true, ..size(Method::Path) }));
    }
    for &p in &plan.hemi_oidn_passes {
        runs.push(("hemicache + OIDN", p, RenderSettings { passes: Some(p), denoise: true, ..size(Method::Hemicache) }));
    }
    for &p in &plan.hemi_passes {
        runs.push(("hemicache", p, RenderSettings { passes: Some(p), ..size(Method::Hemicache) }));
    }
    let mut rows = Vec::new();
    for (method, amount, s) in runs {
        let (film, secs, dn) = ours(&scene, &s, plan.threads)?;
        let row = scored(name, method, amount, secs, dn, &film, r)?;
        eprintln!("bench: hd {name} {method} {amount}: {secs:.1} s relMSE {:.5} (−floor {:.5})", row.relmse, row.relmse_minus_floor);
        rows.push(row);
    }
    if let (Some(py), false) = (python, plan.mitsuba_spp.is_empty()) {
        rows.extend(mitsuba(plan, py, scene_path, name, r)?);
    }
    Ok(rows)
}

/// Mitsuba at `plan.mitsuba_spp`, timed by tools/eval/peer_mitsuba.py (best of two, after an
/// untimed warm-up) with seeds far from the reference's pass seeds.
fn mitsuba(plan: &HdPlan, py: &Path, scene_path: &Path, name: &str, r: &HdReference) -> Result<Vec<HdRow>> {
    let spp: Vec<String> = plan.mitsuba_spp.iter().map(u32::to_string).collect();
    let args = ["--spp".to_string(), spp.join(","), "--size".into(), format!("{WIDTH}x{HEIGHT}"), "--seed".into(), "100000".into()];
    let mut rows = Vec::new();
    for (rec, film) in crate::peers::run_driver(py, "peer_mitsuba.py", scene_path, &args)? {
        let get = |k: &str| rec.get(k).with_context(|| format!("peer_mitsuba.py: no {k} column"));
        let spp: u32 = get("spp")?.parse()?;
        let secs: f64 = get("seconds")?.parse()?;
        rows.push(scored(name, "Mitsuba", spp, secs, 0.0, &film, r)?);
    }
    Ok(rows)
}

/// The Markdown tables: every run, then each method's time to the targets.
pub fn markdown(rows: &[HdRow], refs: &[(String, &HdReference)], command: &str, load: (&str, &str)) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "```\n{command}\n```\n");
    let _ = writeln!(
        s,
        "Load average before: {}; after: {}. Times are wall seconds of this one run (render + OIDN where denoised).\n",
        load.0, load.1
    );
    let _ = writeln!(s, "| scene | reference spp | floor relMSE | floor 8×8 |\n|---|---:|---:|---:|");
    for (name, r) in refs {
        let _ = writeln!(s, "| {name} | {} | {} | {} |", r.spp, sig(r.floor, 3), sig(r.floor_8x8, 3));
    }
    let _ = writeln!(
        s,
        "\n| scene | method | spp / passes | s | denoise s | relMSE | relMSE − floor | 8×8 | 8×8 − floor | mean-lum ratio |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {:.1} | {} | {} | {} | {} | {:.4} |",
            r.scene,
            r.method,
            r.amount,
            r.seconds,
            r.denoise_seconds,
            sig(r.relmse, 3),
            sig(r.relmse_minus_floor, 3),
            sig(r.relmse_8x8, 3),
            sig(r.relmse_8x8_minus_floor, 3),
            r.mean_lum_ratio
        );
    }
    let _ = writeln!(
        s,
        "\nTime to relMSE − floor ≤ target (s; `~` extrapolated with slope −1 past the last point, `≤` already at the cheapest point):\n"
    );
    let _ = writeln!(s, "| scene | method | {} |\n|---|---|---:|---:|---:|", TARGETS.map(|t| format!("→ {t}")).join(" | "));
    let mut keys: Vec<(String, String)> = Vec::new();
    for r in rows {
        let k = (r.scene.clone(), r.method.clone());
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (scene, method) in keys {
        // A point below the floor has reached every target the floor hides: keep it, tiny.
        let curve: Vec<(f64, f64)> =
            rows.iter().filter(|r| r.scene == scene && r.method == method).map(|r| (r.seconds, r.relmse_minus_floor.max(1e-9))).collect();
        let cells: Vec<String> = TARGETS.iter().map(|&t| readings::time_to(&curve, t).show(3)).collect();
        let _ = writeln!(s, "| {scene} | {method} | {} |", cells.join(" | "));
    }
    s
}

/// `--only-hd`: every scene's reference (cached or made now), its runs, OUT/hd.md and OUT/hd.csv.
pub fn run(cmd: &crate::cmd::BenchCmd) -> Result<String> {
    let plan = HdPlan {
        scenes: cmd.scenes.clone().unwrap_or_else(|| vec!["room".into(), "hall".into()]),
        path_oidn_spp: cmd.hd_path_spp.clone(),
        hemi_oidn_passes: cmd.hd_hemi_oidn_passes.clone(),
        hemi_passes: cmd.hd_hemi_passes.clone(),
        mitsuba_spp: cmd.hd_mitsuba_spp.clone(),
        ref_spp: cmd.hd_ref_spp,
        ref_seconds: cmd.hd_ref_seconds,
        threads: cmd.threads,
    };
    denoise::check_available()?;
    let load = crate::procfs::load_average;
    let before = load();
    let dir = cmd.out.join("refs/hd");
    let py = cmd.mitsuba_python.as_deref();
    let mut refs = Vec::new();
    let mut rows = Vec::new();
    for name in &plan.scenes {
        let path = cmd.scene_dir.join(format!("{name}.gltf"));
        let r = reference(&plan, py, &path, &dir, name)?;
        rows.extend(run_scene(&plan, py, &path, name, &r)?);
        refs.push((name.clone(), r));
    }
    let list = |v: &[u32]| v.iter().map(u32::to_string).collect::<Vec<_>>().join(",");
    let command = format!(
        "hemifarm bench --only-hd --scenes {} --hd-path-spp {} --hd-hemi-oidn-passes {} --hd-hemi-passes {} --hd-mitsuba-spp {}{} --threads {} --out {}",
        plan.scenes.join(","),
        list(&plan.path_oidn_spp),
        list(&plan.hemi_oidn_passes),
        list(&plan.hemi_passes),
        list(&plan.mitsuba_spp),
        py.map(|p| format!(" --mitsuba-python {}", p.display())).unwrap_or_default(),
        cmd.threads,
        cmd.out.display()
    );
    let refs_view: Vec<(String, &HdReference)> = refs.iter().map(|(n, r)| (n.clone(), r)).collect();
    let md = markdown(&rows, &refs_view, &command, (&before, &load()));
    std::fs::write(cmd.out.join("hd.md"), &md)?;
    crate::csvfile::write(&cmd.out.join("hd.csv"), &rows)?;
    Ok(md)
}
