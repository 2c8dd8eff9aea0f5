//! KHR_lights_punctual: a glTF point or spot light, checked once ([`PunctualLight::new`]) and
//! placed by its node's world transform at each frame ([`PunctualLight::place`]).

use super::{Light, SceneError};
use glam::{Mat4, Vec3A};

/// KHR_lights_punctual intensities are photometric (candela); radiometric W/sr = cd / 683.
pub const LUMENS_PER_WATT: f32 = 683.0;

/// A checked punctual light, not yet placed.
#[derive(Clone, Debug)]
pub(super) struct PunctualLight {
    index: usize,
    /// Radiant intensity, W/sr.
    radiant: Vec3A,
    /// `None`: a point light; `Some(outerConeAngle)`: a spot.
    spot: Option<f32>,
}

impl PunctualLight {
    /// Checks `light`; `None` for the kinds that are not rendered (directional, with a warning).
    pub(super) fn new(light: &gltf::khr_lights_punctual::Light, warnings: &mut Vec<String>) -> Result<Option<PunctualLight>, SceneError> {
        use gltf::khr_lights_punctual::Kind;
        let lerr = |msg: String| SceneError::Light { light: light.index(), msg };
        let c = light.color();
        let intensity = light.intensity();
        if !c.iter().all(|x| x.is_finite() && *x >= 0.0) || !intensity.is_finite() || intensity < 0.0 {
            return Err(lerr("color and intensity must be finite and non-negative".into()));
        }
        if light.range().is_some() {
            warnings.push(format!("light {}: range is ignored (lights fall off physically, 1/r²)", light.index()));
        }
        let radiant = Vec3A::new(c[0], c[1], c[2]) * (intensity / LUMENS_PER_WATT);
        let spot = match light.kind() {
            Kind::Point => None,
            Kind::Spot { inner_cone_angle, outer_cone_angle } => {
                if !(outer_cone_angle > 0.0 && outer_cone_angle <= std::f32::consts::FRAC_PI_2) {
                    return Err(Self::bad_spot(light.index(), outer_cone_angle));
                }
                if outer_cone_angle - inner_cone_angle > 0.01 {
                    warnings.push(format!(
                        "light {}: spot falloff between innerConeAngle {inner_cone_angle:.3} and outerConeAngle {outer_cone_angle:.3} is rendered hard-edged at the outer angle",
                        light.index()
                    ));
                }
                Some(outer_cone_angle)
            }
            Kind::Directional => {
                warnings.push(format!("light {}: directional lights are not supported; skipped", light.index()));
                return Ok(None);
            }
        };
        Ok(Some(PunctualLight { index: light.index(), radiant, spot }))
    }

    fn bad_spot(index: usize, outer_cone_angle: f32) -> SceneError {
        SceneError::Light {
            light: index,
            msg: format!("spot outerConeAngle {outer_cone_angle} must be in (0, π/2] with a non-degenerate node rotation"),
        }
    }

    /// The light at its node's world transform `world` (it shines along the node's −Z).
    pub(super) fn place(&self, world: Mat4) -> Result<Light, SceneError> {
        let position = Vec3A::from(world.transform_point3(glam::Vec3::ZERO));
        let direction = Vec3A::from(world.transform_vector3(glam::Vec3::NEG_Z)).normalize_or_zero();
        Ok(match self.spot {
            None => Light::Point { position, intensity: self.radiant },
            Some(outer) => {
                if direction == Vec3A::ZERO {
                    return Err(Self::bad_spot(self.index, outer));
                }
                Light::Spot { position, direction, cos_outer: outer.cos(), intensity: self.radiant }
            }
        })
    }
}
