//! The tile scheduler: which worker renders which tile, and what happens when things fail.
//!
//! - Jobs are served by priority (higher first), FIFO within a priority.
//! - Each tile goes out as a [`Lease`] under a fresh attempt id (epoch << 32 | counter, so ids
//!   are never reused across restarts). Only the tile's latest attempt may deliver it.
//! - A broken stream requeues its worker's tiles at once; a lease without progress for the
//!   lease timeout is requeued by [`Scheduler::expire_leases`]. Neither counts as a failure.
//! - A tile that fails on 3 distinct workers (or 6 times in all) fails the job with that
//!   error; a worker that fails a job twice is kept off it for [`BAR_DURATION`].
//! - Accepted results go to the [`Store`]; only once durable are they acknowledged, counted
//!   done and, when the last one lands, stitched.
//!
//! All state sits behind one mutex: every operation is a few hash lookups, so one lock is
//! simpler than finer ones and fast enough (see docs/FARM_BENCHMARKS.md).

use crate::job::{JobRt, JobState, JobStatus, TileRt, TileState, now_unix};
use crate::lease::Lease;
use crate::store::{AttemptRecord, Durable, Store, TileWrite};
use hemifarm_proto::v1::{Ack, Assignment, Cancel, CoordinatorMessage, TileResult, Welcome, coordinator_message};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;
use std::cmp::Reverse;
use std::collections::{BTreeSet, HashMap, HashSet, VecDeque};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::mpsc::UnboundedSender;
use hemifarm_render::stats::RenderStats;
use hemifarm_render::tile::channel_names;

mod gauges;
mod priority;
pub use gauges::Gauges;

/// Distinct workers a tile may fail on before its job fails.
pub const MAX_DISTINCT_FAILURES: usize = 3;
/// Failures of one tile in all (also from the same worker) before its job fails.
pub const MAX_TILE_FAILURES: u32 = 6;
/// Failures of one job on one worker before that worker is kept off the job.
pub const BAR_AFTER: u32 = 2;
pub const BAR_DURATION: Duration = Duration::from_secs(30);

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

/// One connected worker session: an element of `GET /v1/workers`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct WorkerStatus {
    /// The worker's own id (stable across its reconnects).
    pub id: String,
    /// This session's number (a reconnect opens a new one).
    pub session: u64,
    pub hostname: String,
    pub version: String,
    /// The worker's address as the coordinator sees it.
    pub peer: String,
    pub slots: u32,
    /// Slots rendering a tile now.
    pub busy: u64,
    /// Unix seconds.
    pub connected_at: f64,
    pub tiles_done: u64,
    pub tiles_failed: u64,
    pub results_fenced: u64,
    pub leases_expired: u64,
}

/// What a worker says about itself when its session opens.
#[derive(Clone, Debug)]
pub struct WorkerInfo {
    pub worker_id: String,
    pub hostname: String,
    pub version: String,
    pub slots: u32,
    pub peer: String,
}

struct WorkerRt {
    info: WorkerInfo,
    tx: UnboundedSender<CoordinatorMessage>,
    busy: HashSet<u64>,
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
    /// A slot is free when the session renders fewer tiles than it has slots and has at most
    /// [`PERSIST_DEPTH`] results per slot waiting for the store: the store's pace is the farm's pace, and
    /// a fast worker cannot pile up unpersisted tiles in memory.
    fn has_free_slot(&self) -> bool {
        (self.busy.len() as u32) < self.info.slots && self.persisting < self.info.slots * PERSIST_DEPTH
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
}

pub struct Scheduler {
    state: Mutex<State>,
    store: Arc<Store>,
    pub lease_timeout: Duration,
    epoch: u64,
    next_attempt: AtomicU64,
    next_session: AtomicU64,
    /// Called (on a fresh thread) to stitch a job whose last tile is durable.
    stitcher: Box<dyn Fn(Arc<Scheduler>, String) + Send + Sync>,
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
        epoch: u64,
        durable: std::sync::mpsc::Receiver<Vec<Durable>>,
        lease_timeout: Duration,
        stitcher: Box<dyn Fn(Arc<Scheduler>, String) + Send + Sync>,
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
            epoch,
            next_attempt: AtomicU64::new(1),
            next_session: AtomicU64::new(1),
            stitcher,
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
        // Jobs whose tiles were all durable when the last coordinator stopped.
        let finished: Vec<String> = {
            let st = sched.lock();
            st.jobs.values().filter(|j| !j.state.is_terminal() && j.done == j.total()).map(|j| j.id.clone()).collect()
        };
        for id in finished {
            sched.start_stitch(&id);
        }
        sched
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while holding the lock must not take the whole farm down with poisoning:
        // the state is updated in small steps that stay consistent.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn new_attempt(&self) -> u64 {
        (self.epoch << 32) | self.next_attempt.fetch_add(1, Ordering::Relaxed)
    }

    pub fn next_job_seq(&self) -> i64 {
        let mut st = self.lock();
        let s = st.next_job_seq;
        st.next_job_seq += 1;
        s
    }

    /// Adds a (stored) job and starts handing out its tiles.
    pub fn add_job(&self, job: JobRt) {
        let mut st = self.lock();
        if !job.queue.is_empty() {
            st.ready.insert(ready_key(&job));
        }
        st.jobs.insert(job.id.clone(), job);
        self.dispatch(&mut st);
    }

    // --- workers -------------------------------------------------------------------------

    /// Opens a worker session; `tx` carries everything the coordinator sends it. `unacked`
    /// are attempts whose finished tiles the worker is about to resend (it reconnected): those
    /// lost leases move to the new session, so the tiles are not leased to anyone else.
    pub fn connect(&self, info: WorkerInfo, tx: UnboundedSender<CoordinatorMessage>, unacked: &[u64]) -> u64 {
        let session = self.next_session.fetch_add(1, Ordering::Relaxed);
        let _ = tx.send(msg(coordinator_message::Msg::Welcome(Welcome {
            heartbeat_ms: crate::lease::heartbeat_period(self.lease_timeout).as_millis() as u32,
        })));
        tracing::info!(worker = %info.worker_id, session, slots = info.slots, peer = %info.peer, "worker connected");
        let mut st = self.lock();
        st.workers.insert(
            session,
            WorkerRt {
                info,
                tx,
                busy: HashSet::new(),
                persisting: 0,
                in_free: true,
                connected_at: now_unix(),
                tiles_done: 0,
                tiles_failed: 0,
                results_fenced: 0,
                leases_expired: 0,
            },
        );
        let st_ref = &mut *st;
        for &attempt in unacked.iter().take(1024) {
            let Some(lease) = st_ref.leases.get_mut(&attempt) else {
                continue;
            };
            let Some(job) = st_ref.jobs.get_mut(&lease.job_id) else {
                continue;
            };
            let tile = &mut job.tiles[lease.tile as usize];
            let same_worker = st_ref.workers.get(&session).is_some_and(|w| w.info.worker_id == lease.worker_id);
            if lease.lost && same_worker && tile.attempt == attempt && tile.state == TileState::Queued && !job.state.is_terminal() {
                lease.lost = false;
                lease.session = session;
                lease.last_progress = Instant::now();
                tile.state = TileState::Leased;
                job.running += 1;
                if let Some(w) = st_ref.workers.get_mut(&session) {
                    w.busy.insert(attempt);
                }
            }
        }
        if let Some(w) = st.workers.get_mut(&session) {
            w.in_free = w.has_free_slot();
            if w.in_free {
                st.free.push_back(session);
            }
        }
        self.dispatch(&mut st);
        session
    }

    /// The session's stream ended: its live leases are requeued now (not a failure).
    pub fn disconnect(&self, session: u64) {
        let mut st = self.lock();
        let Some(w) = st.workers.remove(&session) else {
            return;
        };
        tracing::info!(worker = %w.info.worker_id, session, busy = w.busy.len(), "worker disconnected");
        let now = now_unix();
        for attempt in w.busy {
            let Some(lease) = st.leases.get_mut(&attempt) else {
                continue;
            };
            if !lease.is_live() {
                st.leases.remove(&attempt);
                continue;
            }
            lease.lost = true;
            let lease = lease.clone();
            let st = &mut *st;
            if let Some(job) = st.jobs.get_mut(&lease.job_id) {
                let tile = &mut job.tiles[lease.tile as usize];
                if tile.attempt == attempt && tile.state == TileState::Leased {
                    tile.state = TileState::Queued;
                    job.running -= 1;
                    job.leases_lost += 1;
                    crate::metrics::Counters::bump(&crate::metrics::COUNTERS.leases_lost);
                    job.queue.push_front(lease.tile);
                    if !job.state.is_terminal() {
                        st.ready.insert(ready_key(job));
                    }
                }
            }
            self.record(&lease, attempt, now, "lost", None);
        }
        self.dispatch(&mut st);
    }

    pub fn on_progress(&self, session: u64, attempt: u64) {
        let mut st = self.lock();
        if let Some(l) = st.leases.get_mut(&attempt) {
            if l.session == session {
                l.last_progress = Instant::now();
            }
        }
    }

    fn free_slot(&self, st: &mut State, session: u64, attempt: u64) {
        if let Some(w) = st.workers.get_mut(&session) {
            if w.busy.remove(&attempt) && !w.in_free && w.has_free_slot() {
                w.in_free = true;
                st.free.push_back(session);
            }
        }
    }

    fn send(&self, st: &State, session: u64, m: CoordinatorMessage) {
        if let Some(w) = st.workers.get(&session) {
            let _ = w.tx.send(m);
        }
    }

    fn fence(&self, st: &mut State, session: u64, attempt: u64, job_id: &str, reason: &str) {
        if let Some(job) = st.jobs.get_mut(job_id) {
            job.results_fenced += 1;
        }
        crate::metrics::Counters::bump(&crate::metrics::COUNTERS.results_fenced);
        if let Some(w) = st.workers.get_mut(&session) {
            w.results_fenced += 1;
        }
        tracing::info!(attempt, job = %job_id, session, "result rejected: {reason}");
        self.send(
            st,
            session,
            msg(coordinator_message::Msg::Ack(Ack { attempt_id: attempt, accepted: false, reason: reason.to_string() })),
        );
    }

    /// A worker delivered a tile. Accepted only under the tile's latest attempt (fencing).
    pub fn on_result(&self, session: u64, r: TileResult) {
        let attempt = r.attempt_id;
        let mut st = self.lock();
        let lease = st.leases.remove(&attempt);
        if let Some(l) = &lease {
            self.free_slot(&mut st, l.session, attempt);
        }
        let Some(lease) = lease else {
            self.free_slot(&mut st, session, attempt);
            return self.fence(&mut st, session, attempt, &r.job_id, "unknown or finished attempt");
        };
        let now = now_unix();
        if lease.expired {
            self.record(&lease, attempt, now, "fenced", Some("lease expired".into()));
            return self.fence(&mut st, session, attempt, &lease.job_id, "lease expired");
        }
        if lease.canceled {
            return self.fence(&mut st, session, attempt, &lease.job_id, "job canceled");
        }
        let Some(job) = st.jobs.get_mut(&lease.job_id) else {
            return self.fence(&mut st, session, attempt, &lease.job_id, "job deleted");
        };
        let idx = lease.tile as usize;
        let tile = &job.tiles[idx];
        let current = tile.attempt == attempt && matches!(tile.state, TileState::Leased | TileState::Queued) && !job.state.is_terminal();
        if !current {
            self.record(&lease, attempt, now, "fenced", Some("superseded".into()));
            return self.fence(&mut st, session, attempt, &lease.job_id, "superseded attempt");
        }
        // The result must be the tile it claims to be, in the job's channels.
        let rect = job.rects[idx];
        let want = channel_names(job.settings.method);
        let shape_ok = r.job_id == lease.job_id
            && r.tile_index == lease.tile
            && r.rect.is_some_and(|q| (q.x, q.y, q.w, q.h) == (rect.x, rect.y, rect.w, rect.h))
            && r.channels.len() == want.len()
            && r.channels.iter().zip(&want).all(|(a, b)| a == b)
            && r.pixels.len() == want.len() * rect.area() * 4;
        let stats: Option<RenderStats> = serde_json::from_str(&r.stats_json).ok();
        let (true, Some(stats)) = (shape_ok, stats) else {
            drop(st);
            return self.on_error(session, attempt, "the worker returned a tile of the wrong shape".into(), Some(lease));
        };
        let was_lost = tile.state == TileState::Queued;
        job.tiles[idx].state = TileState::Persisting;
        if was_lost {
            // A result resent after a reconnect, and nobody else took the tile meanwhile.
            job.running += 1;
        }
        // A successful attempt is recorded in its tile's row (attempt, worker), not in
        // `attempts`, which keeps the history of the ones that did not deliver.
        let _ = now;
        if let Some(w) = st.workers.get_mut(&session) {
            w.persisting += 1;
        }
        self.store.persist_tile(TileWrite {
            job_id: lease.job_id.clone(),
            idx: lease.tile,
            attempt,
            session,
            worker_id: lease.worker_id.clone(),
            pixels: r.pixels,
            stats,
        });
        self.dispatch(&mut st);
    }

    /// The store made tiles durable: count them, acknowledge them, stitch finished jobs.
    fn on_durable(&self, batch: Vec<Durable>) {
        let mut st = self.lock();
        let mut to_stitch = Vec::new();
        for d in batch {
            let st = &mut *st;
            if let Some(w) = st.workers.get_mut(&d.session) {
                w.persisting = w.persisting.saturating_sub(1);
                if !w.in_free && w.has_free_slot() {
                    w.in_free = true;
                    st.free.push_back(d.session);
                }
            }
            let Some(job) = st.jobs.get_mut(&d.job_id) else {
                continue;
            };
            let tile = &mut job.tiles[d.idx as usize];
            if tile.state != TileState::Persisting || tile.attempt != d.attempt {
                continue;
            }
            job.running -= 1;
            if let Some(e) = d.error {
                tracing::error!(job = %d.job_id, tile = d.idx, worker = %d.worker_id, "cannot store tile: {e}");
                tile.state = TileState::Queued;
                job.queue.push_back(d.idx);
                if !job.state.is_terminal() {
                    st.ready.insert(ready_key(job));
                }
                if let Some(w) = st.workers.get(&d.session) {
                    let _ = w.tx.send(msg(coordinator_message::Msg::Ack(Ack {
                        attempt_id: d.attempt,
                        accepted: false,
                        reason: "the coordinator could not store the tile".into(),
                    })));
                }
                continue;
            }
            tile.state = TileState::Done;
            tile.offset = d.offset;
            tile.len = d.len;
            job.done += 1;
            job.stats.add(&d.stats);
            crate::metrics::COUNTERS.tile_completed(d.stats.rays.total());
            tracing::debug!(job = %d.job_id, tile = d.idx, attempt = d.attempt, worker = %d.worker_id, "tile stored");
            if job.done == job.total() && job.state == JobState::Running && !job.stitching {
                job.stitching = true;
                to_stitch.push(job.id.clone());
            }
            if let Some(w) = st.workers.get_mut(&d.session) {
                w.tiles_done += 1;
                let _ = w.tx.send(msg(coordinator_message::Msg::Ack(Ack { attempt_id: d.attempt, accepted: true, reason: String::new() })));
            }
        }
        self.dispatch(&mut st);
        drop(st);
        for id in to_stitch {
            self.start_stitch(&id);
        }
    }

    fn start_stitch(&self, id: &str) {
        if let Some(me) = self.me.upgrade() {
            {
                let mut st = self.lock();
                if let Some(j) = st.jobs.get_mut(id) {
                    j.stitching = true;
                }
            }
            (self.stitcher)(me, id.to_string());
        }
    }

    /// The stitcher's answer: the job is done, or failed with `error`.
    pub fn on_stitched(&self, id: &str, result: Result<(), crate::stitch::StitchError>) {
        let mut st = self.lock();
        let Some(job) = st.jobs.get_mut(id) else {
            return;
        };
        job.stitching = false;
        if job.state.is_terminal() {
            return;
        }
        let now = now_unix();
        job.finished_at = Some(now);
        match result {
            Ok(()) => {
                job.state = JobState::Done;
                tracing::info!(job = %id, "done");
                self.store.set_job_state(id, JobState::Done, None, Some(now), None);
            }
            Err(e) => {
                job.state = JobState::Failed;
                job.error = Some(format!("stitching: {e}"));
                self.store.set_job_state(id, JobState::Failed, None, Some(now), job.error.clone());
            }
        }
    }

    /// A worker could not render a tile. `known` is the lease when the caller already took it.
    pub fn on_error(&self, session: u64, attempt: u64, message: String, known: Option<Lease>) {
        let mut st = self.lock();
        let lease = match known {
            Some(l) => Some(l),
            None => {
                let l = st.leases.remove(&attempt);
                if let Some(l) = &l {
                    self.free_slot(&mut st, l.session, attempt);
                }
                l
            }
        };
        let Some(lease) = lease else {
            self.free_slot(&mut st, session, attempt);
            return self.dispatch(&mut st);
        };
        if !lease.is_live() {
            // A canceled tile reporting that it stopped, or a stale attempt: nothing to count.
            return self.dispatch(&mut st);
        }
        let now = now_unix();
        self.record(&lease, attempt, now, "failed", Some(message.clone()));
        if let Some(w) = st.workers.get_mut(&session) {
            w.tiles_failed += 1;
        }
        let st_ref = &mut *st;
        let Some(job) = st_ref.jobs.get_mut(&lease.job_id) else {
            return;
        };
        let tile: &mut TileRt = &mut job.tiles[lease.tile as usize];
        if tile.attempt != attempt || tile.state != TileState::Leased {
            return self.dispatch(&mut st);
        }
        tracing::warn!(job = %lease.job_id, tile = lease.tile, attempt, worker = %lease.worker_id, "tile failed: {message}");
        tile.state = TileState::Queued;
        if tile.failures == 0 {
            job.failed_tiles += 1;
        }
        tile.failures += 1;
        if !tile.failed_on.contains(&lease.worker_id) {
            tile.failed_on.push(lease.worker_id.clone());
        }
        tile.last_error = Some(message.clone());
        job.running -= 1;
        job.retries += 1;
        crate::metrics::Counters::bump(&crate::metrics::COUNTERS.tile_retries);
        if tile.failed_on.len() >= MAX_DISTINCT_FAILURES || tile.failures >= MAX_TILE_FAILURES {
            let e = format!("tile {} failed {} times on {} workers: {message}", lease.tile, tile.failures, tile.failed_on.len());
            let id = job.id.clone();
            self.finish(&mut st, &id, JobState::Failed, Some(e));
            return self.dispatch(&mut st);
        }
        let n = job.worker_failures.entry(lease.worker_id.clone()).or_insert(0);
        *n += 1;
        if *n >= BAR_AFTER {
            *n = 0;
            job.barred.insert(lease.worker_id.clone(), Instant::now() + BAR_DURATION);
        }
        job.queue.push_back(lease.tile);
        st_ref.ready.insert(ready_key(job));
        self.dispatch(&mut st);
    }

    /// Requeues every lease with no progress for the lease timeout. Returns how many.
    pub fn expire_leases(&self) -> usize {
        let mut st = self.lock();
        let now = Instant::now();
        let overdue: Vec<u64> = st.leases.iter().filter(|(_, l)| l.is_overdue(now, self.lease_timeout)).map(|(&a, _)| a).collect();
        let unix = now_unix();
        for &attempt in &overdue {
            let st = &mut *st;
            let lease = st.leases.get_mut(&attempt).unwrap();
            // The slot stays taken: the worker is presumably still (slowly) on it.
            lease.expired = true;
            let lease = lease.clone();
            tracing::warn!(job = %lease.job_id, tile = lease.tile, worker = %lease.worker_id, attempt, "lease expired");
            if let Some(w) = st.workers.get_mut(&lease.session) {
                w.leases_expired += 1;
            }
            if let Some(job) = st.jobs.get_mut(&lease.job_id) {
                job.leases_expired += 1;
                crate::metrics::Counters::bump(&crate::metrics::COUNTERS.lease_expiries);
                let tile = &mut job.tiles[lease.tile as usize];
                if tile.attempt == attempt && tile.state == TileState::Leased {
                    tile.state = TileState::Queued;
                    job.running -= 1;
                    job.queue.push_front(lease.tile);
                    if !job.state.is_terminal() {
                        st.ready.insert(ready_key(job));
                    }
                }
            }
            self.record(&lease, attempt, unix, "expired", None);
        }
        // Also the moment to retry workers whose bar on a job has run out.
        self.dispatch(&mut st);
        overdue.len()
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

    /// Hands queued tiles to sessions with free slots until one or the other runs out.
    fn dispatch(&self, st: &mut State) {
        let mut stuck = Vec::new();
        let now = Instant::now();
        while !st.ready.is_empty() {
            let Some(session) = st.free.pop_front() else {
                break;
            };
            let Some(w) = st.workers.get_mut(&session) else {
                continue;
            };
            w.in_free = false;
            if !w.has_free_slot() {
                continue;
            }
            let worker_id = w.info.worker_id.clone();
            // The first job in service order this worker is not barred from.
            let mut chosen = None;
            let mut exhausted = Vec::new();
            for key in st.ready.iter() {
                let job = &st.jobs[&key.2];
                if job.barred.get(&worker_id).is_some_and(|&t| now < t) {
                    continue;
                }
                chosen = Some(key.clone());
                break;
            }
            let Some(key) = chosen else {
                stuck.push(session);
                continue;
            };
            let job = st.jobs.get_mut(&key.2).unwrap();
            let mut picked = None;
            while let Some(i) = job.queue.pop_front() {
                if job.tiles[i as usize].state == TileState::Queued {
                    picked = Some(i);
                    break;
                }
            }
            if job.queue.is_empty() {
                exhausted.push(key.clone());
            }
            for k in exhausted {
                st.ready.remove(&k);
            }
            let job = st.jobs.get_mut(&key.2).unwrap();
            let Some(idx) = picked else {
                // Only stale entries were left; the worker tries the next job.
                st.free.push_front(session);
                st.workers.get_mut(&session).unwrap().in_free = true;
                continue;
            };
            let attempt = self.new_attempt();
            let tile = &mut job.tiles[idx as usize];
            if st.leases.get(&tile.attempt).is_some_and(|l| l.lost) {
                // The previous lease's stream is gone and this one supersedes it. (An expired
                // lease stays: it still holds its worker's slot until that worker answers.)
                st.leases.remove(&tile.attempt);
            }
            tile.state = TileState::Leased;
            tile.attempt = attempt;
            job.running += 1;
            if job.state == JobState::Queued {
                job.state = JobState::Running;
                let t = now_unix();
                job.started_at = Some(t);
                self.store.set_job_state(&job.id, JobState::Running, Some(t), None, None);
            }
            let rect = job.rects[idx as usize];
            let a = Assignment {
                attempt_id: attempt,
                job_id: job.id.clone(),
                tile_index: idx,
                scene_hash: job.scene_hash.clone(),
                settings_json: job.settings_json.to_string(),
                rect: Some(hemifarm_proto::v1::Rect { x: rect.x, y: rect.y, w: rect.w, h: rect.h }),
            };
            st.leases.insert(
                attempt,
                Lease {
                    job_id: job.id.clone(),
                    tile: idx,
                    session,
                    worker_id: worker_id.clone(),
                    started_unix: now_unix(),
                    last_progress: now,
                    expired: false,
                    lost: false,
                    canceled: false,
                },
            );
            let w = st.workers.get_mut(&session).unwrap();
            w.busy.insert(attempt);
            let _ = w.tx.send(msg(coordinator_message::Msg::Assignment(a)));
            if w.has_free_slot() {
                w.in_free = true;
                st.free.push_back(session);
            }
        }
        for s in stuck {
            if let Some(w) = st.workers.get_mut(&s) {
                w.in_free = true;
                st.free.push_back(s);
            }
        }
    }

    /// Ends a job (failed or canceled): its live leases are canceled on their workers.
    fn finish(&self, st: &mut State, id: &str, state: JobState, error: Option<String>) {
        let Some(job) = st.jobs.get_mut(id) else {
            return;
        };
        job.state = state;
        job.error = error.clone();
        let now = now_unix();
        job.finished_at = Some(now);
        let key = ready_key(job);
        st.ready.remove(&key);
        self.store.set_job_state(id, state, None, Some(now), error);
        let mut cancels = Vec::new();
        for (&attempt, l) in st.leases.iter_mut() {
            if l.job_id == id && l.is_live() {
                l.canceled = true;
                cancels.push((l.session, attempt));
            }
        }
        if let Some(job) = st.jobs.get_mut(id) {
            for t in job.tiles.iter_mut() {
                if t.state == TileState::Leased {
                    t.state = TileState::Queued;
                }
            }
            job.running = job.tiles.iter().filter(|t| t.state == TileState::Persisting).count();
        }
        for (session, attempt) in cancels {
            self.send(st, session, msg(coordinator_message::Msg::Cancel(Cancel { attempt_id: attempt })));
        }
    }

    // --- the API's view ---------------------------------------------------------------------

    pub fn job_status(&self, id: &str) -> Option<JobStatus> {
        let st = self.lock();
        st.jobs.get(id).map(|j| j.status(now_unix()))
    }

    pub fn job_state(&self, id: &str) -> Option<JobState> {
        self.lock().jobs.get(id).map(|j| j.state)
    }

    /// Every job, newest first.
    pub fn list_jobs(&self) -> Vec<JobStatus> {
        let st = self.lock();
        let now = now_unix();
        let mut v: Vec<&JobRt> = st.jobs.values().collect();
        v.sort_by_key(|j| Reverse(j.seq));
        v.into_iter().map(|j| j.status(now)).collect()
    }

    /// Every open worker session, oldest first.
    pub fn workers(&self) -> Vec<WorkerStatus> {
        let st = self.lock();
        let mut v: Vec<(&u64, &WorkerRt)> = st.workers.iter().collect();
        v.sort_by_key(|(s, _)| **s);
        v.into_iter()
            .map(|(&session, w)| WorkerStatus {
                id: w.info.worker_id.clone(),
                session,
                hostname: w.info.hostname.clone(),
                version: w.info.version.clone(),
                peer: w.info.peer.clone(),
                slots: w.info.slots,
                busy: w.busy.len() as u64,
                connected_at: w.connected_at,
                tiles_done: w.tiles_done,
                tiles_failed: w.tiles_failed,
                results_fenced: w.results_fenced,
                leases_expired: w.leases_expired,
            })
            .collect()
    }

    /// Cancels a job that is not finished and returns its status.
    pub fn cancel(&self, id: &str) -> Result<JobStatus, SchedulerError> {
        let mut st = self.lock();
        let state = st.jobs.get(id).ok_or_else(|| SchedulerError::NotFound(id.to_string()))?.state;
        if state.is_terminal() {
            return Err(SchedulerError::AlreadyFinished { id: id.to_string(), state });
        }
        self.finish(&mut st, id, JobState::Canceled, None);
        self.dispatch(&mut st);
        Ok(st.jobs[id].status(now_unix()))
    }

    /// Cancels (if needed) and forgets a job, its tiles and its files.
    pub fn delete(&self, id: &str) -> bool {
        let mut st = self.lock();
        let Some(state) = st.jobs.get(id).map(|j| j.state) else {
            return false;
        };
        if !state.is_terminal() {
            self.finish(&mut st, id, JobState::Canceled, None);
        }
        st.jobs.remove(id);
        self.store.delete_job(id);
        self.dispatch(&mut st);
        true
    }

    /// What stitching needs: (rects, done tiles' (index, offset, len), method) of a job.
    pub fn stitch_input(&self, id: &str) -> Option<crate::stitch::StitchInput> {
        let st = self.lock();
        let j = st.jobs.get(id)?;
        Some(crate::stitch::StitchInput {
            width: j.width,
            height: j.height,
            method: j.settings.method,
            rects: j.rects.clone(),
            tiles: j
                .tiles
                .iter()
                .enumerate()
                .filter(|(_, t)| t.state == TileState::Done)
                .map(|(i, t)| (i as u32, t.offset, t.len))
                .collect(),
            tiles_path: self.store.tiles_path(id),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::farm::{Farm, Limits, NewJob};
    use hemifarm_proto::v1::CoordinatorMessage;
    use tokio::sync::mpsc::UnboundedReceiver;

    struct Fixture {
        farm: Arc<Farm>,
        dir: std::path::PathBuf,
        rt: tokio::runtime::Runtime,
        hash: String,
    }

    impl Drop for Fixture {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }

    fn fixture(tag: &str, lease_timeout: Duration) -> Fixture {
        let dir = std::env::temp_dir().join(format!("hemifarm-sched-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let farm = Farm::open(&dir, lease_timeout, Limits::default(), None).unwrap();
        let scene = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/scenes/tiny.gltf")).unwrap();
        let hash = farm.store.put_scene(&scene).unwrap();
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        Fixture { farm, dir, rt, hash }
    }

    impl Fixture {
        /// A job of `size`×`size` pixels in 8×8 tiles.
        fn job(&self, priority: i64, size: u32) -> String {
            let settings = RenderSettings { width: Some(size), height: Some(size), spp: Some(1), ..Default::default() };
            self.rt
                .block_on(self.farm.create_job(NewJob {
                    scene_hash: self.hash.clone(),
                    triangles: 1,
                    warnings: vec![],
                    settings,
                    tile_size: 8,
                    priority,
                    width: size,
                    height: size,
                }))
                .unwrap()
        }

        fn worker(&self, name: &str) -> (u64, UnboundedReceiver<CoordinatorMessage>) {
            let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
            let info =
                WorkerInfo { worker_id: name.into(), hostname: "test".into(), version: "test".into(), slots: 1, peer: "test".into() };
            (self.farm.sched.connect(info, tx, &[]), rx)
        }

        fn status(&self, id: &str) -> JobStatus {
            self.farm.sched.job_status(id).unwrap()
        }
    }

    use hemifarm_render::RenderSettings;

    /// The next message matching `f`, waiting up to 5 s (acks come from the store's thread).
    fn next<T>(rx: &mut UnboundedReceiver<CoordinatorMessage>, mut f: impl FnMut(coordinator_message::Msg) -> Option<T>) -> T {
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(5) {
            match rx.try_recv() {
                Ok(CoordinatorMessage { msg: Some(m) }) => {
                    if let Some(v) = f(m) {
                        return v;
                    }
                }
                Ok(_) => {}
                Err(_) => std::thread::sleep(Duration::from_millis(2)),
            }
        }
        panic!("no such message within 5 s");
    }

    fn assignment(rx: &mut UnboundedReceiver<CoordinatorMessage>) -> Assignment {
        next(rx, |m| match m {
            coordinator_message::Msg::Assignment(a) => Some(a),
            _ => None,
        })
    }

    fn any_assignment(ws: &mut [(u64, UnboundedReceiver<CoordinatorMessage>)]) -> (usize, Assignment) {
        let t = Instant::now();
        loop {
            for (i, w) in ws.iter_mut().enumerate() {
                while let Ok(m) = w.1.try_recv() {
                    if let Some(coordinator_message::Msg::Assignment(a)) = m.msg {
                        return (i, a);
                    }
                }
            }
            assert!(t.elapsed() < Duration::from_secs(5), "nobody got the tile");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn ack(rx: &mut UnboundedReceiver<CoordinatorMessage>) -> Ack {
        next(rx, |m| match m {
            coordinator_message::Msg::Ack(a) => Some(a),
            _ => None,
        })
    }

    fn result_for(a: &Assignment) -> TileResult {
        let r = a.rect.unwrap();
        let names: Vec<String> = channel_names(hemifarm_render::settings::Method::Path).iter().map(|s| s.to_string()).collect();
        TileResult {
            attempt_id: a.attempt_id,
            job_id: a.job_id.clone(),
            tile_index: a.tile_index,
            rect: Some(r),
            pixels: vec![0; (r.w * r.h) as usize * names.len() * 4],
            channels: names,
            stats_json: serde_json::to_string(&RenderStats::default()).unwrap(),
            seconds: 0.0,
        }
    }

    #[test]
    fn higher_priority_first_then_fifo() {
        let f = fixture("prio", Duration::from_secs(60));
        let low = f.job(0, 8);
        let high1 = f.job(5, 8);
        let high2 = f.job(5, 8);
        let (w, mut rx) = f.worker("w");
        let mut order = Vec::new();
        for _ in 0..3 {
            let a = assignment(&mut rx);
            order.push(a.job_id.clone());
            f.farm.sched.on_result(w, result_for(&a));
        }
        assert_eq!(order, vec![high1, high2, low]);
    }

    #[test]
    fn a_stale_attempt_is_fenced_after_its_lease_expires() {
        let f = fixture("fence", Duration::from_millis(20));
        let id = f.job(0, 8);
        let (w1, mut rx1) = f.worker("w1");
        let a1 = assignment(&mut rx1);
        std::thread::sleep(Duration::from_millis(40));
        assert_eq!(f.farm.sched.expire_leases(), 1);
        let (w2, mut rx2) = f.worker("w2");
        let a2 = assignment(&mut rx2);
        assert_eq!((a2.job_id.as_str(), a2.tile_index), (id.as_str(), a1.tile_index));
        assert_ne!(a2.attempt_id, a1.attempt_id);
        // The first worker wakes up and delivers: refused.
        f.farm.sched.on_result(w1, result_for(&a1));
        let k = ack(&mut rx1);
        assert!(!k.accepted && k.attempt_id == a1.attempt_id, "{k:?}");
        // The current attempt is accepted once durable, and the job finishes.
        f.farm.sched.on_result(w2, result_for(&a2));
        assert!(ack(&mut rx2).accepted);
        let t = Instant::now();
        while f.status(&id).state != JobState::Done {
            assert!(t.elapsed() < Duration::from_secs(10), "{:?}", f.status(&id));
            std::thread::sleep(Duration::from_millis(5));
        }
        let s = f.status(&id);
        assert_eq!(s.attempts.leases_expired, 1);
        assert_eq!(s.attempts.results_fenced, 1);
        assert_eq!(s.attempts.retries, 0, "an expiry is not a failure");
        assert!(f.farm.store.result_path(&id).exists());
    }

    #[test]
    fn a_broken_stream_requeues_without_using_up_retries() {
        let f = fixture("lost", Duration::from_secs(60));
        let id = f.job(0, 8);
        let (w1, mut rx1) = f.worker("w1");
        let a1 = assignment(&mut rx1);
        f.farm.sched.disconnect(w1);
        let s = f.status(&id);
        assert_eq!((s.attempts.leases_lost, s.attempts.retries), (1, 0));
        assert_eq!(s.tiles.running, 0);
        let (_w2, mut rx2) = f.worker("w2");
        let a2 = assignment(&mut rx2);
        assert_eq!(a2.tile_index, a1.tile_index);
    }

    #[test]
    fn a_tile_failing_on_three_workers_fails_the_job_with_its_error() {
        let f = fixture("fail", Duration::from_secs(60));
        let id = f.job(0, 8);
        let mut workers: Vec<_> = ["w1", "w2", "w3"].iter().map(|n| f.worker(n)).collect();
        let mut seen = Vec::new();
        for _ in 0..3 {
            // Whoever holds the tile fails it.
            let (i, a) = any_assignment(&mut workers);
            seen.push(i);
            let session = workers[i].0;
            f.farm.sched.on_error(session, a.attempt_id, "material 3: boom".into(), None);
        }
        seen.sort();
        assert_eq!(seen, vec![0, 1, 2], "the retries went to distinct workers");
        let s = f.status(&id);
        assert_eq!(s.state, JobState::Failed, "{s:?}");
        let e = s.error.as_deref().unwrap();
        assert!(e.contains("3 workers") && e.contains("material 3: boom"), "{e}");
        assert_eq!(s.tiles.failed, 1);
        workers.clear();
    }

    #[test]
    fn a_result_resent_after_a_reconnect_is_used_not_rendered_again() {
        let f = fixture("resend", Duration::from_secs(60));
        let id = f.job(0, 8);
        let (w1, mut rx1) = f.worker("w1");
        let a1 = assignment(&mut rx1);
        // The stream breaks while w1 holds its finished tile; it reconnects (a new session),
        // says in its hello which result it is about to resend, and resends it.
        f.farm.sched.disconnect(w1);
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        let info = WorkerInfo { worker_id: "w1".into(), hostname: "t".into(), version: "t".into(), slots: 1, peer: "t".into() };
        let w1b = f.farm.sched.connect(info, tx, &[a1.attempt_id]);
        f.farm.sched.on_result(w1b, result_for(&a1));
        let k = ack(&mut rx);
        assert!(k.accepted && k.attempt_id == a1.attempt_id, "{k:?}");
        let t = Instant::now();
        while f.status(&id).state != JobState::Done {
            assert!(t.elapsed() < Duration::from_secs(10), "{:?}", f.status(&id));
            std::thread::sleep(Duration::from_millis(5));
        }
        // The tile was never leased again.
        assert!(!std::iter::from_fn(|| rx.try_recv().ok()).any(|m| matches!(m.msg, Some(coordinator_message::Msg::Assignment(_)))));
    }

    #[test]
    fn a_superseded_attempt_is_refused_even_from_the_same_worker() {
        let f = fixture("supersede", Duration::from_secs(60));
        let _id = f.job(0, 8);
        let (w1, mut rx1) = f.worker("w1");
        let a1 = assignment(&mut rx1);
        f.farm.sched.disconnect(w1);
        // Another worker takes the tile before w1 is back.
        let (_w2, mut rx2) = f.worker("w2");
        let a2 = assignment(&mut rx2);
        assert_ne!(a2.attempt_id, a1.attempt_id);
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        let info = WorkerInfo { worker_id: "w1".into(), hostname: "t".into(), version: "t".into(), slots: 1, peer: "t".into() };
        let w1b = f.farm.sched.connect(info, tx, &[a1.attempt_id]);
        f.farm.sched.on_result(w1b, result_for(&a1));
        assert!(!ack(&mut rx).accepted);
    }

    #[test]
    fn a_worker_that_keeps_failing_a_job_is_kept_off_it() {
        let f = fixture("bar", Duration::from_secs(60));
        let id = f.job(0, 16); // 4 tiles
        let (w1, mut rx1) = f.worker("w1");
        for _ in 0..BAR_AFTER {
            let a = assignment(&mut rx1);
            f.farm.sched.on_error(w1, a.attempt_id, "out of memory".into(), None);
        }
        // Barred: w1 is idle although tiles are queued; a healthy worker takes them.
        std::thread::sleep(Duration::from_millis(20));
        assert!(
            !std::iter::from_fn(|| rx1.try_recv().ok()).any(|m| matches!(m.msg, Some(coordinator_message::Msg::Assignment(_)))),
            "w1 got work on a job it keeps failing"
        );
        let (w2, mut rx2) = f.worker("w2");
        for _ in 0..4 {
            let a = assignment(&mut rx2);
            f.farm.sched.on_result(w2, result_for(&a));
        }
        let t = Instant::now();
        while f.status(&id).state != JobState::Done {
            assert!(t.elapsed() < Duration::from_secs(10), "{:?}", f.status(&id));
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(f.status(&id).attempts.retries, BAR_AFTER as u64);
    }
}
