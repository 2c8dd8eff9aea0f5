//! Filling one hemisphere at a first diffuse hit x (the paper, §2): cells from the tile's cache
//! by projection, a traced ray for each super-cell left empty (its hit joins the cache), the
//! stratified interleaving of those rays, and the visibility guards' clusters and occlusion tests.

use super::*;

impl TileState<'_> {
    /// The indirect term at x without the albedo: 2 · mean_S mean_{c∈S}(L_c z_c).
    /// Returns it with the number of cells traced and the fraction of super-cells the cache filled.
    pub(super) fn hemisphere(&mut self, si: &Interaction, sampler: Sampler) -> (Vec3A, u32, f32) {
        let g = self.grid;
        let frame = Frame::new(si.ns);
        let x = si.p;

        // A bias probe's hemisphere sees an empty cache and changes no state.
        let probing = self.probing;
        let deferred = self.deferred && !probing;
        let cluster = if self.settings.reuse_guard == ReuseGuard::Visibility && !probing { self.join_cluster(si) } else { 0 };

        // 1. Project the cache (paper §2).
        let t0 = Instant::now();
        self.buf.reset();
        if !probing {
            self.stats.points_projected += projection::project(
                &self.cache,
                x,
                &frame,
                &g,
                self.settings.reuse_guard,
                cluster,
                self.settings.projection,
                &mut self.buf,
            );
        }
        self.stats.projection_seconds += t0.elapsed().as_secs_f64();

        let t1 = Instant::now();
        if self.settings.reuse_guard == ReuseGuard::Occlusion && !probing {
            self.occlusion_guard(si);
        }
        // 2. Sum filled cells per super-cell.
        self.sc_sum.iter_mut().for_each(|v| *v = Vec3A::ZERO);
        self.sc_count.iter_mut().for_each(|v| *v = 0);
        for &c in &self.buf.touched {
            let sc = self.cell_supercell[c as usize] as usize;
            self.sc_sum[sc] += self.buf.value[c as usize];
            self.sc_count[sc] += 1;
        }
        let n_sc = g.supercells();
        // Stochastic refresh: a super-cell the cache could fill is traced afresh with
        // probability `refresh`, so no cached path lights an unbounded run of pixels and new
        // independent paths keep entering the cache. The fresh value replaces the cached ones
        // for this pixel (either is an estimate of the same cells).
        if self.settings.refresh > 0.0 && !probing {
            let mut rs = sampler.fork(u64::MAX);
            for c in self.sc_count.iter_mut() {
                if *c > 0 && rs.next_f32() < self.settings.refresh {
                    *c = 0;
                }
            }
        }
        let from_cache = self.sc_count.iter().filter(|&&c| c > 0).count();
        let removal = self.settings.light_removal;
        let first = match removal {
            LightRemoval::Exact => FirstSegment::CellExcludingEmission,
            LightRemoval::Clip => FirstSegment::CellIncludingEmission,
        };
        let scale = 2.0 / n_sc as f32;
        // Deferred resolution: each cached cell is a term (point, z_c / filled cells of its
        // super-cell), and every use counts toward the point's refinement.
        if deferred {
            for &c in &self.buf.touched {
                let n = self.sc_count[self.cell_supercell[c as usize] as usize];
                if n == 0 {
                    continue;
                }
                let id = self.cache.id[self.buf.source[c as usize] as usize];
                self.pool.push((id, self.buf.zc[c as usize] / n as f32 * scale));
                self.points.use_point(id, &self.tracer, first, &mut self.stats.rays);
            }
        }
        // Uncached values (traced cells that are not cached; all cells without deferral).
        let mut own = Vec3A::ZERO;

        // 3. Trace one jittered ray through every wholly empty super-cell.
        let mut traced = 0u32;
        let (parts, part) = self.probe_part;
        for sc in 0..n_sc {
            if self.sc_count[sc] > 0 || (probing && sc as u32 % parts != part) {
                continue;
            }
            let mut cs = sampler.fork(sc as u64);
            let (local, _, _) = g.sample_supercell(sc, self.stratified(sc, cs.next_2d()));
            let dir = si.to_upper(frame.to_world(local));
            let origin = offset_origin(x, si.n, dir);
            // One cell ray, then `cell_paths` independent continuations from its hit, averaged:
            // a traced cell is reused by many later pixels, so its value is worth refining.
            self.stats.rays.hemisphere += 1;
            let hit = self.scene.bvh.intersect(origin, dir, f32::INFINITY);
            let k = self.settings.cell_paths.max(1);
            let mut lc = Vec3A::ZERO;
            let mut first_hit = None;
            let mut finite_sum = Vec3A::ZERO;
            for i in 0..k {
                let mut ps = if i == 0 { cs.clone() } else { cs.fork(i as u64) };
                let t = self.tracer.trace_with(origin, dir, Some(hit), first, &mut ps, &mut self.stats.rays);
                lc += t.radiance;
                if t.radiance.is_finite() {
                    finite_sum += t.radiance;
                }
                first_hit = t.first_hit;
            }
            lc /= k as f32;
            let t = Traced { radiance: lc, first_hit };
            if removal == LightRemoval::Clip {
                lc = lc.min(Vec3A::ONE); // the paper: clip each cell's intensity to 1
            }
            if !lc.is_finite() {
                lc = Vec3A::ZERO;
            }
            self.sc_sum[sc] = lc * local.z;
            self.sc_count[sc] = 1;
            traced += 1;
            // Only Lambertian points are view-independent, so only they are reusable. An
            // escaped ray is cached as a point far along its direction, facing back: the
            // background is the same from everywhere, and a far point loses every cell to a
            // nearer one. Without it, super-cells straddling an opening are averaged over
            // their cached (lit) cells only and come out too bright.
            let cached = match t.first_hit {
                _ if probing => None,
                Some(h) if h.material(self.scene).kind == MaterialKind::Diffuse => Some((h.p, h.n)),
                Some(_) => None,
                None => Some((x + dir * self.far, -dir)),
            };
            match cached {
                Some((p, n)) if deferred => {
                    let id = self.points.add(origin, dir, hit, cs, finite_sum, k);
                    self.cache.insert(p, n, lc, x, cluster, id);
                    self.pool.push((id, local.z * scale));
                }
                Some((p, n)) => self.cache.insert(p, n, lc, x, cluster, 0),
                None => own += lc * local.z,
            }
        }
        let mut sum = Vec3A::ZERO;
        if probing {
            for sc in (part as usize..n_sc).step_by(parts as usize) {
                sum += self.sc_sum[sc];
            }
            sum *= parts as f32;
        } else if deferred {
            sum = own;
        } else {
            for sc in 0..n_sc {
                sum += self.sc_sum[sc] / self.sc_count[sc] as f32;
            }
        }
        self.stats.tracing_seconds += t1.elapsed().as_secs_f64();
        if probing {
            self.stats.probe_hemispheres += 1;
            return (sum * scale, traced, 0.0);
        }
        self.stats.hemispheres += 1;
        self.stats.cells_total += g.cells() as u64;
        self.stats.cells_traced += traced as u64;
        self.stats.supercells_total += n_sc as u64;
        self.stats.supercells_from_cache += from_cache as u64;
        (sum * scale, traced, from_cache as f32 / n_sc as f32)
    }

    /// The jitter `u` of a ray through super-cell `sc`, moved into the current sub-lattice's
    /// stratum of a K×K split of the super-cell. Which stratum a sub-lattice gets is rotated by
    /// a hash of (seed, tile, super-cell), so every pixel's stratum is uniformly random over
    /// seeds (unbiased per pixel) while the K² caches of a tile cover each super-cell once.
    /// Without the tile in the hash every tile shared one rotation per seed, and the furnace's
    /// image mean scattered 40% more between seeds than with independent caches.
    pub(super) fn stratified(&self, sc: usize, u: glam::Vec2) -> glam::Vec2 {
        let k = self.strata;
        if k <= 1 {
            return u;
        }
        let rot = crate::sampling::mix64(self.settings.seed ^ self.tile_salt ^ mix_supercell(sc)) % (k * k) as u64;
        let q = (self.stratum + rot as u32) % (k * k);
        glam::Vec2::new(((q % k) as f32 + u.x) / k as f32, ((q / k) as f32 + u.y) / k as f32)
    }

    /// The visibility cluster of the hemisphere at `si`: the most recent cluster whose latest
    /// centre it can see, else a new one. Chained visibility is not transitive, but crossing a
    /// wall always breaks the chain, which is what matters for leaks.
    pub(super) fn join_cluster(&mut self, si: &Interaction) -> u32 {
        let t = Instant::now();
        let mut joined = None;
        for (k, &(c, cn, id)) in self.clusters.iter().enumerate() {
            let d = c - si.p;
            let dist2 = d.length_squared();
            if dist2 == 0.0 {
                joined = Some((k, id));
                break;
            }
            // Lift both ends off their surfaces by a tenth of their distance: two points on one
            // floor would otherwise test visibility along a grazing line that slips under a
            // wall standing on that floor (T-junctions are never watertight).
            let lift = 0.1 * dist2.sqrt();
            let o = si.p + si.n * lift;
            let target = c + cn * lift;
            let seg = target - o;
            let len = seg.length();
            self.stats.rays.shadow += 1;
            if len <= 0.0 || !self.scene.bvh.occluded(o, seg / len, len) {
                joined = Some((k, id));
                break;
            }
        }
        let id = match joined {
            Some((k, id)) => {
                self.clusters.remove(k);
                id
            }
            None => {
                self.next_cluster += 1;
                self.next_cluster
            }
        };
        self.clusters.insert(0, (si.p, si.n, id));
        self.clusters.truncate(RECENT_CLUSTERS);
        self.stats.tracing_seconds += t.elapsed().as_secs_f64();
        id
    }

    /// The exact reuse guard: a kept point must be visible from x (one shadow ray each).
    pub(super) fn occlusion_guard(&mut self, si: &Interaction) {
        let mut kept = Vec::with_capacity(self.buf.touched.len());
        for &c in &self.buf.touched {
            let p = self.cache.point(self.buf.source[c as usize] as usize);
            let d = p - si.p;
            let dist = d.length();
            let dir = d / dist;
            let o = offset_origin(si.p, si.n, dir);
            self.stats.rays.shadow += 1;
            if self.scene.bvh.occluded(o, dir, dist * (1.0 - 1e-3)) {
                self.buf.best_r2[c as usize] = f32::INFINITY;
            } else {
                kept.push(c);
            }
        }
        self.buf.touched = kept;
    }
}
