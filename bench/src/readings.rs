//! Values read off a log-log speed/accuracy curve of (seconds, relMSE) points: the error at a
//! given time and the time to a given error, with the Monte Carlo slope −1 beyond the measured
//! ends; and the significant-digit formatting the report and the goal tables share.

/// A value read off a log-log curve, and whether it lies outside the measured points.
#[derive(Clone, Copy, Debug)]
pub struct Read {
    pub value: f64,
    pub extrapolated: bool,
    /// The curve's cheapest point already reaches the target: the time is an upper bound.
    pub at_most: bool,
}

impl Read {
    pub fn show(&self, digits: usize) -> String {
        if !self.value.is_finite() {
            return "–".into();
        }
        let s = sig(self.value, digits);
        if self.at_most {
            format!("≤{s}")
        } else if self.extrapolated {
            format!("~{s}")
        } else {
            s
        }
    }
}

pub fn sig(v: f64, digits: usize) -> String {
    if !v.is_finite() {
        return "–".into();
    }
    if v == 0.0 {
        return "0".into();
    }
    let mag = v.abs().log10().floor() as i32;
    let dec = (digits as i32 - 1 - mag).max(0) as usize;
    format!("{v:.dec$}")
}

/// relMSE at time `t` on a curve of (seconds, relMSE) points, interpolated in log-log; beyond
/// the ends, extrapolated with the Monte Carlo slope −1 (error ∝ 1/time).
pub fn error_at(points: &[(f64, f64)], t: f64) -> Read {
    let mut p: Vec<(f64, f64)> = points.iter().copied().filter(|q| q.0 > 0.0 && q.1 > 0.0).collect();
    p.sort_by(|a, b| a.0.total_cmp(&b.0));
    let Some(first) = p.first().copied() else { return Read { value: f64::NAN, extrapolated: true, at_most: false } };
    let last = *p.last().unwrap();
    if t < first.0 {
        return Read { value: first.1 * first.0 / t, extrapolated: true, at_most: false };
    }
    if t > last.0 {
        return Read { value: last.1 * last.0 / t, extrapolated: true, at_most: false };
    }
    for w in p.windows(2) {
        let (a, b) = (w[0], w[1]);
        if t >= a.0 && t <= b.0 {
            if b.0 == a.0 {
                return Read { value: a.1.min(b.1), extrapolated: false, at_most: false };
            }
            let f = (t.ln() - a.0.ln()) / (b.0.ln() - a.0.ln());
            return Read { value: (a.1.ln() + f * (b.1.ln() - a.1.ln())).exp(), extrapolated: false, at_most: false };
        }
    }
    Read { value: first.1, extrapolated: false, at_most: false }
}

/// Time at which a curve reaches `target` relMSE (first crossing, log-log interpolation;
/// beyond the ends, the slope −1 extrapolation).
pub fn time_to(points: &[(f64, f64)], target: f64) -> Read {
    let mut p: Vec<(f64, f64)> = points.iter().copied().filter(|q| q.0 > 0.0 && q.1 > 0.0).collect();
    p.sort_by(|a, b| a.0.total_cmp(&b.0));
    let Some(first) = p.first().copied() else { return Read { value: f64::NAN, extrapolated: true, at_most: false } };
    if first.1 <= target {
        return Read { value: first.0, extrapolated: false, at_most: true };
    }
    for w in p.windows(2) {
        let (a, b) = (w[0], w[1]);
        if a.1 > target && b.1 <= target {
            let f = (target.ln() - a.1.ln()) / (b.1.ln() - a.1.ln());
            return Read { value: (a.0.ln() + f * (b.0.ln() - a.0.ln())).exp(), extrapolated: false, at_most: false };
        }
    }
    let last = *p.last().unwrap();
    Read { value: last.0 * last.1 / target, extrapolated: true, at_most: false }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curve_reading_interpolates_and_extrapolates() {
        let c = [(1.0, 0.1), (4.0, 0.025)];
        let r = error_at(&c, 2.0);
        assert!((r.value - 0.05).abs() < 1e-9 && !r.extrapolated);
        let r = error_at(&c, 8.0);
        assert!((r.value - 0.0125).abs() < 1e-9 && r.extrapolated);
        let t = time_to(&c, 0.2);
        assert!(t.at_most && t.value == 1.0);
        let t = time_to(&c, 0.05);
        assert!((t.value - 2.0).abs() < 1e-9 && !t.extrapolated);
        let t = time_to(&c, 0.01);
        assert!((t.value - 10.0).abs() < 1e-9 && t.extrapolated);
    }
}
