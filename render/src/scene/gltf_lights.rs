//! KHR_lights_punctual: a glTF point or spot light placed by its node's world transform.

use super::{Light, SceneError};
use glam::{Mat4, Vec3A};

/// KHR_lights_punctual intensities are photometric (candela); radiometric W/sr = cd / 683.
pub const LUMENS_PER_WATT: f32 = 683.0;

pub(super) fn convert_light(
    light: &gltf::khr_lights_punctual::Light,
    world: Mat4,
    warnings: &mut Vec<String>,
) -> Result<Option<Light>, SceneError> {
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
    let position = Vec3A::from(world.transform_point3(glam::Vec3::ZERO));
    let direction = Vec3A::from(world.transform_vector3(glam::Vec3::NEG_Z)).normalize_or_zero();
    Ok(match light.kind() {
        Kind::Point => Some(Light::Point { position, intensity: radiant }),
        Kind::Spot { inner_cone_angle, outer_cone_angle } => {
            if !(outer_cone_angle > 0.0 && outer_cone_angle <= std::f32::consts::FRAC_PI_2) || direction == Vec3A::ZERO {
                return Err(lerr(format!(
                    "spot outerConeAngle {outer_cone_angle} must be in (0, π/2] with a non-degenerate node rotation"
                )));
            }
            if outer_cone_angle - inner_cone_angle > 0.01 {
                warnings.push(format!(
                    "light {}: spot falloff between innerConeAngle {inner_cone_angle:.3} and outerConeAngle {outer_cone_angle:.3} is rendered hard-edged at the outer angle",
                    light.index()
                ));
            }
            Some(Light::Spot { position, direction, cos_outer: outer_cone_angle.cos(), intensity: radiant })
        }
        Kind::Directional => {
            warnings.push(format!("light {}: directional lights are not supported; skipped", light.index()));
            None
        }
    })
}
