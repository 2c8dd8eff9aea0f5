//! The Blender add-on (`tools/blender/hemifarm_addon/`) against the real farm: the zip that
//! `tools/blender/build_addon.sh` packs is installed into a headless Blender (pip's `bpy`), which
//! submits the example room from the add-on's operator, follows it to `done` and loads the EXR;
//! the EXR must be bit-identical to `hemifarm render` of the scene the add-on exported
//! (`tools/blender/test_addon.py` does the Blender side).
//!
//! Needs a Python with `bpy` 4.2 (`pip install bpy==4.2.0`, Python 3.11): `HEMIFARM_BPY_PYTHON`
//! names it (default `python3`). Without it the test FAILS, unless
//! `HEMIFARM_SKIP_BLENDER_TESTS=1` says to skip it (CI never sets it; `.ci/run` installs bpy).

use hemifarm_e2e::{Coordinator, TempDir, bin, repo_root};
use std::process::Command;

#[test]
fn the_blender_addon_renders_the_scene_on_the_farm_and_loads_the_exr() {
    let python = std::env::var("HEMIFARM_BPY_PYTHON").unwrap_or_else(|_| "python3".into());
    let probe = Command::new(&python).args(["-c", "import bpy; print(bpy.app.version_string)"]).output();
    let has_bpy = probe.as_ref().is_ok_and(|o| o.status.success());
    if !has_bpy {
        if std::env::var("HEMIFARM_SKIP_BLENDER_TESTS").as_deref() == Ok("1") {
            eprintln!("skipped: {python} has no bpy and HEMIFARM_SKIP_BLENDER_TESTS=1");
            return;
        }
        let why = match &probe {
            Ok(o) => String::from_utf8_lossy(&o.stderr).into_owned(),
            Err(e) => e.to_string(),
        };
        panic!(
            "{python} cannot import bpy ({why}): install it (python3.11 -m venv V && V/bin/pip install bpy==4.2.0) and set HEMIFARM_BPY_PYTHON=V/bin/python, or set HEMIFARM_SKIP_BLENDER_TESTS=1 to skip this test"
        );
    }

    let dir = TempDir::new("blender");
    let zip = dir.path().join("hemifarm_addon.zip");
    let built = Command::new("bash").arg(repo_root().join("tools/blender/build_addon.sh")).arg(&zip).status().unwrap();
    assert!(built.success() && zip.exists(), "build_addon.sh failed");

    let c = Coordinator::start(dir.path(), &["--local-workers", "2"]);
    // Blender's user folders in the test's dir: the add-on is installed there, not in ~/.config.
    let out = Command::new(&python)
        .arg(repo_root().join("tools/blender/test_addon.py"))
        .args(["--server", &format!("http://127.0.0.1:{}", c.http_port)])
        .arg("--zip")
        .arg(&zip)
        .arg("--hemifarm")
        .arg(bin("hemifarm"))
        .arg("--work")
        .arg(dir.path().join("work"))
        .env("BLENDER_USER_SCRIPTS", dir.path().join("blender-scripts"))
        .env("BLENDER_USER_CONFIG", dir.path().join("blender-config"))
        .env_remove("HEMIFARM_TOKEN")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "test_addon.py failed ({}):\n{stdout}\n{stderr}", out.status);
    assert!(stdout.contains("add-on OK"), "{stdout}");
    // The add-on's two jobs, newest first: the 2-frame range at 10 %, the still at 25 %.
    let jobs = c.http.get("/v1/jobs");
    assert_eq!(jobs["total"], 2, "two jobs, from the add-on: {jobs}");
    let size = |j: &serde_json::Value| (j["state"].clone(), j["width"].as_u64(), j["height"].as_u64(), j["frames"]["total"].as_u64());
    assert_eq!(size(&jobs["jobs"][0]), ("done".into(), Some(32), Some(24), Some(2)));
    assert_eq!(size(&jobs["jobs"][1]), ("done".into(), Some(80), Some(60), Some(1)));
}
