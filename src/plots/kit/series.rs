//! Families of lines: thin shaded lines for many robots or edges, their pointwise summaries
//! (max, min, mean), and which labelled lines lie exactly on earlier ones.

use super::scale::finite_span;
use plotters::style::RGBColor;

use super::style::{Line, Stroke};

/// A thin line per point set, set `k` in `colours[k]` (the robot's colour in every figure and
/// in the viewer, or the edge's).
pub(crate) fn family_lines(sets: Vec<Vec<(f64, f64)>>, colours: &[RGBColor]) -> Vec<Line> {
    sets.into_iter()
        .zip(colours.iter().cycle())
        .map(|(pts, &c)| Line {
            pts,
            stroke: Stroke::solid(c, 1),
        })
        .collect()
}

/// Pointwise fold over sets that share their x values (a run's series): `(x, fold, count)`
/// sorted by x. A value missing from a set (non-finite) is simply left out.
fn fold_sets(sets: &[Vec<(f64, f64)>], f: impl Fn(f64, f64) -> f64) -> Vec<(f64, f64, usize)> {
    let mut acc: std::collections::HashMap<u64, (f64, f64, usize)> =
        std::collections::HashMap::new();
    for &(x, y) in sets.iter().flatten() {
        acc.entry(x.to_bits())
            .and_modify(|e| {
                e.1 = f(e.1, y);
                e.2 += 1;
            })
            .or_insert((x, y, 1));
    }
    let mut out: Vec<(f64, f64, usize)> = acc.into_values().collect();
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

/// Pointwise reduction (max, min) over sets that share their x values.
pub(crate) fn reduce(sets: &[Vec<(f64, f64)>], f: impl Fn(f64, f64) -> f64) -> Vec<(f64, f64)> {
    fold_sets(sets, f)
        .into_iter()
        .map(|(x, y, _)| (x, y))
        .collect()
}

/// Pointwise mean over sets that share their x values.
pub(crate) fn mean_of(sets: &[Vec<(f64, f64)>]) -> Vec<(f64, f64)> {
    fold_sets(sets, |a, b| a + b)
        .into_iter()
        .map(|(x, sum, n)| (x, sum / n as f64))
        .collect()
}

/// Fraction of its samples over which a line must lie on an earlier one to be drawn dashed:
/// curves that coincide over part of a run (a tenth of it or more: the first seconds of two
/// robots started alike, estimates that stay at their initial value a while) are told apart
/// too, not only twins over the whole run.
pub(crate) const COINCIDENT_FRACTION: f64 = 0.1;

/// For each line, how many earlier lines it lies on (within a millionth of the values' span or
/// size)
/// over at least [`COINCIDENT_FRACTION`] of its samples: symmetric scenarios give such twins,
/// and a twin drawn in the same dash would hide the line under it.
pub(crate) fn coincidence_ranks(sets: &[Vec<(f64, f64)>]) -> Vec<usize> {
    // a millionth of the values' span, or of their size when they hardly move (estimates that
    // stay within 1e-7 of 5 kg are one line on any axis that shows them)
    let span = finite_span(sets.iter().flatten().map(|p| p.1))
        .map_or(0.0, |(lo, hi)| (hi - lo).max(lo.abs()).max(hi.abs()));
    let tol = 1e-6 * span.max(f64::MIN_POSITIVE);
    let same = |a: &[(f64, f64)], b: &[(f64, f64)]| {
        if a.len() != b.len() || a.is_empty() {
            return a.is_empty() && b.is_empty();
        }
        let on = a
            .iter()
            .zip(b)
            .filter(|(p, q)| p.0 == q.0 && (p.1 - q.1).abs() <= tol)
            .count();
        on as f64 >= COINCIDENT_FRACTION * a.len() as f64
    };
    (0..sets.len())
        .map(|k| (0..k).filter(|&j| same(&sets[j], &sets[k])).count())
        .collect()
}

#[cfg(test)]
mod tests {
    use plotters::style::BLACK;

    use super::*;
    use crate::plots::kit::style::Dash;

    #[test]
    fn twins_are_ranked_so_the_second_is_dashed() {
        let a = vec![(0.0, 1.0), (1.0, 2.0)];
        let b = vec![(0.0, 1.5), (1.0, 0.5)];
        let sets = vec![a.clone(), b.clone(), a.clone(), b, a.clone()];
        assert_eq!(coincidence_ranks(&sets), [0, 0, 1, 1, 2]);
        let styles: Vec<Dash> = coincidence_ranks(&sets)
            .into_iter()
            .map(|r| Stroke::ranked(BLACK, 2, r).dash)
            .collect();
        assert!(styles[0] == Dash::Solid && styles[2] == Dash::Dashed && styles[4] == Dash::Dotted);
        // a hair apart still counts as the same line; a visible gap does not
        let near = vec![(0.0, 1.0 + 1e-9), (1.0, 2.0)];
        let far = vec![(0.0, 1.1), (1.0, 2.1)];
        assert_eq!(coincidence_ranks(&[a.clone(), near]), [0, 1]);
        assert_eq!(coincidence_ranks(&[a, far]), [0, 0]);
        // the same over the first fifth of a run, apart after: told apart; apart but for one
        // sample in twenty: not
        let x: Vec<(f64, f64)> = (0..20).map(|i| (i as f64, i as f64)).collect();
        let part: Vec<(f64, f64)> = (0..20)
            .map(|i| (i as f64, if i < 4 { i as f64 } else { -(i as f64) }))
            .collect();
        let once: Vec<(f64, f64)> = (0..20)
            .map(|i| (i as f64, if i == 0 { 0.0 } else { 100.0 + i as f64 }))
            .collect();
        assert_eq!(coincidence_ranks(&[x.clone(), part]), [0, 1]);
        assert_eq!(coincidence_ranks(&[x, once]), [0, 0]);
    }
}
