//! End-to-end test helpers: start the real `hemifarm` and `hemifarm-worker` binaries on
//! loopback with random ports, talk to them over HTTP, and compare their EXRs with a local
//! `hemifarm render` bit for bit.
//!
//! # Layout
//! - [`bin`]: where the binaries are (`target/release`, next to the test executable).
//! - [`Coordinator`], [`Worker`]: child processes, killed on drop; logs under their dir.
//! - [`Http`]: a tiny blocking JSON client for the API.
//! - [`local_render`], [`assert_identical`]: the reference and the comparison.
//! - [`fake_worker`]: a hostile worker speaking the real protocol.
//!
//! The binaries must be built in the same profile first. `cargo test --release --workspace`
//! does that by itself (coordinator and worker have integration tests of their own, so cargo
//! builds their binaries before running any test); `.ci/run` also runs
//! `cargo build --release --workspace` first.

pub mod fake_worker;

use hemifarm_render::film::Film;
use serde_json::Value;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A built binary of this workspace, in the profile the tests were built with.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    // target/<profile>/deps/<test> → target/<profile>/<name>
    let dir = exe.parent().and_then(|d| d.parent()).expect("target dir");
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} is missing: run `cargo build --release --workspace` (or `cargo test --release --workspace`) first",
        p.display()
    );
    p
}

pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

pub fn scene(name: &str) -> PathBuf {
    repo_root().join("tests/scenes").join(name)
}

/// A port nobody listens on right now.
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A fresh directory for one test (the `tempfile` crate's), removed on drop unless the test
/// failed: then it is kept, with the coordinator's logs, for a look.
#[derive(Debug)]
pub struct TempDir(tempfile::TempDir);

impl TempDir {
    pub fn new(tag: &str) -> TempDir {
        TempDir(tempfile::Builder::new().prefix(&format!("hemifarm-e2e-{tag}-")).tempdir().unwrap())
    }

    pub fn path(&self) -> &Path {
        self.0.path()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.disable_cleanup(true);
            eprintln!("kept {} for a look", self.0.path().display());
        }
    }
}

fn spawn_logged(cmd: &mut Command, log: &Path) -> Child {
    let out = std::fs::OpenOptions::new().create(true).append(true).open(log).unwrap();
    let err = out.try_clone().unwrap();
    cmd.stdin(Stdio::null()).stdout(out).stderr(err).spawn().unwrap_or_else(|e| panic!("cannot start {cmd:?}: {e}"))
}

/// A child process killed on drop, its output in `log` (printed if the test fails): the
/// coordinators and workers the TLS tests start with flags of their own.
pub struct Proc {
    pub child: Child,
    pub log: PathBuf,
}

impl Proc {
    /// Starts the binary `program` with `args`, without the token and CA environment
    /// variables a developer's shell may hold.
    pub fn start<S: AsRef<std::ffi::OsStr>>(program: &str, args: &[S], log: PathBuf) -> Proc {
        let _ = std::fs::remove_file(&log);
        let child = spawn_logged(Command::new(bin(program)).args(args).env_remove("HEMIFARM_TOKEN").env_remove("HEMIFARM_TLS_CA"), &log);
        Proc { child, log }
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Waits until the log contains `what`.
    pub fn wait_log(&self, what: &str, timeout: Duration) {
        let t = Instant::now();
        while !self.log().contains(what) {
            assert!(t.elapsed() < timeout, "no {what:?} in {} within {timeout:?}:\n{}", self.log.display(), self.log());
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if std::thread::panicking() {
            eprintln!("--- {} ---\n{}", self.log.display(), self.log());
        }
    }
}

/// Sends a signal by name (`STOP`, `CONT`, `KILL`) to a child we started.
pub fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill").arg(format!("-{sig}")).arg(child.id().to_string()).status().map(|s| s.success()).unwrap_or(false);
    assert!(ok, "kill -{sig} {} failed", child.id());
}

/// A `hemifarm serve` process.
pub struct Coordinator {
    pub child: Child,
    pub http_port: u16,
    pub grpc_port: u16,
    pub data_dir: PathBuf,
    pub log: PathBuf,
    pub args: Vec<String>,
    pub http: Http,
}

impl Coordinator {
    /// Starts a coordinator in `dir` with `extra` flags (e.g. `--local-workers 0`) and waits
    /// until `/healthz` answers.
    pub fn start(dir: &Path, extra: &[&str]) -> Coordinator {
        Coordinator::start_env(dir, extra, &[])
    }

    /// [`Coordinator::start`] with extra environment variables for the coordinator process.
    pub fn start_env(dir: &Path, extra: &[&str], env: &[(&str, &str)]) -> Coordinator {
        // A port `free_port` found free can be taken before `serve` binds it (another test's
        // connection gets it as its ephemeral port): `serve` then says so and exits, and is
        // started again on other ports.
        for attempt in 0..5 {
            let http_port = free_port();
            let grpc_port = free_port();
            let data_dir = dir.join("data");
            let mut args: Vec<String> = vec![
                "serve".into(),
                "--listen".into(),
                format!("127.0.0.1:{http_port}"),
                "--grpc-listen".into(),
                format!("127.0.0.1:{grpc_port}"),
                "--data-dir".into(),
                data_dir.display().to_string(),
            ];
            args.extend(extra.iter().map(|s| s.to_string()));
            let token = extra.iter().position(|a| *a == "--token").map(|i| extra[i + 1].to_string());
            let log = dir.join("coordinator.log");
            let child =
                spawn_logged(Command::new(bin("hemifarm")).args(&args).env_remove("HEMIFARM_TOKEN").envs(env.iter().copied()), &log);
            let http = Http::new(http_port, token);
            let mut c = Coordinator { child, http_port, grpc_port, data_dir, log, args, http };
            if c.healthy_within(Duration::from_secs(20)) {
                return c;
            }
            if attempt == 4 || !c.log_text().contains("Address already in use") {
                panic!("coordinator did not become healthy; log:\n{}", c.log_text());
            }
        }
        unreachable!("the last attempt panics")
    }

    /// Whether `/healthz` answers 200 within `timeout` (false at once if the process exited).
    fn healthy_within(&mut self, timeout: Duration) -> bool {
        let t = Instant::now();
        while t.elapsed() < timeout {
            if let Ok(r) = self.http.raw_get("/healthz") {
                if r.status().as_u16() == 200 {
                    return true;
                }
            }
            if matches!(self.child.try_wait(), Ok(Some(_))) {
                return false;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        false
    }

    fn wait_healthy(&mut self) {
        if !self.healthy_within(Duration::from_secs(20)) {
            panic!("coordinator did not become healthy; log:\n{}", self.log_text());
        }
    }

    /// SIGKILL, then the same command line again (same ports, same data dir).
    pub fn kill_and_restart(&mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
        let log = self.log.clone();
        self.child = spawn_logged(Command::new(bin("hemifarm")).args(&self.args).env_remove("HEMIFARM_TOKEN"), &log);
        self.wait_healthy();
    }

    pub fn grpc_url(&self) -> String {
        format!("http://127.0.0.1:{}", self.grpc_port)
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    pub fn start_worker(&self, dir: &Path, name: &str, extra: &[&str]) -> Worker {
        let log = dir.join(format!("{name}.log"));
        let mut args: Vec<String> = vec!["--coordinator".into(), self.grpc_url(), "--id".into(), name.into()];
        args.extend(extra.iter().map(|s| s.to_string()));
        if let Some(t) = &self.http.token {
            if !extra.contains(&"--token") {
                args.push("--token".into());
                args.push(t.clone());
            }
        }
        let child = spawn_logged(Command::new(bin("hemifarm-worker")).args(&args).env_remove("HEMIFARM_TOKEN"), &log);
        Worker { child, log, name: name.into() }
    }

    /// Waits until `n` workers are connected.
    pub fn wait_workers(&self, n: usize) {
        self.http.wait_for(Duration::from_secs(20), "workers to connect", || {
            let w = self.http.get("/v1/workers");
            (w["workers"].as_array().map_or(0, |a| a.len()) >= n).then_some(())
        });
    }
}

impl Drop for Coordinator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if std::thread::panicking() {
            eprintln!("--- coordinator log ---\n{}", self.log_text());
        }
    }
}

/// A `hemifarm-worker` process.
pub struct Worker {
    pub child: Child,
    pub log: PathBuf,
    pub name: String,
}

impl Drop for Worker {
    fn drop(&mut self) {
        // A stopped process ignores SIGKILL until... it does not: SIGKILL works on stopped
        // processes, but continue it anyway so nothing lingers.
        let _ = Command::new("kill").arg("-CONT").arg(self.child.id().to_string()).stderr(Stdio::null()).status();
        let _ = self.child.kill();
        let _ = self.child.wait();
        if std::thread::panicking() {
            eprintln!("--- worker {} log ---\n{}", self.name, std::fs::read_to_string(&self.log).unwrap_or_default());
        }
    }
}

/// A blocking client for the coordinator's API.
pub struct Http {
    pub base: String,
    pub token: Option<String>,
    client: reqwest::blocking::Client,
}

impl Http {
    pub fn new(port: u16, token: Option<String>) -> Http {
        Http {
            base: format!("http://127.0.0.1:{port}"),
            token,
            client: reqwest::blocking::Client::builder().timeout(Duration::from_secs(60)).build().unwrap(),
        }
    }

    pub fn request(&self, method: reqwest::Method, path: &str) -> reqwest::blocking::RequestBuilder {
        let r = self.client.request(method, format!("{}{path}", self.base));
        match &self.token {
            Some(t) => r.bearer_auth(t),
            None => r,
        }
    }

    pub fn raw_get(&self, path: &str) -> reqwest::Result<reqwest::blocking::Response> {
        self.request(reqwest::Method::GET, path).send()
    }

    /// GET that must succeed with JSON.
    pub fn get(&self, path: &str) -> Value {
        let r = self.raw_get(path).unwrap_or_else(|e| panic!("GET {path}: {e}"));
        let status = r.status();
        let v: Value = r.json().unwrap_or(Value::Null);
        assert!(status.is_success(), "GET {path}: {status} {v}");
        v
    }

    /// POST /v1/jobs; returns (status, body). The multipart body is built in memory, not
    /// streamed, so a server that answers early (401, 413) is read like curl reads it.
    pub fn submit(&self, scene_bytes: Vec<u8>, settings: &str) -> (u16, Value) {
        let boundary = "hemifarm-e2e-boundary-7d1f";
        let mut body = Vec::with_capacity(scene_bytes.len() + settings.len() + 512);
        body.extend_from_slice(
            format!("--{boundary}\r\nContent-Disposition: form-data; name=\"scene\"; filename=\"scene.gltf\"\r\nContent-Type: application/octet-stream\r\n\r\n").as_bytes(),
        );
        body.extend_from_slice(&scene_bytes);
        body.extend_from_slice(format!("\r\n--{boundary}\r\nContent-Disposition: form-data; name=\"settings\"\r\n\r\n").as_bytes());
        body.extend_from_slice(settings.as_bytes());
        body.extend_from_slice(format!("\r\n--{boundary}--\r\n").as_bytes());
        let r = self
            .request(reqwest::Method::POST, "/v1/jobs")
            .header("content-type", format!("multipart/form-data; boundary={boundary}"))
            .body(body)
            .send()
            .expect("POST /v1/jobs");
        let status = r.status().as_u16();
        (status, r.json().unwrap_or(Value::Null))
    }

    /// Submits a file that must be accepted; returns the job id.
    pub fn submit_ok(&self, scene_path: &Path, settings: &str) -> String {
        let (status, v) = self.submit(std::fs::read(scene_path).unwrap(), settings);
        assert_eq!(status, 201, "submit: {v}");
        v["id"].as_str().unwrap().to_string()
    }

    pub fn job(&self, id: &str) -> Value {
        self.get(&format!("/v1/jobs/{id}"))
    }

    /// Polls `f` until it returns Some, or panics after `timeout`.
    pub fn wait_for<T>(&self, timeout: Duration, what: &str, mut f: impl FnMut() -> Option<T>) -> T {
        let t = Instant::now();
        loop {
            if let Some(v) = f() {
                return v;
            }
            assert!(t.elapsed() < timeout, "timed out after {timeout:?} waiting for {what}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Waits for the job to reach a terminal state; returns its status.
    pub fn wait_terminal(&self, id: &str, timeout: Duration) -> Value {
        self.wait_for(timeout, &format!("job {id} to finish"), || {
            let j = self.try_job(id)?;
            matches!(j["state"].as_str(), Some("done" | "failed" | "canceled")).then_some(j)
        })
    }

    /// The job, or None while the coordinator is not answering (e.g. restarting).
    pub fn try_job(&self, id: &str) -> Option<Value> {
        let r = self.raw_get(&format!("/v1/jobs/{id}")).ok()?;
        if !r.status().is_success() {
            return None;
        }
        r.json().ok()
    }

    /// Downloads the result into `out`.
    pub fn download(&self, id: &str, out: &Path) {
        let r = self.raw_get(&format!("/v1/jobs/{id}/result")).unwrap();
        assert_eq!(r.status().as_u16(), 200, "result of {id}");
        std::fs::write(out, r.bytes().unwrap()).unwrap();
    }
}

/// `hemifarm render SCENE -o OUT <args>` — the reference every farm result must equal.
pub fn local_render(scene: &Path, out: &Path, args: &[&str]) -> Film {
    let status = Command::new(bin("hemifarm"))
        .arg("render")
        .arg(scene)
        .arg("-o")
        .arg(out)
        .arg("--quiet")
        .args(args)
        .status()
        .expect("hemifarm render");
    assert!(status.success(), "hemifarm render failed");
    Film::read_exr(out).unwrap()
}

/// Every channel of both EXRs equal bit for bit (and the files byte for byte).
pub fn assert_identical(farm: &Path, local: &Path) {
    let a = Film::read_exr(farm).unwrap();
    let b = Film::read_exr(local).unwrap();
    assert_eq!(a.rect, b.rect, "image size");
    let names = |f: &Film| f.channels.iter().map(|c| c.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b), "channels");
    for (ca, cb) in a.channels.iter().zip(&b.channels) {
        let differing = ca.data.iter().zip(&cb.data).filter(|(x, y)| x.to_bits() != y.to_bits()).count();
        assert_eq!(differing, 0, "channel {}: {differing} pixels differ", ca.name);
    }
    assert_eq!(std::fs::read(farm).unwrap(), std::fs::read(local).unwrap(), "EXR bytes");
    assert!(a.mean_radiance() > 0.0, "the image is black: the comparison would prove nothing");
}
