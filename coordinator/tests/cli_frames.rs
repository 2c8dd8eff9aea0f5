//! `hemifarm render --frames / --frame` on the real binary: `#`-padded names, one frame writing
//! exactly `-o`, frame N of a range (posed within a `--frame-chunk`) bit-identical to
//! `--frame N`, bad ranges refused before
//! anything is written.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hemifarm"))
}

fn scene(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes").join(name).to_string_lossy().into_owned()
}

fn tmp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hemifarm-cli-frames-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const SMALL: [&str; 9] = ["--width", "24", "--height", "24", "--spp", "2", "--threads", "2", "--quiet"];

#[test]
fn a_range_writes_numbered_frames_equal_to_single_frames() {
    let d = tmp_dir("range");
    let pattern = d.join("out_####.exr");
    let out = bin()
        .args(["render", &scene("room_moving_cube.gltf"), "--frames", "3-7:2", "-o", pattern.to_str().unwrap(), "--method", "hemicache"])
        // One chunk: frames 5 and 7 are posed from frame 3's scene, not loaded.
        .args(["--frame-chunk", "3"])
        .args(SMALL)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut names: Vec<String> = std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(names, ["out_0003.exr", "out_0005.exr", "out_0007.exr"]);
    // --frame 5 writes exactly -o, and the same bytes as frame 5 of the range.
    let single = d.join("single.exr");
    let out = bin()
        .args(["render", &scene("room_moving_cube.gltf"), "--frame", "5", "-o", single.to_str().unwrap(), "--method", "hemicache"])
        .args(SMALL)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read(&single).unwrap(), std::fs::read(d.join("out_0005.exr")).unwrap());
    assert_ne!(std::fs::read(d.join("out_0003.exr")).unwrap(), std::fs::read(d.join("out_0005.exr")).unwrap());
}

#[test]
fn bad_ranges_are_refused_before_rendering() {
    let d = tmp_dir("bad");
    let pattern = d.join("f_##.exr");
    for (frames, expect) in
        [("1-10000000", "exceeds"), ("5-1", "backwards"), ("0:0", "step must be at least 1"), ("40-60", "last frame is 48")]
    {
        let out = bin()
            .args(["render", &scene("room_camera_move.gltf"), "--frames", frames, "-o", pattern.to_str().unwrap()])
            .args(SMALL)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(expect), "--frames {frames}: {err}");
    }
    // Several frames need a # in the output name; a still scene has no frames.
    let out = bin()
        .args(["render", &scene("room_camera_move.gltf"), "--frames", "1-2", "-o", d.join("x.exr").to_str().unwrap()])
        .args(SMALL)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("needs a # run"), "{}", String::from_utf8_lossy(&out.stderr));
    let out = bin()
        .args(["render", &scene("room_camera_move.gltf"), "--frames", "1-2", "--frame-chunk", "0", "-o", pattern.to_str().unwrap()])
        .args(SMALL)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("--frame-chunk must be at least 1"), "{}", String::from_utf8_lossy(&out.stderr));
    let out =
        bin().args(["render", &scene("room.gltf"), "--frame", "2", "-o", d.join("x.exr").to_str().unwrap()]).args(SMALL).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("no animation"), "{}", String::from_utf8_lossy(&out.stderr));
    let out = bin()
        .args(["render", &scene("room_camera_move.gltf"), "--frame", "2", "--frames", "1-3", "-o", pattern.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert_eq!(std::fs::read_dir(&d).unwrap().count(), 0, "nothing may be written");
}
