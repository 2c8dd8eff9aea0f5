//! The farm commands of the `hemifarm` binary (serve, submit, bench-farm) on the command line.
//! (Being an integration test of this package also makes `cargo test --workspace` build the
//! binary the end-to-end tests in `tests/` start.)

use std::process::Command;

fn hemifarm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hemifarm"))
}

#[test]
fn help_lists_the_farm_commands() {
    let o = hemifarm().arg("--help").output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    for cmd in ["render", "serve", "submit", "status", "bench-farm", "certs", "token", "pause", "resume", "requeue", "drain", "undrain"] {
        assert!(text.contains(cmd), "{cmd} missing from:\n{text}");
    }
}

#[test]
fn bad_serve_flags_fail_with_a_message() {
    let o = hemifarm().args(["serve", "--lease-timeout", "0", "--data-dir", "/nonexistent/x"]).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--lease-timeout"));
}

#[test]
fn submit_to_nowhere_fails_with_a_message() {
    let dir = std::env::temp_dir();
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes/tiny.gltf");
    let o = hemifarm()
        .current_dir(dir)
        .args(["submit", scene.to_str().unwrap(), "--server", "http://127.0.0.1:9", "--spp", "1"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot reach the farm"), "{}", String::from_utf8_lossy(&o.stderr));
}
