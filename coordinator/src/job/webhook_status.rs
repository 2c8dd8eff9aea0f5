//! A job's webhook deliveries as its status reports them (`JobStatus::webhooks`); the
//! deliveries themselves are `crate::webhooks`'.

use super::JobState;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The webhook deliveries of a job's state changes (to its `notify_url` and to every
/// `serve --webhook`), since this coordinator started.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WebhookStatus {
    /// Deliveries answered with a 2xx.
    pub delivered: u64,
    /// Deliveries given up on (a 4xx other than 408/429, a refused address, or every attempt failed).
    pub failed: u64,
    /// Deliveries waiting or being retried now.
    pub pending: u64,
    /// The delivery that ended last; `null` before the first.
    #[schema(required = true)]
    pub last: Option<WebhookDelivery>,
}

/// How one delivery (one state change to one target) ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WebhookDelivery {
    /// The state change it told.
    pub state: JobState,
    pub target: WebhookTarget,
    /// Unix seconds when its last attempt ended.
    pub at: f64,
    /// Sends made (at most 5; they back off 1, 2, 4, 8 s).
    pub attempts: u32,
    /// The receiver's last HTTP status; `null` if none answered.
    #[schema(required = true)]
    pub status: Option<u16>,
    /// Why it failed; `null` when delivered.
    #[schema(required = true)]
    pub error: Option<String>,
}

/// Whose webhook: the job's `notify_url`, or a farm-wide `serve --webhook`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum WebhookTarget {
    Job,
    Farm,
}
