//! The denoised methods against Cycles + OIDN, as issue 14's goals put it: on each curve scene,
//! hemicache + OIDN reaches each relMSE target in ≤ 0.5× the time of Cycles + OIDN, with an
//! 8×8 error no worse than Cycles + OIDN's at equal time and the mean luminance within 1%.
//! Every number is read off this run's curves (ours in runs.csv, the peers' in peers.csv) with
//! the report's log-log readings, so a verdict compares renders timed minutes apart.

use crate::peers::PeerRow;
use crate::readings::{Read, error_at, sig, time_to};
use crate::score::Row;
use std::fmt::Write as _;

/// The relMSE targets of the goal.
pub const TARGETS: [f64; 3] = [0.01, 0.003, 0.001];
/// Hemicache + OIDN's time as a fraction of Cycles + OIDN's.
pub const TIME_RATIO: f64 = 0.5;
/// The largest mean-luminance deviation from the reference.
pub const LUM_TOLERANCE: f64 = 0.01;

pub const HEMICACHE: &str = "hemicache + OIDN";
pub const PATH: &str = "path + OIDN";
pub const CYCLES_OIDN: &str = "cycles + oidn";
pub const CYCLES: &str = "cycles";

/// One (scene, target) row of a goal table: our curve against a peer's (this module's and
/// [`crate::goals_hemicache`]'s).
#[derive(Clone, Debug)]
pub struct Verdict {
    pub scene: String,
    pub target: f64,
    /// Our time to the target, and the peer's.
    pub ours: Read,
    pub peer: Read,
    /// Our 8×8 relMSE at our time to the target, and the peer's at that time.
    pub ours_8x8: f64,
    pub peer_8x8: Read,
    /// The mean-luminance ratio of our cheapest run at or below the target (else of our most
    /// expensive run).
    pub lum: f64,
    pub time_ok: bool,
    pub block_ok: bool,
    pub lum_ok: bool,
}

impl Verdict {
    pub fn met(&self) -> bool {
        self.time_ok && self.block_ok && self.lum_ok
    }

    /// The verdict cell: met, or each missed part with by how much.
    pub fn cell(&self, time_ratio: f64, peer: &str) -> String {
        if self.met() {
            return "**met**".into();
        }
        let mut missed = Vec::new();
        if !self.time_ok {
            missed.push(if self.ours.extrapolated {
                "target not reached".to_string()
            } else {
                format!("time {}× the goal", sig(self.ours.value / (time_ratio * self.peer.value), 2))
            });
        }
        if !self.block_ok {
            missed.push(format!("8×8 {}× {peer}'s", sig(self.ours_8x8 / self.peer_8x8.value, 2)));
        }
        if !self.lum_ok {
            missed.push(format!("lum off by {:+.1}%", 100.0 * (self.lum - 1.0)));
        }
        format!("**not met**: {}", missed.join("; "))
    }
}

/// What a goal asks at one target: our time ≤ `time_ratio` × the peer's, and (where
/// `lum_checked`) the mean luminance within `lum_tolerance`.
#[derive(Clone, Copy, Debug)]
pub struct Rule {
    pub time_ratio: f64,
    pub lum_checked: bool,
    pub lum_tolerance: f64,
}

/// Judges one (scene, target): `ours`/`ours_8x8` are our curve's (seconds, relMSE) points,
/// `runs` our runs behind them sorted by cost, `peer`/`peer_8x8` the peer's points.
#[allow(clippy::too_many_arguments)]
pub fn judge(
    scene: &str,
    target: f64,
    ours: &[(f64, f64)],
    ours_8x8: &[(f64, f64)],
    runs: &[&Row],
    peer: &[(f64, f64)],
    peer_8x8: &[(f64, f64)],
    rule: Rule,
) -> Verdict {
    let to = time_to(ours, target);
    let tp = time_to(peer, target);
    // The 8×8 comparison at the time we reach the target (our most expensive run when we never do).
    let t = if to.extrapolated { ours.iter().map(|p| p.0).fold(0.0, f64::max) } else { to.value };
    let o8 = error_at(ours_8x8, t).value;
    let p8 = error_at(peer_8x8, t);
    let lum = runs.iter().find(|r| r.relmse <= target).or(runs.last()).map(|r| r.mean_lum_ratio).unwrap_or(f64::NAN);
    Verdict {
        scene: scene.to_string(),
        target,
        ours: to,
        peer: tp,
        ours_8x8: o8,
        peer_8x8: p8,
        lum,
        // A target we never reached is missed, whatever the extrapolation says.
        time_ok: !to.extrapolated && to.value <= rule.time_ratio * tp.value,
        block_ok: o8 <= p8.value,
        lum_ok: !rule.lum_checked || (lum - 1.0).abs() <= rule.lum_tolerance,
    }
}

/// (seconds, metric) points of one of our curve series on a scene.
fn ours(rows: &[Row], scene: &str, series: &str, y: fn(&Row) -> f64) -> Vec<(f64, f64)> {
    rows.iter().filter(|r| r.stage == "curve" && r.scene == scene && r.series() == series).map(|r| (r.seconds, y(r))).collect()
}

/// (seconds, metric) points of a peer timed in this run.
fn theirs(peers: &[PeerRow], scene: &str, renderer: &str, y: fn(&PeerRow) -> f64) -> Vec<(f64, f64)> {
    peers.iter().filter(|p| p.same_run() && p.scene == scene && p.renderer == renderer).map(|p| (p.seconds, y(p))).collect()
}

/// The goal's verdicts for every scene with both denoised curves in this run.
pub fn verdicts(rows: &[Row], peers: &[PeerRow], scenes: &[String]) -> Vec<Verdict> {
    let mut out = Vec::new();
    for scene in scenes {
        let h = ours(rows, scene, HEMICACHE, |r| r.relmse);
        let c = theirs(peers, scene, CYCLES_OIDN, |p| p.relmse);
        if h.is_empty() || c.is_empty() {
            continue;
        }
        let h8 = ours(rows, scene, HEMICACHE, |r| r.relmse_8x8);
        let c8 = theirs(peers, scene, CYCLES_OIDN, |p| p.relmse_8x8);
        let mut runs: Vec<&Row> = rows.iter().filter(|r| r.stage == "curve" && &r.scene == scene && r.series() == HEMICACHE).collect();
        runs.sort_by_key(|r| r.spp);
        let rule = Rule { time_ratio: TIME_RATIO, lum_checked: true, lum_tolerance: LUM_TOLERANCE };
        for target in TARGETS {
            out.push(judge(scene, target, &h, &h8, &runs, &c, &c8, rule));
        }
    }
    out
}

/// The Markdown section: the table, then what its marks mean.
pub fn markdown(rows: &[Row], peers: &[PeerRow], scenes: &[String]) -> String {
    let mut s = String::new();
    let v = verdicts(rows, peers, scenes);
    if v.is_empty() {
        s.push_str(
            "Not measured in this run: it needs the denoised series (OIDN) and Cycles + OIDN timed in the same run \
             (`--cycles-python` with pip `bpy`; see the stages `denoise` and `peers-cycles`).\n",
        );
        return s;
    }
    let _ = writeln!(
        s,
        "Time to each relMSE target (seconds, wall, denoise included; log-log interpolation of each curve, `~` extrapolated with slope −1, \
         `≤` reached by the curve's cheapest run). Goal: hemicache + OIDN in ≤ {TIME_RATIO}× Cycles + OIDN's time, its 8×8 relMSE at that \
         time no worse than Cycles + OIDN's there, and its mean luminance within {:.0}%.\n",
        100.0 * LUM_TOLERANCE
    );
    s.push_str(
        "| scene | target | hemicache + OIDN | path + OIDN | Cycles + OIDN | Cycles | hemicache + OIDN / Cycles + OIDN | 8×8 relMSE hemicache + OIDN / Cycles + OIDN | lum ratio | verdict |\n",
    );
    s.push_str("|---|---:|---:|---:|---:|---:|---:|---:|---:|---|\n");
    for g in &v {
        let p = time_to(&ours(rows, &g.scene, PATH, |r| r.relmse), g.target);
        let c = time_to(&theirs(peers, &g.scene, CYCLES, |p| p.relmse), g.target);
        let verdict = g.cell(TIME_RATIO, "Cycles + OIDN");
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} / {} | {} | {verdict} |",
            g.scene,
            g.target,
            g.ours.show(3),
            p.show(3),
            g.peer.show(3),
            c.show(3),
            sig(g.ours.value / g.peer.value, 2),
            sig(g.ours_8x8, 2),
            g.peer_8x8.show(2),
            sig(g.lum, 4),
        );
    }
    s.push_str(&tally(&v));
    s
}

/// The line under a goal table: how many (scene, target) pairs met every part.
pub fn tally(v: &[Verdict]) -> String {
    format!("\n{} of {} (scene, target) pairs met.\n", v.iter().filter(|g| g.met()).count(), v.len())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A curve run of `series` on room (also for goals_hemicache's tests).
    pub(crate) fn row(series: &str, spp: u32, seconds: f64, relmse: f64, relmse_8x8: f64, lum: f64) -> Row {
        let method = if series.starts_with("path") { "path" } else { "hemicache" };
        Row {
            stage: "curve".into(),
            scene: "room".into(),
            method: method.into(),
            setting: series.into(),
            spp,
            seconds,
            relmse,
            relmse_8x8,
            mean_lum_ratio: lum,
            ..Default::default()
        }
    }

    /// A same-run peer point on room.
    pub(crate) fn peer(renderer: &str, spp: u32, seconds: f64, relmse: f64, relmse_8x8: f64) -> PeerRow {
        PeerRow {
            renderer: renderer.into(),
            variant: String::new(),
            scene: "room".into(),
            width: 256,
            height: 256,
            spp,
            seconds,
            rmse: 0.0,
            relmse,
            flip: 0.0,
            mean_lum_ratio: 1.0,
            relmse_8x8,
            source: "same-run".into(),
        }
    }

    #[test]
    fn a_target_reached_in_half_the_time_is_met_and_an_unreached_one_is_not() {
        // Hemicache + OIDN reaches 0.01 at 1 s and 0.003 at 2 s, never 0.001; Cycles + OIDN
        // reaches 0.01 at 4 s, 0.003 at 8 s, 0.001 at 16 s, with a larger 8×8 error throughout.
        let rows = vec![row(HEMICACHE, 1, 1.0, 0.01, 0.001, 1.002), row(HEMICACHE, 2, 2.0, 0.003, 0.0008, 0.999)];
        let peers =
            vec![peer(CYCLES_OIDN, 1, 4.0, 0.01, 0.01), peer(CYCLES_OIDN, 4, 8.0, 0.003, 0.01), peer(CYCLES_OIDN, 16, 16.0, 0.001, 0.01)];
        let v = verdicts(&rows, &peers, &["room".into()]);
        assert_eq!(v.len(), 3);
        assert!(v[0].met() && v[1].met(), "{v:?}");
        assert!((v[0].ours.value - 1.0).abs() < 1e-9 && (v[1].peer.value - 8.0).abs() < 1e-9);
        assert!(!v[2].time_ok && v[2].ours.extrapolated && !v[2].met(), "{v:?}");
        // Slower than half of Cycles + OIDN's time: missed, and the table says by how much.
        let slow = vec![row(HEMICACHE, 1, 3.0, 0.01, 0.001, 1.0), row(HEMICACHE, 2, 6.0, 0.003, 0.001, 1.0)];
        let v = verdicts(&slow, &peers, &["room".into()]);
        assert!(!v[0].time_ok && v[0].block_ok && v[0].lum_ok);
        let md = markdown(&slow, &peers, &["room".into()]);
        assert!(md.contains("time 1.5× the goal"), "{md}");
        assert!(md.contains("target not reached"), "{md}");
        // Biased luminance and a worse 8×8 error are missed on their own.
        let biased = vec![row(HEMICACHE, 1, 1.0, 0.01, 0.05, 1.02), row(HEMICACHE, 2, 2.0, 0.003, 0.05, 1.02)];
        let v = verdicts(&biased, &peers, &["room".into()]);
        assert!(v[0].time_ok && !v[0].block_ok && !v[0].lum_ok);
        // No Cycles in the run: no verdicts, and the section says why.
        assert!(verdicts(&rows, &[], &["room".into()]).is_empty());
        assert!(markdown(&rows, &[], &["room".into()]).starts_with("Not measured in this run"));
    }
}
