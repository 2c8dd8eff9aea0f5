//! The failure policy: a worker reporting that it could not render a tile, or delivering one
//! whose shape or values are impossible. The tile is retried elsewhere; a tile that fails on
//! [`MAX_DISTINCT_FAILURES`] workers (or [`MAX_TILE_FAILURES`] times in all) fails its job with
//! the worker's message, and a worker that fails one job [`BAR_AFTER`] times is kept off that
//! job for [`BAR_DURATION`]. "A worker" is an identity (`Credential::key`): a credential, not
//! the id a hello declares, so reconnecting under new ids neither clears a bar nor counts as
//! more workers. Lost streams and expired leases are not failures and are handled in `session`
//! and `expiry`, but expiries count toward the bar ([`Scheduler::strike`]).

use super::{Scheduler, ready_key};
use crate::job::{JobState, TileRt, TileState, now_unix};
use crate::lease::Lease;
use crate::logsafe::Short;
use std::time::{Duration, Instant};

/// Distinct workers a tile may fail on before its job fails.
pub const MAX_DISTINCT_FAILURES: usize = 3;
/// Failures of one tile in all (also from the same worker) before its job fails.
pub const MAX_TILE_FAILURES: u32 = 6;
/// Failures of one job on one worker before that worker is kept off the job.
pub const BAR_AFTER: u32 = 2;
/// How long a worker that keeps failing a job is kept off it.
pub const BAR_DURATION: Duration = Duration::from_secs(30);

/// Characters of a worker's error message kept (logged, stored, shown in the job's status).
pub const MAX_ERROR_CHARS: usize = 512;

impl Scheduler {
    /// One strike against identity `key` on `job` (a failure or a lease that ran out): at
    /// [`BAR_AFTER`] strikes it is kept off the job for [`BAR_DURATION`].
    pub(super) fn strike(job: &mut crate::job::JobRt, key: &str) {
        let n = job.worker_failures.entry(key.to_string()).or_insert(0);
        *n += 1;
        if *n >= BAR_AFTER {
            *n = 0;
            tracing::warn!(job = %job.id, worker = %Short(key), "worker kept off the job for {BAR_DURATION:?}");
            job.barred.insert(key.to_string(), Instant::now() + BAR_DURATION);
        }
    }

    /// A worker could not render a tile. `known` is the lease when the caller already took it.
    /// The message is the worker's: it is escaped and cut before it is logged or stored.
    pub fn on_error(&self, session: u64, attempt: u64, message: String, known: Option<Lease>) {
        let message = crate::logsafe::short(&message, MAX_ERROR_CHARS);
        let mut st = self.lock();
        let lease = match known {
            Some(l) => Some(l),
            None => {
                if st.leases.get(&attempt).is_some_and(|l| !Scheduler::holds(&st, session, l)) {
                    return self.refuse(&mut st, session, attempt, "an error", false);
                }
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
        tracing::warn!(job = %lease.job_id, tile = lease.tile, attempt, worker = %Short(&lease.key), "tile failed: {message}");
        tile.state = TileState::Queued;
        if tile.failures == 0 {
            job.failed_tiles += 1;
        }
        tile.failures += 1;
        if !tile.failed_on.contains(&lease.key) {
            tile.failed_on.push(lease.key.clone());
        }
        tile.last_error = Some(message.clone());
        job.running -= 1;
        job.retries += 1;
        self.metrics.tile_retries.inc();
        if tile.failed_on.len() >= MAX_DISTINCT_FAILURES || tile.failures >= MAX_TILE_FAILURES {
            let e = format!("tile {} failed {} times on {} workers: {message}", lease.tile, tile.failures, tile.failed_on.len());
            let id = job.id.clone();
            self.finish(&mut st, &id, JobState::Failed, Some(e));
            return self.dispatch(&mut st);
        }
        Scheduler::strike(job, &lease.key);
        job.queue.push_back(lease.tile);
        st_ref.ready.insert(ready_key(job));
        self.dispatch(&mut st);
    }
}

#[cfg(test)]
mod tests {
    use crate::scheduler::testkit::*;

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
        f.wait_done(&id);
        assert_eq!(f.status(&id).attempts.retries, BAR_AFTER as u64);
    }

    #[test]
    fn new_worker_ids_under_one_credential_are_one_worker() {
        let f = fixture("ids", Duration::from_secs(60));
        let id = f.job(0, 8); // 1 tile
        let cred = Credential { id: "cred-bad".into(), shared: false };
        // The same credential reconnects under a new id each time and fails the tile.
        let mut fails = 0;
        for n in 0..3 {
            let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
            let info = WorkerInfo::in_process(format!("fake-{n}"));
            let s = f.farm.sched.connect_as(info, cred.clone(), tx, &[]).unwrap();
            std::thread::sleep(Duration::from_millis(5));
            if let Some(a) = std::iter::from_fn(|| rx.try_recv().ok()).find_map(|m| match m.msg {
                Some(coordinator_message::Msg::Assignment(a)) => Some(a),
                _ => None,
            }) {
                f.farm.sched.on_error(s, a.attempt_id, "NaN".into(), None);
                fails += 1;
            }
            f.farm.sched.disconnect(s);
        }
        // Barred after BAR_AFTER failures whatever the ids; the job is not failed.
        assert_eq!(fails, BAR_AFTER);
        assert_ne!(f.status(&id).state, JobState::Failed);
        let (w, mut rx) = f.worker("honest");
        let a = assignment(&mut rx);
        f.farm.sched.on_result(w, result_for(&a));
        f.wait_done(&id);
    }
}
