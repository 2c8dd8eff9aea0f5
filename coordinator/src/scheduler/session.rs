//! Worker sessions: a gRPC stream opening ([`Scheduler::connect`]), breaking
//! ([`Scheduler::disconnect`]) and reporting progress. A session is the unit of slots and of
//! lost leases: when its stream breaks, every tile it held is requeued at once (not counted as a
//! failure), and a reconnecting worker that still holds finished tiles gets those leases back
//! instead of the tiles being rendered twice. Kept apart from dispatch because it is the only
//! place a session's slots appear and disappear.

use super::trust::ConnectRefused;
use super::{Scheduler, State, WorkerRt, msg, ready_key};
use crate::credentials::Credential;
use crate::job::{TileState, now_unix};
use crate::logsafe::Short;
use hemifarm_proto::v1::{CoordinatorMessage, Welcome, coordinator_message};
use std::collections::HashSet;
use std::sync::atomic::Ordering;
use std::time::Instant;
use tokio::sync::mpsc::UnboundedSender;

/// What a worker says about itself when its session opens.
#[derive(Clone, Debug)]
pub struct WorkerInfo {
    pub worker_id: String,
    pub hostname: String,
    pub version: String,
    pub slots: u32,
    pub peer: String,
    /// What the node offers (its hello's `tags`, checked): see [`super::tags`].
    pub tags: Vec<String>,
}

impl WorkerInfo {
    /// A one-slot session inside this process (the benchmarks' workers): named `id`, no peer.
    pub fn in_process(id: String) -> WorkerInfo {
        WorkerInfo {
            worker_id: id,
            hostname: "bench".into(),
            version: "bench".into(),
            slots: 1,
            peer: "in-process".into(),
            tags: Vec::new(),
        }
    }
}

impl Scheduler {
    /// Opens a session of a worker inside this process (benchmarks, unit tests): its own
    /// credential per worker id, so the per-credential caps do not bind.
    pub fn connect(&self, info: WorkerInfo, tx: UnboundedSender<CoordinatorMessage>, unacked: &[u64]) -> u64 {
        let cred = Credential::in_process(&info.worker_id);
        self.connect_as(info, cred, tx, unacked).expect("an in-process worker within its caps")
    }

    /// Opens a session of a worker holding `cred`; `tx` carries everything the coordinator
    /// sends it. `unacked` are attempts whose finished tiles the worker is about to resend (it
    /// reconnected): those lost leases move to the new session, so the tiles are not leased to
    /// anyone else, if the session is the same worker under the same identity. Refused when
    /// the credential is at its caps (sessions, slots).
    pub fn connect_as(
        &self,
        info: WorkerInfo,
        cred: Credential,
        tx: UnboundedSender<CoordinatorMessage>,
        unacked: &[u64],
    ) -> Result<u64, ConnectRefused> {
        let mut st = self.lock();
        Scheduler::admit(&st, &cred, &cred.key(&info.worker_id), info.slots)?;
        let used = st.credentials.entry(cred.id.clone()).or_default();
        used.sessions += 1;
        used.slots += info.slots;
        let session = self.next_session.fetch_add(1, Ordering::Relaxed);
        let _ = tx.send(msg(coordinator_message::Msg::Welcome(Welcome {
            heartbeat_ms: crate::lease::heartbeat_period(self.lease_timeout).as_millis() as u32,
        })));
        let key = cred.key(&info.worker_id);
        tracing::info!(worker = %Short(&info.worker_id), credential = %cred.id, session, slots = info.slots, peer = %info.peer, "worker connected");
        st.workers.insert(
            session,
            WorkerRt {
                info,
                cred,
                key,
                tx,
                busy: HashSet::new(),
                queued: 0,
                persisting: 0,
                in_free: true,
                connected_at: now_unix(),
                tiles_done: 0,
                tiles_failed: 0,
                results_fenced: 0,
                leases_expired: 0,
            },
        );
        super::tags::refresh_unservable(&mut st);
        let st_ref = &mut *st;
        for &attempt in unacked.iter().take(1024) {
            let Some(lease) = st_ref.leases.get_mut(&attempt) else {
                continue;
            };
            let Some(job) = st_ref.jobs.get_mut(&lease.job_id) else {
                continue;
            };
            let tile = &mut job.tiles[lease.tile as usize];
            let same_worker = st_ref.workers.get(&session).is_some_and(|w| w.info.worker_id == lease.worker_id && w.key == lease.key);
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
        Ok(session)
    }
    /// The session takes `queued` tiles on top of its slots (at most one per slot): they wait
    /// in the worker, so a slot never waits a round trip between tiles.
    pub fn set_queued(&self, session: u64, queued: u32) {
        let mut st = self.lock();
        let st_ref = &mut *st;
        let Some(w) = st_ref.workers.get_mut(&session) else {
            return;
        };
        w.queued = queued.min(w.info.slots);
        if !w.in_free && w.has_free_slot() {
            w.in_free = true;
            st_ref.free.push_back(session);
        }
        self.dispatch(&mut st);
    }
    /// The session's stream ended: its live leases are requeued now (not a failure).
    pub fn disconnect(&self, session: u64) {
        let mut st = self.lock();
        self.end_session(&mut st, session);
    }

    /// Session `session` is over (its stream ended, or the farm ended it): its live leases are
    /// requeued, its credential's share given back, and its channel dropped, which ends the
    /// stream the coordinator sends on.
    pub(super) fn end_session(&self, st: &mut State, session: u64) {
        let Some(w) = st.workers.remove(&session) else {
            return;
        };
        super::tags::refresh_unservable(st);
        tracing::info!(worker = %Short(&w.info.worker_id), session, busy = w.busy.len(), "worker disconnected");
        if let Some(used) = st.credentials.get_mut(&w.cred.id) {
            used.sessions = used.sessions.saturating_sub(1);
            used.slots = used.slots.saturating_sub(w.info.slots);
            if used.trial_session == Some(session) {
                used.trial_session = None;
            }
            if used.sessions == 0 {
                st.credentials.remove(&w.cred.id);
            }
        }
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
                    self.metrics.leases_lost.inc();
                    job.queue.push_front(lease.tile);
                    if !job.state.is_terminal() {
                        st.ready.insert(ready_key(job));
                    }
                }
            }
            self.record(&lease, attempt, now, "lost", None);
        }
        Scheduler::release_holds(st, &w.info.worker_id);
        self.dispatch(st);
    }
    pub fn on_progress(&self, session: u64, attempt: u64) {
        let mut st = self.lock();
        if let Some(l) = st.leases.get_mut(&attempt) {
            if l.session == session {
                l.last_progress = Instant::now();
            }
        }
    }
    pub(super) fn free_slot(&self, st: &mut State, session: u64, attempt: u64) {
        if let Some(w) = st.workers.get_mut(&session) {
            if w.busy.remove(&attempt) && !w.in_free && w.has_free_slot() {
                w.in_free = true;
                st.free.push_back(session);
            }
        }
    }
    pub(super) fn send(&self, st: &State, session: u64, m: CoordinatorMessage) {
        if let Some(w) = st.workers.get(&session) {
            let _ = w.tx.send(m);
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::scheduler::testkit::*;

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
    fn a_result_resent_after_a_reconnect_is_used_not_rendered_again() {
        let f = fixture("resend", Duration::from_secs(60));
        let id = f.job(0, 8);
        let (w1, mut rx1) = f.worker("w1");
        let a1 = assignment(&mut rx1);
        // The stream breaks while w1 holds its finished tile; it reconnects (a new session),
        // says in its hello which result it is about to resend, and resends it.
        f.farm.sched.disconnect(w1);
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        let info = WorkerInfo::in_process("w1".into());
        let w1b = f.farm.sched.connect(info, tx, &[a1.attempt_id]);
        f.farm.sched.on_result(w1b, result_for(&a1));
        let k = ack(&mut rx);
        assert!(k.accepted && k.attempt_id == a1.attempt_id, "{k:?}");
        f.wait_done(&id);
        // The tile was never leased again.
        assert!(!std::iter::from_fn(|| rx.try_recv().ok()).any(|m| matches!(m.msg, Some(coordinator_message::Msg::Assignment(_)))));
    }
}
