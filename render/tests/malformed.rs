//! Bad input: each malformed scene is refused with a message naming the fault, and nothing
//! panics (ARCHITECTURE.md invariant 4). The corpus is made by breaking `room.gltf` one way at a time.

mod common;
use base64::Engine;
use common::*;
use hemifarm_render::{LoadOptions, Scene};
use serde_json::{Value, json};

fn room() -> Value {
    serde_json::from_slice(&std::fs::read(scenes_dir().join("room.gltf")).unwrap()).unwrap()
}

fn buffer(g: &Value) -> Vec<u8> {
    let uri = g["buffers"][0]["uri"].as_str().unwrap();
    base64::engine::general_purpose::STANDARD.decode(uri.split_once(',').unwrap().1).unwrap()
}

fn set_buffer(g: &mut Value, bytes: &[u8]) {
    g["buffers"][0]["uri"] =
        json!(format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(bytes)));
    g["buffers"][0]["byteLength"] = json!(bytes.len());
}

fn load_bytes(bytes: &[u8], opts: &LoadOptions) -> Result<Scene, String> {
    Scene::from_gltf_slice(bytes, None, opts).map_err(|e| e.to_string())
}

fn refuse(name: &str, g: &Value, expect: &[&str]) {
    refuse_bytes(name, &serde_json::to_vec(g).unwrap(), expect, &LoadOptions::default());
}

fn refuse_bytes(name: &str, bytes: &[u8], expect: &[&str], opts: &LoadOptions) {
    match load_bytes(bytes, opts) {
        Ok(_) => panic!("{name}: a malformed scene was accepted"),
        Err(msg) => {
            for e in expect {
                assert!(msg.contains(e), "{name}: error {msg:?} does not mention {e:?}");
            }
        }
    }
}

fn byte_offset(g: &Value, accessor: usize) -> usize {
    let view = g["accessors"][accessor]["bufferView"].as_u64().unwrap() as usize;
    g["bufferViews"][view]["byteOffset"].as_u64().unwrap_or(0) as usize
}

#[test]
fn the_unbroken_room_loads() {
    let s = load_bytes(&serde_json::to_vec(&room()).unwrap(), &LoadOptions::default()).unwrap();
    assert_eq!(s.triangle_count, 36);
    assert!(s.warnings.is_empty(), "{:?}", s.warnings);
}

#[test]
fn not_gltf_at_all() {
    refuse_bytes("garbage", b"\x00\x01hello", &["glTF"], &LoadOptions::default());
    refuse_bytes("empty", b"", &["glTF"], &LoadOptions::default());
    let mut truncated = serde_json::to_vec(&room()).unwrap();
    truncated.truncate(truncated.len() / 2);
    refuse_bytes("truncated", &truncated, &["glTF"], &LoadOptions::default());
    refuse_bytes("bad glb", b"glTF\x02\x00\x00\x00\xff\xff\xff\xff", &["glTF"], &LoadOptions::default());
}

#[test]
fn no_camera_gets_an_automatic_one_with_a_warning() {
    let mut g = room();
    for n in g["nodes"].as_array_mut().unwrap() {
        n.as_object_mut().unwrap().remove("camera");
    }
    let s = load_bytes(&serde_json::to_vec(&g).unwrap(), &LoadOptions::default()).unwrap();
    assert!(s.warnings.iter().any(|w| w.contains("no camera") && w.contains("automatic")), "{:?}", s.warnings);
    // Asking for a camera that is not there is still an error.
    refuse_bytes(
        "no camera 0",
        &serde_json::to_vec(&g).unwrap(),
        &["--camera 0", "0 camera"],
        &LoadOptions { camera: Some(0), ..Default::default() },
    );
}

fn png(w: u32, h: u32) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, w, h);
        e.set_color(png::ColorType::Rgba);
        let mut wr = e.write_header().unwrap();
        wr.write_image_data(&vec![200u8; (w * h * 4) as usize]).unwrap();
    }
    out
}

/// The room with material 0 textured by one image given as a data URI.
fn room_with_image(image: &[u8], mime: &str) -> Value {
    let mut g = room();
    let uri = format!("data:{mime};base64,{}", base64::engine::general_purpose::STANDARD.encode(image));
    g["images"] = json!([{"uri": uri, "name": "wallpaper"}]);
    g["textures"] = json!([{"source": 0}]);
    g["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] = json!({"index": 0});
    g
}

#[test]
fn a_good_texture_loads_without_warnings() {
    let s = load_bytes(&serde_json::to_vec(&room_with_image(&png(4, 4), "image/png")).unwrap(), &LoadOptions::default()).unwrap();
    assert!(s.warnings.is_empty(), "{:?}", s.warnings);
    assert!(s.materials[0].base_color_texture.is_some());
}

#[test]
fn texture_index_out_of_range() {
    let mut g = room_with_image(&png(4, 4), "image/png");
    g["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] = json!({"index": 7});
    refuse("texture 7", &g, &["baseColorTexture", "index"]);
    let mut g = room_with_image(&png(4, 4), "image/png");
    g["textures"][0]["source"] = json!(3);
    refuse("image 3", &g, &["textures[0].source"]);
}

#[test]
fn an_image_that_does_not_decode_is_a_warning_and_the_factor_is_used() {
    for (bytes, mime, says) in [
        (b"definitely not an image".to_vec(), "image/png", "neither PNG nor JPEG"),
        (png(4, 4)[..40].to_vec(), "image/png", "PNG"),
        (include_bytes!("data/solid_200_100_50.jpg")[..200].to_vec(), "image/jpeg", "JPEG"),
    ] {
        let s = load_bytes(&serde_json::to_vec(&room_with_image(&bytes, mime)).unwrap(), &LoadOptions::default()).unwrap();
        let w = s.warnings.join("\n");
        assert!(w.contains("image 0 (wallpaper)") && w.contains(says) && w.contains("constant factors"), "{w}");
        assert!(s.materials[0].base_color_texture.is_none());
    }
}

#[test]
fn decompression_bombs_are_refused_from_the_header() {
    // A PNG header claiming 50000 × 50000 (2.5 G texels) and nothing behind it: refused
    // before any pixel is allocated.
    let mut bomb = Vec::new();
    {
        let e = png::Encoder::new(&mut bomb, 50_000, 50_000);
        let _ = e.write_header().unwrap();
    }
    refuse("png bomb", &room_with_image(&bomb, "image/png"), &["image 0 (wallpaper)", "50000×50000", "texels"]);
    // The same for a JPEG: patch the frame header (SOF0: FF C0, length, precision, height, width).
    let mut jpeg = include_bytes!("data/solid_200_100_50.jpg").to_vec();
    let sof = jpeg.windows(2).position(|w| w == [0xff, 0xc0]).unwrap();
    jpeg[sof + 5..sof + 7].copy_from_slice(&50_000u16.to_be_bytes());
    jpeg[sof + 7..sof + 9].copy_from_slice(&50_000u16.to_be_bytes());
    refuse("jpeg bomb", &room_with_image(&jpeg, "image/jpeg"), &["image 0", "50000×50000", "texels"]);
}

#[test]
fn uv_accessor_of_the_wrong_type() {
    // TEXCOORD_0 pointing at the VEC3 normals.
    let mut g = room();
    g["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] = json!(1);
    refuse("uv vec3", &g, &["accessor 1", "TEXCOORD_0", "Vec2"]);
    // TEXCOORD_0 as unnormalized unsigned bytes (glTF requires them normalized).
    let mut g = room();
    let n = g["accessors"].as_array().unwrap().len();
    g["accessors"].as_array_mut().unwrap().push(json!({"bufferView": 2, "componentType": 5121, "count": 4, "type": "VEC2"}));
    g["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] = json!(n);
    refuse("uv u8", &g, &[&format!("accessor {n}"), "TEXCOORD_0", "normalized"]);
}

#[test]
fn non_finite_normals_are_ignored_with_a_warning() {
    let mut g = room();
    let mut b = buffer(&g);
    let o = byte_offset(&g, 1);
    b[o..o + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    set_buffer(&mut g, &b);
    let s = load_bytes(&serde_json::to_vec(&g).unwrap(), &LoadOptions::default()).unwrap();
    let w = s.warnings.join("\n");
    assert!(w.contains("mesh 0") && w.contains("NORMAL (accessor 1)") && w.contains("non-finite") && w.contains("ignored"), "{w}");
}

#[test]
fn camera_index_out_of_range() {
    refuse_bytes(
        "camera 5",
        &serde_json::to_vec(&room()).unwrap(),
        &["--camera 5", "1 camera"],
        &LoadOptions { camera: Some(5), ..Default::default() },
    );
}

#[test]
fn orthographic_only() {
    let mut g = room();
    g["cameras"][0] = json!({"type": "orthographic", "orthographic": {"xmag": 1.0, "ymag": 1.0, "znear": 0.01, "zfar": 100.0}});
    refuse("orthographic", &g, &["orthographic"]);
}

#[test]
fn bad_fov() {
    let mut g = room();
    g["cameras"][0]["perspective"]["yfov"] = json!(4.0);
    refuse("yfov", &g, &["yfov"]);
}

#[test]
fn no_triangles() {
    let mut g = room();
    for n in g["nodes"].as_array_mut().unwrap() {
        n.as_object_mut().unwrap().remove("mesh");
    }
    refuse("no meshes", &g, &["no triangles"]);
}

#[test]
fn nan_position() {
    let mut g = room();
    let mut b = buffer(&g);
    let o = byte_offset(&g, 0);
    b[o..o + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    set_buffer(&mut g, &b);
    refuse("NaN", &g, &["accessor 0", "not finite"]);
}

#[test]
fn infinite_position() {
    let mut g = room();
    let mut b = buffer(&g);
    let o = byte_offset(&g, 3) + 4;
    b[o..o + 4].copy_from_slice(&f32::INFINITY.to_le_bytes());
    set_buffer(&mut g, &b);
    refuse("inf", &g, &["accessor 3", "not finite"]);
}

#[test]
fn index_out_of_range() {
    let mut g = room();
    let mut b = buffer(&g);
    let o = byte_offset(&g, 2);
    b[o..o + 4].copy_from_slice(&99u32.to_le_bytes());
    set_buffer(&mut g, &b);
    refuse("index", &g, &["mesh 0", "primitive 0", "index 99 is out of range"]);
}

#[test]
fn accessor_count_past_its_view() {
    let mut g = room();
    g["accessors"][0]["count"] = json!(1000);
    refuse("count", &g, &["accessor 0", "do not fit"]);
}

#[test]
fn buffer_view_past_its_buffer() {
    let mut g = room();
    g["bufferViews"][0]["byteOffset"] = json!(1_000_000);
    refuse("view", &g, &["past the end of buffer 0"]);
}

#[test]
fn missing_position() {
    let mut g = room();
    g["meshes"][1]["primitives"][0]["attributes"].as_object_mut().unwrap().remove("POSITION");
    refuse("no POSITION", &g, &["meshes[1]", "POSITION"]);
}

#[test]
fn position_of_wrong_type() {
    let mut g = room();
    g["accessors"][0]["type"] = json!("VEC2");
    refuse("VEC2", &g, &["accessor 0", "VEC3"]);
}

#[test]
fn indices_not_a_multiple_of_three() {
    let mut g = room();
    g["accessors"][2]["count"] = json!(5);
    refuse("count 5", &g, &["mesh 0", "multiple of 3"]);
}

#[test]
fn bad_base64() {
    let mut g = room();
    g["buffers"][0]["uri"] = json!("data:application/octet-stream;base64,@@@not base64@@@");
    refuse("base64", &g, &["buffer 0", "base64"]);
}

#[test]
fn external_buffer_not_supplied() {
    let mut g = room();
    g["buffers"][0]["uri"] = json!("room.bin");
    refuse("external", &g, &["buffer 0", "room.bin"]);
}

#[test]
fn external_buffer_outside_scene_folder() {
    let mut g = room();
    g["buffers"][0]["uri"] = json!("../../etc/passwd");
    let dir = std::env::temp_dir();
    let e = Scene::from_gltf_slice(&serde_json::to_vec(&g).unwrap(), Some(&dir), &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("outside the scene's folder"), "{e}");
}

#[test]
fn short_buffer() {
    let mut g = room();
    let n = g["buffers"][0]["byteLength"].as_u64().unwrap();
    g["buffers"][0]["byteLength"] = json!(n + 100);
    refuse("byteLength", &g, &["buffer 0", "byteLength"]);
}

#[test]
fn negative_emission() {
    let mut g = room();
    g["materials"][2]["emissiveFactor"] = json!([1.0, -1.0, 0.0]);
    refuse("emission", &g, &["material 2", "non-negative"]);
}

#[test]
fn overflowing_factor_is_not_finite() {
    let mut g = room();
    g["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"] = json!([1e39, 0.5, 0.5, 1.0]);
    // Depending on serde_json's features (unified across the workspace), the JSON parser
    // refuses the f32 overflow itself, naming its position, or the loader refuses the factor.
    let msg = load_bytes(&serde_json::to_vec(&g).unwrap(), &LoadOptions::default()).err().expect("1e39 was accepted");
    assert!(
        (msg.contains("material 0") && msg.contains("non-finite")) || (msg.contains("number out of range") && msg.contains("column")),
        "1e39: {msg}"
    );
}

#[test]
fn bad_extras() {
    let mut g = room();
    g["scenes"][0]["extras"]["resolution"] = json!([0, 256]);
    refuse("resolution", &g, &["resolution"]);
    let mut g = room();
    g["scenes"][0]["extras"]["background_radiance"] = json!([1.0, "x", 0.0]);
    refuse("background", &g, &["background_radiance"]);
}

#[test]
fn dangling_reference() {
    let mut g = room();
    g["accessors"][0]["bufferView"] = json!(999);
    refuse("dangling", &g, &["glTF"]);
}

#[test]
fn cyclic_node_hierarchy() {
    let mut g = room();
    g["nodes"][0]["children"] = json!([0]);
    // Either the gltf crate's validation or our depth limit must refuse it.
    assert!(load_bytes(&serde_json::to_vec(&g).unwrap(), &LoadOptions::default()).is_err());
}

#[test]
fn bad_spot_cone() {
    let mut g = room();
    g["extensionsUsed"] = json!(["KHR_lights_punctual"]);
    g["extensions"] = json!({"KHR_lights_punctual": {"lights": [{"type": "spot", "intensity": 100.0, "spot": {"outerConeAngle": 2.5, "innerConeAngle": 0.1}}]}});
    g["nodes"].as_array_mut().unwrap().push(json!({"name": "spot", "extensions": {"KHR_lights_punctual": {"light": 0}}}));
    let n = g["nodes"].as_array().unwrap().len() - 1;
    g["scenes"][0]["nodes"].as_array_mut().unwrap().push(json!(n));
    refuse("spot", &g, &["light 0", "outerConeAngle"]);
}

#[test]
fn unsupported_features_are_warnings_not_errors() {
    let mut g = room();
    g["meshes"][0]["primitives"][0]["mode"] = json!(0); // POINTS
    g["materials"][1]["pbrMetallicRoughness"]["metallicFactor"] = json!(0.5);
    g["extensionsUsed"] = json!(["KHR_lights_punctual", "KHR_materials_clearcoat"]);
    g["extensions"] = json!({"KHR_lights_punctual": {"lights": [{"type": "directional", "intensity": 1.0}]}});
    g["nodes"][0]["extensions"] = json!({"KHR_lights_punctual": {"light": 0}});
    let s = load_bytes(&serde_json::to_vec(&g).unwrap(), &LoadOptions::default()).unwrap();
    let all = s.warnings.join("\n");
    for w in ["mode", "Lambertian", "KHR_materials_clearcoat", "directional"] {
        assert!(all.contains(w), "no warning about {w}: {all}");
    }
    assert_eq!(s.triangle_count, 34, "the POINTS primitive was skipped");
}

#[test]
fn external_bin_and_glb_load_the_same_scene() {
    let g = room();
    let bin = buffer(&g);
    let dir = std::env::temp_dir().join(format!("hemifarm-ext-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // .gltf + external .bin
    let mut ext = g.clone();
    ext["buffers"][0] = json!({"byteLength": bin.len(), "uri": "room%20data.bin"});
    std::fs::write(dir.join("room data.bin"), &bin).unwrap();
    std::fs::write(dir.join("room.gltf"), serde_json::to_vec(&ext).unwrap()).unwrap();
    let a = Scene::load(&dir.join("room.gltf"), &LoadOptions::default()).unwrap();
    // .glb: JSON chunk + BIN chunk
    let mut glbj = g.clone();
    glbj["buffers"][0] = json!({"byteLength": bin.len()});
    let mut js = serde_json::to_vec(&glbj).unwrap();
    while js.len() % 4 != 0 {
        js.push(b' ');
    }
    let mut b = bin.clone();
    while b.len() % 4 != 0 {
        b.push(0);
    }
    let mut glb = Vec::new();
    glb.extend(b"glTF");
    glb.extend(2u32.to_le_bytes());
    glb.extend(((12 + 8 + js.len() + 8 + b.len()) as u32).to_le_bytes());
    glb.extend((js.len() as u32).to_le_bytes());
    glb.extend(b"JSON");
    glb.extend(&js);
    glb.extend((b.len() as u32).to_le_bytes());
    glb.extend(b"BIN\0");
    glb.extend(&b);
    let c = load_bytes(&glb, &LoadOptions::default()).unwrap();
    let d = load("room");
    let settings = hemifarm_render::RenderSettings { width: Some(24), height: Some(24), spp: Some(2), ..Default::default() };
    let fa = render(&a, &settings, 1, 8);
    assert_eq!(fa, render(&c, &settings, 1, 8));
    assert_eq!(fa, render(&d, &settings, 1, 8));
}
