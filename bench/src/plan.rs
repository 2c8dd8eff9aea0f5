//! The benchmark plan: every render the bench makes, with its settings, named by the stage
//! (chart or sweep) it feeds. `--quick` keeps the same stages with tiny images and two points
//! per sweep, so CI exercises every code path in seconds.

use crate::cmd::BenchCmd;
use hemifarm_render::RenderSettings;
use hemifarm_render::settings::{Method, Projection, ReuseGuard};
use std::path::PathBuf;

/// One planned render.
/// The series of progressive passes of the default hemicache (its label in the plan and the
/// goal table of [`crate::goals_hemicache`]).
pub const PASSES: &str = "hemicache passes";

#[derive(Clone, Debug)]
pub struct Run {
    /// The stage it belongs to: `curve`, `paper`, `capacity`, `tile`, `cells`, `projection`,
    /// `guard`, `resolution`.
    pub stage: &'static str,
    pub scene: String,
    /// Human label of the setting, e.g. `hemicache default`, `cap 4x`, `tile 64`, `16x64`.
    pub label: String,
    pub settings: RenderSettings,
    pub tile: u32,
    /// Times rendered; the fastest counts (the image is the same every time).
    pub repeats: u32,
}

#[derive(Debug)]
pub struct Plan {
    pub quick: bool,
    pub runs: Vec<Run>,
    /// Scenes with speed/accuracy curves (and peers).
    pub curve_scenes: Vec<String>,
    /// Mitsuba spp list for same-run peers.
    pub mitsuba_spp: Vec<u32>,
    /// Cycles spp list for same-run peers (each plain and + OIDN).
    pub cycles_spp: Vec<u32>,
    /// Render threads for the peers: ours when given, else every core.
    pub peer_threads: usize,
    pub peer_csvs: Vec<PathBuf>,
    /// Our own reference's spp where no EXR is given.
    pub own_ref_spp: u32,
    /// Rays per traversal measurement (camera + one cosine bounce each).
    pub traversal_size: u32,
    /// Triangles of the procedural mesh for the traversal benchmark (≥ 100k in the default set).
    pub traversal_tris: u32,
    pub threads: usize,
    /// The reference tile size of every run that is not a tile sweep.
    pub tile: u32,
    /// The relMSE for "time to reach" columns.
    pub target_relmse: f64,
}

/// The default hemicache settings at a resolution.
pub fn hemi(w: u32) -> RenderSettings {
    RenderSettings { method: Method::Hemicache, width: Some(w), height: Some(w), ..Default::default() }
}

pub fn path(w: u32, spp: u32, max_depth: u32) -> RenderSettings {
    RenderSettings { method: Method::Path, width: Some(w), height: Some(w), spp: Some(spp), max_depth, ..Default::default() }
}

impl Plan {
    pub fn new(cmd: &BenchCmd) -> Plan {
        let quick = cmd.quick;
        let curve_scenes: Vec<String> = cmd
            .scenes
            .clone()
            .unwrap_or_else(|| if quick { vec!["room".into()] } else { vec!["room".into(), "cornell".into(), "hall".into()] });
        let tile = 32;
        let mut runs = Vec::new();
        let mut add = |stage: &'static str, scene: &str, label: String, settings: RenderSettings, tile: u32| {
            // The speed/accuracy curves and the paper's comparison carry the headline ratios:
            // best of two against load spikes. Sweeps are compared on CPU time instead.
            // `--curves-only` is the short same-run comparison: one timing each.
            let repeats = if !quick && !cmd.curves_only && (stage == "curve" || stage == "paper") { 2 } else { 1 };
            runs.push(Run { stage, scene: scene.to_string(), label, settings, tile, repeats });
        };

        // Quick images are 64² (a 4× box-downsampled reference); cells shrink with them so each
        // stage still has a cache to fill.
        let res = if quick { 64 } else { 256 };
        let small = |mut s: RenderSettings| {
            if quick {
                s.cells_z = 8;
                s.cells_phi = 16;
            }
            s
        };

        // --- speed/accuracy curves ------------------------------------------------------------
        let path_spp: &[u32] = if quick { &[1, 4] } else { &[4, 16, 64] };
        // The hemicache curve runs up to the worker's default spp (samples share hemispheres,
        // so spp is cheap); the default itself is the point the headline compares at.
        let dspp = hemi(res).spp();
        let hemi_spp: Vec<u32> = if quick {
            vec![dspp]
        } else {
            [1, 2, 4, dspp].into_iter().filter(|&s| s <= dspp).collect::<std::collections::BTreeSet<_>>().into_iter().collect()
        };
        for scene in &curve_scenes {
            for &spp in path_spp {
                add("curve", scene, "path".into(), path(res, spp, 64), tile);
            }
            for &spp in &hemi_spp {
                // spp None at the default, so the sweeps' default runs share this render.
                let spp = if spp == dspp { None } else { Some(spp) };
                add("curve", scene, "hemicache default".into(), small(RenderSettings { spp, ..hemi(res) }), tile);
            }
            // Progressive passes of the default (each its own seed and shifted tile grid): the
            // hemicache's curve below one pass's error, down to issue 10's relMSE 0.001.
            for &passes in if quick { &[2u32][..] } else { &[2, 4, 8, 16][..] } {
                add("curve", scene, PASSES.into(), small(RenderSettings { passes: Some(passes), ..hemi(res) }), tile);
            }
            // Both methods denoised by OIDN (the time includes the denoise), against Cycles + OIDN.
            for &spp in if quick { &[1u32][..] } else { &[1, 4, 16][..] } {
                add("curve", scene, "path + OIDN".into(), RenderSettings { denoise: true, ..path(res, spp, 64) }, tile);
            }
            // One point past the default: the goal's targets go down to relMSE 0.001.
            let hemi_oidn_spp = if quick { hemi_spp.clone() } else { hemi_spp.iter().copied().chain([2 * dspp]).collect() };
            for &spp in &hemi_oidn_spp {
                let s = small(RenderSettings { spp: Some(spp), denoise: true, ..hemi(res) });
                add("curve", scene, "hemicache + OIDN".into(), s, tile);
            }
            if !quick && !cmd.curves_only {
                // A coarser and a finer hemisphere than the default, as their own curves.
                for (z, p, spps) in [(8, 16, &[1u32, dspp][..]), (32, 64, &[dspp][..])] {
                    for &spp in spps {
                        let s = RenderSettings { spp: Some(spp), cells_z: z, cells_phi: p, ..hemi(res) };
                        add("curve", scene, format!("hemicache {z}x{p}"), s, tile);
                    }
                }
            }
        }

        let curves_only = cmd.curves_only;
        let mut add = |stage: &'static str, scene: &str, label: String, settings: RenderSettings, tile: u32| {
            if !curves_only {
                add(stage, scene, label, settings, tile)
            }
        };

        // --- the paper's comparison: hemicache vs path --spp 40 --max-depth 5 at 512² ----------
        let (paper_res, paper_scenes): (u32, Vec<&str>) = if quick { (64, vec!["room"]) } else { (512, vec!["room", "cornell"]) };
        for scene in paper_scenes {
            add("paper", scene, "hemicache default".into(), small(hemi(paper_res)), tile);
            for spp in if quick { vec![2] } else { vec![40, 80] } {
                add("paper", scene, format!("path spp{spp} depth5"), path(paper_res, spp, 5), tile);
            }
        }

        // --- hemicache sweeps (issue 3), on room ---------------------------------------------
        let base = small(hemi(res));
        let cells = base.cells();
        let caps: &[f32] = if quick { &[0.5, 8.0] } else { &[0.5, 1.0, 2.0, 4.0, 8.0] };
        for &c in caps {
            let s = RenderSettings { cache_capacity: Some((c * cells as f32).round() as u32), ..base.clone() };
            add("capacity", "room", format!("cap {c}x"), s, tile);
        }
        let tiles: &[u32] = if quick { &[16, 32] } else { &[8, 16, 32, 64, 128] };
        for &t in tiles {
            add("tile", "room", format!("tile {t}"), base.clone(), t);
        }
        let grids: &[(u32, u32)] = if quick { &[(4, 8), (8, 16)] } else { &[(8, 16), (16, 32), (32, 64), (64, 64), (16, 64)] };
        for &(z, p) in grids {
            add("cells", "room", format!("{z}x{p}"), RenderSettings { cells_z: z, cells_phi: p, ..base.clone() }, tile);
        }
        for (label, p) in [("atan2", Projection::Atan2), ("fast", Projection::Fast)] {
            add("projection", "room", label.into(), RenderSettings { projection: p, ..base.clone() }, tile);
        }
        let guard_scenes: &[&str] = if quick { &["room"] } else { &["room", "thin_wall", "thin_wall_top"] };
        for scene in guard_scenes {
            for (label, g) in [
                ("none", ReuseGuard::None),
                ("plane", ReuseGuard::Plane),
                ("visibility", ReuseGuard::Visibility),
                ("occlusion", ReuseGuard::Occlusion),
            ] {
                add("guard", scene, label.into(), RenderSettings { reuse_guard: g, ..base.clone() }, tile);
            }
        }
        let resolutions: &[u32] = if quick { &[64, 128] } else { &[256, 512, 1024] };
        for &r in resolutions {
            add("resolution", "room", format!("{r}"), small(hemi(r)), tile);
        }

        let mut peer_csvs = cmd.peer_csv.clone();
        if peer_csvs.is_empty() {
            for name in ["peer_curve_mitsuba.csv", "peer_curve_cycles.csv"] {
                let p = cmd.ref_dir.join("peers").join(name);
                if p.exists() {
                    peer_csvs.push(p);
                }
            }
        }
        Plan {
            quick,
            runs,
            curve_scenes,
            mitsuba_spp: cmd.mitsuba_spp.clone().unwrap_or_else(|| if quick { vec![1, 4] } else { vec![4, 16, 64] }),
            cycles_spp: if quick { vec![1, 4] } else { vec![1, 4, 16, 64] },
            peer_threads: if cmd.threads == 0 { std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) } else { cmd.threads },
            peer_csvs,
            own_ref_spp: cmd.own_ref_spp.unwrap_or(if quick { 16 } else { 512 }),
            traversal_size: if quick { 32 } else { 512 },
            traversal_tris: if quick { 20_000 } else { 131_072 },
            threads: cmd.threads,
            tile,
            target_relmse: 0.01,
        }
    }
}
