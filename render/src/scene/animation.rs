//! glTF animation: node translation, rotation and scale channels, sampled at one moment before
//! the scene is built for a frame.
//!
//! Frame `f` is at time `f / fps`: `fps` comes from the settings, else the scene's
//! `scenes[0].extras.fps`, else [`DEFAULT_FPS`]. Every animation in the file plays at once (a
//! Blender export keeps one per animated object). Samplers interpolate STEP, LINEAR (slerp for
//! rotations) or CUBICSPLINE (Hermite, per the glTF 2.0 specification, appendix C) and hold their
//! first and last keys outside their time range. Morph-target weight channels are reported as a
//! warning, like the morph targets themselves. Malformed input — a sampler whose output count
//! does not match its input, times that do not increase, a frame past the end — is a
//! [`SceneError`] naming the animation, channel or sampler at fault.

use super::SceneError;
use super::accessor::layout;
use glam::{Mat4, Quat, Vec3, Vec4};
use gltf::accessor::{DataType, Dimensions};
use gltf::animation::{Interpolation, Property};

/// Frames per second when neither the settings nor the scene give one.
pub const DEFAULT_FPS: f32 = 24.0;
/// The highest frame rate accepted (defined with the settings' limits).
pub use crate::settings::limits::MAX_FPS;
use crate::settings::limits::check_fps;

/// Which moment of the animation to build a scene at.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameTime {
    /// The frame; `None` builds the rest pose (node transforms as written, animations unused).
    pub frame: Option<u32>,
    /// Frames per second; `None` takes the scene's `extras.fps`, else [`DEFAULT_FPS`].
    pub fps: Option<f32>,
}

impl FrameTime {
    pub fn frame(frame: u32) -> FrameTime {
        FrameTime { frame: Some(frame), fps: None }
    }

    /// The frame and frame rate of a job's settings.
    pub fn from_settings(s: &crate::settings::RenderSettings) -> FrameTime {
        FrameTime { frame: s.frame, fps: s.fps }
    }
}

/// What a loaded scene's animation spans, so callers can check a frame range before rendering.
#[derive(Clone, Debug, PartialEq)]
pub struct AnimationInfo {
    /// Frames per second in use (settings, else `extras.fps`, else 24).
    pub fps: f32,
    /// Time of the last keyframe over all channels, in seconds.
    pub duration: f32,
    /// The highest frame whose time lies within the animation (frame 0 is time 0).
    pub last_frame: u32,
    /// Translation/rotation/scale channels applied.
    pub channels: usize,
    /// The time this scene was built at; `None` for the rest pose.
    pub time: Option<f32>,
}

impl AnimationInfo {
    /// Refuses a frame outside `0..=last_frame`, naming it and the animation's extent.
    pub fn check_frame(&self, frame: u32) -> Result<(), String> {
        if frame > self.last_frame {
            return Err(format!(
                "frame {frame} (t = {:.3} s at {} fps) is past the end of the animation ({:.3} s, the last frame is {})",
                frame as f64 / self.fps as f64,
                self.fps,
                self.duration,
                self.last_frame
            ));
        }
        Ok(())
    }
}

/// How a sampler interpolates between keys.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interp {
    Step,
    Linear,
    CubicSpline,
}

/// One keyframed property: key times and values. Vectors use x, y, z (w unused); rotations are
/// quaternions x, y, z, w.
#[derive(Clone, Debug)]
pub struct Track {
    interp: Interp,
    rotation: bool,
    times: Vec<f32>,
    /// One value per key (STEP, LINEAR) or in-tangent, value, out-tangent per key (CUBICSPLINE).
    values: Vec<Vec4>,
}

impl Track {
    /// Checks the keys: at least one, finite, strictly increasing times, and the number of
    /// values the interpolation needs. The message names what is wrong.
    pub fn new(interp: Interp, rotation: bool, times: Vec<f32>, values: Vec<Vec4>) -> Result<Track, String> {
        if times.is_empty() {
            return Err("has no keyframes (the input accessor is empty)".into());
        }
        if let Some((i, t)) = times.iter().enumerate().find(|(_, t)| !t.is_finite()) {
            return Err(format!("key {i} has a non-finite time {t}"));
        }
        if let Some(i) = (1..times.len()).find(|&i| times[i] <= times[i - 1]) {
            return Err(format!("key times must increase: key {i} is at {} s, not after key {} at {} s", times[i], i - 1, times[i - 1]));
        }
        let per_key = if interp == Interp::CubicSpline { 3 } else { 1 };
        if values.len() != per_key * times.len() {
            return Err(format!(
                "{} input times need {} output values for {interp:?} interpolation, the output accessor has {}",
                times.len(),
                per_key * times.len(),
                values.len()
            ));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(format!("output value {i} is not finite"));
        }
        // Tangents may be zero; a key's rotation may not.
        let zero_rotation = values.iter().enumerate().position(|(i, v)| (per_key == 1 || i % 3 == 1) && v.length_squared() < 1e-12);
        if let (true, Some(i)) = (rotation, zero_rotation) {
            return Err(format!("output value {i} is a zero quaternion, not a rotation"));
        }
        Ok(Track { interp, rotation, times, values })
    }

    /// Time of the last key.
    pub fn end(&self) -> f32 {
        *self.times.last().expect("a track has at least one key")
    }

    fn value(&self, k: usize) -> Vec4 {
        match self.interp {
            Interp::CubicSpline => self.values[3 * k + 1],
            _ => self.values[k],
        }
    }

    /// The property at time `t`; a rotation comes back normalised.
    pub fn sample(&self, t: f32) -> Vec4 {
        let n = self.times.len();
        let out = if t <= self.times[0] {
            self.value(0)
        } else if t >= self.times[n - 1] {
            self.value(n - 1)
        } else {
            // The key interval holding t: times[k] <= t < times[k + 1].
            let k = self.times.partition_point(|&x| x <= t) - 1;
            let (t0, t1) = (self.times[k], self.times[k + 1]);
            let dt = t1 - t0;
            let s = (t - t0) / dt;
            match self.interp {
                Interp::Step => self.value(k),
                Interp::Linear if self.rotation => {
                    let (a, b) = (Quat::from_vec4(self.value(k)).normalize(), Quat::from_vec4(self.value(k + 1)).normalize());
                    // glam's slerp takes the shorter arc (it flips b when a·b < 0), as glTF asks.
                    Vec4::from(a.slerp(b, s))
                }
                Interp::Linear => self.value(k).lerp(self.value(k + 1), s),
                Interp::CubicSpline => {
                    // Hermite basis with tangents scaled by the key interval (glTF 2.0 appendix C).
                    let (v0, b0) = (self.values[3 * k + 1], self.values[3 * k + 2]);
                    let (a1, v1) = (self.values[3 * (k + 1)], self.values[3 * (k + 1) + 1]);
                    let (s2, s3) = (s * s, s * s * s);
                    v0 * (2.0 * s3 - 3.0 * s2 + 1.0) + b0 * (dt * (s3 - 2.0 * s2 + s)) + v1 * (-2.0 * s3 + 3.0 * s2) + a1 * (dt * (s3 - s2))
                }
            }
        };
        if self.rotation { out.normalize() } else { out }
    }
}

/// The animated properties of one node.
#[derive(Clone, Debug, Default)]
struct NodeTracks {
    translation: Option<Track>,
    rotation: Option<Track>,
    scale: Option<Track>,
}

/// Every usable channel of a file, by target node.
#[derive(Clone, Debug, Default)]
pub struct Animations {
    by_node: Vec<Option<NodeTracks>>,
    channels: usize,
    duration: f32,
}

impl Animations {
    /// Reads and checks every animation of `doc`. `None` when there is nothing to animate.
    pub fn parse(doc: &gltf::Document, buffers: &[Vec<u8>], warnings: &mut Vec<String>) -> Result<Option<Animations>, SceneError> {
        let mut out = Animations { by_node: vec![None; doc.nodes().count()], channels: 0, duration: 0.0 };
        let mut any = false;
        for anim in doc.animations() {
            any = true;
            let aname = anim.name().unwrap_or("unnamed").to_string();
            for (ci, ch) in anim.channels().enumerate() {
                let sampler = ch.sampler();
                let err = |msg: String| SceneError::Animation {
                    animation: anim.index(),
                    name: aname.clone(),
                    part: format!("channel {ci} (sampler {})", sampler.index()),
                    msg,
                };
                // The gltf crate does not validate a channel's target and panics on a bad one,
                // so it is checked on the JSON first.
                let target = &doc.as_json().animations[anim.index()].channels[ci].target;
                if target.node.value() >= out.by_node.len() {
                    return Err(err(format!("targets node {}, but the file has {} nodes", target.node.value(), out.by_node.len())));
                }
                let gltf::json::validation::Checked::Valid(property) = target.path else {
                    return Err(err("has an unknown target path (expected translation, rotation, scale or weights)".into()));
                };
                let node = ch.target().node();
                if property == Property::MorphTargetWeights {
                    warnings.push(format!("animation {} ({aname}) channel {ci}: morph target weights are ignored", anim.index()));
                    continue;
                }
                let interp = match sampler.interpolation() {
                    Interpolation::Step => Interp::Step,
                    Interpolation::Linear => Interp::Linear,
                    Interpolation::CubicSpline => Interp::CubicSpline,
                };
                let rotation = property == Property::Rotation;
                let times = read_times(&sampler.input(), buffers)?;
                let values = read_values(&sampler.output(), buffers, rotation)?;
                let track = Track::new(interp, rotation, times, values).map_err(|m| {
                    err(format!("{m} (input accessor {}, output accessor {})", sampler.input().index(), sampler.output().index()))
                })?;
                out.duration = out.duration.max(track.end());
                let tracks = out.by_node[node.index()].get_or_insert_with(NodeTracks::default);
                let slot = match property {
                    Property::Translation => &mut tracks.translation,
                    Property::Rotation => &mut tracks.rotation,
                    _ => &mut tracks.scale,
                };
                if slot.is_some() {
                    warnings.push(format!(
                        "animation {} ({aname}) channel {ci}: node {} {property:?} is animated twice; the later channel wins",
                        anim.index(),
                        node.index()
                    ));
                } else {
                    out.channels += 1;
                }
                *slot = Some(track);
            }
        }
        if !any || out.channels == 0 {
            return Ok(None);
        }
        Ok(Some(out))
    }

    /// Seconds to the last keyframe of any channel.
    pub fn duration(&self) -> f32 {
        self.duration
    }

    pub fn channels(&self) -> usize {
        self.channels
    }

    /// The local transform of `node` at time `t`, or `None` when no channel targets it (the
    /// caller then keeps the file's matrix, so unanimated nodes are bit-for-bit as before).
    /// Animated properties replace the node's own; the others keep the node's values.
    pub fn local(&self, node: &gltf::Node, t: f32) -> Option<Mat4> {
        self.local_of(node.index(), node.transform().decomposed(), t)
    }

    /// Whether any channel targets node `node`.
    pub fn animates(&self, node: usize) -> bool {
        self.by_node.get(node).is_some_and(Option::is_some)
    }

    /// [`Animations::local`] of node `node`, whose own translation, rotation and scale are `rest`.
    pub fn local_of(&self, node: usize, rest: ([f32; 3], [f32; 4], [f32; 3]), t: f32) -> Option<Mat4> {
        let tracks = self.by_node.get(node)?.as_ref()?;
        let (mut tr, r, mut sc) = rest;
        let mut rot = Vec4::from_array(r);
        if let Some(track) = &tracks.translation {
            tr = track.sample(t).truncate().to_array();
        }
        if let Some(track) = &tracks.rotation {
            rot = track.sample(t);
        }
        if let Some(track) = &tracks.scale {
            sc = track.sample(t).truncate().to_array();
        }
        Some(Mat4::from_scale_rotation_translation(Vec3::from(sc), Quat::from_vec4(rot).normalize(), Vec3::from(tr)))
    }
}

/// The frame rate of `scenes[0].extras.fps`, if given; refuses one that is not a positive number.
pub fn extras_fps(scene: &gltf::Scene) -> Result<Option<f32>, SceneError> {
    let Some(raw) = scene.extras() else {
        return Ok(None);
    };
    let v: serde_json::Value = serde_json::from_str(raw.get()).map_err(|e| SceneError::Extras(e.to_string()))?;
    let Some(f) = v.get("fps") else {
        return Ok(None);
    };
    let fps = f.as_f64().and_then(|x| check_fps(x as f32).ok());
    fps.map(Some).ok_or_else(|| SceneError::Extras(format!("fps {f} must be a number in (0, {MAX_FPS}]")))
}

/// The animation's extent at `fps`, and the time of `at.frame` (checked against it).
/// Without a frame an animated scene renders its rest pose, which `warnings` then says.
pub fn resolve(
    anim: Option<&Animations>,
    at: FrameTime,
    scene_fps: Option<f32>,
    warnings: &mut Vec<String>,
) -> Result<Option<AnimationInfo>, SceneError> {
    let fps = at.fps.or(scene_fps).unwrap_or(DEFAULT_FPS);
    check_fps(fps).map_err(SceneError::Frame)?;
    let Some(anim) = anim else {
        return match at.frame {
            Some(f) => Err(SceneError::Frame(format!("frame {f} requested, but the scene has no animation"))),
            None => Ok(None),
        };
    };
    // A little slack so a last key at exactly n / fps still counts frame n despite rounding.
    let last_frame = (anim.duration() as f64 * fps as f64 + 1e-4).floor().min(u32::MAX as f64) as u32;
    let info = AnimationInfo {
        fps,
        duration: anim.duration(),
        last_frame,
        channels: anim.channels(),
        time: at.frame.map(|f| frame_seconds(f, fps)),
    };
    match at.frame {
        Some(f) => info.check_frame(f).map_err(SceneError::Frame)?,
        None => warnings.push(format!(
            "{} animation channel(s) over {:.3} s (frames 0-{} at {fps} fps): no frame was given, so the scene renders at its rest pose",
            info.channels, info.duration, info.last_frame
        )),
    }
    Ok(Some(info))
}

/// The time of frame `f` at `fps`, computed one way everywhere so a frame is the same moment
/// whichever range it is rendered in.
pub fn frame_seconds(f: u32, fps: f32) -> f32 {
    (f as f64 / fps as f64) as f32
}

fn read_times(acc: &gltf::Accessor, buffers: &[Vec<u8>]) -> Result<Vec<f32>, SceneError> {
    let bad = |msg: String| SceneError::Accessor { accessor: acc.index(), msg };
    if acc.dimensions() != Dimensions::Scalar || acc.data_type() != DataType::F32 {
        return Err(bad(format!("is {:?} of {:?}; animation key times must be SCALAR of FLOAT", acc.dimensions(), acc.data_type())));
    }
    let l = layout(acc, buffers, 4)?;
    Ok((0..l.count)
        .map(|i| {
            let o = l.offset + i * l.stride;
            f32::from_le_bytes(l.bytes[o..o + 4].try_into().expect("4 bytes"))
        })
        .collect())
}

/// Reads translation/scale (VEC3 FLOAT) or rotation (VEC4 FLOAT or normalised integers) values.
fn read_values(acc: &gltf::Accessor, buffers: &[Vec<u8>], rotation: bool) -> Result<Vec<Vec4>, SceneError> {
    let bad = |msg: String| SceneError::Accessor { accessor: acc.index(), msg };
    let (dims, n) = if rotation { (Dimensions::Vec4, 4) } else { (Dimensions::Vec3, 3) };
    let size = match acc.data_type() {
        DataType::F32 => 4,
        DataType::I16 | DataType::U16 if rotation && acc.normalized() => 2,
        DataType::I8 | DataType::U8 if rotation && acc.normalized() => 1,
        _ => 0,
    };
    if acc.dimensions() != dims || size == 0 {
        let want = if rotation { "VEC4 of FLOAT or normalised (U)BYTE/(U)SHORT" } else { "VEC3 of FLOAT" };
        return Err(bad(format!(
            "is {:?} of {:?}; an animated {} must be {want}",
            acc.dimensions(),
            acc.data_type(),
            if rotation { "rotation" } else { "translation or scale" }
        )));
    }
    let l = layout(acc, buffers, n * size)?;
    Ok(l.components(n, size, acc.data_type()).into_iter().map(Vec4::from_array).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v3(x: f32, y: f32, z: f32) -> Vec4 {
        Vec4::new(x, y, z, 0.0)
    }

    fn close(a: Vec4, b: Vec4) -> bool {
        (a - b).abs().max_element() < 1e-5
    }

    #[test]
    fn step_holds_the_earlier_key() {
        let t =
            Track::new(Interp::Step, false, vec![0.0, 1.0, 2.0], vec![v3(0.0, 0.0, 0.0), v3(1.0, 2.0, 3.0), v3(5.0, 5.0, 5.0)]).unwrap();
        assert_eq!(t.sample(0.999), v3(0.0, 0.0, 0.0));
        assert_eq!(t.sample(1.0), v3(1.0, 2.0, 3.0));
        assert_eq!(t.sample(1.5), v3(1.0, 2.0, 3.0));
        // Outside the keys: clamped to the first and last.
        assert_eq!(t.sample(-3.0), v3(0.0, 0.0, 0.0));
        assert_eq!(t.sample(9.0), v3(5.0, 5.0, 5.0));
    }

    #[test]
    fn linear_interpolates_vectors() {
        let t = Track::new(Interp::Linear, false, vec![1.0, 3.0], vec![v3(0.0, 10.0, -2.0), v3(4.0, 20.0, 2.0)]).unwrap();
        // t = 1.5: a quarter of the way, by hand: (1, 12.5, -1).
        assert!(close(t.sample(1.5), v3(1.0, 12.5, -1.0)), "{:?}", t.sample(1.5));
        assert!(close(t.sample(2.0), v3(2.0, 15.0, 0.0)));
    }

    #[test]
    fn linear_rotation_is_slerp_on_the_short_arc() {
        // 0° and 90° about y; at a third of the way slerp gives 30° (lerp-and-normalise would
        // give 33.7°): (0, sin 15°, 0, cos 15°).
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let t = Track::new(Interp::Linear, true, vec![0.0, 3.0], vec![Vec4::new(0.0, 0.0, 0.0, 1.0), Vec4::new(0.0, h, 0.0, h)]).unwrap();
        let (s, c) = 15f32.to_radians().sin_cos();
        assert!(close(t.sample(1.0), Vec4::new(0.0, s, 0.0, c)), "{:?}", t.sample(1.0));
        // The same end rotation written as −q must not send the slerp the long way round.
        let t = Track::new(Interp::Linear, true, vec![0.0, 3.0], vec![Vec4::new(0.0, 0.0, 0.0, 1.0), Vec4::new(0.0, -h, 0.0, -h)]).unwrap();
        let q = t.sample(1.0);
        assert!(close(q, Vec4::new(0.0, s, 0.0, c)) || close(q, -Vec4::new(0.0, s, 0.0, c)), "{q:?}");
    }

    #[test]
    fn cubic_spline_follows_the_hermite_basis() {
        // Keys at 0 s (value 0, out-tangent 2) and 2 s (in-tangent −1, value 4), 1-D in x.
        // At s = 0.5 (t = 1): h00 = 0.5, h10 = 0.125, h01 = 0.5, h11 = −0.125, Δt = 2:
        // 0.5·0 + 0.125·2·2 + 0.5·4 + (−0.125)·2·(−1) = 0.5 + 2 + 0.25 = 2.75.
        let vals = vec![v3(9.0, 0.0, 0.0), v3(0.0, 0.0, 0.0), v3(2.0, 0.0, 0.0), v3(-1.0, 0.0, 0.0), v3(4.0, 0.0, 0.0), v3(9.0, 0.0, 0.0)];
        let t = Track::new(Interp::CubicSpline, false, vec![0.0, 2.0], vals).unwrap();
        assert!(close(t.sample(1.0), v3(2.75, 0.0, 0.0)), "{:?}", t.sample(1.0));
        // At s = 0.25 (t = 0.5): h00 = 0.84375, h10 = 0.140625, h01 = 0.15625, h11 = −0.046875:
        // 0.140625·4 + 0.15625·4 + (−0.046875)·2·(−1) = 0.5625 + 0.625 + 0.09375 = 1.28125.
        assert!(close(t.sample(0.5), v3(1.28125, 0.0, 0.0)), "{:?}", t.sample(0.5));
        // At the keys, the values themselves (not the tangents).
        assert!(close(t.sample(0.0), v3(0.0, 0.0, 0.0)) && close(t.sample(2.0), v3(4.0, 0.0, 0.0)));
    }

    #[test]
    fn bad_samplers_are_refused_naming_the_fault() {
        let e = Track::new(Interp::Linear, false, vec![0.0, 1.0, 2.0], vec![v3(0.0, 0.0, 0.0); 2]).unwrap_err();
        assert!(e.contains("3 input times need 3 output values") && e.contains("has 2"), "{e}");
        let e = Track::new(Interp::CubicSpline, false, vec![0.0, 1.0], vec![v3(0.0, 0.0, 0.0); 2]).unwrap_err();
        assert!(e.contains("need 6 output values"), "{e}");
        let e = Track::new(Interp::Step, false, vec![0.0, 1.0, 1.0], vec![v3(0.0, 0.0, 0.0); 3]).unwrap_err();
        assert!(e.contains("must increase") && e.contains("key 2"), "{e}");
        let e = Track::new(Interp::Step, false, vec![], vec![]).unwrap_err();
        assert!(e.contains("no keyframes"), "{e}");
        let e = Track::new(Interp::Linear, true, vec![0.0], vec![Vec4::ZERO]).unwrap_err();
        assert!(e.contains("zero quaternion"), "{e}");
    }

    #[test]
    fn frames_map_to_time_and_past_the_end_is_refused() {
        let anim = Animations { by_node: vec![], channels: 1, duration: 2.0 };
        let mut w = Vec::new();
        let info = resolve(Some(&anim), FrameTime::frame(48), None, &mut w).unwrap().unwrap();
        assert_eq!((info.fps, info.last_frame, info.time), (24.0, 48, Some(2.0)));
        let e = resolve(Some(&anim), FrameTime::frame(49), None, &mut w).unwrap_err().to_string();
        assert!(e.contains("frame 49") && e.contains("last frame is 48"), "{e}");
        // The scene's fps overrides the default, the settings' fps overrides both.
        assert_eq!(resolve(Some(&anim), FrameTime::default(), Some(30.0), &mut w).unwrap().unwrap().last_frame, 60);
        let at = FrameTime { frame: Some(10), fps: Some(5.0) };
        assert_eq!(resolve(Some(&anim), at, Some(30.0), &mut w).unwrap().unwrap().time, Some(2.0));
        let e = resolve(None, FrameTime::frame(1), None, &mut w).unwrap_err().to_string();
        assert!(e.contains("no animation"), "{e}");
        assert!(resolve(Some(&anim), FrameTime { frame: None, fps: Some(0.0) }, None, &mut w).is_err());
        // Only the frameless load warned that it renders the rest pose.
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("rest pose"), "{w:?}");
    }
}
