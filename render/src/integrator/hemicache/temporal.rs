//! The hemicache carried across the frames of a chunk (issue 22, item 1).
//!
//! With `temporal_chunk` K > 1, frames f with the same ⌊f / K⌋ form a chunk. A tile of frame f
//! starts from the caches (one per interleaved stratum, with their visibility clusters) that
//! the same tile of frame f − 1 ended with, filtered for what moved between the two frames; a
//! chunk's first frame starts empty, as every frame does without chunks. The state a tile starts
//! from is therefore a pure function of (scene, settings, tile, frame): the tiles of frames
//! ⌊f / K⌋·K … f − 1 rendered in turn. Whoever renders frame f's tile gets the same pixels: the
//! local frame loop keeps the state from the frame before ([`crate::render::render_frame_carried`]),
//! a farm worker that holds none renders the chunk's earlier frames of that tile first
//! ([`render_tile_chunk`]), and a coordinator restart changes nothing since nothing is kept there.
//!
//! Which carried points stay (Tawara et al. 2004, "Exploiting temporal coherence in final
//! gathering for dynamic scenes": records stay while nothing near them changed, and a
//! record is refreshed by age so what the tests miss cannot linger):
//! - any light that differs between the frames (moved, turned, changed) drops every point;
//! - a moved instance's box over both frames, grown by [`REACH`] × its diagonal, drops the points
//!   in it: on the moving node itself, or close enough that its bounce and contact shadow change;
//! - a point whose segment to a light passes through a moved box (grown by the light's radius,
//!   which makes the test hold for every point of an area light) is dropped: its shadow may change;
//! - a point whose tracing ray (from the hemisphere centre that traced it) passes through a
//!   moved box is dropped: that ray would now hit something else;
//! - a point traced [`MAX_AGE`] frames ago or earlier is dropped and traced anew, bounding the lag
//!   of a change only the point's later bounces saw.
//!
//! A kept point is the radiance leaving it in frame f − 1; under the tests above that is its
//! radiance in frame f but for what its later bounces saw of the moved object, an error that
//! lasts at most [`MAX_AGE`] frames. The cache's reuse is the paper's biased rule either way
//! (issue 20's consistent estimators, `--reuse control`, refuse `temporal_chunk`).

use super::cache::Cache;
use crate::integrator::TileOutput;
use crate::rect::Rect;
use crate::scene::{Light, Scene};
use crate::settings::{Method, RenderSettings};
use glam::Vec3A;
use obvhs::aabb::Aabb;
use std::collections::HashMap;

/// A moved instance's box is grown by this fraction of its diagonal: the neighbourhood whose
/// bounce light and contact shadow the object changes noticeably.
pub const REACH: f32 = 0.5;
/// A carried point is traced anew once it is this many frames old.
pub const MAX_AGE: u32 = 8;

/// The first frame of `frame`'s chunk of `k` frames.
pub fn chunk_start(frame: u32, k: u32) -> u32 {
    frame / k.max(1) * k.max(1)
}

/// Whether `settings` carry the hemicache across frames (a hemicache frame, `temporal_chunk` > 1).
pub fn carries(settings: &RenderSettings) -> bool {
    settings.temporal_chunk > 1 && settings.method == Method::Hemicache && settings.frame.is_some()
}

/// The frames of `settings.frame`'s chunk before it (empty without carry or at a chunk's start):
/// the frames whose tiles a tile of this frame is rendered after.
pub fn earlier_frames(settings: &RenderSettings) -> std::ops::Range<u32> {
    match settings.frame {
        Some(f) if carries(settings) => chunk_start(f, settings.temporal_chunk)..f,
        _ => 0..0,
    }
}

/// A frame loop's carried state: every tile's [`TileCarry`] after the frame last rendered, and
/// that frame's [`Motion`].
#[derive(Debug, Default)]
pub struct FrameCarry {
    pub motion: Option<Motion>,
    pub tiles: HashMap<Rect, TileCarry>,
}

impl FrameCarry {
    /// The frame every tile's state is the end of (`None`: nothing carried).
    pub fn frame(&self) -> Option<u32> {
        self.tiles.values().next().map(TileCarry::frame)
    }
}

/// One stratum's cache and its recent visibility clusters, as a tile's walk left them.
#[derive(Debug)]
pub(super) struct Stratum {
    pub(super) cache: Cache,
    pub(super) clusters: Vec<(Vec3A, Vec3A, u32)>,
}

/// What a tile's render starts from and ends with: each stratum's state (by stratum index)
/// and the next visibility cluster id (ids stay distinct across the frames of a chunk).
#[derive(Debug, Default)]
pub struct Carried {
    pub(super) strata: Vec<Option<Stratum>>,
    pub(super) next_cluster: u32,
}

impl Carried {
    pub(super) fn take(&mut self, q: usize) -> Option<Stratum> {
        self.strata.get_mut(q).and_then(Option::take)
    }

    pub(super) fn put(&mut self, q: usize, s: Stratum) {
        if self.strata.len() <= q {
            self.strata.resize_with(q + 1, || None);
        }
        self.strata[q] = Some(s);
    }
}

/// The parts of a frame that decide whether a carried point stays: each instance's world box
/// (by its first triangle) and each light's position, size and output.
#[derive(Clone, Debug)]
pub struct Motion {
    instances: Vec<(u32, Aabb)>,
    lights: Vec<LightSpot>,
}

/// A light as the filter sees it: a centre and a radius holding it, and what it emits.
#[derive(Clone, Copy, Debug, PartialEq)]
struct LightSpot {
    centre: Vec3A,
    radius: f32,
    /// Direction and cone (spots) and output: a change of any is a changed light.
    aim: Vec3A,
    output: Vec3A,
}

impl Motion {
    pub fn of(scene: &Scene) -> Motion {
        let instances = scene.bvh.instances().iter().filter(|p| p.to_object.is_some()).map(|p| (p.first, p.bounds)).collect();
        let lights = scene
            .lights
            .iter()
            .map(|l| match l {
                Light::Point { position, intensity } => LightSpot { centre: *position, radius: 0.0, aim: Vec3A::ZERO, output: *intensity },
                Light::Spot { position, direction, cos_outer, intensity } => {
                    LightSpot { centre: *position, radius: 0.0, aim: *direction * (2.0 + cos_outer), output: *intensity }
                }
                Light::Area { triangles, radiance, .. } => {
                    let mut b = Aabb::empty();
                    for &t in triangles {
                        for v in scene.bvh.vertices(t) {
                            b.extend(v);
                        }
                    }
                    LightSpot { centre: b.center(), radius: 0.5 * b.diagonal().length(), aim: Vec3A::ZERO, output: *radiance }
                }
            })
            .collect();
        Motion { instances, lights }
    }

    /// The boxes of what moved from `before` to `self`, each over both frames.
    fn moved_since(&self, before: &Motion) -> Vec<Aabb> {
        let mut moved = Vec::new();
        for &(first, now) in &self.instances {
            match before.instances.iter().find(|(f, _)| *f == first) {
                Some((_, then)) if then.min == now.min && then.max == now.max => {}
                Some((_, then)) => moved.push(now.union(then)),
                None => moved.push(now),
            }
        }
        for &(first, then) in &before.instances {
            if !self.instances.iter().any(|(f, _)| *f == first) {
                moved.push(then);
            }
        }
        moved
    }
}

/// A tile's state after one frame of a chunk: the frame, the strata, and when each cached point
/// was traced (by its position's bits, per stratum).
#[derive(Debug)]
pub struct TileCarry {
    frame: u32,
    carried: Carried,
    born: Vec<HashMap<[u32; 3], u32>>,
}

impl TileCarry {
    /// The frame this state is the end of.
    pub fn frame(&self) -> u32 {
        self.frame
    }
}

/// Whether segment a→b meets box `bx` (slabs; an axis the segment does not move along must
/// hold a within the slab).
fn segment_meets(a: Vec3A, b: Vec3A, bx: &Aabb) -> bool {
    let d = b - a;
    let (mut t0, mut t1) = (0.0f32, 1.0f32);
    for k in 0..3 {
        if d[k] == 0.0 {
            if a[k] < bx.min[k] || a[k] > bx.max[k] {
                return false;
            }
            continue;
        }
        let (u, v) = ((bx.min[k] - a[k]) / d[k], (bx.max[k] - a[k]) / d[k]);
        t0 = t0.max(u.min(v));
        t1 = t1.min(u.max(v));
        if t0 > t1 {
            return false;
        }
    }
    true
}

fn grown(b: &Aabb, by: f32) -> Aabb {
    Aabb::new(b.min - Vec3A::splat(by), b.max + Vec3A::splat(by))
}

/// `prev`'s strata filtered for frame `frame` (docs above): the points that stay, oldest first
/// as they were, with their clusters.
fn filter(prev: TileCarry, then: &Motion, now: &Motion, frame: u32) -> (Carried, Vec<HashMap<[u32; 3], u32>>) {
    let lights_changed = then.lights != now.lights;
    let moved = now.moved_since(then);
    let near: Vec<Aabb> = moved.iter().map(|b| grown(b, REACH * b.diagonal().length())).collect();
    let shadow: Vec<Vec<Aabb>> = now.lights.iter().map(|l| moved.iter().map(|b| grown(b, l.radius)).collect()).collect();
    let mut out = Carried { strata: Vec::new(), next_cluster: prev.carried.next_cluster };
    let mut born_in = prev.born;
    let mut born_out = Vec::new();
    for (q, s) in prev.carried.strata.into_iter().enumerate() {
        let Some(s) = s else { continue };
        let born = born_in.get_mut(q).map(std::mem::take);
        let c = &s.cache;
        let mut cache = Cache::new(c.capacity());
        if !lights_changed {
            for i in c.oldest_first() {
                let p = c.point(i);
                let traced = born.as_ref().and_then(|m| m.get(&key(p))).copied().unwrap_or(prev.frame);
                if frame.saturating_sub(traced) >= MAX_AGE {
                    continue;
                }
                let o = Vec3A::new(c.ox[i], c.oy[i], c.oz[i]);
                let changed = near.iter().any(|b| b.contains_point(p))
                    || moved.iter().any(|b| segment_meets(o, p, b))
                    || now.lights.iter().zip(&shadow).any(|(l, boxes)| boxes.iter().any(|b| segment_meets(p, l.centre, b)));
                if !changed {
                    cache.insert(p, Vec3A::new(c.nx[i], c.ny[i], c.nz[i]), c.radiance[i], o, c.cluster[i], c.id[i]);
                }
            }
        }
        out.put(q, Stratum { cache, clusters: s.clusters });
        born_out.resize_with(q + 1, HashMap::new);
        if let Some(m) = born {
            born_out[q] = m;
        }
    }
    (out, born_out)
}

fn key(p: Vec3A) -> [u32; 3] {
    [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]
}

/// Tile `rect` of frame `settings.frame` (pass `pass`) of `scene` (whose [`Motion`] is `now`),
/// started from `prev`, the tile's state after the frame before with that frame's motion
/// (`None`: an empty start, a chunk's first frame). Returns the tile and its state for the next
/// frame.
pub fn render_tile_after(
    scene: &Scene,
    now: &Motion,
    settings: &RenderSettings,
    rect: Rect,
    pass: u32,
    prev: Option<(TileCarry, &Motion)>,
) -> (TileOutput, TileCarry) {
    let frame = settings.frame.unwrap_or(0);
    let (carried, old_born) = match prev {
        Some((p, then)) => filter(p, then, now, frame),
        None => (Carried::default(), Vec::new()),
    };
    let (out, carried) = super::render_tile_carrying(scene, &crate::passes::pass_settings(settings, pass), rect, carried, true);
    let born = carried
        .strata
        .iter()
        .enumerate()
        .map(|(q, s)| {
            let mut m = HashMap::new();
            if let Some(s) = s {
                for i in s.cache.oldest_first() {
                    let k = key(s.cache.point(i));
                    m.insert(k, old_born.get(q).and_then(|o| o.get(&k)).copied().unwrap_or(frame));
                }
            }
            m
        })
        .collect();
    (out, TileCarry { frame, carried, born })
}

/// Tile `rect` of the last frame of `scenes`, which are the frames of its chunk from the chunk's
/// first on ([`earlier_frames`], then `settings.frame`), each rendered after the one before:
/// what a worker that holds no state for the tile renders, the pixels of the local frame loop's.
pub fn render_tile_chunk(scenes: &[&Scene], settings: &RenderSettings, rect: Rect, pass: u32) -> TileOutput {
    render_tile_chunk_from(None, scenes, settings, rect, pass).0
}

/// As [`render_tile_chunk`], from `prev`, the tile's state (and its frame's motion) after the
/// frame before `scenes`' first (`None`: `scenes` start at the chunk's first frame). Returns
/// the tile and its state after `settings.frame`.
pub fn render_tile_chunk_from(
    mut prev: Option<(TileCarry, Motion)>,
    scenes: &[&Scene],
    settings: &RenderSettings,
    rect: Rect,
    pass: u32,
) -> (TileOutput, (TileCarry, Motion)) {
    let last = settings.frame.unwrap_or(0);
    let first = last + 1 - scenes.len() as u32;
    let mut out = None;
    for (i, scene) in scenes.iter().enumerate() {
        let at = RenderSettings { frame: Some(first + i as u32), ..settings.clone() };
        let now = Motion::of(scene);
        let (tile, carry) = match prev.take() {
            Some((carry, then)) => render_tile_after(scene, &now, &at, rect, pass, Some((carry, &then))),
            None => render_tile_after(scene, &now, &at, rect, pass, None),
        };
        out = Some(tile);
        prev = Some((carry, now));
    }
    (out.expect("a chunk holds at least its own frame"), prev.expect("rendered above"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spot(centre: Vec3A) -> LightSpot {
        LightSpot { centre, radius: 0.0, aim: Vec3A::ZERO, output: Vec3A::ONE }
    }

    /// One stratum holding points a (far from everything), b (beside the moved box), c (its
    /// light is behind the box), d (its tracing ray crossed the box), all traced at frame 4
    /// from origins given with them.
    fn carry() -> TileCarry {
        let mut cache = Cache::new(8);
        let pts = [
            (Vec3A::new(-5.0, 0.0, 0.0), Vec3A::new(-5.0, 1.0, 0.0)),
            (Vec3A::new(1.6, 0.0, 0.0), Vec3A::new(1.6, 1.0, 0.0)),
            (Vec3A::new(0.0, -3.0, 0.0), Vec3A::new(-1.0, -3.0, 0.0)),
            (Vec3A::new(0.0, 0.0, 5.0), Vec3A::new(0.0, 0.0, -5.0)),
        ];
        for (i, (p, o)) in pts.into_iter().enumerate() {
            cache.insert(p, Vec3A::Y, Vec3A::splat(i as f32), o, 7, 0);
        }
        let mut carried = Carried { strata: Vec::new(), next_cluster: 9 };
        carried.put(0, Stratum { cache, clusters: vec![(Vec3A::ZERO, Vec3A::Y, 7)] });
        TileCarry { frame: 4, carried, born: Vec::new() }
    }

    fn kept(c: &Carried) -> Vec<f32> {
        let cache = &c.strata[0].as_ref().unwrap().cache;
        cache.oldest_first().map(|i| cache.radiance[i].x).collect()
    }

    #[test]
    fn segments_meet_boxes() {
        let b = Aabb::new(Vec3A::splat(-1.0), Vec3A::splat(1.0));
        assert!(segment_meets(Vec3A::new(-3.0, 0.0, 0.0), Vec3A::new(3.0, 0.0, 0.0), &b));
        assert!(!segment_meets(Vec3A::new(-3.0, 0.0, 0.0), Vec3A::new(-2.0, 0.0, 0.0), &b));
        assert!(!segment_meets(Vec3A::new(-3.0, 2.0, 0.0), Vec3A::new(3.0, 2.0, 0.0), &b));
        assert!(segment_meets(Vec3A::new(0.5, 0.5, 0.5), Vec3A::new(0.5, 0.5, 0.5), &b));
    }

    #[test]
    fn what_a_moved_object_could_change_is_dropped_and_the_rest_stays() {
        let light = spot(Vec3A::new(0.0, 10.0, 0.0));
        let boxed = |x: f32| (10, Aabb::new(Vec3A::new(x - 0.5, -1.0, -0.5), Vec3A::new(x + 0.5, 1.0, 0.5)));
        let then = Motion { instances: vec![boxed(0.0)], lights: vec![light] };
        // Nothing moved: all stay, oldest first, with their clusters and the next cluster id.
        let (c, _) = filter(carry(), &then, &then, 5);
        assert_eq!(kept(&c), vec![0.0, 1.0, 2.0, 3.0]);
        assert_eq!((c.next_cluster, c.strata[0].as_ref().unwrap().clusters[0].2), (9, 7));
        // The box slides 0.1 along x: b is beside it (within REACH of its size), c's light is
        // behind it, d's tracing ray crossed it; a stays.
        let now = Motion { instances: vec![boxed(0.1)], lights: vec![light] };
        let (c, _) = filter(carry(), &then, &now, 5);
        assert_eq!(kept(&c), vec![0.0]);
        // A light that moves drops everything.
        let moved = Motion { instances: vec![boxed(0.0)], lights: vec![spot(Vec3A::new(0.0, 10.0, 0.1))] };
        let (c, _) = filter(carry(), &then, &moved, 5);
        assert!(kept(&c).is_empty());
    }

    #[test]
    fn points_are_traced_anew_by_age() {
        let m = Motion { instances: Vec::new(), lights: vec![spot(Vec3A::new(0.0, 10.0, 0.0))] };
        let mut c = carry();
        let mut born = HashMap::new();
        born.insert(key(Vec3A::new(-5.0, 0.0, 0.0)), 0);
        c.born = vec![born];
        // Point a was traced at frame 0: at frame MAX_AGE it goes; the others (traced at 4) stay.
        let (out, _) = filter(c, &m, &m, MAX_AGE);
        assert_eq!(kept(&out), vec![1.0, 2.0, 3.0]);
        assert_eq!(chunk_start(13, 4), 12);
        assert_eq!(chunk_start(12, 4), 12);
        assert_eq!(chunk_start(5, 1), 5);
    }
}
