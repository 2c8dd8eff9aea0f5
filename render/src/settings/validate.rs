//! The checks of settings' values: every field's range ([`RenderSettings::validate`]; the
//! bounds are [`super::limits`]), and the parsing of flag values that are not plain numbers.

use super::limits::*;
use super::{DenoiseAux, LightRemoval, RenderSettings, Reuse, chunk};

impl RenderSettings {
    /// Checks every field's range; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [("width", self.width), ("height", self.height)] {
            if let Some(v) = v {
                if v == 0 || v > MAX_DIMENSION {
                    return Err(format!("{name} {v} must be within 1..={MAX_DIMENSION}"));
                }
            }
        }
        let spp = self.spp();
        if spp == 0 || spp > MAX_SPP {
            return Err(format!("spp {spp} must be within 1..={MAX_SPP}"));
        }
        if self.max_depth == 0 || self.max_depth > MAX_DEPTH {
            return Err(format!("max_depth {} must be within 1..={MAX_DEPTH}", self.max_depth));
        }
        if let Some(d) = self.hemi_depth {
            if d == 0 || d > MAX_DEPTH {
                return Err(format!("hemi_depth {d} must be within 1..={MAX_DEPTH}"));
            }
        }
        if !(1..=MAX_CELLS_Z).contains(&self.cells_z) || !(1..=MAX_CELLS_PHI).contains(&self.cells_phi) {
            return Err(format!(
                "cells_z {} must be within 1..={MAX_CELLS_Z} and cells_phi {} within 1..={MAX_CELLS_PHI}",
                self.cells_z, self.cells_phi
            ));
        }
        if self.cells() > MAX_CELLS {
            return Err(format!("cells_z × cells_phi = {} exceeds {MAX_CELLS}", self.cells()));
        }
        if self.supercell == 0 || self.cells_z % self.supercell != 0 || self.cells_phi % self.supercell != 0 {
            return Err(format!(
                "supercell {} must be at least 1 and divide cells_z {} and cells_phi {}",
                self.supercell, self.cells_z, self.cells_phi
            ));
        }
        if let Some(c) = self.cache_capacity {
            if c > MAX_CACHE_CAPACITY {
                return Err(format!("cache_capacity {c} exceeds {MAX_CACHE_CAPACITY}"));
            }
        }
        if self.shadow_rays == 0 || self.shadow_rays > MAX_SHADOW_RAYS {
            return Err(format!("shadow_rays {} must be within 1..={MAX_SHADOW_RAYS}", self.shadow_rays));
        }
        if self.cell_paths == 0 || self.cell_paths > MAX_CELL_PATHS {
            return Err(format!("cell_paths {} must be within 1..={MAX_CELL_PATHS}", self.cell_paths));
        }
        if self.interleave == 0 || self.interleave > MAX_INTERLEAVE {
            return Err(format!("interleave {} must be within 1..={MAX_INTERLEAVE}", self.interleave));
        }
        if self.bias_probes > MAX_BIAS_PROBES {
            return Err(format!("bias_probes {} must be within 0..={MAX_BIAS_PROBES}", self.bias_probes));
        }
        if self.refine_every > MAX_REFINE_EVERY {
            return Err(format!("refine_every {} must be within 0..={MAX_REFINE_EVERY}", self.refine_every));
        }
        if self.reuse != Reuse::Paper && self.light_removal == LightRemoval::Clip {
            return Err(format!("reuse {:?} needs light_removal exact (clip is the paper's biased rule)", self.reuse).to_lowercase());
        }
        if !(0.0..=1.0).contains(&self.refresh) {
            return Err(format!("refresh {} must be within 0..=1", self.refresh));
        }
        if let Some(p) = self.passes {
            if p == 0 || p > MAX_PASSES {
                return Err(format!("passes {p} must be within 1..={MAX_PASSES}"));
            }
        }
        if let Some(e) = self.target_error {
            if !(e.is_finite() && e > 0.0) {
                return Err(format!("target_error {e} must be a positive number"));
            }
        }
        if let Some(t) = self.time_limit {
            if !(t.is_finite() && t > 0.0) {
                return Err(format!("time_limit {t} must be a positive number of seconds"));
            }
        }
        match (self.look_from, self.look_at) {
            (Some(f), Some(a)) => {
                if !f.iter().chain(a.iter()).all(|x| x.is_finite()) {
                    return Err(format!("look_from {f:?} and look_at {a:?} must be finite"));
                }
                if f == a {
                    return Err(format!("look_from and look_at are the same point {f:?}"));
                }
            }
            (None, None) => {}
            _ => return Err("look_from and look_at must be given together".into()),
        }
        if let Some(fov) = self.fov {
            if !(fov.is_finite() && fov > 0.0 && fov < 180.0) {
                return Err(format!("fov {fov} must be within (0, 180) degrees"));
            }
        }
        if let Some(f) = self.frame.filter(|&f| f > MAX_FRAME) {
            return Err(format!("frame {f} exceeds {MAX_FRAME}"));
        }
        if let Some(fps) = self.fps {
            check_fps(fps)?;
        }
        if self.denoise_aux != DenoiseAux::Prefiltered && !self.denoise {
            return Err("denoise_aux raw needs denoise (it says how the denoiser reads the features)".into());
        }
        chunk::check(self)
    }
}

/// Parses `X,Y,Z` (three finite numbers) for `--look-from` / `--look-at`.
pub fn parse_vec3(s: &str) -> Result<[f32; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!("'{s}' is not X,Y,Z (three comma-separated numbers)"));
    }
    let mut v = [0f32; 3];
    for (c, p) in v.iter_mut().zip(&parts) {
        *c = p.parse::<f32>().map_err(|e| format!("'{p}' in '{s}' is not a number: {e}"))?;
        if !c.is_finite() {
            return Err(format!("'{p}' in '{s}' is not finite"));
        }
    }
    Ok(v)
}
