//! `target_error` and `time_limit` on the farm, end to end: the passes are scheduled in waves
//! (each frame's next pass decided when its last one is durable, by the renderer's own rule),
//! and the result is bit-identical to `hemifarm render` with the same settings: adaptive on
//! and off, through `hemifarm submit`, and across a coordinator restart between waves. A
//! `time_limit` job ends with K passes (ramping up in samples) and equals `hemifarm render
//! --passes K` with a limit that lets all K through. Bad values are refused 422 naming the field.

use hemifarm_e2e::{Coordinator, TempDir, assert_identical, bin, local_render, scene};
use serde_json::Value;
use std::path::Path;
use std::process::Command;
use std::sync::Mutex;
use std::time::Duration;

// The restart and time-limit tests are timing-sensitive on a shared machine: one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The hemicache (its image depends on each pass's shifted tile grid) on a small room.
const COMMON: [&str; 8] = ["--width", "32", "--height", "32", "--method", "hemicache", "--tile", "16"];
const SETTINGS: &str = r#""width":32,"height":32,"method":"hemicache","tile_size":16"#;

/// `hemifarm render` with `args` after [`COMMON`]; the film's stats JSON (passes, estimate).
fn render_local(dir: &Path, name: &str, args: &[&str]) -> (std::path::PathBuf, Value) {
    let out = dir.join(format!("{name}.exr"));
    let stats = dir.join(format!("{name}.json"));
    let mut all: Vec<&str> = COMMON.to_vec();
    all.extend(args);
    all.extend(["--stats", stats.to_str().unwrap()]);
    local_render(&scene("room.gltf"), &out, &all);
    (out, serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap())
}

/// The estimated relMSE `hemifarm render --passes n <extra>` reaches: a target some passes away.
fn estimate_after(dir: &Path, n: u32, extra: &[&str]) -> f64 {
    let n = n.to_string();
    let mut args = vec!["--passes", n.as_str()];
    args.extend(extra);
    let (_, stats) = render_local(dir, &format!("passes{n}"), &args);
    stats["estimated_relmse"].as_f64().expect("an estimate")
}

fn two_workers(dir: &Path) -> (Coordinator, Vec<hemifarm_e2e::Worker>) {
    let c = Coordinator::start(dir, &["--local-workers", "0"]);
    let w = vec![c.start_worker(dir, "worker-a", &["--slots", "1"]), c.start_worker(dir, "worker-b", &["--slots", "1"])];
    c.wait_workers(2);
    (c, w)
}

/// The farm's job and `hemifarm render` agree on the passes, the estimate and every bit.
fn assert_matches_local(c: &Coordinator, dir: &Path, id: &str, job: &Value, name: &str, args: &[&str]) -> Value {
    assert_eq!(job["state"], "done", "{job}");
    assert_eq!(job["progress"], 1.0, "{job}");
    let (local, stats) = render_local(dir, name, args);
    assert_eq!(job["passes_done"], stats["passes"], "passes: farm {job}, local {stats}");
    assert_eq!(job["estimated_relmse"], stats["estimated_relmse"], "estimate: farm {job}, local {stats}");
    let farm = dir.join(format!("{name}_farm.exr"));
    c.http.download(id, &farm);
    assert_identical(&farm, &local);
    stats
}

#[test]
fn target_error_matches_local_render_with_adaptive_passes_on_and_off() {
    let _g = serial();
    let dir = TempDir::new("waves-target");
    let (c, _w) = two_workers(dir.path());
    let target = estimate_after(dir.path(), 7, &[]);
    let t = target.to_string();

    // Adaptive (the default): after 4 passes only the tiles still above the target render.
    let id = c.http.submit_ok(&scene("room.gltf"), &format!(r#"{{{SETTINGS},"target_error":{t}}}"#));
    let job = c.http.wait_terminal(&id, Duration::from_secs(120));
    let stats = assert_matches_local(&c, dir.path(), &id, &job, "adaptive", &["--target-error", &t]);
    let passes = stats["passes"].as_u64().unwrap();
    assert!(passes > 4, "the target should take the adaptive passes: {stats}");
    assert!(job["estimated_relmse"].as_f64().unwrap() <= target, "{job}");
    let counts = hemifarm_render::film::Film::read_exr(&dir.path().join("adaptive.exr")).unwrap();
    let counts = counts.channel("passes").unwrap();
    let (lo, hi) = counts.iter().fold((f32::MAX, 0.0f32), |(a, b), &v| (a.min(v), b.max(v)));
    assert!(lo >= 4.0 && hi > lo, "adaptive passes should leave quiet tiles behind: {lo}..{hi}");
    // The plan grew by a wave per pass; fewer tiles than every pass on every tile.
    assert_eq!(job["frames"]["list"][0]["passes_done"], passes, "{job}");
    assert_eq!(job["tiles"]["done"], job["tiles"]["total"], "{job}");
    eprintln!("adaptive: target {t}, {passes} passes, {} work items", job["tiles"]["total"]);

    // Uniform passes, through `hemifarm submit --target-error --no-adaptive --wait`.
    let out = dir.path().join("uniform_submit.exr");
    let o = Command::new(bin("hemifarm"))
        .arg("submit")
        .arg(scene("room.gltf"))
        .args(["--server", &c.http.base])
        .args(COMMON)
        .args(["--target-error", &t, "--no-adaptive", "--wait", "--quiet", "-o"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "submit failed: {}", String::from_utf8_lossy(&o.stderr));
    let id = String::from_utf8(o.stdout).unwrap().trim().to_string();
    let job = c.http.job(&id);
    assert_eq!(job["settings"]["adaptive"], false, "{job}");
    let stats = assert_matches_local(&c, dir.path(), &id, &job, "uniform", &["--target-error", &t, "--no-adaptive"]);
    assert_identical(&out, &dir.path().join("uniform.exr"));
    assert!(stats["passes"].as_u64().unwrap() <= 7, "uniform passes stop where 7 passes are: {stats}");
    eprintln!("uniform: {} passes, {} work items", stats["passes"], job["tiles"]["total"]);
}

#[test]
fn coordinator_restart_between_waves_ends_bit_identical() {
    let _g = serial();
    let dir = TempDir::new("waves-restart");
    let (mut c, _w) = two_workers(dir.path());
    // More passes, and more work per pass, so the kill lands mid-job.
    let target = estimate_after(dir.path(), 12, &["--spp", "8"]);
    let t = target.to_string();
    let id = c.http.submit_ok(&scene("room.gltf"), &format!(r#"{{{SETTINGS},"spp":8,"target_error":{t}}}"#));
    let before = c.http.wait_for(Duration::from_secs(120), "two passes done", || {
        let j = c.http.job(&id);
        (j["passes_done"].as_u64().unwrap() >= 2).then_some(j)
    });
    assert_eq!(before["state"], "running", "the job finished before the kill: {before}");
    eprintln!(
        "restart: killed at {} passes, {} of {} work items",
        before["passes_done"], before["tiles"]["done"], before["tiles"]["total"]
    );
    c.kill_and_restart();
    let after = c.http.job(&id);
    assert!(after["tiles"]["resumed"].as_u64().unwrap() >= 8, "the finished passes' tiles were kept: {after}");
    assert!(after["tiles"]["total"].as_u64().unwrap() >= before["tiles"]["total"].as_u64().unwrap(), "the waves were replayed: {after}");
    let job = c.http.wait_terminal(&id, Duration::from_secs(180));
    assert_matches_local(&c, dir.path(), &id, &job, "restarted", &["--spp", "8", "--target-error", &t]);
}

#[test]
fn a_time_limit_job_ends_with_its_passes_and_equals_that_many_passes_locally() {
    let _g = serial();
    let dir = TempDir::new("waves-time");
    let (c, _w) = two_workers(dir.path());
    // spp 4: the passes ramp 1, 1, 2, 4, 4, … spp and weigh by their samples, on the workers,
    // in the waves' estimate and in the stitched mean alike.
    let id = c.http.submit_ok(&scene("room.gltf"), &format!(r#"{{{SETTINGS},"spp":4,"time_limit":1.5}}"#));
    let job = c.http.wait_terminal(&id, Duration::from_secs(120));
    assert_eq!(job["state"], "done", "{job}");
    let k = job["passes_done"].as_u64().unwrap();
    assert!(k >= 2, "1.5 s should give this small frame several passes: {job}");
    eprintln!("time_limit 1.5 s: {k} passes in {:.2} s", job["elapsed"].as_f64().unwrap());
    // A pass starts only when the cost per sample so far says it ends within the limit (the
    // rule's arithmetic is `passes::tests::a_time_limit_holds_back_the_next_pass_and_the_denoise_step`),
    // so the job may end a little before 1.5 s; what matters here is farm = local below: the
    // same K ramped passes, which a limit of 10⁶ s lets through.
    let args = ["--spp", "4", "--passes", &k.to_string(), "--time-limit", "1000000"];
    let (local, stats) = render_local(dir.path(), "time", &args);
    assert_eq!(job["estimated_relmse"], stats["estimated_relmse"], "{job}");
    let farm = dir.path().join("time_farm.exr");
    c.http.download(&id, &farm);
    assert_identical(&farm, &local);
}

#[test]
fn bad_pass_settings_are_refused_naming_the_field() {
    let _g = serial();
    let dir = TempDir::new("waves-bad");
    let c = Coordinator::start(dir.path(), &["--local-workers", "0"]);
    let bytes = std::fs::read(scene("room.gltf")).unwrap();
    for field in ["target_error", "time_limit", "passes"] {
        for bad in ["0", "-1", "\"NaN\"", "\"fast\""] {
            let (code, body) = c.http.submit(bytes.clone(), &format!(r#"{{"width":16,"height":16,"{field}":{bad}}}"#));
            assert_eq!(code, 422, "{field} {bad}: {body}");
            let m = body["error"]["message"].as_str().unwrap();
            assert!(m.contains(field), "{field} {bad}: {m}");
        }
    }
    // The CLI checks before sending: a NaN would travel as JSON `null`, i.e. no limit at all.
    for (flag, bad) in [("--target-error", "NaN"), ("--time-limit=-1", ""), ("--target-error", "0")] {
        let mut cmd = Command::new(bin("hemifarm"));
        cmd.arg("submit").arg(scene("room.gltf")).args(["--server", &c.http.base, flag]);
        if !bad.is_empty() {
            cmd.arg(bad);
        }
        let o = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        let name = if flag.contains("time") { "time_limit" } else { "target_error" };
        assert!(!o.status.success() && err.contains(name), "{flag} {bad}: {err}");
    }
    assert_eq!(c.http.get("/v1/jobs")["jobs"].as_array().unwrap().len(), 0, "nothing was queued");
}
