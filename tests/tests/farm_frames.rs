//! Frame ranges and progressive passes on the farm, end to end: every frame of a multi-frame
//! job is bit-identical to `hemifarm render --frame N`, a `passes` job to `render --passes`,
//! the result of a multi-frame job is a tar of `frame_####.exr`, bad frame lists are refused
//! naming `frames`, and a coordinator restart mid-job still ends in the same frames.

use hemifarm_e2e::{Coordinator, TempDir, assert_identical, bin, local_render, scene};
use std::path::Path;
use std::process::Command;
use std::sync::Mutex;
use std::time::Duration;

// The restart test is timing-sensitive on a shared machine: these tests run one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

const ANIMATED: &str = "room_moving_cube.gltf";

fn frame_args(frame: u32, common: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = common.iter().map(|s| s.to_string()).collect();
    v.extend(["--frame".to_string(), frame.to_string()]);
    v
}

/// Every listed frame downloaded from the frame route equals `hemifarm render --frame N`.
fn assert_frames_match(c: &Coordinator, id: &str, dir: &Path, scene_name: &str, frames: &[u32], common: &[&str]) {
    for &f in frames {
        let r = c.http.raw_get(&format!("/v1/jobs/{id}/frames/{f}/result")).unwrap();
        assert_eq!(r.status().as_u16(), 200, "frame {f}");
        let farm = dir.join(format!("farm_{f}.exr"));
        std::fs::write(&farm, r.bytes().unwrap()).unwrap();
        let local = dir.join(format!("local_{f}.exr"));
        let args = frame_args(f, common);
        let args: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
        local_render(&scene(scene_name), &local, &args);
        assert_identical(&farm, &local);
    }
}

#[test]
fn three_animated_frames_match_local_renders_and_come_as_a_tar() {
    let _g = serial();
    let dir = TempDir::new("frames3");
    // The three frames are one chunk (scheduler::locality): both workers sweep tile regions
    // across all of them, and each frame must still be the bits `render --frame N` writes.
    let c = Coordinator::start(dir.path(), &["--local-workers", "0", "--frame-chunk", "3"]);
    let _a = c.start_worker(dir.path(), "worker-a", &["--slots", "1"]);
    let _b = c.start_worker(dir.path(), "worker-b", &["--slots", "1"]);
    c.wait_workers(2);
    let id = c.http.submit_ok(&scene(ANIMATED), r#"{"width":48,"height":32,"spp":4,"tile_size":16,"frames":"0-24:12"}"#);
    let job = c.http.wait_terminal(&id, Duration::from_secs(120));
    assert_eq!(job["state"], "done", "{job}");
    assert_eq!(job["frames"]["total"], 3, "{job}");
    assert_eq!(job["frames"]["done"], 3, "{job}");
    let list = job["frames"]["list"].as_array().unwrap();
    let numbers: Vec<u64> = list.iter().map(|f| f["frame"].as_u64().unwrap()).collect();
    assert_eq!(numbers, vec![0, 12, 24]);
    for f in list {
        assert_eq!(f["state"], "done", "{f}");
        assert_eq!(f["tiles_done"], f["tiles_total"], "{f}");
        assert_eq!(f["passes_done"], 1, "{f}");
    }
    assert_eq!(job["tiles"]["total"].as_u64().unwrap(), 3 * 6, "3 frames of 3x2 tiles: {job}");
    assert!(job["estimated_relmse"].is_null(), "single-pass frames have no estimate: {job}");

    let common = ["--width", "48", "--height", "32", "--spp", "4", "--tile", "16"];
    assert_frames_match(&c, &id, dir.path(), ANIMATED, &[0, 12, 24], &common);
    // The frames differ (the cube moves): the comparison above is per frame, not of one image.
    assert_ne!(std::fs::read(dir.path().join("local_0.exr")).unwrap(), std::fs::read(dir.path().join("local_24.exr")).unwrap());

    // The job's result is a tar of the frames, named frame_####.exr, holding the same bytes.
    let r = c.http.raw_get(&format!("/v1/jobs/{id}/result")).unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert_eq!(r.headers()["content-type"], "application/x-tar");
    let bytes = r.bytes().unwrap();
    let mut archive = tar::Archive::new(&bytes[..]);
    let mut names = Vec::new();
    for e in archive.entries().unwrap() {
        let mut e = e.unwrap();
        let name = e.path().unwrap().to_string_lossy().into_owned();
        let mut data = Vec::new();
        std::io::Read::read_to_end(&mut e, &mut data).unwrap();
        let f: u32 = name.trim_start_matches("frame_").trim_end_matches(".exr").parse().unwrap();
        assert_eq!(data, std::fs::read(dir.path().join(format!("farm_{f}.exr"))).unwrap(), "{name}");
        names.push(name);
    }
    assert_eq!(names, vec!["frame_0000.exr", "frame_0012.exr", "frame_0024.exr"]);

    // A frame the job does not render is a 404, in the API's error shape.
    let r = c.http.raw_get(&format!("/v1/jobs/{id}/frames/5/result")).unwrap();
    assert_eq!(r.status().as_u16(), 404);
    let e: serde_json::Value = r.json().unwrap();
    assert!(e["error"]["message"].as_str().unwrap().contains("no frame 5"), "{e}");
    let r = c.http.raw_get(&format!("/v1/jobs/{id}/frames/12/preview.png")).unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert_eq!(&r.bytes().unwrap()[1..4], b"PNG");

    // `hemifarm submit --frames --wait -o DIR/` writes each frame into DIR.
    let out = dir.path().join("frames_out");
    let o = Command::new(bin("hemifarm"))
        .args(["submit", scene(ANIMATED).to_str().unwrap(), "--server", &c.http.base, "--frames", "0-24:12", "--wait", "--quiet"])
        .args(common)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "submit failed: {}", String::from_utf8_lossy(&o.stderr));
    for f in [0, 12, 24] {
        assert_identical(&out.join(format!("frame_{f:04}.exr")), &dir.path().join(format!("local_{f}.exr")));
    }
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 3, "only the frames are left in the directory");

    // A torn frame file is never served: 500 in the API's error shape, then the job stitches
    // it again from its tiles and serves the same bytes as before.
    let frame_file = c.data_dir.join("jobs").join(&id).join("frame_0012.exr");
    let good = std::fs::read(&frame_file).unwrap();
    std::fs::write(&frame_file, &good[..good.len() / 2]).unwrap();
    let r = c.http.raw_get(&format!("/v1/jobs/{id}/frames/12/result")).unwrap();
    assert_eq!(r.status().as_u16(), 500);
    let e: serde_json::Value = r.json().unwrap();
    assert!(e["error"]["message"].as_str().unwrap().contains("damaged"), "{e}");
    let job = c.http.wait_terminal(&id, Duration::from_secs(60));
    assert_eq!(job["state"], "done", "{job}");
    let r = c.http.raw_get(&format!("/v1/jobs/{id}/frames/12/result")).unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert_eq!(r.bytes().unwrap().to_vec(), good, "frame 12 stitched again is the same file");
}

#[test]
fn three_passes_match_local_render_with_variance_and_passes_channels() {
    let _g = serial();
    let dir = TempDir::new("passes3");
    let c = Coordinator::start(dir.path(), &["--local-workers", "0"]);
    let _a = c.start_worker(dir.path(), "worker-a", &["--slots", "1"]);
    let _b = c.start_worker(dir.path(), "worker-b", &["--slots", "1"]);
    c.wait_workers(2);
    // The hemicache, whose image depends on each pass's shifted tile grid.
    let id = c.http.submit_ok(&scene("room.gltf"), r#"{"width":48,"height":32,"method":"hemicache","tile_size":16,"passes":3}"#);
    let job = c.http.wait_terminal(&id, Duration::from_secs(120));
    assert_eq!(job["state"], "done", "{job}");
    assert_eq!(job["passes_done"], 3, "{job}");
    let est = job["estimated_relmse"].as_f64().expect("an estimate after 3 passes");
    assert!(est > 0.0 && est < 1.0, "{job}");
    let farm = dir.path().join("farm.exr");
    c.http.download(&id, &farm);
    let local = dir.path().join("local.exr");
    let film = local_render(
        &scene("room.gltf"),
        &local,
        &["--width", "48", "--height", "32", "--method", "hemicache", "--tile", "16", "--passes", "3"],
    );
    assert!(film.channel("variance").is_some() && film.channel("passes").is_some());
    assert!(film.channel("passes").unwrap().iter().all(|&n| n == 3.0));
    assert_identical(&farm, &local);
}

#[test]
fn bad_frame_lists_are_refused_naming_frames() {
    let _g = serial();
    let dir = TempDir::new("badframes");
    let c = Coordinator::start(dir.path(), &["--local-workers", "0"]);
    let bytes = std::fs::read(scene(ANIMATED)).unwrap();
    for (frames, expect) in [("1-10000000", "exceeds"), ("5-1", "backwards"), ("0:0", "step must be at least 1"), ("40-60", "past the end")]
    {
        let (code, body) = c.http.submit(bytes.clone(), &format!(r#"{{"width":16,"height":16,"frames":"{frames}"}}"#));
        assert_eq!(code, 422, "{frames}: {body}");
        let m = body["error"]["message"].as_str().unwrap();
        assert!(m.contains("frames") && m.contains(expect), "{frames}: {m}");
    }
    // A still scene has no frames to render.
    let (code, body) = c.http.submit(std::fs::read(scene("room.gltf")).unwrap(), r#"{"frames":"1-3"}"#);
    assert_eq!(code, 422, "{body}");
    assert!(body["error"]["message"].as_str().unwrap().contains("frames"), "{body}");
    // Nothing was queued.
    assert_eq!(c.http.get("/v1/jobs")["jobs"].as_array().unwrap().len(), 0);
}

#[test]
fn coordinator_restart_mid_multi_frame_job_ends_bit_identical() {
    let _g = serial();
    let dir = TempDir::new("framesrestart");
    let mut c = Coordinator::start(dir.path(), &["--local-workers", "0"]);
    let _a = c.start_worker(dir.path(), "worker-a", &["--slots", "1"]);
    let _b = c.start_worker(dir.path(), "worker-b", &["--slots", "1"]);
    c.wait_workers(2);
    let id = c.http.submit_ok(&scene(ANIMATED), r#"{"width":64,"height":64,"spp":48,"tile_size":16,"frames":"3-5"}"#);
    let before = c.http.wait_for(Duration::from_secs(90), "a frame done", || {
        let j = c.http.job(&id);
        (j["frames"]["done"].as_u64().unwrap() >= 1).then_some(j)
    });
    assert!(before["frames"]["done"].as_u64().unwrap() < 3, "the job finished before the kill: {before}");
    c.kill_and_restart();
    let after = c.http.job(&id);
    assert!(after["tiles"]["resumed"].as_u64().unwrap() >= 16, "the finished frame's tiles were kept: {after}");
    let job = c.http.wait_terminal(&id, Duration::from_secs(120));
    assert_eq!(job["state"], "done", "{job}");
    assert_eq!(job["frames"]["done"], 3, "{job}");
    let common = ["--width", "64", "--height", "64", "--spp", "48", "--tile", "16"];
    assert_frames_match(&c, &id, dir.path(), ANIMATED, &[3, 4, 5], &common);
}

#[test]
fn a_carried_hemicache_job_across_a_coordinator_restart_matches_render_frames() {
    let _g = serial();
    let dir = TempDir::new("framestemporal");
    // Workers sweep tile regions across two frames at a time (the carried state a worker keeps
    // is used); the chunk of the carried cache is the job's own setting `temporal_chunk`.
    let mut c = Coordinator::start(dir.path(), &["--local-workers", "0", "--frame-chunk", "2"]);
    let _a = c.start_worker(dir.path(), "worker-a", &["--slots", "1"]);
    let _b = c.start_worker(dir.path(), "worker-b", &["--slots", "1"]);
    c.wait_workers(2);
    let settings = r#"{"width":64,"height":64,"method":"hemicache","spp":16,"tile_size":16,"frames":"0-7","temporal_chunk":4}"#;
    let id = c.http.submit_ok(&scene(ANIMATED), settings);
    let before = c.http.wait_for(Duration::from_secs(120), "a frame done", || {
        let j = c.http.job(&id);
        (j["frames"]["done"].as_u64().unwrap() >= 1).then_some(j)
    });
    assert!(before["frames"]["done"].as_u64().unwrap() < 8, "the job finished before the kill: {before}");
    c.kill_and_restart();
    let job = c.http.wait_terminal(&id, Duration::from_secs(240));
    assert_eq!(job["state"], "done", "{job}");
    assert_eq!(job["frames"]["done"], 8, "{job}");
    // `render --frames` carries each tile from frame to frame; every farm frame is its frame.
    let common = ["--width", "64", "--height", "64", "--method", "hemicache", "--spp", "16", "--tile", "16", "--temporal-chunk", "4"];
    let mut args = common.to_vec();
    args.extend(["--frames", "0-7"]);
    let status = Command::new(bin("hemifarm"))
        .arg("render")
        .arg(scene(ANIMATED))
        .arg("-o")
        .arg(dir.path().join("range_#.exr"))
        .arg("--quiet")
        .args(&args)
        .status()
        .unwrap();
    assert!(status.success());
    for f in 0..8 {
        let r = c.http.raw_get(&format!("/v1/jobs/{id}/frames/{f}/result")).unwrap();
        assert_eq!(r.status().as_u16(), 200, "frame {f}");
        let farm = dir.path().join(format!("farm_{f}.exr"));
        std::fs::write(&farm, r.bytes().unwrap()).unwrap();
        assert_identical(&farm, &dir.path().join(format!("range_{f}.exr")));
    }
    // A frame rendered alone renders its chunk's earlier frames first: the same bits.
    assert_frames_match(&c, &id, dir.path(), ANIMATED, &[6], &common);
}
