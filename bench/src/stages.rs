//! The bench's stages: what each did, how long it took, and why one was skipped or failed;
//! written to OUT/stages.json so CI can check every stage ran.

use anyhow::Result;
use serde::Serialize;
use std::time::Instant;

/// What one stage did.
#[derive(Debug, Serialize, Clone)]
pub struct StageRecord {
    pub name: String,
    /// "ok", "skipped" or "failed".
    pub status: String,
    pub note: String,
    pub seconds: f64,
}

pub struct Stages(pub Vec<StageRecord>);

impl Stages {
    pub fn record<T>(&mut self, name: &str, f: impl FnOnce() -> Result<(T, String)>) -> Option<T> {
        let start = Instant::now();
        eprintln!("bench: stage {name} …");
        let (status, note, v) = match f() {
            Ok((v, note)) => ("ok", note, Some(v)),
            Err(e) => ("failed", format!("{e:#}"), None),
        };
        let seconds = start.elapsed().as_secs_f64();
        eprintln!("bench: stage {name} {status} in {seconds:.1} s {note}");
        self.0.push(StageRecord { name: name.into(), status: status.into(), note, seconds });
        v
    }

    pub fn skip(&mut self, name: &str, note: &str) {
        eprintln!("bench: stage {name} skipped: {note}");
        self.0.push(StageRecord { name: name.into(), status: "skipped".into(), note: note.into(), seconds: 0.0 });
    }
}
