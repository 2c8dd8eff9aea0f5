//! `hemifarm bench` and `hemifarm bench-farm`: run by the `hemifarm-bench` binary (crate
//! `hemifarm-bench`), so this binary carries neither the chart library nor the FLIP build.
//!
//! As git does with its external subcommands: the binary is looked for next to this
//! executable, then on `PATH`, and is given the subcommand and its arguments unchanged; its
//! exit status is ours. When it is missing the error names every place looked.

use anyhow::{Result, bail};
use clap::Args;
use std::ffi::{OsStr, OsString};
use std::path::{Path, PathBuf};

/// The binary that runs the benchmark subcommands.
pub const BENCH_BINARY: &str = "hemifarm-bench";

/// A subcommand's arguments, passed through untouched (`--help` included).
#[derive(Args, Debug)]
#[command(disable_help_flag = true)]
pub struct PassThrough {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
    pub args: Vec<OsString>,
}

/// Where `name` is: beside `exe` first, then in each `PATH` folder; `Err` lists every place
/// looked.
pub fn find(name: &str, exe: &Path, path: Option<&OsStr>) -> Result<PathBuf, Vec<PathBuf>> {
    let mut looked = Vec::new();
    let beside = exe.with_file_name(name);
    if beside.is_file() {
        return Ok(beside);
    }
    looked.push(beside);
    for dir in path.map(|p| std::env::split_paths(p).collect::<Vec<_>>()).unwrap_or_default() {
        if dir.as_os_str().is_empty() {
            continue;
        }
        let p = dir.join(name);
        if p.is_file() {
            return Ok(p);
        }
        looked.push(p);
    }
    Err(looked)
}

/// Runs `hemifarm-bench SUBCOMMAND ARGS…` and exits with its status.
pub fn run(subcommand: &str, pass: PassThrough) -> Result<()> {
    let exe = std::env::current_exe()?;
    let bin = match find(BENCH_BINARY, &exe, std::env::var_os("PATH").as_deref()) {
        Ok(b) => b,
        Err(looked) => {
            let list: Vec<String> = looked.iter().map(|p| p.display().to_string()).collect();
            bail!(
                "`hemifarm {subcommand}` is run by the {BENCH_BINARY} binary, which is not installed: looked for {} \
                 (build it with `cargo build --release -p hemifarm-bench`, or `cargo build --release --workspace`)",
                list.join(", ")
            );
        }
    };
    let mut cmd = std::process::Command::new(&bin);
    cmd.arg(subcommand).args(&pass.args);
    #[cfg(unix)]
    {
        use std::os::unix::process::CommandExt;
        // Its usage lines then read `hemifarm bench …`, the command the user typed.
        cmd.arg0("hemifarm");
        let e = cmd.exec();
        bail!("cannot run {}: {e}", bin.display());
    }
    #[cfg(not(unix))]
    {
        let status = cmd.status().map_err(|e| anyhow::anyhow!("cannot run {}: {e}", bin.display()))?;
        std::process::exit(status.code().unwrap_or(1));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_binary_beside_the_executable_wins_then_path_and_a_miss_lists_every_place() {
        let root = tempfile::tempdir().unwrap();
        let (here, on_path, other) = (root.path().join("bin"), root.path().join("path1"), root.path().join("path2"));
        for d in [&here, &on_path, &other] {
            std::fs::create_dir_all(d).unwrap();
        }
        let exe = here.join("hemifarm");
        let path = std::env::join_paths([&other, &on_path]).unwrap();

        let looked = find("tool", &exe, Some(&path)).unwrap_err();
        assert_eq!(looked, vec![here.join("tool"), other.join("tool"), on_path.join("tool")]);

        std::fs::write(on_path.join("tool"), b"").unwrap();
        assert_eq!(find("tool", &exe, Some(&path)).unwrap(), on_path.join("tool"));

        std::fs::write(here.join("tool"), b"").unwrap();
        assert_eq!(find("tool", &exe, Some(&path)).unwrap(), here.join("tool"));
        assert_eq!(find("tool", &exe, None).unwrap(), here.join("tool"));
    }
}
