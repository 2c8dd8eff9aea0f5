//! Results and acknowledgements: a delivered tile is accepted only under its latest attempt
//! (fencing), checked for shape, handed to the store, and acknowledged to the worker only once
//! the store reports it durable ([`Scheduler::on_durable`]), which also starts a frame's
//! stitching or its next wave. Apart from dispatch and failure
//! because this is where the farm's "durable before acknowledged" rule is kept.
//!
//! Also what happens when stored bytes turn out bad: tiles that fail verification when
//! stitched are queued again ([`Scheduler::requeue_damaged`]), a result that fails it is
//! stitched again ([`Scheduler::result_damaged`]), and a tile the store cannot write (disk
//! full, I/O error) fails its job with the store's error.

use super::checks::{check_pixels, check_stats};
use super::verify::{Verdict, digest};
use super::{Scheduler, State, msg, ready_key};
use crate::inflight::Permit;
use crate::job::{Counted, JobState, TileState, now_unix};
use crate::logsafe::{Short, Throttle};
use crate::store::crash;
use crate::store::{Durable, TileWrite};
use hemifarm_proto::v1::{Ack, TileResult, coordinator_message};
use hemifarm_render::stats::RenderStats;
use hemifarm_render::tile::channel_names;
use std::time::Duration;

/// One line a second about fenced results (a flood of junk results costs counters, not log).
static FENCED_LOG: Throttle = Throttle::new(Duration::from_secs(1));

impl Scheduler {
    pub(super) fn fence(&self, st: &mut State, session: u64, attempt: u64, job_id: &str, reason: &str) {
        if let Some(job) = st.jobs.get_mut(job_id) {
            job.results_fenced += 1;
        }
        self.metrics.results_fenced.inc();
        if let Some(w) = st.workers.get_mut(&session) {
            w.results_fenced += 1;
        }
        if let Some(suppressed) = FENCED_LOG.allow() {
            tracing::info!(attempt, job = %Short(job_id), session, suppressed, "result rejected: {reason}");
        }
        self.send(
            st,
            session,
            msg(coordinator_message::Msg::Ack(Ack { attempt_id: attempt, accepted: false, reason: reason.to_string() })),
        );
        // The fenced attempt's slot is free now (it was kept while the worker was on it).
        self.dispatch(st);
    }
    /// A worker delivered a tile. Accepted only on the session holding its lease, under the
    /// tile's latest attempt (fencing), in the tile's shape and with possible values.
    pub fn on_result(&self, session: u64, r: TileResult) {
        self.on_result_held(session, r, None)
    }

    /// [`Scheduler::on_result`] for a result holding `permit`, its share of the farm's result
    /// budget ([`crate::inflight`]): kept until the tile is durable (the store holds its pixels
    /// until then), dropped at once if the result is refused.
    pub fn on_result_held(&self, session: u64, r: TileResult, permit: Option<Permit>) {
        self.on_result_inner(session, r, permit, false)
    }

    /// [`Scheduler::on_result_held`] for a result whose values were already checked as its
    /// chunks arrived (`crate::upload`'s `PixelCheck`, the same check as the whole tile's:
    /// `checks.rs` `chunks_are_checked_as_the_whole_is`): its pixels are not scanned again.
    pub fn on_checked_result(&self, session: u64, r: TileResult, permit: Option<Permit>) {
        self.on_result_inner(session, r, permit, true)
    }

    fn on_result_inner(&self, session: u64, r: TileResult, permit: Option<Permit>, values_checked: bool) {
        let attempt = r.attempt_id;
        let verified = {
            let mut st = self.lock();
            match st.leases.get(&attempt) {
                Some(l) if !Scheduler::holds(&st, session, l) => return self.refuse(&mut st, session, attempt, "a result", true),
                Some(l) => Scheduler::verifies(&st, &l.job_id, l.tile),
                None => false,
            }
        };
        // Outside the lock: a scan of every value (unless its chunks were checked on arrival), and the digest a
        // verified tile's renders are compared by.
        if let Some(area) = r.rect.filter(|_| !values_checked).map(|q| q.w as usize * q.h as usize) {
            if let Err(why) = check_pixels(&r.channels, &r.pixels, area) {
                return self.on_error(session, attempt, format!("result refused: {why}"), None);
            }
        }
        let pixels_digest = verified.then(|| digest(&r.pixels));
        let mut st = self.lock();
        if st.leases.get(&attempt).is_some_and(|l| !Scheduler::holds(&st, session, l)) {
            return self.refuse(&mut st, session, attempt, "a result", true);
        }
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
        let item = job.plan.items[idx];
        let rect = item.rect;
        let want = channel_names(job.settings.method);
        let shape_ok = r.job_id == lease.job_id
            && r.tile_index == lease.tile
            && r.pass == item.pass
            && r.frame == job.plan.frames[item.slot as usize]
            && r.rect.is_some_and(|q| (q.x, q.y, q.w, q.h) == (rect.x, rect.y, rect.w, rect.h))
            && r.channels.len() == want.len()
            && r.channels.iter().zip(&want).all(|(a, b)| a == b)
            && r.pixels.len() == want.len() * rect.area() * 4;
        let stats: Option<RenderStats> = serde_json::from_str(&r.stats_json).ok();
        let (true, Some(stats)) = (shape_ok, stats) else {
            drop(st);
            return self.on_error(session, attempt, "the worker returned a tile of the wrong shape".into(), Some(lease));
        };
        if let Err(why) = check_stats(&stats, r.seconds) {
            drop(st);
            return self.on_error(session, attempt, format!("result refused: {why}"), Some(lease));
        }
        // The maximum lease's measure: lease to accepted result, on this clock.
        let took = lease.leased_at.elapsed();
        let slowest = st.slowest.entry(lease.job_id.clone()).or_default();
        *slowest = (*slowest).max(took);
        if self.verify(&mut st, session, attempt, &lease, pixels_digest) == Verdict::Held {
            return self.dispatch(&mut st);
        }
        let Some(job) = st.jobs.get_mut(&lease.job_id) else {
            return;
        };
        let tile = &job.tiles[idx];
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
        if let Some(p) = permit {
            st.budget_held.insert(attempt, p);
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
    pub(super) fn on_durable(&self, batch: Vec<Durable>) {
        let mut st = self.lock();
        let (mut to_stitch, mut to_wave) = (Vec::new(), Vec::new());
        for d in batch {
            let st = &mut *st;
            st.budget_held.remove(&d.attempt);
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
                    // The data dir cannot take the job's tiles (disk full, I/O error): rendering
                    // on would waste every worker's time, so the job ends with the reason.
                    let error =
                        format!("cannot store tile {}: {e}; free space in the data dir (or fix the disk) and submit the job again", d.idx);
                    let id = d.job_id.clone();
                    self.finish(st, &id, JobState::Failed, Some(error));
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
            tile.crc = Some(d.crc);
            job.done += 1;
            job.stats.add(&d.stats);
            self.metrics.tile_completed(d.stats.rays.total());
            tracing::debug!(job = %d.job_id, tile = d.idx, attempt = d.attempt, worker = %d.worker_id, "tile stored");
            match job.count_frame_item(d.idx) {
                Counted::FrameComplete if job.state == JobState::Running => to_stitch.push(job.id.clone()),
                Counted::WaveComplete if job.state == JobState::Running => to_wave.push(job.id.clone()),
                _ => {}
            }
            Scheduler::prove(st, d.session);
            if let Some(w) = st.workers.get_mut(&d.session) {
                w.tiles_done += 1;
                let _ = w.tx.send(msg(coordinator_message::Msg::Ack(Ack { attempt_id: d.attempt, accepted: true, reason: String::new() })));
                crash::passed("ack", 1);
            }
        }
        self.dispatch(&mut st);
        drop(st);
        to_stitch.dedup();
        for id in to_stitch {
            self.start_stitch(&id);
        }
        to_wave.dedup();
        for id in to_wave {
            self.start_waves(&id);
        }
    }
}

impl Scheduler {
    /// Stored tiles of job `id` failed verification while stitching: they are queued to be
    /// rendered again (a finished job runs again until they are), never stitched.
    pub(super) fn requeue_damaged(&self, st: &mut State, id: &str, tiles: &[u32], why: &str) {
        tracing::warn!(job = %id, tiles = tiles.len(), "rendering damaged tiles again: {why}");
        self.requeue_done(st, id, tiles);
    }

    /// Durable `tiles` of job `id` are queued to be rendered again, their frames no longer
    /// complete nor written (a finished job runs again until they are).
    pub(super) fn requeue_done(&self, st: &mut State, id: &str, tiles: &[u32]) {
        let Some(job) = st.jobs.get_mut(id) else {
            return;
        };
        for &idx in tiles {
            let Some(t) = job.tiles.get_mut(idx as usize) else {
                continue;
            };
            if t.state == TileState::Done {
                t.state = TileState::Queued;
                t.crc = None;
                job.done -= 1;
                job.uncount_frame_item(idx);
                job.queue.push_back(idx);
            }
        }
        if job.state == JobState::Done {
            job.state = JobState::Running;
            job.finished_at = None;
            self.store.set_job_state(id, JobState::Running, None, None, None);
        }
        if !job.state.is_terminal() && !job.queue.is_empty() {
            st.ready.insert(ready_key(job));
        }
        self.dispatch(st);
    }

    /// Job `id`'s result file failed verification (`why`): the job runs again, stitching its
    /// result anew from its tiles (and rendering any that are damaged too). False if there is
    /// no such job or it is not done.
    pub fn result_damaged(&self, id: &str, why: &str) -> bool {
        {
            let mut st = self.lock();
            let Some(job) = st.jobs.get_mut(id) else {
                return false;
            };
            if job.state != JobState::Done {
                return false;
            }
            tracing::warn!(job = %id, "the stored result fails verification, stitching it again: {why}");
            // Every frame is stitched again from its tiles (same tiles, same bits).
            for f in job.frames.iter_mut() {
                f.stitched = false;
            }
            job.state = JobState::Running;
            job.finished_at = None;
            self.store.set_job_state(id, JobState::Running, None, None, None);
            if job.stitching {
                return true;
            }
        }
        self.start_stitch(id);
        true
    }
}

#[cfg(test)]
mod tests {
    use crate::scheduler::testkit::*;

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
        let info = WorkerInfo::in_process("w1".into());
        let w1b = f.farm.sched.connect(info, tx, &[a1.attempt_id]);
        f.farm.sched.on_result(w1b, result_for(&a1));
        assert!(!ack(&mut rx).accepted);
    }

    #[test]
    fn impossible_values_are_a_failed_attempt() {
        let f = fixture("values", Duration::from_secs(60));
        let id = f.job(0, 8);
        let (w, mut rx) = f.worker("w");
        let a = assignment(&mut rx);
        let mut nan = result_for(&a);
        let mut p = nan.pixels.to_vec();
        p[4..8].copy_from_slice(&f32::NAN.to_le_bytes());
        nan.pixels = p.into();
        f.farm.sched.on_result(w, nan);
        let a = assignment(&mut rx);
        let mut huge = result_for(&a);
        let mut stats = hemifarm_render::stats::RenderStats::default();
        stats.rays.camera = u64::MAX;
        huge.stats_json = serde_json::to_string(&stats).unwrap();
        f.farm.sched.on_result(w, huge);
        let s = f.status(&id);
        assert_eq!(s.attempts.retries, 2, "{s:?}");
        // Barred after two failures: a second worker delivers a good tile.
        let (w2, mut rx2) = f.worker("w2");
        let a = assignment(&mut rx2);
        f.farm.sched.on_result(w2, result_for(&a));
        f.wait_done(&id);
    }
}
