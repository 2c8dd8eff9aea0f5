//! The hemifarm renderer, as a library, and (in `src/bin`) the `hemifarm-worker` binary.
//!
//! It implements the paper "a better calculation of the ambient term" (hemisphere cells
//! uniform in z and azimuth, an intersection cache re-projected from neighbouring pixels, 2×2
//! super-cells, explicit direct light) next to a path tracer that serves as baseline and
//! reference.
//!
//! # Layout
//! - [`scene`]: glTF → triangles, materials, lights, camera, background; errors name the fault.
//! - [`bvh`]: closest-hit and occlusion queries on an obvhs CWBVH.
//! - [`camera`]: the pinhole camera.
//! - [`sampling`]: the deterministic counter-based RNG and the warps.
//! - [`direct`]: light sampling (next-event estimation, stratified shadow rays).
//! - [`integrator`]: [`integrator::path`] (baseline) and [`integrator::hemicache`] (the paper).
//! - [`tile`]: `render_tile(scene, settings, rect)`, the unit of work everywhere.
//! - [`render`]: a whole frame on a local thread pool.
//! - [`film`]: float channels, EXR and PNG output.
//! - [`settings`], [`stats`]: what to render, and what rendering it took.
//! - [`service`]: the gRPC worker side (sessions, scene cache, tile execution).
//! - [`logging`], [`health`]: `--log-format`, and the worker's `/healthz` `/readyz` endpoint.
//!
//! Not here: job scheduling, storage and HTTP — that is the coordinator's.

pub mod bvh;
pub mod camera;
pub mod direct;
pub mod film;
pub mod health;
pub mod integrator;
pub mod logging;
pub mod metrics;
pub mod render;
pub mod sampling;
pub mod scene;
pub mod service;
pub mod settings;
pub mod stats;
pub mod tile;

pub use render::{Frame, FrameOptions, render_frame};
pub use scene::{LoadOptions, Scene, SceneError};
pub use settings::{Method, RenderSettings};
pub use tile::{Rect, TileOutput, render_tile};
