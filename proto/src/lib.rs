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

/// The payload of one `TileChunk`: a tile's pixels travel in these after its `TileResult`.
pub const TILE_CHUNK_BYTES: usize = 1 << 20;

/// The largest tile's pixels a result may announce (`TileResult.pixel_bytes`).
pub const MAX_TILE_BYTES: usize = MAX_MESSAGE_BYTES;

/// The largest message the coordinator decodes: a chunk, a result's header or a hello. Well
/// above a chunk, far below a tile: a stream's receive buffer grows to its largest message and
/// stays so, so this bounds what every open stream may keep.
pub const MAX_WORK_MESSAGE_BYTES: usize = 4 << 20;

/// A result as it travels: its header (`pixels` empty, `pixel_bytes` their size), then its
/// pixels in [`TILE_CHUNK_BYTES`] chunks (views of `r.pixels`, not copies). Sent in this order
/// with nothing between.
pub fn result_messages(r: &v1::TileResult) -> Vec<v1::WorkerMessage> {
    use v1::worker_message::Msg;
    let header = v1::TileResult { pixels: Default::default(), pixel_bytes: r.pixels.len() as u64, ..r.clone() };
    let mut out = vec![v1::WorkerMessage { msg: Some(Msg::Result(header)) }];
    let mut at = 0;
    while at < r.pixels.len() {
        let end = (at + TILE_CHUNK_BYTES).min(r.pixels.len());
        out.push(v1::WorkerMessage { msg: Some(Msg::Chunk(v1::TileChunk { attempt_id: r.attempt_id, data: r.pixels.slice(at..end) })) });
        at = end;
    }
    out
}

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
    fn a_result_travels_as_its_header_and_bounded_chunks() {
        use super::v1::worker_message::Msg;
        let pixels: Vec<u8> = (0..super::TILE_CHUNK_BYTES * 2 + 12).map(|i| i as u8).collect();
        let r = super::v1::TileResult { attempt_id: 9, pixels: pixels.clone().into(), ..Default::default() };
        let msgs = super::result_messages(&r);
        let Some(Msg::Result(h)) = &msgs[0].msg else { panic!("the header first") };
        assert!(h.pixels.is_empty() && h.pixel_bytes == pixels.len() as u64 && h.attempt_id == 9);
        let mut back = Vec::new();
        for m in &msgs[1..] {
            let Some(Msg::Chunk(c)) = &m.msg else { panic!("chunks after the header") };
            assert!(c.attempt_id == 9 && c.data.len() <= super::TILE_CHUNK_BYTES);
            back.extend_from_slice(&c.data);
        }
        assert_eq!((msgs.len(), back), (4, pixels));
    }

    #[test]
    fn a_rect_crosses_the_wire_unchanged() {
        let r = hemifarm_render::Rect { x: 3, y: 5, w: 7, h: 11 };
        let wire = super::v1::Rect::from(r);
        assert_eq!((wire.x, wire.y, wire.w, wire.h), (3, 5, 7, 11));
        assert_eq!(hemifarm_render::Rect::from(wire), r);
    }
}
