//! Why the passes' estimated relMSE and the test's "true variance" disagree on a scene: renders
//! G groups of N default hemicache passes at 64×64 (the honesty test's size, reference
//! box-downsampled to it) and prints, per group, the estimate, the estimate with the
//! reference's normalisation instead of the passes' mean, and the single-pair truth the test
//! uses (half the relMSE-normalised squared difference of groups 2i and 2i+1); then the
//! pooled truth (per-pixel sample variance of the G group means, G − 1 degrees of freedom)
//! and how concentrated the truth is (effective number of independent terms, share of the
//! largest 1% of pixel-channel terms). `docs/HEMICACHE.md` quotes its output.
//!
//!     cargo run --release -p hemifarm-render --example pass_honesty -- SCENE GROUPS PASSES [key=value...]
//!
//! key=value: interleave, refine (refine_every), cellpaths, strat (0|1), as in the error_budget example.

use hemifarm_render::film::Film;
use hemifarm_render::image_metrics::box_downsample;
use hemifarm_render::passes::PassAccumulator;
use hemifarm_render::tile::channel_names;
use hemifarm_render::{FrameOptions, LoadOptions, Method, Rect, RenderSettings, Scene, render_pass};
use std::path::PathBuf;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        eprintln!("usage: pass_honesty SCENE GROUPS PASSES [key=value...]");
        std::process::exit(2);
    }
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let name = &args[0];
    let groups: usize = args[1].parse().expect("GROUPS must be a number");
    let n: usize = args[2].parse().expect("PASSES must be a number");
    assert!(groups >= 2, "at least two groups are needed for a truth");
    let scene = Scene::load(&root.join(format!("tests/scenes/{name}.gltf")), &LoadOptions::default()).expect("scene");
    let reference = Film::read_exr(&root.join(format!("tests/ref/{name}.exr"))).expect("reference");
    let reference = box_downsample(&reference, (reference.rect.w / 64).max(1));
    let (w, h) = (reference.rect.w, reference.rect.h);
    let mut s = RenderSettings { width: Some(w), height: Some(h), method: Method::Hemicache, ..Default::default() };
    for kv in &args[3..] {
        let (k, v) = kv.split_once('=').unwrap_or_else(|| panic!("{kv}: want key=value"));
        let v: u32 = v.parse().unwrap_or_else(|_| panic!("{kv}: not a number"));
        match k {
            "interleave" => s.interleave = v,
            "refine" => s.refine_every = v,
            "cellpaths" => s.cell_paths = v,
            "strat" => s.stratify_interleave = v == 1,
            _ => panic!("unknown key {k}"),
        }
    }
    let opts = FrameOptions { threads: 0, tile_size: 32, reverse_order: false };
    let rect = Rect { x: 0, y: 0, w, h };
    let px = rect.area();
    let norm = |c: usize, i: usize| {
        let r = reference.channels[c].data[i] as f64;
        r * r + 0.01
    };
    let mut means: Vec<Film> = Vec::new();
    println!("group,estimated,estimated_with_reference_normalisation,pair_truth");
    for g in 0..groups {
        let mut acc = PassAccumulator::new(rect, &channel_names(s.method));
        for p in 0..n {
            acc.add(&render_pass(&scene, &s, &opts, (g * n + p) as u32, &|_, _| {}).expect("render").film);
        }
        let est = acc.estimated_relmse().unwrap();
        let est_ref = (0..3).flat_map(|c| (0..px).map(move |i| (c, i))).map(|(c, i)| acc.var_of_mean(c, i) / norm(c, i)).sum::<f64>()
            / (3 * px) as f64;
        means.push(acc.film());
        let pair = if g % 2 == 1 {
            let (a, b) = (&means[g - 1], &means[g]);
            let t = (0..3)
                .flat_map(|c| (0..px).map(move |i| (c, i)))
                .map(|(c, i)| {
                    let d = a.channels[c].data[i] as f64 - b.channels[c].data[i] as f64;
                    d * d / norm(c, i)
                })
                .sum::<f64>()
                / (6 * px) as f64;
            format!("{t:.6}")
        } else {
            String::new()
        };
        println!("{g},{est:.6},{est_ref:.6},{pair}");
    }
    // Pooled truth: per pixel-channel, the sample variance of the G group means.
    let mut terms: Vec<f64> = Vec::with_capacity(3 * px);
    for c in 0..3 {
        for i in 0..px {
            let vals: Vec<f64> = means.iter().map(|m| m.channels[c].data[i] as f64).collect();
            let mu = vals.iter().sum::<f64>() / groups as f64;
            let var = vals.iter().map(|v| (v - mu) * (v - mu)).sum::<f64>() / (groups - 1) as f64;
            terms.push(var / norm(c, i));
        }
    }
    let total: f64 = terms.iter().sum();
    let pooled = total / terms.len() as f64;
    let n_eff = total * total / terms.iter().map(|t| t * t).sum::<f64>();
    terms.sort_by(|a, b| b.total_cmp(a));
    let top = terms[..terms.len().div_ceil(100)].iter().sum::<f64>() / total;
    println!("pooled_truth,{pooled:.6}");
    println!("effective_terms,{n_eff:.0}");
    println!("top_1pct_share,{top:.3}");
}
