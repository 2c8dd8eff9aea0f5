//! A job as stored: its row ([`JobRecord`]), its finished tiles ([`TileRecord`]) and the waves
//! of an open plan ([`WaveRecord`]); the stored settings text.

use super::JobState;
use hemifarm_render::settings::RenderSettings;
use hemifarm_render::stats::RenderStats;
use std::sync::Arc;

/// A job as stored (one row of `jobs`).
#[derive(Clone, Debug)]
pub struct JobRecord {
    pub id: String,
    pub seq: i64,
    pub state: JobState,
    pub priority: i64,
    pub scene_hash: String,
    pub settings_json: String,
    pub tile_size: u32,
    pub width: u32,
    pub height: u32,
    pub created_at: f64,
    pub started_at: Option<f64>,
    pub finished_at: Option<f64>,
    pub error: Option<String>,
    pub triangles: u64,
    pub warnings_json: String,
    /// The API token name that submitted the job (None: an open farm, or from before owners).
    pub owner: Option<String>,
}

/// A finished tile as stored: where its pixels are and what it took.
#[derive(Clone, Debug)]
pub struct TileRecord {
    pub idx: u32,
    pub offset: u64,
    pub len: u32,
    /// CRC-32 of the bytes (None for rows stored before checksums existed).
    pub crc: Option<u32>,
    pub stats: RenderStats,
}

/// A wave as stored (one row of `waves`): the tiles of pass `pass` of frame slot `slot`
/// appended to an open plan at work index `start` (see [`Plan::append_wave`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WaveRecord {
    pub slot: u32,
    pub pass: u32,
    pub start: u32,
    /// Positions in the pass's grid (`plan_pass_tiles`), ascending; `None` for every tile.
    pub tiles: Option<Vec<u32>>,
}

/// The stored settings text: the render settings, plus `frames` (the frame numbers) when the
/// job renders a list of frames. Without a list it is the settings' JSON alone, as it always was.
pub fn settings_record(settings: &RenderSettings, frames: Option<&[u32]>) -> serde_json::Result<String> {
    let mut v = serde_json::to_value(settings)?;
    if let (Some(f), Some(obj)) = (frames, v.as_object_mut()) {
        obj.insert("frames".into(), serde_json::to_value(f)?);
    }
    serde_json::to_string(&v)
}

/// A stored settings text split back into (render settings, frame list, the settings' JSON
/// sent to workers).
pub(super) fn split_settings(text: &str) -> Result<(RenderSettings, Option<Vec<u32>>, Arc<str>), serde_json::Error> {
    let mut v: serde_json::Value = serde_json::from_str(text)?;
    let frames = match v.as_object_mut().and_then(|o| o.remove("frames")) {
        Some(f) => Some(serde_json::from_value::<Vec<u32>>(f)?),
        None => None,
    };
    let settings: RenderSettings = serde_json::from_value(v)?;
    let json: Arc<str> = if frames.is_some() { Arc::from(serde_json::to_string(&settings)?.as_str()) } else { Arc::from(text) };
    Ok((settings, frames, json))
}
