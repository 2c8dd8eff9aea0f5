//! `GET /metrics`: the farm in Prometheus text format (version 0.0.4), every series prefixed
//! `hemifarm_`.
//!
//! Two kinds of numbers:
//! - **counters** that only grow ([`COUNTERS`]): bumped by the scheduler where the event
//!   happens (a tile made durable, a lease expired, …), so they survive job deletion and
//!   Prometheus computes rates (`rate(hemifarm_tiles_completed_total[1m])` is tiles/s);
//! - **gauges** read from the scheduler at scrape time ([`crate::scheduler::Gauges`]).
//!
//! Request latency is a histogram per route *template* (`/v1/jobs/{id}`, not every id), filled
//! by the [`track`] middleware. The counters are process-wide: one coordinator per process.

use axum::extract::{MatchedPath, Request};
use axum::middleware::Next;
use axum::response::Response;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Monotonic event counts, bumped where the events happen.
#[derive(Debug, Default)]
pub struct Counters {
    pub tiles_completed: AtomicU64,
    pub rays: AtomicU64,
    pub lease_expiries: AtomicU64,
    pub leases_lost: AtomicU64,
    pub tile_retries: AtomicU64,
    pub results_fenced: AtomicU64,
}

pub static COUNTERS: Counters = Counters {
    tiles_completed: AtomicU64::new(0),
    rays: AtomicU64::new(0),
    lease_expiries: AtomicU64::new(0),
    leases_lost: AtomicU64::new(0),
    tile_retries: AtomicU64::new(0),
    results_fenced: AtomicU64::new(0),
};

impl Counters {
    /// A tile became durable, with the rays its render traced.
    pub fn tile_completed(&self, rays: u64) {
        self.tiles_completed.fetch_add(1, Ordering::Relaxed);
        self.rays.fetch_add(rays, Ordering::Relaxed);
    }

    pub fn bump(c: &AtomicU64) {
        c.fetch_add(1, Ordering::Relaxed);
    }
}

/// Latency buckets in seconds: from a status read (~100 µs) to a large upload (~10 s).
pub const LATENCY_BUCKETS: [f64; 14] = [0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0];

#[derive(Clone, Debug, Default)]
struct Histogram {
    /// Cumulative only at rendering time; here each bucket counts its own observations.
    buckets: [u64; LATENCY_BUCKETS.len()],
    count: u64,
    sum: f64,
}

impl Histogram {
    fn observe(&mut self, secs: f64) {
        if let Some(i) = LATENCY_BUCKETS.iter().position(|&b| secs <= b) {
            self.buckets[i] += 1;
        }
        self.count += 1;
        self.sum += secs;
    }
}

/// (method, route template, status) → histogram.
type LatencyKey = (String, String, u16);
static LATENCY: Mutex<BTreeMap<LatencyKey, Histogram>> = Mutex::new(BTreeMap::new());

/// Records each request's latency under its route template. Streaming responses (SSE, EXR
/// downloads) are timed to their headers, which is what a client waits for.
pub async fn track(req: Request, next: Next) -> Response {
    let route = req.extensions().get::<MatchedPath>().map(|p| p.as_str().to_string()).unwrap_or_else(|| "unmatched".to_string());
    let method = req.method().as_str().to_string();
    let start = Instant::now();
    let resp = next.run(req).await;
    let secs = start.elapsed().as_secs_f64();
    let status = resp.status().as_u16();
    let mut h = LATENCY.lock().unwrap_or_else(|e| e.into_inner());
    h.entry((method, route, status)).or_default().observe(secs);
    resp
}

/// Escapes a label value (backslash, quote, newline) per the exposition format.
fn label(v: &str) -> String {
    v.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n")
}

fn family(out: &mut String, name: &str, kind: &str, help: &str) {
    let _ = writeln!(out, "# HELP {name} {help}");
    let _ = writeln!(out, "# TYPE {name} {kind}");
}

/// The whole exposition: the scheduler's gauges, the counters and the latency histograms.
pub fn render(g: &crate::scheduler::Gauges) -> String {
    let mut out = String::with_capacity(4096);
    let c = &COUNTERS;
    let load = |a: &AtomicU64| a.load(Ordering::Relaxed);

    family(&mut out, "hemifarm_jobs", "gauge", "Jobs by state.");
    for (state, n) in &g.jobs_by_state {
        let _ = writeln!(out, "hemifarm_jobs{{state=\"{state}\"}} {n}");
    }
    let gauges: [(&str, &str, u64); 5] = [
        ("hemifarm_queue_depth_tiles", "Tiles of unfinished jobs waiting for a worker.", g.queued_tiles),
        ("hemifarm_tiles_running", "Tiles leased to a worker or being stored.", g.running_tiles),
        ("hemifarm_workers_connected", "Worker sessions open.", g.workers),
        ("hemifarm_worker_slots", "Tile slots over all connected workers.", g.slots),
        ("hemifarm_worker_slots_busy", "Tile slots rendering a tile now.", g.slots_busy),
    ];
    for (name, help, v) in gauges {
        family(&mut out, name, "gauge", help);
        let _ = writeln!(out, "{name} {v}");
    }
    let counters: [(&str, &str, u64); 6] = [
        ("hemifarm_tiles_completed_total", "Tiles rendered and made durable.", load(&c.tiles_completed)),
        ("hemifarm_rays_total", "Rays traced in completed tiles (camera, hemisphere, path and shadow).", load(&c.rays)),
        ("hemifarm_lease_expiries_total", "Leases requeued after no progress for the lease timeout.", load(&c.lease_expiries)),
        ("hemifarm_leases_lost_total", "Leases requeued because their worker's stream broke.", load(&c.leases_lost)),
        ("hemifarm_tile_retries_total", "Tiles requeued after a worker reported an error rendering them.", load(&c.tile_retries)),
        (
            "hemifarm_results_fenced_total",
            "Tile results refused as stale (superseded, expired or canceled attempts).",
            load(&c.results_fenced),
        ),
    ];
    for (name, help, v) in counters {
        family(&mut out, name, "counter", help);
        let _ = writeln!(out, "{name} {v}");
    }

    let name = "hemifarm_http_request_duration_seconds";
    family(&mut out, name, "histogram", "HTTP request latency to the response headers, by route template.");
    let h = LATENCY.lock().unwrap_or_else(|e| e.into_inner()).clone();
    for ((method, route, status), h) in &h {
        let labels = format!("method=\"{}\",route=\"{}\",status=\"{status}\"", label(method), label(route));
        let mut cum = 0;
        for (b, n) in LATENCY_BUCKETS.iter().zip(h.buckets) {
            cum += n;
            let _ = writeln!(out, "{name}_bucket{{{labels},le=\"{b}\"}} {cum}");
        }
        let _ = writeln!(out, "{name}_bucket{{{labels},le=\"+Inf\"}} {}", h.count);
        let _ = writeln!(out, "{name}_sum{{{labels}}} {}", h.sum);
        let _ = writeln!(out, "{name}_count{{{labels}}} {}", h.count);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_buckets_are_cumulative_and_inf_is_the_count() {
        let mut h = Histogram::default();
        for s in [0.0001, 0.003, 0.003, 20.0] {
            h.observe(s);
        }
        assert_eq!(h.count, 4);
        assert_eq!(h.buckets[0], 1); // ≤ 0.5 ms
        assert_eq!(h.buckets[3], 2); // ≤ 5 ms
        assert_eq!(h.buckets.iter().sum::<u64>(), 3, "20 s is only in +Inf");
    }

    #[test]
    fn label_values_are_escaped() {
        assert_eq!(label("a\"b\\c\nd"), "a\\\"b\\\\c\\nd");
    }
}
