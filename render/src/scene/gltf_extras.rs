//! A glTF scene's `extras` this renderer reads: `background_radiance` (a constant background)
//! and `resolution` (the image size when the settings give none); anything malformed is a
//! [`SceneError::Extras`] naming it.

use super::SceneError;
use glam::Vec3A;

pub(super) struct Extras {
    pub background: Vec3A,
    pub resolution: Option<(u32, u32)>,
}

pub(super) fn parse_extras(scene: &gltf::Scene) -> Result<Extras, SceneError> {
    let mut out = Extras { background: Vec3A::ZERO, resolution: None };
    let Some(raw) = scene.extras() else {
        return Ok(out);
    };
    let v: serde_json::Value = serde_json::from_str(raw.get()).map_err(|e| SceneError::Extras(e.to_string()))?;
    if let Some(bg) = v.get("background_radiance") {
        let a = bg
            .as_array()
            .filter(|a| a.len() == 3)
            .and_then(|a| a.iter().map(|x| x.as_f64().map(|f| f as f32)).collect::<Option<Vec<f32>>>())
            .ok_or_else(|| SceneError::Extras("background_radiance must be an array of 3 numbers".into()))?;
        if a.iter().any(|x| !x.is_finite() || *x < 0.0) {
            return Err(SceneError::Extras(format!("background_radiance {a:?} must be finite and non-negative")));
        }
        out.background = Vec3A::new(a[0], a[1], a[2]);
    }
    if let Some(r) = v.get("resolution") {
        let a = r
            .as_array()
            .filter(|a| a.len() == 2)
            .and_then(|a| a.iter().map(|x| x.as_u64()).collect::<Option<Vec<u64>>>())
            .ok_or_else(|| SceneError::Extras("resolution must be [width, height] as positive integers".into()))?;
        if a.iter().any(|&x| x == 0 || x > 65_536) {
            return Err(SceneError::Extras(format!("resolution {a:?} must be within 1..=65536")));
        }
        out.resolution = Some((a[0] as u32, a[1] as u32));
    }
    Ok(out)
}
