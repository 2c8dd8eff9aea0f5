//! Job dependencies (`settings.after`): a job whose `after` lists jobs not yet `done` is
//! `waiting`: it is out of service order until the last of them is done, then `queued`. If one
//! of them fails, is canceled or is deleted first, the waiting job fails naming it, and so on
//! down the chain.
//!
//! Submissions are checked against the jobs there are ([`Scheduler::check_after`]): an
//! unknown id is refused, and so is a job that already failed or was canceled. A cycle cannot
//! be formed: a job can only name jobs that exist when it is submitted, and ids are never
//! given to two jobs, so no earlier job can name a later one.
//!
//! Restarts: `after` is stored with the job ([`crate::job::Constraints`]) and `waiting` in its
//! state; [`Scheduler::resolve_waiting`] works out again, at start, what each unfinished job
//! waits for. A listed job that is no longer stored was done and then deleted (deleting an
//! unfinished job fails its dependents first, and that is stored before the deletion), so it
//! no longer holds anything up.

use super::{Scheduler, State, ready_key};
use crate::job::JobState;

/// Why a submission's `after` is refused (the message of the 400).
#[derive(Debug, thiserror::Error)]
pub enum AfterError {
    #[error("settings: after: no job {0:?} (GET /v1/jobs lists them)")]
    Unknown(String),
    #[error("settings: after: job {id} is already {state}; it will never be done")]
    Ended { id: String, state: JobState },
}

impl Scheduler {
    /// Whether a job may be submitted to run after `after`.
    pub fn check_after(&self, after: &[String]) -> Result<(), AfterError> {
        let st = self.lock();
        for id in after {
            match st.jobs.get(id).map(|j| j.state) {
                None => return Err(AfterError::Unknown(id.clone())),
                Some(state @ (JobState::Failed | JobState::Canceled)) => return Err(AfterError::Ended { id: id.clone(), state }),
                Some(_) => {}
            }
        }
        Ok(())
    }

    /// Sets what job `id` waits for from its `after` and the jobs there are: a job with nothing
    /// left to wait for is left as it is; a queued one that waits becomes `waiting`; one whose
    /// dependency ended without being done fails. Called when a job is added and at start.
    pub(super) fn resolve_waiting(&self, st: &mut State, id: &str) {
        let Some(job) = st.jobs.get(id) else { return };
        if job.state.is_terminal() || job.constraints.after.is_empty() {
            return;
        }
        let after = job.constraints.after.clone();
        let mut waiting = Vec::new();
        for dep in &after {
            match st.jobs.get(dep).map(|d| d.state) {
                None | Some(JobState::Done) => {}
                Some(state @ (JobState::Failed | JobState::Canceled)) => {
                    let why = format!("job {dep} it runs after is {state}");
                    return self.finish(st, id, JobState::Failed, Some(why));
                }
                Some(_) => waiting.push(dep.clone()),
            }
        }
        let job = st.jobs.get_mut(id).unwrap();
        job.waiting_for = waiting;
        if job.waiting_for.is_empty() {
            if job.state == JobState::Waiting {
                self.release(st, id);
            }
        } else if job.state == JobState::Queued {
            st.ready.remove(&ready_key(job));
            job.state = JobState::Waiting;
            self.store.set_job_state(id, JobState::Waiting, None, None, None);
        }
    }

    /// Job `id` ended (`state`): its dependents stop waiting for it (and run, once nothing else
    /// holds them) if it is done, and fail naming it otherwise (`how`: what happened to it).
    pub(super) fn on_job_ended(&self, st: &mut State, id: &str, how: &str) {
        let done = st.jobs.get(id).is_some_and(|j| j.state == JobState::Done);
        let dependents: Vec<String> =
            st.jobs.values().filter(|j| !j.state.is_terminal() && j.waiting_for.iter().any(|d| d == id)).map(|j| j.id.clone()).collect();
        let mut released = false;
        for dep in dependents {
            if !done {
                self.finish(st, &dep, JobState::Failed, Some(format!("job {id} it runs after {how}")));
                continue;
            }
            let job = st.jobs.get_mut(&dep).unwrap();
            job.waiting_for.retain(|d| d != id);
            if job.waiting_for.is_empty() && job.state == JobState::Waiting {
                self.release(st, &dep);
                released = true;
            }
        }
        if released {
            self.dispatch(st);
        }
    }

    /// A waiting job with nothing left to wait for: queued, back in service order.
    fn release(&self, st: &mut State, id: &str) {
        let Some(job) = st.jobs.get_mut(id) else { return };
        job.state = JobState::Queued;
        self.store.set_job_state(id, JobState::Queued, None, None, None);
        if !job.queue.is_empty() {
            st.ready.insert(ready_key(job));
        }
        tracing::info!(job = %id, "dependencies done: queued");
    }
}
