//! Rule 1 end to end: a job rendered by a coordinator with two remote worker processes, or by
//! the embedded default's in-process worker slots, is bit-identical to `hemifarm render` with
//! the same settings; and the quick start (`hemifarm serve` + `hemifarm submit --wait`) works as
//! the README says.

use hemifarm_e2e::{Coordinator, TempDir, assert_identical, bin, local_render, scene};
use std::process::Command;
use std::time::Duration;

fn two_workers_match(tag: &str, settings: &str, render_args: &[&str]) {
    let dir = TempDir::new(tag);
    let c = Coordinator::start(dir.path(), &["--local-workers", "0"]);
    let _a = c.start_worker(dir.path(), "worker-a", &["--slots", "1"]);
    let _b = c.start_worker(dir.path(), "worker-b", &["--slots", "1"]);
    c.wait_workers(2);
    let id = c.http.submit_ok(&scene("room.gltf"), settings);
    let job = c.http.wait_terminal(&id, Duration::from_secs(60));
    assert_eq!(job["state"], "done", "{job}");
    assert_eq!(job["progress"], 1.0);
    assert_eq!(job["tiles"]["done"], job["tiles"]["total"]);
    assert!(job["rays"].as_u64().unwrap() > 0, "{job}");

    // Both workers took part, and together they rendered every tile exactly once.
    let workers = c.http.get("/v1/workers");
    let done: Vec<u64> = workers["workers"].as_array().unwrap().iter().map(|w| w["tiles_done"].as_u64().unwrap()).collect();
    assert_eq!(done.len(), 2, "{workers}");
    assert!(done.iter().all(|&n| n > 0), "a worker rendered nothing: {workers}");
    assert_eq!(done.iter().sum::<u64>(), job["tiles"]["total"].as_u64().unwrap(), "{workers}");

    let farm = dir.path().join("farm.exr");
    c.http.download(&id, &farm);
    let local = dir.path().join("local.exr");
    local_render(&scene("room.gltf"), &local, render_args);
    assert_identical(&farm, &local);
}

#[test]
fn two_workers_path_tracer_matches_local_render_bit_for_bit() {
    two_workers_match(
        "path",
        r#"{"width":64,"height":64,"spp":8,"tile_size":16}"#,
        &["--width", "64", "--height", "64", "--spp", "8", "--tile", "16"],
    );
}

#[test]
fn two_workers_hemicache_matches_local_render_bit_for_bit() {
    // The hemicache's image depends on the tile (its cache lives per tile), so this also proves
    // the farm cuts the same tiles as the local renderer.
    two_workers_match(
        "hemicache",
        r#"{"width":64,"height":48,"method":"hemicache","tile_size":16}"#,
        &["--width", "64", "--height", "48", "--method", "hemicache", "--tile", "16"],
    );
}

#[test]
fn embedded_slots_over_the_in_process_channel_match_local_render_bit_for_bit() {
    let dir = TempDir::new("inproc");
    let c = Coordinator::start(dir.path(), &["--local-workers", "2"]);
    c.wait_workers(1);
    let cases = [
        (r#"{"width":64,"height":48,"method":"hemicache","tile_size":16}"#, &["--method", "hemicache"][..]),
        (r#"{"width":64,"height":48,"spp":8,"tile_size":16}"#, &["--spp", "8"][..]),
    ];
    let mut tiles = 0;
    for (i, (settings, args)) in cases.iter().enumerate() {
        let id = c.http.submit_ok(&scene("room.gltf"), settings);
        let job = c.http.wait_terminal(&id, Duration::from_secs(60));
        assert_eq!(job["state"], "done", "{job}");
        tiles += job["tiles"]["total"].as_u64().unwrap();
        let farm = dir.path().join(format!("farm-{i}.exr"));
        c.http.download(&id, &farm);
        let local = dir.path().join(format!("local-{i}.exr"));
        local_render(&scene("room.gltf"), &local, &[&["--width", "64", "--height", "48", "--tile", "16"][..], args].concat());
        assert_identical(&farm, &local);
    }
    // One worker, the embedded one, reached through no socket, rendered every tile.
    let workers = c.http.get("/v1/workers");
    let w = &workers["workers"][0];
    assert_eq!(workers["workers"].as_array().unwrap().len(), 1, "{workers}");
    assert_eq!((w["peer"].as_str(), w["slots"].as_u64()), (Some("in-process"), Some(2)), "{workers}");
    assert_eq!(w["tiles_done"].as_u64(), Some(tiles), "{workers}");
}

#[test]
fn quick_start_serve_and_submit_wait() {
    let dir = TempDir::new("quickstart");
    // The embedded default: in-process workers, nothing else started.
    let c = Coordinator::start(dir.path(), &[]);
    let out = dir.path().join("out.exr");
    let o = Command::new(bin("hemifarm"))
        .args(["submit", scene("room.gltf").to_str().unwrap(), "--server", &c.http.base])
        .args(["--width", "48", "--height", "32", "--spp", "4", "--tile", "16", "--priority", "3", "--wait", "--quiet"])
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "submit failed: {}", String::from_utf8_lossy(&o.stderr));
    let id = String::from_utf8(o.stdout).unwrap().trim().to_string();
    let job = c.http.job(&id);
    assert_eq!(job["state"], "done");
    assert_eq!(job["priority"], 3);
    let local = dir.path().join("local.exr");
    local_render(&scene("room.gltf"), &local, &["--width", "48", "--height", "32", "--spp", "4", "--tile", "16"]);
    assert_identical(&out, &local);

    // `hemifarm status` lists it; `status ID` prints its JSON.
    let o = Command::new(bin("hemifarm")).args(["status", "--server", &c.http.base]).output().unwrap();
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && table.contains(&id) && table.contains("done"), "{table}");
    let o = Command::new(bin("hemifarm")).args(["status", &id, "--server", &c.http.base]).output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["id"], id.as_str());

    // The preview of a finished job is a PNG of the frame's size.
    let r = c.http.raw_get(&format!("/v1/jobs/{id}/preview.png")).unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let png = r.bytes().unwrap();
    assert_eq!(&png[1..4], b"PNG");
    assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 48);
    assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), 32);

    // The event stream of a finished job ends with one `done` event.
    let r = c.http.raw_get(&format!("/v1/jobs/{id}/events")).unwrap();
    let text = r.text().unwrap();
    assert!(text.contains("event: done"), "{text}");
}
