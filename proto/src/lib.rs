//! hemifarm.v1 gRPC types: the coordinator <-> worker protocol, compiled from
//! `proto/hemifarm.proto` by `build.rs` (protox + tonic-prost-build, no system protoc).
//!
//! # Layout
//! - [`v1`]: the messages and the `Coordinator` service's client and server.
//! - [`MAX_MESSAGE_BYTES`]: the message size limit both sides set.
//! - The one conversion between the wire's [`v1::Rect`] and the renderer's
//!   [`hemifarm_render::Rect`], both ways (`From`).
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

impl From<hemifarm_render::Rect> for v1::Rect {
    fn from(r: hemifarm_render::Rect) -> Self {
        v1::Rect { x: r.x, y: r.y, w: r.w, h: r.h }
    }
}

impl From<v1::Rect> for hemifarm_render::Rect {
    fn from(r: v1::Rect) -> Self {
        hemifarm_render::Rect { x: r.x, y: r.y, w: r.w, h: r.h }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_rect_crosses_the_wire_unchanged() {
        let r = hemifarm_render::Rect { x: 3, y: 5, w: 7, h: 11 };
        let wire = super::v1::Rect::from(r);
        assert_eq!((wire.x, wire.y, wire.w, wire.h), (3, 5, 7, 11));
        assert_eq!(hemifarm_render::Rect::from(wire), r);
    }
}
