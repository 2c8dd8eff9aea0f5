//! The hemicache states a worker keeps between the frames of a chunk (`temporal_chunk`): a
//! worker that sweeps a tile region across consecutive frames (`serve --frame-chunk`) renders
//! each frame of the tile once, from the state the frame before left. Without a held state the
//! tile is rendered after the chunk's earlier frames of it
//! (`hemifarm_render::integrator::hemicache::temporal`): the same pixels either way, so what
//! is kept here only saves work and is never needed for correctness.

use hemifarm_render::Rect;
use hemifarm_render::integrator::hemicache::temporal::{Motion, TileCarry};
use std::collections::{HashMap, VecDeque};

/// Tile states kept (about 1 MB each at the default 16×32 cells and 3×3 interleave); the
/// oldest goes first.
pub const CARRIED_TILES: usize = 64;

/// A tile of a job's pass: (job id, rectangle, pass).
pub type TileKey = (String, Rect, u32);

#[derive(Default)]
pub struct TileCarries {
    held: HashMap<TileKey, (TileCarry, Motion)>,
    order: VecDeque<TileKey>,
}

impl TileCarries {
    /// The state `key` was left in by frame `frame` − 1, taken out (`None` if not held).
    pub fn take(&mut self, key: &TileKey, frame: u32) -> Option<(TileCarry, Motion)> {
        let held = self.held.remove(key)?;
        self.order.retain(|k| k != key);
        (frame > 0 && held.0.frame() == frame - 1).then_some(held)
    }

    /// Keeps `state` for the next frame of `key`.
    pub fn keep(&mut self, key: TileKey, state: (TileCarry, Motion)) {
        if self.held.insert(key.clone(), state).is_none() {
            self.order.push_back(key);
        }
        while self.order.len() > CARRIED_TILES {
            if let Some(old) = self.order.pop_front() {
                self.held.remove(&old);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemifarm_render::integrator::hemicache::temporal;
    use hemifarm_render::{FrameTime, LoadOptions, Method, RenderSettings, Scene};

    #[test]
    fn a_state_is_taken_once_for_the_next_frame_only_and_the_oldest_goes_first() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes/room_moving_cube.gltf");
        let scene = Scene::load_frame(&path, &LoadOptions::default(), FrameTime::frame(4)).unwrap();
        let s = RenderSettings {
            width: Some(8),
            height: Some(8),
            spp: Some(1),
            method: Method::Hemicache,
            cells_z: 4,
            cells_phi: 8,
            max_depth: 2,
            frame: Some(4),
            temporal_chunk: 4,
            ..RenderSettings::default()
        };
        let rect = Rect { x: 0, y: 0, w: 8, h: 8 };
        let state = || temporal::render_tile_chunk_from(None, &[&scene], &s, rect, 0).1;
        let mut c = TileCarries::default();
        let key = |j: &str| (j.to_string(), rect, 0);
        c.keep(key("a"), state());
        assert!(c.take(&key("a"), 6).is_none(), "frame 4's state is not frame 6's start");
        assert!(c.take(&key("a"), 5).is_none(), "a miss took it out");
        c.keep(key("a"), state());
        assert_eq!(c.take(&key("a"), 5).map(|h| h.0.frame()), Some(4));
        assert!(c.take(&key("a"), 5).is_none(), "taken once");
        for i in 0..=CARRIED_TILES {
            c.keep(key(&i.to_string()), state());
        }
        assert!(c.take(&key("0"), 5).is_none(), "the oldest went");
        assert!(c.take(&key(&CARRIED_TILES.to_string()), 5).is_some());
    }
}
