//! Bounded logs: what a worker (or any client) controls never reaches a log line raw, and a
//! flood of the same refusal costs a counter, not a line each.
//!
//! - [`Short`] writes a string escaped (`\n`, `\u{1b}`, quotes: Rust's `escape_debug`) and cut
//!   to [`SHORT_CHARS`] characters with the full length noted, so a job id with a newline
//!   cannot forge a log line and a 20 MB id costs a few dozen bytes.
//! - [`Throttle`] lets one line per period through and counts the rest, which the next line
//!   that gets through reports (`suppressed = N`). The Prometheus counters still count all.

use std::fmt;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Characters of an untrusted string a log line keeps.
pub const SHORT_CHARS: usize = 64;

/// An untrusted string for a log line: escaped and truncated.
pub struct Short<'a>(pub &'a str);

impl fmt::Display for Short<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut chars = self.0.chars();
        for c in chars.by_ref().take(SHORT_CHARS) {
            write!(f, "{}", c.escape_debug())?;
        }
        if chars.next().is_some() {
            write!(f, "…({} bytes)", self.0.len())?;
        }
        Ok(())
    }
}

impl fmt::Debug for Short<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "\"{self}\"")
    }
}

/// `s` escaped and cut like [`Short`], as an owned string (for error texts that are stored).
pub fn short(s: &str, max_chars: usize) -> String {
    let mut out: String = s.chars().take(max_chars).flat_map(char::escape_debug).collect();
    if s.chars().nth(max_chars).is_some() {
        out.push_str(&format!("…({} bytes)", s.len()));
    }
    out
}

/// At most one line per period; the others are counted.
pub struct Throttle {
    period: Duration,
    state: Mutex<(Option<Instant>, u64)>,
}

impl Throttle {
    pub const fn new(period: Duration) -> Throttle {
        Throttle { period, state: Mutex::new((None, 0)) }
    }
    /// `Some(n)` when this event may be logged, `n` being the events suppressed since the last
    /// line; `None` when it is only counted.
    pub fn allow(&self) -> Option<u64> {
        let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let now = Instant::now();
        match st.0 {
            Some(t) if now.duration_since(t) < self.period => {
                st.1 += 1;
                None
            }
            _ => {
                let n = st.1;
                *st = (Some(now), 0);
                Some(n)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn untrusted_strings_are_escaped_and_cut() {
        assert_eq!(Short("job\n2026 INFO stitching: done").to_string(), "job\\n2026 INFO stitching: done");
        let long = "x".repeat(20 << 20);
        let s = Short(&long).to_string();
        assert!(s.len() < 100 && s.ends_with(&format!("({} bytes)", long.len())), "{s}");
        assert_eq!(short("a\u{1b}[31m", 10), "a\\u{1b}[31m");
        assert_eq!(short("abcdef", 3), "abc…(6 bytes)");
    }

    #[test]
    fn a_throttle_lets_one_line_per_period_through_and_counts_the_rest() {
        let t = Throttle::new(Duration::from_millis(50));
        assert_eq!(t.allow(), Some(0));
        assert_eq!((t.allow(), t.allow()), (None, None));
        std::thread::sleep(Duration::from_millis(60));
        assert_eq!(t.allow(), Some(2));
    }
}
