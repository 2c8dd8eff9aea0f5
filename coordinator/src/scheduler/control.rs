//! Control of running work: pausing and resuming a job (`POST /v1/jobs/{id}/pause`,
//! `/resume`), rendering one frame of it again (`/frames/{n}/requeue`), and draining a worker
//! before maintenance (`POST /v1/workers/{id}/drain`, `/undrain`).
//!
//! A pause or a drain stops new leases only: tiles already leased finish and are stored as
//! usual. Dispatch does the skipping (`dispatch.rs`: a paused job leaves service order, a
//! draining worker's free slots are not offered), so these functions only set the state and,
//! when work may flow again, put the job back in order or the worker's session back among the
//! free ones. A job's pause is stored (a restart keeps it paused); a drain lasts until undrain
//! or the coordinator's restart, across the worker's reconnects (it is kept by worker id).

use super::{Scheduler, SchedulerError, WorkerStatus, ready_key};
use crate::job::{JobRt, JobState, JobStatus, TileState, now_unix};
use std::collections::HashMap;

/// Why a control request was refused.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    #[error(transparent)]
    Job(#[from] SchedulerError),
    #[error("job {id} has no frame {frame} (its frames: {frames})")]
    NoFrame { id: String, frame: u32, frames: String },
    /// The frame cannot be rendered again right now (its passes are still being decided, or it
    /// is being written).
    #[error("frame {frame} of job {id} {why}; requeue it once that is over")]
    FrameBusy { id: String, frame: u32, why: &'static str },
    #[error("no connected worker {0:?} (GET /v1/workers lists them)")]
    NoWorker(String),
}

/// The job `id`, when it exists and has not finished (pause and resume change no other).
fn unfinished<'a>(jobs: &'a mut HashMap<String, JobRt>, id: &str) -> Result<&'a mut JobRt, SchedulerError> {
    let job = jobs.get_mut(id).ok_or_else(|| SchedulerError::NotFound(id.to_string()))?;
    if job.state.is_terminal() {
        return Err(SchedulerError::AlreadyFinished { id: id.to_string(), state: job.state });
    }
    Ok(job)
}

impl Scheduler {
    /// Pauses an unfinished job (a paused one stays paused) and returns its status.
    pub fn pause(&self, id: &str) -> Result<JobStatus, SchedulerError> {
        let mut st = self.lock();
        let st = &mut *st;
        let job = unfinished(&mut st.jobs, id)?;
        if job.state != JobState::Paused {
            job.state = JobState::Paused;
            st.ready.remove(&ready_key(job));
            self.store.set_job_state(id, JobState::Paused, None, None, None);
            tracing::info!(job = %id, running = job.running, "paused");
        }
        Ok(job.status(now_unix()))
    }

    /// Resumes a paused job (one that is not paused is left as it is) and returns its status.
    /// Frames that became complete while it was paused are stitched, and open frames whose
    /// pass ended get their next wave, as they would have been had it not been paused.
    pub fn resume(&self, id: &str) -> Result<JobStatus, SchedulerError> {
        let status = {
            let mut st = self.lock();
            let st = &mut *st;
            let job = unfinished(&mut st.jobs, id)?;
            if job.state != JobState::Paused {
                return Ok(job.status(now_unix()));
            }
            job.state = if !job.waiting_for.is_empty() {
                JobState::Waiting
            } else if job.started_at.is_some() {
                JobState::Running
            } else {
                JobState::Queued
            };
            self.store.set_job_state(id, job.state, None, None, None);
            if !job.queue.is_empty() && job.state != JobState::Waiting {
                st.ready.insert(ready_key(job));
            }
            tracing::info!(job = %id, "resumed");
            let status = job.status(now_unix());
            self.dispatch(st);
            status
        };
        self.start_stitch(id);
        self.start_waves(id);
        Ok(status)
    }

    /// Renders frame number `frame` of job `id` again: its durable tiles are queued anew (tiles
    /// leased now finish as they are) and the frame is written again once they are stored; a
    /// finished job runs again until then. Refused for a failed or canceled job, and for a frame
    /// whose passes are still being decided or that is being written.
    pub fn requeue_frame(&self, id: &str, frame: u32) -> Result<JobStatus, ControlError> {
        let mut st = self.lock();
        let job = st.jobs.get(id).ok_or_else(|| SchedulerError::NotFound(id.to_string()))?;
        if matches!(job.state, JobState::Failed | JobState::Canceled) {
            return Err(SchedulerError::AlreadyFinished { id: id.to_string(), state: job.state }.into());
        }
        let Some(slot) = job.plan.slot_of(frame) else {
            let frames: Vec<String> = job.plan.frames.iter().map(|f| f.map_or("the rest pose".to_string(), |f| f.to_string())).collect();
            return Err(ControlError::NoFrame { id: id.to_string(), frame, frames: frames.join(", ") });
        };
        let busy = |why| ControlError::FrameBusy { id: id.to_string(), frame, why };
        if job.plan.open[slot] {
            return Err(busy("is still deciding its passes"));
        }
        if job.frames[slot].stitching {
            return Err(busy("is being written"));
        }
        let tiles: Vec<u32> = job
            .plan
            .items
            .iter()
            .enumerate()
            .filter(|(i, item)| item.slot as usize == slot && job.tiles[*i].state == TileState::Done)
            .map(|(i, _)| i as u32)
            .collect();
        tracing::info!(job = %id, frame, tiles = tiles.len(), "frame requeued");
        self.requeue_done(&mut st, id, &tiles);
        Ok(st.jobs[id].status(now_unix()))
    }

    /// Drains worker `worker_id`: its sessions finish their leases and get no new ones.
    pub fn drain(&self, worker_id: &str) -> Result<Vec<WorkerStatus>, ControlError> {
        let mut st = self.lock();
        if !st.workers.values().any(|w| w.info.worker_id == worker_id) {
            return Err(ControlError::NoWorker(worker_id.to_string()));
        }
        if st.drained.insert(worker_id.to_string()) {
            tracing::info!(worker = %worker_id, "draining");
        }
        drop(st);
        Ok(self.workers().into_iter().filter(|w| w.id == worker_id).collect())
    }

    /// Ends a drain: the worker's free slots take tiles again.
    pub fn undrain(&self, worker_id: &str) -> Result<Vec<WorkerStatus>, ControlError> {
        let mut st = self.lock();
        let st_ref = &mut *st;
        let was = st_ref.drained.remove(worker_id);
        let sessions: Vec<u64> = st_ref.workers.iter().filter(|(_, w)| w.info.worker_id == worker_id).map(|(&s, _)| s).collect();
        if sessions.is_empty() && !was {
            return Err(ControlError::NoWorker(worker_id.to_string()));
        }
        for s in sessions {
            let w = st_ref.workers.get_mut(&s).expect("listed above");
            if !w.in_free && w.has_free_slot() {
                w.in_free = true;
                st_ref.free.push_back(s);
            }
        }
        tracing::info!(worker = %worker_id, "undrained");
        self.dispatch(st_ref);
        drop(st);
        Ok(self.workers().into_iter().filter(|w| w.id == worker_id).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::ControlError;
    use crate::job::JobState;
    use crate::scheduler::testkit::*;

    /// No assignment arrives within 200 ms (acks may).
    fn no_assignment(rx: &mut tokio::sync::mpsc::UnboundedReceiver<CoordinatorMessage>) -> bool {
        std::thread::sleep(Duration::from_millis(200));
        while let Ok(m) = rx.try_recv() {
            if let Some(coordinator_message::Msg::Assignment(_)) = m.msg {
                return false;
            }
        }
        true
    }

    fn wait_tiles_done(f: &Fixture, id: &str, n: u64) {
        let t = Instant::now();
        while f.status(id).tiles.done < n {
            assert!(t.elapsed() < Duration::from_secs(10), "{:?}", f.status(id));
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    #[test]
    fn a_paused_job_leases_nothing_new_until_resumed_and_other_jobs_go_on() {
        let f = fixture("pause", Duration::from_secs(60));
        let a = f.job(5, 16);
        let b = f.job(0, 16);
        let (w, mut rx) = f.worker("w");
        let first = assignment(&mut rx);
        assert_eq!(first.job_id, a);
        assert_eq!(f.farm.sched.pause(&a).unwrap().state, JobState::Paused);
        // The leased tile finishes and is stored; the next tiles are b's, though a ranks higher.
        f.farm.sched.on_result(w, result_for(&first));
        for _ in 0..4 {
            let x = assignment(&mut rx);
            assert_eq!(x.job_id, b, "a paused job leased a tile");
            f.farm.sched.on_result(w, result_for(&x));
        }
        f.wait_done(&b);
        assert!(no_assignment(&mut rx));
        assert_eq!((f.status(&a).state, f.status(&a).tiles.done), (JobState::Paused, 1));
        assert_eq!(f.farm.sched.resume(&a).unwrap().state, JobState::Running);
        for _ in 0..3 {
            let x = assignment(&mut rx);
            assert_eq!(x.job_id, a);
            f.farm.sched.on_result(w, result_for(&x));
        }
        f.wait_done(&a);
        assert!(f.farm.sched.pause(&a).is_err(), "a finished job is not paused");
    }

    #[test]
    fn a_pause_survives_a_restart() {
        let mut f = fixture("pause-restart", Duration::from_secs(60));
        let a = f.job(0, 16);
        f.farm.sched.pause(&a).unwrap();
        f.restart();
        assert_eq!(f.status(&a).state, JobState::Paused);
        let (_w, mut rx) = f.worker("w");
        assert!(no_assignment(&mut rx), "a paused job leased a tile after a restart");
        assert_eq!(f.farm.sched.resume(&a).unwrap().state, JobState::Queued, "it never started");
        assert_eq!(assignment(&mut rx).job_id, a);
    }

    #[test]
    fn a_requeued_frame_renders_again_and_its_job_finishes_again() {
        let f = fixture("requeue", Duration::from_secs(60));
        let id = f.frames_job(&[3, 4], 16);
        let (w, mut rx) = f.worker("w");
        for _ in 0..8 {
            let x = assignment(&mut rx);
            f.farm.sched.on_result(w, result_for(&x));
        }
        f.wait_done(&id);
        let s = f.farm.sched.requeue_frame(&id, 4).unwrap();
        assert_eq!((s.state, s.tiles.done), (JobState::Running, 4));
        assert!(matches!(f.farm.sched.requeue_frame(&id, 9), Err(ControlError::NoFrame { .. })));
        for _ in 0..4 {
            let x = assignment(&mut rx);
            assert_eq!(x.frame, Some(4), "only frame 4 renders again");
            f.farm.sched.on_result(w, result_for(&x));
        }
        f.wait_done(&id);
    }

    #[test]
    fn a_draining_worker_finishes_its_tile_and_gets_no_more_until_undrained() {
        let f = fixture("drain", Duration::from_secs(60));
        let id = f.job(0, 16);
        let (w, mut rx) = f.worker("w");
        let first = assignment(&mut rx);
        assert_eq!(f.farm.sched.drain("w").unwrap().len(), 1);
        assert!(f.farm.sched.workers().iter().any(|s| s.id == "w" && s.draining));
        f.farm.sched.on_result(w, result_for(&first));
        wait_tiles_done(&f, &id, 1);
        assert!(no_assignment(&mut rx), "a draining worker was given a tile");
        f.farm.sched.undrain("w").unwrap();
        for _ in 0..3 {
            let x = assignment(&mut rx);
            f.farm.sched.on_result(w, result_for(&x));
        }
        f.wait_done(&id);
        assert!(matches!(f.farm.sched.drain("nobody"), Err(ControlError::NoWorker(_))));
    }
}
