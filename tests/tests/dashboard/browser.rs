//! The dashboard tests' browser: Debian's Chromium driven headless through chromedriver's
//! WebDriver HTTP API, and where the two tools are found (or why the tests fail without them).

use base64::Engine;
use hemifarm_e2e::free_port;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub(crate) const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

pub(crate) fn find_tool(env: &str, default: &str) -> Option<PathBuf> {
    let p = std::env::var_os(env).map(PathBuf::from).unwrap_or_else(|| PathBuf::from(default));
    p.exists().then_some(p)
}

/// A chromedriver process and one browser session on it.
pub(crate) struct Browser {
    driver: Child,
    base: String,
    session: String,
    http: reqwest::blocking::Client,
}

impl Browser {
    pub(crate) fn start(chromium: &Path, chromedriver: &Path, profile: &Path, log: &Path) -> Browser {
        let port = free_port();
        let log_file = std::fs::File::create(log).unwrap();
        let driver = Command::new(chromedriver)
            .arg(format!("--port={port}"))
            .stdin(Stdio::null())
            .stdout(log_file.try_clone().unwrap())
            .stderr(log_file)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", chromedriver.display()));
        let http = reqwest::blocking::Client::builder().timeout(Duration::from_secs(90)).build().unwrap();
        let base = format!("http://127.0.0.1:{port}");
        let mut b = Browser { driver, base, session: String::new(), http };
        let t = Instant::now();
        loop {
            if let Ok(r) = b.http.get(format!("{}/status", b.base)).send() {
                if r.json::<Value>().is_ok_and(|v| v["value"]["ready"] == true) {
                    break;
                }
            }
            assert!(t.elapsed() < Duration::from_secs(20), "chromedriver did not start; log:\n{}", read(log));
            std::thread::sleep(Duration::from_millis(100));
        }
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": chromium.display().to_string(),
                "args": [
                    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                    "--disable-component-update", "--no-first-run", "--disable-quic", "--disable-sync",
                    "--disable-dev-shm-usage", "--window-size=1400,1100",
                    format!("--user-data-dir={}", profile.display()),
                ],
            },
        }}});
        let v = b.call("POST", "/session", caps);
        b.session = v["sessionId"].as_str().unwrap_or_else(|| panic!("no session: {v}")).to_string();
        b
    }

    /// One WebDriver command; returns its `value`, panics on a WebDriver error.
    pub(crate) fn call(&self, method: &str, path: &str, body: Value) -> Value {
        let url = if path == "/session" { format!("{}{path}", self.base) } else { format!("{}/session/{}{path}", self.base, self.session) };
        let req = match method {
            "GET" => self.http.get(&url),
            "DELETE" => self.http.delete(&url),
            _ => self.http.post(&url).json(&body),
        };
        let resp = req.send().unwrap_or_else(|e| panic!("WebDriver {method} {path}: {e}"));
        let status = resp.status();
        let v: Value = resp.json().unwrap_or(Value::Null);
        assert!(status.is_success(), "WebDriver {method} {path} → {status}: {v}");
        v["value"].clone()
    }

    pub(crate) fn goto(&self, url: &str) {
        self.call("POST", "/url", json!({"url": url}));
    }

    pub(crate) fn find(&self, css: &str) -> String {
        let v = self.call("POST", "/element", json!({"using": "css selector", "value": css}));
        v[ELEMENT].as_str().unwrap_or_else(|| panic!("no element {css}: {v}")).to_string()
    }

    pub(crate) fn type_into(&self, css: &str, text: &str) {
        let e = self.find(css);
        if !css.contains("file") {
            self.call("POST", &format!("/element/{e}/clear"), json!({}));
        }
        if !text.is_empty() {
            self.call("POST", &format!("/element/{e}/value"), json!({"text": text}));
        }
    }

    /// Clicks the element `css` names. The job table is re-rendered on every event, so an
    /// element found a moment ago may be gone ("stale element reference"): find it again.
    pub(crate) fn click(&self, css: &str) {
        for _ in 0..20 {
            let e = self.find(css);
            let url = format!("{}/session/{}/element/{e}/click", self.base, self.session);
            let resp = self.http.post(&url).json(&json!({})).send().unwrap_or_else(|e| panic!("WebDriver click {css}: {e}"));
            let status = resp.status();
            let v: Value = resp.json().unwrap_or(Value::Null);
            if status.is_success() {
                return;
            }
            assert_eq!(v["value"]["error"], "stale element reference", "WebDriver click {css} → {status}: {v}");
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("{css} went stale 20 times in a row");
    }

    pub(crate) fn js(&self, script: &str) -> Value {
        self.call("POST", "/execute/sync", json!({"script": script, "args": []}))
    }

    pub(crate) fn js_async(&self, script: &str) -> Value {
        self.call("POST", "/execute/async", json!({"script": script, "args": []}))
    }

    /// Polls `script` until it returns something other than null/false.
    pub(crate) fn wait_js(&self, what: &str, timeout: Duration, script: &str) -> Value {
        let t = Instant::now();
        loop {
            let v = self.js(script);
            if !(v.is_null() || v == false) {
                return v;
            }
            assert!(t.elapsed() < timeout, "timed out waiting for {what}; page says: {}", self.js("return document.body.innerText"));
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    pub(crate) fn screenshot(&self, path: &Path) -> usize {
        let v = self.call("GET", "/screenshot", Value::Null);
        let png = base64::engine::general_purpose::STANDARD.decode(v.as_str().unwrap()).expect("the screenshot is not base64");
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "the screenshot is not a PNG");
        std::fs::write(path, &png).unwrap();
        png.len()
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        if !self.session.is_empty() {
            let _ = self.http.delete(format!("{}/session/{}", self.base, self.session)).send();
        }
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

/// chromium and chromedriver. Missing, the test fails — a browser test that passes without
/// a browser proves nothing — unless `HEMIFARM_SKIP_BROWSER_TESTS=1` says to skip it on
/// purpose (CI never sets it); then `None`.
pub(crate) fn browser_tools() -> Option<(PathBuf, PathBuf)> {
    let skip = std::env::var("HEMIFARM_SKIP_BROWSER_TESTS").is_ok_and(|v| v == "1");
    match (find_tool("HEMIFARM_CHROMIUM", "/usr/bin/chromium"), find_tool("HEMIFARM_CHROMEDRIVER", "/usr/bin/chromedriver")) {
        (Some(a), Some(b)) => Some((a, b)),
        _ if skip => {
            eprintln!("SKIPPED dashboard browser test: chromium and/or chromedriver not found and HEMIFARM_SKIP_BROWSER_TESTS=1");
            None
        }
        _ => panic!(
            "chromium and/or chromedriver not found: apt-get install -y chromium chromium-driver, or set \
             HEMIFARM_CHROMIUM / HEMIFARM_CHROMEDRIVER; HEMIFARM_SKIP_BROWSER_TESTS=1 skips the browser tests on purpose"
        ),
    }
}

pub(crate) fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}
