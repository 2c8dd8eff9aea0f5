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
    Visibility,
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
    /// Samples (camera rays) per pixel (default: 64 for path, 8 for hemicache, whose samples on one
    /// surface share a hemisphere).
    #[arg(long)]
    pub spp: Option<u32>,
    /// Maximum path length in segments (default 64, Mitsuba's max_depth; the paper's baseline is 5).
    #[arg(long)]
    pub max_depth: Option<u32>,
    /// Seed of every random stream (default 0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Camera node to render (depth-first order; default the first perspective camera).
    #[arg(long)]
    pub camera: Option<u32>,
    /// Hemicache: cells along z = cos θ (default 16).
    #[arg(long)]
    pub cells_z: Option<u32>,
    /// Hemicache: cells along azimuth (default 32).
    #[arg(long)]
    pub cells_phi: Option<u32>,
    /// Hemicache: path segments traced from each cell ray's hit (default max-depth − 1).
    #[arg(long)]
    pub hemi_depth: Option<u32>,
    /// Hemicache: cache points per tile (default 2 × cells, the paper).
    #[arg(long)]
    pub cache_capacity: Option<u32>,
    /// Hemicache: super-cell edge in cells (default 2 = the paper's 2×2; 1 disables).
    #[arg(long)]
    pub supercell: Option<u32>,
    /// Hemicache: shadow rays per area light and pixel, split over its samples (default and the paper: 10).
    #[arg(long)]
    pub shadow_rays: Option<u32>,
    /// Hemicache: how emitters are kept out of the hemisphere (default exact; clip = the paper).
    #[arg(long, value_enum)]
    pub light_removal: Option<LightRemovalArg>,
    /// Hemicache: pixel walk inside a tile (default serpentine).
    #[arg(long, value_enum)]
    pub walk: Option<WalkArg>,
    /// Hemicache: when a cache point may be reused (default visibility; none = the paper).
    #[arg(long, value_enum)]
    pub reuse_guard: Option<ReuseGuardArg>,
    /// Hemicache: cache-point projection (default fast; atan2 = the paper's).
    #[arg(long, value_enum)]
    pub projection: Option<ProjectionArg>,
    /// Hemicache: paths traced from each new cell ray's hit, averaged (the paper: 1).
    #[arg(long)]
    pub cell_paths: Option<u32>,
    /// Hemicache: give every camera sample its own hemisphere, even where samples of a pixel hit
    /// the same surface (by default they share one).
    #[arg(long)]
    pub no_shared_hemispheres: bool,
}

impl RenderArgs {
    /// The settings these flags describe; flags not given keep `RenderSettings::default()`.
    pub fn settings(&self) -> RenderSettings {
        let d = RenderSettings::default();
        RenderSettings {
            width: self.width,
            height: self.height,
            method: match self.method {
                MethodArg::Path => Method::Path,
                MethodArg::Hemicache => Method::Hemicache,
            },
            spp: self.spp,
            seed: self.seed.unwrap_or(d.seed),
            max_depth: self.max_depth.unwrap_or(d.max_depth),
            camera: self.camera,
            cells_z: self.cells_z.unwrap_or(d.cells_z),
            cells_phi: self.cells_phi.unwrap_or(d.cells_phi),
            hemi_depth: self.hemi_depth,
            cache_capacity: self.cache_capacity,
            supercell: self.supercell.unwrap_or(d.supercell),
            shadow_rays: self.shadow_rays.unwrap_or(d.shadow_rays),
            light_removal: match self.light_removal {
                None => d.light_removal,
                Some(LightRemovalArg::Exact) => LightRemoval::Exact,
                Some(LightRemovalArg::Clip) => LightRemoval::Clip,
            },
            walk: match self.walk {
                None => d.walk,
                Some(WalkArg::Serpentine) => Walk::Serpentine,
                Some(WalkArg::Hilbert) => Walk::Hilbert,
            },
            reuse_guard: match self.reuse_guard {
                None => d.reuse_guard,
                Some(ReuseGuardArg::None) => ReuseGuard::None,
                Some(ReuseGuardArg::Plane) => ReuseGuard::Plane,
                Some(ReuseGuardArg::Visibility) => ReuseGuard::Visibility,
                Some(ReuseGuardArg::Occlusion) => ReuseGuard::Occlusion,
            },
            projection: match self.projection {
                None => d.projection,
                Some(ProjectionArg::Atan2) => Projection::Atan2,
                Some(ProjectionArg::Fast) => Projection::Fast,
            },
            cell_paths: self.cell_paths.unwrap_or(d.cell_paths),
            share_hemispheres: !self.no_shared_hemispheres && d.share_hemispheres,
        }
    }
}
