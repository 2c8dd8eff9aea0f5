//! The request and response bodies of the HTTP API as types: what the handlers answer with
//! and what the OpenAPI document's schemas are generated from (`utoipa::ToSchema`), so the
//! document cannot drift from the wire format. The render settings' schema is
//! [`RenderSettings`]' own derive.
//!
//! The job status and worker documents are the scheduler's typed views ([`crate::job::JobStatus`],
//! [`crate::scheduler::WorkerStatus`]), re-exported here, so the document is generated from
//! the very structs the handlers serialise.
//!
//! The job-level limits the API checks (tile size, priority) are re-exported here from
//! [`crate::limits`], beside the types that carry them.

use crate::job::JobFields;
use hemifarm_render::RenderSettings;
use serde::{Deserialize, Serialize};
use utoipa::openapi::RefOr;
use utoipa::openapi::schema::Schema;
use utoipa::{PartialSchema, ToSchema};

pub use crate::limits::{DEFAULT_TILE_SIZE, PRIORITY_RANGE, TILE_SIZE_RANGE};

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
    /// unauthorized, forbidden, conflict, not_found, method_not_allowed, not_done, already_finished, storage,
    /// internal, preview, timeout, uri_too_long, headers_too_large, too_many_requests,
    /// tls_required.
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

/// The job and worker documents are the scheduler's own typed views (one definition).
pub use crate::job::{AttemptCounts as Attempts, JobState, JobStatus, SceneInfo, TileCounts};
pub use crate::scheduler::WorkerStatus as Worker;

/// `GET /v1/jobs`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobList {
    /// Newest first: the page asked for (all by default).
    pub jobs: Vec<JobStatus>,
    /// Jobs matching the query's `state` (all jobs without one), whatever the page.
    pub total: usize,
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

/// The `settings` part of a submission: [`RenderSettings`]' fields and the job's own
/// ([`JobFields`]: `tile_size`, `priority`, `frames`), read by [`crate::job::JobSpec::parse`].
/// Its schema is the two derived schemas' properties in one object (a flat JSON object with
/// unknown fields refused, which an `allOf` of two closed schemas cannot say), so every field
/// is still described once, by its struct.
#[derive(Debug)]
pub struct SubmitSettings;

impl PartialSchema for SubmitSettings {
    fn schema() -> RefOr<Schema> {
        let object = |s: RefOr<Schema>| match s {
            RefOr::T(Schema::Object(o)) => o,
            _ => unreachable!("RenderSettings and JobFields derive object schemas"),
        };
        let mut obj = object(RenderSettings::schema());
        obj.properties.extend(object(JobFields::schema()).properties);
        obj.description = Some(
            "Render settings plus the job's tile_size, priority and frames; every field is optional and unknown fields are refused (422)."
                .into(),
        );
        RefOr::T(Schema::Object(obj))
    }
}

impl ToSchema for SubmitSettings {
    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        schemas.push((RenderSettings::name().into_owned(), RenderSettings::schema()));
        RenderSettings::schemas(schemas);
        JobFields::schemas(schemas);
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
