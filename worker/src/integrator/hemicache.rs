//! The hemisphere cache (placeholder until implemented in the next commit).
use crate::scene::Scene;
use crate::settings::RenderSettings;
use crate::tile::{Rect, TileOutput};

pub const EXTRA_CHANNELS: [&str; 2] = ["cache_hit", "cells_traced"];

pub fn render_tile(_scene: &Scene, _settings: &RenderSettings, _rect: Rect) -> TileOutput {
    unimplemented!("hemicache lands in the next commit")
}
