//! A job's scheduling constraints, beside what it renders: the jobs it runs after (`after`),
//! the most worker sessions it may hold at once (`max_workers`) and the worker tags it needs
//! (`requires`). They come in the
//! submission's `settings` ([`super::JobFields`]), are checked once ([`Constraints::new`]) and
//! are stored in the job's settings text beside the frame list ([`super::settings_record`]),
//! so they survive a restart without a column of their own; workers never see them.

use serde::{Deserialize, Serialize};

/// The most jobs one job may wait for.
pub const MAX_AFTER: usize = 1000;

/// A job's checked scheduling constraints (the default: none).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Constraints {
    /// Job ids that must be `done` before this job's first tile is leased (state `waiting`
    /// until then); in submission order, without repeats.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub after: Vec<String>,
    /// At most this many distinct worker sessions hold this job's tiles at once.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_workers: Option<u32>,
    /// Worker tags a session must hold, every one, to lease this job's tiles; sorted, without
    /// repeats.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub requires: Vec<String>,
}

impl Constraints {
    /// Checks the wire fields: ids are job ids in form (whether they exist is the scheduler's
    /// to say, `Scheduler::check_after`), repeats are dropped, `max_workers` is at least 1,
    /// tags are in the form workers declare them.
    pub fn new(after: Option<Vec<String>>, max_workers: Option<u32>, requires: Option<Vec<String>>) -> Result<Constraints, String> {
        let mut ids: Vec<String> = Vec::new();
        for id in after.unwrap_or_default() {
            if id.is_empty() || id.len() > 64 || !id.chars().all(|c| c.is_ascii_alphanumeric()) {
                return Err(format!("settings: after: {id:?} is not a job id (the `id` of a submitted job)"));
            }
            if !ids.contains(&id) {
                ids.push(id);
            }
        }
        if ids.len() > MAX_AFTER {
            return Err(format!("settings: after lists {} jobs; at most {MAX_AFTER}", ids.len()));
        }
        if max_workers == Some(0) {
            return Err("settings: max_workers 0 would never run; give at least 1 (or leave it out: no limit)".into());
        }
        let mut requires = requires.unwrap_or_default();
        requires.sort();
        requires.dedup();
        hemifarm_worker::tags::check(&requires).map_err(|e| format!("settings: requires: {e}"))?;
        Ok(Constraints { after: ids, max_workers, requires })
    }

    pub fn is_empty(&self) -> bool {
        *self == Constraints::default()
    }
}
