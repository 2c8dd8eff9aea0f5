//! The dashboard in a real browser: the real `hemifarm serve` on random loopback ports,
//! headless Chromium driven by chromedriver over the WebDriver HTTP protocol (plain JSON
//! calls). The test submits `tests/scenes/room.gltf` from the page's form, watches the job's
//! progress bar reach 100% from the event stream, checks the preview image and the EXR
//! download link, re-prioritises and cancels a second job with the page's buttons, and saves a
//! screenshot. A job of several frames gets a frame strip: each frame's progress and thumbnail,
//! and a click makes the big preview and the download follow that frame.
//!
//! Needs Debian's `chromium` and `chromium-driver` (or `HEMIFARM_CHROMIUM` /
//! `HEMIFARM_CHROMEDRIVER`); without them the tests fail, unless `HEMIFARM_SKIP_BROWSER_TESTS=1`
//! is set to skip them on purpose.

use hemifarm_e2e::{Coordinator, TempDir, scene};
use serde_json::json;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[path = "dashboard/browser.rs"]
mod browser;
use browser::*;

#[test]
fn dashboard_submits_watches_previews_downloads_reprioritises_and_cancels() {
    let Some((chromium, chromedriver)) = browser_tools() else {
        return;
    };
    let dir = TempDir::new("dashboard");
    let c = Coordinator::start(dir.path(), &["--local-workers", "2"]);
    let profile = dir.path().join("chromium-profile");
    std::fs::create_dir_all(&profile).unwrap();
    let b = Browser::start(&chromium, &chromedriver, &profile, &dir.path().join("chromedriver.log"));
    let page = format!("http://127.0.0.1:{}/", c.http_port);
    b.goto(&page);
    assert_eq!(b.js("return document.title"), "hemifarm");
    b.wait_js("the event stream", Duration::from_secs(20), "return document.getElementById('conn').textContent === 'live'");
    // The worker list fills from the stream: the embedded worker with 2 slots.
    b.wait_js(
        "the worker row",
        Duration::from_secs(20),
        "const r = document.querySelector('#workers-body tr.worker'); return r && r.innerText.includes('/2')",
    );

    // Submit room.gltf from the form at a small size.
    let room = scene("room.gltf");
    b.type_into("#scene-file", &room.canonicalize().unwrap().display().to_string());
    b.type_into("#width", "160");
    b.type_into("#height", "120");
    b.type_into("#spp", "64");
    b.type_into("#tile-size", "16");
    b.click("#submit-btn");
    let id = b.wait_js("the submission", Duration::from_secs(30), "const m = document.getElementById('submit-msg'); return m.dataset.job || (m.className === 'error' ? 'ERROR: ' + m.textContent : null)");
    let id = id.as_str().unwrap().to_string();
    assert!(!id.starts_with("ERROR"), "the page could not submit: {id}");
    let api = c.http.job(&id);
    assert_eq!(
        (api["width"].as_u64(), api["height"].as_u64(), api["spp"].as_u64(), api["tile_size"].as_u64()),
        (Some(160), Some(120), Some(64), Some(16)),
        "{api}"
    );

    // Watch the row's progress bar until it says 100%, noting what it showed on the way.
    let row = format!("document.querySelector('tr.job[data-id=\"{id}\"]')");
    let mut seen = Vec::new();
    // Tile counts of the previews the page showed while the job ran (it refreshes on events).
    let mut previews = std::collections::BTreeSet::new();
    let mut running_shot = false;
    let t = Instant::now();
    loop {
        let v = b.js(&format!(
            "const r = {row}; if (!r) return null; const bar = r.querySelector('.progress-bar'); \
             const i = document.getElementById('preview'); \
             return [r.dataset.state, Number(bar.dataset.progress), bar.innerText, document.getElementById('detail-pct').innerText, \
                     i.dataset.job === '{id}' && i.complete ? Number(i.dataset.tiles) : -1]"
        ));
        if let Some(a) = v.as_array() {
            if let Some(n) = a[4].as_i64().filter(|&n| n > 0) {
                previews.insert(n);
                if !running_shot && a[0] == "running" && n > 10 {
                    running_shot = true;
                    b.screenshot(&PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dashboard-running.png"));
                }
            }
            let p = a[1].as_f64().unwrap();
            if seen.last() != Some(&p) {
                seen.push(p);
            }
            if a[0] == "done" {
                assert_eq!(p, 1.0, "{v}");
                assert_eq!(a[2], "100%", "{v}");
                assert_eq!(a[3], "100%", "{v}");
                break;
            }
            assert!(a[0] != "failed", "the job failed: {}", c.http.job(&id));
        }
        assert!(t.elapsed() < Duration::from_secs(180), "progress never reached 100%: {seen:?}; {}", c.http.job(&id));
        std::thread::sleep(Duration::from_millis(50));
    }
    eprintln!("progress seen by the page: {seen:?}; previews shown with tiles {previews:?}");
    assert!(seen.windows(2).all(|w| w[0] <= w[1]), "progress went backwards: {seen:?}");

    // The preview shows the finished frame: all 80 tiles, at the job's size.
    let total = api["tiles"]["total"].as_u64().unwrap();
    let img = b.wait_js(
        "the final preview",
        Duration::from_secs(20),
        &format!(
            "const i = document.getElementById('preview'); \
             return i.complete && i.dataset.job === '{id}' && i.dataset.tiles === '{total}' ? [i.naturalWidth, i.naturalHeight] : null"
        ),
    );
    assert_eq!(img, json!([160, 120]));
    // The preview filled in while the job ran: at least one partial frame was shown.
    assert!(previews.iter().any(|&n| (n as u64) < total), "the page only ever showed the finished preview: {previews:?}");
    // …and it is not black: sample the image's pixels in a canvas.
    let mean = b.js("const i = document.getElementById('preview'); const c = document.createElement('canvas'); \
         c.width = i.naturalWidth; c.height = i.naturalHeight; const g = c.getContext('2d'); g.drawImage(i, 0, 0); \
         const d = g.getImageData(0, 0, c.width, c.height).data; let s = 0; \
         for (let k = 0; k < d.length; k += 4) s += d[k] + d[k + 1] + d[k + 2]; return s / (d.length / 4) / 3");
    assert!(mean.as_f64().unwrap() > 10.0, "the preview is (nearly) black: mean {mean}");
    // Stats are shown.
    let rays = b.js("return document.getElementById('st-rays').innerText");
    assert!(rays.as_str().is_some_and(|s| s != "—" && !s.is_empty()), "{rays}");

    // The download link is shown and serves the EXR the API serves.
    let href = b.wait_js(
        "the download link",
        Duration::from_secs(10),
        "const a = document.getElementById('download'); return a.hidden ? null : a.href",
    );
    assert_eq!(href, json!(format!("{page}v1/jobs/{id}/result")));
    let got = b.js_async(
        "const done = arguments[arguments.length - 1]; const a = document.getElementById('download'); \
         fetch(a.href).then(r => r.arrayBuffer().then(buf => { const u = new Uint8Array(buf); \
         done([r.status, r.headers.get('content-type'), buf.byteLength, Array.from(u.slice(0, 4))]); })).catch(e => done(String(e)))",
    );
    let exr = c.http.raw_get(&format!("/v1/jobs/{id}/result")).unwrap().bytes().unwrap();
    assert_eq!(got[0], 200, "{got}");
    assert_eq!(got[1], "image/x-exr", "{got}");
    assert_eq!(got[2].as_u64(), Some(exr.len() as u64), "{got}");
    assert_eq!(got[3], json!([0x76, 0x2f, 0x31, 0x01]), "not an OpenEXR file: {got}");

    let shot = dir.path().join("dashboard.png");
    let size = b.screenshot(&shot);
    let keep = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dashboard.png");
    std::fs::copy(&shot, &keep).unwrap();
    eprintln!("screenshot ({size} bytes): {}", keep.display());
    assert!(size > 20_000, "the screenshot is suspiciously small ({size} bytes)");

    // Bad settings from the form: the page shows the farm's error, which names the field.
    b.type_into("#extra", r#"{"sppp": 1}"#);
    b.click("#submit-btn");
    let err = b.wait_js(
        "the refusal",
        Duration::from_secs(20),
        "const m = document.getElementById('submit-msg'); return m.className === 'error' ? m.textContent : null",
    );
    assert!(err.as_str().unwrap().contains("sppp"), "{err}");
    b.type_into("#extra", "{oops");
    b.click("#submit-btn");
    let err = b.wait_js(
        "the local refusal",
        Duration::from_secs(5),
        "const m = document.getElementById('submit-msg'); return m.textContent.startsWith('more settings') ? m.textContent : null",
    );
    assert!(err.as_str().unwrap().contains("not JSON"), "{err}");
    b.type_into("#extra", "");
    assert_eq!(c.http.get("/v1/jobs")["jobs"].as_array().unwrap().len(), 1, "a refused submission left a job behind");

    // A long job: re-prioritise and cancel it with the page's buttons.
    let long = c.http.submit_ok(&scene("room.gltf"), r#"{"width":512,"height":512,"spp":4096,"tile_size":16}"#);
    b.wait_js("the long job's row", Duration::from_secs(10), &format!("return !!document.querySelector('tr.job[data-id=\"{long}\"]')"));
    b.click(&format!("tr.job[data-id=\"{long}\"]"));
    b.wait_js(
        "the long job's detail",
        Duration::from_secs(10),
        &format!("return document.getElementById('detail-id').textContent === '{long}'"),
    );
    b.type_into("#prio-input", "9");
    b.click("#prio-btn");
    let t = Instant::now();
    while c.http.job(&long)["priority"] != 9 {
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "the priority button did nothing: {}",
            b.js("return document.getElementById('action-msg').innerText")
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    b.wait_js(
        "the new priority in the row",
        Duration::from_secs(10),
        &format!("const r = document.querySelector('tr.job[data-id=\"{long}\"]'); return r && r.children[4].innerText === '9'"),
    );
    b.click("#cancel-btn");
    b.wait_js(
        "the canceled state",
        Duration::from_secs(10),
        &format!("const r = document.querySelector('tr.job[data-id=\"{long}\"]'); return r && r.dataset.state === 'canceled'"),
    );
    assert_eq!(c.http.job(&long)["state"], "canceled");
    b.screenshot(&PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dashboard-canceled.png"));
}

/// The pixels of the `<img>` `expr` names, as the page decodes them (JS returning an array).
fn pixels_js(expr: &str) -> String {
    format!(
        "const i = {expr}; const c = document.createElement('canvas'); c.width = i.naturalWidth; c.height = i.naturalHeight; \
         const g = c.getContext('2d'); g.drawImage(i, 0, 0); return Array.from(g.getImageData(0, 0, c.width, c.height).data)"
    )
}

#[test]
fn dashboard_frame_strip_shows_each_frame_and_follows_the_clicked_one() {
    let Some((chromium, chromedriver)) = browser_tools() else {
        return;
    };
    let dir = TempDir::new("dashboard-frames");
    let c = Coordinator::start(dir.path(), &["--local-workers", "2"]);
    let profile = dir.path().join("chromium-profile");
    std::fs::create_dir_all(&profile).unwrap();
    let b = Browser::start(&chromium, &chromedriver, &profile, &dir.path().join("chromedriver.log"));
    let page = format!("http://127.0.0.1:{}/", c.http_port);
    b.goto(&page);
    b.wait_js("the event stream", Duration::from_secs(20), "return document.getElementById('conn').textContent === 'live'");
    // Four frames of the moving cube, 48×32 in 16-pixel tiles: 6 tiles a frame, enough samples
    // that the page sees the frames on their way (a few seconds in all).
    let id = c.http.submit_ok(&scene("room_moving_cube.gltf"), r#"{"width":48,"height":32,"spp":512,"tile_size":16,"frames":"0-36:12"}"#);
    let frames = [0u32, 12, 24, 36];
    b.wait_js("the job's row", Duration::from_secs(20), &format!("return !!document.querySelector('tr.job[data-id=\"{id}\"]')"));
    b.click(&format!("tr.job[data-id=\"{id}\"]"));
    let cells = b.wait_js(
        "the frame strip",
        Duration::from_secs(20),
        "const s = document.querySelectorAll('#frame-strip .frame-cell'); \
         return !document.getElementById('frames-box').hidden && s.length ? [...s].map((c) => Number(c.dataset.frame)) : null",
    );
    assert_eq!(cells, json!(frames));

    // Watch every cell until each says done with a full bar, noting what they showed; cells are
    // looked up anew on each poll (the strip updates on every event).
    let mut seen: std::collections::BTreeMap<u64, Vec<(String, f64)>> = Default::default();
    let t = Instant::now();
    loop {
        let v = b.js("return [...document.querySelectorAll('#frame-strip .frame-cell')].map((c) => \
             [Number(c.dataset.frame), c.dataset.state, Number(c.querySelector('.bar').dataset.progress)])");
        let cells = v.as_array().cloned().unwrap_or_default();
        for cell in &cells {
            let (f, st, p) = (cell[0].as_u64().unwrap(), cell[1].as_str().unwrap().to_string(), cell[2].as_f64().unwrap());
            let log = seen.entry(f).or_default();
            if log.last() != Some(&(st.clone(), p)) {
                log.push((st, p));
            }
        }
        if cells.len() == frames.len() && cells.iter().all(|c| c[1] == "done") {
            break;
        }
        assert!(c.http.job(&id)["state"] != "failed", "the job failed: {}", c.http.job(&id));
        assert!(t.elapsed() < Duration::from_secs(180), "the strip never showed every frame done: {seen:?}; {}", c.http.job(&id));
        std::thread::sleep(Duration::from_millis(50));
    }
    eprintln!("the strip showed: {seen:?}");
    assert!(seen.values().any(|log| log.len() > 1), "the strip never showed a frame before it was done: {seen:?}");
    for (f, log) in &seen {
        assert_eq!(log.last(), Some(&("done".to_string(), 1.0)), "frame {f}: {log:?}");
        assert!(log.windows(2).all(|w| w[0].1 <= w[1].1), "frame {f}'s progress went backwards: {log:?}");
        assert!(log.iter().all(|(st, _)| ["queued", "rendering", "done"].contains(&st.as_str())), "frame {f}: {log:?}");
    }
    // Each thumbnail shows its finished frame, at the job's size.
    let thumbs = b.wait_js(
        "the finished thumbnails",
        Duration::from_secs(30),
        "const t = [...document.querySelectorAll('#frame-strip img.thumb')]; \
         return t.length === 4 && t.every((i) => i.complete && i.naturalWidth > 0 && i.dataset.state === 'done') \
           ? t.map((i) => [i.naturalWidth, i.naturalHeight]) : null",
    );
    assert_eq!(thumbs, json!([[48, 32], [48, 32], [48, 32], [48, 32]]));
    let thumb = |f: u32| b.js(&pixels_js(&format!("document.querySelector('#frame-strip .frame-cell[data-frame=\"{f}\"] img.thumb')")));
    assert_ne!(thumb(0), thumb(36), "the first and the last frame look the same: the cube moves between them");
    // Without a followed frame the download is the job's tar of every frame.
    let href = b.wait_js(
        "the download link",
        Duration::from_secs(10),
        "const a = document.getElementById('download'); return a.hidden ? null : a.href",
    );
    assert_eq!(href, json!(format!("{page}v1/jobs/{id}/result")));

    // Clicking a frame: the big preview and the download link follow it; again: back to the job.
    for f in [24u32, 0] {
        b.click(&format!("#frame-strip .frame-cell[data-frame=\"{f}\"]"));
        let shown = b.wait_js(
            &format!("the preview of frame {f}"),
            Duration::from_secs(20),
            &format!(
                "const i = document.getElementById('preview'), a = document.getElementById('download'); \
                 const c = document.querySelector('#frame-strip .frame-cell.selected'); \
                 return i.complete && i.dataset.frame === '{f}' && !a.hidden && c && c.dataset.frame === '{f}' \
                   ? [i.naturalWidth, i.naturalHeight, a.href] : null"
            ),
        );
        assert_eq!(shown, json!([48, 32, format!("{page}v1/jobs/{id}/frames/{f}/result")]));
        assert_eq!(b.js(&pixels_js("document.getElementById('preview')")), thumb(f), "the big preview is not frame {f}");
        let got = b.js_async(
            "const done = arguments[arguments.length - 1]; const a = document.getElementById('download'); \
             fetch(a.href).then(r => r.arrayBuffer().then(buf => done([r.status, r.headers.get('content-type'), buf.byteLength, \
             a.getAttribute('download')]))).catch(e => done(String(e)))",
        );
        let exr = c.http.raw_get(&format!("/v1/jobs/{id}/frames/{f}/result")).unwrap().bytes().unwrap();
        assert_eq!(got, json!([200, "image/x-exr", exr.len(), format!("{id}_frame_{f:04}.exr")]));
    }
    b.screenshot(&PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dashboard-frames.png"));
    b.click("#frame-strip .frame-cell[data-frame=\"0\"]");
    let back = b.wait_js(
        "the job's own preview and result",
        Duration::from_secs(20),
        "const i = document.getElementById('preview'), a = document.getElementById('download'); \
         return !i.dataset.frame && !document.querySelector('#frame-strip .frame-cell.selected') ? a.href : null",
    );
    assert_eq!(back, json!(format!("{page}v1/jobs/{id}/result")));
}

#[test]
fn dashboard_asks_for_the_token_and_then_works_through_it() {
    let Some((chromium, chromedriver)) = browser_tools() else {
        return;
    };
    let dir = TempDir::new("dashboard-token");
    let c = Coordinator::start(dir.path(), &["--local-workers", "1", "--token", "s3cret-token"]);
    let profile = dir.path().join("chromium-profile");
    std::fs::create_dir_all(&profile).unwrap();
    let b = Browser::start(&chromium, &chromedriver, &profile, &dir.path().join("chromedriver.log"));
    b.goto(&format!("http://127.0.0.1:{}/", c.http_port));
    // The event stream is refused, so the page asks for the token and shows nothing else.
    b.wait_js("the token prompt", Duration::from_secs(20), "return !document.getElementById('token-box').hidden");
    assert_eq!(b.js("return document.getElementById('conn').textContent"), "offline");
    assert_eq!(b.js("return document.querySelectorAll('#jobs-body tr.job').length"), 0);
    let id = c.http.submit_ok(&scene("room.gltf"), r#"{"width":64,"height":48,"spp":4,"tile_size":16}"#);

    b.type_into("#token", "s3cret-token");
    b.click("#token-form button");
    b.wait_js("the event stream", Duration::from_secs(20), "return document.getElementById('conn').textContent === 'live'");
    assert_eq!(b.js("return document.getElementById('token-box').hidden"), true);
    let row = format!("document.querySelector('tr.job[data-id=\"{id}\"]')");
    b.wait_js("the job to show as done", Duration::from_secs(60), &format!("const r = {row}; return r && r.dataset.state === 'done'"));
    b.click(&format!("tr.job[data-id=\"{id}\"]"));
    // The preview needs the token too: it loaded, at the job's size.
    let total = c.http.job(&id)["tiles"]["total"].as_u64().unwrap();
    let img = b.wait_js(
        "the preview",
        Duration::from_secs(20),
        &format!(
            "const i = document.getElementById('preview'); \
             return i.complete && i.dataset.job === '{id}' && i.dataset.tiles === '{total}' ? [i.naturalWidth, i.naturalHeight] : null"
        ),
    );
    assert_eq!(img, json!([64, 48]));
    // The token is kept for the next visit.
    assert_eq!(b.js("return localStorage.getItem('hemifarm.token')"), "s3cret-token");
}

#[test]
fn dashboard_shows_the_denoised_preview_next_to_the_raw_one() {
    let Some((chromium, chromedriver)) = browser_tools() else {
        return;
    };
    // Denoising needs OIDN: without it this fails with the search list, unless
    // HEMIFARM_SKIP_OIDN_TESTS=1 (which CI never sets).
    if std::env::var("HEMIFARM_SKIP_OIDN_TESTS").is_ok_and(|v| v == "1") {
        eprintln!("HEMIFARM_SKIP_OIDN_TESTS=1: OIDN test skipped");
        return;
    }
    if let Err(e) = hemifarm_render::denoise::check_available() {
        panic!("{e}\n(set HEMIFARM_SKIP_OIDN_TESTS=1 to skip the OIDN tests on a machine without it)");
    }
    let dir = TempDir::new("dashboard-denoise");
    let c = Coordinator::start(dir.path(), &["--local-workers", "2"]);
    let profile = dir.path().join("chromium-profile");
    std::fs::create_dir_all(&profile).unwrap();
    let b = Browser::start(&chromium, &chromedriver, &profile, &dir.path().join("chromedriver.log"));
    b.goto(&format!("http://127.0.0.1:{}/", c.http_port));
    b.wait_js("the event stream", Duration::from_secs(20), "return document.getElementById('conn').textContent === 'live'");

    // Submit from the form with the Denoise box ticked.
    b.type_into("#scene-file", &scene("room.gltf").canonicalize().unwrap().display().to_string());
    b.type_into("#width", "64");
    b.type_into("#height", "48");
    b.type_into("#spp", "2");
    b.type_into("#tile-size", "16");
    b.click("#denoise");
    b.click("#submit-btn");
    let id = b.wait_js("the submission", Duration::from_secs(30), "const m = document.getElementById('submit-msg'); return m.dataset.job || (m.className === 'error' ? 'ERROR: ' + m.textContent : null)");
    let id = id.as_str().unwrap().to_string();
    assert!(!id.starts_with("ERROR"), "the page could not submit: {id}");
    assert_eq!(c.http.job(&id)["settings"]["denoise"], true);
    let row = format!("document.querySelector('tr.job[data-id=\"{id}\"]')");
    b.wait_js("the job to show as done", Duration::from_secs(90), &format!("const r = {row}; return r && r.dataset.state === 'done'"));
    b.click(&format!("tr.job[data-id=\"{id}\"]"));

    // Both images show, side by side, at the job's size: the denoised beauty and the raw frame.
    let total = c.http.job(&id)["tiles"]["total"].as_u64().unwrap();
    let shown = b.wait_js(
        "both previews",
        Duration::from_secs(30),
        &format!(
            "const d = document.getElementById('preview'), n = document.getElementById('preview-noisy'); \
             const ok = (i) => i.complete && i.dataset.job === '{id}' && i.dataset.tiles === '{total}' && i.offsetWidth > 0; \
             return ok(d) && ok(n) && d.dataset.layer === 'denoised' \
               ? [d.naturalWidth, d.naturalHeight, n.naturalWidth, n.naturalHeight] : null"
        ),
    );
    assert_eq!(shown, json!([64, 48, 64, 48]));
    let captions = b.js("return [...document.querySelectorAll('.previews figcaption')].map((c) => c.hidden ? '' : c.textContent)");
    assert_eq!(captions, json!(["Denoised", "Raw (noisy.R/G/B)"]));
    // They are different images: the denoiser changed the pixels.
    let diff =
        b.js("const px = (i) => { const c = document.createElement('canvas'); c.width = i.naturalWidth; c.height = i.naturalHeight; \
           const x = c.getContext('2d'); x.drawImage(i, 0, 0); return x.getImageData(0, 0, c.width, c.height).data; }; \
         const a = px(document.getElementById('preview')), n = px(document.getElementById('preview-noisy')); \
         let s = 0; for (let k = 0; k < a.length; k++) s += Math.abs(a[k] - n[k]); return s / a.length");
    assert!(diff.as_f64().unwrap() > 0.5, "the denoised and the raw preview look the same: mean difference {diff}");
    let shot = dir.path().join("dashboard-denoise.png");
    assert!(b.screenshot(&shot) > 1000);
    eprintln!("screenshot: {}", shot.display());
}

#[test]
fn dashboard_pauses_resumes_requeues_a_frame_and_drains_a_worker() {
    let Some((chromium, chromedriver)) = browser_tools() else {
        return;
    };
    let dir = TempDir::new("dashboard-control");
    let c = Coordinator::start(dir.path(), &["--local-workers", "0"]);
    let _w = c.start_worker(dir.path(), "w1", &["--slots", "1"]);
    c.wait_workers(1);
    let frames = c.http.submit_ok(&scene("room_moving_cube.gltf"), r#"{"width":48,"height":32,"spp":4,"tile_size":16,"frames":"0-24:12"}"#);
    assert_eq!(c.http.wait_terminal(&frames, Duration::from_secs(120))["state"], "done");
    let long = c.http.submit_ok(&scene("room.gltf"), r#"{"width":256,"height":256,"spp":512,"tile_size":16}"#);
    let profile = dir.path().join("chromium-profile");
    std::fs::create_dir_all(&profile).unwrap();
    let b = Browser::start(&chromium, &chromedriver, &profile, &dir.path().join("chromedriver.log"));
    b.goto(&format!("http://127.0.0.1:{}/", c.http_port));
    b.wait_js("the event stream", Duration::from_secs(20), "return document.getElementById('conn').textContent === 'live'");
    let state = |id: &str| c.http.job(id)["state"].as_str().unwrap().to_string();

    // Pause, then Resume, from the job's detail.
    b.wait_js("the long job's row", Duration::from_secs(20), &format!("return !!document.querySelector('tr.job[data-id=\"{long}\"]')"));
    b.click(&format!("tr.job[data-id=\"{long}\"]"));
    b.wait_js(
        "the pause button",
        Duration::from_secs(20),
        "const p = document.getElementById('pause-btn'); return !p.hidden && p.textContent === 'Pause'",
    );
    b.click("#pause-btn");
    c.http.wait_for(Duration::from_secs(20), "the job to be paused", || (state(&long) == "paused").then_some(()));
    b.wait_js("the resume button", Duration::from_secs(20), "return document.getElementById('pause-btn').textContent === 'Resume'");
    b.click("#pause-btn");
    c.http.wait_for(Duration::from_secs(20), "the job to run again", || (state(&long) != "paused").then_some(()));
    b.click("#cancel-btn");
    c.http.wait_for(Duration::from_secs(20), "the job to be canceled", || (state(&long) == "canceled").then_some(()));

    // Requeue frame 12 of the finished job: its 6 tiles are rendered again and it is done again.
    let tiles_done = || c.http.get("/v1/workers")["workers"][0]["tiles_done"].as_u64().unwrap();
    let before = tiles_done();
    b.click(&format!("tr.job[data-id=\"{frames}\"]"));
    b.wait_js("the requeue box", Duration::from_secs(20), "return !document.getElementById('requeue-box').hidden");
    b.type_into("#requeue-frame", "12");
    b.click("#requeue-btn");
    b.wait_js(
        "the requeue answer",
        Duration::from_secs(20),
        "return document.getElementById('action-msg').textContent === 'requeue frame 12: ok'",
    );
    c.http.wait_for(Duration::from_secs(60), "frame 12 rendered again", || {
        (tiles_done() >= before + 6 && state(&frames) == "done").then_some(())
    });
    assert_eq!(tiles_done(), before + 6, "exactly frame 12's tiles");

    // Drain and undrain the worker from its row.
    b.click("button.drain-btn[data-id=\"w1\"]");
    let draining = || c.http.get("/v1/workers")["workers"][0]["draining"].as_bool().unwrap();
    c.http.wait_for(Duration::from_secs(20), "the worker to drain", || draining().then_some(()));
    b.wait_js(
        "the undrain button",
        Duration::from_secs(20),
        "const d = document.querySelector('button.drain-btn[data-id=\"w1\"]'); return d && d.textContent === 'Undrain'",
    );
    b.click("button.drain-btn[data-id=\"w1\"]");
    c.http.wait_for(Duration::from_secs(20), "the worker to take tiles again", || (!draining()).then_some(()));
}
