//! The fuzz targets. Each returns an outcome class (digits stripped from error messages, so
//! "index 7 out of range" and "index 9 out of range" are one class) and panics only on a bug.

use hemifarm_render::film::Film;
use hemifarm_render::wire::{decode_film, encode_film};
use hemifarm_render::{LoadOptions, Method, Rect, RenderSettings, Scene, render_tile};

fn class(prefix: &str, msg: &str) -> String {
    // Up to the first quote only: serde's `field` names and echoed "strings" would make every
    // input its own class, and so would numbers.
    let head = msg.split(['`', '"']).next().unwrap_or("");
    let mut s: String = head.chars().filter(|c| !c.is_ascii_digit()).collect();
    s.truncate(160);
    format!("{prefix}: {s}")
}

/// The loader's options under fuzzing: the default limits except for triangles. The default
/// twenty million is what a real scene may need and costs ~15 s of CPU and 2 GB to accept (a
/// 10 KB file instancing the room 2^20 times through a node DAG was the fuzzer's one "slow"
/// finding of its fourth run); a million keeps every accepted input within the target's
/// 5 s budget, so "slow" still means a cost that is not linear in what was accepted.
const FUZZ_LOAD: LoadOptions = LoadOptions { camera: None, max_triangles: 1_000_000 };

/// glTF bytes → scene; an accepted scene's invariants are checked and a 2×2 tile of it is
/// rendered (1 sample, depth 3), alternating the two integrators.
pub fn gltf(data: &[u8]) -> String {
    let scene = match Scene::from_gltf_slice(data, None, &FUZZ_LOAD) {
        Ok(s) => s,
        Err(e) => return class("refused", &e.to_string()),
    };
    assert_eq!(scene.triangle_count, scene.triangles.len(), "triangle_count disagrees with the triangle list");
    assert_eq!(scene.bvh.tris.len(), scene.triangles.len(), "BVH and triangle list differ in length");
    assert_eq!(scene.selection.pmf.len(), scene.lights.len(), "one selection probability per light");
    for (i, t) in scene.triangles.iter().enumerate() {
        assert!(t.normal.is_finite() && t.area.is_finite() && t.area > 0.0, "triangle {i}: normal {} area {}", t.normal, t.area);
        assert!((t.material as usize) < scene.materials.len(), "triangle {i}: material {} of {}", t.material, scene.materials.len());
    }
    let method = if data.len() % 2 == 0 { Method::Path } else { Method::Hemicache };
    let settings = RenderSettings {
        width: Some(2),
        height: Some(2),
        spp: Some(1),
        max_depth: 3,
        method,
        cells_z: 4,
        cells_phi: 4,
        ..RenderSettings::default()
    };
    settings.validate().expect("the fuzzer's own settings are valid");
    let out = render_tile(&scene, &settings, Rect { x: 0, y: 0, w: 2, h: 2 });
    assert_eq!(out.film.rect, Rect { x: 0, y: 0, w: 2, h: 2 });
    let nonfinite = out.film.channels.iter().flat_map(|c| c.data.iter()).filter(|v| !v.is_finite()).count();
    format!(
        "accepted: {} light kinds, {} warnings, {} non-finite pixels",
        scene.lights.len().min(3),
        scene.warnings.len().min(3),
        nonfinite.min(1)
    )
}

/// JSON bytes → settings → validate; valid settings' derived values are computed.
pub fn settings(data: &[u8]) -> String {
    let s: RenderSettings = match serde_json::from_slice(data) {
        Ok(s) => s,
        Err(e) => return class("unparsed", &e.to_string()),
    };
    match s.validate() {
        Err(e) => class("invalid", &e),
        Ok(()) => {
            // cache_capacity 0 is allowed: it turns the intersection cache off.
            let (spp, rays, depth, cells) = (s.spp(), s.shadow_rays_per_sample(), s.hemi_depth(), s.cells());
            assert!(spp >= 1 && rays >= 1 && depth >= 1 && cells >= 1, "valid settings with a zero derived value: {s:?}");
            assert!(s.cache_capacity() <= hemifarm_render::settings::limits::MAX_CACHE_CAPACITY.max(2 * cells), "{s:?}");
            // What is valid must survive a round trip unchanged (the coordinator stores it as JSON).
            let back: RenderSettings = serde_json::from_slice(&serde_json::to_vec(&s).unwrap()).expect("valid settings re-parse");
            assert_eq!(back, s, "settings changed in a JSON round trip");
            format!("valid: {:?}", s.method)
        }
    }
}

/// Reads a u32 little-endian from the front of `d`, advancing it (0 when short).
fn take_u32(d: &mut &[u8]) -> u32 {
    let mut b = [0u8; 4];
    let n = d.len().min(4);
    b[..n].copy_from_slice(&d[..n]);
    *d = &d[n..];
    u32::from_le_bytes(b)
}

/// Tile bytes: rect (x, y, w, h as u32 LE), a channel count byte, that many names
/// (length byte + UTF-8), then the pixel bytes. A decoded film must re-encode to the same bytes.
pub fn tile(data: &[u8]) -> String {
    let mut d = data;
    let rect = Rect { x: take_u32(&mut d), y: take_u32(&mut d), w: take_u32(&mut d), h: take_u32(&mut d) };
    let n = d.first().copied().unwrap_or(0) as usize;
    d = d.get(1..).unwrap_or(&[]);
    let mut names = Vec::new();
    for _ in 0..n {
        let len = d.first().copied().unwrap_or(0) as usize;
        let end = (1 + len).min(d.len());
        names.push(String::from_utf8_lossy(d.get(1..end).unwrap_or(&[])).into_owned());
        d = d.get(end..).unwrap_or(&[]);
    }
    match decode_film(rect, &names, d) {
        Err(e) => class("refused", &e),
        Ok(film) => {
            let Film { rect: r, channels } = &film;
            assert_eq!(*r, rect);
            assert_eq!(channels.len(), names.len());
            for c in channels {
                assert_eq!(c.data.len(), rect.area(), "channel {} has {} values for {} pixels", c.name, c.data.len(), rect.area());
            }
            let (names2, bytes2) = encode_film(&film);
            assert_eq!(names2, names);
            assert_eq!(bytes2, d, "decode then encode changed the bytes");
            format!("decoded: {} channels", names.len().min(4))
        }
    }
}

/// The byte form [`tile`] reads, for seeding its corpus.
pub fn tile_input(rect: Rect, names: &[&str], pixels: &[u8]) -> Vec<u8> {
    let mut v = Vec::new();
    for x in [rect.x, rect.y, rect.w, rect.h] {
        v.extend(x.to_le_bytes());
    }
    v.push(names.len() as u8);
    for n in names {
        v.push(n.len() as u8);
        v.extend(n.as_bytes());
    }
    v.extend(pixels);
    v
}
