//! Re-prioritising a job: `POST /v1/jobs/{id}/priority`. Its queued tiles move in service
//! order at once; tiles already leased finish where they are.

use super::{Scheduler, ready_key};
use crate::job::{JobState, now_unix};
use serde_json::Value;

impl Scheduler {
    /// Sets an unfinished job's priority and returns its status; `Err` carries the terminal
    /// state a finished job is already in. The caller persists the priority first.
    pub fn set_priority(&self, id: &str, priority: i64) -> Option<Result<Value, JobState>> {
        let mut st = self.lock();
        let st = &mut *st;
        let job = st.jobs.get_mut(id)?;
        if job.state.is_terminal() {
            return Some(Err(job.state));
        }
        let was_ready = st.ready.remove(&ready_key(job));
        job.priority = priority;
        if was_ready {
            st.ready.insert(ready_key(job));
        }
        tracing::info!(job = %id, priority, "priority changed");
        Some(Ok(job.status_json(now_unix())))
    }
}
