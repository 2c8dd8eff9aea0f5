//! Lease expiry: a lease with no progress for the lease timeout, or past its maximum duration
//! (heartbeats or not, `trust`), is requeued and marked expired, so whatever its worker
//! delivers later is fenced. Called by the sweeper that `hemifarm serve` runs every
//! [`crate::lease::sweep_period`]; it is not a failure (a slow or partitioned worker is not a
//! broken one), which is why it lives apart from the failure policy, but it is a strike: a
//! worker whose leases of a job keep running out is kept off that job like one that fails it.

use super::Scheduler;
use super::ready_key;
use crate::job::{TileState, now_unix};
use crate::logsafe::Short;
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
            let why = if now >= lease.deadline { "past the maximum lease" } else { "no progress" };
            tracing::warn!(job = %lease.job_id, tile = lease.tile, worker = %Short(&lease.key), attempt, "lease expired: {why}");
            if let Some(w) = st.workers.get_mut(&lease.session) {
                w.leases_expired += 1;
            }
            if let Some(job) = st.jobs.get_mut(&lease.job_id) {
                job.leases_expired += 1;
                Scheduler::strike(job, &lease.key);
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

    #[test]
    fn a_lease_ends_at_its_maximum_even_with_heartbeats_and_repeat_offenders_are_kept_off() {
        let f = fixture("maxlease", Duration::from_secs(60));
        f.farm.sched.set_trust_limits(TrustLimits { max_lease_floor: Duration::from_millis(30), ..TrustLimits::default() });
        let id = f.job(0, 16); // 4 tiles
        let (w1, mut rx1) = f.worker("w1");
        for round in 0..BAR_AFTER {
            let a = assignment(&mut rx1);
            let t = Instant::now();
            while f.farm.sched.expire_leases() == 0 {
                // Heartbeats keep coming: only the maximum can end the lease.
                f.farm.sched.on_progress(w1, a.attempt_id);
                assert!(t.elapsed() < Duration::from_secs(5), "round {round}: the lease never ended");
                std::thread::sleep(Duration::from_millis(5));
            }
            assert!(t.elapsed() >= Duration::from_millis(30));
            // The worker still holds the slot; it answers late and is fenced.
            f.farm.sched.on_result(w1, result_for(&a));
            assert!(!ack(&mut rx1).accepted);
        }
        // Twice out of time: w1 is kept off the job, a healthy worker finishes it.
        std::thread::sleep(Duration::from_millis(20));
        assert!(!std::iter::from_fn(|| rx1.try_recv().ok()).any(|m| matches!(m.msg, Some(coordinator_message::Msg::Assignment(_)))));
        let (w2, mut rx2) = f.worker("w2");
        for _ in 0..4 {
            let a = assignment(&mut rx2);
            f.farm.sched.on_result(w2, result_for(&a));
        }
        f.wait_done(&id);
        assert_eq!(f.status(&id).attempts.leases_expired, BAR_AFTER as u64);
    }
}
