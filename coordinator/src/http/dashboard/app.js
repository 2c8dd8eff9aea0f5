// hemifarm dashboard: plain JavaScript, no build step. Everything comes from the HTTP API;
// live state from the farm-wide Server-Sent Events stream GET /v1/events (read with fetch so
// that the farm's bearer token can be sent, which EventSource cannot do).
"use strict";

const $ = (id) => document.getElementById(id);
const state = {
  token: localStorage.getItem("hemifarm.token") || "",
  jobs: [],
  workers: [],
  selected: null,
  // Per worker: [time, tiles_done] samples for the throughput column.
  samples: new Map(),
  failures: new Map(),
  preview: { id: null, done: -1, busy: false, again: false, url: null },
  // The frame (number) of a job of several frames the big preview and the download follow;
  // null: the job's preview (the frame in progress) and its whole result.
  frame: null,
  frameJob: null,
  // The frame strip's thumbnails, by frame number (see refreshThumbs).
  thumbs: { id: null, frames: new Map(), busy: false, timer: null },
  // The priority field is being edited: events must not overwrite it.
  prioDirty: false,
};

// --- HTTP --------------------------------------------------------------------------------
function headers(extra) {
  const h = Object.assign({}, extra || {});
  if (state.token) h["Authorization"] = "Bearer " + state.token;
  return h;
}

async function api(method, path, body, contentType) {
  const opts = { method, headers: headers(contentType ? { "Content-Type": contentType } : {}) };
  if (body !== undefined) opts.body = body;
  const resp = await fetch(path, opts);
  if (resp.status === 401) needToken("the farm refused the token");
  let data = null;
  const text = await resp.text();
  try { data = text ? JSON.parse(text) : null; } catch (_) { data = null; }
  if (!resp.ok) {
    const msg = data && data.error ? data.error.message : resp.status + " " + resp.statusText;
    throw new Error(msg);
  }
  return data;
}

function needToken(msg) {
  $("token-box").hidden = false;
  $("token-msg").textContent = state.token ? msg : "";
}

$("token-form").addEventListener("submit", (e) => {
  e.preventDefault();
  state.token = $("token").value.trim();
  localStorage.setItem("hemifarm.token", state.token);
  $("token-box").hidden = true;
  restartStream();
});

// --- the event stream ----------------------------------------------------------------------
let streamAbort = null;

function restartStream() {
  if (streamAbort) streamAbort.abort();
  follow();
}

function setConnected(on) {
  $("conn").textContent = on ? "live" : "offline";
  $("conn").className = "pill " + (on ? "on" : "off");
}

// Reads an SSE stream: blocks separated by a blank line, `event:` and `data:` fields.
async function follow() {
  const ctl = new AbortController();
  streamAbort = ctl;
  let backoff = 250;
  while (!ctl.signal.aborted) {
    try {
      const resp = await fetch("/v1/events", { headers: headers(), signal: ctl.signal });
      if (resp.status === 401) {
        needToken("the farm refused the token");
        setConnected(false);
        return; // resumes when a token is entered
      }
      if (!resp.ok || !resp.body) throw new Error("status " + resp.status);
      setConnected(true);
      backoff = 250;
      const reader = resp.body.getReader();
      const dec = new TextDecoder();
      let buf = "";
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buf += dec.decode(value, { stream: true }).replace(/\r\n?/g, "\n");
        let i;
        while ((i = buf.indexOf("\n\n")) >= 0) {
          const block = buf.slice(0, i);
          buf = buf.slice(i + 2);
          let event = "message";
          const data = [];
          for (const line of block.split("\n")) {
            if (line.startsWith(":")) continue; // keep-alive comment
            const c = line.indexOf(":");
            const field = c < 0 ? line : line.slice(0, c);
            let val = c < 0 ? "" : line.slice(c + 1);
            if (val.startsWith(" ")) val = val.slice(1);
            if (field === "event") event = val;
            else if (field === "data") data.push(val);
          }
          if (data.length) onEvent(event, data.join("\n"));
        }
      }
    } catch (e) {
      if (ctl.signal.aborted) return;
    }
    setConnected(false);
    await new Promise((r) => setTimeout(r, backoff));
    backoff = Math.min(backoff * 2, 5000);
  }
}

// Newest first, as GET /v1/jobs lists them.
function sortJobs() {
  state.jobs.sort((a, b) => b.created_at - a.created_at || (a.id < b.id ? -1 : 1));
}

function onEvent(name, data) {
  let doc;
  try { doc = JSON.parse(data); } catch (_) { return; }
  if (name === "jobs" || name === "job" || name === "deleted") {
    if (name === "jobs") {
      state.jobs = doc.jobs || [];
    } else if (name === "job") {
      const i = state.jobs.findIndex((j) => j.id === doc.id);
      if (i >= 0) state.jobs[i] = doc; else { state.jobs.push(doc); sortJobs(); }
    } else {
      state.jobs = state.jobs.filter((j) => j.id !== doc.id);
      if (state.selected === doc.id) state.selected = null;
    }
    if (!state.selected) {
      const running = state.jobs.find((j) => j.state === "running") || state.jobs[0];
      if (running) state.selected = running.id;
    }
    renderJobs();
    renderDetail();
  } else if (name === "workers") {
    state.workers = doc.workers || [];
    renderWorkers();
  }
  renderSummary();
}

// --- formatting ------------------------------------------------------------------------------
function fmtCount(n) {
  if (n == null) return "—";
  const units = ["", "k", "M", "G", "T"];
  let i = 0;
  while (Math.abs(n) >= 1000 && i < units.length - 1) { n /= 1000; i++; }
  return (i ? n.toFixed(n < 10 ? 2 : 1) : String(Math.round(n))) + units[i];
}

function fmtSecs(s) {
  if (s == null || !isFinite(s)) return "—";
  s = Math.max(0, s);
  if (s < 60) return s.toFixed(s < 10 ? 1 : 0) + " s";
  const m = Math.floor(s / 60), r = Math.round(s % 60);
  if (m < 60) return m + " m " + r + " s";
  return Math.floor(m / 60) + " h " + (m % 60) + " m";
}

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v;
    else if (k === "style") e.style.cssText = v;
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}

function bar(progress, st) {
  const pct = Math.floor(progress * 1000) / 10;
  const fill = el("div", { class: "fill", style: "width:" + pct + "%" });
  return el("div", { class: "bar progress-bar" + (st === "done" ? " done" : ""), "data-progress": String(progress) },
    fill, el("span", {}, pct.toFixed(pct < 100 ? 1 : 0) + "%"));
}

// --- rendering -------------------------------------------------------------------------------
function renderSummary() {
  const by = {};
  for (const j of state.jobs) by[j.state] = (by[j.state] || 0) + 1;
  const slots = state.workers.reduce((a, w) => a + w.slots, 0);
  const busy = state.workers.reduce((a, w) => a + w.busy, 0);
  const queued = state.jobs.filter((j) => j.state === "queued" || j.state === "running")
    .reduce((a, j) => a + j.tiles.queued, 0);
  $("farm-summary").textContent =
    `${state.workers.length} worker(s), ${busy}/${slots} slots busy · ${queued} tiles waiting · ` +
    ["running", "queued", "paused", "done", "failed", "canceled"].filter((s) => by[s]).map((s) => `${by[s]} ${s}`).join(", ");
}

function renderJobs() {
  const body = $("jobs-body");
  body.replaceChildren();
  if (!state.jobs.length) {
    body.append(el("tr", { class: "empty" }, el("td", { colspan: "6" }, "No jobs yet.")));
    return;
  }
  for (const j of state.jobs) {
    const tr = el("tr", { class: "job" + (j.id === state.selected ? " selected" : ""), "data-id": j.id, "data-state": j.state },
      el("td", { class: "mono" }, j.id.slice(0, 8)),
      el("td", {}, el("span", { class: "state " + j.state }, j.state)),
      el("td", {}, bar(j.progress, j.state)),
      el("td", {}, `${j.width}×${j.height} ${j.method} ${j.spp}spp`),
      el("td", {}, j.priority),
      el("td", {}, j.state === "running" ? fmtSecs(j.eta) : j.state === "done" ? "done" : "—"));
    tr.addEventListener("click", () => {
      state.selected = j.id;
      state.prioDirty = false;
      renderJobs();
      renderDetail();
    });
    body.append(tr);
  }
}

function selectedJob() {
  return state.jobs.find((j) => j.id === state.selected) || null;
}

function renderDetail() {
  const j = selectedJob();
  $("detail").hidden = !j;
  $("detail-none").hidden = !!j;
  $("detail-id").textContent = j ? j.id : "—";
  const stEl = $("detail-state");
  stEl.textContent = j ? j.state : "";
  stEl.className = "state " + (j ? j.state : "");
  if (!j) return;
  const pct = Math.floor(j.progress * 1000) / 10;
  $("detail-bar").style.width = pct + "%";
  $("detail-bar").parentElement.classList.toggle("done", j.state === "done");
  $("detail-pct").textContent = pct.toFixed(pct < 100 ? 1 : 0) + "%";
  $("detail").dataset.progress = String(j.progress);
  const t = j.tiles;
  $("st-tiles").textContent = `${t.done}/${t.total} done, ${t.running} running, ${t.queued} queued` +
    (t.failed ? `, ${t.failed} failed once` : "") + (t.resumed ? `, ${t.resumed} resumed` : "") +
    // Progressive jobs: passes finished on every frame and the worst frame's estimate (a
    // target_error/time_limit job's total grows by a wave per pass).
    (j.passes_done > 1 || j.estimated_relmse != null ? `; ${j.passes_done} passes done` : "") +
    (j.estimated_relmse != null ? `, estimated relMSE ${j.estimated_relmse.toPrecision(3)}` : "");
  $("st-rays").textContent = fmtCount(j.rays) +
    (j.elapsed > 0 && j.rays ? ` (${fmtCount(j.rays / j.elapsed)}/s)` : "");
  $("st-cache").textContent = j.method === "hemicache" ? (j.cache_hit_ratio * 100).toFixed(1) + "%" : "— (path)";
  $("st-elapsed").textContent = fmtSecs(j.elapsed);
  $("st-eta").textContent = j.state === "done" ? "done" : fmtSecs(j.eta);
  $("st-render").textContent = `${j.width}×${j.height}, ${j.method}, ${j.spp} spp, tiles of ${j.tile_size}, ` +
    `${fmtCount(j.scene.triangles)} triangles`;
  const a = j.attempts;
  $("st-retries").textContent = `${a.retries} retries, ${a.leases_expired} leases expired, ${a.leases_lost} lost, ${a.results_fenced} fenced`;
  const w = $("st-warnings");
  w.hidden = !j.scene.warnings.length;
  w.textContent = j.scene.warnings.length ? "Scene warnings: " + j.scene.warnings.join("; ") : "";
  const er = $("st-error");
  er.hidden = !j.error;
  er.textContent = j.error ? "Error: " + j.error : "";
  const terminal = ["done", "failed", "canceled"].includes(j.state);
  $("cancel-btn").disabled = terminal;
  $("prio-btn").disabled = terminal;
  renderJobControls(j);
  if (!state.prioDirty) $("prio-input").value = j.priority;
  renderFrames(j);
  const f = followedFrame(j);
  const dl = $("download");
  if (f) {
    dl.hidden = f.state !== "done";
    dl.href = "/v1/jobs/" + j.id + "/frames/" + f.frame + "/result";
    dl.setAttribute("download", j.id + "_frame_" + String(f.frame).padStart(4, "0") + ".exr");
    dl.textContent = "Download frame " + f.frame + " (EXR)";
  } else {
    const many = j.frames && j.frames.total > 1;
    dl.hidden = j.state !== "done";
    dl.href = "/v1/jobs/" + j.id + "/result";
    dl.setAttribute("download", j.id + (many ? ".tar" : ".exr"));
    dl.textContent = many ? "Download all frames (tar of EXRs)" : "Download EXR";
  }
  refreshPreview(j);
}

// --- the frame strip (jobs of several frames) --------------------------------------------------
// One cell per frame: a thumbnail (the frame's preview.png once it has a finished tile), a
// progress bar (its tiles done of all) and its state. Clicking a cell makes the big preview
// and the download follow that frame; clicking it again goes back to the frame in progress.

function multiFrame(j) {
  return !!(j && j.frames && j.frames.total > 1 && j.frames.list.every((f) => f.frame != null));
}

// The frame the big preview follows: the clicked one, if this job renders it.
function followedFrame(j) {
  if (!multiFrame(j) || state.frame == null || state.frameJob !== j.id) return null;
  return j.frames.list.find((f) => f.frame === state.frame) || null;
}

// What the strip says a frame is: queued, rendering, done, or failed/canceled with its job.
function frameState(j, f) {
  if (f.state === "done") return "done";
  if (j.state === "failed" || j.state === "canceled") return j.state;
  return f.state === "queued" ? "queued" : "rendering";
}

function renderFrames(j) {
  const box = $("frames-box");
  const strip = $("frame-strip");
  if (!multiFrame(j)) {
    box.hidden = true;
    strip.replaceChildren();
    strip.dataset.job = "";
    return;
  }
  box.hidden = false;
  const list = j.frames.list;
  $("frames-summary").textContent = `${j.frames.done}/${j.frames.total} done`;
  const followed = followedFrame(j);
  $("frames-view").textContent = !followed
    ? "showing the frame in progress; click a frame to follow it"
    : `following frame ${followed.frame}; click it again for the frame in progress`;
  // Cells are kept across updates (their thumbnails with them) and rebuilt for another job.
  if (strip.dataset.job !== j.id || strip.children.length !== list.length) {
    strip.replaceChildren();
    strip.dataset.job = j.id;
    strip.style.setProperty("--aspect", j.width + " / " + j.height);
    for (const f of list) {
      const cell = el("button", { type: "button", class: "frame-cell", "data-frame": String(f.frame), role: "option" },
        el("div", { class: "thumb-box" }, el("img", { class: "thumb", alt: "frame " + f.frame })),
        el("div", { class: "bar" }, el("div", { class: "fill" })),
        el("div", { class: "label" }, el("span", { class: "num" }, String(f.frame)), el("span", { class: "st" }, "")));
      cell.addEventListener("click", () => {
        const again = state.frame === f.frame && state.frameJob === j.id;
        state.frame = again ? null : f.frame;
        state.frameJob = j.id;
        const cur = selectedJob();
        if (cur) renderDetail();
      });
      strip.append(cell);
    }
  }
  list.forEach((f, i) => {
    const cell = strip.children[i];
    const st = frameState(j, f);
    const progress = f.tiles_total ? f.tiles_done / f.tiles_total : 0;
    cell.dataset.state = st;
    cell.dataset.tilesDone = String(f.tiles_done);
    cell.dataset.tilesTotal = String(f.tiles_total);
    const sel = !!followed && followed.frame === f.frame;
    cell.classList.toggle("selected", sel);
    cell.setAttribute("aria-selected", String(sel));
    cell.title = `frame ${f.frame}: ${st}, ${f.tiles_done}/${f.tiles_total} tiles`;
    const b = cell.querySelector(".bar");
    b.dataset.progress = String(progress);
    b.classList.toggle("done", st === "done");
    b.firstChild.style.width = Math.floor(progress * 1000) / 10 + "%";
    cell.querySelector(".st").textContent = st;
  });
  refreshThumbs(j);
}

// Thumbnails: a frame's is fetched once it has a finished tile, again when it has more, and
// once more when it is done. One request at a time for the whole strip, and a frame at most
// every 2 s while it renders (a preview is a stitch on the coordinator); the finished image
// is fetched as soon as its turn comes.
const THUMB_GAP_MS = 2000;

function refreshThumbs(j) {
  const t = state.thumbs;
  if (t.id !== j.id) {
    for (const v of t.frames.values()) if (v.url) URL.revokeObjectURL(v.url);
    t.frames = new Map();
    t.id = j.id;
  }
  if (t.busy) return;
  const now = performance.now();
  let next = null, wait = Infinity;
  for (const f of j.frames.list) {
    if (f.tiles_done === 0) continue;
    const v = t.frames.get(f.frame) || { done: -1, state: null, at: -Infinity, url: null };
    t.frames.set(f.frame, v);
    if (v.done === f.tiles_done && v.state === f.state) continue;
    const final = f.state === "done";
    const due = final ? 0 : v.at + THUMB_GAP_MS - now;
    if (due <= 0) {
      // Finished frames first, then the one waiting longest.
      if (!next || (final && next.state !== "done")) next = f;
      if (final) break;
    } else {
      wait = Math.min(wait, due);
    }
  }
  if (!next) {
    if (wait < Infinity && !t.timer) {
      t.timer = setTimeout(() => { t.timer = null; const cur = selectedJob(); if (multiFrame(cur)) refreshThumbs(cur); }, wait);
    }
    return;
  }
  const f = next;
  const v = t.frames.get(f.frame);
  t.busy = true;
  v.at = now;
  const want = { done: f.tiles_done, state: f.state };
  fetch("/v1/jobs/" + j.id + "/frames/" + f.frame + "/preview.png", { headers: headers() })
    .then(async (resp) => {
      if (!resp.ok || t.id !== j.id) return;
      const url = URL.createObjectURL(await resp.blob());
      const cell = document.querySelector(`#frame-strip .frame-cell[data-frame="${f.frame}"]`);
      const img = cell && cell.querySelector("img.thumb");
      if (img) {
        await new Promise((res) => { img.onload = res; img.onerror = res; img.src = url; });
        img.dataset.tiles = String(want.done);
        img.dataset.state = want.state;
      }
      if (v.url) URL.revokeObjectURL(v.url);
      v.url = url;
      Object.assign(v, want);
    })
    .catch(() => { /* the next update retries */ })
    .finally(() => {
      t.busy = false;
      const cur = selectedJob();
      if (multiFrame(cur)) refreshThumbs(cur);
    });
}

// The preview is fetched (so the token can be sent) whenever the job has new tiles; at most
// one request in flight, and one more queued behind it. A big frame costs the coordinator a
// stitch per preview, so requests are spaced by 4× the last one's duration (at least 0.5 s),
// except the one that shows the finished frame.
async function refreshPreview(j) {
  const p = state.preview;
  const f = followedFrame(j);
  // The big preview's subject: the job (its frame in progress) or one followed frame.
  const subject = f ? { frame: f.frame, done: f.tiles_done, state: f.state } : { frame: null, done: j.tiles.done, state: j.state };
  if (p.id === j.id && p.frame === subject.frame && p.done === subject.done && p.state === subject.state) return;
  if (p.busy) { p.again = true; return; }
  const now = performance.now();
  const gap = Math.max(500, 4 * (p.lastMs || 0));
  const final = f ? f.state === "done" : j.state === "done" || j.tiles.done === j.tiles.total;
  if (p.id === j.id && p.frame === subject.frame && !final && p.startedAt && now - p.startedAt < gap) {
    if (!p.timer) {
      p.timer = setTimeout(() => { p.timer = null; const cur = selectedJob(); if (cur) refreshPreview(cur); },
        gap - (now - p.startedAt));
    }
    return;
  }
  p.busy = true;
  p.startedAt = now;
  const want = { id: j.id, frame: subject.frame, done: subject.done, state: subject.state };
  // A finished `denoise` job has two images: the denoised beauty and, next to it, the raw
  // one (preview.png?layer=noisy, the result's noisy.R/G/B). Until it is done the beauty is
  // the raw frame so far.
  // A followed frame shows its own preview (denoised once written, for a `denoise` job).
  const denoise = !!(j.settings && j.settings.denoise);
  const both = denoise && j.state === "done" && !f;
  try {
    const base = f ? "/v1/jobs/" + j.id + "/frames/" + f.frame + "/preview.png" : "/v1/jobs/" + j.id + "/preview.png";
    if (f && f.tiles_done === 0) {
      // Nothing to show yet (the route answers 409): keep the last image, but say whose it is not.
      $("preview").removeAttribute("data-frame");
      $("preview-caption").textContent = "Frame " + f.frame + ": no tile finished yet";
      $("preview-caption").hidden = false;
    } else if (await showPng("preview", base, want, p, "url")) {
      if (both) await showPng("preview-noisy", base + "?layer=noisy", want, p, "noisyUrl");
      $("preview-noisy-fig").hidden = !both;
      const frameNote = f ? "Frame " + f.frame + (f.state === "done" ? "" : " so far") : "";
      $("preview-caption").textContent = f ? frameNote : both ? "Denoised" : denoise ? "Raw so far (denoised when done)" : "";
      $("preview-caption").hidden = !denoise && !f;
      $("preview").dataset.layer = both ? "denoised" : "beauty";
      if (f) $("preview").dataset.frame = String(f.frame); else $("preview").removeAttribute("data-frame");
      Object.assign(p, want);
    }
  } catch (_) { /* the next event retries */ }
  p.lastMs = performance.now() - p.startedAt;
  p.busy = false;
  if (p.again) {
    p.again = false;
    const cur = selectedJob();
    if (cur) refreshPreview(cur);
  }
}

// Fetches one preview PNG into the <img id=imgId>; false if the server refused it.
async function showPng(imgId, path, want, p, key) {
  const resp = await fetch(path, { headers: headers() });
  if (!resp.ok) return false;
  const url = URL.createObjectURL(await resp.blob());
  const img = $(imgId);
  await new Promise((res) => { img.onload = res; img.onerror = res; img.src = url; });
  if (p[key]) URL.revokeObjectURL(p[key]);
  p[key] = url;
  img.dataset.job = want.id;
  img.dataset.tiles = String(want.done);
  return true;
}

function renderWorkers() {
  const body = $("workers-body");
  body.replaceChildren();
  const now = Date.now() / 1000;
  if (!state.workers.length) {
    body.append(el("tr", { class: "empty" }, el("td", { colspan: "8" }, "No workers connected.")));
  }
  for (const w of state.workers) {
    const key = w.id + "/" + w.session;
    // Throughput over the last ~10 s of samples.
    const s = state.samples.get(key) || [];
    s.push([now, w.tiles_done]);
    while (s.length > 2 && now - s[0][0] > 10) s.shift();
    state.samples.set(key, s);
    const dt = s[s.length - 1][0] - s[0][0];
    const rate = dt > 0.5 ? (s[s.length - 1][1] - s[0][1]) / dt : null;
    // Health: failing if it failed a tile, stalled if a lease of its expired, within the
    // last minute; otherwise busy or idle.
    const f = state.failures.get(key) || { n: w.tiles_failed, e: w.leases_expired, at: 0, stallAt: 0 };
    if (w.tiles_failed > f.n) { f.at = now; }
    if (w.leases_expired > f.e) { f.stallAt = now; }
    f.n = w.tiles_failed;
    f.e = w.leases_expired;
    state.failures.set(key, f);
    const failing = now - f.at < 60 || now - f.stallAt < 60;
    const health = now - f.at < 60 ? "failing" : now - f.stallAt < 60 ? "stalled" : w.busy > 0 ? "busy" : "idle";
    body.append(el("tr", { class: "worker", "data-id": w.id },
      el("td", { class: "mono" }, w.id),
      el("td", {}, el("span", { class: "state " + (failing ? "failed" : w.busy ? "running" : "done") }, health)),
      el("td", {}, `${w.busy}/${w.slots}`),
      el("td", {}, w.tiles_done),
      el("td", {}, rate == null ? "—" : rate.toFixed(1) + " tiles/s"),
      el("td", {}, w.tiles_failed + (w.results_fenced ? ` (+${w.results_fenced} fenced)` : "")),
      el("td", { class: "mono muted" }, w.peer || w.hostname),
      workerControl(w)));
  }
}

// --- actions ---------------------------------------------------------------------------------
async function act(label, fn) {
  const msg = $("action-msg");
  msg.className = "muted";
  msg.textContent = label + "…";
  try {
    await fn();
    msg.textContent = label + ": ok";
  } catch (e) {
    msg.className = "error";
    msg.textContent = label + ": " + e.message;
  }
}

$("cancel-btn").addEventListener("click", () => {
  const j = selectedJob();
  if (j) act("cancel", () => api("POST", "/v1/jobs/" + j.id + "/cancel"));
});

$("prio-input").addEventListener("input", () => { state.prioDirty = true; });

$("prio-btn").addEventListener("click", () => {
  const j = selectedJob();
  const p = Number($("prio-input").value);
  state.prioDirty = false;
  if (j) act("priority " + p, () => api("POST", "/v1/jobs/" + j.id + "/priority", JSON.stringify({ priority: p }), "application/json"));
});

$("delete-btn").addEventListener("click", () => {
  const j = selectedJob();
  if (j && confirm("Delete job " + j.id + " and its files?")) {
    act("delete", async () => {
      await api("DELETE", "/v1/jobs/" + j.id);
      state.selected = null;
    });
  }
});

// With a token, a plain link cannot authenticate: fetch the EXR and hand the browser a blob.
$("download").addEventListener("click", async (e) => {
  if (!state.token) return;
  e.preventDefault();
  const j = selectedJob();
  if (!j) return;
  // The link says what to fetch: the job's result or a followed frame's.
  const dl = $("download");
  const path = dl.getAttribute("href");
  const name = dl.getAttribute("download");
  act("download", async () => {
    const resp = await fetch(path, { headers: headers() });
    if (!resp.ok) throw new Error("status " + resp.status);
    const url = URL.createObjectURL(await resp.blob());
    const a = el("a", { href: url, download: name });
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10000);
  });
});

$("submit-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  const msg = $("submit-msg");
  const file = $("scene-file").files[0];
  if (!file) { msg.className = "error"; msg.textContent = "choose a scene file"; return; }
  const settings = {};
  const num = (id, key) => { const v = $(id).value.trim(); if (v !== "") settings[key] = Number(v); };
  num("width", "width");
  num("height", "height");
  num("spp", "spp");
  num("tile-size", "tile_size");
  num("priority", "priority");
  num("seed", "seed");
  settings.method = $("method").value;
  if ($("denoise").checked) settings.denoise = true;
  const extra = $("extra").value.trim();
  if (extra) {
    try { Object.assign(settings, JSON.parse(extra)); } catch (err) {
      msg.className = "error"; msg.textContent = "more settings: not JSON (" + err.message + ")"; return;
    }
  }
  const form = new FormData();
  form.append("scene", file, file.name);
  form.append("settings", new Blob([JSON.stringify(settings)], { type: "application/json" }));
  msg.className = "muted";
  msg.textContent = "uploading…";
  $("submit-btn").disabled = true;
  try {
    const job = await api("POST", "/v1/jobs", form);
    msg.className = "ok";
    msg.textContent = "submitted " + job.id;
    msg.dataset.job = job.id;
    state.selected = job.id;
    renderJobs();
    renderDetail();
  } catch (err) {
    msg.className = "error";
    msg.textContent = err.message;
  } finally {
    $("submit-btn").disabled = false;
  }
});

initControls();
follow();
