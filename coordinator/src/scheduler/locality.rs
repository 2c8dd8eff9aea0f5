//! Locality: which queued work item of a job a worker gets next.
//!
//! A worker keeps each frame's scene and BVHs (a few frames at once), so on a job of many
//! frames the cheapest item for a worker is one of the frame it rendered last. Each worker
//! holds an affinity per job (the frame it works on); when that frame has no queued item left
//! it moves to the first frame in queue order — the next frames after the one it finished —
//! that no other worker holds, so workers split the frames between them instead of all
//! loading every frame (frame-major order). When every frame with queued work is held, it
//! shares the front one. One-frame jobs, and [`Scheduler::set_locality`]`(false)` (the
//! benchmark's frame-major baseline), take the queue's front.

use super::Scheduler;
use crate::job::{JobRt, TileState};
use std::sync::atomic::Ordering;

impl Scheduler {
    /// Locality-aware dispatch on (the default) or frame-major order (off).
    pub fn set_locality(&self, on: bool) {
        self.locality.store(on, Ordering::Relaxed);
    }
}

/// The next queued item of `job` for `worker`, removed from the queue.
pub(super) fn pick(job: &mut JobRt, worker: &str, locality: bool) -> Option<u32> {
    // Stale entries (items no longer queued) at the front are dropped on the way.
    while let Some(&i) = job.queue.front() {
        if job.tiles[i as usize].state == TileState::Queued {
            break;
        }
        job.queue.pop_front();
    }
    if !locality || job.plan.frames.len() <= 1 {
        return job.queue.pop_front();
    }
    let want = job.affinity.get(worker).copied();
    let held: Vec<u32> = job.affinity.iter().filter(|(w, _)| w.as_str() != worker).map(|(_, &s)| s).collect();
    let mut same = None;
    let mut free = None;
    for (pos, &i) in job.queue.iter().enumerate() {
        if job.tiles[i as usize].state != TileState::Queued {
            continue;
        }
        let slot = job.plan.items[i as usize].slot;
        if Some(slot) == want {
            same = Some(pos);
            break;
        }
        if free.is_none() && !held.contains(&slot) {
            free = Some(pos);
            if want.is_none() {
                break;
            }
        }
    }
    let pos = same.or(free).unwrap_or(0);
    let idx = job.queue.remove(pos)?;
    let slot = job.plan.items[idx as usize].slot;
    job.affinity.insert(worker.to_string(), slot);
    Some(idx)
}

#[cfg(test)]
mod tests {
    use crate::scheduler::testkit::*;

    /// With locality each of two workers stays on its own frames; frame-major, both visit all.
    #[test]
    fn workers_split_the_frames_with_locality_and_share_them_without() {
        for (locality, max_frames_per_worker) in [(true, 3), (false, 6)] {
            let f = fixture("locality", Duration::from_secs(60));
            f.farm.sched.set_locality(locality);
            let _id = f.frames_job(&[0, 1, 2, 3, 4, 5], 16);
            let (w1, mut rx1) = f.worker("w1");
            let (w2, mut rx2) = f.worker("w2");
            let mut seen = [std::collections::HashSet::new(), std::collections::HashSet::new()];
            for _ in 0..12 {
                for (k, (w, rx)) in [(w1, &mut rx1), (w2, &mut rx2)].into_iter().enumerate() {
                    let a = assignment(rx);
                    seen[k].insert(a.frame);
                    f.farm.sched.on_result(w, result_for(&a));
                }
            }
            for s in &seen {
                assert!(s.len() <= max_frames_per_worker, "locality {locality}: a worker visited frames {s:?}");
            }
            if !locality {
                assert_eq!(seen[0].len(), 6, "frame-major: both workers visit every frame");
            }
        }
    }
}
