//! The request and response bodies of the HTTP API as types: what the handlers answer with
//! and what the OpenAPI document's schemas are generated from (`utoipa::ToSchema`), so the
//! document cannot drift from the wire format. The render settings' schema is
//! [`RenderSettings`]' own derive.
//!
//! The job status and worker documents are built by the scheduler as JSON today;
//! [`JobStatus::from_document`] and [`Worker::from_document`] read them into these types with
//! `deny_unknown_fields`, so a field the scheduler adds without adding it here fails every
//! request (and the tests) instead of going undocumented.
//!
//! The job-level limits the API checks (tile size, priority) live here too, beside the types
//! that carry them.

use crate::http::error::RequestError;
use hemifarm_render::settings::Method;
use hemifarm_render::RenderSettings;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::openapi::schema::{Object, ObjectBuilder, Schema, SchemaType, Type};
use utoipa::openapi::RefOr;
use utoipa::{PartialSchema, ToSchema};

/// A submission's `priority` and the body of `POST /v1/jobs/{id}/priority`: within this range.
pub const PRIORITY_RANGE: std::ops::RangeInclusive<i64> = -1000..=1000;
/// A job's `tile_size` (and `hemifarm render --tile`): within this range.
pub const TILE_SIZE_RANGE: std::ops::RangeInclusive<u32> = 1..=4096;
/// The tile size when a submission gives none.
pub const DEFAULT_TILE_SIZE: u32 = 32;

/// Every error: a 4xx/5xx status and this body.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ErrorDetail {
    /// Machine-readable: bad_request, invalid_settings, invalid_scene, too_large,
    /// unauthorized, not_found, method_not_allowed, not_done, already_finished, storage,
    /// internal, preview.
    pub code: String,
    /// What went wrong and what to do about it.
    pub message: String,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum HealthStatus {
    Ok,
}

/// `GET /healthz`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Health {
    pub status: HealthStatus,
    /// The coordinator's version.
    pub version: String,
}

/// A job's state; `done`, `failed` and `canceled` are final.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobStateName {
    Queued,
    Running,
    Done,
    Failed,
    Canceled,
}

impl JobStateName {
    pub fn is_terminal(self) -> bool {
        matches!(self, JobStateName::Done | JobStateName::Failed | JobStateName::Canceled)
    }

    pub fn name(self) -> &'static str {
        match self {
            JobStateName::Queued => "queued",
            JobStateName::Running => "running",
            JobStateName::Done => "done",
            JobStateName::Failed => "failed",
            JobStateName::Canceled => "canceled",
        }
    }
}

/// A job's tiles by state.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TileCounts {
    pub total: u64,
    pub done: u64,
    pub running: u64,
    pub queued: u64,
    /// Tiles that failed at least once (they are retried).
    pub failed: u64,
    /// Tiles found finished when this coordinator started.
    pub resumed: u64,
}

/// The submitted scene.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SceneInfo {
    /// SHA-256 of the scene file.
    pub hash: String,
    pub triangles: u64,
    /// What the scene holds that the renderer does not support.
    pub warnings: Vec<String>,
}

/// How often the farm had to try again.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Attempts {
    pub retries: u64,
    pub leases_expired: u64,
    pub leases_lost: u64,
    pub results_fenced: u64,
}

/// `GET /v1/jobs/{id}`, and the data of each of its events.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobStatus {
    pub id: String,
    pub state: JobStateName,
    /// Higher first; FIFO within a priority.
    pub priority: i64,
    /// Fraction of tiles done.
    #[schema(minimum = 0, maximum = 1)]
    pub progress: f64,
    pub tiles: TileCounts,
    /// Rays traced in finished tiles.
    pub rays: u64,
    /// hemicache: super-cells filled from the cache / all super-cells (0 for path).
    #[schema(minimum = 0, maximum = 1)]
    pub cache_hit_ratio: f64,
    /// Seconds since the job started (to its end once finished); null before it starts.
    #[schema(required = true)]
    pub elapsed: Option<f64>,
    /// Estimated seconds to completion; null until estimable.
    #[schema(required = true)]
    pub eta: Option<f64>,
    /// Why the job failed.
    #[schema(required = true)]
    pub error: Option<String>,
    /// Unix seconds.
    pub created_at: f64,
    #[schema(required = true)]
    pub started_at: Option<f64>,
    #[schema(required = true)]
    pub finished_at: Option<f64>,
    pub width: u32,
    pub height: u32,
    pub tile_size: u32,
    pub method: Method,
    /// Samples per pixel (the settings' spp or the method's default).
    pub spp: u32,
    pub settings: RenderSettings,
    pub scene: SceneInfo,
    pub attempts: Attempts,
}

impl JobStatus {
    /// The scheduler's status document as this type.
    pub fn from_document(v: Value) -> Result<JobStatus, RequestError> {
        serde_json::from_value(v).map_err(|e| RequestError::Internal(format!("the job status does not match its documented type: {e}")))
    }
}

/// `GET /v1/jobs`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobList {
    /// Newest first.
    pub jobs: Vec<JobStatus>,
}

/// A connected worker session.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Worker {
    pub id: String,
    pub session: u64,
    pub hostname: String,
    pub version: String,
    /// The worker's address as the coordinator sees it.
    pub peer: String,
    pub slots: u32,
    /// Tiles it renders now.
    pub busy: u64,
    /// Unix seconds.
    pub connected_at: f64,
    pub tiles_done: u64,
    pub tiles_failed: u64,
    pub results_fenced: u64,
    pub leases_expired: u64,
}

impl Worker {
    /// The scheduler's worker document as this type.
    pub fn from_document(v: Value) -> Result<Worker, RequestError> {
        serde_json::from_value(v).map_err(|e| RequestError::Internal(format!("the worker document does not match its documented type: {e}")))
    }
}

/// `GET /v1/workers`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WorkerList {
    pub workers: Vec<Worker>,
}

/// The body of `POST /v1/jobs/{id}/priority`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PriorityRequest {
    /// Higher first; the same range as a submission's `priority`.
    #[schema(minimum = -1000, maximum = 1000)]
    pub priority: i64,
}

/// The data of a `deleted` event: the job that is gone.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DeletedEvent {
    pub id: String,
}

/// The `settings` part of a submission: [`RenderSettings`]' fields plus the job's
/// `tile_size` and `priority`. Read by `jobs::parse_settings`; its schema is
/// `RenderSettings`' generated one with those two properties added, so the settings are
/// still described once.
#[derive(Debug)]
pub struct SubmitSettings;

impl PartialSchema for SubmitSettings {
    fn schema() -> RefOr<Schema> {
        let RefOr::T(Schema::Object(mut obj)) = RenderSettings::schema() else {
            unreachable!("RenderSettings derives an object schema")
        };
        let int = |min: i64, max: i64, description: &str| -> Object {
            ObjectBuilder::new()
                .schema_type(SchemaType::from_iter([Type::Integer, Type::Null]))
                .minimum(Some(min as f64))
                .maximum(Some(max as f64))
                .description(Some(description))
                .build()
        };
        let (t0, t1) = (*TILE_SIZE_RANGE.start() as i64, *TILE_SIZE_RANGE.end() as i64);
        let tile = int(t0, t1, &format!("Tile edge in pixels (default {DEFAULT_TILE_SIZE})."));
        obj.properties.insert("tile_size".into(), RefOr::T(Schema::Object(tile)));
        let priority = int(*PRIORITY_RANGE.start(), *PRIORITY_RANGE.end(), "Higher first; FIFO within a priority (default 0).");
        obj.properties.insert("priority".into(), RefOr::T(Schema::Object(priority)));
        obj.description = Some("Render settings plus the job's tile_size and priority; every field is optional and unknown fields are refused (422).".into());
        RefOr::T(Schema::Object(obj))
    }
}

impl ToSchema for SubmitSettings {
    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        schemas.push((RenderSettings::name().into_owned(), RenderSettings::schema()));
        RenderSettings::schemas(schemas);
    }
}

/// The multipart body of `POST /v1/jobs` (documentation only; the handler reads the parts).
#[derive(Debug, ToSchema)]
#[allow(dead_code)]
pub struct SubmitForm {
    /// A .gltf (buffers embedded as data: URIs) or .glb file.
    #[schema(value_type = String, format = Binary)]
    pub scene: Vec<u8>,
    /// JSON.
    #[schema(value_type = Option<SubmitSettings>)]
    pub settings: Option<()>,
}

/// A binary response body (an EXR or a PNG).
#[derive(Debug, ToSchema)]
#[schema(value_type = String, format = Binary)]
#[allow(dead_code)]
pub struct Binary(pub Vec<u8>);
