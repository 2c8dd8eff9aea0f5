//! Ending jobs: cancel (`POST /v1/jobs/{id}/cancel`), delete, and the shared [`Scheduler::finish`]
//! that the failure policy also uses. Finishing a job cancels its live leases on their workers
//! and drops it from service order; tiles already being stored finish storing; the jobs that
//! wait for it fail (`dependencies.rs`).

use super::{Scheduler, SchedulerError, State, msg, ready_key};
use crate::job::{JobState, JobStatus, TileState, now_unix};
use hemifarm_proto::v1::{Cancel, coordinator_message};

impl Scheduler {
    /// Ends a job (failed or canceled): its live leases are canceled on their workers, and the
    /// jobs that wait for it fail.
    pub(super) fn finish(&self, st: &mut State, id: &str, state: JobState, error: Option<String>) {
        if self.end(st, id, state, error) {
            self.on_job_ended(st, id, if state == JobState::Canceled { "was canceled" } else { "failed" });
        }
    }

    /// [`Scheduler::finish`] without telling the dependents (the caller has); false: no such job.
    fn end(&self, st: &mut State, id: &str, state: JobState, error: Option<String>) -> bool {
        let Some(job) = st.jobs.get_mut(id) else {
            return false;
        };
        job.state = state;
        job.error = error.clone();
        let now = now_unix();
        job.finished_at = Some(now);
        let key = ready_key(job);
        st.ready.remove(&key);
        st.verify.forget_job(id);
        self.store.set_job_state(id, state, None, Some(now), error);
        let mut cancels = Vec::new();
        for (&attempt, l) in st.leases.iter_mut() {
            if l.job_id == id && l.is_live() {
                l.canceled = true;
                cancels.push((l.session, attempt));
            }
        }
        if let Some(job) = st.jobs.get_mut(id) {
            for t in job.tiles.iter_mut() {
                if t.state == TileState::Leased {
                    t.state = TileState::Queued;
                }
            }
            job.running = job.tiles.iter().filter(|t| t.state == TileState::Persisting).count();
        }
        for (session, attempt) in cancels {
            self.send(st, session, msg(coordinator_message::Msg::Cancel(Cancel { attempt_id: attempt })));
        }
        true
    }
    /// Cancels a job that is not finished and returns its status.
    pub fn cancel(&self, id: &str) -> Result<JobStatus, SchedulerError> {
        let mut st = self.lock();
        let state = st.jobs.get(id).ok_or_else(|| SchedulerError::NotFound(id.to_string()))?.state;
        if state.is_terminal() {
            return Err(SchedulerError::AlreadyFinished { id: id.to_string(), state });
        }
        self.finish(&mut st, id, JobState::Canceled, None);
        self.dispatch(&mut st);
        Ok(st.jobs[id].status(now_unix()))
    }
    /// Cancels (if needed) and forgets a job, its tiles and its files. Resolves once the
    /// deletion is committed (`Ok(true)`; `Ok(false)`: no such job). If the store cannot
    /// commit it (disk full, I/O error) the job stays, canceled if it was unfinished, and
    /// the store's error is returned: a deletion is never reported that a restart would undo.
    pub async fn delete(&self, id: &str) -> Result<bool, crate::store::StoreError> {
        {
            let mut st = self.lock();
            let Some(state) = st.jobs.get(id).map(|j| j.state) else {
                return Ok(false);
            };
            if !state.is_terminal() {
                // Its dependents learn it was deleted, not just canceled (and only once: `end`).
                self.on_job_ended(&mut st, id, "was deleted");
                self.end(&mut st, id, JobState::Canceled, None);
                self.dispatch(&mut st);
            }
        }
        self.store.delete_job(id).await?;
        let mut st = self.lock();
        if let Some(job) = st.jobs.get(id) {
            // With its status as it goes, for the webhook's body (the job is not held after this).
            let now = now_unix();
            let last = Some(Box::new(job.status(now)));
            self.store.publish_state(crate::store::StateChange {
                job: id.to_string(),
                state: job.state,
                at: now,
                error: None,
                deleted: last,
            });
        }
        st.jobs.remove(id);
        Ok(true)
    }

    /// Jobs in one of `states` that finished before `before` (Unix seconds), oldest first
    /// (`crate::retention`).
    pub fn finished_before(&self, states: &[JobState], before: f64) -> Vec<String> {
        let st = self.lock();
        let mut v: Vec<(f64, &str)> = st
            .jobs
            .values()
            .filter(|j| states.contains(&j.state))
            .filter_map(|j| j.finished_at.filter(|&t| t < before).map(|t| (t, j.id.as_str())))
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        v.into_iter().map(|(_, id)| id.to_string()).collect()
    }
}
