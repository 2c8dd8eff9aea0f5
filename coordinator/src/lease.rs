//! The lease: a tile handed to one worker session under an attempt id.
//!
//! The attempt id is the fencing token. A lease ends one of four ways: the result arrives
//! (accepted only if its attempt is still the tile's latest and it comes on the lease's
//! session), the worker reports an error,
//! the worker's stream breaks (the tile is requeued at once, the lease kept as *lost* so a
//! result resent after a reconnect can still be used if nobody else took the tile), or the
//! lease sees no progress for the lease timeout or outlives its `deadline` (the maximum lease,
//! heartbeats or not: `scheduler::trust`), and the tile is requeued and the lease marked
//! *expired*: whatever it delivers later is rejected.

use std::time::{Duration, Instant};

#[derive(Clone, Debug)]
pub struct Lease {
    pub job_id: String,
    pub tile: u32,
    pub session: u64,
    pub worker_id: String,
    /// The identity the failure policy counts the lease's worker under (`Credential::key`).
    pub key: String,
    pub started_unix: f64,
    pub leased_at: Instant,
    /// The lease ends here even if its worker keeps sending progress.
    pub deadline: Instant,
    pub last_progress: Instant,
    pub expired: bool,
    pub lost: bool,
    pub canceled: bool,
}

impl Lease {
    /// Still counting against the lease timeout.
    pub fn is_live(&self) -> bool {
        !(self.expired || self.lost || self.canceled)
    }

    pub fn is_overdue(&self, now: Instant, timeout: Duration) -> bool {
        self.is_live() && (now.duration_since(self.last_progress) > timeout || now >= self.deadline)
    }
}

/// How often the sweeper looks for overdue leases: a quarter of the timeout, so a stalled
/// tile is requeued at most 25% late, but not more often than every 50 ms.
pub fn sweep_period(timeout: Duration) -> Duration {
    (timeout / 4).clamp(Duration::from_millis(50), Duration::from_secs(5))
}

/// The heartbeat workers are asked for: three per lease timeout, so one lost heartbeat
/// never expires a healthy lease.
pub fn heartbeat_period(timeout: Duration) -> Duration {
    (timeout / 3).max(Duration::from_millis(50))
}
