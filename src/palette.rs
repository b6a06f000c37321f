//! Robot colours shared by the figures and the Rerun recording: robot `i` of `n` has the same
//! colour in every figure and in the viewer, and no two robots of a run share one.
//!
//! Up to [`QUALITATIVE.len()`](QUALITATIVE) robots get the qualitative colours (tab10 and two
//! more, chosen to be told apart at a glance). Above that, colours come from a continuous colour
//! map (turbo, its darkest ends left out) at `t = frac(i / φ)`, so that neighbouring indices get
//! distant colours (a legend of a few consecutive robots never shows six near-identical
//! greens); a colour that rounding to 8 bits would give twice is moved to the nearest unused
//! one, which keeps all `n` colours distinct by construction. Edges have their own colours
//! ([`edge_colours`]). Every figure and the viewer use these, so robot `i` has one colour.

use std::collections::HashSet;

/// An 8-bit RGB colour.
pub type Rgb = [u8; 3];

/// The qualitative palette (tab10, then two darker ones).
pub const QUALITATIVE: [Rgb; 12] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
    [57, 59, 121],
    [99, 121, 57],
];

/// The part of turbo that is used: its very dark ends read poorly on white.
const TURBO_SPAN: (f64, f64) = (0.06, 0.94);

/// Turbo at `t ∈ [0, 1]` (Mikhailov's polynomial fit of Google's turbo map), channels in `[0, 1]`.
fn turbo(t: f64) -> [f64; 3] {
    let t = t.clamp(0.0, 1.0);
    let poly = |c: [f64; 6]| {
        let v = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
        v.clamp(0.0, 1.0)
    };
    [
        poly([
            0.135_721_38,
            4.615_392_6,
            -42.660_322_58,
            132.131_082_34,
            -152.942_393_96,
            59.286_379_43,
        ]),
        poly([
            0.091_402_61,
            2.194_188_39,
            4.842_966_58,
            -14.185_033_33,
            4.277_298_57,
            2.829_566_04,
        ]),
        poly([
            0.106_673_3,
            12.641_946_08,
            -60.582_048_36,
            110.362_767_71,
            -89.903_109_12,
            27.348_249_73,
        ]),
    ]
}

/// The colours of robots `0..n`, pairwise distinct.
pub fn robot_colours(n: usize) -> Vec<Rgb> {
    if n <= QUALITATIVE.len() {
        return QUALITATIVE[..n].to_vec();
    }
    let mut used: HashSet<Rgb> = HashSet::with_capacity(n);
    (0..n)
        .map(|i| {
            let t = spread(i);
            let t = TURBO_SPAN.0 + (TURBO_SPAN.1 - TURBO_SPAN.0) * t;
            let base = turbo(t).map(|c| (c * 255.0).round() as u8);
            let c = nearest_unused(base, &used);
            used.insert(c);
            c
        })
        .collect()
}

/// Where robot `i` sits on the colour map, in `[0, 1)`: the golden-ratio sequence
/// `frac(i / φ)`, so that any run of consecutive indices (the leaders, say, or one row of a
/// lattice) is spread over the whole map instead of sharing one shade, whatever `n`.
fn spread(i: usize) -> f64 {
    const INV_PHI: f64 = 0.618_033_988_749_894_9;
    (i as f64 * INV_PHI).fract()
}

/// The colours of edges `0..n` of a graph: a map of its own (cividis-like blue to yellow,
/// ordered as [`robot_colours`]) that shares no hue family with the robots' qualitative colours
/// at small `n`, so that no edge reads as robot `k` because it is edge `k`.
pub fn edge_colours(n: usize) -> Vec<Rgb> {
    const FROM: [f64; 3] = [0.0, 32.0, 77.0];
    const TO: [f64; 3] = [233.0, 214.0, 64.0];
    let mut used: HashSet<Rgb> = HashSet::with_capacity(n);
    (0..n)
        .map(|i| {
            let t = if n <= 12 {
                if n > 1 {
                    i as f64 / (n - 1) as f64
                } else {
                    0.5
                }
            } else {
                spread(i)
            };
            let base = [0, 1, 2].map(|c| (FROM[c] + (TO[c] - FROM[c]) * t).round() as u8);
            let c = nearest_unused(base, &used);
            used.insert(c);
            c
        })
        .collect()
}

/// `base` if unused, else the unused colour closest to it (growing cubes around `base`; there
/// are 2^24 colours, so one is always found for any `used` smaller than that).
fn nearest_unused(base: Rgb, used: &HashSet<Rgb>) -> Rgb {
    if !used.contains(&base) {
        return base;
    }
    for r in 1i32..256 {
        let mut best: Option<(i32, Rgb)> = None;
        for dr in -r..=r {
            for dg in -r..=r {
                for db in -r..=r {
                    if dr.abs().max(dg.abs()).max(db.abs()) != r {
                        continue;
                    }
                    let ch = |c: u8, d: i32| u8::try_from(i32::from(c) + d).ok();
                    let (Some(cr), Some(cg), Some(cb)) =
                        (ch(base[0], dr), ch(base[1], dg), ch(base[2], db))
                    else {
                        continue;
                    };
                    let c = [cr, cg, cb];
                    let d2 = dr * dr + dg * dg + db * db;
                    if !used.contains(&c) && best.is_none_or(|(b, _)| d2 < b) {
                        best = Some((d2, c));
                    }
                }
            }
        }
        if let Some((_, c)) = best {
            return c;
        }
    }
    base
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dozen_robots_get_the_qualitative_colours() {
        assert_eq!(robot_colours(3), QUALITATIVE[..3].to_vec());
        assert_eq!(robot_colours(12), QUALITATIVE.to_vec());
        assert!(robot_colours(0).is_empty());
    }

    #[test]
    fn colours_are_distinct_for_any_count_up_to_ten_thousand() {
        let counts = (1..=300).chain([
            499, 500, 1000, 1024, 2048, 3000, 4096, 5000, 7777, 9999, 10_000,
        ]);
        for n in counts {
            let c = robot_colours(n);
            assert_eq!(c.len(), n);
            let distinct: HashSet<Rgb> = c.iter().copied().collect();
            assert_eq!(distinct.len(), n, "{n} robots share colours");
        }
    }

    /// Largest channel difference of two colours.
    fn gap(a: Rgb, b: Rgb) -> i32 {
        (0..3)
            .map(|k| (i32::from(a[k]) - i32::from(b[k])).abs())
            .max()
            .unwrap_or(0)
    }

    #[test]
    fn above_a_dozen_consecutive_robots_get_distant_colours() {
        // any six consecutive robots (the leaders of swarm_hex, a lattice row) are told apart:
        // every pair of them differs by at least 40 of 255 in some channel
        for n in [13, 37, 100, 1000] {
            let c = robot_colours(n);
            for w in c.windows(6) {
                for a in 0..6 {
                    for b in a + 1..6 {
                        assert!(gap(w[a], w[b]) >= 40, "{n}: {:?} {:?}", w[a], w[b]);
                    }
                }
            }
        }
    }

    #[test]
    fn edges_are_not_coloured_as_the_robots_of_their_index() {
        for n in [2, 3, 6, 12, 30, 200] {
            let (e, r) = (edge_colours(n), robot_colours(n));
            let distinct: HashSet<Rgb> = e.iter().copied().collect();
            assert_eq!(distinct.len(), n);
            for k in 0..n {
                assert!(
                    gap(e[k], r[k]) >= 30,
                    "{n}: edge {k} {:?} robot {:?}",
                    e[k],
                    r[k]
                );
            }
        }
    }
}
