//! The denoiser's features and OIDN on real renders.
//!
//! The OIDN tests need the library (`tools/oidn/install.sh`; CI installs it and sets
//! HEMIFARM_OIDN_LIB). Without it they FAIL with the search list, so a CI that lost the install
//! step cannot pass silently; `HEMIFARM_SKIP_OIDN_TESTS=1` skips them on a machine without it.

mod common;
use common::*;
use hemifarm_render::denoise::{self, NOISY_CHANNELS, aux::AUX_CHANNELS};
use hemifarm_render::film::Film;
use hemifarm_render::image_metrics::{box_downsample, compare};
use hemifarm_render::settings::DenoiseAux;
use hemifarm_render::{Method, RenderSettings};

fn oidn_tests_skipped() -> bool {
    let skip = std::env::var("HEMIFARM_SKIP_OIDN_TESTS").is_ok_and(|v| v == "1");
    if skip {
        eprintln!("HEMIFARM_SKIP_OIDN_TESTS=1: OIDN test skipped");
    } else if let Err(e) = denoise::check_available() {
        panic!("{e}\n(set HEMIFARM_SKIP_OIDN_TESTS=1 to skip the OIDN tests on a machine without it)");
    }
    skip
}

fn channels<'a>(f: &'a Film, names: &[&str]) -> Vec<&'a [f32]> {
    names.iter().map(|n| f.channel(n).unwrap_or_else(|| panic!("no {n} channel"))).collect()
}

#[test]
fn both_methods_write_the_same_features_in_range() {
    // The features depend only on the camera ray, whose jitter both methods draw alike.
    let scene = load("cornell");
    let s = RenderSettings { width: Some(40), height: Some(32), spp: Some(2), ..Default::default() };
    let p = render(&scene, &s, 0, 16);
    let h = render(&scene, &RenderSettings { method: Method::Hemicache, ..s }, 0, 16);
    for n in AUX_CHANNELS {
        assert_eq!(p.channel(n).unwrap(), h.channel(n).unwrap(), "{n}");
    }
    let a = channels(&p, &AUX_CHANNELS[..3]);
    let nrm = channels(&p, &AUX_CHANNELS[3..]);
    for i in 0..p.rect.area() {
        for ch in &a {
            assert!((0.0..=1.0).contains(&ch[i]), "albedo {}", ch[i]);
        }
        let len = (0..3).map(|c| nrm[c][i] * nrm[c][i]).sum::<f32>().sqrt();
        assert!(len <= 1.0 + 1e-5, "normal length {len}");
    }
    // Most pixels see one flat wall through both samples: a unit normal.
    let unit = (0..p.rect.area()).filter(|&i| ((0..3).map(|c| nrm[c][i] * nrm[c][i]).sum::<f32>() - 1.0).abs() < 1e-4).count();
    assert!(unit > p.rect.area() / 2, "{unit} unit normals");
}

#[test]
fn features_follow_mirrors_to_the_diffuse_surface_behind() {
    // mirror.gltf: a 0.9 mirror facing white (0.75) walls. With 1 spp nothing is averaged, so
    // a pixel on the mirror shows 0.9 × the albedo it reflects, never the mirror's own 0.9.
    let scene = load("mirror");
    let s = RenderSettings { width: Some(64), height: Some(64), spp: Some(1), ..Default::default() };
    let f = render(&scene, &s, 0, 32);
    let g = f.channel("albedo.G").unwrap();
    assert!(!g.iter().any(|&v| (v - 0.9).abs() < 1e-6), "the mirror's own albedo was written");
    assert!(g.iter().any(|&v| (v - 0.75).abs() < 1e-6), "no white wall seen directly");
    assert!(g.iter().any(|&v| (v - 0.9 * 0.75).abs() < 1e-6), "no white wall seen in the mirror");
}

/// Path tracing at `spp` on `name` (256×256, the reference's size), denoised.
fn noisy_and_denoised(name: &str, method: Method, spp: u32, aux: DenoiseAux) -> (Film, Film, Film) {
    let scene = load(name);
    let s = RenderSettings { width: Some(256), height: Some(256), spp: Some(spp), method, ..Default::default() };
    let noisy = render(&scene, &s, 0, 32);
    let mut den = noisy.clone();
    denoise::denoise_film_as(&mut den, 0, aux).unwrap();
    let reference = Film::read_exr(&ref_dir().join(format!("{name}.exr"))).unwrap();
    (noisy, den, reference)
}

fn assert_denoise_helps(name: &str, method: Method, spp: u32, aux: DenoiseAux, max_ratio: f64) -> f64 {
    let (noisy, den, reference) = noisy_and_denoised(name, method, spp, aux);
    // The raw beauty is kept, and the features are untouched.
    for (k, n) in NOISY_CHANNELS.iter().enumerate() {
        assert_eq!(den.channel(n).unwrap(), noisy.channels[k].data.as_slice(), "{n}");
    }
    for n in AUX_CHANNELS {
        assert_eq!(den.channel(n), noisy.channel(n), "{n}");
    }
    let m0 = compare(&noisy, &reference).unwrap();
    let m1 = compare(&den, &reference).unwrap();
    let d0 = compare(&box_downsample(&noisy, 8), &box_downsample(&reference, 8)).unwrap();
    let d1 = compare(&box_downsample(&den, 8), &box_downsample(&reference, 8)).unwrap();
    eprintln!(
        "{name} {} {spp} spp: relMSE {:.5} -> {:.5} ({:.3}x), 8x8 {:.6} -> {:.6}, mean-lum ratio {:.4} -> {:.4}",
        method.name(),
        m0.relmse,
        m1.relmse,
        m1.relmse / m0.relmse,
        d0.relmse,
        d1.relmse,
        m0.mean_lum_ratio,
        m1.mean_lum_ratio
    );
    assert_eq!(m1.nonfinite_pixels, 0);
    assert!(m1.relmse <= max_ratio * m0.relmse, "{name}: denoised relMSE {} > {max_ratio} × noisy {}", m1.relmse, m0.relmse);
    assert!((m1.mean_lum_ratio - 1.0).abs() < 0.05, "{name}: denoised mean-luminance ratio {}", m1.mean_lum_ratio);
    m1.relmse
}

#[test]
fn denoising_a_noisy_path_render_drops_its_error() {
    if oidn_tests_skipped() {
        return;
    }
    assert_denoise_helps("room", Method::Path, 4, DenoiseAux::Prefiltered, 0.25);
}

/// The raw features (one filter) still remove most of the noise, but less than prefiltered
/// ones at equal samples on the room at 4 spp (docs/DENOISE.md measured 1.6× there): if raw came out as good, the
/// two modes would not be two pipelines.
#[test]
fn raw_features_denoise_less_well_than_prefiltered_ones_at_equal_samples() {
    if oidn_tests_skipped() {
        return;
    }
    let raw = assert_denoise_helps("room", Method::Path, 4, DenoiseAux::Raw, 0.4);
    let prefiltered = assert_denoise_helps("room", Method::Path, 4, DenoiseAux::Prefiltered, 0.25);
    assert!(raw > 1.1 * prefiltered, "raw {raw} against prefiltered {prefiltered}");
}

#[test]
fn denoising_a_hemicache_render_drops_its_error() {
    if oidn_tests_skipped() {
        return;
    }
    assert_denoise_helps("cornell", Method::Hemicache, 1, DenoiseAux::Prefiltered, 0.6);
}

#[test]
fn denoising_is_bit_identical_run_to_run_and_across_thread_counts_and_idempotent() {
    if oidn_tests_skipped() {
        return;
    }
    let scene = load("cornell");
    let s = RenderSettings { width: Some(96), height: Some(64), spp: Some(2), ..Default::default() };
    let noisy = render(&scene, &s, 0, 32);
    let run = |threads| {
        let mut f = noisy.clone();
        denoise::denoise_film(&mut f, threads).unwrap();
        f
    };
    let a = run(2);
    assert_ne!(a.channels[0].data, noisy.channels[0].data, "the denoiser changed nothing");
    assert_eq!(a, run(2), "two denoises with 2 threads differ");
    assert_eq!(run(1), run(1), "two denoises with 1 thread differ");
    // Not promised by OIDN (docs/DENOISE.md), but observed with its CPU device: the thread
    // count does not change the bits either. The farm relies on it (the coordinator denoises
    // with all its cores, whatever `--threads` a local render used); if this fails, farm and
    // local denoises must run with the same thread count to match.
    assert_eq!(run(1), a, "1 and 2 threads differ");
    assert_eq!(run(4), a, "4 and 2 threads differ");
    assert_eq!(run(0), a, "all cores and 2 threads differ");
    // A denoised film is denoised again from its noisy.* channels: the same film.
    let mut again = a.clone();
    denoise::denoise_film(&mut again, 2).unwrap();
    assert_eq!(again, a);
}

#[test]
fn a_film_without_features_is_refused_by_name() {
    if oidn_tests_skipped() {
        return;
    }
    let mut f = Film::new(hemifarm_render::Rect { x: 0, y: 0, w: 8, h: 8 }, &["R", "G", "B"]);
    let e = denoise::denoise_film(&mut f, 1).unwrap_err().to_string();
    assert!(e.contains("albedo.R"), "{e}");
}

#[test]
fn the_cached_pipeline_gives_the_bits_of_a_fresh_one_size_after_size() {
    if oidn_tests_skipped() {
        return;
    }
    // denoise_film keeps OIDN's pipeline per size, thread count and features' mode and only
    // copies the next frame in; a pipeline built for the call alone is the reference.
    // Alternating sizes, modes and inputs makes the cache rebuild, and reuse a pipeline on a
    // different film of its size.
    let scene = load("cornell");
    let film = |w, h, spp| render(&scene, &RenderSettings { width: Some(w), height: Some(h), spp: Some(spp), ..Default::default() }, 0, 32);
    let (pre, raw) = (DenoiseAux::Prefiltered, DenoiseAux::Raw);
    let films = [(film(96, 64, 1), pre), (film(96, 64, 4), pre), (film(64, 48, 2), raw), (film(64, 48, 2), raw), (film(96, 64, 1), pre)];
    for (i, (noisy, aux)) in films.iter().enumerate() {
        let (mut cached, mut fresh) = (noisy.clone(), noisy.clone());
        denoise::denoise_film_as(&mut cached, 2, *aux).unwrap();
        denoise::denoise_film_uncached(&mut fresh, 2, *aux).unwrap();
        assert_ne!(cached.channels[0].data, noisy.channels[0].data, "film {i}: the denoiser changed nothing");
        assert_eq!(cached, fresh, "film {i}: the cached pipeline differs from a fresh one");
    }
}
