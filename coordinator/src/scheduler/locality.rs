//! Locality: which queued work item of a job a worker gets next.
//!
//! A worker keeps each frame's scene and BVHs (a few frames at once, see
//! [`MAX_FRAME_CHUNK`]), so on a job of many frames the cheapest items for a worker are those
//! of the frames it holds. The job's frames are cut into chunks of `K` neighbouring frame slots
//! (`serve --frame-chunk K`). Each worker holds a place per job ([`Hold`]: the frame slot and
//! tile region — pass and tile position — of its last item) and is handed, in this order:
//!
//! 1. the same tile region in another frame of its chunk (the next frames first), while one
//!    is queued — so it sweeps a region across its `K` frames, then the next region;
//! 2. the first queued item of its chunk in a region no other worker holds there;
//! 3. the first item in queue order of a chunk no other worker holds — the chunks after the one
//!    it finished — so workers split the frames instead of all loading every frame;
//! 4. when every chunk with queued work is held: the queue's front (it shares that chunk,
//!    taking the regions nobody holds).
//!
//! With `K` = 1 this is per-frame locality: a worker stays on its frame, then takes the next
//! frame nobody holds. Only open sessions' places keep others away; a closed session's place
//! stays, so a worker that reconnects resumes its chunk (shared if someone took it meanwhile).
//! One-frame jobs, and [`Scheduler::set_locality`]`(false)` (the benchmark's frame-major
//! baseline), take the queue's front. The rule only chooses among queued items: every item is
//! still leased, fenced and requeued as any other, and its pixels depend only on its (frame,
//! pass, tile), whoever renders it in whatever order (docs/ARCHITECTURE.md invariant 1).
//! Which `K` to use is measured in docs/FARM_BENCHMARKS.md §3.

use super::{Scheduler, State};
use crate::job::{Hold, JobRt, TileState};
use std::sync::atomic::Ordering;

/// Frame slots per chunk unless `serve --frame-chunk` says otherwise (docs/FARM_BENCHMARKS.md §3).
pub const DEFAULT_FRAME_CHUNK: u32 = 1;
/// The largest chunk: a worker keeps this many scenes (one per posed frame); a chunk of more
/// frames than that would load every frame again for each region.
pub const MAX_FRAME_CHUNK: u32 = hemifarm_worker::service::SCENE_CACHE_ENTRIES as u32;

/// How a job's items are ordered for a worker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Order {
    /// The queue's front for everyone (the benchmark's baseline).
    FrameMajor,
    /// Chunks of this many frame slots (1: per-frame locality).
    Chunked(u32),
}

impl Scheduler {
    /// Locality-aware dispatch on (the default) or frame-major order (off).
    pub fn set_locality(&self, on: bool) {
        self.locality.store(on, Ordering::Relaxed);
    }

    /// Frame slots per chunk (`serve --frame-chunk`), clamped to 1..=[`MAX_FRAME_CHUNK`].
    pub fn set_frame_chunk(&self, k: u32) {
        self.frame_chunk.store(k.clamp(1, MAX_FRAME_CHUNK), Ordering::Relaxed);
    }

    pub(super) fn order(&self) -> Order {
        if self.locality.load(Ordering::Relaxed) { Order::Chunked(self.frame_chunk.load(Ordering::Relaxed)) } else { Order::FrameMajor }
    }

    /// `worker_id`'s session closed: unless it has another one open, its places stop keeping
    /// other workers away (they stay, for it to resume).
    pub(super) fn release_holds(st: &mut State, worker_id: &str) {
        if st.workers.values().any(|w| w.info.worker_id == worker_id) {
            return;
        }
        for job in st.jobs.values_mut() {
            if let Some(h) = job.affinity.get_mut(worker_id) {
                h.live = false;
            }
        }
    }
}

/// The tile region of item `idx`: (frame slot, pass, position in that pass's grid).
fn place(job: &JobRt, idx: u32) -> (u32, u32, u32) {
    let it = job.plan.items[idx as usize];
    (it.slot, it.pass, idx - job.plan.pass_ranges[it.slot as usize][it.pass as usize].start)
}

/// The next queued item of `job` for `worker`, removed from the queue.
pub(super) fn pick(job: &mut JobRt, worker: &str, order: Order) -> Option<u32> {
    // Stale entries (items no longer queued) at the front are dropped on the way.
    while let Some(&i) = job.queue.front() {
        if job.tiles[i as usize].state == TileState::Queued {
            break;
        }
        job.queue.pop_front();
    }
    let k = match order {
        Order::Chunked(k) if job.plan.frames.len() > 1 => k.max(1),
        _ => return job.queue.pop_front(),
    };
    let mine = job.affinity.get(worker).copied();
    let others: Vec<Hold> = job.affinity.iter().filter(|(w, h)| h.live && w.as_str() != worker).map(|(_, &h)| h).collect();
    let queued: &JobRt = job;
    let pos = mine
        .and_then(|m| same_region(queued, m, k))
        .or_else(|| {
            let mut free = None;
            for (pos, &i) in queued.queue.iter().enumerate() {
                if queued.tiles[i as usize].state != TileState::Queued {
                    continue;
                }
                let (slot, pass, at) = place(queued, i);
                let chunk = slot / k;
                if mine.is_some_and(|m| m.slot / k == chunk) {
                    if !others.iter().any(|h| h.slot / k == chunk && (h.pass, h.pos) == (pass, at)) {
                        return Some(pos);
                    }
                } else if free.is_none() && !others.iter().any(|h| h.slot / k == chunk) {
                    free = Some(pos);
                    if mine.is_none() {
                        break;
                    }
                }
            }
            free
        })
        .unwrap_or(0);
    let idx = job.queue.remove(pos)?;
    let (slot, pass, at) = place(job, idx);
    job.affinity.insert(worker.to_string(), Hold { slot, pass, pos: at, live: true });
    Some(idx)
}

/// Where in the queue the item of `m`'s region is in another frame of `m`'s chunk (the frames
/// after `m`'s first, then those before), if one is queued.
fn same_region(job: &JobRt, m: Hold, k: u32) -> Option<usize> {
    if k == 1 {
        return None;
    }
    let first = m.slot / k * k;
    let end = (first + k).min(job.plan.frames.len() as u32);
    (m.slot + 1..end).chain(first..m.slot).find_map(|slot| {
        let range = job.plan.pass_ranges[slot as usize].get(m.pass as usize)?;
        let idx = range.start + m.pos;
        if idx >= range.end || job.tiles[idx as usize].state != TileState::Queued {
            return None;
        }
        // Queued but not in the queue (held back by its pass) is not available.
        job.queue.iter().position(|&q| q == idx)
    })
}

#[cfg(test)]
mod tests {
    use crate::scheduler::testkit::*;
    use std::collections::HashSet;

    /// With locality each of two workers stays on its own frames; frame-major, both visit all.
    #[test]
    fn workers_split_the_frames_with_locality_and_share_them_without() {
        for (locality, max_frames_per_worker) in [(true, 3), (false, 6)] {
            let f = fixture("locality", Duration::from_secs(60));
            f.farm.sched.set_locality(locality);
            f.farm.sched.set_frame_chunk(1);
            let _id = f.frames_job(&[0, 1, 2, 3, 4, 5], 16);
            let (w1, mut rx1) = f.worker("w1");
            let (w2, mut rx2) = f.worker("w2");
            let mut seen = [HashSet::new(), HashSet::new()];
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

    /// The rectangle of an assignment, as a comparable tuple.
    fn rect(a: &Assignment) -> (u32, u32, u32, u32) {
        let r = a.rect.unwrap();
        (r.x, r.y, r.w, r.h)
    }

    /// Chunks of 3: a worker sweeps each tile region across its chunk's frames before the next
    /// region, the two workers take different chunks, and each stays inside its own.
    #[test]
    fn a_chunk_is_swept_region_by_region_across_its_frames() {
        let f = fixture("chunk", Duration::from_secs(60));
        f.farm.sched.set_frame_chunk(3);
        let id = f.frames_job(&[10, 11, 12, 13, 14, 15], 16);
        let (w1, mut rx1) = f.worker("w1");
        let (w2, mut rx2) = f.worker("w2");
        let mut got = [Vec::new(), Vec::new()];
        // 6 frames × 4 tiles: 12 items each.
        for _ in 0..12 {
            for (k, (w, rx)) in [(w1, &mut rx1), (w2, &mut rx2)].into_iter().enumerate() {
                let a = assignment(rx);
                got[k].push((a.frame.unwrap(), rect(&a)));
                f.farm.sched.on_result(w, result_for(&a));
            }
        }
        f.wait_done(&id);
        let chunks: Vec<HashSet<u32>> = got.iter().map(|g| g.iter().map(|(fr, _)| (fr - 10) / 3).collect()).collect();
        assert_eq!(chunks[0].len(), 1, "w1 left its chunk: {:?}", got[0]);
        assert_eq!(chunks[1].len(), 1, "w2 left its chunk: {:?}", got[1]);
        assert_ne!(chunks[0], chunks[1], "both workers on one chunk");
        for g in &got {
            // Region-major: the same rectangle three times (one per frame), then the next.
            for run in g.chunks(3) {
                let frames: HashSet<u32> = run.iter().map(|x| x.0).collect();
                assert_eq!(frames.len(), 3, "a region not swept across the chunk's 3 frames: {g:?}");
                assert!(run.iter().all(|x| x.1 == run[0].1), "a region changed mid-sweep: {g:?}");
            }
            let regions: HashSet<_> = g.iter().map(|x| x.1).collect();
            assert_eq!(regions.len(), 4, "{g:?}");
        }
    }

    /// A worker alone on a chunk job: with more chunks than workers it finishes its chunk
    /// before starting the next, and a second worker joining takes a chunk nobody holds.
    #[test]
    fn a_late_worker_takes_a_free_chunk_and_a_reconnecting_one_resumes_its_own() {
        let f = fixture("chunk-resume", Duration::from_secs(60));
        f.farm.sched.set_frame_chunk(2);
        let id = f.frames_job(&[0, 1, 2, 3, 4, 5], 16);
        let (w1, mut rx1) = f.worker("w1");
        let a = assignment(&mut rx1);
        assert_eq!(a.frame, Some(0));
        f.farm.sched.on_result(w1, result_for(&a));
        let b = assignment(&mut rx1);
        assert_eq!((b.frame, rect(&b)), (Some(1), rect(&a)), "the same region in the chunk's other frame");
        let (w2, mut rx2) = f.worker("w2");
        let c = assignment(&mut rx2);
        assert_eq!(c.frame, Some(2), "w2 takes the next chunk nobody holds");
        // w1's stream breaks while it renders b; b is requeued. While w1 is away its chunk is
        // free: w2 (done with c) still keeps to its own chunk first.
        f.farm.sched.disconnect(w1);
        f.farm.sched.on_result(w2, result_for(&c));
        let d = assignment(&mut rx2);
        assert_eq!((d.frame, rect(&d)), (Some(3), rect(&c)), "w2 sweeps its own chunk");
        // w1 comes back (a new session, the same worker id) and resumes its chunk.
        let (w1b, mut rx1b) = f.worker("w1");
        let e = assignment(&mut rx1b);
        assert_eq!((e.frame, rect(&e)), (Some(1), rect(&a)), "w1 resumes the requeued item of its region");
        // Drive to the end: every item exactly once.
        f.farm.sched.on_result(w2, result_for(&d));
        f.farm.sched.on_result(w1b, result_for(&e));
        let mut ws = [(w1b, rx1b), (w2, rx2)];
        let mut seen = HashSet::new();
        // 24 items: a, c, d and e (b again) are done.
        for _ in 0..20 {
            let (i, a) = any_assignment(&mut ws);
            assert!(seen.insert(a.tile_index), "item {} handed out twice", a.tile_index);
            f.farm.sched.on_result(ws[i].0, result_for(&a));
        }
        f.wait_done(&id);
    }
}
