//! Dispatch: handing queued tiles to sessions with free slots, highest priority first and by
//! fair share within a priority ([`super::fairshare`]), skipping jobs the worker is barred
//! from or that are at their `max_workers`, paused and waiting jobs, and draining workers
//! (`scheduler/control.rs`). Every operation that frees a slot or queues a tile ends by
//! calling [`Scheduler::dispatch`]; it is the one place a lease (and its attempt id, the
//! fencing token) is created, so the lease invariants live in one function.

use super::{Scheduler, State, fairshare, msg};
use crate::job::{JobState, TileState, now_unix};
use crate::lease::Lease;
use hemifarm_proto::v1::{Assignment, coordinator_message};
use std::time::Instant;

impl Scheduler {
    /// Hands queued tiles to sessions with free slots until one or the other runs out.
    pub(super) fn dispatch(&self, st: &mut State) {
        let mut stuck = Vec::new();
        let now = Instant::now();
        let mut usage = fairshare::Usage::default();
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
            let w_key = w.key.clone();
            if st.drained.contains(&worker_id) {
                // Draining: it finishes its leases, takes no new ones (undrain frees it again).
                continue;
            }
            if Scheduler::on_trial(st, session) {
                // Slow start: a new credential's sessions share one lease (`trust.rs`).
                stuck.push(session);
                continue;
            }
            // The first job in service order this worker is not barred from; a paused job
            // leaves service order until it is resumed, a waiting one until it is released.
            let mut chosen = None;
            let mut exhausted = Vec::new();
            for key in st.ready.iter() {
                let job = &st.jobs[&key.2];
                if matches!(job.state, JobState::Paused | JobState::Waiting) {
                    exhausted.push(key.clone());
                    continue;
                }
                if fairshare::servable(st, job, session, &w_key, now) {
                    chosen = Some(key.clone());
                    break;
                }
            }
            for k in exhausted.drain(..) {
                st.ready.remove(&k);
            }
            let Some(key) = chosen else {
                stuck.push(session);
                continue;
            };
            // Within that priority, the owner and job furthest below their share.
            let key = fairshare::pick(st, &mut usage, key, session, &w_key, now);
            let job = st.jobs.get_mut(&key.2).unwrap();
            let picked = super::verify::pick(&st.verify, job, &worker_id, &w_key, self.order());
            if job.queue.is_empty() {
                exhausted.push(key.clone());
            }
            for k in exhausted {
                st.ready.remove(&k);
            }
            let attempt = super::trust::new_attempt(st);
            let deadline = now + st.trust.max_lease(st.slowest.get(&key.2).copied());
            let job = st.jobs.get_mut(&key.2).unwrap();
            let Some(idx) = picked else {
                // Only stale entries were left; the worker tries the next job.
                st.free.push_front(session);
                st.workers.get_mut(&session).unwrap().in_free = true;
                continue;
            };
            let tile = &mut job.tiles[idx as usize];
            if st.leases.get(&tile.attempt).is_some_and(|l| l.lost) {
                // The previous lease's stream is gone and this one supersedes it. (An expired
                // lease stays: it still holds its worker's slot until that worker answers.)
                st.leases.remove(&tile.attempt);
            }
            tile.state = TileState::Leased;
            tile.attempt = attempt;
            job.running += 1;
            usage.leased(job);
            if job.state == JobState::Queued {
                job.state = JobState::Running;
                let t = now_unix();
                job.started_at = Some(t);
                self.store.set_job_state(&job.id, JobState::Running, Some(t), None, None);
            }
            let item = job.plan.items[idx as usize];
            let rect = item.rect;
            let a = Assignment {
                attempt_id: attempt,
                job_id: job.id.clone(),
                tile_index: idx,
                scene_hash: job.scene_hash.clone(),
                settings_json: job.settings_json.to_string(),
                rect: Some(rect.into()),
                frame: job.plan.frames[item.slot as usize],
                pass: item.pass,
            };
            st.leases.insert(
                attempt,
                Lease {
                    job_id: job.id.clone(),
                    tile: idx,
                    session,
                    worker_id: worker_id.clone(),
                    key: w_key.clone(),
                    started_unix: now_unix(),
                    leased_at: now,
                    deadline,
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
}

#[cfg(test)]
mod tests {
    use crate::scheduler::testkit::*;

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
}
