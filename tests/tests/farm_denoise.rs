//! Denoising in the farm end to end: a `denoise` job rendered by two remote workers and
//! denoised by the coordinator after stitching is bit-identical to `hemifarm render --denoise`
//! (with a different thread count, so the match does not hang on it), with the features
//! prefiltered and raw (`denoise_aux`); its preview has the
//! denoised and the raw layer; and a coordinator without OIDN refuses `denoise` at submission.
//!
//! The denoising test needs OIDN (`tools/oidn/install.sh`; CI installs it and sets
//! HEMIFARM_OIDN_LIB). Without it it FAILS with the search list, unless
//! `HEMIFARM_SKIP_OIDN_TESTS=1` (which CI never sets). The refusal test needs nothing.

use hemifarm_e2e::{Coordinator, TempDir, assert_identical, local_render, scene};
use hemifarm_render::film::Film;
use std::time::Duration;

fn oidn_tests_skipped() -> bool {
    let skip = std::env::var("HEMIFARM_SKIP_OIDN_TESTS").is_ok_and(|v| v == "1");
    if skip {
        eprintln!("HEMIFARM_SKIP_OIDN_TESTS=1: OIDN test skipped");
    } else if let Err(e) = hemifarm_render::denoise::check_available() {
        panic!("{e}\n(set HEMIFARM_SKIP_OIDN_TESTS=1 to skip the OIDN tests on a machine without it)");
    }
    skip
}

/// GET a preview layer; returns the PNG's bytes after checking its size.
fn preview(c: &Coordinator, id: &str, query: &str, w: u32, h: u32) -> Vec<u8> {
    let r = c.http.raw_get(&format!("/v1/jobs/{id}/preview.png{query}")).unwrap();
    assert_eq!(r.status().as_u16(), 200, "preview{query}");
    let png = r.bytes().unwrap().to_vec();
    assert_eq!(&png[1..4], b"PNG");
    assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), w);
    assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), h);
    png
}

#[test]
fn farm_denoise_matches_local_render_denoise_bit_for_bit() {
    if oidn_tests_skipped() {
        return;
    }
    let dir = TempDir::new("denoise");
    let c = Coordinator::start(dir.path(), &["--local-workers", "0"]);
    let _a = c.start_worker(dir.path(), "worker-a", &["--slots", "1"]);
    let _b = c.start_worker(dir.path(), "worker-b", &["--slots", "1"]);
    c.wait_workers(2);
    let cases = [
        ("path", r#"{"width":64,"height":48,"spp":4,"tile_size":16,"denoise":true}"#, &["--method", "path", "--spp", "4"][..]),
        ("hemicache", r#"{"width":64,"height":48,"method":"hemicache","tile_size":16,"denoise":true}"#, &["--method", "hemicache"][..]),
        (
            "raw",
            r#"{"width":64,"height":48,"spp":4,"tile_size":16,"denoise":true,"denoise_aux":"raw"}"#,
            &["--method", "path", "--spp", "4", "--denoise-aux", "raw"][..],
        ),
    ];
    for (tag, settings, method_args) in cases {
        let id = c.http.submit_ok(&scene("room.gltf"), settings);
        let job = c.http.wait_terminal(&id, Duration::from_secs(120));
        assert_eq!(job["state"], "done", "{tag}: {job}");
        assert_eq!(job["settings"]["denoise"], true, "{tag}: {job}");

        let farm = dir.path().join(format!("farm-{tag}.exr"));
        c.http.download(&id, &farm);
        let f = Film::read_exr(&farm).unwrap();
        // Denoised: R, G, B differ from the raw beauty kept in noisy.R/G/B.
        let (r, noisy) = (f.channel("R").unwrap(), f.channel("noisy.R").expect("the farm's EXR has no noisy.R"));
        assert_ne!(r, noisy, "{tag}: the farm did not denoise");
        // The coordinator denoises with all cores; the local render with one thread.
        let local = dir.path().join(format!("local-{tag}.exr"));
        let mut args = vec!["--width", "64", "--height", "48", "--tile", "16", "--denoise", "--threads", "1"];
        args.extend_from_slice(method_args);
        local_render(&scene("room.gltf"), &local, &args);
        assert_identical(&farm, &local);

        // The preview's beauty is the denoised frame, its noisy layer the raw one.
        let beauty = preview(&c, &id, "", 64, 48);
        let explicit = preview(&c, &id, "?layer=beauty", 64, 48);
        let raw = preview(&c, &id, "?layer=noisy", 64, 48);
        assert_eq!(beauty, explicit, "{tag}");
        assert_eq!(beauty, f.preview_png().unwrap(), "{tag}: the beauty preview is not the result's R, G, B");
        let mut raw_film = f.clone();
        for (to, from) in [("R", "noisy.R"), ("G", "noisy.G"), ("B", "noisy.B")] {
            let data = raw_film.channel(from).unwrap().to_vec();
            raw_film.channels.iter_mut().find(|ch| ch.name == to).unwrap().data = data;
        }
        assert_eq!(raw, raw_film.preview_png().unwrap(), "{tag}: the noisy preview is not the result's noisy.R/G/B");
        assert_ne!(beauty, raw, "{tag}");
    }
    // The same frame's raw-features denoise is another image (so the match above tested the mode).
    let r = |tag: &str| Film::read_exr(&dir.path().join(format!("farm-{tag}.exr"))).unwrap().channel("R").unwrap().to_vec();
    assert_ne!(r("path"), r("raw"), "denoise_aux raw gave the prefiltered image");
    // A layer that does not exist is a 400 in the API's error shape.
    let v = c.http.raw_get("/v1/jobs/nope/preview.png?layer=albedo").unwrap();
    assert_eq!(v.status().as_u16(), 400);
    let body: serde_json::Value = v.json().unwrap();
    assert!(body["error"]["message"].as_str().unwrap().contains("beauty or noisy"), "{body}");
}

#[test]
fn a_coordinator_without_oidn_refuses_denoise_at_submission() {
    let dir = TempDir::new("no-oidn");
    let c = Coordinator::start_env(dir.path(), &[], &[("HEMIFARM_OIDN_LIB", "/nonexistent/hemifarm-oidn")]);
    let scene_bytes = std::fs::read(scene("room.gltf")).unwrap();
    let (status, v) = c.http.submit(scene_bytes.clone(), r#"{"width":32,"height":32,"spp":1,"denoise":true}"#);
    assert_eq!(status, 422, "{v}");
    assert_eq!(v["error"]["code"], "invalid_settings", "{v}");
    let msg = v["error"]["message"].as_str().unwrap();
    for needle in ["denoise", "/nonexistent/hemifarm-oidn", "tools/oidn/install.sh", "HEMIFARM_OIDN_LIB"] {
        assert!(msg.contains(needle), "the refusal does not say {needle:?}: {msg}");
    }
    // Refused, not queued: no job exists.
    assert_eq!(c.http.get("/v1/jobs")["jobs"].as_array().unwrap().len(), 0);
    // The same farm renders without denoise.
    let (status, v) = c.http.submit(scene_bytes, r#"{"width":32,"height":32,"spp":1}"#);
    assert_eq!(status, 201, "{v}");
    let job = c.http.wait_terminal(v["id"].as_str().unwrap(), Duration::from_secs(60));
    assert_eq!(job["state"], "done", "{job}");
}
