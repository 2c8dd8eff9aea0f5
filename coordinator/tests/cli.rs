//! The `hemifarm render` / `compare` command-line contract, on the real binary.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hemifarm"))
}

fn scene(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes").join(name)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hemifarm-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn render_writes_exr_stats_and_preview() {
    let (exr, stats, png) = (tmp("room.exr"), tmp("room.json"), tmp("room.png"));
    let out = bin()
        .args(["render", scene("room.gltf").to_str().unwrap(), "-o", exr.to_str().unwrap(), "--spp", "2", "--quiet"])
        .args(["--stats", stats.to_str().unwrap(), "--preview", png.to_str().unwrap(), "--threads", "2", "--tile", "16"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    // Resolution from the scene's extras.resolution.
    assert_eq!((j["width"].as_u64(), j["height"].as_u64(), j["spp"].as_u64()), (Some(256), Some(256), Some(2)));
    let r = &j["rays"];
    let sum: u64 = ["camera", "hemisphere", "path", "shadow"].iter().map(|k| r[k].as_u64().unwrap()).sum();
    assert_eq!(r["total"].as_u64().unwrap(), sum);
    assert_eq!(r["camera"].as_u64().unwrap(), 256 * 256 * 2);
    assert!(j["seconds"].as_f64().unwrap() > 0.0);
    let film = hemifarm_render::film::Film::read_exr(&exr).unwrap();
    assert_eq!(film.channel("samples").unwrap()[0], 2.0);
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
    // compare against itself: zero error
    let c = bin().args(["compare", exr.to_str().unwrap(), exr.to_str().unwrap(), "--json"]).output().unwrap();
    let m: serde_json::Value = serde_json::from_slice(&c.stdout).unwrap();
    assert_eq!(m["relmse"].as_f64(), Some(0.0));
}

#[test]
fn hemicache_stats_carry_cache_figures() {
    let (exr, stats) = (tmp("hc.exr"), tmp("hc.json"));
    let out = bin()
        .args(["render", scene("cornell.gltf").to_str().unwrap(), "-o", exr.to_str().unwrap(), "--method", "hemicache"])
        .args(["--width", "64", "--height", "48", "--stats", stats.to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert_eq!((j["width"].as_u64(), j["height"].as_u64()), (Some(64), Some(48)));
    assert!(j["rays"]["hemisphere"].as_u64().unwrap() > 0);
    let hit = j["cache_hit_ratio"].as_f64().unwrap();
    assert!(hit > 0.5 && hit < 1.0, "{hit}");
    let f = j["cells_traced_fraction"].as_f64().unwrap();
    assert!(f > 0.0 && f < 0.2, "{f}");
    let film = hemifarm_render::film::Film::read_exr(&exr).unwrap();
    assert!(film.channel("cache_hit").is_some() && film.channel("cells_traced").is_some());
}

#[test]
fn bad_input_is_refused_with_a_clear_message() {
    let exr = tmp("bad.exr");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["render".into(), "/nonexistent/scene.gltf".into()], "/nonexistent/scene.gltf"),
        (vec!["render".into(), scene("room.gltf").display().to_string(), "--spp".into(), "0".into()], "spp"),
        (vec!["render".into(), scene("room.gltf").display().to_string(), "--width".into(), "0".into()], "width"),
        (vec!["render".into(), scene("room.gltf").display().to_string(), "--tile".into(), "0".into()], "--tile"),
        (vec!["render".into(), scene("room.gltf").display().to_string(), "--camera".into(), "3".into()], "camera"),
        (vec!["render".into(), env!("CARGO_MANIFEST_DIR").to_string() + "/Cargo.toml"], "glTF"),
    ];
    for (args, expect) in cases {
        let out = bin().args(&args).args(["-o", exr.to_str().unwrap(), "--quiet"]).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(err.contains(expect), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
}
