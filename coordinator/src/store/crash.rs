//! Fault injection: `HEMIFARM_CRASH_AT=STEP:N` makes the coordinator SIGKILL itself the N-th
//! time (1-based) a tile's life passes STEP, so the crash tests (`tests/tests/farm_crash.rs`)
//! can stop it exactly between two durable steps. The steps, in a tile's order:
//!
//! - `append`: the tile's bytes were written to `tiles.bin`, not yet synced;
//! - `sync`: `tiles.bin` was `fdatasync`ed, the row is not committed;
//! - `commit`: the row is committed, the worker not yet acknowledged;
//! - `ack`: the worker was acknowledged.
//!
//! Unset (the normal case) it costs one relaxed atomic load per step. It is a documented
//! operator knob rather than a test-only build so the release binary the tests start is the one
//! that ships (docs/RELIABILITY.md).

use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

/// The steps a tile passes, as named in `HEMIFARM_CRASH_AT`.
pub const STEPS: [&str; 4] = ["append", "sync", "commit", "ack"];

struct Plan {
    step: &'static str,
    at: u64,
    seen: AtomicU64,
}

fn plan() -> Option<&'static Plan> {
    static PLAN: OnceLock<Option<Plan>> = OnceLock::new();
    PLAN.get_or_init(|| {
        let v = std::env::var("HEMIFARM_CRASH_AT").ok()?;
        let (step, n) = v.split_once(':')?;
        let step = STEPS.iter().find(|s| **s == step)?;
        let at = n.parse().ok().filter(|&n| n > 0)?;
        Some(Plan { step, at, seen: AtomicU64::new(0) })
    })
    .as_ref()
}

/// Passes `step` `count` times; kills the process if that reaches the planned crash.
pub fn passed(step: &str, count: u64) {
    let Some(p) = plan() else {
        return;
    };
    if p.step != step || count == 0 {
        return;
    }
    let before = p.seen.fetch_add(count, Ordering::SeqCst);
    if before < p.at && before + count >= p.at {
        eprintln!("HEMIFARM_CRASH_AT={step}:{}: killing the coordinator", p.at);
        let pid = std::process::id().to_string();
        let _ = std::process::Command::new("kill").args(["-KILL", &pid]).status();
        // `kill` delivers SIGKILL before it returns; never carry on past the planned crash.
        loop {
            std::thread::sleep(std::time::Duration::from_secs(1));
        }
    }
}
