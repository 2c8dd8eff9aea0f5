//! A job as stored: its row ([`JobRecord`]), its finished tiles ([`TileRecord`]) and the waves
//! of an open plan ([`WaveRecord`]); the stored settings text.

use super::{Constraints, JobState};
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
/// job renders a list of frames, plus the [`Constraints`]' fields when it has any. Without
/// either it is the settings' JSON alone, as it always was.
pub fn settings_record(settings: &RenderSettings, frames: Option<&[u32]>, constraints: &Constraints) -> serde_json::Result<String> {
    let mut v = serde_json::to_value(settings)?;
    if let Some(obj) = v.as_object_mut() {
        if let Some(f) = frames {
            obj.insert("frames".into(), serde_json::to_value(f)?);
        }
        if let serde_json::Value::Object(c) = serde_json::to_value(constraints)? {
            obj.extend(c);
        }
    }
    serde_json::to_string(&v)
}

/// What a stored settings text holds, split apart.
pub(super) struct StoredSettings {
    pub render: RenderSettings,
    pub frames: Option<Vec<u32>>,
    pub constraints: Constraints,
    /// The render settings' JSON, sent to workers.
    pub json: Arc<str>,
}

/// A stored settings text split back into its parts.
pub(super) fn split_settings(text: &str) -> Result<StoredSettings, serde_json::Error> {
    let mut v: serde_json::Value = serde_json::from_str(text)?;
    let mut extra = serde_json::Map::new();
    if let Some(o) = v.as_object_mut() {
        for k in ["frames", "after", "max_workers", "requires"] {
            if let Some(x) = o.remove(k) {
                extra.insert(k.into(), x);
            }
        }
    }
    let frames = match extra.remove("frames") {
        Some(f) => Some(serde_json::from_value::<Vec<u32>>(f)?),
        None => None,
    };
    let plain = frames.is_none() && extra.is_empty();
    let constraints: Constraints = serde_json::from_value(serde_json::Value::Object(extra))?;
    let render: RenderSettings = serde_json::from_value(v)?;
    let json: Arc<str> = if plain { Arc::from(text) } else { Arc::from(serde_json::to_string(&render)?.as_str()) };
    Ok(StoredSettings { render, frames, constraints, json })
}
