//! A job's work plan: every (frame, pass, tile) it renders, numbered by one flat index.
//!
//! The scheduler and the store only know a job's work as `u32` indices (store rows stay
//! `(job, idx)`); the plan maps an index to its frame, pass and rectangle. Items are laid out
//! frame after frame, pass after pass within a frame, and in each pass the tiles of that
//! pass's grid ([`plan_pass_tiles`], shifted per pass) row by row. A one-frame, one-pass job's
//! plan is exactly [`hemifarm_render::plan_tiles`], so jobs stored before frames and passes
//! existed resume with the same indices.
//!
//! A job whose passes are decided as they go (`target_error`, `time_limit`: an *open* plan)
//! starts with pass 0 of every frame and grows in *waves*: when a frame's last pass is
//! durable, the farm applies [`hemifarm_render::passes::PassRule`] and either appends the next
//! pass's tiles at the end of the plan ([`Plan::append_wave`], indices `len..len + n`) or
//! closes the frame ([`Plan::close`]). Appended waves are stored (`waves` table) before their
//! tiles are queued, so a restarted coordinator rebuilds the same plan, index for index.

use crate::job::WaveRecord;
use hemifarm_render::Rect;
use hemifarm_render::passes::{PassRule, plan_pass_tiles};
use std::ops::Range;

/// One unit of work: a tile of one pass of one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WorkItem {
    /// Position of the frame in the job's frame list.
    pub slot: u32,
    pub pass: u32,
    pub rect: Rect,
}

/// Every work item of a job, and where each frame's and pass's items are.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The frames, in the order given; `None` is the rest pose of a job without `frame(s)`.
    pub frames: Vec<Option<u32>>,
    /// Whether frames are the passes' mean with `variance` and `passes` channels (as
    /// `hemifarm render` does for `passes` > 1) rather than one pass blitted.
    pub progressive: bool,
    pub items: Vec<WorkItem>,
    /// Per frame slot, per pass: the range of item indices (a frame's ranges are adjacent in
    /// a fixed plan, interleaved with other frames' waves in an open one).
    pub pass_ranges: Vec<Vec<Range<u32>>>,
    /// Per frame slot: whether the frame may still get passes (waves).
    pub open: Vec<bool>,
    pub width: u32,
    pub height: u32,
    pub tile: u32,
}

/// A wave that does not fit the plan it is appended to (a stored plan that does not replay).
#[derive(Debug, thiserror::Error)]
#[error("wave of frame slot {slot}, pass {pass} at index {start}: {why}")]
pub struct WaveMismatch {
    pub slot: u32,
    pub pass: u32,
    pub start: u32,
    pub why: String,
}

impl Plan {
    /// The plan of a job with `rule`'s passes: every pass up front, or pass 0 alone when the
    /// rule decides passes as they go.
    pub fn new(width: u32, height: u32, tile: u32, frames: Vec<Option<u32>>, rule: &PassRule) -> Plan {
        let passes = if rule.is_open() { 1 } else { rule.max_passes.max(1) };
        let grids: Vec<Vec<Rect>> = (0..passes).map(|p| plan_pass_tiles(width, height, tile, p)).collect();
        let mut items = Vec::new();
        let mut pass_ranges = Vec::with_capacity(frames.len());
        for slot in 0..frames.len() as u32 {
            let mut ranges = Vec::with_capacity(passes as usize);
            for (pass, grid) in grids.iter().enumerate() {
                let start = items.len() as u32;
                items.extend(grid.iter().map(|&rect| WorkItem { slot, pass: pass as u32, rect }));
                ranges.push(start..items.len() as u32);
            }
            pass_ranges.push(ranges);
        }
        let open = vec![rule.is_open(); frames.len()];
        Plan { frames, progressive: rule.progressive(), items, pass_ranges, open, width, height, tile }
    }

    /// Appends a wave: the tiles `w.tiles` (positions in pass `w.pass`'s grid) of frame slot
    /// `w.slot`, which must be the frame's next pass, at index `w.start`, which must be the
    /// plan's end. Returns the new items' indices.
    pub fn append_wave(&mut self, w: &WaveRecord) -> Result<Range<u32>, WaveMismatch> {
        let bad = |why: String| WaveMismatch { slot: w.slot, pass: w.pass, start: w.start, why };
        let Some(ranges) = self.pass_ranges.get(w.slot as usize) else {
            return Err(bad(format!("the job has {} frame(s)", self.frames.len())));
        };
        if !self.open[w.slot as usize] || w.pass as usize != ranges.len() {
            return Err(bad(format!(
                "the frame's next pass is {} ({})",
                ranges.len(),
                if self.open[w.slot as usize] { "open" } else { "closed" }
            )));
        }
        if w.start as usize != self.items.len() {
            return Err(bad(format!("the plan ends at {}", self.items.len())));
        }
        let grid = plan_pass_tiles(self.width, self.height, self.tile, w.pass);
        let items: Vec<WorkItem> = match &w.tiles {
            None => grid.iter().map(|&rect| WorkItem { slot: w.slot, pass: w.pass, rect }).collect(),
            Some(positions) => positions
                .iter()
                .map(|&p| {
                    let &rect =
                        grid.get(p as usize).ok_or_else(|| bad(format!("tile {p} is outside the pass's grid of {}", grid.len())))?;
                    Ok(WorkItem { slot: w.slot, pass: w.pass, rect })
                })
                .collect::<Result<_, _>>()?,
        };
        if items.is_empty() {
            return Err(bad("a wave has at least one tile".into()));
        }
        self.items.extend(items);
        let range = w.start..self.items.len() as u32;
        self.pass_ranges[w.slot as usize].push(range.clone());
        Ok(range)
    }

    /// Frame slot `slot` gets no more passes.
    pub fn close(&mut self, slot: usize) {
        self.open[slot] = false;
    }

    /// Passes planned for frame slot `slot` so far.
    pub fn passes(&self, slot: usize) -> u32 {
        self.pass_ranges[slot].len() as u32
    }

    pub fn len(&self) -> usize {
        self.items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    pub fn item(&self, idx: u32) -> Option<&WorkItem> {
        self.items.get(idx as usize)
    }

    /// The item indices of frame slot `slot`, every pass, in pass order.
    pub fn frame_items(&self, slot: usize) -> impl Iterator<Item = u32> + '_ {
        self.pass_ranges[slot].iter().flat_map(|r| r.clone())
    }

    /// Items of frame slot `slot` planned so far.
    pub fn frame_len(&self, slot: usize) -> usize {
        self.pass_ranges[slot].iter().map(|r| r.len()).sum()
    }

    /// The slot of frame number `frame`, if the job renders it.
    pub fn slot_of(&self, frame: u32) -> Option<usize> {
        self.frames.iter().position(|&f| f == Some(frame))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_frame_one_pass_is_the_plain_grid_and_ranges_cover_every_item_once() {
        let fixed = |n| PassRule { max_passes: n, target_error: None, adaptive: true, time_limit: None, denoise: None, spp: 1 };
        let p = Plan::new(100, 70, 32, vec![None], &fixed(1));
        let rects: Vec<Rect> = p.items.iter().map(|i| i.rect).collect();
        assert_eq!(rects, hemifarm_render::plan_tiles(100, 70, 32));
        let p = Plan::new(100, 70, 32, vec![Some(1), Some(2), Some(5)], &fixed(3));
        let mut next = 0;
        for (slot, passes) in p.pass_ranges.iter().enumerate() {
            for (pass, r) in passes.iter().enumerate() {
                assert_eq!(r.start, next);
                assert_eq!(r.clone().collect::<Vec<_>>(), (r.start..r.end).collect::<Vec<_>>());
                assert_eq!(r.len(), plan_pass_tiles(100, 70, 32, pass as u32).len());
                for i in r.clone() {
                    assert_eq!((p.items[i as usize].slot, p.items[i as usize].pass), (slot as u32, pass as u32));
                }
                next = r.end;
            }
        }
        assert_eq!(next as usize, p.len());
        assert_eq!(p.slot_of(5), Some(2));
        assert_eq!(p.slot_of(3), None);
        assert_eq!(p.frame_items(1).collect::<Vec<_>>(), (p.pass_ranges[1][0].start..p.pass_ranges[1][2].end).collect::<Vec<_>>());
        assert!(p.open.iter().all(|o| !o));
    }

    #[test]
    fn an_open_plan_starts_at_pass_zero_and_grows_by_waves_that_must_fit() {
        let rule = PassRule { max_passes: 100, target_error: Some(0.01), adaptive: true, time_limit: None, denoise: None, spp: 1 };
        let mut p = Plan::new(64, 64, 16, vec![Some(1), Some(2)], &rule);
        assert_eq!((p.len(), p.passes(0), p.passes(1)), (32, 1, 1));
        assert!(p.progressive && p.open.iter().all(|&o| o));
        let grid = plan_pass_tiles(64, 64, 16, 1);
        let w = WaveRecord { slot: 1, pass: 1, start: 32, tiles: Some(vec![0, 3]) };
        assert_eq!(p.append_wave(&w).unwrap(), 32..34);
        assert_eq!((p.items[33].slot, p.items[33].pass, p.items[33].rect), (1, 1, grid[3]));
        assert_eq!(p.frame_items(1).collect::<Vec<_>>(), (16..32).chain(32..34).collect::<Vec<_>>());
        assert_eq!(p.frame_len(1), 18);
        // Not the frame's next pass, not the plan's end, outside the grid, empty, closed.
        for bad in [
            WaveRecord { slot: 1, pass: 1, start: 34, tiles: Some(vec![0]) },
            WaveRecord { slot: 0, pass: 1, start: 33, tiles: Some(vec![0]) },
            WaveRecord { slot: 0, pass: 1, start: 34, tiles: Some(vec![grid.len() as u32]) },
            WaveRecord { slot: 0, pass: 1, start: 34, tiles: Some(vec![]) },
            WaveRecord { slot: 2, pass: 1, start: 34, tiles: Some(vec![0]) },
        ] {
            assert!(p.append_wave(&bad).is_err(), "{bad:?}");
        }
        assert_eq!(p.len(), 34, "a refused wave changes nothing");
        assert_eq!(p.append_wave(&WaveRecord { slot: 0, pass: 1, start: 34, tiles: None }).unwrap(), 34..34 + grid.len() as u32);
        p.close(0);
        let end = p.len() as u32;
        assert!(p.append_wave(&WaveRecord { slot: 0, pass: 2, start: end, tiles: None }).is_err(), "a closed frame");
    }
}
