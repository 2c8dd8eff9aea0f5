//! What Linux's `/proc` says about a process, read one way for every stage: resident memory
//! (VmRSS, and its peak VmHWM) and CPU seconds (user + system). `None` or 0 where `/proc` is
//! not there.

/// Which process: this one, or another by pid.
#[derive(Clone, Copy, Debug)]
pub enum Who {
    Me,
    Pid(u32),
}

fn read(who: Who, file: &str) -> String {
    let path = match who {
        Who::Me => format!("/proc/self/{file}"),
        Who::Pid(p) => format!("/proc/{p}/{file}"),
    };
    std::fs::read_to_string(path).unwrap_or_default()
}

/// Memory in bytes: (VmRSS, VmHWM).
pub fn memory(who: Who) -> (Option<u64>, Option<u64>) {
    let status = read(who, "status");
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .map(|kib| kib * 1024)
    };
    (field("VmRSS:"), field("VmHWM:"))
}

/// Peak resident memory (VmHWM) in bytes; 0 where `/proc` does not say.
pub fn peak(who: Who) -> u64 {
    memory(who).1.unwrap_or(0)
}

/// Resets this process's VmHWM to its current RSS (Linux ≥ 4.0; ignored elsewhere).
pub fn reset_peak() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// CPU seconds (user + system) from a `/proc/PID/stat` line's fields `a` and `a + 1` (1-based).
fn stat_cpu(stat: &str, a: usize) -> f64 {
    // The command name (field 2) may hold spaces; count fields after its closing parenthesis.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = rest.split_whitespace().map(|x| x.parse().unwrap_or(0.0)).collect();
    // rest starts at field 3.
    let get = |n: usize| f.get(n - 3).copied().unwrap_or(0.0);
    (get(a) + get(a + 1)) / 100.0 // USER_HZ is 100 on Linux
}

/// CPU seconds a process has used so far (utime + stime, fields 14 and 15).
pub fn cpu_seconds(who: Who) -> f64 {
    stat_cpu(&read(who, "stat"), 14)
}

/// CPU seconds of this process's waited-for children (cutime + cstime, fields 16 and 17).
pub fn children_cpu_seconds() -> f64 {
    stat_cpu(&read(Who::Me, "stat"), 16)
}

/// The 1, 5 and 15-minute load averages (`/proc/loadavg`), e.g. "2.27 1.85 2.02"; empty
/// where it is not there.
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg").unwrap_or_default().split_whitespace().take(3).collect::<Vec<_>>().join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_fields_are_counted_after_the_command_name() {
        // Fields 3.. after "(a b)"; utime=250 (14), stime=50 (15), cutime=7 (16), cstime=3 (17).
        let stat = "42 (a b) S 1 2 3 4 5 6 7 8 9 10 250 50 7 3 20";
        assert_eq!(stat_cpu(stat, 14), 3.0);
        assert_eq!(stat_cpu(stat, 16), 0.1);
        assert_eq!(stat_cpu("", 14), 0.0);
    }

    #[test]
    fn this_process_has_memory_and_cpu_on_linux() {
        if std::path::Path::new("/proc/self/status").exists() {
            let (rss, hwm) = memory(Who::Me);
            assert!(rss.is_some_and(|r| r > 0) && hwm >= rss, "{rss:?} {hwm:?}");
        }
    }
}
