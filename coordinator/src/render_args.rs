//! The render flags shared by `hemifarm render`, `hemifarm submit` and `hemifarm bench`.

use clap::{Args, ValueEnum};
use worker::settings::{LightRemoval, Method, Projection, RenderSettings, ReuseGuard, Walk};

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum MethodArg {
    Path,
    Hemicache,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum LightRemovalArg {
    Exact,
    Clip,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum WalkArg {
    Serpentine,
    Hilbert,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ReuseGuardArg {
    None,
    Plane,
    Occlusion,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ProjectionArg {
    Atan2,
    Fast,
}

/// What to render; every flag maps onto one field of `RenderSettings`.
#[derive(Args, Clone, Debug)]
pub struct RenderArgs {
    /// Image width (default: the scene's extras.resolution, else 512 at the camera's aspect).
    #[arg(long)]
    pub width: Option<u32>,
    /// Image height.
    #[arg(long)]
    pub height: Option<u32>,
    /// Integrator.
    #[arg(long, value_enum, default_value = "path")]
    pub method: MethodArg,
    /// Samples (camera rays) per pixel (default: 64 for path, 1 for hemicache).
    #[arg(long)]
    pub spp: Option<u32>,
    /// Maximum path length in segments (Mitsuba's max_depth; the paper's baseline is 5).
    #[arg(long, default_value_t = 64)]
    pub max_depth: u32,
    /// Seed of every random stream.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Camera node to render (depth-first order; default the first perspective camera).
    #[arg(long)]
    pub camera: Option<u32>,
    /// Hemicache: cells along z = cos θ.
    #[arg(long, default_value_t = 32)]
    pub cells_z: u32,
    /// Hemicache: cells along azimuth.
    #[arg(long, default_value_t = 64)]
    pub cells_phi: u32,
    /// Hemicache: path segments traced from each cell ray's hit (default max-depth − 1).
    #[arg(long)]
    pub hemi_depth: Option<u32>,
    /// Hemicache: cache points per tile (default 2 × cells, the paper).
    #[arg(long)]
    pub cache_capacity: Option<u32>,
    /// Hemicache: super-cell edge in cells (2 = the paper's 2×2; 1 disables).
    #[arg(long, default_value_t = 2)]
    pub supercell: u32,
    /// Hemicache: shadow rays per area light for direct light (the paper: 10).
    #[arg(long, default_value_t = 10)]
    pub shadow_rays: u32,
    /// Hemicache: how emitters are kept out of the hemisphere.
    #[arg(long, value_enum, default_value = "exact")]
    pub light_removal: LightRemovalArg,
    /// Hemicache: pixel walk inside a tile.
    #[arg(long, value_enum, default_value = "serpentine")]
    pub walk: WalkArg,
    /// Hemicache: when a cache point may be reused (none = the paper).
    #[arg(long, value_enum, default_value = "plane")]
    pub reuse_guard: ReuseGuardArg,
    /// Hemicache: cache-point projection (atan2 = the paper's).
    #[arg(long, value_enum, default_value = "fast")]
    pub projection: ProjectionArg,
    /// Hemicache: paths traced from each new cell ray's hit, averaged (the paper: 1).
    #[arg(long, default_value_t = 1)]
    pub cell_paths: u32,
    /// Hemicache: refine a hemisphere when fewer than this fraction of its super-cells are
    /// usable (0 = off).
    #[arg(long, default_value_t = 0.0)]
    pub refine_threshold: f32,
}

impl RenderArgs {
    pub fn settings(&self) -> RenderSettings {
        RenderSettings {
            width: self.width,
            height: self.height,
            method: match self.method {
                MethodArg::Path => Method::Path,
                MethodArg::Hemicache => Method::Hemicache,
            },
            spp: self.spp,
            seed: self.seed,
            max_depth: self.max_depth,
            camera: self.camera,
            cells_z: self.cells_z,
            cells_phi: self.cells_phi,
            hemi_depth: self.hemi_depth,
            cache_capacity: self.cache_capacity,
            supercell: self.supercell,
            shadow_rays: self.shadow_rays,
            light_removal: match self.light_removal {
                LightRemovalArg::Exact => LightRemoval::Exact,
                LightRemovalArg::Clip => LightRemoval::Clip,
            },
            walk: match self.walk {
                WalkArg::Serpentine => Walk::Serpentine,
                WalkArg::Hilbert => Walk::Hilbert,
            },
            reuse_guard: match self.reuse_guard {
                ReuseGuardArg::None => ReuseGuard::None,
                ReuseGuardArg::Plane => ReuseGuard::Plane,
                ReuseGuardArg::Occlusion => ReuseGuard::Occlusion,
            },
            projection: match self.projection {
                ProjectionArg::Atan2 => Projection::Atan2,
                ProjectionArg::Fast => Projection::Fast,
            },
            cell_paths: self.cell_paths,
            refine_threshold: self.refine_threshold,
        }
    }
}
