//! `GET /metrics`: the farm in the OpenMetrics text format (via the `prometheus-client` crate),
//! every series prefixed `hemifarm_`.
//!
//! Each [`crate::farm::Farm`] owns one [`Metrics`]: nothing here is process-wide, so two farms
//! in one process (tests, the benchmark) count apart. This module is a leaf: it defines the
//! counters and the [`Gauges`] snapshot type and imports nothing of the farm; the scheduler bumps
//! the counters where events happen and fills a [`Gauges`] at scrape time.
//!
//! Two kinds of numbers:
//! - **counters** that only grow: a tile made durable, a lease expired, … They survive job
//!   deletion and Prometheus computes rates (`rate(hemifarm_tiles_completed_total[1m])` is tiles/s);
//! - **gauges** read from the scheduler at scrape time.
//!
//! Request latency is a histogram per (method, route template, status), filled by the [`track`]
//! middleware. Its labels come only from fixed sets, never from raw input: the route is the
//! router's matched template (`/v1/jobs/{id}`, not every id) or `unmatched`, the method one of
//! the standard ones or `other`, and the status a code the server itself chose.

use axum::extract::{MatchedPath, Request, State};
use axum::middleware::Next;
use axum::response::Response;
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::registry::Registry;
use std::sync::Arc;
use std::time::Instant;

/// What `/metrics` answers with (the OpenMetrics exposition `prometheus_client` writes).
pub const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// Latency buckets in seconds: from a status read (~100 µs) to a large upload (~10 s).
pub const LATENCY_BUCKETS: [f64; 14] = [0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0];

/// The methods that get a label of their own; any other is counted as `other`.
const KNOWN_METHODS: [&str; 7] = ["GET", "HEAD", "POST", "PUT", "DELETE", "OPTIONS", "PATCH"];

/// A snapshot of what the farm holds now, filled by the scheduler at scrape time.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Gauges {
    /// Every state, also those with no job (a series that vanishes reads as "no data").
    pub jobs_by_state: Vec<(&'static str, u64)>,
    /// Tiles of unfinished jobs waiting for a worker.
    pub queued_tiles: u64,
    /// Tiles leased or being stored.
    pub running_tiles: u64,
    pub workers: u64,
    pub slots: u64,
    pub slots_busy: u64,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct StateLabels {
    state: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RequestLabels {
    method: &'static str,
    route: String,
    status: u16,
}

type LatencyFamily = Family<RequestLabels, Histogram, fn() -> Histogram>;

fn latency_histogram() -> Histogram {
    Histogram::new(LATENCY_BUCKETS)
}

/// One farm's counters, gauges and request histograms, and the registry that writes them out.
#[derive(Debug)]
pub struct Metrics {
    registry: Registry,
    tiles_completed: Counter,
    rays: Counter,
    pub lease_expiries: Counter,
    pub leases_lost: Counter,
    pub tile_retries: Counter,
    pub results_fenced: Counter,
    /// Results, progress and errors about attempts the sending session does not hold.
    pub worker_messages_refused: Counter,
    /// Worker sessions refused: bad credential, malformed hello, per-credential caps.
    pub worker_sessions_refused: Counter,
    /// Worker streams ended by a message over the size limit or one that does not decode.
    pub worker_messages_malformed: Counter,
    /// Tiles re-rendered by a second credential and found bit-identical (`--verify-fraction`).
    pub tiles_verified: Counter,
    /// Verification re-renders that differed from the first render.
    pub verify_mismatches: Counter,
    /// Credentials blocklisted for a result that two others contradicted.
    pub workers_blocklisted: Counter,
    jobs: Family<StateLabels, Gauge>,
    queue_depth: Gauge,
    tiles_running: Gauge,
    workers_connected: Gauge,
    worker_slots: Gauge,
    worker_slots_busy: Gauge,
    requests: LatencyFamily,
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    pub fn new() -> Metrics {
        let mut registry = Registry::with_prefix("hemifarm");
        let jobs = Family::<StateLabels, Gauge>::default();
        registry.register("jobs", "Jobs by state.", jobs.clone());
        let gauge = |registry: &mut Registry, name: &str, help: &str| {
            let g = Gauge::default();
            registry.register(name, help, g.clone());
            g
        };
        let queue_depth = gauge(&mut registry, "queue_depth_tiles", "Tiles of unfinished jobs waiting for a worker.");
        let tiles_running = gauge(&mut registry, "tiles_running", "Tiles leased to a worker or being stored.");
        let workers_connected = gauge(&mut registry, "workers_connected", "Worker sessions open.");
        let worker_slots = gauge(&mut registry, "worker_slots", "Tile slots over all connected workers.");
        let worker_slots_busy = gauge(&mut registry, "worker_slots_busy", "Tile slots rendering a tile now.");
        // Counters are registered without `_total`: the encoder appends it to the sample.
        let counter = |registry: &mut Registry, name: &str, help: &str| {
            let c = Counter::default();
            registry.register(name, help, c.clone());
            c
        };
        let tiles_completed = counter(&mut registry, "tiles_completed", "Tiles rendered and made durable.");
        let rays = counter(&mut registry, "rays", "Rays traced in completed tiles (camera, hemisphere, path and shadow).");
        let lease_expiries = counter(&mut registry, "lease_expiries", "Leases requeued after no progress for the lease timeout.");
        let leases_lost = counter(&mut registry, "leases_lost", "Leases requeued because their worker's stream broke.");
        let tile_retries = counter(&mut registry, "tile_retries", "Tiles requeued after a worker reported an error rendering them.");
        let results_fenced =
            counter(&mut registry, "results_fenced", "Tile results refused as stale (superseded, expired or canceled attempts).");
        let worker_messages_refused = counter(
            &mut registry,
            "worker_messages_refused",
            "Worker results, progress and errors refused because the session does not hold the attempt's lease.",
        );
        let worker_sessions_refused =
            counter(&mut registry, "worker_sessions_refused", "Worker sessions refused (credential, hello, per-credential caps).");
        let worker_messages_malformed = counter(
            &mut registry,
            "worker_messages_malformed",
            "Worker streams ended by a message over the size limit or one that does not decode.",
        );
        let tiles_verified = counter(
            &mut registry,
            "tiles_verified",
            "Tiles re-rendered by a second credential and found bit-identical (--verify-fraction).",
        );
        let verify_mismatches = counter(&mut registry, "verify_mismatches", "Verification re-renders that differed from the first render.");
        let workers_blocklisted =
            counter(&mut registry, "workers_blocklisted", "Worker credentials blocklisted for a result two other renders contradicted.");
        let requests: LatencyFamily = Family::new_with_constructor(latency_histogram as fn() -> Histogram);
        registry.register(
            "http_request_duration_seconds",
            "HTTP request latency to the response headers, by route template.",
            requests.clone(),
        );
        Metrics {
            registry,
            tiles_completed,
            rays,
            lease_expiries,
            leases_lost,
            tile_retries,
            results_fenced,
            worker_messages_refused,
            worker_sessions_refused,
            worker_messages_malformed,
            tiles_verified,
            verify_mismatches,
            workers_blocklisted,
            jobs,
            queue_depth,
            tiles_running,
            workers_connected,
            worker_slots,
            worker_slots_busy,
            requests,
        }
    }

    /// A tile became durable, with the rays its render traced.
    pub fn tile_completed(&self, rays: u64) {
        self.tiles_completed.inc();
        self.rays.inc_by(rays);
    }

    /// One request's latency. `method` and `route` are mapped onto their fixed sets here, so no
    /// caller can add a series per raw value.
    pub fn observe_request(&self, method: &str, route: Option<&str>, status: u16, secs: f64) {
        let method = KNOWN_METHODS.iter().copied().find(|m| *m == method).unwrap_or("other");
        let route = route.unwrap_or("unmatched").to_string();
        self.requests.get_or_create(&RequestLabels { method, route, status }).observe(secs);
    }

    /// The whole exposition: `g` (the scheduler's snapshot), the counters, the histograms.
    pub fn render(&self, g: &Gauges) -> String {
        for &(state, n) in &g.jobs_by_state {
            self.jobs.get_or_create(&StateLabels { state }).set(n as i64);
        }
        self.queue_depth.set(g.queued_tiles as i64);
        self.tiles_running.set(g.running_tiles as i64);
        self.workers_connected.set(g.workers as i64);
        self.worker_slots.set(g.slots as i64);
        self.worker_slots_busy.set(g.slots_busy as i64);
        let mut out = String::with_capacity(4096);
        // Writing into a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut out, &self.registry);
        out
    }
}

/// Records each request's latency under its route template. Streaming responses (SSE, EXR
/// downloads) are timed to their headers, which is what a client waits for.
pub async fn track(State(metrics): State<Arc<Metrics>>, req: Request, next: Next) -> Response {
    let route = req.extensions().get::<MatchedPath>().map(|p| p.as_str().to_string());
    let method = req.method().clone();
    let start = Instant::now();
    let resp = next.run(req).await;
    metrics.observe_request(method.as_str(), route.as_deref(), resp.status().as_u16(), start.elapsed().as_secs_f64());
    resp
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(text: &str, key: &str) -> Option<f64> {
        text.lines().find_map(|l| l.strip_prefix(key)?.strip_prefix(' ')?.parse().ok())
    }

    #[test]
    fn two_farms_count_apart() {
        let (a, b) = (Metrics::new(), Metrics::new());
        a.tile_completed(100);
        a.tile_completed(20);
        a.leases_lost.inc();
        let (ta, tb) = (a.render(&Gauges::default()), b.render(&Gauges::default()));
        assert_eq!(sample(&ta, "hemifarm_tiles_completed_total"), Some(2.0), "{ta}");
        assert_eq!(sample(&ta, "hemifarm_rays_total"), Some(120.0), "{ta}");
        assert_eq!(sample(&ta, "hemifarm_leases_lost_total"), Some(1.0), "{ta}");
        assert_eq!(sample(&tb, "hemifarm_tiles_completed_total"), Some(0.0), "{tb}");
        assert_eq!(sample(&tb, "hemifarm_leases_lost_total"), Some(0.0), "{tb}");
    }

    #[test]
    fn gauges_and_every_series_name_are_written() {
        let m = Metrics::new();
        let g = Gauges {
            jobs_by_state: vec![("queued", 2), ("done", 0)],
            queued_tiles: 7,
            running_tiles: 3,
            workers: 1,
            slots: 4,
            slots_busy: 3,
        };
        let t = m.render(&g);
        assert_eq!(sample(&t, "hemifarm_jobs{state=\"queued\"}"), Some(2.0), "{t}");
        assert_eq!(sample(&t, "hemifarm_jobs{state=\"done\"}"), Some(0.0), "{t}");
        for (name, v) in [
            ("hemifarm_queue_depth_tiles", 7.0),
            ("hemifarm_tiles_running", 3.0),
            ("hemifarm_workers_connected", 1.0),
            ("hemifarm_worker_slots", 4.0),
            ("hemifarm_worker_slots_busy", 3.0),
            ("hemifarm_lease_expiries_total", 0.0),
            ("hemifarm_tile_retries_total", 0.0),
            ("hemifarm_results_fenced_total", 0.0),
        ] {
            assert_eq!(sample(&t, name), Some(v), "{name} in {t}");
        }
    }

    #[test]
    fn request_labels_come_from_fixed_sets_and_buckets_are_cumulative() {
        let m = Metrics::new();
        for s in [0.0001, 0.003, 0.003, 20.0] {
            m.observe_request("GET", Some("/v1/jobs/{id}"), 200, s);
        }
        m.observe_request("BREW\"\n", None, 404, 0.001);
        let t = m.render(&Gauges::default());
        let l = "method=\"GET\",route=\"/v1/jobs/{id}\",status=\"200\"";
        let h = "hemifarm_http_request_duration_seconds";
        assert_eq!(sample(&t, &format!("{h}_count{{{l}}}")), Some(4.0), "{t}");
        assert_eq!(sample(&t, &format!("{h}_bucket{{le=\"0.0005\",{l}}}")), Some(1.0), "{t}");
        assert_eq!(sample(&t, &format!("{h}_bucket{{le=\"0.005\",{l}}}")), Some(3.0), "{t}");
        assert_eq!(sample(&t, &format!("{h}_bucket{{le=\"10.0\",{l}}}")), Some(3.0), "20 s is only in +Inf: {t}");
        assert_eq!(sample(&t, &format!("{h}_bucket{{le=\"+Inf\",{l}}}")), Some(4.0), "{t}");
        let other = format!("{h}_count{{method=\"other\",route=\"unmatched\",status=\"404\"}}");
        assert_eq!(sample(&t, &other), Some(1.0), "an unknown method is `other`: {t}");
        assert!(!t.contains("BREW"), "{t}");
    }
}
