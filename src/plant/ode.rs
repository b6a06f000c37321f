//! Error-controlled integration: the embedded Runge–Kutta pairs Dormand–Prince 5(4) and DOP853
//! (8(5,3)) with step-size control on `rtol`/`atol` and dense output, on a flat `f64` state.
//!
//! A step of `s` stages from `(t, y)` with step `h` (Hairer, Nørsett & Wanner, *Solving
//! Ordinary Differential Equations I*, II.4-II.6):
//!
//! ```text
//! k_1 = f(t, y),  k_i = f(t + c_i h, y + h Σ_{j<i} a_ij k_j),  y_new = y + h Σ b_i k_i
//! err = h Σ e_i k_i    (the embedded lower-order solution's difference)
//! ‖err‖ = sqrt(1/n Σ_m (err_m / sc_m)²),  sc_m = atol + rtol · max(|y_m|, |y_new,m|)
//! ```
//!
//! A step is accepted when `‖err‖ ≤ 1`; the next step is `h · clamp(safe · ‖err‖^(−α) ·
//! ‖err_prev‖^β, fac_min, fac_max)` with `α = 1/(q+1) − 0.75 β` (Hairer's PI, "Lund
//! stabilisation", `q` the order the error estimate controls), and never larger after a
//! rejection. DOP853's norm blends its 5th- and 3rd-order estimates as in Hairer's `dop853.f`:
//! `‖err‖ = |h| ‖e5‖² / sqrt(n (‖e5‖² + 0.01 ‖e3‖²))`. Both pairs take the step with the
//! higher-order solution (local extrapolation) and reuse `f(t + h, y_new)` as the next step's
//! first stage (FSAL).
//!
//! Dense output: Dormand–Prince's 4th-order continuous extension (Shampine 1986, the
//! coefficients scipy's `RK45` uses), and DOP853's 7th-order one, which needs three more
//! evaluations per step, made only for a step that holds an output time.
//!
//! Switches of the right-hand side (a projection turning on, a dead band, a cutoff) make it
//! non-smooth: the error estimate grows there and the step shrinks until it passes. So that
//! this never loops or stalls, a step that falls below [`min_step`] or a run of
//! [`MAX_CONSECUTIVE_REJECTIONS`] rejections stops the integration with a [`StepError`], and
//! the caller gives it a budget of steps.
//!
//! | code name | symbol | meaning |
//! |-----------|--------|---------|
//! | `rtol`    | `rtol` | relative tolerance of the local error |
//! | `atol`    | `atol` | absolute tolerance (units of each component) |
//! | `h`       | `h`    | step, s |

use std::fmt;

mod dop853 {
    include!("dop853_tableau.rs");
}

/// An embedded Runge–Kutta pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pair {
    /// Dormand & Prince 5(4), 7 stages (FSAL), 4th-order dense output.
    Dopri5,
    /// Hairer's DOP853: order 8 with a 5th/3rd-order error estimate, 12 stages (FSAL),
    /// 7th-order dense output from 3 more stages.
    Dop853,
}

impl Pair {
    /// `dopri5` / `dop853`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Dopri5 => "dopri5",
            Self::Dop853 => "dop853",
        }
    }

    /// Order of the solution the step takes.
    pub fn order(self) -> u32 {
        match self {
            Self::Dopri5 => 5,
            Self::Dop853 => 8,
        }
    }

    /// Stages stored per step (the FSAL stage included, DOP853's dense stages too).
    fn stages(self) -> usize {
        match self {
            Self::Dopri5 => 7,
            Self::Dop853 => 16,
        }
    }

    /// Step-size controller: `(q, β, fac_min, fac_max)`, Hairer's defaults for each code.
    fn controller(self) -> (f64, f64, f64, f64) {
        match self {
            Self::Dopri5 => (4.0, 0.04, 0.2, 10.0),
            Self::Dop853 => (7.0, 0.0, 0.333, 6.0),
        }
    }
}

impl fmt::Display for Pair {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Dormand–Prince 5(4) (scipy's `RK45` tableau).
mod dopri5 {
    pub(super) static C: [f64; 7] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0];
    pub(super) static A: [[f64; 6]; 7] = [
        [0.0; 6],
        [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
        [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
        [
            19372.0 / 6561.0,
            -25360.0 / 2187.0,
            64448.0 / 6561.0,
            -212.0 / 729.0,
            0.0,
            0.0,
        ],
        [
            9017.0 / 3168.0,
            -355.0 / 33.0,
            46732.0 / 5247.0,
            49.0 / 176.0,
            -5103.0 / 18656.0,
            0.0,
        ],
        // the 5th-order weights b: stage 7 is f(t + h, y_new)
        [
            35.0 / 384.0,
            0.0,
            500.0 / 1113.0,
            125.0 / 192.0,
            -2187.0 / 6784.0,
            11.0 / 84.0,
        ],
    ];
    /// `b − b̂` (7 entries, the FSAL stage last).
    pub(super) static E: [f64; 7] = [
        -71.0 / 57600.0,
        0.0,
        71.0 / 16695.0,
        -71.0 / 1920.0,
        17253.0 / 339200.0,
        -22.0 / 525.0,
        1.0 / 40.0,
    ];
    /// Shampine's continuous extension: `y(t + θh) = y + h Σ_i k_i Σ_p P[i][p] θ^(p+1)`.
    pub(super) static P: [[f64; 4]; 7] = [
        [
            1.0,
            -8048581381.0 / 2820520608.0,
            8663915743.0 / 2820520608.0,
            -12715105075.0 / 11282082432.0,
        ],
        [0.0, 0.0, 0.0, 0.0],
        [
            0.0,
            131558114200.0 / 32700410799.0,
            -68118460800.0 / 10900136933.0,
            87487479700.0 / 32700410799.0,
        ],
        [
            0.0,
            -1754552775.0 / 470086768.0,
            14199869525.0 / 1410260304.0,
            -10690763975.0 / 1880347072.0,
        ],
        [
            0.0,
            127303824393.0 / 49829197408.0,
            -318862633887.0 / 49829197408.0,
            701980252875.0 / 199316789632.0,
        ],
        [
            0.0,
            -282668133.0 / 205662961.0,
            2019193451.0 / 616988883.0,
            -1453857185.0 / 822651844.0,
        ],
        [
            0.0,
            40617522.0 / 29380423.0,
            -110615467.0 / 29380423.0,
            69997945.0 / 29380423.0,
        ],
    ];
}

/// Safety factor of the step-size controller (Hairer's `safe`).
const SAFETY: f64 = 0.9;

/// This many rejections in a row stop the integration: the error does not fall with the step,
/// so the right-hand side is not smooth enough (or not finite) there for any step to pass.
pub const MAX_CONSECUTIVE_REJECTIONS: u32 = 50;

/// Smallest step allowed at time `t`, s: below it `t + h` no longer moves `t` by more than a
/// few units in the last place, and the step cannot make progress.
pub fn min_step(t: f64) -> f64 {
    64.0 * f64::EPSILON * t.abs().max(1.0)
}

/// Relative and absolute tolerance of the local error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    /// `rtol`.
    pub rtol: f64,
    /// `atol`.
    pub atol: f64,
}

/// Counters of an integration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepStats {
    /// Accepted steps.
    pub accepted: u64,
    /// Rejected steps.
    pub rejected: u64,
    /// Right-hand-side evaluations (stages, the initial-step probe and dense-output stages).
    pub evaluations: u64,
    /// Smallest accepted step, s (∞ before the first; a step cut to land on its stop, the end
    /// time or a sampling instant, is counted only when every step was cut).
    pub min_step: f64,
    /// Largest accepted step, s.
    pub max_step: f64,
}

/// Why the integration stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StepError {
    /// The step fell below [`min_step`].
    #[error(
        "the step fell to {step:.3e} s at t = {time} s (below {min:.3e} s) after {rejections} rejections in a row ({non_finite} of them with a non-finite right-hand side)"
    )]
    StepTooSmall {
        /// Simulated time, s.
        time: f64,
        /// The step that was to be tried, s.
        step: f64,
        /// The smallest allowed step, s.
        min: f64,
        /// Rejections in a row.
        rejections: u32,
        /// How many of them had a non-finite stage.
        non_finite: u32,
    },
    /// [`MAX_CONSECUTIVE_REJECTIONS`] rejections in a row.
    #[error(
        "{rejections} steps in a row were rejected at t = {time} s (last tried {step:.3e} s; {non_finite} of them with a non-finite right-hand side)"
    )]
    TooManyRejections {
        /// Simulated time, s.
        time: f64,
        /// The last step tried, s.
        step: f64,
        /// Rejections in a row.
        rejections: u32,
        /// How many of them had a non-finite stage.
        non_finite: u32,
    },
}

/// An embedded pair with its buffers allocated once (nothing is allocated per step).
#[derive(Debug, Clone)]
pub struct Embedded {
    pair: Pair,
    tol: Tolerance,
    t: f64,
    y: Vec<f64>,
    /// Stage derivatives; `k[0]` is `f(t, y)`.
    k: Vec<Vec<f64>>,
    stage: Vec<f64>,
    y_new: Vec<f64>,
    /// Start of the last accepted step.
    t_old: f64,
    y_old: Vec<f64>,
    h_old: f64,
    /// Dense-output coefficients of the last accepted step (DOP853: `F_0..F_6`; Dormand–Prince:
    /// `Q_0..Q_3 = Σ_i k_i P[i]`), and whether they are built.
    dense: Vec<Vec<f64>>,
    dense_ready: bool,
    /// Stages `k` of the last accepted step (the next step overwrites `k`).
    k_old: Vec<Vec<f64>>,
    /// Next step to try, s.
    h: f64,
    err_old: f64,
    stats: StepStats,
    /// The smallest accepted step cut to land on its stop (a sampling instant or the end), s:
    /// what [`Self::stats`] reports as the smallest step when every step was cut.
    min_cut_step: f64,
}

/// RMS norm `sqrt(1/n Σ (v_m / sc_m)²)`.
fn rms(v: impl Iterator<Item = f64>, n: usize) -> f64 {
    (v.map(|x| x * x).sum::<f64>() / n.max(1) as f64).sqrt()
}

impl Embedded {
    /// Starts at `(t0, y0)`, choosing the first step as Hairer's `hinit` does (two evaluations
    /// of `rhs(t, y, ẏ)`), at most `max_step`.
    pub fn new<F>(
        pair: Pair,
        tol: Tolerance,
        t0: f64,
        y0: &[f64],
        max_step: f64,
        rhs: &mut F,
    ) -> Self
    where
        F: FnMut(f64, &[f64], &mut [f64]),
    {
        let n = y0.len();
        let zeros = || vec![0.0; n];
        let mut s = Self {
            pair,
            tol,
            t: t0,
            y: y0.to_vec(),
            k: (0..pair.stages()).map(|_| zeros()).collect(),
            stage: zeros(),
            y_new: zeros(),
            t_old: t0,
            y_old: y0.to_vec(),
            h_old: 0.0,
            dense: (0..7).map(|_| zeros()).collect(),
            dense_ready: false,
            k_old: (0..pair.stages()).map(|_| zeros()).collect(),
            h: 0.0,
            err_old: 1e-4,
            stats: StepStats {
                accepted: 0,
                rejected: 0,
                evaluations: 0,
                min_step: f64::INFINITY,
                max_step: 0.0,
            },
            min_cut_step: f64::INFINITY,
        };
        rhs(t0, &s.y, &mut s.k[0]);
        s.stats.evaluations += 1;
        // `hinit` scales with atol / rtol where a component starts at 0 with a non-zero rate
        // (a robot at rest): at rtol/atol ≥ 1e14 its guess fell below `min_step`, and every
        // scenario stopped at t = 0 with no step taken. The guess is only a start, so it is
        // raised to the floor; the error control then accepts it (and grows the steps) or
        // rejects it, and a step that must be smaller still stops the run as before.
        s.h = s
            .initial_step(max_step, rhs)
            .max(min_step(t0).min(max_step));
        s
    }

    /// Hairer's `hinit`: a step from the sizes of `y`, `f` and an estimate of `f'`.
    fn initial_step<F>(&mut self, max_step: f64, rhs: &mut F) -> f64
    where
        F: FnMut(f64, &[f64], &mut [f64]),
    {
        let n = self.y.len();
        let Tolerance { rtol, atol } = self.tol;
        let sc = |y: f64| atol + rtol * y.abs();
        let dnf = rms(self.k[0].iter().zip(&self.y).map(|(f, y)| f / sc(*y)), n);
        let dny = rms(self.y.iter().map(|y| y / sc(*y)), n);
        let mut h = if dnf <= 1e-5 || dny <= 1e-5 {
            1e-6
        } else {
            0.01 * dny / dnf
        };
        h = h.min(max_step);
        for ((s, y), f) in self.stage.iter_mut().zip(&self.y).zip(&self.k[0]) {
            *s = y + h * f;
        }
        let (k0, rest) = self.k.split_at_mut(1);
        rhs(self.t + h, &self.stage, &mut rest[0]);
        self.stats.evaluations += 1;
        let der2 = rms(
            rest[0]
                .iter()
                .zip(&k0[0])
                .zip(&self.y)
                .map(|((f1, f0), y)| (f1 - f0) / sc(*y)),
            n,
        ) / h;
        let der12 = der2.abs().max(dnf);
        let h1 = if der12 <= 1e-15 {
            (h * 1e-3).max(1e-6)
        } else {
            (0.01 / der12).powf(1.0 / f64::from(self.pair.order()))
        };
        (100.0 * h).min(h1).min(max_step)
    }

    /// Time reached, s.
    pub fn t(&self) -> f64 {
        self.t
    }

    /// State at [`Self::t`].
    pub fn y(&self) -> &[f64] {
        &self.y
    }

    /// Counters so far.
    pub fn stats(&self) -> StepStats {
        let mut s = self.stats;
        if s.min_step == f64::INFINITY {
            // every step was cut to a stop (a law sampled at every step): the smallest of them
            s.min_step = self.min_cut_step;
        }
        s
    }

    /// Takes one accepted step, at most `max_step` and not beyond `t_end`, rejecting and
    /// retrying as often as the error estimate asks (within the limits of the module doc).
    pub fn step<F>(&mut self, t_end: f64, max_step: f64, rhs: &mut F) -> Result<(), StepError>
    where
        F: FnMut(f64, &[f64], &mut [f64]),
    {
        let (q, beta, fac_min, fac_max) = self.pair.controller();
        let alpha = 1.0 / (q + 1.0) - 0.75 * beta;
        let mut rejections = 0u32;
        let mut non_finite = 0u32;
        let mut h = self.h.min(max_step);
        loop {
            let min = min_step(self.t);
            if h < min {
                return Err(StepError::StepTooSmall {
                    time: self.t,
                    step: h,
                    min,
                    rejections,
                    non_finite,
                });
            }
            // land on t_end exactly rather than leave a sliver
            let last = self.t + 1.01 * h >= t_end;
            let h_try = if last { t_end - self.t } else { h };
            let err = self.attempt(h_try, rhs);
            if err <= 1.0 {
                // Hairer's PI step: safe · ‖err_prev‖^β / ‖err‖^α, within [fac_min, fac_max]
                let fac11 = err.max(1e-300).powf(alpha);
                let mut fac = (SAFETY * self.err_old.powf(beta) / fac11).clamp(fac_min, fac_max);
                if rejections > 0 {
                    fac = fac.min(1.0);
                }
                self.err_old = err.max(1e-4);
                self.accept(h_try, last, t_end);
                self.h = h_try * fac;
                return Ok(());
            }
            self.stats.rejected += 1;
            rejections += 1;
            if err.is_infinite() {
                non_finite += 1;
            }
            if rejections >= MAX_CONSECUTIVE_REJECTIONS {
                return Err(StepError::TooManyRejections {
                    time: self.t,
                    step: h_try,
                    rejections,
                    non_finite,
                });
            }
            let fac = if err.is_finite() {
                (SAFETY * err.powf(-alpha)).max(fac_min)
            } else {
                fac_min
            };
            h = h_try * fac;
        }
    }

    /// One trial step of `h` from `(t, y)`: `y_new` and the stages, and the error norm (∞ when
    /// anything is not finite).
    fn attempt<F>(&mut self, h: f64, rhs: &mut F) -> f64
    where
        F: FnMut(f64, &[f64], &mut [f64]),
    {
        let n = self.y.len();
        let (c, last): (&[f64], usize) = match self.pair {
            Pair::Dopri5 => (&dopri5::C, 6),
            Pair::Dop853 => (&dop853::C, 12),
        };
        for (i, &c_i) in c.iter().enumerate().take(last + 1).skip(1) {
            let row: &[f64] = match self.pair {
                Pair::Dopri5 => &dopri5::A[i],
                Pair::Dop853 => &dop853::A[i],
            };
            let target = if i == last {
                &mut self.y_new
            } else {
                &mut self.stage
            };
            target.copy_from_slice(&self.y);
            for (j, &a) in row.iter().enumerate().take(i) {
                if a != 0.0 {
                    let ha = h * a;
                    for (s, kj) in target.iter_mut().zip(&self.k[j]) {
                        *s += ha * kj;
                    }
                }
            }
            let (_, rest) = self.k.split_at_mut(i);
            let x = if i == last { &self.y_new } else { &self.stage };
            rhs(self.t + c_i * h, x, &mut rest[0]);
        }
        self.stats.evaluations += last as u64;
        let Tolerance { rtol, atol } = self.tol;
        let sc = |m: usize| atol + rtol * self.y[m].abs().max(self.y_new[m].abs());
        let err = match self.pair {
            Pair::Dopri5 => {
                let e = (0..n).map(|m| {
                    let s: f64 = (0..7).map(|i| dopri5::E[i] * self.k[i][m]).sum();
                    h * s / sc(m)
                });
                rms(e, n)
            }
            Pair::Dop853 => {
                let (mut e5, mut e3) = (0.0, 0.0);
                for m in 0..n {
                    let (mut s5, mut s3) = (0.0, 0.0);
                    for ((e5i, e3i), k) in dop853::E5.iter().zip(&dop853::E3).zip(&self.k) {
                        s5 += e5i * k[m];
                        s3 += e3i * k[m];
                    }
                    let scm = sc(m);
                    e5 += (s5 / scm).powi(2);
                    e3 += (s3 / scm).powi(2);
                }
                if e5 == 0.0 && e3 == 0.0 {
                    0.0
                } else {
                    h.abs() * e5 / (n as f64 * (e5 + 0.01 * e3)).sqrt()
                }
            }
        };
        if err.is_nan() { f64::INFINITY } else { err }
    }

    /// Makes the trial step the current state.
    fn accept(&mut self, h: f64, last: bool, t_end: f64) {
        let fsal = match self.pair {
            Pair::Dopri5 => 6,
            Pair::Dop853 => 12,
        };
        self.t_old = self.t;
        self.h_old = h;
        std::mem::swap(&mut self.y_old, &mut self.y);
        std::mem::swap(&mut self.y, &mut self.y_new);
        // keep this step's stages for dense output; the new first stage is the FSAL one
        std::mem::swap(&mut self.k_old, &mut self.k);
        self.k[0].copy_from_slice(&self.k_old[fsal]);
        self.t = if last { t_end } else { self.t_old + h };
        self.dense_ready = false;
        self.stats.accepted += 1;
        if last {
            self.min_cut_step = self.min_cut_step.min(h);
        } else {
            self.stats.min_step = self.stats.min_step.min(h);
        }
        self.stats.max_step = self.stats.max_step.max(h);
    }

    /// Edits the current state in place (`edit` says whether it changed anything), e.g. a
    /// projection onto the set the exact solution stays in; the next step starts from the
    /// edited state, its first stage evaluated again (one evaluation, only after a change).
    pub fn edit_state<E, F>(&mut self, edit: E, rhs: &mut F)
    where
        E: FnOnce(&mut [f64]) -> bool,
        F: FnMut(f64, &[f64], &mut [f64]),
    {
        if edit(&mut self.y) {
            self.refresh(rhs);
        }
    }

    /// The current state, to edit in place when the edit needs what `rhs` borrows; after an
    /// edit, [`Self::refresh`] must follow before the next step (as [`Self::edit_state`] does).
    pub fn y_mut(&mut self) -> &mut [f64] {
        &mut self.y
    }

    /// Evaluates the rate at the current state anew, after [`Self::y_mut`] changed it.
    pub fn refresh<F>(&mut self, rhs: &mut F)
    where
        F: FnMut(f64, &[f64], &mut [f64]),
    {
        rhs(self.t, &self.y, &mut self.k[0]);
        self.stats.evaluations += 1;
    }

    /// The state at `t` in the last accepted step `[t_old, t]`, from the pair's dense output,
    /// into `out`. DOP853 evaluates `rhs` three times the first time per step.
    pub fn dense_at<F>(&mut self, t: f64, out: &mut [f64], rhs: &mut F)
    where
        F: FnMut(f64, &[f64], &mut [f64]),
    {
        if !self.dense_ready {
            self.build_dense(rhs);
        }
        let h = self.h_old;
        let x = if h > 0.0 { (t - self.t_old) / h } else { 1.0 };
        match self.pair {
            Pair::Dopri5 => {
                for (m, o) in out.iter_mut().enumerate() {
                    let q = |p: usize| self.dense[p][m];
                    // y_old + h (Q0 x + Q1 x² + Q2 x³ + Q3 x⁴)
                    *o = self.y_old[m] + h * x * (q(0) + x * (q(1) + x * (q(2) + x * q(3))));
                }
            }
            Pair::Dop853 => {
                let x1 = 1.0 - x;
                for (m, o) in out.iter_mut().enumerate() {
                    let f = |p: usize| self.dense[p][m];
                    let v = f(0)
                        + x1 * (f(1)
                            + x * (f(2) + x1 * (f(3) + x * (f(4) + x1 * (f(5) + x * f(6))))));
                    *o = self.y_old[m] + x * v;
                }
            }
        }
    }

    fn build_dense<F>(&mut self, rhs: &mut F)
    where
        F: FnMut(f64, &[f64], &mut [f64]),
    {
        let h = self.h_old;
        let n = self.y.len();
        match self.pair {
            Pair::Dopri5 => {
                for (p, row) in self.dense.iter_mut().take(4).enumerate() {
                    for (m, r) in row.iter_mut().enumerate() {
                        *r = (0..7).map(|i| self.k_old[i][m] * dopri5::P[i][p]).sum();
                    }
                }
            }
            Pair::Dop853 => {
                // three more stages at c = 0.1, 0.2, 7/9 from the step's 13
                for i in 13..16 {
                    self.stage.copy_from_slice(&self.y_old);
                    for (j, &a) in dop853::A[i].iter().enumerate().take(i) {
                        if a != 0.0 {
                            let ha = h * a;
                            for (s, kj) in self.stage.iter_mut().zip(&self.k_old[j]) {
                                *s += ha * kj;
                            }
                        }
                    }
                    let (_, rest) = self.k_old.split_at_mut(i);
                    rhs(self.t_old + dop853::C[i] * h, &self.stage, &mut rest[0]);
                }
                self.stats.evaluations += 3;
                for m in 0..n {
                    let dy = self.y[m] - self.y_old[m];
                    let (f_old, f_new) = (self.k_old[0][m], self.k_old[12][m]);
                    self.dense[0][m] = dy;
                    self.dense[1][m] = h * f_old - dy;
                    self.dense[2][m] = 2.0 * dy - h * (f_new + f_old);
                    for (p, d) in dop853::D.iter().enumerate() {
                        let s: f64 = (0..16).map(|i| d[i] * self.k_old[i][m]).sum();
                        self.dense[3 + p][m] = h * s;
                    }
                }
            }
        }
        self.dense_ready = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `ẋ = v, v̇ = −x` from `(1, 0)`: `x = cos t`.
    fn oscillator(_t: f64, y: &[f64], d: &mut [f64]) {
        d[0] = y[1];
        d[1] = -y[0];
    }

    /// Integrates the oscillator to `t = 10` with fixed steps `h` (tolerances so loose that
    /// every step is accepted, the step forced by `max_step`): the global error.
    fn fixed_step_error(pair: Pair, h: f64) -> f64 {
        let tol = Tolerance {
            rtol: 1e3,
            atol: 1e3,
        };
        let mut rhs = oscillator;
        let mut s = Embedded::new(pair, tol, 0.0, &[1.0, 0.0], h, &mut rhs);
        while s.t() < 10.0 - 1e-12 {
            s.h = h;
            s.step(10.0, h, &mut rhs).expect("step");
        }
        (s.y()[0] - 10f64.cos()).abs()
    }

    /// The observed order of each pair's solution, `log2(e(h) / e(h/2))`, is its published
    /// order (5 and 8) to within a third of an order (rounding is far below these errors).
    #[test]
    fn each_pair_has_its_published_order() {
        const ORDER_SLACK: f64 = 0.35;
        for (pair, h) in [(Pair::Dopri5, 0.1), (Pair::Dop853, 0.4)] {
            let (e1, e2) = (fixed_step_error(pair, h), fixed_step_error(pair, h / 2.0));
            let order = (e1 / e2).log2();
            assert!(
                (order - f64::from(pair.order())).abs() < ORDER_SLACK,
                "{pair}: errors {e1:.3e}, {e2:.3e}, observed order {order:.2}"
            );
        }
    }

    /// The dense output between steps has the interpolant's order (4 for Dormand–Prince, 7 for
    /// DOP853): its error at mid-step falls by about 2^(p+1) when the step halves (local error
    /// of the interpolant, the step's own error being of higher order).
    #[test]
    fn dense_output_has_its_order() {
        const ORDER_SLACK: f64 = 0.5;
        for (pair, h, p) in [(Pair::Dopri5, 0.2, 4.0), (Pair::Dop853, 0.8, 7.0)] {
            let err = |h: f64| {
                let tol = Tolerance {
                    rtol: 1e3,
                    atol: 1e3,
                };
                let mut rhs = oscillator;
                let mut s = Embedded::new(pair, tol, 0.0, &[1.0, 0.0], h, &mut rhs);
                s.h = h;
                s.step(10.0, h, &mut rhs).expect("step");
                let mut out = [0.0; 2];
                let tm = 0.37 * h;
                s.dense_at(tm, &mut out, &mut rhs);
                (out[0] - tm.cos()).abs().max((out[1] + tm.sin()).abs())
            };
            let (e1, e2) = (err(h), err(h / 2.0));
            let order = (e1 / e2).log2();
            assert!(
                (order - (p + 1.0)).abs() < ORDER_SLACK,
                "{pair}: interpolation errors {e1:.3e}, {e2:.3e}, observed local order {order:.2}"
            );
        }
    }

    /// With error control the global error on a Kepler orbit (eccentricity 0.5, one period)
    /// is proportional to the tolerance: 100× tighter gives at least 10× smaller errors, and
    /// it stays within a bounded multiple of `rtol`; tighter tolerances cost more evaluations.
    #[test]
    fn tolerance_is_met_on_a_kepler_orbit() {
        /// The tolerance bounds the error of each step; over an eccentric orbit the errors of
        /// 15-200 steps add up and the period error grows them along the orbit (measured:
        /// 15-220× rtol for Dormand–Prince, 6-45× for DOP853). The bound says the global
        /// error stays of the tolerance's order, not that it is below it.
        const GLOBAL_OVER_LOCAL: f64 = 1000.0;
        /// Tolerance proportionality: 100× tighter must give at least this much smaller.
        const MIN_GAIN_PER_100X: f64 = 10.0;
        let e = 0.5f64;
        let kepler = |_t: f64, y: &[f64], d: &mut [f64]| {
            let r3 = (y[0] * y[0] + y[1] * y[1]).powf(1.5);
            d[0] = y[2];
            d[1] = y[3];
            d[2] = -y[0] / r3;
            d[3] = -y[1] / r3;
        };
        let y0 = [1.0 - e, 0.0, 0.0, ((1.0 + e) / (1.0 - e)).sqrt()];
        let period = 2.0 * std::f64::consts::PI;
        for pair in [Pair::Dopri5, Pair::Dop853] {
            let mut last: Option<(f64, u64)> = None;
            for rtol in [1e-6, 1e-8, 1e-10] {
                let tol = Tolerance { rtol, atol: rtol };
                let mut rhs = kepler;
                let mut s = Embedded::new(pair, tol, 0.0, &y0, period, &mut rhs);
                while s.t() < period {
                    s.step(period, period, &mut rhs).expect("step");
                }
                let err = (0..4).map(|m| (s.y()[m] - y0[m]).abs()).fold(0.0, f64::max);
                let evals = s.stats().evaluations;
                assert!(
                    err < GLOBAL_OVER_LOCAL * rtol,
                    "{pair} at rtol {rtol:e}: error {err:.3e}"
                );
                if let Some((e_prev, n_prev)) = last {
                    assert!(
                        err * MIN_GAIN_PER_100X < e_prev,
                        "{pair} at rtol {rtol:e}: error {err:.3e} after {e_prev:.3e}"
                    );
                    assert!(
                        evals > n_prev,
                        "{pair}: {evals} evaluations at rtol {rtol:e}"
                    );
                }
                last = Some((err, evals));
            }
        }
    }

    /// A right-hand side with a jump (`ẏ = 1` for `y < 1`, `ẏ = 2` beyond) is crossed: the step
    /// shrinks there and grows again, with few rejections, and the solution `y(10) = 19` is
    /// met to the tolerance's order.
    #[test]
    fn a_switch_is_crossed_without_a_stall() {
        /// Rejections a crossing may cost: the step falls by ≥ 3× per rejection from ~1 s
        /// to the ~1e-8 s that passes the jump, so a few tens at most.
        const MAX_REJECTIONS: u64 = 40;
        /// The jump costs accuracy of the order of the tolerance, not more.
        const ERROR_OVER_TOL: f64 = 100.0;
        let mut rhs = |_t: f64, y: &[f64], d: &mut [f64]| d[0] = if y[0] < 1.0 { 1.0 } else { 2.0 };
        let tol = Tolerance {
            rtol: 1e-8,
            atol: 1e-8,
        };
        for pair in [Pair::Dopri5, Pair::Dop853] {
            let mut s = Embedded::new(pair, tol, 0.0, &[0.0], 10.0, &mut rhs);
            while s.t() < 10.0 {
                s.step(10.0, 10.0, &mut rhs).expect("no stall");
            }
            let st = s.stats();
            assert!(st.rejected <= MAX_REJECTIONS, "{pair}: {st:?}");
            let err = (s.y()[0] - 19.0).abs();
            assert!(
                err < ERROR_OVER_TOL * 19.0 * tol.rtol,
                "{pair}: error {err:.3e}, {st:?}"
            );
        }
    }

    /// A non-finite right-hand side stops with a clear error instead of looping.
    #[test]
    fn a_non_finite_rhs_stops() {
        let mut rhs =
            |t: f64, _y: &[f64], d: &mut [f64]| d[0] = if t > 1.0 { f64::NAN } else { 1.0 };
        let tol = Tolerance {
            rtol: 1e-6,
            atol: 1e-6,
        };
        let mut s = Embedded::new(Pair::Dopri5, tol, 0.0, &[0.0], 10.0, &mut rhs);
        let mut result = Ok(());
        for _ in 0..10_000 {
            result = s.step(10.0, 10.0, &mut rhs);
            if result.is_err() || s.t() >= 10.0 {
                break;
            }
        }
        let e = result.expect_err("stops");
        assert!(s.t() <= 1.0 + 1e-9 && s.t() > 0.5, "{e} at {}", s.t());
    }
}
