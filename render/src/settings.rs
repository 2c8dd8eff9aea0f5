//! Render settings: one struct for the CLI flags (feature `cli`), the HTTP API's `settings`
//! JSON, its OpenAPI schema (feature `schema`) and the gRPC assignment, so a job means the same
//! thing wherever it runs. Unknown fields are refused. Defaults live in [`DEFAULT_SETTINGS`] and
//! limits in [`crate::settings::limits`]; nothing else repeats them.

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Path tracing with next-event estimation (the baseline and reference).
    #[default]
    Path,
    /// The paper's hemisphere cache.
    Hemicache,
}

impl Method {
    pub fn name(&self) -> &'static str {
        match self {
            Method::Path => "path",
            Method::Hemicache => "hemicache",
        }
    }
}

/// How light sources are kept out of the hemisphere, since direct light is computed explicitly.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum LightRemoval {
    /// Cells exclude emitted radiance at their hit point (next-event estimation counts it).
    #[default]
    Exact,
    /// The paper: clip each cell's radiance to 1 per channel (biased; for comparison).
    Clip,
}

/// The order pixels of a tile are visited in, which decides what the cache holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Walk {
    /// Rows alternating left-to-right and right-to-left.
    #[default]
    Serpentine,
    /// A Hilbert curve over the tile.
    Hilbert,
}

/// When a cache point may be reused at a new hemisphere (ESTIMATOR.md "What a cache point
/// holds and when it may be reused").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum ReuseGuard {
    /// The paper: closest point per cell, only facing and horizon tests.
    None,
    /// Also refuse points traced from a hemisphere centre farther from the new point than
    /// a quarter of the point's distance (a parallax bound: what was visible from there is
    /// visible from here unless an occluder sits within about 14° of the line of sight).
    Plane,
    /// Parallax, and reuse only points traced from the same visibility cluster: consecutive
    /// hemisphere centres that see each other (one shadow ray per hemisphere, a few when the
    /// walk crosses a wall). Stops light leaking through thin walls at a fraction of the
    /// occlusion guard's cost.
    #[default]
    Visibility,
    /// Also cast an occlusion ray from the new point to each kept point (exact, costs rays).
    Occlusion,
}

/// How the hemicache uses its cached points (docs/HEMICACHE.md "Control-variate reuse").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Reuse {
    /// The paper: cached points fill cells in place of traced rays (biased where x cannot see
    /// them; error correlated between neighbouring pixels).
    #[default]
    Paper,
    /// The cache as a control variate: H(x) + ρ (L(ω) − g(ω)), g the cache's radiance over the
    /// super-cells, H its exact cosine integral, ω one cosine-sampled path per sample. Unbiased
    /// whatever the cache holds; neighbouring pixels' errors are uncorrelated.
    Control,
    /// Spatial resampling of neighbouring pixels' first-bounce hits as a reconnection shift
    /// (ReSTIR GI; pairwise MIS of GRIS / ReSTIR PT): unbiased, one shadow ray per winner
    /// (docs/HEMICACHE.md "ReSTIR reuse").
    Restir,
}

/// How a cache point is mapped to its cell (the paper's future work: table lookup etc.).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Projection {
    /// z = ω·n, φ = atan2 — the paper's two square roots and an arctangent.
    Atan2,
    /// A polynomial atan2 and one reciprocal square root.
    #[default]
    Fast,
}

/// How the denoiser takes the film's albedo and normal (docs/DENOISE.md, "One filter or three").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum DenoiseAux {
    /// Each feature denoised by its own OIDN filter first, then the beauty with `cleanAux`
    /// (OIDN's advice for noisy features): three network evaluations.
    #[default]
    Prefiltered,
    /// The features as rendered, into the beauty filter alone: a fifth to an eighth of the
    /// cost, 0.8–2.4× the error at equal samples (docs/DENOISE.md's measurement).
    Raw,
}

/// What to render. Every field is optional in JSON and on the command line; what is not given
/// keeps [`DEFAULT_SETTINGS`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields, default)]
pub struct RenderSettings {
    /// Image width (default: the scene's extras.resolution, else 512 at the camera's aspect).
    #[cfg_attr(feature = "cli", arg(long))]
    pub width: Option<u32>,
    /// Image height (default: as for width).
    #[cfg_attr(feature = "cli", arg(long))]
    pub height: Option<u32>,
    /// Integrator.
    #[cfg_attr(feature = "cli", arg(long, value_enum, default_value_t = DEFAULT_SETTINGS.method))]
    pub method: Method,
    /// Samples (camera rays) per pixel (default: 64 for path, 8 for hemicache, whose samples on
    /// one surface share a hemisphere).
    #[cfg_attr(feature = "cli", arg(long))]
    pub spp: Option<u32>,
    /// Seed of every random stream.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = DEFAULT_SETTINGS.seed))]
    pub seed: u64,
    /// Maximum path length in segments (Mitsuba's max_depth; 64 matches the reference, the
    /// paper's baseline is 5).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = DEFAULT_SETTINGS.max_depth))]
    pub max_depth: u32,
    /// Camera node to render (depth-first order; default the first perspective camera).
    #[cfg_attr(feature = "cli", arg(long))]
    pub camera: Option<u32>,
    /// Camera position X,Y,Z (with `look_at`: replaces the scene's camera, or the automatic
    /// one of a scene without camera).
    #[cfg_attr(feature = "cli", arg(long, value_parser = parse_vec3, allow_hyphen_values = true, requires = "look_at"))]
    #[cfg_attr(feature = "schema", schema(value_type = Option<Vec<f32>>))]
    pub look_from: Option<[f32; 3]>,
    /// The point the camera looks at, X,Y,Z (with `look_from`; +Y is up).
    #[cfg_attr(feature = "cli", arg(long, value_parser = parse_vec3, allow_hyphen_values = true, requires = "look_from"))]
    #[cfg_attr(feature = "schema", schema(value_type = Option<Vec<f32>>))]
    pub look_at: Option<[f32; 3]>,
    /// Vertical field of view in degrees (default: the scene camera's).
    #[cfg_attr(feature = "cli", arg(long))]
    pub fov: Option<f32>,

    // --- hemicache ---------------------------------------------------------------------------
    /// Hemicache: cells along z = cos θ.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = DEFAULT_SETTINGS.cells_z))]
    pub cells_z: u32,
    /// Hemicache: cells along azimuth.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = DEFAULT_SETTINGS.cells_phi))]
    pub cells_phi: u32,
    /// Hemicache: path segments traced from each cell ray's hit (default max_depth − 1).
    #[cfg_attr(feature = "cli", arg(long))]
    pub hemi_depth: Option<u32>,
    /// Hemicache: cache points kept per tile (default 2 × cells, the paper; 128 with `reuse control`).
    #[cfg_attr(feature = "cli", arg(long))]
    pub cache_capacity: Option<u32>,
    /// Hemicache: super-cell edge in cells (2 → the paper's 2×2 super-cells; 1 disables them).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = DEFAULT_SETTINGS.supercell))]
    pub supercell: u32,
    /// Hemicache: shadow rays per area light and pixel for the explicit direct term (the paper:
    /// 10), shared among the pixel's camera samples (at least one each).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = DEFAULT_SETTINGS.shadow_rays))]
    pub shadow_rays: u32,
    /// Hemicache: how emitters are kept out of the hemisphere (clip = the paper).
    #[cfg_attr(feature = "cli", arg(long, value_enum, default_value_t = DEFAULT_SETTINGS.light_removal))]
    pub light_removal: LightRemoval,
    /// Hemicache: pixel walk inside a tile.
    #[cfg_attr(feature = "cli", arg(long, value_enum, default_value_t = DEFAULT_SETTINGS.walk))]
    pub walk: Walk,
    /// Hemicache: when a cache point may be reused (none = the paper).
    #[cfg_attr(feature = "cli", arg(long, value_enum, default_value_t = DEFAULT_SETTINGS.reuse_guard))]
    pub reuse_guard: ReuseGuard,
    /// Hemicache: cache-point projection (atan2 = the paper's).
    #[cfg_attr(feature = "cli", arg(long, value_enum, default_value_t = DEFAULT_SETTINGS.projection))]
    pub projection: Projection,
    /// Hemicache: paths traced from each new cell ray's hit, averaged (the paper: 1). A traced
    /// cell is reused by many pixels, so refining its value is cheap per pixel.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = DEFAULT_SETTINGS.cell_paths))]
    pub cell_paths: u32,
    /// Hemicache: camera samples of one pixel that hit the same surface share one hemisphere
    /// (each still gets its own direct light). On the command line, `--no-shared-hemispheres`
    /// gives every sample its own.
    #[cfg_attr(feature = "cli", arg(long = "no-shared-hemispheres", action = clap::ArgAction::SetFalse))]
    pub share_hemispheres: bool,
    /// Hemicache: K → K×K interleaved caches per tile (Keller & Heidrich 2001): pixel (x, y)
    /// uses cache (x mod K, y mod K), so the error a cached path leaves is spread over a
    /// K-pixel pattern instead of a tile-sized blotch (1: one cache per tile, the paper; the
    /// default 3 is the most efficient at the 8×8 scale in docs/HEMICACHE.md's error budget).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = DEFAULT_SETTINGS.interleave))]
    pub interleave: u32,
    /// Hemicache: probability that a super-cell the cache could fill is traced afresh anyway
    /// (stochastic refresh: bounds how long one cached path keeps lighting its neighbours).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = DEFAULT_SETTINGS.refresh))]
    pub refresh: f32,
    /// Hemicache: a cache point gets one more continuation path every R times it fills a
    /// cell (0: never), and every pixel that used it takes the point's final mean at the end
    /// of the tile, so the paths reused most are averaged most (docs/HEMICACHE.md "Reuse-driven
    /// refinement").
    #[cfg_attr(feature = "cli", arg(long, default_value_t = DEFAULT_SETTINGS.refine_every))]
    pub refine_every: u32,
    /// Hemicache: with K×K interleaved caches, the ray that fills a super-cell in cache q is
    /// jittered within stratum q of a K×K split of the super-cell (rotated per super-cell and
    /// seed), so the K² caches sample each super-cell stratified, not independently (default
    /// on: docs/HEMICACHE.md "Stratified interleaved caches"; `--stratify-interleave false` is
    /// the independent caches of before).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = DEFAULT_SETTINGS.stratify_interleave, action = clap::ArgAction::Set))]
    pub stratify_interleave: bool,
    /// Hemicache with passes: about this many pixels of the frame are also shaded without the
    /// cache (every super-cell traced, an unbiased estimate), and the passes' mean difference
    /// there estimates the cache's bias, which `estimated_relmse` then includes (0: none, and
    /// the estimate sees variance only). A probe costs about 7 pixels' work per pass (docs/HEMICACHE.md).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = DEFAULT_SETTINGS.bias_probes))]
    pub bias_probes: u32,
    /// Hemicache: how cached points are used (paper = the paper's rule; control = as a control
    /// variate for one path-traced direction per sample, unbiased). Left out of JSON when
    /// `paper`, so settings written before it existed stay the same.
    #[cfg_attr(feature = "cli", arg(long, value_enum, default_value_t = DEFAULT_SETTINGS.reuse))]
    #[serde(skip_serializing_if = "Reuse::is_paper")]
    pub reuse: Reuse,

    // --- progressive passes (frame level; a tile is rendered for one pass at a time) --------
    /// Independent passes (own seed, own tile-grid offset) averaged into the image (default 1;
    /// with `target_error` or `time_limit`, the most passes to render).
    #[cfg_attr(feature = "cli", arg(long))]
    pub passes: Option<u32>,
    /// Keep adding passes until the estimated relMSE of their mean is at most this.
    #[cfg_attr(feature = "cli", arg(long))]
    pub target_error: Option<f64>,
    /// End the frame, denoise included, within this many seconds (on a farm, counted from the
    /// job's first lease): its passes ramp up from 1 spp to `spp` (1, 1, 2, 4, …) and no pass
    /// starts that is predicted to end after it (docs/DENOISE.md "Time limits that hold").
    #[cfg_attr(feature = "cli", arg(long))]
    pub time_limit: Option<f64>,
    /// With `target_error`: after the first passes, render further passes only on tiles whose
    /// own estimate is above the target (`--no-adaptive`: every tile, every pass).
    #[cfg_attr(feature = "cli", arg(long = "no-adaptive", action = clap::ArgAction::SetFalse))]
    pub adaptive: bool,

    // --- animation ---------------------------------------------------------------------------
    /// Animation frame to render, at time frame / fps (default: the rest pose, unanimated).
    #[cfg_attr(feature = "cli", arg(long))]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<u32>,
    /// Frames per second that map frames to animation time (default: the scene's extras.fps,
    /// else 24).
    #[cfg_attr(feature = "cli", arg(long))]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fps: Option<f32>,
    /// Hemicache: carry each tile's caches across the frames f with the same ⌊f / K⌋, filtered
    /// for what moved (1: every frame starts empty; docs/ANIMATION.md "A cache across frames").
    #[cfg_attr(feature = "cli", arg(long, default_value_t = DEFAULT_SETTINGS.temporal_chunk))]
    #[serde(skip_serializing_if = "is_one")]
    pub temporal_chunk: u32,

    // --- output ------------------------------------------------------------------------------
    /// Denoise the finished frame with Intel Open Image Denoise (RT filter, HDR, prefiltered
    /// albedo and normal): R, G, B become the denoised beauty, `noisy.R/G/B` keep the raw one.
    /// Needs the OIDN library at run time (see `docs/DENOISE.md`); an error if it is missing.
    /// Left out of JSON when false, so settings written before it existed stay the same.
    #[cfg_attr(feature = "cli", arg(long))]
    #[serde(skip_serializing_if = "is_false")]
    pub denoise: bool,
    /// With `denoise`: the features prefiltered (three filters) or raw (one, faster).
    #[cfg_attr(feature = "cli", arg(long, value_enum, default_value_t = DEFAULT_SETTINGS.denoise_aux))]
    #[serde(skip_serializing_if = "DenoiseAux::is_prefiltered")]
    pub denoise_aux: DenoiseAux,
}

fn is_false(b: &bool) -> bool {
    !*b
}

fn is_one(k: &u32) -> bool {
    *k == 1
}

impl Reuse {
    fn is_paper(&self) -> bool {
        *self == Reuse::Paper
    }
}

impl DenoiseAux {
    fn is_prefiltered(&self) -> bool {
        *self == DenoiseAux::Prefiltered
    }
}

/// The defaults of every setting (what `RenderSettings::default()` and the flags start from).
pub const DEFAULT_SETTINGS: RenderSettings = RenderSettings {
    width: None,
    height: None,
    method: Method::Path,
    spp: None,
    seed: 0,
    max_depth: 64,
    camera: None,
    look_from: None,
    look_at: None,
    fov: None,
    cells_z: 16,
    cells_phi: 32,
    hemi_depth: None,
    cache_capacity: None,
    supercell: 2,
    shadow_rays: 10,
    light_removal: LightRemoval::Exact,
    walk: Walk::Serpentine,
    reuse_guard: ReuseGuard::Visibility,
    projection: Projection::Fast,
    cell_paths: 1,
    share_hemispheres: true,
    interleave: 3,
    refresh: 0.0,
    refine_every: 0,
    stratify_interleave: true,
    bias_probes: 1024,
    reuse: Reuse::Paper,
    passes: None,
    target_error: None,
    time_limit: None,
    adaptive: true,
    denoise: false,
    denoise_aux: DenoiseAux::Prefiltered,
    frame: None,
    fps: None,
    temporal_chunk: 1,
};

impl Default for RenderSettings {
    fn default() -> Self {
        DEFAULT_SETTINGS
    }
}

mod chunk;
/// Hard limits that keep a single request from exhausting a machine (the coordinator may set
/// tighter ones with its flags). Every check of a setting's range uses these.
pub mod limits;
mod validate;
pub use validate::parse_vec3;

impl RenderSettings {
    /// Whether the frame is a mean of passes (more than one pass, or passes decided as they
    /// go) rather than one pass: `crate::passes::PassRule` and the tile renderer's bias probes
    /// both ask this.
    pub fn progressive(&self) -> bool {
        self.passes.unwrap_or(1) > 1 || self.target_error.is_some() || self.time_limit.is_some()
    }

    pub fn spp(&self) -> u32 {
        self.spp.unwrap_or(match self.method {
            Method::Path => 64,
            Method::Hemicache => 8,
        })
    }

    /// Shadow rays per area light for each camera sample: `shadow_rays` split over the samples.
    pub fn shadow_rays_per_sample(&self) -> u32 {
        self.shadow_rays.div_ceil(self.spp()).max(1)
    }

    pub fn hemi_depth(&self) -> u32 {
        self.hemi_depth.unwrap_or(self.max_depth.saturating_sub(1).max(1))
    }

    pub fn cells(&self) -> u32 {
        self.cells_z * self.cells_phi
    }

    pub fn cache_capacity(&self) -> u32 {
        let default = match self.reuse {
            Reuse::Paper => 2 * self.cells(),
            Reuse::Control | Reuse::Restir => limits::CONTROL_CACHE_CAPACITY,
        };
        self.cache_capacity.unwrap_or(default)
    }
}

#[cfg(test)]
mod tests;
