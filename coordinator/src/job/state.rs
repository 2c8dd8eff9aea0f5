//! A job's and a tile's state: the job's is in the API and the store (lowercase), the tile's
//! only in the scheduler.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// A job's state; the JSON and the store's `jobs.state` column hold it lowercase.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobState {
    /// Waiting for the jobs of its `after` to be done; then `queued`.
    Waiting,
    Queued,
    Running,
    /// Paused by its owner or an admin: leased tiles finish, no new ones are leased until it
    /// is resumed (`POST /v1/jobs/{id}/resume`).
    Paused,
    Done,
    Failed,
    Canceled,
}

impl JobState {
    pub fn name(self) -> &'static str {
        match self {
            JobState::Waiting => "waiting",
            JobState::Queued => "queued",
            JobState::Running => "running",
            JobState::Paused => "paused",
            JobState::Done => "done",
            JobState::Failed => "failed",
            JobState::Canceled => "canceled",
        }
    }

    pub fn parse(s: &str) -> Option<JobState> {
        Some(match s {
            "waiting" => JobState::Waiting,
            "queued" => JobState::Queued,
            "running" => JobState::Running,
            "paused" => JobState::Paused,
            "done" => JobState::Done,
            "failed" => JobState::Failed,
            "canceled" => JobState::Canceled,
            _ => return None,
        })
    }

    pub fn is_terminal(self) -> bool {
        matches!(self, JobState::Done | JobState::Failed | JobState::Canceled)
    }

    /// Every state, in the order `/metrics` lists them.
    pub const ALL: [JobState; 7] =
        [JobState::Waiting, JobState::Queued, JobState::Running, JobState::Paused, JobState::Done, JobState::Failed, JobState::Canceled];
}

impl std::fmt::Display for JobState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A stored state that is none of [`JobState`]'s names.
#[derive(Debug, thiserror::Error)]
#[error("unknown job state {0:?}")]
pub struct UnknownState(pub String);

impl std::str::FromStr for JobState {
    type Err = UnknownState;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        JobState::parse(s).ok_or_else(|| UnknownState(s.to_string()))
    }
}

/// A tile's state in the scheduler (not part of the API: the status counts tiles instead).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TileState {
    Queued,
    Leased,
    /// Result accepted, waiting for the store to make it durable.
    Persisting,
    Done,
}
