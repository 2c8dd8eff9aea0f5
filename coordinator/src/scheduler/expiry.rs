//! Lease expiry: a lease with no progress for the lease timeout is requeued and marked expired,
//! so whatever its worker delivers later is fenced. Called by the sweeper that `hemifarm serve`
//! runs every [`crate::lease::sweep_period`]; it is not a failure (a slow or partitioned worker
//! is not a broken one), which is why it lives apart from the failure policy.

use super::Scheduler;
use super::ready_key;
use crate::job::{TileState, now_unix};
use std::time::Instant;

impl Scheduler {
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
                self.metrics.lease_expiries.inc();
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
}

#[cfg(test)]
mod tests {
    use crate::scheduler::testkit::*;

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
        f.wait_done(&id);
        let s = f.status(&id);
        assert_eq!(s.attempts.leases_expired, 1);
        assert_eq!(s.attempts.results_fenced, 1);
        assert_eq!(s.attempts.retries, 0, "an expiry is not a failure");
        assert!(f.farm.store.result_path(&id).exists());
    }
}
