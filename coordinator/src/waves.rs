//! Waves: the next pass of a `target_error`/`time_limit` job's frames, decided by the same
//! [`PassRule`] `hemifarm render` applies, from the frame's passes so far.
//!
//! When every tile of a frame's last planned pass is durable, the scheduler hands the frame
//! here (on a thread of its own, like stitching): its new pass's tiles are read from
//! `tiles.bin` into the frame's accumulator (R, G, B only, all the rule looks at; rebuilt from
//! every pass after a restart), the rule gives the next pass's tiles or the frame's end, and
//! the new waves are committed to the store ([`Store::append_waves_now`]) before the
//! scheduler queues a tile of them. So the farm renders, tile for tile and pass for pass, what
//! `render_frame` renders, and its result is the same bits.
//!
//! `time_limit` counts wall time from the job's first lease (`started_at`), for every frame:
//! the farm's clock, not the renderer's, and the one input that is not deterministic. A frame
//! then ends with K passes and equals `hemifarm render --passes K`.

use crate::job::WaveRecord;
use crate::stitch::{StitchError, StitchTile, read_tiles};
use crate::store::Store;
use hemifarm_render::Rect;
use hemifarm_render::passes::{BIAS_CHANNELS, PassAccumulator, PassRule, plan_pass_tiles};
use hemifarm_render::settings::Method;
use std::path::PathBuf;

/// The frames of one job whose next wave is to be decided.
#[derive(Clone, Debug)]
pub struct WaveInput {
    pub width: u32,
    pub height: u32,
    pub tile: u32,
    pub method: Method,
    pub rule: PassRule,
    /// Unix seconds of the job's first lease (`time_limit` counts from it).
    pub started_at: f64,
    /// The plan's length: the first new wave starts there.
    pub plan_len: u32,
    pub frames: Vec<WaveFrame>,
    pub tiles_path: PathBuf,
}

/// One frame: its accumulator so far and the durable tiles it has not seen yet.
#[derive(Clone, Debug)]
pub struct WaveFrame {
    pub slot: u32,
    /// Passes planned (and durable): the pass to decide is this one.
    pub passes: u32,
    /// The frame's accumulator holding passes `0..acc_passes` (`None`: start from nothing).
    pub acc: Option<PassAccumulator>,
    pub acc_passes: u32,
    /// The tiles of passes `acc_passes..passes`.
    pub tiles: Vec<StitchTile>,
}

/// What was decided for one frame.
#[derive(Clone, Debug)]
pub struct Decided {
    pub slot: u32,
    /// The accumulator, holding every planned pass.
    pub acc: PassAccumulator,
    pub acc_passes: u32,
    pub estimated_relmse: Option<f64>,
    /// The next pass's tiles, or `None`: the frame is finished.
    pub wave: Option<WaveRecord>,
}

/// The channels the rule looks at: the mean and its variance, and the bias probes' term.
const RULE_CHANNELS: [&str; 7] = ["R", "G", "B", BIAS_CHANNELS[0], BIAS_CHANNELS[1], BIAS_CHANNELS[2], BIAS_CHANNELS[3]];

/// Feeds each frame's new tiles into its accumulator and applies the rule, `now` being the
/// Unix time of the decision. New waves are numbered from `plan_len`, in the frames' order.
pub fn decide(input: WaveInput, now: f64) -> Result<Vec<Decided>, StitchError> {
    let full = Rect { x: 0, y: 0, w: input.width, h: input.height };
    let elapsed = (now - input.started_at).max(0.0);
    let mut start = input.plan_len;
    let mut out = Vec::with_capacity(input.frames.len());
    for f in input.frames {
        let mut acc = f.acc.unwrap_or_else(|| PassAccumulator::new(full, &RULE_CHANNELS));
        read_tiles(&input.tiles_path, input.method, &f.tiles, |pass, tile| acc.add_weighted(&tile, input.rule.pass_weight(pass)))?;
        if f.passes == 1 {
            // The farm's clock counts from the job's first lease, so this is the first pass
            // with whatever waited before it: the frame still ends, after one pass.
            if let Some(w) = input.rule.below_minimum(elapsed, input.width as u64 * input.height as u64) {
                tracing::warn!(slot = f.slot, "{w}");
            }
        }
        let wave = input.rule.next_pass(&acc, input.width, input.height, input.tile, f.passes, elapsed).map(|selected| {
            let grid = plan_pass_tiles(input.width, input.height, input.tile, f.passes).len();
            let n = selected.len() as u32;
            let tiles = (selected.len() < grid).then(|| selected.into_iter().map(|(p, _)| p).collect());
            let w = WaveRecord { slot: f.slot, pass: f.passes, start, tiles };
            start += n;
            w
        });
        let estimated_relmse = acc.estimated_relmse();
        out.push(Decided { slot: f.slot, acc, acc_passes: f.passes, estimated_relmse, wave });
    }
    Ok(out)
}

/// [`decide`], then the new waves committed to the store: what the farm's wave thread runs.
pub fn decide_and_store(store: &Store, job_id: &str, input: WaveInput, now: f64) -> Result<Vec<Decided>, StitchError> {
    let decided = decide(input, now)?;
    let waves: Vec<WaveRecord> = decided.iter().filter_map(|d| d.wave.clone()).collect();
    if !waves.is_empty() {
        store.append_waves_now(job_id, &waves)?;
    }
    Ok(decided)
}
