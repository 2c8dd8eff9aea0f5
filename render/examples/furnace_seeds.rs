//! The furnace's image mean (analytically 5) over seeds, for a hemicache setting: whether a
//! change moves the mean (bias) or only its scatter between seeds. `docs/HEMICACHE.md` quotes it.
//!
//!     cargo run --release -p hemifarm-render --example furnace_seeds -- SEEDS WIDTH SPP STRATIFY(0|1)

use hemifarm_render::{FrameOptions, LoadOptions, Method, RenderSettings, Scene, render_frame};
use std::path::PathBuf;

fn main() {
    let a: Vec<u32> = std::env::args().skip(1).map(|v| v.parse().expect("numbers: SEEDS WIDTH SPP STRATIFY")).collect();
    assert_eq!(a.len(), 4, "usage: furnace_seeds SEEDS WIDTH SPP STRATIFY(0|1)");
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let scene = Scene::load(&root.join("tests/scenes/test_furnace.gltf"), &LoadOptions::default()).expect("scene");
    let mut means = Vec::new();
    for seed in 0..a[0] {
        let s = RenderSettings {
            width: Some(a[1]),
            height: Some(a[1]),
            spp: Some(a[2]),
            seed: seed as u64,
            method: Method::Hemicache,
            stratify_interleave: a[3] == 1,
            ..Default::default()
        };
        let f = render_frame(&scene, &s, &FrameOptions { threads: 0, tile_size: 16, reverse_order: false }, &|_, _| {}).expect("render");
        means.push(f.film.mean_radiance());
    }
    let m = means.iter().sum::<f64>() / means.len() as f64;
    let sd = (means.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (means.len() - 1).max(1) as f64).sqrt();
    let list: Vec<String> = means.iter().map(|v| format!("{v:.4}")).collect();
    println!("seeds {}: {}; mean {m:.4} ± {:.4} (standard error)", means.len(), list.join(" "), sd / (means.len() as f64).sqrt());
}
