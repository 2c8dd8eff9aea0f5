//! Peers: curves from the eval kit's CSVs (measured on another day: context, not ratios), and
//! Mitsuba and Cycles (plain and + OIDN) timed in this same run by `tools/eval/peer_mitsuba.py`
//! and `tools/eval/peer_cycles.py`, their images scored by our own metric code so every
//! renderer is judged alike.

use crate::plan::Plan;
use crate::runner::Context;
use anyhow::{Context as _, Result, bail};
use hemifarm_render::film::Film;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(Clone, Debug, serde::Serialize)]
pub struct PeerRow {
    pub renderer: String,
    pub variant: String,
    pub scene: String,
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub seconds: f64,
    pub rmse: f64,
    pub relmse: f64,
    #[serde(rename = "flip_ldr")]
    pub flip: f64,
    pub mean_lum_ratio: f64,
    /// `same-run` or `csv:<file>`.
    pub source: String,
    /// relMSE after an 8×8 box downsample (NaN where a CSV lacks the column).
    pub relmse_8x8: f64,
}

impl PeerRow {
    pub fn same_run(&self) -> bool {
        self.source == "same-run"
    }

    /// Series label in charts and tables.
    pub fn series(&self) -> String {
        if self.same_run() { format!("{} (this run)", self.renderer) } else { format!("{} (csv)", self.renderer) }
    }
}

fn num<T: std::str::FromStr>(r: &HashMap<String, String>, k: &str, path: &Path) -> Result<T> {
    let v = r.get(k).with_context(|| format!("{}: no column {k}", path.display()))?;
    v.trim().parse().map_err(|_| anyhow::anyhow!("{}: column {k}: cannot parse {v:?}", path.display()))
}

/// Peer curves in the eval kit's format, for the scenes the bench charts.
pub fn read_csvs(paths: &[PathBuf], scenes: &[String]) -> Result<Vec<PeerRow>> {
    let mut out = Vec::new();
    for p in paths {
        for r in crate::csvfile::read_records(p)? {
            let scene = r.get("scene").cloned().unwrap_or_default();
            if !scenes.contains(&scene) {
                continue;
            }
            out.push(PeerRow {
                renderer: r.get("renderer").cloned().unwrap_or_default(),
                variant: r.get("variant").cloned().unwrap_or_default(),
                scene,
                width: num(&r, "width", p)?,
                height: num(&r, "height", p)?,
                spp: num(&r, "spp", p)?,
                seconds: num(&r, "seconds", p)?,
                rmse: num(&r, "rmse", p)?,
                relmse: num(&r, "relmse", p)?,
                flip: num(&r, "flip_ldr", p).unwrap_or(f64::NAN),
                mean_lum_ratio: num(&r, "mean_lum_ratio", p)?,
                relmse_8x8: num(&r, "relmse_8x8", p).unwrap_or(f64::NAN),
                source: format!("csv:{}", p.file_name().map(|s| s.to_string_lossy().to_string()).unwrap_or_default()),
            });
        }
    }
    Ok(out)
}

/// Where a peer driver of the eval kit lives: beside the working directory's tools/, else the
/// source tree's.
pub fn script_path(name: &str) -> Result<PathBuf> {
    let here = Path::new("tools/eval").join(name);
    if here.exists() {
        return Ok(here);
    }
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/eval").join(name);
    if src.exists() {
        return Ok(src);
    }
    bail!("tools/eval/{name} not found: run the bench from the repository root")
}

/// Times Mitsuba on `scene` now, and scores its images with our metric code.
pub fn run_mitsuba(python: &Path, plan: &Plan, scene: &String, ctx: &mut Context) -> Result<Vec<PeerRow>> {
    run_script(python, "peer_mitsuba.py", &[("--spp", join(&plan.mitsuba_spp))], plan, scene, ctx)
}

/// Times Cycles on `scene` now, plain and + OIDN, with the peers' threads, and scores its
/// images with our metric code.
pub fn run_cycles(python: &Path, plan: &Plan, scene: &String, ctx: &mut Context) -> Result<Vec<PeerRow>> {
    let args = [("--spp", join(&plan.cycles_spp)), ("--threads", plan.peer_threads.to_string()), ("--variants", "plain,oidn".into())];
    run_script(python, "peer_cycles.py", &args, plan, scene, ctx)
}

/// Why Cycles cannot run with `python`, if it cannot: `None` when `import bpy` works.
pub fn bpy_missing(python: &Path) -> Option<String> {
    match Command::new(python).args(["-c", "import bpy"]).output() {
        Ok(o) if o.status.success() => None,
        Ok(o) => Some(format!(
            "{} -c 'import bpy' failed: {}",
            python.display(),
            String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or("").trim()
        )),
        Err(e) => Some(format!("cannot run {}: {e}", python.display())),
    }
}

fn join(spp: &[u32]) -> String {
    spp.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(",")
}

/// Runs the peer driver `name` (tools/eval) on `scene_path` with `args`, its images written to a
/// temporary directory: its stdout's CSV records (renderer, variant, scene, width, height,
/// spp, seconds, …, exr), each with its image read back; the images are removed.
pub fn run_driver(python: &Path, name: &str, scene_path: &Path, args: &[String]) -> Result<Vec<(HashMap<String, String>, Film)>> {
    let script = script_path(name)?;
    let dir = std::env::temp_dir().join(format!("hemifarm-bench-{}-{}", name.trim_end_matches(".py"), std::process::id()));
    let o = Command::new(python)
        .arg(&script)
        .arg(scene_path)
        .arg("--out")
        .arg(&dir)
        .args(args)
        .output()
        .with_context(|| format!("cannot run {} {}", python.display(), script.display()))?;
    if !o.status.success() {
        bail!(
            "{} failed on {}: {}",
            script.display(),
            scene_path.display(),
            String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or("")
        );
    }
    let text = String::from_utf8_lossy(&o.stdout);
    let Some(start) = text.find("renderer,") else { bail!("{name} printed no CSV header") };
    let mut out = Vec::new();
    for r in crate::csvfile::parse_records(&text[start..], name)? {
        let exr = PathBuf::from(r.get("exr").with_context(|| format!("{name}: no exr column"))?);
        let film = Film::read_exr(&exr).with_context(|| format!("{name} image {}", exr.display()))?;
        let _ = std::fs::remove_file(&exr);
        out.push((r, film));
    }
    let _ = std::fs::remove_dir(&dir);
    Ok(out)
}

/// Runs a peer driver on `scene` and scores each image it wrote against the scene's reference.
fn run_script(python: &Path, name: &str, args: &[(&str, String)], plan: &Plan, scene: &String, ctx: &mut Context) -> Result<Vec<PeerRow>> {
    let mut flags: Vec<String> = args.iter().flat_map(|(k, v)| [k.to_string(), v.clone()]).collect();
    if plan.quick {
        flags.extend(["--res".to_string(), "64".to_string()]);
    }
    let records = run_driver(python, name, &ctx.scene_path(scene), &flags)?;
    ctx.reference(scene)?;
    let p = Path::new(name);
    let mut out = Vec::new();
    for (r, film) in records {
        let s = ctx.score(&film, &ctx.refs()[scene], plan.tile)?;
        out.push(PeerRow {
            renderer: r.get("renderer").cloned().unwrap_or_default(),
            variant: r.get("variant").cloned().unwrap_or_default(),
            scene: scene.clone(),
            width: num(&r, "width", p)?,
            height: num(&r, "height", p)?,
            spp: num(&r, "spp", p)?,
            seconds: num(&r, "seconds", p)?,
            rmse: s.rmse,
            relmse: s.relmse,
            flip: s.flip,
            mean_lum_ratio: s.mean_lum_ratio,
            relmse_8x8: s.relmse_8x8,
            source: "same-run".into(),
        });
    }
    Ok(out)
}

/// The peer rows as OUT/peers.csv (one column per [`PeerRow`] field, in order).
pub fn write_csv(path: &Path, rows: &[PeerRow]) -> Result<()> {
    crate::csvfile::write(path, rows)
}
