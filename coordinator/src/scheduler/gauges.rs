//! The scheduler's numbers of the moment, for `/metrics`: it fills the [`Gauges`] snapshot that
//! [`crate::metrics`] defines (the counters that only grow are bumped where events happen).

use super::Scheduler;
use crate::job::JobState;
pub use crate::metrics::Gauges;

impl Scheduler {
    pub fn gauges(&self) -> Gauges {
        let st = self.lock();
        let states = JobState::ALL;
        let mut by_state = [0u64; JobState::ALL.len()];
        let mut g = Gauges::default();
        for j in st.jobs.values() {
            if let Some(i) = states.iter().position(|&s| s == j.state) {
                by_state[i] += 1;
            }
            // A paused job's tiles wait for its owner, not for a worker.
            if !j.state.is_terminal() && j.state != JobState::Paused {
                g.queued_tiles += j.total().saturating_sub(j.done + j.running) as u64;
                g.running_tiles += j.running as u64;
            }
        }
        g.jobs_by_state = states.iter().map(|s| s.name()).zip(by_state).collect();
        g.workers = st.workers.len() as u64;
        for w in st.workers.values() {
            g.slots += w.info.slots as u64;
            g.slots_busy += w.busy.len() as u64;
        }
        g
    }
}
