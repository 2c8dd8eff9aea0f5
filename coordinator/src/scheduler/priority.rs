//! Re-prioritising a job: `POST /v1/jobs/{id}/priority`. Its queued tiles move in service
//! order at once; tiles already leased finish where they are.

use super::{Scheduler, SchedulerError, ready_key};
use crate::job::{JobStatus, now_unix};

impl Scheduler {
    /// Sets an unfinished job's priority and returns its status. The caller persists the
    /// priority first.
    pub fn set_priority(&self, id: &str, priority: i64) -> Result<JobStatus, SchedulerError> {
        let mut st = self.lock();
        let st = &mut *st;
        let job = st.jobs.get_mut(id).ok_or_else(|| SchedulerError::NotFound(id.to_string()))?;
        if job.state.is_terminal() {
            return Err(SchedulerError::AlreadyFinished { id: id.to_string(), state: job.state });
        }
        let was_ready = st.ready.remove(&ready_key(job));
        job.priority = priority;
        if was_ready {
            st.ready.insert(ready_key(job));
        }
        tracing::info!(job = %id, priority, "priority changed");
        Ok(job.status(now_unix()))
    }
}
