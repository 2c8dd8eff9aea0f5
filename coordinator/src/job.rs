//! A job's data, in the shapes it takes, one file each: what it is asked to do ([`spec`]:
//! [`JobSpec`], parsed once from a submission; its scheduling [`constraints`]), its states ([`state`]), as stored
//! ([`record`]: [`JobRecord`], [`TileRecord`], [`WaveRecord`]), its work plan ([`plan`]), as
//! the scheduler holds it ([`runtime`]: [`JobRt`], its tiles' states, counters and statistics)
//! and as the API reports it ([`status`]: [`JobStatus`]; its webhook deliveries: [`webhook_status`]). The store and the scheduler both
//! import this module and it imports neither, so neither depends on the other through it.

mod constraints;
mod plan;
mod record;
mod runtime;
mod spec;
mod state;
mod status;
mod webhook_status;

pub use constraints::{Constraints, MAX_AFTER};
pub use plan::{Plan, WaveMismatch, WorkItem};
pub use record::{JobRecord, TileRecord, WaveRecord, settings_record};
pub use runtime::{BadRecord, Counted, FrameRt, Hold, JobRt, TileRt};
pub use spec::{JobFields, JobSpec};
pub use state::{JobState, TileState, UnknownState};
pub use status::{AttemptCounts, FrameCounts, FrameState, FrameStatus, JobStatus, SceneInfo, TileCounts};
pub use webhook_status::{WebhookDelivery, WebhookStatus, WebhookTarget};

/// Seconds since the Unix epoch.
pub fn now_unix() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}
