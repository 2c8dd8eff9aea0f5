//! The scheduler's numbers of the moment, for `/metrics` (the counters that only grow are in
//! [`crate::metrics::COUNTERS`]).

use super::Scheduler;
use crate::job::JobState;

/// A snapshot of what the farm holds now.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Gauges {
    /// Every state, also those with no job (a series that vanishes reads as "no data").
    pub jobs_by_state: Vec<(&'static str, u64)>,
    /// Tiles of unfinished jobs waiting for a worker.
    pub queued_tiles: u64,
    /// Tiles leased or being stored.
    pub running_tiles: u64,
    pub workers: u64,
    pub slots: u64,
    pub slots_busy: u64,
}

impl Scheduler {
    pub fn gauges(&self) -> Gauges {
        let st = self.lock();
        let states = [JobState::Queued, JobState::Running, JobState::Done, JobState::Failed, JobState::Canceled];
        let mut by_state = [0u64; 5];
        let mut g = Gauges::default();
        for j in st.jobs.values() {
            if let Some(i) = states.iter().position(|&s| s == j.state) {
                by_state[i] += 1;
            }
            if !j.state.is_terminal() {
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
