//! Statistics of a study: quantiles, the Wilson interval, and `summary.csv` built from the rows
//! of `runs.csv` alone (so a merged study and a one-machine study summarise the same bytes).
//!
//! | figure | definition |
//! |--------|------------|
//! | mean | `Σx / n` in run order |
//! | sd | sample standard deviation, `√(Σ(x − mean)² / (n − 1))` (empty for `n < 2`) |
//! | `q05` … `q95` | quantiles by linear interpolation between order statistics (Hyndman–Fan type 7, R's default): `h = (n − 1) p`, `x₍⌊h⌋₎ + (h − ⌊h⌋)(x₍⌊h⌋+1₎ − x₍⌊h⌋₎)` |
//! | contact rate | runs with a contact / ok runs, with the 95% Wilson score interval |
//! | stopped, invalid rate | their 95% Wilson score intervals over the point's runs |
//! | mean's interval | `mean ± t₀.₉₇₅,ₙ₋₁ · sd / √n` (Student's t; empty for `n < 2`) |
//! | median's interval | `[x₍ₖ₎, x₍ₙ₋ₖ₊₁₎]` with the largest `k` such that `P(B(n, ½) < k) ≤ 0.025` (distribution-free, coverage ≥ 95%; empty for `n < 6`) |
//!
//! Only runs with status `ok` enter the statistics; `runs`, `ok`, `stopped` and `invalid` count
//! every run of the grid point. Every grid point and plant has its rows, one per metric the
//! plant gives anywhere in the table (`count` 0 and empty statistics where no run of the point
//! is ok), so a point whose runs all stopped keeps its counts.

use std::fmt::Write as _;

/// The metric columns of `runs.csv`, in order.
pub const METRICS: &[&str] = &[
    "tracking_error_final_m",
    "tracking_error_last_quarter_m",
    "formation_error_last_quarter_m",
    "orientation_error_final_rad",
    "min_center_distance_m",
    "min_clearance_m",
    "min_clearance_every_step_m",
    "contact",
    "contact_count",
    "theta_norm_max",
    "deviation_max_m",
    "deviation_rms_m",
    "t_end_secs",
    "h_min_m2",
    "cbf_active_fraction",
    "cbf_infeasible",
    "deadlocked_robots",
    "goal_reached_secs",
    "time_to_goals_secs",
    "reached_goal_fraction",
];

/// The quantiles in `summary.csv`.
pub const QUANTILES: &[(&str, f64)] = &[
    ("q05", 0.05),
    ("q25", 0.25),
    ("median", 0.5),
    ("q75", 0.75),
    ("q95", 0.95),
];

/// The fixed columns of `runs.csv`, `summary.csv`, `paired.csv` and `observed_order.csv`: no
/// axis may take one of these names.
pub fn reserved_columns() -> Vec<&'static str> {
    let mut v: Vec<&'static str> = LEAD.to_vec();
    v.extend_from_slice(MIDDLE);
    v.extend_from_slice(METRICS);
    v.extend_from_slice(SUMMARY_LEAD);
    v.extend_from_slice(SUMMARY_STATS);
    v.extend(QUANTILES.iter().map(|q| q.0));
    v.extend_from_slice(PAIRED_COLUMNS);
    v.extend_from_slice(&["deviation_max_m_median", "observed_order", "wall_time_secs"]);
    v.sort_unstable();
    v.dedup();
    v
}

/// Columns of `summary.csv` after the axes, before the metric's statistics.
const SUMMARY_LEAD: &[&str] = &[
    "point",
    "plant",
    "runs",
    "ok",
    "stopped",
    "invalid",
    "stopped_ci95_low",
    "stopped_ci95_high",
    "invalid_ci95_low",
    "invalid_ci95_high",
    "metric",
];
/// The statistics columns of `summary.csv` other than the quantiles.
const SUMMARY_STATS: &[&str] = &[
    "count",
    "mean",
    "sd",
    "mean_ci95_low",
    "mean_ci95_high",
    "min",
    "max",
    "median_ci95_low",
    "median_ci95_high",
    "ci95_low",
    "ci95_high",
];

/// Columns of `paired.csv`.
pub const PAIRED_COLUMNS: &[&str] = &[
    "comparison",
    "axis",
    "point_a",
    "point_b",
    "label_a",
    "label_b",
    "plant_a",
    "plant_b",
    "metric",
    "pairs",
    "mean_diff",
    "sd_diff",
    "ci95_low",
    "ci95_high",
];

/// `ln Γ(x)` for `x > 0` (Lanczos, g = 7, 9 terms: about 15 digits).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // reflection
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularized incomplete beta function `I_x(a, b)` (continued fraction, modified Lentz).
fn beta_inc(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front =
        (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x > (a + 1.0) / (a + b + 2.0) {
        return 1.0 - beta_inc(b, a, 1.0 - x);
    }
    let tiny = 1e-300;
    let mut c = 1.0;
    let mut d = 1.0 - (a + b) * x / (a + 1.0);
    if d.abs() < tiny {
        d = tiny;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..300 {
        let m = f64::from(m);
        let num = m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m));
        for num in [
            num,
            -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0)),
        ] {
            d = 1.0 + num * d;
            if d.abs() < tiny {
                d = tiny;
            }
            c = 1.0 + num / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            h *= d * c;
        }
        if (d * c - 1.0).abs() < 1e-16 {
            break;
        }
    }
    front * h / a
}

/// `P(T ≤ t)` for Student's t with `df` degrees of freedom.
pub fn t_cdf(t: f64, df: f64) -> f64 {
    let tail = 0.5 * beta_inc(df / 2.0, 0.5, df / (df + t * t));
    if t >= 0.0 { 1.0 - tail } else { tail }
}

/// The `p` quantile (`0.5 < p < 1`) of Student's t with `df ≥ 1` degrees of freedom, by
/// bisection on [`t_cdf`] (to 1e-12).
pub fn t_quantile(p: f64, df: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    while t_cdf(hi, df) < p && hi < 1e12 {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if t_cdf(mid, df) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-12 * hi.max(1.0) {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// The 95% interval of the mean of values with this count, mean and sd (Student's t).
pub fn mean_ci95(n: usize, mean: f64, sd: Option<f64>) -> Option<(f64, f64)> {
    let sd = sd?;
    if n < 2 {
        return None;
    }
    let half = t_quantile(0.975, (n - 1) as f64) * sd / (n as f64).sqrt();
    Some((mean - half, mean + half))
}

/// The 1-based rank `k` of the distribution-free 95% interval of a median of `n` values,
/// `[x₍ₖ₎, x₍ₙ₋ₖ₊₁₎]`: the largest `k` with `P(B(n, ½) ≤ k − 1) ≤ 0.025` (`None` for `n < 6`).
pub fn median_ci_rank(n: usize) -> Option<usize> {
    let ln2 = std::f64::consts::LN_2;
    let mut ln_c = 0.0f64; // ln C(n, j)
    let mut cdf = 0.0f64;
    let mut k = None;
    for j in 0..n {
        cdf += (ln_c - n as f64 * ln2).exp();
        if cdf > 0.025 {
            break;
        }
        k = Some(j + 1);
        ln_c += ((n - j) as f64).ln() - ((j + 1) as f64).ln();
    }
    k
}

/// `z` of the two-sided 95% interval (the 0.975 quantile of the standard normal).
pub const Z95: f64 = 1.959_963_984_540_054;

/// Quantile `p` of sorted `x` by linear interpolation (type 7); `None` when `x` is empty.
pub fn quantile_sorted(x: &[f64], p: f64) -> Option<f64> {
    let n = x.len();
    if n == 0 {
        return None;
    }
    let h = (n - 1) as f64 * p.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    Some(x[lo] + (h - lo as f64) * (x[hi] - x[lo]))
}

/// The 95% Wilson score interval of `k` successes in `n` trials (`(0, 1)` for `n = 0`).
pub fn wilson(k: u64, n: u64) -> (f64, f64) {
    wilson_z(k, n, Z95)
}

/// The Wilson score interval for a given `z`.
pub fn wilson_z(k: u64, n: u64, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let nf = n as f64;
    let p = k as f64 / nf;
    let z2 = z * z;
    let denom = 1.0 + z2 / nf;
    let centre = (p + z2 / (2.0 * nf)) / denom;
    let half = z / denom * (p * (1.0 - p) / nf + z2 / (4.0 * nf * nf)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// Count, mean, sd, min, quantiles and max of some values.
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    /// Values.
    pub count: usize,
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (`None` below two values).
    pub sd: Option<f64>,
    /// Smallest.
    pub min: f64,
    /// [`QUANTILES`], in order.
    pub quantiles: Vec<f64>,
    /// Largest.
    pub max: f64,
}

impl Stats {
    /// Of `x` (in the given order for the mean); `None` when empty.
    pub fn of(x: &[f64]) -> Option<Self> {
        if x.is_empty() {
            return None;
        }
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let sd = (x.len() > 1)
            .then(|| (x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1.0)).sqrt());
        let mut s = x.to_vec();
        s.sort_by(f64::total_cmp);
        Some(Self {
            count: x.len(),
            mean,
            sd,
            min: s[0],
            quantiles: QUANTILES
                .iter()
                .filter_map(|&(_, p)| quantile_sorted(&s, p))
                .collect(),
            max: s[s.len() - 1],
        })
    }

    /// The quantile named `name` (`q05`, `median`, …).
    pub fn quantile(&self, name: &str) -> Option<f64> {
        QUANTILES
            .iter()
            .position(|&(n, _)| n == name)
            .and_then(|i| self.quantiles.get(i).copied())
    }
}

/// `runs.csv` as read back: the axis columns and one record per run and plant.
#[derive(Debug, Clone, PartialEq)]
pub struct RunsTable {
    /// Axis column names.
    pub axes: Vec<String>,
    /// Rows.
    pub rows: Vec<RunRow>,
}

/// One row of `runs.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRow {
    /// Run index.
    pub run: u64,
    /// Grid point.
    pub point: u64,
    /// Sample.
    pub sample: u64,
    /// Axis values as written.
    pub axes: Vec<String>,
    /// The run's seed, as written.
    pub seed: String,
    /// `ideal` / `physics`.
    pub plant: String,
    /// `ok`, `stopped` or `invalid`.
    pub status: String,
    /// Why a run stopped or is invalid (empty when ok).
    pub reason: String,
    /// [`METRICS`], `None` where empty.
    pub metrics: Vec<Option<f64>>,
}

/// Columns of `runs.csv` before the axes.
pub const LEAD: &[&str] = &["run", "point", "sample"];
/// Columns of `runs.csv` between the axes and the metrics.
pub const MIDDLE: &[&str] = &["seed", "plant", "status", "reason"];

/// The header of `runs.csv` for these axis names.
pub fn runs_header(axes: &[String]) -> Vec<String> {
    LEAD.iter()
        .map(|s| s.to_string())
        .chain(axes.iter().cloned())
        .chain(MIDDLE.iter().map(|s| s.to_string()))
        .chain(METRICS.iter().map(|s| s.to_string()))
        .collect()
}

impl RunsTable {
    /// Parses `runs.csv`.
    pub fn parse(bytes: &[u8]) -> Result<Self, String> {
        let mut r = csv::ReaderBuilder::new().from_reader(bytes);
        let header: Vec<String> = r
            .headers()
            .map_err(|e| e.to_string())?
            .iter()
            .map(str::to_string)
            .collect();
        let seed_at = header
            .iter()
            .position(|h| h == "seed")
            .ok_or("runs.csv has no `seed` column")?;
        let axes = header[LEAD.len()..seed_at].to_vec();
        if runs_header(&axes) != header {
            return Err("runs.csv does not have the columns of a study of this version".into());
        }
        let m0 = seed_at + MIDDLE.len();
        let mut rows = Vec::new();
        for rec in r.records() {
            let rec = rec.map_err(|e| e.to_string())?;
            let num = |i: usize| -> Result<u64, String> {
                rec.get(i)
                    .unwrap_or("")
                    .parse()
                    .map_err(|_| format!("runs.csv: bad number in column {i}"))
            };
            let mut metrics = Vec::with_capacity(METRICS.len());
            for i in m0..m0 + METRICS.len() {
                let s = rec.get(i).unwrap_or("");
                metrics.push(if s.is_empty() {
                    None
                } else {
                    Some(
                        s.parse::<f64>()
                            .map_err(|_| format!("runs.csv: `{s}` is not a number"))?,
                    )
                });
            }
            rows.push(RunRow {
                run: num(0)?,
                point: num(1)?,
                sample: num(2)?,
                axes: (LEAD.len()..seed_at)
                    .map(|i| rec.get(i).unwrap_or("").to_string())
                    .collect(),
                seed: rec.get(seed_at).unwrap_or("").to_string(),
                plant: rec.get(seed_at + 1).unwrap_or("").to_string(),
                status: rec.get(seed_at + 2).unwrap_or("").to_string(),
                reason: rec.get(seed_at + 3).unwrap_or("").to_string(),
                metrics,
            });
        }
        Ok(Self { axes, rows })
    }

    /// The plants in order of first appearance.
    pub fn plants(&self) -> Vec<String> {
        let mut p: Vec<String> = Vec::new();
        for r in &self.rows {
            if !p.contains(&r.plant) {
                p.push(r.plant.clone());
            }
        }
        p
    }

    /// Rows grouped by grid point (ascending) then plant (first-appearance order).
    pub fn groups(&self) -> Vec<Group<'_>> {
        let plants = self.plants();
        let mut keys: Vec<(u64, usize)> = self
            .rows
            .iter()
            .map(|r| {
                (
                    r.point,
                    plants.iter().position(|p| *p == r.plant).unwrap_or(0),
                )
            })
            .collect();
        keys.sort_unstable();
        keys.dedup();
        keys.into_iter()
            .map(|(point, pi)| {
                let rows: Vec<&RunRow> = self
                    .rows
                    .iter()
                    .filter(|r| r.point == point && r.plant == plants[pi])
                    .collect();
                Group {
                    point,
                    axes: rows.first().map(|r| r.axes.clone()).unwrap_or_default(),
                    plant: plants[pi].clone(),
                    rows,
                }
            })
            .collect()
    }
}

/// The runs of one grid point on one plant.
#[derive(Debug, Clone)]
pub struct Group<'a> {
    /// Grid point.
    pub point: u64,
    /// Its axis values.
    pub axes: Vec<String>,
    /// Plant.
    pub plant: String,
    /// Its rows, in run order.
    pub rows: Vec<&'a RunRow>,
}

impl Group<'_> {
    /// Values of metric `m` (index into [`METRICS`]) over the ok runs.
    pub fn values(&self, m: usize) -> Vec<f64> {
        self.rows
            .iter()
            .filter(|r| r.status == "ok")
            .filter_map(|r| r.metrics.get(m).copied().flatten())
            .collect()
    }

    /// Runs with a status.
    pub fn count_status(&self, s: &str) -> usize {
        self.rows.iter().filter(|r| r.status == s).count()
    }

    /// `(contacts, ok runs with a contact figure)`.
    pub fn contacts(&self) -> (u64, u64) {
        let m = METRICS.iter().position(|&m| m == "contact").unwrap_or(0);
        let v = self.values(m);
        (
            v.iter().filter(|&&x| x > 0.0).count() as u64,
            v.len() as u64,
        )
    }
}

fn num(x: f64) -> String {
    super::axes::fmt_number(x)
}

fn opt_pair(p: Option<(f64, f64)>) -> String {
    p.map_or_else(
        || ",".to_string(),
        |(a, b)| format!("{},{}", num(a), num(b)),
    )
}

/// The metrics (indices into [`METRICS`]) that `plant` gives in some ok run of `t`.
fn metrics_of(t: &RunsTable, plant: &str) -> Vec<usize> {
    (0..METRICS.len())
        .filter(|&m| {
            t.rows
                .iter()
                .any(|r| r.plant == plant && r.status == "ok" && r.metrics[m].is_some())
        })
        .collect()
}

/// `summary.csv` of a runs table.
pub fn summary_csv(t: &RunsTable) -> String {
    let mut out = String::from("point,");
    for a in &t.axes {
        out.push_str(&csv_field(a));
        out.push(',');
    }
    out.push_str(
        "plant,runs,ok,stopped,invalid,stopped_ci95_low,stopped_ci95_high,invalid_ci95_low,invalid_ci95_high,metric,count,mean,sd,mean_ci95_low,mean_ci95_high,min",
    );
    for (q, _) in QUANTILES {
        out.push(',');
        out.push_str(q);
    }
    out.push_str(",max,median_ci95_low,median_ci95_high,ci95_low,ci95_high\n");
    let contact = METRICS.iter().position(|&m| m == "contact");
    let plants = t.plants();
    let given: Vec<Vec<usize>> = plants.iter().map(|p| metrics_of(t, p)).collect();
    let mut ranks = std::collections::HashMap::new();
    for g in t.groups() {
        let mut lead = format!("{},", g.point);
        for a in &g.axes {
            lead.push_str(&csv_field(a));
            lead.push(',');
        }
        let runs = g.rows.len() as u64;
        let (stopped, invalid) = (g.count_status("stopped"), g.count_status("invalid"));
        let w = |k: usize| {
            let (lo, hi) = wilson(k as u64, runs);
            format!("{},{}", num(lo), num(hi))
        };
        let _ = write!(
            lead,
            "{},{runs},{},{stopped},{invalid},{},{}",
            g.plant,
            g.count_status("ok"),
            w(stopped),
            w(invalid)
        );
        let pi = plants.iter().position(|p| *p == g.plant).unwrap_or(0);
        let ms = &given[pi];
        if ms.is_empty() {
            // no ok run of this plant anywhere: the counts, and no metric
            let _ = writeln!(out, "{lead},,0{}", ",".repeat(10 + QUANTILES.len()));
            continue;
        }
        for &mi in ms {
            let m = METRICS[mi];
            let v = g.values(mi);
            let Some(s) = Stats::of(&v) else {
                let _ = writeln!(out, "{lead},{m},0{}", ",".repeat(10 + QUANTILES.len()));
                continue;
            };
            let _ = write!(
                out,
                "{lead},{m},{},{},{},{},{}",
                s.count,
                num(s.mean),
                s.sd.map(num).unwrap_or_default(),
                opt_pair(mean_ci95(s.count, s.mean, s.sd)),
                num(s.min)
            );
            for q in &s.quantiles {
                let _ = write!(out, ",{}", num(*q));
            }
            let k = *ranks
                .entry(s.count)
                .or_insert_with(|| median_ci_rank(s.count));
            let median_ci = k.map(|k| {
                let mut sorted = v.clone();
                sorted.sort_by(f64::total_cmp);
                (sorted[k - 1], sorted[s.count - k])
            });
            let _ = write!(out, ",{},{}", num(s.max), opt_pair(median_ci));
            if Some(mi) == contact {
                let k = v.iter().filter(|&&x| x > 0.0).count() as u64;
                let (lo, hi) = wilson(k, v.len() as u64);
                let _ = writeln!(out, ",{},{}", num(lo), num(hi));
            } else {
                out.push_str(",,\n");
            }
        }
    }
    out
}

/// An interval `(low, high)`.
type Interval = (f64, f64);

/// The mean difference of paired values with its 95% t interval:
/// `(pairs, mean, sd, interval)`.
fn paired_stats(d: &[f64]) -> Option<(usize, f64, Option<f64>, Option<Interval>)> {
    let s = Stats::of(d)?;
    Some((s.count, s.mean, s.sd, mean_ci95(s.count, s.mean, s.sd)))
}

/// `paired.csv`: paired differences `b − a` of every metric, with the mean difference and its
/// 95% interval (Student's t on the differences):
///
/// * `plants`: at each grid point, physics − ideal on the same runs (both plants ok);
/// * `axis`: on each axis, each grid point against the point with that axis at its first value
///   and every other axis the same, sample by sample (only with paired samples, where sample
///   `s` draws the same numbers at every point), per plant.
///
/// `None` when there is nothing to pair.
pub fn paired_csv(t: &RunsTable, paired_samples: bool) -> Option<String> {
    let mut out = PAIRED_COLUMNS.join(",");
    out.push('\n');
    let mut any = false;
    let groups = t.groups();
    let plants = t.plants();
    let value = |r: &RunRow, m: usize| (r.status == "ok").then(|| r.metrics[m]).flatten();
    let mut line = |kind: &str,
                    axis: &str,
                    (ga, gb): (&Group<'_>, &Group<'_>),
                    (la, lb): (&str, &str),
                    diffs: &dyn Fn(usize) -> Vec<f64>| {
        for (m, name) in METRICS.iter().enumerate() {
            let d = diffs(m);
            let Some((n, mean, sd, ci)) = paired_stats(&d) else {
                continue;
            };
            any = true;
            let _ = writeln!(
                out,
                "{kind},{},{},{},{},{},{},{},{name},{n},{},{},{}",
                csv_field(axis),
                ga.point,
                gb.point,
                csv_field(la),
                csv_field(lb),
                ga.plant,
                gb.plant,
                num(mean),
                sd.map(num).unwrap_or_default(),
                opt_pair(ci)
            );
        }
    };
    if plants.len() == 2 {
        for ga in groups.iter().filter(|g| g.plant == plants[0]) {
            let Some(gb) = groups
                .iter()
                .find(|g| g.point == ga.point && g.plant == plants[1])
            else {
                continue;
            };
            let label = ga.axes.join(" / ");
            line("plants", "", (ga, gb), (&label, &label), &|m| {
                ga.rows
                    .iter()
                    .filter_map(|ra| {
                        let rb = gb.rows.iter().find(|rb| rb.run == ra.run)?;
                        Some(value(rb, m)? - value(ra, m)?)
                    })
                    .collect()
            });
        }
    }
    if paired_samples {
        for (ai, axis) in t.axes.iter().enumerate() {
            let Some(first) = groups
                .iter()
                .min_by_key(|g| g.point)
                .and_then(|g| g.axes.get(ai).cloned())
            else {
                continue;
            };
            for gb in groups.iter().filter(|g| g.axes.get(ai) != Some(&first)) {
                let Some(ga) = groups.iter().find(|g| {
                    g.plant == gb.plant
                        && g.axes.iter().enumerate().all(|(j, l)| {
                            if j == ai {
                                *l == first
                            } else {
                                Some(l) == gb.axes.get(j)
                            }
                        })
                }) else {
                    continue;
                };
                line("axis", axis, (ga, gb), (&first, &gb.axes[ai]), &|m| {
                    gb.rows
                        .iter()
                        .filter_map(|rb| {
                            let ra = ga.rows.iter().find(|ra| ra.sample == rb.sample)?;
                            Some(value(rb, m)? - value(ra, m)?)
                        })
                        .collect()
                });
            }
        }
    }
    any.then_some(out)
}

/// A CSV field, quoted when it needs to be.
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// `observed_order.csv` of a study of one numeric axis with both plants: per axis value the
/// median `deviation_max_m` of the physics plant `e` and the observed order
/// `ln(e_i / e_{i−1}) / ln(h_i / h_{i−1})` against the previous value `h_{i−1}` (for a physics
/// step axis: the order of convergence to the ideal model). `None` for other studies.
pub fn observed_order_csv(t: &RunsTable) -> Option<String> {
    let m = METRICS.iter().position(|&m| m == "deviation_max_m")?;
    if t.axes.len() != 1 {
        return None;
    }
    let mut pts: Vec<(f64, f64)> = Vec::new();
    for g in t.groups().iter().filter(|g| g.plant == "physics") {
        let h: f64 = g.axes.first()?.parse().ok()?;
        let e = Stats::of(&g.values(m))?.quantile("median")?;
        pts.push((h, e));
    }
    if pts.len() < 2 {
        return None;
    }
    let mut out = format!(
        "{},deviation_max_m_median,observed_order\n",
        csv_field(&t.axes[0])
    );
    for (i, &(h, e)) in pts.iter().enumerate() {
        let _ = write!(out, "{},{},", num(h), num(e));
        if i > 0 {
            let (h0, e0) = pts[i - 1];
            let _ = write!(out, "{}", num((e / e0).ln() / (h / h0).ln()));
        }
        out.push('\n');
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_type_7_by_hand() {
        // x = 1, 2, 4, 8: h = 3p; p = 0.25 → h = 0.75 → 1 + 0.75·1 = 1.75;
        // p = 0.5 → h = 1.5 → 2 + 0.5·2 = 3; p = 0.95 → h = 2.85 → 4 + 0.85·4 = 7.4
        let x = [1.0, 2.0, 4.0, 8.0];
        assert_eq!(quantile_sorted(&x, 0.25), Some(1.75));
        assert_eq!(quantile_sorted(&x, 0.5), Some(3.0));
        assert!((quantile_sorted(&x, 0.95).expect("some") - 7.4).abs() < 1e-12);
        assert_eq!(quantile_sorted(&x, 0.0), Some(1.0));
        assert_eq!(quantile_sorted(&x, 1.0), Some(8.0));
        assert_eq!(quantile_sorted(&[5.0], 0.3), Some(5.0));
        assert_eq!(quantile_sorted(&[], 0.3), None);
    }

    #[test]
    fn wilson_by_hand() {
        // k = 0, n = 10, z = 1.96: z²/n = 0.38416, centre = 0.19208/1.38416 = 0.138770,
        // half = 1.96 · √(3.8416/400) / 1.38416 = 1.96 · 0.098 / 1.38416 = 0.138770 → (0, 0.277540)
        let (lo, hi) = wilson_z(0, 10, 1.96);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.277_540).abs() < 1e-6, "{hi}");
        // k = 5, n = 10: centre 0.5, half = 1.96 · √(0.025 + 0.009604) / 1.38416
        // = 1.96 · 0.186021 / 1.38416 = 0.263410
        let (lo, hi) = wilson_z(5, 10, 1.96);
        assert!((lo - 0.236_590).abs() < 1e-6, "{lo}");
        assert!((hi - 0.763_410).abs() < 1e-6, "{hi}");
        // k = 81, n = 263 (Wilson 1927's worked figures as quoted by Newcombe 1998, z = 1.96):
        // 0.2553 … 0.3662
        let (lo, hi) = wilson_z(81, 263, 1.96);
        assert!((lo - 0.2553).abs() < 5e-5, "{lo}");
        assert!((hi - 0.3662).abs() < 5e-5, "{hi}");
        assert_eq!(wilson(0, 0), (0.0, 1.0));
    }

    #[test]
    fn t_quantiles_against_the_tables() {
        // two-sided 95% (0.975 quantile), from any table of Student's t
        for (df, t) in [
            (1.0, 12.706_204_7),
            (2.0, 4.302_652_7),
            (5.0, 2.570_581_8),
            (10.0, 2.228_138_9),
            (30.0, 2.042_272_5),
            (100.0, 1.983_971_5),
        ] {
            let q = t_quantile(0.975, df);
            assert!((q - t).abs() < 1e-6, "df {df}: {q} against {t}");
        }
        assert!((t_quantile(0.975, 1e7) - Z95).abs() < 1e-5);
    }

    #[test]
    fn median_ranks_by_hand() {
        // n = 6: P(B ≤ 0) = 1/64 = 0.0156 ≤ 0.025, P(B ≤ 1) = 7/64 = 0.109 > 0.025 → k = 1
        assert_eq!(median_ci_rank(6), Some(1));
        assert_eq!(median_ci_rank(5), None);
        // n = 20: P(B ≤ 5) = 21700/2^20 = 0.0207, P(B ≤ 6) = 60460/2^20 = 0.0577 → k = 6
        assert_eq!(median_ci_rank(20), Some(6));
        // n = 100: the textbook ranks 40 and 61 (P(B ≤ 39) = 0.0176, P(B ≤ 40) = 0.0284)
        assert_eq!(median_ci_rank(100), Some(40));
    }

    #[test]
    fn stats_by_hand() {
        let s = Stats::of(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]).expect("values");
        assert_eq!(s.mean, 5.0);
        // Σ(x − 5)² = 32, / 7
        assert!((s.sd.expect("sd") - (32.0f64 / 7.0).sqrt()).abs() < 1e-15);
        assert_eq!((s.min, s.max), (2.0, 9.0));
        // median: h = 3.5 → 4 + 0.5·1 = 4.5
        assert_eq!(s.quantile("median"), Some(4.5));
        assert_eq!(Stats::of(&[3.0]).expect("one").sd, None);
    }
}
