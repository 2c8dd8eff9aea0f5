//! `hemifarm bench-farm loopback`: frames through a farm on this machine against `hemifarm
//! render` of the same frames — the embedded default (`hemifarm serve`, worker slots in the
//! coordinator's process) or a coordinator with `--local-workers 0` and N `hemifarm-worker`
//! processes over loopback — at one size or a sweep of square sizes (`--sizes
//! 512,1024,2048,4096,8192`). Per size: farm / local wall and CPU (medians of alternating
//! runs), the coordinator's CPU per tile, the peak RSS of every process, and whether the EXRs
//! are byte-identical.

use super::loopback_run::{self, FarmMode, Setup, Usage};
use super::procs::sibling_binary;
use anyhow::{Context, Result, bail};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct LoopbackArgs {
    #[arg(long, default_value = "tests/scenes/hall.gltf")]
    pub scene: PathBuf,
    #[arg(long, default_value_t = 512)]
    pub width: u32,
    #[arg(long, default_value_t = 512)]
    pub height: u32,
    #[arg(long, default_value_t = 16)]
    pub spp: u32,
    #[arg(long, default_value = "path")]
    pub method: String,
    #[arg(long, default_value_t = hemifarm_render::settings::limits::DEFAULT_TILE_SIZE)]
    pub tile: u32,
    /// Worker processes with `--mode remote` (their slots split the cores between them).
    #[arg(long, default_value_t = 2)]
    pub workers: u32,
    /// Alternating runs of each side per size; medians are reported.
    #[arg(long, default_value_t = 3)]
    pub runs: u32,
    /// The farm: the embedded default, or remote worker processes.
    #[arg(long, value_enum, default_value_t = FarmMode::Embedded)]
    pub mode: FarmMode,
    /// Square frame edges to sweep, e.g. 512,1024,2048,4096,8192 (each replaces --width and
    /// --height); the coordinator's --max-pixels is raised to the largest.
    #[arg(long, value_delimiter = ',')]
    pub sizes: Vec<u32>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn max_rss(v: impl Iterator<Item = Usage>) -> u64 {
    v.map(|u| u.peak_rss).max().unwrap_or(0)
}

pub fn loopback(a: LoopbackArgs) -> Result<()> {
    let hemifarm = sibling_binary("hemifarm")?;
    let worker = sibling_binary("hemifarm-worker")?;
    let cores = std::thread::available_parallelism().map(|n| n.get() as u32).unwrap_or(1);
    let slots = match a.mode {
        FarmMode::Embedded => cores,
        FarmMode::Remote => (cores / a.workers.max(1)).max(1),
    };
    let sizes: Vec<(u32, u32)> = if a.sizes.is_empty() { vec![(a.width, a.height)] } else { a.sizes.iter().map(|&s| (s, s)).collect() };
    if a.runs == 0 || a.tile == 0 || sizes.iter().any(|&(w, h)| w == 0 || h == 0) {
        bail!("--runs, --tile and every size must be at least 1");
    }
    let scene_bytes = std::fs::read(&a.scene).with_context(|| format!("cannot read {}", a.scene.display()))?;
    let tmp = std::env::temp_dir().join(format!("hemifarm-bench-loopback-{}", std::process::id()));
    let mut rows = Vec::new();
    let mut identical = true;
    for &(w, h) in &sizes {
        let local_args = vec![
            format!("--width={w}"),
            format!("--height={h}"),
            format!("--spp={}", a.spp),
            format!("--method={}", a.method),
            format!("--tile={}", a.tile),
        ];
        let settings = serde_json::json!({ "width": w, "height": h, "spp": a.spp, "method": a.method, "tile_size": a.tile });
        let tiles = u64::from(w.div_ceil(a.tile)) * u64::from(h.div_ceil(a.tile));
        let (mut local, mut farm) = (Vec::new(), Vec::new());
        for run in 0..a.runs {
            let dir = tmp.join(format!("{w}x{h}-{run}"));
            std::fs::create_dir_all(&dir)?;
            let (local_out, farm_out) = (dir.join("local.exr"), dir.join("farm.exr"));
            let l = loopback_run::local(&hemifarm, &a.scene, &local_args, &local_out)?;
            let setup = Setup {
                hemifarm: &hemifarm,
                worker: &worker,
                mode: a.mode,
                workers: a.workers,
                slots,
                scene_bytes: &scene_bytes,
                settings: settings.clone(),
                pixels: u64::from(w) * u64::from(h),
                dir: dir.clone(),
            };
            let f = loopback_run::farm(&setup, &farm_out)?;
            let same = loopback_run::same_bytes(&local_out, &farm_out)?;
            identical &= same;
            let farm_cpu = f.coordinator.cpu + f.workers.iter().map(|u| u.cpu).sum::<f64>();
            eprintln!(
                "{w}x{h} run {run}: local {:.3} s ({:.2} CPU s), farm {:.3} s ({farm_cpu:.2} CPU s){}",
                l.0,
                l.1.cpu,
                f.seconds,
                if same { "" } else { ", EXRs DIFFER" }
            );
            let _ = std::fs::remove_dir_all(&dir);
            local.push(l);
            farm.push((f, farm_cpu));
        }
        let (lw, fw) = (median(local.iter().map(|l| l.0).collect()), median(farm.iter().map(|f| f.0.seconds).collect()));
        let (lc, fc) = (median(local.iter().map(|l| l.1.cpu).collect()), median(farm.iter().map(|f| f.1).collect()));
        // The coordinator's own CPU: all of its process with remote workers; embedded, its
        // process renders too, so what it spent beyond the local render's CPU.
        let coord_cpu = median(farm.iter().map(|f| f.0.coordinator.cpu).collect());
        let coord_own = if a.mode == FarmMode::Embedded { coord_cpu - lc } else { coord_cpu };
        rows.push(serde_json::json!({
            "width": w, "height": h, "tiles": tiles,
            "local_seconds_median": lw,
            "farm_seconds_median": fw,
            "ratio": fw / lw,
            "local_cpu_seconds_median": lc,
            "farm_cpu_seconds_median": fc,
            "cpu_ratio": fc / lc,
            "coordinator_cpu_seconds_median": coord_cpu,
            "coordinator_cpu_ms_per_tile": 1000.0 * coord_own / tiles as f64,
            "farm_extra_cpu_ms_per_tile": 1000.0 * (fc - lc) / tiles as f64,
            "local_peak_rss_bytes": max_rss(local.iter().map(|l| l.1)),
            "coordinator_peak_rss_bytes": max_rss(farm.iter().map(|f| f.0.coordinator)),
            "worker_peak_rss_bytes": (0..farm[0].0.workers.len())
                .map(|i| max_rss(farm.iter().filter_map(|f| f.0.workers.get(i).copied())))
                .collect::<Vec<_>>(),
            "local_seconds": local.iter().map(|l| l.0).collect::<Vec<_>>(),
            "farm_seconds": farm.iter().map(|f| f.0.seconds).collect::<Vec<_>>(),
        }));
    }
    let report = serde_json::json!({
        "bench": "loopback",
        "mode": format!("{:?}", a.mode).to_lowercase(),
        "scene": a.scene.display().to_string(),
        "spp": a.spp, "method": a.method, "tile": a.tile,
        "workers": if a.mode == FarmMode::Embedded { 0 } else { a.workers },
        "slots_per_worker": slots, "cores": cores, "runs": a.runs,
        "load_average_at_end": std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim(),
        "identical_exr": identical,
        "sizes": rows,
    });
    println!("{}", serde_json::to_string_pretty(&report)?);
    let _ = std::fs::remove_dir_all(&tmp);
    if !identical {
        bail!("the farm's EXR differs from the local render");
    }
    Ok(())
}
