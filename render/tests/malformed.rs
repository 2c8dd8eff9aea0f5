//! Bad input: each malformed scene is refused with a message naming the fault, and nothing
//! panics (ARCHITECTURE.md invariant 4). The corpus is made by breaking `room.gltf` one way at a time.

mod common;
use base64::Engine;
use common::*;
use serde_json::{Value, json};
use hemifarm_render::{LoadOptions, Scene};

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
fn no_camera() {
    let mut g = room();
    for n in g["nodes"].as_array_mut().unwrap() {
        n.as_object_mut().unwrap().remove("camera");
    }
    refuse("no camera", &g, &["no camera"]);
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
    refuse("1e39", &g, &["material 0", "non-finite"]);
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
