//! Stitching hand-off: when every work item of a frame is durable the scheduler calls the
//! farm's stitcher (on its own thread, so the lock is not held while an EXR is written) and
//! records its answer; the job is done when every frame is written. One stitcher runs per job
//! at a time: it takes every frame ready when it starts, and when it answers the next ready
//! frames go out. Kept apart so the scheduler knows nothing about films or files: it only
//! hands out [`StitchInput`] and marks frames written and the job done or failed.

use super::Scheduler;
use crate::job::{JobRt, JobState, TileState, now_unix};
use crate::stitch::{FrameInput, StitchError, StitchInput, StitchTile, Stitched};
use std::path::PathBuf;

impl Scheduler {
    /// Starts the stitcher on the job's ready frames, unless it is already running.
    pub(super) fn start_stitch(&self, id: &str) {
        let Some(me) = self.me.upgrade() else {
            return;
        };
        {
            let mut st = self.lock();
            let Some(j) = st.jobs.get_mut(id) else {
                return;
            };
            if j.stitching || j.state.is_terminal() || j.frames_to_stitch().is_empty() {
                return;
            }
            j.stitching = true;
        }
        (self.stitcher)(me, id.to_string());
    }
    /// The stitcher's answer: the frames it wrote, or the error that fails the job.
    pub fn on_stitched(&self, id: &str, result: Result<Vec<Stitched>, StitchError>) {
        let mut again = false;
        {
            let mut st = self.lock();
            let Some(job) = st.jobs.get_mut(id) else {
                return;
            };
            job.stitching = false;
            for f in job.frames.iter_mut() {
                f.stitching = false;
            }
            if job.state.is_terminal() {
                return;
            }
            if let Err(StitchError::Damaged { tiles, .. }) = &result {
                // Never stitched: the damaged tiles are rendered again, then their frames
                // stitch anew.
                let why = result.as_ref().unwrap_err().to_string();
                let tiles = tiles.clone();
                return self.requeue_damaged(&mut st, id, &tiles, &why);
            }
            let now = now_unix();
            match result {
                Ok(written) => {
                    for s in written {
                        let f = &mut job.frames[s.slot as usize];
                        f.stitched = true;
                        f.estimated_relmse = s.estimated_relmse;
                    }
                    if job.frames.iter().all(|f| f.stitched) {
                        job.finished_at = Some(now);
                        job.state = JobState::Done;
                        tracing::info!(job = %id, "done");
                        self.store.set_job_state(id, JobState::Done, None, Some(now), None);
                        self.on_job_ended(&mut st, id, "is done");
                    } else {
                        again = !job.frames_to_stitch().is_empty();
                    }
                }
                Err(e) => {
                    job.finished_at = Some(now);
                    job.state = JobState::Failed;
                    job.error = Some(format!("stitching: {e}"));
                    self.store.set_job_state(id, JobState::Failed, None, Some(now), job.error.clone());
                    self.on_job_ended(&mut st, id, "failed");
                }
            }
        }
        if again {
            self.start_stitch(id);
        }
    }
    /// What the stitcher writes next: every frame whose items are all durable and that is not
    /// written yet (marked as being stitched).
    pub fn stitch_input(&self, id: &str) -> Option<StitchInput> {
        let mut st = self.lock();
        let j = st.jobs.get_mut(id)?;
        let slots = j.frames_to_stitch();
        for &s in &slots {
            j.frames[s].stitching = true;
        }
        Some(self.input_for(j, &slots))
    }
    /// A preview of frame slot `slot` (default: the first frame not written yet, else the
    /// last): its durable tiles so far.
    pub fn preview_input(&self, id: &str, slot: Option<usize>) -> Option<StitchInput> {
        let st = self.lock();
        let j = st.jobs.get(id)?;
        let slot = slot.unwrap_or_else(|| j.frames.iter().position(|f| !f.stitched).unwrap_or(j.frames.len() - 1));
        (slot < j.frames.len()).then(|| self.input_for(j, &[slot]))
    }
    /// Where frame slot `slot` of a job is written.
    pub fn frame_output(&self, j: &JobRt, slot: usize) -> PathBuf {
        match j.plan.frames[slot] {
            Some(f) if j.plan.frames.len() > 1 => self.store.frame_result_path(&j.id, f),
            _ => self.store.result_path(&j.id),
        }
    }
    fn input_for(&self, j: &JobRt, slots: &[usize]) -> StitchInput {
        let frames = slots
            .iter()
            .map(|&slot| {
                let tiles = j
                    .plan
                    .frame_items(slot)
                    .filter(|&i| j.tiles[i as usize].state == TileState::Done)
                    .map(|i| {
                        let (item, t) = (j.plan.items[i as usize], &j.tiles[i as usize]);
                        StitchTile { idx: i, pass: item.pass, rect: item.rect, offset: t.offset, len: t.len, crc: t.crc }
                    })
                    .collect();
                let total = j.plan.frame_len(slot);
                FrameInput { slot: slot as u32, frame: j.plan.frames[slot], tiles, total, out: self.frame_output(j, slot) }
            })
            .collect();
        StitchInput {
            width: j.width,
            height: j.height,
            method: j.settings.method,
            settings: j.settings.clone(),
            progressive: j.plan.progressive,
            frames,
            tiles_path: self.store.tiles_path(&j.id),
        }
    }
}

/// Frame `n` of a job, as the frame routes need it.
#[derive(Debug)]
pub enum FrameLookup {
    NoJob,
    /// The job does not render frame `n`; its frames, listed for the error.
    NotInJob(Vec<Option<u32>>),
    Found {
        slot: usize,
        /// Written to `out`.
        written: bool,
        /// The frame's state (queued, running, stitching, done).
        state: &'static str,
        out: PathBuf,
    },
}

impl Scheduler {
    /// Looks up frame number `frame` of job `id`.
    pub fn frame_lookup(&self, id: &str, frame: u32) -> FrameLookup {
        let st = self.lock();
        let Some(j) = st.jobs.get(id) else {
            return FrameLookup::NoJob;
        };
        let Some(slot) = j.plan.slot_of(frame) else {
            return FrameLookup::NotInJob(j.plan.frames.clone());
        };
        let f = &j.frames[slot];
        let state = if f.stitched {
            "done"
        } else if j.frame_complete(slot) {
            "stitching"
        } else if f.done > 0 {
            "running"
        } else {
            "queued"
        };
        FrameLookup::Found { slot, written: f.stitched, state, out: self.frame_output(j, slot) }
    }
    /// Every frame of job `id` with its file: (frame number, path), in the job's order.
    pub fn frame_outputs(&self, id: &str) -> Option<Vec<(Option<u32>, PathBuf)>> {
        let st = self.lock();
        let j = st.jobs.get(id)?;
        Some((0..j.frames.len()).map(|s| (j.plan.frames[s], self.frame_output(j, s))).collect())
    }
}
