//! Runs the plan: loads each scene once, finds its reference (an EXR in `--ref-dir`, else our
//! own high-spp path render cached in OUT/refs), renders each planned run in this process,
//! times it (wall clock around `render_frame`, scene loading excluded) and scores it.

use crate::cmd::BenchCmd;
use crate::plan::{Plan, Run};
use crate::score::{self, Row};
use anyhow::{Context as _, Result};
use hemifarm_render::film::Film;
use hemifarm_render::{FrameOptions, LoadOptions, RenderSettings, Scene, render_frame};
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;

/// A reference image and where it came from.
pub struct Reference {
    pub film: Film,
    pub source: String,
}

pub struct Context {
    scene_dir: PathBuf,
    ref_dir: PathBuf,
    out: PathBuf,
    own_ref_spp: u32,
    threads: usize,
    scenes: HashMap<String, Scene>,
    refs: HashMap<String, Reference>,
    /// Rows by (scene, settings, tile): renders are deterministic, so a sweep point equal to the
    /// defaults reuses the default run's render (and its one timing) instead of repeating it.
    done: HashMap<String, Row>,
}

/// Seed of our own references: distinct from the runs' seed 0, so a reference never shares
/// samples with a candidate.
const REFERENCE_SEED: u64 = 0x5eed_0f_4ef;

impl Context {
    pub fn new(cmd: &BenchCmd, plan: &Plan) -> Context {
        Context {
            scene_dir: cmd.scene_dir.clone(),
            ref_dir: cmd.ref_dir.clone(),
            out: cmd.out.clone(),
            own_ref_spp: plan.own_ref_spp,
            threads: plan.threads,
            scenes: HashMap::new(),
            refs: HashMap::new(),
            done: HashMap::new(),
        }
    }

    pub fn scene_path(&self, name: &str) -> PathBuf {
        self.scene_dir.join(format!("{name}.gltf"))
    }

    pub fn scene(&mut self, name: &str) -> Result<&Scene> {
        if !self.scenes.contains_key(name) {
            let p = self.scene_path(name);
            let scene = Scene::load(&p, &LoadOptions::default()).with_context(|| format!("bench scene {}", p.display()))?;
            // Warm caches and the thread pool so the first timed run is not penalised.
            let warm = RenderSettings { width: Some(16), height: Some(16), spp: Some(1), ..Default::default() };
            render_frame(&scene, &warm, &FrameOptions { threads: self.threads, ..Default::default() }, &|_, _| {})?;
            self.scenes.insert(name.to_string(), scene);
        }
        Ok(&self.scenes[name])
    }

    /// The scene's reference: `--ref-dir/<scene>.exr`, else our own path render at the
    /// scene's resolution (cached in OUT/refs, rendered once).
    pub fn reference(&mut self, name: &str) -> Result<&Reference> {
        if !self.refs.contains_key(name) {
            let given = self.ref_dir.join(format!("{name}.exr"));
            let r = if given.exists() {
                let film = Film::read_exr(&given).with_context(|| format!("reference {}", given.display()))?;
                Reference { film, source: format!("mitsuba:{}", given.display()) }
            } else {
                let spp = self.own_ref_spp;
                let threads = self.threads;
                let dir = self.out.join("refs");
                self.scene(name)?;
                let scene = &self.scenes[name];
                let (w, h) = RenderSettings::default().resolve_size(scene);
                std::fs::create_dir_all(&dir)?;
                let cached = dir.join(format!("{name}_{w}x{h}_{spp}spp.exr"));
                let film = if cached.exists() {
                    Film::read_exr(&cached).with_context(|| format!("cached reference {}", cached.display()))?
                } else {
                    eprintln!("bench: no {} — rendering our own path reference at {spp} spp", given.display());
                    let s = RenderSettings { spp: Some(spp), seed: REFERENCE_SEED, width: Some(w), height: Some(h), ..Default::default() };
                    let f = render_frame(scene, &s, &FrameOptions { threads, ..Default::default() }, &|_, _| {})?.film;
                    f.write_exr(&cached)?;
                    f
                };
                Reference { film, source: format!("own-path:{spp}spp") }
            };
            self.refs.insert(name.to_string(), r);
        }
        Ok(&self.refs[name])
    }

    pub fn run_all(&mut self, runs: &[Run]) -> Result<Vec<Row>> {
        let mut rows = Vec::with_capacity(runs.len());
        for (i, run) in runs.iter().enumerate() {
            let row = self.run_one(run).with_context(|| format!("run {} {} {} {}", run.stage, run.scene, run.label, run.settings.spp()))?;
            eprintln!(
                "bench: [{}/{}] {:<10} {:<9} {:<20} {:>4}x{:<4} spp {:>3}: {:7.2} s relMSE {:.5} lum {:.4}",
                i + 1,
                runs.len(),
                row.stage,
                row.scene,
                row.setting,
                row.width,
                row.height,
                row.spp,
                row.seconds,
                row.relmse,
                row.mean_lum_ratio
            );
            rows.push(row);
        }
        Ok(rows)
    }

    pub fn run_one(&mut self, run: &Run) -> Result<Row> {
        let key = format!("{}|{}|{}", run.scene, serde_json::to_string(&run.settings)?, run.tile);
        if let Some(r) = self.done.get(&key) {
            return Ok(Row { stage: run.stage.into(), setting: run.label.clone(), shared: 1, ..r.clone() });
        }
        let row = self.render_and_score(run)?;
        self.done.insert(key, row.clone());
        Ok(row)
    }

    fn render_and_score(&mut self, run: &Run) -> Result<Row> {
        let threads = self.threads;
        self.scene(&run.scene)?;
        self.reference(&run.scene)?;
        let scene = &self.scenes[&run.scene];
        let opts = FrameOptions { threads, tile_size: run.tile, reverse_order: false };
        // Renders are deterministic, so a repeat changes only the timing: keep the fastest,
        // the one least disturbed by other processes.
        // A denoised run's time includes OIDN (as Cycles + OIDN's does): the denoiser's cost is
        // part of what a time-to-target comparison measures.
        let mut best: Option<(hemifarm_render::Frame, f64, f64)> = None;
        for _ in 0..run.repeats.max(1) {
            let cpu0 = process_cpu_seconds();
            let mut frame = render_frame(scene, &run.settings, &opts, &|_, _| {})?;
            let denoise = denoise_timed(&mut frame.film, run.settings.denoise, threads, true)?;
            frame.seconds += denoise;
            let cpu = process_cpu_seconds() - cpu0;
            if best.as_ref().is_none_or(|b| frame.seconds < b.0.seconds) {
                best = Some((frame, cpu, denoise));
            }
        }
        let (frame, cpu, denoise) = best.expect("at least one render");
        let reference = &self.refs[&run.scene];
        let s = &run.settings;
        let (w, h) = (frame.film.rect.w, frame.film.rect.h);
        let mut row = self.score(&frame.film, reference, run.tile)?;
        let j = frame.stats.to_json(frame.seconds, w, h, s.spp(), s.method.name());
        let st = &frame.stats;
        let thread_seconds = st.projection_seconds + st.tracing_seconds + st.other_seconds;
        row.stage = run.stage.into();
        row.scene = run.scene.clone();
        row.method = s.method.name().into();
        row.setting = run.label.clone();
        row.width = w;
        row.height = h;
        row.spp = s.spp();
        row.max_depth = s.max_depth;
        row.cells_z = s.cells_z;
        row.cells_phi = s.cells_phi;
        row.cache_capacity = s.cache_capacity();
        row.seconds = frame.seconds;
        row.cpu_seconds = cpu;
        row.denoise_seconds = denoise;
        row.rays_camera = st.rays.camera;
        row.rays_hemisphere = st.rays.hemisphere;
        row.rays_path = st.rays.path;
        row.rays_shadow = st.rays.shadow;
        row.rays_total = st.rays.total();
        row.rays_per_pixel = j["rays_per_pixel"].as_f64().unwrap_or(0.0);
        row.cells_traced_per_pixel = j["cells_traced_per_pixel"].as_f64().unwrap_or(0.0);
        row.cells_traced_fraction = st.cells_traced_fraction();
        row.cache_hit_ratio = st.cache_hit_ratio();
        row.points_projected_per_pixel = st.points_projected_per_pixel();
        row.projection_share = j["time"]["projection_share"].as_f64().unwrap_or(0.0);
        row.tracing_share = if thread_seconds > 0.0 { st.tracing_seconds / thread_seconds } else { 0.0 };
        row.threads = if threads == 0 { rayon::current_num_threads() } else { threads };
        row.tile = run.tile;
        Ok(row)
    }

    /// Scores a film against a reference (either may be the larger by an integer factor).
    pub fn score(&self, film: &Film, reference: &Reference, tile: u32) -> Result<Row> {
        let r = score::reference_for(film, &reference.film)?;
        let m = hemifarm_render::image_metrics::compare(film, &r)?;
        let (seam, interior) = score::seam_split(film, &r, tile);
        Ok(Row {
            relmse: m.relmse,
            rmse: m.rmse,
            mean_lum_ratio: m.mean_lum_ratio,
            flip: score::flip(film, &r),
            seam_relmse: seam,
            interior_relmse: interior,
            relmse_8x8: score::relmse_blocks(film, &r),
            reference: reference.source.clone(),
            ..Default::default()
        })
    }

    pub fn refs(&self) -> &HashMap<String, Reference> {
        &self.refs
    }
}

/// User + system CPU seconds of this process so far; 0 where /proc is not available.
pub fn process_cpu_seconds() -> f64 {
    crate::procfs::cpu_seconds(crate::procfs::Who::Me)
}

/// Denoises `film` if `denoise` is set (with the process's cached OIDN pipeline, or a fresh one
/// as a one-frame `hemifarm render --denoise` pays for): the wall seconds it took, 0 if not.
pub fn denoise_timed(film: &mut hemifarm_render::film::Film, denoise: bool, threads: usize, cached: bool) -> Result<f64> {
    if !denoise {
        return Ok(0.0);
    }
    let t = Instant::now();
    if cached {
        hemifarm_render::denoise::denoise_film(film, threads)
    } else {
        hemifarm_render::denoise::denoise_film_uncached(film, threads, Default::default())
    }
    .context("denoise")?;
    Ok(t.elapsed().as_secs_f64())
}
