//! The tile scheduler: which worker renders which tile, and what happens when things fail.
//!
//! - Jobs are served by priority (higher first); within a priority owners share the slots by
//!   weight and an owner's jobs share its part ([`fairshare`]).
//! - Each tile goes out as a [`Lease`] under a fresh attempt id (64 random bits, so ids are
//!   neither reused across restarts nor guessable). Only the tile's latest attempt may deliver
//!   it, and only on the session that holds its lease ([`trust`]).
//! - A broken stream requeues its worker's tiles at once; a lease without progress for the
//!   lease timeout is requeued by [`Scheduler::expire_leases`]. Neither counts as a failure.
//! - A tile that fails on 3 distinct workers (or 6 times in all) fails the job with that
//!   error; a worker that fails a job twice (or whose leases of it run out twice) is kept off
//!   it for [`BAR_DURATION`]. "Distinct workers" are distinct credentials, never self-declared
//!   ids ([`crate::credentials`]); a result whose values are impossible ([`checks`]) is a failure.
//! - Accepted results go to the [`Store`]; only once durable are they acknowledged, counted
//!   done and, when the last one lands, stitched.
//!
//! One file per concern: [`session`] (streams opening and breaking), [`dispatch`] (tiles to
//! free slots), [`locality`] (which of a job's items a worker gets), [`results`] (fencing, durable-before-acked), [`failure`] (retries and bars),
//! [`expiry`] (stalled and overlong leases), [`trust`] (lease binding, per-credential caps, the
//! maximum lease), [`checks`] (a result's values), [`verify`] (spot re-renders by a second
//! credential, compared bit for bit, and the blocklist), [`lifecycle`] (cancel, delete), [`control`]
//! (pause, resume, requeue a frame, drain a worker), [`dependencies`] (`after`), [`tags`]
//! (`requires`), [`stitching`], [`waves`] (an open plan's next passes), [`priority`],
//! [`fairshare`] (owners' shares within a priority),
//! [`views`] (the API's typed statuses) and [`gauges`] (the `/metrics` snapshot). This file
//! holds the shared state and the constructor.
//!
//! All state sits behind one mutex: every operation is a few hash lookups, so one lock is
//! simpler than finer ones and fast enough (see docs/FARM_BENCHMARKS.md).

use crate::credentials::Credential;
use crate::job::{JobRt, JobState};
use crate::lease::Lease;
use crate::metrics::Metrics;
use crate::store::{AttemptRecord, Durable, Store};
use hemifarm_proto::v1::{CoordinatorMessage, coordinator_message};
use std::cmp::Reverse;
use std::collections::{BTreeSet, HashMap, HashSet, VecDeque};
use std::sync::atomic::AtomicU64;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;
use tokio::sync::mpsc::UnboundedSender;

mod checks;
mod control;
mod dependencies;
mod dispatch;
mod expiry;
mod failure;
mod fairshare;
mod gauges;
mod lifecycle;
mod locality;
mod priority;
#[cfg(test)]
mod proptest;
mod results;
mod session;
mod stitching;
mod tags;
#[cfg(test)]
mod testkit;
mod trust;
mod verify;
mod views;
mod waves;

pub use checks::PixelCheck;
pub use control::ControlError;
pub use dependencies::AfterError;
pub use failure::{BAR_AFTER, BAR_DURATION, MAX_DISTINCT_FAILURES, MAX_TILE_FAILURES};
pub use fairshare::{DEFAULT_WEIGHT, MAX_WEIGHT, Shares};
pub use gauges::Gauges;
pub use locality::{DEFAULT_FRAME_CHUNK, MAX_FRAME_CHUNK};
pub use session::WorkerInfo;
pub use stitching::FrameLookup;
pub use trust::{
    ConnectRefused, DEFAULT_MAX_LEASE_SECS, DEFAULT_MAX_SESSIONS_PER_CREDENTIAL, DEFAULT_MAX_SLOTS_PER_CREDENTIAL, LEASE_TIME_FACTOR,
    TrustLimits,
};
pub use views::WorkerStatus;

/// Results per slot that may wait for the store before the session gets no new tiles: deep
/// enough that commits group many tiles (one fsync each), shallow enough to bound memory.
pub const PERSIST_DEPTH: u32 = 4;

/// Why the scheduler refused a request about a job.
#[derive(Debug, thiserror::Error)]
pub enum SchedulerError {
    #[error("no job {0:?}")]
    NotFound(String),
    #[error("job {id} is already {state}")]
    AlreadyFinished { id: String, state: JobState },
}

struct WorkerRt {
    info: WorkerInfo,
    /// Who the worker is (its credential, not its hello).
    cred: Credential,
    /// What the failure policy and bars count this session under ([`Credential::key`]).
    key: String,
    tx: UnboundedSender<CoordinatorMessage>,
    busy: HashSet<u64>,
    /// Tiles the worker takes on top of its slots (its hello's `queued`): leased ahead so a
    /// slot starts its next tile without waiting a round trip.
    queued: u32,
    /// Results accepted from this session and not yet durable.
    persisting: u32,
    in_free: bool,
    connected_at: f64,
    tiles_done: u64,
    tiles_failed: u64,
    results_fenced: u64,
    leases_expired: u64,
}

impl WorkerRt {
    /// A slot is free when the session holds fewer tiles than its slots plus its queue and has at most
    /// [`PERSIST_DEPTH`] results per slot waiting for the store: the store's pace is the farm's pace, and
    /// a fast worker cannot pile up unpersisted tiles in memory.
    fn has_free_slot(&self) -> bool {
        (self.busy.len() as u32) < self.info.slots + self.queued && self.persisting < self.info.slots * PERSIST_DEPTH
    }
}

type ReadyKey = (Reverse<i64>, i64, String);

#[derive(Default)]
struct State {
    jobs: HashMap<String, JobRt>,
    /// Jobs with queued tiles, in service order.
    ready: BTreeSet<ReadyKey>,
    workers: HashMap<u64, WorkerRt>,
    /// Sessions with a free slot (each at most once, see `WorkerRt::in_free`).
    free: VecDeque<u64>,
    leases: HashMap<u64, Lease>,
    next_job_seq: i64,
    /// Sessions and slots by credential id.
    credentials: HashMap<String, trust::CredentialUse>,
    trust: TrustLimits,
    /// The slowest accepted tile of each job, lease to result (the maximum lease's measure).
    slowest: HashMap<String, Duration>,
    /// The result budget held by tiles on their way to the store, by attempt.
    budget_held: HashMap<u64, crate::inflight::Permit>,
    /// Worker ids being drained: they finish their leases and get no new ones (see [`control`]).
    drained: HashSet<String>,
    /// Credentials past slow start: a tile of theirs is durable ([`trust`]).
    proven: HashSet<String>,
    /// Tiles being verified by a second credential, and the blocklist ([`verify`]).
    verify: verify::Verify,
    /// Owners' weights within a priority (`serve --share`, see [`fairshare`]).
    shares: Shares,
}

pub struct Scheduler {
    state: Mutex<State>,
    store: Arc<Store>,
    pub lease_timeout: Duration,
    next_session: AtomicU64,
    /// Locality-aware dispatch (see [`locality`]); off only for the frame-major baseline.
    locality: std::sync::atomic::AtomicBool,
    /// Frame slots per chunk of locality-aware dispatch (`serve --frame-chunk`).
    frame_chunk: std::sync::atomic::AtomicU32,
    /// Called (on a fresh thread) to stitch a job whose last tile is durable.
    stitcher: Box<dyn Fn(Arc<Scheduler>, String) + Send + Sync>,
    /// Called (on a fresh thread) to decide the next waves of a job's open frames.
    waver: Box<dyn Fn(Arc<Scheduler>, String) + Send + Sync>,
    /// The farm's counters, bumped where the events happen.
    metrics: Arc<Metrics>,
    me: std::sync::Weak<Scheduler>,
}

fn msg(m: coordinator_message::Msg) -> CoordinatorMessage {
    CoordinatorMessage { msg: Some(m) }
}

fn ready_key(j: &JobRt) -> ReadyKey {
    (Reverse(j.priority), j.seq, j.id.clone())
}
impl Scheduler {
    /// The scheduler over the store's jobs; `durable` is the store's report channel.
    pub fn new(
        store: Arc<Store>,
        jobs: Vec<JobRt>,
        durable: std::sync::mpsc::Receiver<Vec<Durable>>,
        lease_timeout: Duration,
        stitcher: Box<dyn Fn(Arc<Scheduler>, String) + Send + Sync>,
        waver: Box<dyn Fn(Arc<Scheduler>, String) + Send + Sync>,
        metrics: Arc<Metrics>,
    ) -> Arc<Scheduler> {
        let mut st = State::default();
        for j in jobs {
            st.next_job_seq = st.next_job_seq.max(j.seq + 1);
            if !j.state.is_terminal() && !j.queue.is_empty() {
                st.ready.insert(ready_key(&j));
            }
            st.jobs.insert(j.id.clone(), j);
        }
        let sched = Arc::new_cyclic(|me| Scheduler {
            state: Mutex::new(st),
            store,
            lease_timeout,
            next_session: AtomicU64::new(1),
            locality: std::sync::atomic::AtomicBool::new(true),
            frame_chunk: std::sync::atomic::AtomicU32::new(locality::DEFAULT_FRAME_CHUNK),
            stitcher,
            waver,
            metrics,
            me: me.clone(),
        });
        let s = sched.clone();
        std::thread::Builder::new()
            .name("durable-acks".into())
            .spawn(move || {
                while let Ok(batch) = durable.recv() {
                    s.on_durable(batch);
                }
            })
            .expect("cannot start the durable-acks thread");
        // What each unfinished job with an `after` waits for now (see [`dependencies`]).
        {
            let mut st = sched.lock();
            let ids: Vec<String> = st.jobs.values().filter(|j| !j.constraints.after.is_empty()).map(|j| j.id.clone()).collect();
            for id in ids {
                sched.resolve_waiting(&mut st, &id);
            }
            tags::refresh_unservable(&mut st);
        }
        // Frames whose tiles were all durable when the last coordinator stopped (written again:
        // the same tiles give the same bits, and a frame cut off mid-write is replaced).
        let finished: Vec<String> = {
            let st = sched.lock();
            st.jobs.values().filter(|j| !j.state.is_terminal() && !j.frames_to_stitch().is_empty()).map(|j| j.id.clone()).collect()
        };
        for id in finished {
            sched.start_stitch(&id);
        }
        // Open frames whose last planned pass was durable: their next wave is decided again
        // (the same rule on the same tiles; a wave committed before the stop was replayed).
        let deciding: Vec<String> = {
            let st = sched.lock();
            st.jobs.values().filter(|j| !j.state.is_terminal() && !j.frames_to_decide().is_empty()).map(|j| j.id.clone()).collect()
        };
        for id in deciding {
            sched.start_waves(&id);
        }
        sched
    }
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while holding the lock must not take the whole farm down with poisoning:
        // the state is updated in small steps that stay consistent.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
    /// Sets the owners' weights (`serve --share`); the next freed slots follow them.
    pub fn set_shares(&self, shares: Shares) {
        self.lock().shares = shares;
    }
    pub fn next_job_seq(&self) -> i64 {
        let mut st = self.lock();
        let s = st.next_job_seq;
        st.next_job_seq += 1;
        s
    }
    /// Adds a (stored) job and starts handing out its tiles. Its first state (`queued`) is
    /// published here, once the scheduler holds it and before `resolve_waiting` may make it
    /// `waiting`: the webhooks find its status at once.
    pub fn add_job(&self, job: JobRt) {
        let mut st = self.lock();
        if !job.queue.is_empty() {
            st.ready.insert(ready_key(&job));
        }
        let id = job.id.clone();
        let change = crate::store::StateChange { job: id.clone(), state: job.state, at: job.created_at, error: None, deleted: None };
        st.jobs.insert(id.clone(), job);
        self.store.publish_state(change);
        self.resolve_waiting(&mut st, &id);
        tags::refresh_unservable(&mut st);
        self.dispatch(&mut st);
    }
    fn record(&self, l: &Lease, attempt: u64, now: f64, outcome: &'static str, e: Option<String>) {
        self.store.record_attempt(AttemptRecord {
            id: attempt,
            job_id: l.job_id.clone(),
            idx: l.tile,
            worker_id: l.worker_id.clone(),
            started_at: l.started_unix,
            ended_at: now,
            outcome,
            error: e,
        });
    }
}
