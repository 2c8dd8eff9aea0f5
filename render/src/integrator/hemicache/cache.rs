//! The intersection cache (paper §2): hit points of earlier cell rays with the radiance leaving
//! them toward the point that traced them. Lambertian surfaces send the same radiance every way,
//! so a point's value holds toward any other hemisphere centre that can see it.
//!
//! Structure of arrays, fixed capacity, oldest entry overwritten first (FIFO): the tile's walk
//! is locality-preserving, so the oldest points are the farthest on screen.

use glam::Vec3A;

#[derive(Debug)]
pub struct Cache {
    capacity: usize,
    /// Next slot to write (ring buffer).
    head: usize,
    len: usize,
    // The point, its normal on the side its ray arrived from, its radiance.
    pub px: Vec<f32>,
    pub py: Vec<f32>,
    pub pz: Vec<f32>,
    pub nx: Vec<f32>,
    pub ny: Vec<f32>,
    pub nz: Vec<f32>,
    pub radiance: Vec<Vec3A>,
    /// The hemisphere centre that traced it (for the parallax reuse guard).
    pub ox: Vec<f32>,
    pub oy: Vec<f32>,
    pub oz: Vec<f32>,
    /// The visibility cluster of that hemisphere centre (the visibility reuse guard).
    pub cluster: Vec<u32>,
    /// The point's index in the tile's [`super::refine::Points`] (deferred resolution).
    pub id: Vec<u32>,
}

impl Cache {
    pub fn new(capacity: usize) -> Cache {
        let v = || vec![0.0f32; capacity];
        Cache {
            capacity,
            head: 0,
            len: 0,
            px: v(),
            py: v(),
            pz: v(),
            nx: v(),
            ny: v(),
            nz: v(),
            radiance: vec![Vec3A::ZERO; capacity],
            ox: v(),
            oy: v(),
            oz: v(),
            cluster: vec![0; capacity],
            id: vec![0; capacity],
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The slots in use, oldest entry first (the order they were inserted in).
    pub fn oldest_first(&self) -> impl Iterator<Item = usize> + '_ {
        let start = if self.len < self.capacity { 0 } else { self.head };
        (0..self.len).map(move |i| (start + i) % self.capacity.max(1))
    }

    #[inline]
    pub fn point(&self, i: usize) -> Vec3A {
        Vec3A::new(self.px[i], self.py[i], self.pz[i])
    }

    #[inline]
    pub fn insert(&mut self, p: Vec3A, n: Vec3A, radiance: Vec3A, origin: Vec3A, cluster: u32, id: u32) {
        if self.capacity == 0 {
            return;
        }
        let i = self.head;
        self.px[i] = p.x;
        self.py[i] = p.y;
        self.pz[i] = p.z;
        self.nx[i] = n.x;
        self.ny[i] = n.y;
        self.nz[i] = n.z;
        self.radiance[i] = radiance;
        self.ox[i] = origin.x;
        self.oy[i] = origin.y;
        self.oz[i] = origin.z;
        self.cluster[i] = cluster;
        self.id[i] = id;
        self.head = (self.head + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_buffer_evicts_oldest() {
        let mut c = Cache::new(3);
        for i in 0..5 {
            c.insert(Vec3A::splat(i as f32), Vec3A::Z, Vec3A::ONE, Vec3A::ZERO, 0, i);
        }
        assert_eq!(c.len(), 3);
        let mut xs: Vec<f32> = (0..3).map(|i| c.point(i).x).collect();
        xs.sort_by(f32::total_cmp);
        assert_eq!(xs, vec![2.0, 3.0, 4.0]);
        let order: Vec<u32> = c.oldest_first().map(|i| c.id[i]).collect();
        assert_eq!(order, vec![2, 3, 4]);
        let mut z = Cache::new(0);
        z.insert(Vec3A::ONE, Vec3A::Z, Vec3A::ONE, Vec3A::ZERO, 0, 0);
        assert!(z.is_empty());
    }
}
