//! A job's work plan: every (frame, pass, tile) it renders, numbered by one flat index.
//!
//! The scheduler and the store only know a job's work as `u32` indices (store rows stay
//! `(job, idx)`); the plan maps an index to its frame, pass and rectangle. Items are laid out
//! frame after frame, pass after pass within a frame, and in each pass the tiles of that
//! pass's grid ([`plan_pass_tiles`], shifted per pass) row by row. A one-frame, one-pass job's
//! plan is exactly [`hemifarm_render::plan_tiles`], so jobs stored before frames and passes
//! existed resume with the same indices.

use hemifarm_render::Rect;
use hemifarm_render::passes::plan_pass_tiles;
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
    /// Passes per frame.
    pub passes: u32,
    /// Whether frames are the passes' mean with `variance` and `passes` channels (as
    /// `hemifarm render` does for `passes` > 1) rather than one pass blitted.
    pub progressive: bool,
    pub items: Vec<WorkItem>,
    /// Per frame slot, per pass: the range of item indices.
    pub pass_ranges: Vec<Vec<Range<u32>>>,
}

impl Plan {
    pub fn new(width: u32, height: u32, tile: u32, frames: Vec<Option<u32>>, passes: u32, progressive: bool) -> Plan {
        let passes = passes.max(1);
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
        Plan { frames, passes, progressive, items, pass_ranges }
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

    /// The item indices of frame slot `slot`, every pass.
    pub fn frame_range(&self, slot: usize) -> Range<u32> {
        let r = &self.pass_ranges[slot];
        r.first().map_or(0, |a| a.start)..r.last().map_or(0, |b| b.end)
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
        let p = Plan::new(100, 70, 32, vec![None], 1, false);
        let rects: Vec<Rect> = p.items.iter().map(|i| i.rect).collect();
        assert_eq!(rects, hemifarm_render::plan_tiles(100, 70, 32));
        let p = Plan::new(100, 70, 32, vec![Some(1), Some(2), Some(5)], 3, true);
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
        assert_eq!(p.frame_range(1), p.pass_ranges[1][0].start..p.pass_ranges[1][2].end);
    }
}
