//! The tile: the unit of work everywhere (local CLI, in-process workers, remote workers).
//!
//! [`render_tile`] is the one renderer entry point. Its output depends only on (scene,
//! settings, tile rectangle) — the farm's first invariant (docs/ARCHITECTURE.md) — so a
//! distributed render equals a local one bit for bit and a retried tile is idempotent.

use crate::integrator::{TileOutput, hemicache, path};
use crate::rect::Rect;
use crate::scene::Scene;
use crate::settings::{Method, RenderSettings};

/// Renders `rect` of the frame `settings` describes.
pub fn render_tile(scene: &Scene, settings: &RenderSettings, rect: Rect) -> TileOutput {
    match settings.method {
        Method::Path => path::render_tile(scene, settings, rect),
        Method::Hemicache => hemicache::render_tile(scene, settings, rect),
    }
}

/// Channel names of a method's film, in EXR order.
pub fn channel_names(method: Method) -> Vec<&'static str> {
    match method {
        Method::Path => path::CHANNELS.to_vec(),
        Method::Hemicache => hemicache::CHANNELS.to_vec(),
    }
}
