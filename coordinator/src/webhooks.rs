//! Webhooks: a POST on every job state change, so a pipeline learns of a finished render
//! without holding an event stream open. To the job's `notify_url` (a setting) and to every
//! farm-wide `serve --webhook URL`.
//!
//! - **Where the changes come from**: the store's state feed (`store/webhooks.rs`), fed where
//!   every state change is already written, so no scheduler path can forget to notify.
//! - **Body**: JSON `{"event": "job.state", "delivery", "id", "state", "previous", "owner",
//!   "time", "error", "progress", "tiles": {"done", "total"}, "frames": {"done", "total"}}`,
//!   the counts as of the change being read from the feed. A deleted job's last message is
//!   `"event": "job.deleted"` (its last `state`, `previous` the same, the counts as it was
//!   deleted); then the farm forgets its delivery state. The event is also the
//!   `X-Hemifarm-Event` header.
//! - **Signature**: with `serve --webhook-secret`/`--webhook-secret-file`, as GitHub signs:
//!   `X-Hemifarm-Signature-256: sha256=<hex HMAC-SHA256 of the body>` ([`delivery`]).
//! - **Order and retries**: one job's changes are delivered in order, one target after the
//!   other; a failed send is retried with backoff ([`delivery::MAX_ATTEMPTS`]); the job's
//!   status shows the outcome (`JobStatus::webhooks`). Pending sends and retries are held in
//!   memory only: a change not yet delivered when the coordinator stops is not sent after the
//!   restart (not tested either way); a retry repeats the same delivery id and bytes.
//! - **Addresses**: loopback, private and link-local addresses are refused unless
//!   `--webhook-allow-private` ([`address`]).

use crate::job::{JobState, WebhookDelivery, WebhookStatus, WebhookTarget, now_unix};
use crate::scheduler::Scheduler;
use crate::store::StateChange;
use reqwest::Url;
use serde_json::json;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use tokio::sync::mpsc::{UnboundedReceiver, UnboundedSender, error::TryRecvError, unbounded_channel};

mod address;
mod delivery;

pub use address::check_url;
pub use delivery::{MAX_ATTEMPTS, SIGNATURE_HEADER, signature};

/// The farm's webhook settings (`serve --webhook*`).
#[derive(Clone, Default)]
pub struct Config {
    /// Farm-wide targets: every job's changes go to each.
    pub urls: Vec<Url>,
    /// The HMAC key; without one, bodies go unsigned.
    pub secret: Option<Vec<u8>>,
    /// Loopback and private addresses allowed (`--webhook-allow-private`).
    pub allow_private: bool,
}

/// A state change waiting to be delivered.
struct Pending {
    state: JobState,
    /// `job.state`, or `job.deleted` for a deletion (after which the job's entry goes).
    event: &'static str,
    body: Vec<u8>,
    delivery: String,
    targets: Vec<(WebhookTarget, Url)>,
}

#[derive(Default)]
struct JobHooks {
    url: Option<Url>,
    /// The last state told (a repeated state is not a change).
    told: Option<JobState>,
    status: WebhookStatus,
    /// The job's delivery task, while it has work.
    queue: Option<UnboundedSender<Pending>>,
    /// The job was deleted: its entry is removed once its last delivery is made.
    deleted: bool,
}

#[derive(Default)]
struct Inner {
    config: OnceLock<Config>,
    jobs: Mutex<HashMap<String, JobHooks>>,
}

/// The farm's webhooks: settings, each job's `notify_url` and delivery state.
#[derive(Clone, Default)]
pub struct Webhooks(Arc<Inner>);

impl Webhooks {
    /// With the stored `notify_url`s (by job id); a stored URL that no longer parses is skipped.
    pub fn new(urls: HashMap<String, String>) -> Webhooks {
        let hooks = Webhooks::default();
        for (id, text) in urls {
            match Url::parse(&text) {
                Ok(url) => hooks.register(&id, url),
                Err(e) => tracing::error!(job = %id, "skipping a stored notify_url that does not parse: {e}"),
            }
        }
        hooks
    }

    fn jobs(&self) -> MutexGuard<'_, HashMap<String, JobHooks>> {
        self.0.jobs.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn config(&self) -> &Config {
        static NONE: OnceLock<Config> = OnceLock::new();
        self.0.config.get().unwrap_or_else(|| NONE.get_or_init(Config::default))
    }

    /// Whether loopback and private addresses are allowed.
    pub fn allow_private(&self) -> bool {
        self.config().allow_private
    }

    /// A submission's `notify_url`, checked as every delivery will be (the error is the 400's message).
    pub async fn check_notify_url(&self, text: &str) -> Result<Url, String> {
        check_url(text, self.allow_private()).await.map_err(|e| format!("settings: notify_url: {e}"))
    }

    /// Job `id` notifies `url` of its changes (called before the job is stored).
    pub fn register(&self, id: &str, url: Url) {
        self.jobs().entry(id.to_string()).or_default().url = Some(url);
    }

    /// Job `id`'s deliveries; None when it has no webhook at all.
    pub fn status(&self, id: &str) -> Option<WebhookStatus> {
        let jobs = self.jobs();
        match jobs.get(id) {
            Some(h) if h.url.is_some() || !self.config().urls.is_empty() => Some(h.status.clone()),
            None if !self.config().urls.is_empty() => Some(WebhookStatus::default()),
            _ => None,
        }
    }

    /// Sets the farm's webhook settings and starts delivering the store's state changes
    /// (`serve` calls it once, inside its runtime).
    pub fn start(&self, config: Config, sched: Arc<Scheduler>, changes: UnboundedReceiver<StateChange>) -> anyhow::Result<()> {
        let client = delivery::client(config.allow_private)?;
        if self.0.config.set(config).is_err() {
            anyhow::bail!("the webhooks were started twice");
        }
        tokio::spawn(dispatch(self.clone(), sched, client, changes));
        Ok(())
    }
}

/// Reads the feed: each real change gets its body now and goes to its job's delivery task.
async fn dispatch(hooks: Webhooks, sched: Arc<Scheduler>, client: reqwest::Client, mut changes: UnboundedReceiver<StateChange>) {
    while let Some(change) = changes.recv().await {
        let (previous, targets) = {
            let mut jobs = hooks.jobs();
            let farm_urls = &hooks.config().urls;
            if farm_urls.is_empty() && !jobs.get(&change.job).is_some_and(|h| h.url.is_some()) {
                continue;
            }
            let h = jobs.entry(change.job.clone()).or_default();
            if h.told == Some(change.state) && change.deleted.is_none() {
                continue;
            }
            h.deleted |= change.deleted.is_some();
            let previous = h.told.replace(change.state);
            let mut targets: Vec<(WebhookTarget, Url)> = farm_urls.iter().map(|u| (WebhookTarget::Farm, u.clone())).collect();
            targets.extend(h.url.iter().map(|u| (WebhookTarget::Job, u.clone())));
            (previous, targets)
        };
        let delivery = delivery_id();
        let event = if change.deleted.is_some() { "job.deleted" } else { "job.state" };
        let body = body(&sched, &change, (event, previous), &delivery);
        let pending = Pending { state: change.state, event, body, delivery, targets };
        let mut jobs = hooks.jobs();
        let h = jobs.entry(change.job.clone()).or_default();
        h.status.pending += pending.targets.len() as u64;
        // Sent under the lock: a task that found its queue empty and is ending (which it
        // decides under this lock too) cannot miss it.
        let queue = h.queue.get_or_insert_with(|| {
            let (tx, rx) = unbounded_channel();
            tokio::spawn(deliver_job(hooks.clone(), client.clone(), change.job.clone(), rx));
            tx
        });
        if let Err(e) = queue.send(pending) {
            // The task is gone (it cannot be: it ends only with its sender removed); start anew.
            let (tx, rx) = unbounded_channel();
            tokio::spawn(deliver_job(hooks.clone(), client.clone(), change.job.clone(), rx));
            let _ = tx.send(e.0);
            h.queue = Some(tx);
        }
    }
}

/// One job's deliveries, in order; ends when none is waiting.
async fn deliver_job(hooks: Webhooks, client: reqwest::Client, job: String, mut rx: UnboundedReceiver<Pending>) {
    loop {
        let p = match rx.try_recv() {
            Ok(p) => p,
            Err(TryRecvError::Empty) => {
                let mut jobs = hooks.jobs();
                match rx.try_recv() {
                    Ok(p) => p,
                    Err(_) => {
                        if jobs.get(&job).is_some_and(|h| h.deleted) {
                            jobs.remove(&job);
                        } else if let Some(h) = jobs.get_mut(&job) {
                            h.queue = None;
                        }
                        return;
                    }
                }
            }
            Err(TryRecvError::Disconnected) => return,
        };
        let config = hooks.config();
        for (target, url) in &p.targets {
            let out = delivery::send(&client, url, &p.body, config.secret.as_deref(), (p.event, &p.delivery), config.allow_private).await;
            if let Some(e) = &out.error {
                tracing::warn!(job = %job, delivery = %p.delivery, "webhook to {} not delivered after {} attempt(s): {e}", url.host_str().unwrap_or(""), out.attempts);
            }
            let mut jobs = hooks.jobs();
            let h = jobs.entry(job.clone()).or_default();
            h.status.pending = h.status.pending.saturating_sub(1);
            if out.error.is_none() {
                h.status.delivered += 1;
            } else {
                h.status.failed += 1;
            }
            h.status.last = Some(WebhookDelivery {
                state: p.state,
                target: *target,
                at: now_unix(),
                attempts: out.attempts,
                status: out.status,
                error: out.error,
            });
        }
    }
}

/// 64 random bits in hex: the `X-Hemifarm-Delivery` header and the body's `delivery`.
fn delivery_id() -> String {
    let mut b = [0u8; 8];
    let _ = getrandom::fill(&mut b);
    hex::encode(b)
}

/// The body of one change. Every change is published once the scheduler holds the job (a
/// `queued` one by `Scheduler::add_job`), so its status is there (unless it was deleted since);
/// a deletion brings the job's last status with it.
fn body(sched: &Scheduler, change: &StateChange, (event, previous): (&str, Option<JobState>), delivery: &str) -> Vec<u8> {
    let st = change.deleted.as_deref().cloned().or_else(|| sched.job_status(&change.job));
    let v = json!({
        "event": event,
        "delivery": delivery,
        "id": change.job,
        "state": change.state,
        "previous": previous,
        "owner": st.as_ref().and_then(|s| s.owner.clone()),
        "time": change.at,
        "error": change.error,
        "progress": st.as_ref().map(|s| s.progress),
        "tiles": st.as_ref().map(|s| json!({"done": s.tiles.done, "total": s.tiles.total})),
        "frames": st.as_ref().map(|s| json!({"done": s.frames.done, "total": s.frames.total})),
    });
    serde_json::to_vec(&v).unwrap_or_default()
}
