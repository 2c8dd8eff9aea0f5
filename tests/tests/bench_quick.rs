//! `hemifarm bench --quick` end to end: every stage runs, the CSVs are well-formed (the
//! columns, finite numbers, one row per planned run), and the charts and report are written.
//! Uses the release binary the CI script builds first (`cargo build --release --workspace`).
//! The denoised series need OIDN (CI installs it; `HEMIFARM_SKIP_OIDN_TESTS=1` opts out, as
//! for the denoise tests); Cycles is given a Python without bpy, so the bench must say
//! "Cycles not run: bpy missing" and carry on.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn hemifarm() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|| repo_root().join("target"));
    let bin = target.join("release").join("hemifarm");
    assert!(bin.exists(), "{} is missing: run `cargo build --release --workspace` first", bin.display());
    bin
}

/// Header and records of a CSV without quoted fields (the bench writes none in --quick).
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().expect("empty CSV").split(',').map(String::from).collect();
    let rows: Vec<Vec<String>> = lines.filter(|l| !l.is_empty()).map(|l| l.split(',').map(String::from).collect()).collect();
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), header.len(), "{} row {}: {} fields, header has {}", path.display(), i + 1, r.len(), header.len());
    }
    (header, rows)
}

#[test]
fn bench_quick_runs_every_stage_and_writes_well_formed_results() {
    let out = std::env::temp_dir().join(format!("hemifarm-bench-quick-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = Command::new(hemifarm())
        .current_dir(repo_root())
        .args(["bench", "--quick", "--cycles-python", "/nonexistent/python-without-bpy", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "bench --quick failed:\n{}", String::from_utf8_lossy(&o.stderr));

    // Every stage is recorded; none failed; the ones that need nothing optional ran.
    let stages: Vec<serde_json::Value> = serde_json::from_str(&std::fs::read_to_string(out.join("stages.json")).unwrap()).unwrap();
    let status: HashMap<&str, &str> = stages.iter().map(|s| (s["name"].as_str().unwrap(), s["status"].as_str().unwrap())).collect();
    for name in ["renders", "peers-csv", "traversal", "charts", "report"] {
        assert_eq!(status.get(name), Some(&"ok"), "stage {name}: {stages:?}");
    }
    for name in ["peers-mitsuba", "farm"] {
        assert!(matches!(status.get(name), Some(&"ok") | Some(&"skipped")), "stage {name}: {stages:?}");
    }
    let note = |name: &str| stages.iter().find(|s| s["name"] == name).and_then(|s| s["note"].as_str()).unwrap_or("").to_string();
    assert_eq!(status.get("peers-cycles"), Some(&"skipped"), "{stages:?}");
    assert!(note("peers-cycles").starts_with("Cycles not run: bpy missing"), "{}", note("peers-cycles"));
    let oidn = std::env::var_os("HEMIFARM_SKIP_OIDN_TESTS").is_none_or(|v| v != "1");
    if oidn {
        assert_eq!(status.get("denoise"), Some(&"ok"), "the denoised series need OIDN (HEMIFARM_OIDN_LIB): {}", note("denoise"));
    }

    // runs.csv: the columns, finite numbers, one row per planned run.
    let (header, rows) = read_csv(&out.join("runs.csv"));
    for col in [
        "scene",
        "method",
        "setting",
        "width",
        "height",
        "spp",
        "seconds",
        "relmse",
        "rmse",
        "mean_lum_ratio",
        "flip",
        "rays_camera",
        "rays_hemisphere",
        "rays_path",
        "rays_shadow",
        "rays_total",
        "rays_per_pixel",
        "cells_traced_per_pixel",
        "cache_hit_ratio",
        "projection_share",
        "seam_relmse",
        "interior_relmse",
        "threads",
        "tile",
        "relmse_8x8",
        "denoise_seconds",
    ] {
        assert!(header.iter().any(|h| h == col), "runs.csv has no column {col}: {header:?}");
    }
    let text_cols = ["stage", "scene", "method", "setting", "reference"];
    for r in &rows {
        for (h, v) in header.iter().zip(r) {
            if !text_cols.contains(&h.as_str()) {
                let x: f64 = v.parse().unwrap_or_else(|_| panic!("runs.csv {h} = {v:?} is not a number"));
                assert!(x.is_finite() && x >= 0.0, "runs.csv {h} = {v} in {r:?}");
            }
        }
    }
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    for r in &rows {
        assert!(r[col("seconds")].parse::<f64>().unwrap() > 0.0 && r[col("rays_total")].parse::<u64>().unwrap() > 0, "{r:?}");
    }
    let plan: Vec<serde_json::Value> = serde_json::from_str(&std::fs::read_to_string(out.join("plan.json")).unwrap()).unwrap();
    assert_eq!(rows.len(), plan.len(), "one row per planned run");
    for (p, r) in plan.iter().zip(&rows) {
        assert_eq!(p["stage"].as_str().unwrap(), r[col("stage")]);
        assert_eq!(p["scene"].as_str().unwrap(), r[col("scene")]);
        assert_eq!(p["setting"].as_str().unwrap(), r[col("setting")]);
        assert_eq!(p["spp"].as_u64().unwrap().to_string(), r[col("spp")]);
    }
    for stage in ["curve", "paper", "capacity", "tile", "cells", "projection", "guard", "resolution"] {
        assert!(rows.iter().any(|r| r[col("stage")] == stage), "no {stage} runs");
    }
    if oidn {
        // Both denoised series, with the denoise inside their time.
        for series in ["path + OIDN", "hemicache + OIDN"] {
            let r = rows.iter().find(|r| r[col("setting")] == series).unwrap_or_else(|| panic!("no {series} run"));
            let (s, d): (f64, f64) = (r[col("seconds")].parse().unwrap(), r[col("denoise_seconds")].parse().unwrap());
            assert!(d > 0.0 && d < s, "{series}: denoise {d} s of {s} s");
        }
    }

    // traversal.csv: both implementations, finite rates.
    let (th, trows) = read_csv(&out.join("traversal.csv"));
    let rps = th.iter().position(|h| h == "rays_per_second").unwrap();
    assert!(trows.len() >= 4);
    assert!(trows.iter().all(|r| r[rps].parse::<f64>().unwrap().is_finite()));

    // Charts as SVG and PNG, and the report embedding the PNGs.
    for chart in ["hit_vs_tile", "cells_vs_resolution", "projection_vs_capacity", "seams", "curve_room", "curve8_room", "lum_room"] {
        let png = std::fs::read(out.join(format!("{chart}.png"))).unwrap_or_else(|e| panic!("{chart}.png: {e}"));
        assert!(png.starts_with(b"\x89PNG"), "{chart}.png is not a PNG");
        let svg = std::fs::read_to_string(out.join(format!("{chart}.svg"))).unwrap();
        assert!(svg.contains("<svg"), "{chart}.svg");
    }
    let report = std::fs::read_to_string(out.join("BENCHMARKS.md")).unwrap();
    for section in ["## Machine", "## Headline", "## Goals", "## Against Cycles + OIDN", "## Traversal", "](curve_room.png)"] {
        assert!(report.contains(section), "BENCHMARKS.md lacks {section}");
    }
    let _ = std::fs::remove_dir_all(&out);
}
