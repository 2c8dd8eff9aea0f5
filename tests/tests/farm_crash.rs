//! Crash injection and damaged files: the coordinator is SIGKILLed at each durable step of a
//! tile's life (`HEMIFARM_CRASH_AT`, see the store's `crash` module) and at random moments,
//! and its files are damaged between runs (`tiles.bin` cut in half, `result.exr` truncated,
//! `hemifarm.sqlite` emptied or zeroed). Every job must still end bit-identical to
//! `hemifarm render`, or, for the lost database, start-up must refuse with what to do.
//!
//! The coordinator runs its embedded worker (`--local-workers`), so one SIGKILL stops the whole
//! farm at once, as a machine losing power would. Tests run one at a time: the machine is small.

use hemifarm_e2e::{Http, TempDir, assert_identical, bin, free_port, local_render, scene};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// 64×64 in 16×16 tiles: 16 tiles, a few seconds per run.
const SETTINGS: &str = r#"{"width":64,"height":64,"spp":16,"tile_size":16}"#;
const ARGS: &[&str] = &["--width", "64", "--height", "64", "--spp", "16", "--tile", "16"];
const TILES: u64 = 16;

/// The reference EXR, rendered once for every test.
fn reference() -> &'static Path {
    static REF: OnceLock<(TempDir, PathBuf)> = OnceLock::new();
    let (_, p) = REF.get_or_init(|| {
        let dir = TempDir::new("crash-ref");
        let p = dir.path().join("local.exr");
        local_render(&scene("room.gltf"), &p, ARGS);
        (dir, p)
    });
    p
}

/// A coordinator on fixed ports and a data dir, started and SIGKILLed as often as a test likes.
struct Farm {
    dir: TempDir,
    http_port: u16,
    grpc_port: u16,
    child: Option<Child>,
    http: Http,
    /// Coordinator runs so far (each appends to `coordinator.log`).
    runs: u32,
}

impl Farm {
    fn new(tag: &str) -> Farm {
        let http_port = free_port();
        Farm { dir: TempDir::new(tag), http_port, grpc_port: free_port(), child: None, http: Http::new(http_port, None), runs: 0 }
    }

    fn data(&self) -> PathBuf {
        self.dir.path().join("data")
    }

    fn log(&self) -> String {
        std::fs::read_to_string(self.dir.path().join("coordinator.log")).unwrap_or_default()
    }

    /// Starts `hemifarm serve` with `crash_at` as `HEMIFARM_CRASH_AT` (if any).
    fn spawn(&mut self, crash_at: Option<&str>) {
        self.spawn_full(crash_at, &["--local-workers", "2"]);
    }

    /// Starts `hemifarm serve` with other flags (no crash point).
    fn spawn_with(&mut self, flags: &[&str]) {
        self.spawn_full(None, flags);
    }

    fn spawn_full(&mut self, crash_at: Option<&str>, flags: &[&str]) {
        let log = std::fs::OpenOptions::new().create(true).append(true).open(self.dir.path().join("coordinator.log")).unwrap();
        let mut cmd = Command::new(bin("hemifarm"));
        cmd.args(["serve", "--lease-timeout", "30"])
            .args(flags)
            .arg("--listen")
            .arg(format!("127.0.0.1:{}", self.http_port))
            .arg("--grpc-listen")
            .arg(format!("127.0.0.1:{}", self.grpc_port))
            .arg("--data-dir")
            .arg(self.data())
            .env_remove("HEMIFARM_TOKEN")
            .env_remove("HEMIFARM_CRASH_AT")
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log);
        if let Some(c) = crash_at {
            cmd.env("HEMIFARM_CRASH_AT", c);
        }
        self.child = Some(cmd.spawn().expect("hemifarm serve"));
        self.runs += 1;
    }

    /// Starts the coordinator and waits until it answers `/healthz`.
    fn start(&mut self, crash_at: Option<&str>) {
        self.spawn(crash_at);
        self.wait_healthy();
    }

    fn wait_healthy(&mut self) {
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(30) {
            if let Some(st) = self.child.as_mut().unwrap().try_wait().unwrap() {
                panic!("the coordinator exited ({st}) before it was healthy; log:\n{}", self.log());
            }
            if self.http.raw_get("/healthz").is_ok_and(|r| r.status().as_u16() == 200) {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("the coordinator did not become healthy; log:\n{}", self.log());
    }

    /// Waits for a coordinator started with a crash point to kill itself; its exit status.
    fn wait_crash(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let t = Instant::now();
        loop {
            if let Some(st) = self.child.as_mut().unwrap().try_wait().unwrap() {
                self.child = None;
                return st;
            }
            assert!(t.elapsed() < timeout, "the planned crash did not happen; log:\n{}", self.log());
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    fn job_path(&self, id: &str, file: &str) -> PathBuf {
        self.data().join("jobs").join(id).join(file)
    }

    /// Waits for job `id` to end and checks it is done and bit-identical to the reference.
    fn assert_done_identical(&self, id: &str) {
        let job = self.http.wait_terminal(id, Duration::from_secs(120));
        assert_eq!(job["state"], "done", "{job}\nlog:\n{}", self.log());
        let out = self.dir.path().join(format!("farm-{}.exr", self.runs));
        self.http.download(id, &out);
        assert_identical(&out, reference());
    }
}

impl Drop for Farm {
    fn drop(&mut self) {
        self.kill();
        if std::thread::panicking() {
            eprintln!("--- coordinator log ---\n{}", self.log());
        }
    }
}

fn submit(f: &Farm) -> String {
    f.http.submit_ok(&scene("room.gltf"), SETTINGS)
}

fn cut(path: &Path, keep: impl FnOnce(u64) -> u64) -> (u64, u64) {
    let len = std::fs::metadata(path).unwrap().len();
    let to = keep(len);
    std::fs::OpenOptions::new().write(true).open(path).unwrap().set_len(to).unwrap();
    (len, to)
}

/// One run per (step, n): SIGKILL at the n-th passage of the step, restart, and the job must
/// end identical. `n` = 1 crashes on the first tile, 9 in the middle of the job.
#[test]
fn a_kill_at_every_durable_step_of_a_tile_loses_nothing() {
    let _g = serial();
    reference();
    let mut injected = 0;
    for step in ["append", "sync", "commit", "ack"] {
        for n in [1, 9] {
            let mut f = Farm::new(&format!("crash-{step}-{n}"));
            let plan = format!("{step}:{n}");
            f.start(Some(&plan));
            let id = submit(&f);
            let st = f.wait_crash(Duration::from_secs(120));
            assert!(!st.success(), "{plan}: exited with {st}");
            assert!(f.log().contains(&format!("HEMIFARM_CRASH_AT={plan}: killing")), "{plan}: {}", f.log());
            f.start(None);
            f.assert_done_identical(&id);
            injected += 1;
            eprintln!("{plan}: killed, restarted, bit-identical");
        }
    }
    eprintln!("crash points: {injected} injected, {injected} bit-identical");
}

/// SIGKILLs at pseudo-random moments of one job (seeded, so a failure can be replayed), then a
/// run to the end.
#[test]
fn kills_at_random_moments_lose_nothing() {
    let _g = serial();
    reference();
    let mut seed: u64 = std::env::var("HEMIFARM_CRASH_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(2026);
    let mut next = move || {
        // splitmix64: a reproducible spread of delays, nothing more.
        seed = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = seed;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    };
    let mut injected = 0;
    for round in 0..3 {
        let mut f = Farm::new(&format!("crash-random-{round}"));
        f.start(None);
        let id = submit(&f);
        for _ in 0..4 {
            let ms = 50 + next() % 1500;
            std::thread::sleep(Duration::from_millis(ms));
            f.kill();
            injected += 1;
            f.start(None);
        }
        f.assert_done_identical(&id);
    }
    eprintln!("random kills: {injected} injected, all 3 jobs bit-identical");
}

/// A crash in the middle of a job, then its `tiles.bin` cut in half: the rows that point past
/// the cut are dropped when the store opens, those tiles are rendered again, and new tiles are
/// not written over bytes that old rows point at.
#[test]
fn tiles_bin_cut_in_half_after_a_crash_is_rendered_again() {
    let _g = serial();
    reference();
    let mut f = Farm::new("crash-cut-tiles");
    f.start(Some("commit:10"));
    let id = submit(&f);
    f.wait_crash(Duration::from_secs(120));
    let (was, now) = cut(&f.job_path(&id, "tiles.bin"), |l| l / 2);
    assert!(now > 0 && now < was);
    f.start(None);
    assert!(f.log().contains("fails verification, rendering it again"), "{}", f.log());
    let job = f.http.job(&id);
    let resumed = job["tiles"]["resumed"].as_u64().unwrap();
    assert!(resumed > 0 && resumed < TILES, "{job}");
    f.assert_done_identical(&id);
}

/// A done job whose `result.exr` is truncated (and then also its `tiles.bin`): the download
/// is refused with a JSON 500 naming the damage, never a 200 with bad bytes; the job stitches
/// (and, with its tiles damaged too, renders) again and ends identical.
#[test]
fn a_truncated_result_is_never_served_and_is_stitched_again() {
    let _g = serial();
    reference();
    let mut f = Farm::new("crash-cut-result");
    f.start(None);
    let id = submit(&f);
    f.assert_done_identical(&id);
    f.kill();

    // 1. result.exr truncated, tiles intact: stitched again.
    cut(&f.job_path(&id, "result.exr"), |l| l / 3);
    f.start(None);
    let r = f.http.raw_get(&format!("/v1/jobs/{id}/result")).unwrap();
    assert_eq!(r.status().as_u16(), 500);
    let body: serde_json::Value = r.json().unwrap();
    assert_eq!(body["error"]["code"], "storage", "{body}");
    assert!(body["error"]["message"].as_str().unwrap().contains("result.exr is"), "{body}");
    f.assert_done_identical(&id);
    f.kill();

    // 2. Both truncated: the tiles past the cut are rendered again before stitching.
    cut(&f.job_path(&id, "result.exr"), |l| l / 2);
    cut(&f.job_path(&id, "tiles.bin"), |l| l / 2);
    f.start(None);
    let r = f.http.raw_get(&format!("/v1/jobs/{id}/result")).unwrap();
    assert_eq!(r.status().as_u16(), 500);
    f.assert_done_identical(&id);
    assert!(f.log().contains("rendering damaged tiles again"), "{}", f.log());
}

/// `hemifarm.sqlite` emptied (0 bytes) or overwritten with zeros beside job directories:
/// start-up refuses and says what to do; restored, the farm finishes the job.
#[test]
fn a_lost_database_beside_job_files_is_refused_with_what_to_do() {
    let _g = serial();
    reference();
    let mut f = Farm::new("crash-sqlite");
    f.start(Some("commit:5"));
    let id = submit(&f);
    f.wait_crash(Duration::from_secs(120));
    let db = f.data().join("hemifarm.sqlite");
    // Checkpoint-free copy of the database and its WAL, to restore afterwards.
    let saved: Vec<(PathBuf, Vec<u8>)> = ["hemifarm.sqlite", "hemifarm.sqlite-wal"]
        .iter()
        .map(|n| f.data().join(n))
        .filter(|p| p.exists())
        .map(|p| {
            let b = std::fs::read(&p).unwrap();
            (p, b)
        })
        .collect();
    for (damage, expect) in [("empty", "is empty (0 bytes)"), ("zeroed", "cannot read the database")] {
        let len = std::fs::metadata(&db).unwrap().len();
        match damage {
            "empty" => std::fs::write(&db, b"").unwrap(),
            _ => std::fs::write(&db, vec![0u8; len.max(4096) as usize]).unwrap(),
        }
        let _ = std::fs::remove_file(f.data().join("hemifarm.sqlite-wal"));
        let _ = std::fs::remove_file(f.data().join("hemifarm.sqlite-shm"));
        f.spawn(None);
        let st = f.wait_crash(Duration::from_secs(30));
        assert!(!st.success(), "{damage}: the coordinator started on a lost database");
        let log = f.log();
        assert!(log.contains("refusing to start") || log.contains(expect), "{damage}: {log}");
        assert!(log.contains(expect) && log.contains("Restore hemifarm.sqlite from a backup"), "{damage}: {log}");
        for (p, b) in &saved {
            std::fs::write(p, b).unwrap();
        }
    }
    f.start(None);
    f.assert_done_identical(&id);
}

/// A tmpfs of a few MiB under /tmp, unmounted when dropped; None where mounting is not
/// allowed (not root): the full-disk test then fails, unless `HEMIFARM_SKIP_FULL_DISK_TESTS=1`
/// says to skip it on purpose (as the browser and OIDN tests do; CI runs as root and never
/// sets it).
struct SmallFs(PathBuf);

impl SmallFs {
    fn mount(tag: &str, mib: u32) -> Option<SmallFs> {
        let p = std::env::temp_dir().join(format!("hemifarm-full-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&p).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={mib}m"), "tmpfs"])
            .arg(&p)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            let _ = std::fs::remove_dir(&p);
            return None;
        }
        Some(SmallFs(p))
    }

    /// Writes a filler file until the file system answers ENOSPC (the real error, asserted).
    fn fill(&self) -> PathBuf {
        use std::io::Write;
        let p = self.0.join("filler");
        let mut f = std::fs::File::create(&p).unwrap();
        let big = vec![0xa5u8; 64 * 1024];
        let mut err = None;
        while err.is_none() {
            if let Err(e) = f.write_all(&big) {
                // Top up to the last byte, then stop at the first refusal.
                while f.write_all(&[0xa5]).is_ok() {}
                err = Some(e);
            }
        }
        let e = err.unwrap();
        assert_eq!(e.raw_os_error(), Some(28), "expected ENOSPC, got {e}");
        p
    }
}

impl Drop for SmallFs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
        let _ = std::fs::remove_dir(&self.0);
    }
}

/// The data dir on a full file system: a submission answers 507 with the JSON error; a job
/// whose tiles cannot be written ends `failed` with the error; a DELETE answers 204 only if
/// the deletion is durable (a restart agrees with what it answered); and with space back the
/// farm renders again, bit-identical.
#[test]
fn a_full_disk_answers_507_fails_the_job_with_the_error_and_deletes_only_durably() {
    let _g = serial();
    reference();
    let Some(fs) = SmallFs::mount("disk", 24) else {
        if std::env::var("HEMIFARM_SKIP_FULL_DISK_TESTS").is_ok_and(|v| v == "1") {
            eprintln!("SKIPPED full-disk test: cannot mount a tmpfs here and HEMIFARM_SKIP_FULL_DISK_TESTS=1");
            return;
        }
        panic!(
            "the full-disk test mounts a small tmpfs, which needs root (`mount -t tmpfs` failed); \
             run as root, or set HEMIFARM_SKIP_FULL_DISK_TESTS=1 to skip it on purpose"
        );
    };
    let mut f = Farm::new("crash-full");
    // The data dir lives on the small file system: a symlink keeps Farm's layout.
    std::os::unix::fs::symlink(&fs.0, f.data()).unwrap();
    let (mut injected, mut survived) = (0, 0);

    // 1. A finished job, then the disk fills: a new submission is refused with 507.
    f.start(None);
    let done_id = submit(&f);
    f.assert_done_identical(&done_id);
    let filler = fs.fill();
    let tiny = std::fs::read(scene("tiny.gltf")).unwrap();
    let (status, body) = f.http.submit(tiny.clone(), r#"{"width":16,"height":16,"spp":1}"#);
    assert_eq!(status, 507, "{body}");
    assert_eq!(body["error"]["code"], "insufficient_storage", "{body}");
    assert!(body["error"]["message"].as_str().unwrap().contains("No space left"), "{body}");
    injected += 1;
    survived += 1;

    // 2. DELETE while full: 204 only if durable; a restart must agree with the answer.
    let r = f.http.request(reqwest::Method::DELETE, &format!("/v1/jobs/{done_id}")).send().unwrap();
    let code = r.status().as_u16();
    let text = r.text().unwrap();
    assert!(code == 204 || code == 507 || code == 500, "{code} {text}");
    std::fs::remove_file(&filler).unwrap();
    f.kill();
    f.start(None);
    let back = f.http.try_job(&done_id);
    if code == 204 {
        assert!(back.is_none(), "deleted (204), yet back after a restart: {back:?}");
    } else {
        let body: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert!(body["error"]["message"].as_str().is_some(), "{text}");
        assert_eq!(back.expect("refused deletion, yet the job is gone")["state"], "done");
    }
    eprintln!("DELETE while full answered {code}; the restart agreed");

    // 3. A job whose tiles cannot be stored: submitted with room to spare, then the disk fills
    //    before the (remote, started late) worker renders it.
    f.kill();
    f.spawn_with(&["--local-workers", "0"]);
    f.wait_healthy();
    let id = submit(&f);
    let filler = fs.fill();
    let mut worker = Command::new(bin("hemifarm-worker"))
        .args(["--coordinator", &format!("http://127.0.0.1:{}", f.grpc_port), "--id", "w-full", "--slots", "1"])
        .env_remove("HEMIFARM_TOKEN")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let job = f.http.wait_terminal(&id, Duration::from_secs(120));
    let _ = worker.kill();
    let _ = worker.wait();
    assert_eq!(job["state"], "failed", "{job}");
    let err = job["error"].as_str().unwrap_or_default();
    assert!(err.contains("cannot store tile") && err.contains("No space left"), "{job}");
    injected += 1;
    survived += 1;

    // 4. Space back: the same job submitted again renders, bit-identical.
    std::fs::remove_file(&filler).unwrap();
    f.kill();
    f.start(None);
    let again = submit(&f);
    f.assert_done_identical(&again);
    eprintln!("disk full: {injected} faults injected, {survived} answered as documented");
}
