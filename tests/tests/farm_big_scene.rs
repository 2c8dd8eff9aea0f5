//! Scenes stream: uploads go to a temporary file per request while hashed, so concurrent
//! uploads of one scene all succeed and store it once, and the `--max-upload-mb` limit is
//! counted as the bytes arrive (a JSON 413, no file left behind); and a scene larger than one
//! gRPC message (256 MiB) goes through the farm: the worker fetches it in chunks
//! (`StreamScene`), checks its sha256, and renders it bit-identical to `hemifarm render`.
//!
//! The big file is generated here (not kept in git): `room.gltf` as a `.glb` whose binary chunk
//! carries 300 MiB of bytes no accessor reads, so the scene is big to move but quick to render.

use base64::Engine;
use hemifarm_e2e::{Coordinator, TempDir, assert_identical, local_render, scene};
use serde_json::{Value, json};
use std::path::Path;
use std::time::Duration;

/// The old single-message cap the scene must exceed.
const OLD_MESSAGE_CAP: usize = 256 << 20;
const PADDING: usize = 300 << 20;

/// `room.gltf` as a GLB with `padding` unread bytes after its data (a pattern, so chunks that
/// arrive out of order or shifted change the hash).
fn write_padded_glb(out: &Path, padding: usize) -> usize {
    let mut doc: Value = serde_json::from_slice(&std::fs::read(scene("room.gltf")).unwrap()).unwrap();
    let buffers = doc["buffers"].as_array().unwrap();
    assert_eq!(buffers.len(), 1, "room.gltf has one buffer");
    let uri = buffers[0]["uri"].as_str().unwrap();
    let b64 = uri.split_once("base64,").expect("a data URI").1;
    let mut bin = base64::engine::general_purpose::STANDARD.decode(b64).unwrap();
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    bin.extend((0..padding).map(|i| (i as u32).wrapping_mul(2_654_435_761).to_le_bytes()[3]));
    doc["buffers"] = json!([{ "byteLength": bin.len() }]);
    let mut text = serde_json::to_vec(&doc).unwrap();
    while text.len() % 4 != 0 {
        text.push(b' ');
    }
    let total = 12 + 8 + text.len() + 8 + bin.len();
    let mut glb = Vec::with_capacity(total);
    glb.extend_from_slice(b"glTF");
    glb.extend_from_slice(&2u32.to_le_bytes());
    glb.extend_from_slice(&(total as u32).to_le_bytes());
    glb.extend_from_slice(&(text.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"JSON");
    glb.extend_from_slice(&text);
    glb.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"BIN\0");
    glb.extend_from_slice(&bin);
    std::fs::write(out, &glb).unwrap();
    glb.len()
}

#[test]
fn a_scene_larger_than_one_message_streams_to_the_worker_and_renders_bit_identical() {
    let dir = TempDir::new("big-scene");
    let path = dir.path().join("room_padded.glb");
    let size = write_padded_glb(&path, PADDING);
    assert!(size > OLD_MESSAGE_CAP, "{size} bytes would still fit one message");

    let c = Coordinator::start(dir.path(), &["--local-workers", "0", "--max-upload-mb", "400"]);
    let _w = c.start_worker(dir.path(), "worker-big", &["--slots", "2"]);
    c.wait_workers(1);
    let settings = r#"{"width":48,"height":48,"spp":4,"tile_size":16}"#;
    let id = c.http.submit_ok(&path, settings);
    let job = c.http.wait_terminal(&id, Duration::from_secs(240));
    assert_eq!(job["state"], "done", "{job}\n{}", c.log_text());
    // The data dir holds the scene once, under its hash, and no staged upload.
    let names: Vec<String> =
        std::fs::read_dir(dir.path().join("data/scenes")).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names.len(), 1, "{names:?}");
    assert_eq!(std::fs::metadata(dir.path().join("data/scenes").join(&names[0])).unwrap().len(), size as u64);

    let farm = dir.path().join("farm.exr");
    c.http.download(&id, &farm);
    let local = dir.path().join("local.exr");
    local_render(&path, &local, &["--width", "48", "--height", "48", "--spp", "4", "--tile", "16"]);
    assert_identical(&farm, &local);
    // The big file is not needed any more; the temp dir goes on drop, this frees it early.
    std::fs::remove_file(&path).unwrap();
}

/// Files in the data dir's scene folder: stored scenes (64-hex names) and anything else.
fn scene_files(data: &Path) -> (Vec<String>, Vec<String>) {
    std::fs::read_dir(data.join("scenes"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .partition(|n| n.len() == 64 && n.bytes().all(|b| b.is_ascii_hexdigit()))
}

/// `tiny.gltf` padded with trailing spaces (still valid JSON) to exactly `len` bytes.
fn padded_gltf(len: usize) -> Vec<u8> {
    let mut b = std::fs::read(scene("tiny.gltf")).unwrap();
    assert!(b.len() <= len);
    b.resize(len, b' ');
    b
}

#[test]
fn twenty_concurrent_uploads_of_one_scene_all_succeed_and_store_it_once() {
    let dir = TempDir::new("upload-concurrent");
    // One client, twenty uploads at once: above the per-client in-flight limit (16 by
    // default), which is not what this test is about.
    let c = Coordinator::start(dir.path(), &["--local-workers", "0", "--uploads-per-client", "32"]);
    let bytes = std::fs::read(scene("room.gltf")).unwrap();
    let settings = r#"{"width":16,"height":16,"spp":1}"#;
    let answers: Vec<(u16, Value)> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..20).map(|_| s.spawn(|| c.http.submit(bytes.clone(), settings))).collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (status, v) in &answers {
        assert_eq!(*status, 201, "{v}");
    }
    let (stored, other) = scene_files(&dir.path().join("data"));
    assert_eq!(stored.len(), 1, "{stored:?}");
    assert!(other.is_empty(), "staged uploads left behind: {other:?}");
    assert_eq!(std::fs::read(dir.path().join("data/scenes").join(&stored[0])).unwrap(), bytes, "the stored scene is the upload");
}

#[test]
fn the_upload_limit_is_counted_as_bytes_arrive_and_answers_a_json_413() {
    let dir = TempDir::new("upload-limit");
    let c = Coordinator::start(dir.path(), &["--local-workers", "0", "--max-upload-mb", "1"]);
    let settings = r#"{"width":16,"height":16,"spp":1}"#;
    // One byte over 1 MiB: within the body's 1 MiB of slack, so it is the handler's streaming
    // count that refuses it.
    let (status, v) = c.http.submit(padded_gltf((1 << 20) + 1), settings);
    assert_eq!((status, v["error"]["code"].as_str()), (413, Some("too_large")), "{v}");
    let msg = v["error"]["message"].as_str().unwrap_or("");
    assert!(msg.contains("--max-upload-mb") && msg.contains("1048576"), "{msg}");
    let (stored, other) = scene_files(&dir.path().join("data"));
    assert!(stored.is_empty() && other.is_empty(), "a refused upload left {stored:?} {other:?}");
    // Exactly at the limit it is accepted.
    let (status, v) = c.http.submit(padded_gltf(1 << 20), settings);
    assert_eq!(status, 201, "{v}");
    // A scene that does not load is refused and not stored.
    let (status, v) = c.http.submit(b"{\"asset\": 1}".to_vec(), settings);
    assert_eq!((status, v["error"]["code"].as_str()), (422, Some("invalid_scene")), "{v}");
    let (stored, other) = scene_files(&dir.path().join("data"));
    assert_eq!((stored.len(), other.len()), (1, 0), "{stored:?} {other:?}");
}

/// `hemifarm bench --only-production --quick` keeps the production-sized scenes' code path
/// alive at a small size: the CSV is well-formed and its numbers are consistent (ratios and
/// identities, never timings against a threshold).
#[test]
fn bench_production_quick_writes_consistent_measurements() {
    let dir = TempDir::new("bench-production");
    let out = dir.path().join("out");
    let o = std::process::Command::new(hemifarm_e2e::bin("hemifarm"))
        .current_dir(hemifarm_e2e::repo_root())
        .args(["bench", "--only-production", "--quick", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "bench --only-production failed:\n{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("production.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 1, "{text}");
    let col = |name: &str| rows[0][header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"))];
    assert!(col("triangles") >= 20_000.0, "{text}");
    assert_eq!(col("texels"), 256.0 * 256.0);
    assert_eq!(col("bytes_per_texel"), 4.0, "RGBA8");
    assert!(col("file_bytes") > col("triangles") * 4.0, "{text}");
    assert!(col("peak_rss") >= col("rss_after") && col("rss_after") > 0.0, "{text}");
    assert!(col("bytes_per_triangle") > 0.0, "{text}");
    for c in [
        "load_seconds",
        "bvh_seconds",
        "render_seconds",
        "closest_overhead",
        "occluded_overhead",
        "bvh_ploc_thread_seconds",
        "bvh_cwbvh_thread_seconds",
    ] {
        assert!(col(c).is_finite() && col(c) > 0.0, "{c}: {text}");
    }
    // The build's steps are timed inside the timed build, one chunk at this size, no tie guard.
    let steps: f64 = ["bvh_boxes_seconds", "bvh_tie_check_seconds", "bvh_partition_seconds", "bvh_chunks_seconds", "bvh_reorder_seconds"]
        .iter()
        .map(|c| col(c))
        .sum();
    assert!(steps <= col("bvh_seconds") + 5e-3, "{text}");
    assert!(col("bvh_ploc_thread_seconds") <= col("bvh_chunks_seconds") + 5e-3, "{text}");
    assert_eq!((col("bvh_chunk_count"), col("bvh_jittered")), (1.0, 0.0), "{text}");
    let md = std::fs::read_to_string(out.join("production.md")).unwrap();
    assert!(md.contains("## Production-sized scenes") && md.contains("hemifarm bench --only-production --quick"), "{md}");
}
