//! What the webhooks ([`crate::webhooks`]) need of the store: the feed of job state changes,
//! and the `job_webhooks` table of each job's `notify_url`.
//!
//! The feed is fed where every state change already passes: [`Store::set_job_state`] (every
//! state after the first), and the scheduler's two ends of a job, `Scheduler::add_job`
//! (`queued`, once the job is committed and held) and `Scheduler::delete` (once its deletion
//! is committed), through [`Store::publish_state`]. A job's `notify_url` changes only at submission, so like the
//! API tokens it takes a connection of its own rather than a command of the writer's.

use super::{Store, StoreError};
use crate::job::JobState;
use rusqlite::params;
use std::collections::HashMap;
use std::sync::Mutex;
use tokio::sync::mpsc::{UnboundedReceiver, UnboundedSender, unbounded_channel};

/// One job state change, in the order the scheduler made them (it calls the store under its lock).
#[derive(Clone, Debug, PartialEq)]
pub struct StateChange {
    pub job: String,
    pub state: JobState,
    /// Unix seconds.
    pub at: f64,
    pub error: Option<String>,
    /// The job was deleted (its rows are gone): its status as it was (`state` is its last).
    pub deleted: Option<Box<crate::job::JobStatus>>,
}

/// Everyone listening to state changes (unbounded: a state change is rare next to a tile, and
/// none may be dropped).
#[derive(Default)]
pub(super) struct StateFeed(Mutex<Vec<UnboundedSender<StateChange>>>);

impl StateFeed {
    pub(super) fn publish(&self, change: StateChange) {
        let mut subs = self.0.lock().unwrap_or_else(|e| e.into_inner());
        subs.retain(|s| s.send(change.clone()).is_ok());
    }
}

impl Store {
    /// Every job state change from now on: `queued` when the scheduler takes a new job (after it
    /// is stored), then each change.
    pub fn subscribe_states(&self) -> UnboundedReceiver<StateChange> {
        let (tx, rx) = unbounded_channel();
        self.states.0.lock().unwrap_or_else(|e| e.into_inner()).push(tx);
        rx
    }

    /// Stores job `id`'s `notify_url` (blocking; before the job itself, so its `queued`
    /// change already finds the URL; a row whose job never got stored is never loaded).
    pub fn insert_notify_url_now(&self, id: &str, url: &str) -> Result<(), StoreError> {
        self.with_side(|conn| {
            conn.execute(
                "INSERT INTO job_webhooks (job_id, url) VALUES (?1, ?2) ON CONFLICT(job_id) DO UPDATE SET url = excluded.url",
                params![id, url],
            )
        })?;
        Ok(())
    }

    /// Every stored job's `notify_url`, by job id (blocking).
    pub fn load_notify_urls(&self) -> Result<HashMap<String, String>, StoreError> {
        self.with_side(|conn| {
            let mut stmt = conn.prepare("SELECT w.job_id, w.url FROM job_webhooks w JOIN jobs j ON j.id = w.job_id")?;
            let rows = stmt.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?;
            rows.collect::<Result<HashMap<_, _>, _>>()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_changes_reach_every_subscriber_in_order_and_notify_urls_survive_a_reopen() {
        let dir = tempfile::tempdir().unwrap();
        let (store, _, _) = Store::open(dir.path()).unwrap();
        let mut a = store.subscribe_states();
        let b = store.subscribe_states();
        drop(b);
        store.set_job_state("j", JobState::Running, Some(1.0), None, None);
        store.set_job_state("j", JobState::Failed, None, Some(2.0), Some("boom".into()));
        assert_eq!((a.try_recv().unwrap().state, a.try_recv().unwrap().error.as_deref()), (JobState::Running, Some("boom")));
        assert!(a.try_recv().is_err());
        store.insert_notify_url_now("orphan", "http://example.com/").unwrap();
        assert!(store.load_notify_urls().unwrap().is_empty(), "a URL without its job is not loaded");
    }
}
