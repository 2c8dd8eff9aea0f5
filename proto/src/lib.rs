//! hemifarm.v1 gRPC types: the coordinator <-> worker protocol, compiled from
//! `proto/hemifarm.proto` by `build.rs` (protox + tonic-prost-build, no system protoc).
//!
//! # Layout
//! - [`v1`]: the messages and the `Coordinator` service's client and server.
//! - [`MAX_MESSAGE_BYTES`]: the message size limit both sides set.
//!
//! Not here: what the messages mean to the scheduler (coordinator) or the renderer (worker).

pub mod v1 {
    tonic::include_proto!("hemifarm.v1");
}

/// Both ends raise tonic's 4 MiB default to this: a 512×512 tile of 8 channels is 8 MiB.
/// Scenes do not travel in one message (`StreamScene` sends chunks), except through the
/// deprecated `GetScene`, which refuses scenes larger than this.
pub const MAX_MESSAGE_BYTES: usize = 256 * 1024 * 1024;

/// The payload of one `SceneChunk`.
pub const SCENE_CHUNK_BYTES: usize = 1 << 20;
