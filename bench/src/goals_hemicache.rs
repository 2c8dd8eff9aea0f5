//! The hemicache against Mitsuba, as issue 10's goals put it: on each curve scene and relMSE
//! target (0.03, 0.01, 0.003, 0.001) the hemicache — one pass at its default spp or fewer, or
//! progressive passes of the default — reaches the target in ≤ 0.33× Mitsuba's time (≤ 0.5× on
//! thin_wall and mirror), its relMSE after an 8×8 box downsample at that time is no worse than
//! Mitsuba's there, and its mean luminance is within 1% at every target ≤ 0.01. Read off this
//! run's curves with the report's log-log readings, as [`crate::goals`] does for denoising.

use crate::goals::{Rule, Verdict, judge, tally};
use crate::peers::PeerRow;
use crate::plan::PASSES;
use crate::readings::sig;
use crate::score::Row;
use std::fmt::Write as _;

/// The relMSE targets of the goal.
pub const TARGETS: [f64; 4] = [0.03, 0.01, 0.003, 0.001];
/// The one-pass series.
const ONE_PASS: &str = "hemicache default";
const MITSUBA: &str = "mitsuba";
/// The mean-luminance tolerance, applied at targets ≤ [`LUM_FROM`].
const LUM_TOLERANCE: f64 = 0.01;
const LUM_FROM: f64 = 0.01;

/// The goal's time ratio for a scene: the two hardest scenes get 0.5×.
pub fn time_ratio(scene: &str) -> f64 {
    if scene == "thin_wall" || scene == "mirror" { 0.5 } else { 0.33 }
}

/// The hemicache's raw runs on a scene: one pass and progressive passes, one curve.
fn hemicache_runs<'a>(rows: &'a [Row], scene: &str) -> Vec<&'a Row> {
    let mut v: Vec<&Row> =
        rows.iter().filter(|r| r.stage == "curve" && r.scene == scene && [ONE_PASS, PASSES].contains(&r.series().as_str())).collect();
    v.sort_by(|a, b| a.seconds.total_cmp(&b.seconds));
    v
}

fn mitsuba(peers: &[PeerRow], scene: &str, y: fn(&PeerRow) -> f64) -> Vec<(f64, f64)> {
    peers.iter().filter(|p| p.same_run() && p.scene == scene && p.renderer == MITSUBA).map(|p| (p.seconds, y(p))).collect()
}

/// The verdicts for every scene with a hemicache curve and a same-run Mitsuba curve.
pub fn verdicts(rows: &[Row], peers: &[PeerRow], scenes: &[String]) -> Vec<Verdict> {
    let mut out = Vec::new();
    for scene in scenes {
        let runs = hemicache_runs(rows, scene);
        let m = mitsuba(peers, scene, |p| p.relmse);
        if runs.is_empty() || m.is_empty() {
            continue;
        }
        let h: Vec<(f64, f64)> = runs.iter().map(|r| (r.seconds, r.relmse)).collect();
        let h8: Vec<(f64, f64)> = runs.iter().map(|r| (r.seconds, r.relmse_8x8)).collect();
        let m8 = mitsuba(peers, scene, |p| p.relmse_8x8);
        for target in TARGETS {
            let rule = Rule { time_ratio: time_ratio(scene), lum_checked: target <= LUM_FROM, lum_tolerance: LUM_TOLERANCE };
            out.push(judge(scene, target, &h, &h8, &runs, &m, &m8, rule));
        }
    }
    out
}

/// The Markdown section: the table, then the count.
pub fn markdown(rows: &[Row], peers: &[PeerRow], scenes: &[String]) -> String {
    let mut s = String::new();
    let v = verdicts(rows, peers, scenes);
    if v.is_empty() {
        s.push_str("Not measured in this run: it needs Mitsuba timed in the same run (`--mitsuba-python`).\n");
        return s;
    }
    s.push_str(
        "Time to each relMSE target (seconds, wall; the hemicache's curve is its one-pass runs and its progressive passes together; \
         log-log interpolation, `~` extrapolated with slope −1, `≤` reached by the cheapest run). Goal: ≤ 0.33× Mitsuba's time \
         (0.5× on thin_wall and mirror), the 8×8 relMSE at that time no worse than Mitsuba's there, the mean luminance within 1% \
         at targets ≤ 0.01.\n\n",
    );
    s.push_str("| scene | target | hemicache | Mitsuba | hemicache / Mitsuba | 8×8 relMSE hemicache / Mitsuba | lum ratio | verdict |\n");
    s.push_str("|---|---:|---:|---:|---:|---:|---:|---|\n");
    for g in &v {
        let verdict = g.cell(time_ratio(&g.scene), "Mitsuba");
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} / {} | {} | {verdict} |",
            g.scene,
            g.target,
            g.ours.show(3),
            g.peer.show(3),
            sig(g.ours.value / g.peer.value, 2),
            sig(g.ours_8x8, 2),
            g.peer_8x8.show(2),
            sig(g.lum, 4),
        );
    }
    s.push_str(&tally(&v));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(series: &str, seconds: f64, relmse: f64, relmse_8x8: f64, lum: f64) -> Row {
        crate::goals::tests::row(series, 8, seconds, relmse, relmse_8x8, lum)
    }

    fn peer(seconds: f64, relmse: f64, relmse_8x8: f64) -> PeerRow {
        crate::goals::tests::peer(MITSUBA, 16, seconds, relmse, relmse_8x8)
    }

    #[test]
    fn one_pass_and_passes_make_one_curve_read_against_mitsuba() {
        // One pass reaches 0.01 at 1 s; 4 passes reach 0.003 at 4 s; never 0.001. Mitsuba:
        // 0.03 at 1 s, 0.01 at 3 s, 0.003 at 10 s, 0.001 at 30 s.
        let rows = vec![row(ONE_PASS, 1.0, 0.01, 0.001, 1.004), row(PASSES, 4.0, 0.003, 0.0004, 1.02), row("path", 0.1, 0.0001, 0.0, 1.0)];
        let peers = vec![peer(1.0, 0.03, 0.003), peer(3.0, 0.01, 0.001), peer(10.0, 0.003, 0.0003), peer(30.0, 0.001, 0.0001)];
        let v = verdicts(&rows, &peers, &["room".into()]);
        assert_eq!(v.iter().map(|g| g.target).collect::<Vec<_>>(), TARGETS);
        // 0.03: reached by the cheapest run (≤ 1 s) against Mitsuba's 1 s: not in 0.33×.
        assert!(v[0].ours.at_most && !v[0].time_ok);
        // 0.01 at 1 s against 3 s: 1 s > 0.33 × 3 s, missed by a hair.
        assert!(!v[1].time_ok);
        // 0.003 at 4 s against 10 s: 0.4× — missed; and its luminance (1.02) is off by 2%.
        assert!(!v[2].time_ok && !v[2].lum_ok && v[2].block_ok, "{:?}", v[2]);
        assert!(v[3].ours.extrapolated && !v[3].met());
        let md = markdown(&rows, &peers, &["room".into()]);
        assert!(md.contains("lum off by +2.0%") && md.contains("target not reached"), "{md}");
        // A fast hemicache meets it; without Mitsuba nothing is judged.
        let fast = vec![row(ONE_PASS, 0.2, 0.01, 0.0005, 1.0), row(PASSES, 2.0, 0.001, 0.00005, 1.0)];
        let v = verdicts(&fast, &peers, &["room".into()]);
        assert!(v[1].met() && v[3].met(), "{v:?}");
        assert!(verdicts(&fast, &[], &["room".into()]).is_empty());
        assert!(markdown(&fast, &[], &["room".into()]).starts_with("Not measured"));
    }
}
