//! The hemifarm renderer, as a library.
//!
//! It implements the paper "a better calculation of the ambient term" (hemisphere cells
//! uniform in z and azimuth, an intersection cache re-projected from neighbouring pixels, 2×2
//! super-cells, explicit direct light) next to a path tracer that serves as baseline and
//! reference. `docs/ARCHITECTURE.md` maps each of the paper's concepts to its file.
//!
//! # Layout
//! - [`scene`]: glTF → triangles, materials, lights, camera, background; errors name the fault.
//! - [`bvh`]: closest-hit and occlusion queries on an obvhs CWBVH.
//! - [`camera`]: the pinhole camera.
//! - [`sampling`]: the deterministic counter-based RNG and the warps.
//! - [`direct`]: light sampling (next-event estimation, stratified shadow rays).
//! - [`integrator`]: [`integrator::path`] (baseline) and [`integrator::hemicache`] (the paper).
//! - [`rect`]: pixel rectangles and the tile grid.
//! - [`tile`]: `render_tile(scene, settings, rect)`, the unit of work everywhere.
//! - [`passes`]: progressive passes (pass seeds, shifted tile grids, mean and variance).
//! - [`render`]: a whole frame on a local thread pool, one pass or many.
//! - [`render_to_exr`]: a one-pass frame rendered straight into its EXR, row of tiles by row.
//! - [`frames`]: frame lists ("1-48", "1-48:2", "1,5,9") and `out_####.exr` output names.
//! - [`film`]: float channels, EXR and PNG output, tone mapping for previews.
//! - [`exr_stream`]: a frame's EXR written band by band, in bounded memory (the same bytes).
//! - [`denoise`]: the denoiser's features (albedo, normal) and OIDN, loaded at run time.
//! - [`image_metrics`]: relMSE, RMSE, mean luminance, box downsampling — the one definition.
//! - [`settings`], [`stats`]: what to render, and what rendering it took.
//! - [`wire`]: the byte form of a rendered tile, shared by workers and the coordinator.
//!
//! Not here: async, gRPC, the command line, job scheduling, storage and HTTP. The optional
//! features `cli` (clap) and `schema` (utoipa) derive the flags and the OpenAPI schema from
//! [`settings::RenderSettings`], so there is one definition of the settings.

pub mod bvh;
pub mod camera;
pub mod consistency;
pub mod denoise;
pub mod direct;
pub mod film;
/// The band writer lives with the film whose file it writes (`film/exr_stream.rs`).
pub use film::exr_stream;
pub mod frames;
pub mod image_metrics;
pub mod integrator;
pub mod passes;
pub mod rect;
pub mod render;
pub mod render_to_exr;
pub mod sampling;
pub mod scene;
pub mod settings;
pub mod stats;
pub mod tile;
pub mod wire;

pub use integrator::TileOutput;
pub use passes::render_tile_pass;
pub use rect::{Rect, plan_tiles};
pub use render::{Frame, FrameOptions, render_frame, render_pass};
pub use scene::{FrameTime, Limits, LoadOptions, Scene, SceneError};
pub use settings::{Method, RenderSettings};
pub use tile::render_tile;
