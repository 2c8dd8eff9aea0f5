//! `hemifarm bench-farm`: placeholder while the benchmark is written.

use anyhow::Result;
use clap::Args;

#[derive(Args, Debug)]
pub struct BenchFarmCmd {}

pub fn run(_cmd: BenchFarmCmd) -> Result<()> {
    anyhow::bail!("not yet")
}
