//! The hemicache carried across the frames of a chunk (`temporal_chunk`, issue 22 item 1): a
//! chunk's first frame is the per-frame render bit for bit; a carried frame is the same bits
//! whether the frame loop carried the tiles from the frame before, the frame was rendered alone
//! (its chunk's earlier frames rendered first), or each tile was rendered as a farm worker does
//! it; carrying reuses the frame before's points (fewer cells traced); settings it cannot
//! carry are refused naming the field.

mod common;
use common::*;
use hemifarm_render::film::Film;
use hemifarm_render::integrator::hemicache::temporal::{self, FrameCarry};
use hemifarm_render::passes::BIAS_CHANNELS;
use hemifarm_render::render::{render_frame_carried, repose};
use hemifarm_render::tile::channel_names;
use hemifarm_render::{FrameOptions, FrameTime, LoadOptions, Method, Rect, RenderSettings, Scene, plan_tiles, render_frame};

const CUBE: &str = "room_moving_cube.gltf";
const CAMERA: &str = "room_camera_move.gltf";

fn settings(frame: u32, k: u32) -> RenderSettings {
    RenderSettings {
        width: Some(32),
        height: Some(32),
        spp: Some(2),
        method: Method::Hemicache,
        cells_z: 8,
        cells_phi: 16,
        max_depth: 4,
        frame: Some(frame),
        temporal_chunk: k,
        ..RenderSettings::default()
    }
}

const OPTS: FrameOptions = FrameOptions { threads: 2, tile_size: 16, reverse_order: false };

fn bits(film: &Film) -> Vec<(String, Vec<u32>)> {
    film.channels.iter().map(|c| (c.name.clone(), c.data.iter().map(|v| v.to_bits()).collect())).collect()
}

fn rgb_mean(film: &Film) -> f64 {
    film.channels[..3].iter().flat_map(|c| c.data.iter()).map(|&v| v as f64).sum::<f64>() / (3 * film.channels[0].data.len()) as f64
}

#[test]
fn a_chunks_first_frame_is_the_per_frame_render() {
    for name in [CUBE, CAMERA] {
        let scene = frame(name, 8);
        let alone = render_frame(&scene, &settings(8, 1), &OPTS, &|_, _| {}).unwrap();
        // Frame 8 starts a chunk of 4: nothing is carried into it.
        let first = render_frame(&scene, &settings(8, 4), &OPTS, &|_, _| {}).unwrap();
        assert_eq!(bits(&first.film), bits(&alone.film), "{name}");
    }
}

#[test]
fn a_carried_frame_is_the_same_whoever_renders_it() {
    let k = 4;
    // The frame loop: frames 4..=6 in turn, the scene loaded per frame, the tiles carried.
    let mut carry = FrameCarry::default();
    let mut looped = Vec::new();
    for f in 4..=6 {
        let scene = frame(CUBE, f);
        let out = render_frame_carried(&scene, &settings(f, k), &OPTS, &mut carry, &|at| repose(&scene, at), &|_, _| {}).unwrap();
        assert_eq!(carry.frame(), Some(f));
        looped.push(out.film);
    }
    let scenes: Vec<Scene> = (4..=6).map(|f| frame(CUBE, f)).collect();
    // Frame 6 alone: its chunk's frames 4 and 5 are posed and rendered first.
    let alone = render_frame(&scenes[2], &settings(6, k), &OPTS, &|_, _| {}).unwrap();
    assert_eq!(bits(&alone.film), bits(&looped[2]), "frame 6 alone");
    // In reverse tile order (the tiles carry independently).
    let reversed = render_frame(&scenes[2], &settings(6, k), &FrameOptions { reverse_order: true, ..OPTS }, &|_, _| {}).unwrap();
    assert_eq!(bits(&reversed.film), bits(&looped[2]), "reverse tile order");
    // A farm worker that holds nothing: each tile after the chunk's earlier frames of it.
    assert_eq!(temporal::earlier_frames(&settings(6, k)), 4..6);
    let chunk: Vec<&Scene> = scenes.iter().collect();
    let full = Rect { x: 0, y: 0, w: 32, h: 32 };
    let mut film = Film::new(full, &channel_names(Method::Hemicache));
    for rect in plan_tiles(32, 32, 16) {
        film.blit(&temporal::render_tile_chunk(&chunk, &settings(6, k), rect, 0).film);
    }
    assert_eq!(bits(&film.without(&BIAS_CHANNELS)), bits(&looped[2]), "per tile, as a worker");
    // And the carry changed the frame: it is not the per-frame render.
    let per_frame = render_frame(&scenes[2], &settings(6, 1), &OPTS, &|_, _| {}).unwrap();
    assert_ne!(bits(&per_frame.film), bits(&looped[2]));
}

#[test]
fn carried_points_are_reused_and_the_image_stays_the_same_on_average() {
    // The camera move: nothing in the room moves, so every point not too old stays.
    let k = 8;
    let (mut carried_traced, mut fresh_traced) = (0u64, 0u64);
    let mut carry = FrameCarry::default();
    for f in 0..4 {
        let scene = frame(CAMERA, f);
        let s = RenderSettings { width: Some(48), height: Some(48), ..settings(f, k) };
        let c = render_frame_carried(&scene, &s, &OPTS, &mut carry, &|at| repose(&scene, at), &|_, _| {}).unwrap();
        let p = render_frame(&scene, &RenderSettings { temporal_chunk: 1, ..s.clone() }, &OPTS, &|_, _| {}).unwrap();
        if f > 0 {
            carried_traced += c.stats.cells_traced;
            fresh_traced += p.stats.cells_traced;
            let (a, b) = (rgb_mean(&c.film), rgb_mean(&p.film));
            assert!((a / b - 1.0).abs() < 0.05, "frame {f}: carried mean {a} vs per-frame {b}");
        }
    }
    assert!((carried_traced as f64) < 0.8 * fresh_traced as f64, "cells traced: carried {carried_traced}, per frame {fresh_traced}");
}

#[test]
fn temporal_chunk_is_refused_where_it_cannot_carry() {
    let ok = settings(3, 4);
    assert!(ok.validate().is_ok());
    for (bad, expect) in [
        (RenderSettings { temporal_chunk: 0, ..ok.clone() }, "temporal_chunk 0 must be within 1..=32"),
        (RenderSettings { temporal_chunk: 33, ..ok.clone() }, "within 1..=32"),
        (RenderSettings { refine_every: 4, ..ok.clone() }, "needs refine_every 0"),
        (RenderSettings { reuse: hemifarm_render::settings::Reuse::Control, ..ok.clone() }, "needs reuse paper"),
        (RenderSettings { passes: Some(2), ..ok.clone() }, "needs a single pass"),
    ] {
        let e = bad.validate().unwrap_err();
        assert!(e.contains(expect), "{e}");
    }
    // Left out of JSON at 1, so settings written before it existed stay the same.
    let json = serde_json::to_value(settings(3, 1)).unwrap();
    assert!(json.get("temporal_chunk").is_none(), "{json}");
    assert_eq!(serde_json::to_value(&ok).unwrap()["temporal_chunk"], 4);
}

/// This process's CPU time (user + system) in seconds, from /proc/self/stat (Linux, 100 Hz ticks).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap();
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) / 100.0
}

/// relMSE over R, G, B of the pixels `mask` keeps (all with `None`).
fn relmse(film: &Film, reference: &Film, mask: Option<&[bool]>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for c in 0..3 {
        for (i, (&x, &r)) in film.channels[c].data.iter().zip(&reference.channels[c].data).enumerate() {
            if mask.is_none_or(|m| m[i]) {
                sum += hemifarm_render::image_metrics::relmse_term(x as f64, r as f64);
                n += 1;
            }
        }
    }
    sum / n.max(1) as f64
}

/// The pixels whose centre sees a moving instance (the moving object itself).
fn moving_mask(scene: &Scene, s: &RenderSettings) -> Vec<bool> {
    let (w, h) = s.resolve_size(scene);
    let cam = scene.view(s);
    let moving: Vec<(u32, u32)> =
        scene.bvh.instances().iter().filter(|p| p.to_object.is_some()).map(|p| (p.first, p.first + p.blas.len() as u32)).collect();
    (0..w * h)
        .map(|i| {
            let (o, d) = cam.ray(w, h, (i % w) as f32 + 0.5, (i / w) as f32 + 0.5);
            scene.bvh.intersect(o, d, f32::INFINITY).is_some_and(|hit| moving.iter().any(|&(a, b)| (a..b).contains(&hit.prim)))
        })
        .collect()
}

fn env_u32(name: &str, default: u32) -> u32 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// docs/ANIMATION.md "A cache across frames": CPU per frame and relMSE of the hemicache carried
/// across chunks of K frames against every frame from an empty cache (at its default spp and at
/// half of it, for the CPU at equal relMSE), against a path-traced reference every few frames.
/// Scenes: the two shipped animations, and a moving light when `HEMIFARM_MOVING_LIGHT` names one.
#[test]
#[ignore]
fn temporal_table() {
    let size = env_u32("HEMIFARM_TEMPORAL_SIZE", 256);
    let frames = env_u32("HEMIFARM_TEMPORAL_FRAMES", 48);
    let every = env_u32("HEMIFARM_TEMPORAL_REF_EVERY", 8);
    let ref_spp = env_u32("HEMIFARM_TEMPORAL_REF_SPP", 256);
    let ks: Vec<u32> = std::env::var("HEMIFARM_TEMPORAL_K").unwrap_or("16".into()).split(',').map(|k| k.parse().unwrap()).collect();
    let mut scenes = vec![scenes_dir().join(CAMERA), scenes_dir().join(CUBE)];
    if let Ok(p) = std::env::var("HEMIFARM_MOVING_LIGHT") {
        scenes.push(p.into());
    }
    let opts = FrameOptions { threads: 2, ..FrameOptions::default() };
    println!(
        "| scene | cache | spp | CPU s/frame | relMSE | relMSE on the moving object | CPU at equal relMSE vs per frame, spp 8 | cells traced per hemisphere | projection share of tile time |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|");
    for path in scenes {
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let base = |f: u32| RenderSettings {
            width: Some(size),
            height: Some(size),
            method: Method::Hemicache,
            frame: Some(f),
            ..RenderSettings::default()
        };
        let load = |f: u32| Scene::load_frame(&path, &LoadOptions::default(), FrameTime::frame(f)).unwrap();
        let ref_frames: Vec<u32> = (0..frames).filter(|f| f % every == every - 1).collect();
        let refs: Vec<(Film, Vec<bool>)> = ref_frames
            .iter()
            .map(|&f| {
                let scene = load(f);
                let s = RenderSettings { method: Method::Path, spp: Some(ref_spp), seed: 1_000_003, ..base(f) };
                (render_frame(&scene, &s, &opts, &|_, _| {}).unwrap().film, moving_mask(&scene, &s))
            })
            .collect();
        let mut rows = vec![("per frame".to_string(), 1, 8), ("per frame".to_string(), 1, 4)];
        rows.extend(ks.iter().map(|&k| (format!("carried, K = {k}"), k, 8)));
        let mut baseline = None;
        for (label, k, spp) in rows {
            let (mut cpu, mut err, mut obj, mut obj_n) = (0.0, 0.0, 0.0, 0);
            let mut stats = hemifarm_render::stats::RenderStats::default();
            let mut carry = FrameCarry::default();
            let mut scene = load(0);
            for f in 0..frames {
                if f > 0 {
                    scene = repose(&scene, FrameTime::frame(f)).unwrap();
                }
                let s = RenderSettings { spp: Some(spp), temporal_chunk: k, ..base(f) };
                let t = cpu_seconds();
                let out = match k {
                    1 => render_frame(&scene, &s, &opts, &|_, _| {}),
                    _ => render_frame_carried(&scene, &s, &opts, &mut carry, &|at| repose(&scene, at), &|_, _| {}),
                };
                let out = out.unwrap();
                cpu += cpu_seconds() - t;
                stats.add(&out.stats);
                if let Some(i) = ref_frames.iter().position(|&r| r == f) {
                    err += relmse(&out.film, &refs[i].0, None);
                    if refs[i].1.iter().any(|&m| m) {
                        obj += relmse(&out.film, &refs[i].0, Some(&refs[i].1));
                        obj_n += 1;
                    }
                }
            }
            let (cpu, err) = (cpu / frames as f64, err / ref_frames.len() as f64);
            let obj = if obj_n > 0 { format!("{:.4}", obj / obj_n as f64) } else { "–".into() };
            // relMSE ∝ 1 / CPU for a variance-dominated estimator: CPU at equal relMSE scales by the relMSE ratio.
            let (c0, e0) = *baseline.get_or_insert((cpu, err));
            let per_hemi = stats.cells_traced as f64 / stats.hemispheres.max(1) as f64;
            let proj = stats.projection_seconds / (stats.projection_seconds + stats.tracing_seconds + stats.other_seconds).max(1e-9);
            println!(
                "| {name} | {label} | {spp} | {cpu:.3} | {err:.4} | {obj} | {:.2}× | {per_hemi:.1} | {:.0}% |",
                cpu * err / (c0 * e0),
                100.0 * proj
            );
        }
    }
}
