//! Stitching hand-off: when a job's last tile is durable the scheduler calls the farm's stitcher
//! (on its own thread, so the lock is not held while an EXR is written) and records its answer.
//! Kept apart so the scheduler knows nothing about films or files: it only hands out
//! [`StitchInput`] and marks the job done or failed.

use super::Scheduler;
use crate::job::{JobState, TileState, now_unix};
use crate::stitch::{StitchError, StitchInput};

impl Scheduler {
    pub(super) fn start_stitch(&self, id: &str) {
        if let Some(me) = self.me.upgrade() {
            {
                let mut st = self.lock();
                if let Some(j) = st.jobs.get_mut(id) {
                    j.stitching = true;
                }
            }
            (self.stitcher)(me, id.to_string());
        }
    }
    /// The stitcher's answer: the job is done, or failed with `error`.
    pub fn on_stitched(&self, id: &str, result: Result<(), StitchError>) {
        let mut st = self.lock();
        let Some(job) = st.jobs.get_mut(id) else {
            return;
        };
        job.stitching = false;
        if job.state.is_terminal() {
            return;
        }
        let now = now_unix();
        job.finished_at = Some(now);
        match result {
            Ok(()) => {
                job.state = JobState::Done;
                tracing::info!(job = %id, "done");
                self.store.set_job_state(id, JobState::Done, None, Some(now), None);
            }
            Err(e) => {
                job.state = JobState::Failed;
                job.error = Some(format!("stitching: {e}"));
                self.store.set_job_state(id, JobState::Failed, None, Some(now), job.error.clone());
            }
        }
    }
    /// What stitching needs: (rects, done tiles' (index, offset, len), method) of a job.
    pub fn stitch_input(&self, id: &str) -> Option<StitchInput> {
        let st = self.lock();
        let j = st.jobs.get(id)?;
        Some(StitchInput {
            width: j.width,
            height: j.height,
            method: j.settings.method,
            rects: j.rects.clone(),
            tiles: j
                .tiles
                .iter()
                .enumerate()
                .filter(|(_, t)| t.state == TileState::Done)
                .map(|(i, t)| (i as u32, t.offset, t.len))
                .collect(),
            tiles_path: self.store.tiles_path(id),
            settings: j.settings.clone(),
        })
    }
}
