//! Numbers on axes: spans of data, padding, tick labels, and the choice of a linear or a
//! logarithmic y axis.

/// The smallest and largest finite value, if any.
pub(crate) fn finite_span(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// `(lo, hi)` widened by `frac` of its width, never empty.
pub(crate) fn padded((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let w = hi - lo;
    if w > 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
        (lo - frac * w, hi + frac * w)
    } else {
        let h = (lo.abs() * 0.1).max(1e-3);
        (lo - h, hi + h)
    }
}

/// A tick or number label: short decimals, scientific outside `[1e-3, 1e5)`.
pub(crate) fn fmt_num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return if v == 0.0 { "0".into() } else { format!("{v}") };
    }
    let a = v.abs();
    if (1e-3..1e5).contains(&a) {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" { "0".into() } else { s.into() }
    } else {
        format!("{v:.0e}")
    }
}

/// A tick label of a log axis: every tick in one notation (`1e-3`, `2e-4`, `1e0`), so a
/// decade never reads `0.001` beside `1e-4`.
pub(crate) fn fmt_log_tick(v: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return fmt_num(v);
    }
    let e = v.log10().floor();
    let m = v / 10f64.powf(e);
    // 9.9999 rounds to the next decade
    let (m, e) = if (m - 10.0).abs() < 1e-6 {
        (1.0, e + 1.0)
    } else {
        (m, e)
    };
    let m = format!("{m:.1}");
    let m = m.trim_end_matches('0').trim_end_matches('.');
    format!("{m}e{e}")
}

#[derive(Clone, Copy)]
/// A y axis: linear or logarithmic over `(lo, hi)`.
pub(crate) enum YAxis {
    Linear(f64, f64),
    Log(f64, f64),
}

impl YAxis {
    pub(crate) fn is_log(&self) -> bool {
        matches!(self, Self::Log(..))
    }
}

/// Log when the positive values span more than two decades (floor: `1e-6 ×` the largest),
/// else linear from 0. For values that are never negative.
pub(crate) fn auto_positive_axis(values: impl Iterator<Item = f64>) -> YAxis {
    let Some((lo, hi)) = finite_span(values.filter(|v| *v > 0.0)) else {
        return YAxis::Linear(0.0, 1.0);
    };
    let lo = lo.max(hi * 1e-6);
    if hi / lo > 100.0 {
        let lo = 10f64.powf(lo.log10().floor());
        let hi = 10f64.powf((hi * 1.0001).log10().ceil());
        // a hair beyond the decades, so that rounding keeps both end decades labelled
        YAxis::Log(lo * 0.999, hi * 1.001)
    } else {
        YAxis::Linear(0.0, hi * 1.06)
    }
}

/// Linear axis over all values (and `include`), padded.
pub(crate) fn linear_axis(values: impl Iterator<Item = f64>, include: &[f64]) -> YAxis {
    let span = finite_span(values.chain(include.iter().copied())).unwrap_or((0.0, 1.0));
    let (lo, hi) = padded(span, 0.06);
    YAxis::Linear(lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_ticks_use_one_notation() {
        assert_eq!(fmt_log_tick(1e-3), "1e-3");
        assert_eq!(fmt_log_tick(1e-4), "1e-4");
        assert_eq!(fmt_log_tick(1.0), "1e0");
        assert_eq!(fmt_log_tick(100.0), "1e2");
        assert_eq!(fmt_log_tick(2e-4), "2e-4");
        assert_eq!(fmt_log_tick(0.0009999999999), "1e-3");
        // what the old labels mixed: 0.001 beside 1e-4
        assert_ne!(fmt_log_tick(1e-3), fmt_num(1e-3));
    }
}
