//! Waves hand-off: when an open frame's (`target_error`, `time_limit`) last planned pass is
//! durable, the scheduler calls the farm's waver (on its own thread: it reads tiles and
//! commits to the store) with the job's frames to decide, and applies its answer: the next
//! pass's tiles appended to the plan and queued, or the frame closed and stitched. One waver
//! runs per job at a time; frames that become ready meanwhile go out when it answers. Like
//! [`super::stitching`], the scheduler knows nothing of the rule: it hands out
//! [`WaveInput`] and applies [`Decided`].

use super::{Scheduler, ready_key};
use crate::job::{JobState, TileState, now_unix};
use crate::stitch::{StitchError, StitchTile};
use crate::waves::{Decided, WaveFrame, WaveInput};
use hemifarm_render::passes::PassRule;

impl Scheduler {
    /// Starts the waver on the job's frames to decide, unless it is already running.
    pub(super) fn start_waves(&self, id: &str) {
        let Some(me) = self.me.upgrade() else {
            return;
        };
        {
            let mut st = self.lock();
            let Some(j) = st.jobs.get_mut(id) else {
                return;
            };
            if j.waving || j.state.is_terminal() || j.frames_to_decide().is_empty() {
                return;
            }
            j.waving = true;
        }
        (self.waver)(me, id.to_string());
    }

    /// What the waver decides next: every open frame whose planned passes are all durable,
    /// with its accumulator (taken: it comes back in [`Decided`]) and the tiles it lacks.
    pub fn wave_input(&self, id: &str) -> Option<WaveInput> {
        let mut st = self.lock();
        let j = st.jobs.get_mut(id)?;
        let slots = j.frames_to_decide();
        let mut frames = Vec::with_capacity(slots.len());
        for s in slots {
            let passes = j.plan.passes(s);
            let f = &mut j.frames[s];
            let acc = f.acc.take();
            let acc_passes = if acc.is_some() { f.acc_passes } else { 0 };
            let tiles = j.plan.pass_ranges[s][acc_passes as usize..]
                .iter()
                .flat_map(|r| r.clone())
                .filter(|&i| j.tiles[i as usize].state == TileState::Done)
                .map(|i| {
                    let (item, t) = (j.plan.items[i as usize], &j.tiles[i as usize]);
                    StitchTile { idx: i, pass: item.pass, rect: item.rect, offset: t.offset, len: t.len, crc: t.crc }
                })
                .collect();
            frames.push(WaveFrame { slot: s as u32, passes, acc, acc_passes, tiles });
        }
        Some(WaveInput {
            width: j.width,
            height: j.height,
            tile: j.tile_size,
            method: j.settings.method,
            rule: PassRule::new(&j.settings),
            started_at: j.started_at.unwrap_or_else(now_unix),
            plan_len: j.plan.len() as u32,
            frames,
            tiles_path: self.store.tiles_path(&j.id),
        })
    }

    /// The waver's answer: each frame's next wave (already committed) or its end, or the
    /// error that fails the job.
    pub fn on_waves(&self, id: &str, result: Result<Vec<Decided>, StitchError>) {
        let (stitch, again) = {
            let mut st = self.lock();
            let st = &mut *st;
            let Some(job) = st.jobs.get_mut(id) else {
                return;
            };
            job.waving = false;
            if job.state.is_terminal() {
                return;
            }
            let decided = match result {
                Ok(d) => d,
                Err(StitchError::Damaged { tiles, path, first }) => {
                    // The frames' accumulators were dropped with the input: rebuilt next time.
                    let why = format!("{path}: {first}");
                    return self.requeue_damaged(st, id, &tiles, &why);
                }
                Err(e) => {
                    let error = Some(format!("deciding the next pass: {e}"));
                    self.finish(st, id, JobState::Failed, error);
                    return self.dispatch(st);
                }
            };
            for d in decided {
                let slot = d.slot as usize;
                let f = &mut job.frames[slot];
                f.estimated_relmse = d.estimated_relmse;
                match d.wave {
                    Some(w) => {
                        f.acc = Some(d.acc);
                        f.acc_passes = d.acc_passes;
                        if let Err(e) = job.append_wave(&w) {
                            let error = Some(format!("the plan does not take its next wave: {e}"));
                            self.finish(st, id, JobState::Failed, error);
                            return self.dispatch(st);
                        }
                        tracing::debug!(job = %id, slot, pass = w.pass, start = w.start, "wave queued");
                    }
                    None => {
                        std::sync::Arc::make_mut(&mut job.plan).close(slot);
                        tracing::debug!(job = %id, slot, passes = d.acc_passes, estimated_relmse = ?d.estimated_relmse, "frame finished");
                    }
                }
            }
            if !job.queue.is_empty() {
                st.ready.insert(ready_key(job));
            }
            let job = &st.jobs[id];
            let next = (!job.frames_to_stitch().is_empty(), !job.frames_to_decide().is_empty());
            self.dispatch(st);
            next
        };
        if stitch {
            self.start_stitch(id);
        }
        if again {
            self.start_waves(id);
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::scheduler::testkit::*;
    use hemifarm_render::RenderSettings;
    use hemifarm_render::passes::plan_pass_tiles;

    /// Renders every tile handed to `w` until the job is done (black tiles: their estimate
    /// is 0, so a `target_error` frame stops after its second pass).
    fn render_all(f: &Fixture, id: &str, w: u64, rx: &mut tokio::sync::mpsc::UnboundedReceiver<CoordinatorMessage>) -> Vec<u32> {
        let mut passes = Vec::new();
        while f.status(id).state != JobState::Done {
            let Ok(m) = rx.try_recv() else {
                std::thread::sleep(Duration::from_millis(2));
                continue;
            };
            if let Some(coordinator_message::Msg::Assignment(a)) = m.msg {
                passes.push(a.pass);
                f.farm.sched.on_result(w, result_for(&a));
            }
        }
        passes
    }

    #[test]
    fn a_target_error_job_grows_by_waves_in_pass_order_and_a_restart_replays_them() {
        let mut f = fixture("waves", Duration::from_secs(60));
        let id = f.job_with(0, 16, RenderSettings { target_error: Some(0.01), ..Default::default() });
        let grid = |p| plan_pass_tiles(16, 16, 8, p).len() as u64;
        let s = f.status(&id);
        assert_eq!((s.tiles.total, s.passes_done, s.frames.list[0].tiles_total), (grid(0), 0, grid(0)), "pass 0 alone is planned");
        let (w, mut rx) = f.worker("w1");
        // Pass 0, then wait for the wave of pass 1 to be appended (committed first).
        for _ in 0..grid(0) {
            let a = assignment(&mut rx);
            assert_eq!(a.pass, 0);
            f.farm.sched.on_result(w, result_for(&a));
        }
        let t = Instant::now();
        while f.status(&id).tiles.total != grid(0) + grid(1) {
            assert!(t.elapsed() < Duration::from_secs(5), "{:?}", f.status(&id));
            std::thread::sleep(Duration::from_millis(2));
        }
        let s = f.status(&id);
        assert_eq!(s.passes_done, 1);
        assert!(s.progress > 0.0 && s.progress < 1.0, "{s:?}");
        f.restart();
        let s = f.status(&id);
        assert_eq!((s.tiles.total, s.tiles.resumed), (grid(0) + grid(1), grid(0)), "the stored wave is replayed: {s:?}");
        let (w, mut rx) = f.worker("w2");
        let passes = render_all(&f, &id, w, &mut rx);
        assert_eq!(passes, vec![1; grid(1) as usize], "pass 1's tiles, once each");
        let s = f.status(&id);
        assert_eq!((s.passes_done, s.estimated_relmse, s.progress), (2, Some(0.0), 1.0), "stops at the target: {s:?}");
        assert_eq!(s.tiles.total, grid(0) + grid(1));
    }

    /// Frames advance by their own waves: each of three frames gets its pass 1 and stops,
    /// every frame's result written, whatever order two workers finish their tiles in.
    #[test]
    fn each_frame_of_a_job_grows_by_its_own_waves() {
        let f = fixture("waves-frames", Duration::from_secs(60));
        let id = f.frames_job_with(&[1, 2, 3], 16, RenderSettings { target_error: Some(0.01), ..Default::default() });
        let mut ws = [f.worker("w1"), f.worker("w2")];
        let mut seen = std::collections::HashMap::new();
        let t = Instant::now();
        while f.status(&id).state != JobState::Done {
            assert!(t.elapsed() < Duration::from_secs(10), "{:?}", f.status(&id));
            for (w, rx) in ws.iter_mut() {
                while let Ok(m) = rx.try_recv() {
                    if let Some(coordinator_message::Msg::Assignment(a)) = m.msg {
                        *seen.entry((a.frame, a.pass)).or_insert(0u64) += 1;
                        f.farm.sched.on_result(*w, result_for(&a));
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let s = f.status(&id);
        let grid = |p| plan_pass_tiles(16, 16, 8, p).len() as u64;
        for frame in [1, 2, 3] {
            assert_eq!((seen[&(Some(frame), 0)], seen[&(Some(frame), 1)]), (grid(0), grid(1)), "frame {frame}: {seen:?}");
        }
        assert_eq!(seen.len(), 6, "no pass 2 anywhere: {seen:?}");
        assert!(s.frames.list.iter().all(|fr| fr.passes_done == 2 && fr.tiles_total == grid(0) + grid(1)), "{s:?}");
        assert_eq!((s.frames.done, s.tiles.total), (3, 3 * (grid(0) + grid(1))));
    }

    #[test]
    fn a_time_limit_already_passed_stops_a_frame_after_its_first_pass() {
        let f = fixture("waves-time", Duration::from_secs(60));
        let id = f.job_with(0, 16, RenderSettings { time_limit: Some(1e-9), ..Default::default() });
        let (w, mut rx) = f.worker("w1");
        let passes = render_all(&f, &id, w, &mut rx);
        assert_eq!(passes, vec![0; plan_pass_tiles(16, 16, 8, 0).len()]);
        assert_eq!(f.status(&id).passes_done, 1);
    }
}
