//! The dashboard tests' browser: Debian's Chromium driven headless through chromedriver, by
//! the `fantoccini` WebDriver client behind a blocking facade (the tests read as a sequence of
//! user actions), and where the two tools are found (or why the tests fail without them).

use fantoccini::{Client, ClientBuilder, Locator};
use hemifarm_e2e::free_port;
use hyper_util::client::legacy::connect::HttpConnector;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub(crate) fn find_tool(env: &str, default: &str) -> Option<PathBuf> {
    let p = std::env::var_os(env).map(PathBuf::from).unwrap_or_else(|| PathBuf::from(default));
    p.exists().then_some(p)
}

/// A chromedriver process and one browser session on it.
pub(crate) struct Browser {
    driver: Child,
    rt: tokio::runtime::Runtime,
    client: Option<Client>,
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
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        let mut b = Browser { driver, rt, client: None };
        let caps = json!({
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
        });
        let caps = caps.as_object().unwrap().clone();
        // chromedriver takes a moment to listen: retry the session until it does.
        let t = Instant::now();
        let client = loop {
            let attempt = b
                .rt
                .block_on(ClientBuilder::new(HttpConnector::new()).capabilities(caps.clone()).connect(&format!("http://127.0.0.1:{port}")));
            match attempt {
                Ok(c) => break c,
                Err(e) => {
                    assert!(t.elapsed() < Duration::from_secs(20), "no WebDriver session: {e}; chromedriver log:\n{}", read(log));
                    std::thread::sleep(Duration::from_millis(100));
                }
            }
        };
        b.client = Some(client);
        b
    }

    fn client(&self) -> &Client {
        self.client.as_ref().expect("the session is open")
    }

    pub(crate) fn goto(&self, url: &str) {
        self.rt.block_on(self.client().goto(url)).unwrap_or_else(|e| panic!("WebDriver goto {url}: {e}"));
    }

    pub(crate) fn type_into(&self, css: &str, text: &str) {
        self.rt.block_on(async {
            let e = self.client().find(Locator::Css(css)).await.unwrap_or_else(|e| panic!("no element {css}: {e}"));
            // A file input cannot be cleared; typing a path into it selects that file.
            if !css.contains("file") {
                e.clear().await.unwrap_or_else(|e| panic!("WebDriver clear {css}: {e}"));
            }
            if !text.is_empty() {
                e.send_keys(text).await.unwrap_or_else(|e| panic!("WebDriver type into {css}: {e}"));
            }
        })
    }

    /// Clicks the element `css` names. The job table is re-rendered on every event, so an
    /// element found a moment ago may be gone ("stale element reference"): find it again.
    pub(crate) fn click(&self, css: &str) {
        for _ in 0..20 {
            let clicked = self.rt.block_on(async {
                let e = self.client().find(Locator::Css(css)).await.unwrap_or_else(|e| panic!("no element {css}: {e}"));
                e.click().await
            });
            match clicked {
                Ok(()) => return,
                Err(e) if e.is_stale_element_reference() => std::thread::sleep(Duration::from_millis(50)),
                Err(e) => panic!("WebDriver click {css}: {e}"),
            }
        }
        panic!("{css} went stale 20 times in a row");
    }

    pub(crate) fn js(&self, script: &str) -> Value {
        self.rt.block_on(self.client().execute(script, vec![])).unwrap_or_else(|e| panic!("WebDriver execute: {e}\n{script}"))
    }

    pub(crate) fn js_async(&self, script: &str) -> Value {
        self.rt.block_on(self.client().execute_async(script, vec![])).unwrap_or_else(|e| panic!("WebDriver execute_async: {e}\n{script}"))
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
        let png = self.rt.block_on(self.client().screenshot()).unwrap_or_else(|e| panic!("WebDriver screenshot: {e}"));
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "the screenshot is not a PNG");
        std::fs::write(path, &png).unwrap();
        png.len()
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        if let Some(c) = self.client.take() {
            let _ = self.rt.block_on(c.close());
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
