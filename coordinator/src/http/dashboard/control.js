// hemifarm dashboard: the control buttons (pause/resume a job, requeue one of its frames,
// drain/undrain a worker), through the same routes as `hemifarm pause|resume|requeue|drain|
// undrain`. Loaded before app.js, whose helpers ($, api, act, selectedJob, state) it uses once
// app.js has run: app.js calls initControls() at start, renderJobControls(job) from its job
// detail and workerControl(worker) for each worker row.

// The job detail's control state: Pause while it may run, Resume while paused, nothing once
// finished; requeue for a finished or running job (not a failed or canceled one).
function renderJobControls(j) {
  const terminal = ["done", "failed", "canceled"].includes(j.state);
  const pb = $("pause-btn");
  pb.hidden = terminal;
  pb.textContent = j.state === "paused" ? "Resume" : "Pause";
  pb.dataset.action = j.state === "paused" ? "resume" : "pause";
  const rq = !["failed", "canceled"].includes(j.state);
  $("requeue-btn").disabled = !rq;
  const input = $("requeue-frame");
  const frames = (j.frames && j.frames.list || []).map((f) => f.frame).filter((f) => f != null);
  // A job of the rest pose has no frame number to name: requeue is for jobs of frames.
  $("requeue-box").hidden = !frames.length;
  // A newly selected job starts at its first frame; what the user types is kept after that.
  if (frames.length && input.dataset.job !== j.id) {
    input.value = frames[0];
    input.dataset.job = j.id;
  }
  const info = $("st-waiting");
  const why = j.unservable || (j.waiting_for && j.waiting_for.length ? "waiting for " + j.waiting_for.join(", ") : "");
  info.hidden = !why;
  info.textContent = why;
}

// The worker row's Drain / Undrain button.
function workerControl(w) {
  const b = el("button", { type: "button", class: "drain-btn", "data-id": w.id, "data-action": w.draining ? "undrain" : "drain" },
    w.draining ? "Undrain" : "Drain");
  return el("td", {}, b, w.draining ? el("span", { class: "muted" }, " draining") : "");
}

function initControls() {
  $("pause-btn").addEventListener("click", () => {
    const j = selectedJob();
    const what = $("pause-btn").dataset.action;
    if (j) act(what, () => api("POST", "/v1/jobs/" + j.id + "/" + what));
  });
  $("requeue-btn").addEventListener("click", () => {
    const j = selectedJob();
    const n = Number($("requeue-frame").value);
    if (j) act("requeue frame " + n, () => api("POST", "/v1/jobs/" + j.id + "/frames/" + n + "/requeue"));
  });
  // Rows are rebuilt on every update: one listener on the table body.
  $("workers-body").addEventListener("click", (e) => {
    const b = e.target.closest("button.drain-btn");
    if (!b) return;
    const what = b.dataset.action;
    act(what + " " + b.dataset.id, () => api("POST", "/v1/workers/" + encodeURIComponent(b.dataset.id) + "/" + what));
  });
}
