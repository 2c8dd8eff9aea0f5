//! The first admin token, end to end: `hemifarm serve` listening beyond loopback with no
//! `--token` and no API token makes an admin token, prints it alone on stdout, keeps it in
//! `DATA/first-admin.token` (mode 0600) and stores only its hash; the API then refuses callers
//! without it. A restart makes no second one. On loopback (the README's embedded default) the
//! farm stays open and `hemifarm submit --wait` works with no token, exactly as before.

use hemifarm_e2e::{Http, TempDir, bin, free_port, scene};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A `hemifarm serve` child, killed on drop, and its HTTP port.
struct Serve {
    child: Child,
    http: u16,
}

impl Drop for Serve {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `hemifarm serve` on `listen_ip` (0.0.0.0: every interface, beyond loopback) with `extra`
/// (`--local-workers 0` unless given); returns it and the lines it printed on stdout by the
/// time it was healthy.
fn serve(data: &Path, listen_ip: &str, extra: &[&str]) -> (Serve, Vec<String>) {
    let http = free_port();
    let mut child = Command::new(bin("hemifarm"))
        .args(["serve", "--listen", &format!("{listen_ip}:{http}")])
        .args(["--grpc-listen", &format!("127.0.0.1:{}", free_port())])
        .arg("--data-dir")
        .arg(data)
        .args(extra)
        .args(if extra.contains(&"--local-workers") { &[][..] } else { &["--local-workers", "0"][..] })
        .env_remove("HEMIFARM_TOKEN")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Stdout, line by line, on a thread (the server never closes it while it runs).
    let out = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let probe = Http::new(http, None);
    let t = Instant::now();
    while !probe.raw_get("/healthz").is_ok_and(|r| r.status().is_success()) {
        assert!(t.elapsed() < Duration::from_secs(20), "serve did not become healthy");
        std::thread::sleep(Duration::from_millis(50));
    }
    // The token is printed before the API answers; whatever else came is read too.
    std::thread::sleep(Duration::from_millis(200));
    (Serve { child, http }, rx.try_iter().collect())
}

#[test]
fn a_farm_reachable_beyond_loopback_gets_a_first_admin_token_once() {
    let dir = TempDir::new("first-token");
    let data = dir.path().join("data");
    let (s, stdout) = serve(&data, "0.0.0.0", &[]);
    assert_eq!(stdout.len(), 1, "stdout is the token alone: {stdout:?}");
    let token = stdout[0].clone();
    assert!(token.starts_with("hft_") && token.len() == 44, "{token}");

    let file = data.join("first-admin.token");
    assert_eq!(std::fs::read_to_string(&file).unwrap().trim(), token);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(std::fs::metadata(&file).unwrap().permissions().mode() & 0o777, 0o600);
    }
    // Stored as its hash only: the database never holds the token.
    let db = std::fs::read(data.join("hemifarm.sqlite")).unwrap();
    assert!(!db.windows(token.len()).any(|w| w == token.as_bytes()), "the token itself is in the database");

    let anon = Http::new(s.http, None);
    assert_eq!(anon.raw_get("/v1/jobs").unwrap().status().as_u16(), 401, "the farm is closed");
    let admin = Http::new(s.http, Some(token.clone()));
    let tokens = admin.get("/v1/tokens");
    assert_eq!(tokens["tokens"][0]["name"], "first-admin", "{tokens}");
    assert_eq!(tokens["tokens"][0]["role"], "admin", "{tokens}");
    let id = admin.submit_ok(&scene("tiny.gltf"), r#"{"width":8,"height":8}"#);
    assert_eq!(admin.job(&id)["owner"], "first-admin");

    // A restart on the same data dir: the stored token still admits, and none is made.
    drop(s);
    let (s, stdout) = serve(&data, "0.0.0.0", &[]);
    assert!(stdout.is_empty(), "a second token was printed: {stdout:?}");
    assert_eq!(Http::new(s.http, Some(token)).get("/v1/tokens")["tokens"].as_array().unwrap().len(), 1);
    assert_eq!(Http::new(s.http, None).raw_get("/v1/jobs").unwrap().status().as_u16(), 401);
}

#[test]
fn with_a_token_or_on_loopback_no_first_token_is_made() {
    let dir = TempDir::new("first-token-none");
    let (s, stdout) = serve(&dir.path().join("given"), "0.0.0.0", &["--token", "e2e-root"]);
    assert!(stdout.is_empty(), "{stdout:?}");
    assert!(!dir.path().join("given/first-admin.token").exists());
    assert_eq!(Http::new(s.http, None).raw_get("/v1/jobs").unwrap().status().as_u16(), 401);
    drop(s);

    // The README's embedded default: loopback, no token, one command to render.
    let data = dir.path().join("embedded");
    let (s, stdout) = serve(&data, "127.0.0.1", &["--local-workers", "1"]);
    assert!(stdout.is_empty(), "{stdout:?}");
    assert!(!data.join("first-admin.token").exists());
    let out = dir.path().join("tiny.exr");
    let o = Command::new(bin("hemifarm"))
        .arg("submit")
        .arg(scene("tiny.gltf"))
        .args(["--server", &format!("http://127.0.0.1:{}", s.http), "--width", "16", "--height", "16", "--spp", "1", "--wait", "--quiet"])
        .arg("-o")
        .arg(&out)
        .env_remove("HEMIFARM_TOKEN")
        .output()
        .unwrap();
    assert!(o.status.success(), "submit on the open loopback farm: {}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::metadata(&out).unwrap().len() > 0);
}
