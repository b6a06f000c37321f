//! The filter inside a law: [`Filtered`] puts the scenario's filter after a velocity-level law,
//! [`Guarded`] closes it with the dynamic adaptive layer ([`Kinematic`]) and counts what the
//! filter did, [`PaperKinematic`] is the paper's kinematic part as a velocity-level law.

use std::cell::RefCell;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::Vector2;

use super::qp::ActiveSet;
use super::{CbfConfig, Filter, HalfPlane, Outcome, SolveEvery, cbf_from, filtered_variable};
use crate::adaptation::Regressor;
use crate::control::{
    Body, Command, FormationLaw, Kinematic, KinematicLaw, LawState, LawView, RobotController,
    StateVar, Variant, Velocity,
};

thread_local! {
    /// The constraints of the evaluation in progress on this thread (grown once, reused).
    static SCRATCH: RefCell<Vec<HalfPlane>> = const { RefCell::new(Vec::new()) };
}

/// The paper's kinematic part as a velocity-level law: the desired velocity that its law
/// computes inside, `ż_d = −k_f g + ż_r` (11) for point masses and `(u_d, ω_d)` of (36)-(39)
/// for unicycles (read back from `ν_d = (u_d + b ω_d, u_d − b ω_d)`), with its potential's
/// gradient for the Lyapunov figures.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperKinematic(pub RobotController);

impl KinematicLaw for PaperKinematic {
    fn reads_neighbour_velocities(&self) -> bool {
        self.0.variant == Variant::WithNeighbourVelocity
    }

    fn velocity(&self, view: &LawView<'_>) -> Velocity {
        self.velocity_and_gradient(view).0
    }

    fn potential_gradient(&self, view: &LawView<'_>) -> Option<Vector2<f64>> {
        Some(paper_command(&self.0, view).grad)
    }

    fn velocity_and_gradient(&self, view: &LawView<'_>) -> (Velocity, Option<Vector2<f64>>) {
        let c = paper_command(&self.0, view);
        let v = match self.0.body {
            Body::PointMass => Velocity::Point(c.nu_d),
            Body::Unicycle { half_track: b } => Velocity::Unicycle {
                speed: 0.5 * (c.nu_d.x + c.nu_d.y),
                turn_rate: (c.nu_d.x - c.nu_d.y) / (2.0 * b),
            },
        };
        (v, Some(c.grad))
    }
}

fn paper_command(c: &RobotController, view: &LawView<'_>) -> Command {
    c.command(
        view.own,
        view.neighbours(),
        view.leader,
        view.field,
        view.theta_hat,
    )
}

/// A velocity-level law followed by a safety filter: what it asks for, made safe.
#[derive(Debug, Clone, PartialEq)]
pub struct Filtered<K> {
    /// The law.
    pub law: K,
    /// The robot type (unicycles filter their look-ahead point's velocity).
    pub body: Body,
    /// The CBF filter's parameters, `None`: no filter.
    pub cbf: Option<CbfConfig>,
    /// The outcome of the last control period's sample ([`Self::sample`]), for the first
    /// evaluation after it.
    sampled: Cache<SampleMemo>,
    /// With [`SolveEvery::ControlPeriod`]: the outcome of the last sample, for every
    /// evaluation until the next.
    held: Cache<SampleMemo>,
    /// The active set of the robot's last program, tried first in the next ([`cbf_from`]).
    guess: Cache<Guess>,
}

/// The robot's last [`ActiveSet`], kept between evaluations (which may run on different threads
/// of a pass). It only decides what the solver tries first, never the answer (kept in a
/// [`Cache`]).
#[derive(Debug)]
struct Guess(std::sync::atomic::AtomicU16);

impl Default for Guess {
    fn default() -> Self {
        Self(std::sync::atomic::AtomicU16::new(ActiveSet::NONE.to_bits()))
    }
}

impl Guess {
    fn get(&self) -> ActiveSet {
        ActiveSet::from_bits(self.0.load(Ordering::Relaxed))
    }

    fn set(&self, guess: ActiveSet) {
        self.0.store(guess.to_bits(), Ordering::Relaxed);
    }
}

/// What a law keeps between evaluations only to find its answers sooner, never to change them
/// (the sample's outcome, the last active set): a cache, not state, so clones start empty and
/// equality ignores it.
#[derive(Debug, Default)]
struct Cache<T>(T);

impl<T: Default> Clone for Cache<T> {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl<T> PartialEq for Cache<T> {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl<T> std::ops::Deref for Cache<T> {
    type Target = T;

    fn deref(&self) -> &T {
        &self.0
    }
}

/// What the filter reads at an evaluation beyond the robots' states and the time (which the
/// control pass compares with the sample's, [`LawView::at_sample`]): the robot, its heading
/// vector as the plant hands it, and the velocity the filter works on (a law's own state may
/// have moved it since the sample), all to the bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct MemoKey([u64; 5]);

impl MemoKey {
    fn of(view: &LawView<'_>, v_d: Vector2<f64>) -> Self {
        let facing = view.own.facing;
        Self([
            view.index as u64,
            facing.x.to_bits(),
            facing.y.to_bits(),
            v_d.x.to_bits(),
            v_d.y.to_bits(),
        ])
    }
}

/// The filter's [`Outcome`] at a control period's sample, kept for the evaluation that follows
/// it: every plant evaluates the laws at the sample's state right after updating the sampled
/// state (the ideal plant's first RK4 stage, or an error-controlled pair's first stage, at
/// `t_k`; the physics and kinematic plants' commands of the period), so the counters' evaluation
/// and that one are the same, and the second is the first's outcome, to the bit.
///
/// Taken by the first evaluation after the sample whatever it is, and used only when that
/// evaluation's [`MemoKey`] is the sample's and the control pass says every robot's state is
/// the sample's, to the bit ([`LawView::at_sample`]): an evaluation at any other time or state
/// (a plant of one's own that perturbs another robot first, say) computes its own, so the
/// reuse is exact by construction. Kept in a [`Cache`].
#[derive(Debug, Default)]
struct SampleMemo {
    kept: Mutex<Option<(MemoKey, Outcome)>>,
    /// Whether `kept` holds an outcome: most evaluations (an RK4 step's later stages) find
    /// none, and learn it without taking the lock.
    full: AtomicBool,
}

impl SampleMemo {
    fn lock(&self) -> std::sync::MutexGuard<'_, Option<(MemoKey, Outcome)>> {
        self.kept
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn put(&self, key: MemoKey, outcome: Outcome) {
        *self.lock() = Some((key, outcome));
        self.full.store(true, Ordering::Release);
    }

    /// The outcome kept, whatever its key, left in place.
    fn peek(&self) -> Option<Outcome> {
        if !self.full.load(Ordering::Acquire) {
            return None;
        }
        self.lock().map(|(_, o)| o)
    }

    fn take(&self, key: MemoKey) -> Option<Outcome> {
        if !self.full.load(Ordering::Acquire) {
            return None;
        }
        let kept = self.lock().take();
        self.full.store(false, Ordering::Release);
        let kept = kept?;
        (kept.0 == key).then_some(kept.1)
    }
}

impl<K> Filtered<K> {
    /// `law` on `body`, filtered by `cbf` (`None`: not filtered).
    pub fn new(law: K, body: Body, cbf: Option<CbfConfig>) -> Self {
        Self {
            law,
            body,
            cbf,
            sampled: Cache::default(),
            held: Cache::default(),
            guess: Cache::default(),
        }
    }
}

impl<K: KinematicLaw> Filtered<K> {
    /// The filter's [`Outcome`] at this view.
    pub fn outcome(&self, view: &LawView<'_>) -> Option<Outcome> {
        let cfg = self.cbf.as_ref()?;
        let v_d = self.filtered_variable(cfg, view, self.law.velocity(view));
        Some(self.solve(cfg, view, v_d))
    }

    /// [`Self::outcome`] at a control period's sample, kept for the evaluation that follows
    /// (see [`SampleMemo`]).
    fn sample(&self, view: &LawView<'_>) -> Option<Outcome> {
        let cfg = self.cbf.as_ref()?;
        let v_d = self.filtered_variable(cfg, view, self.law.velocity(view));
        let o = self.solve(cfg, view, v_d);
        // held for the period, or kept for the evaluation at the sample
        let memo = match cfg.solve_every {
            SolveEvery::ControlPeriod => &self.held,
            SolveEvery::Evaluation => &self.sampled,
        };
        memo.put(MemoKey::of(view, v_d), o);
        Some(o)
    }

    /// The filter at this view for `v_d`, from the robot's last active set.
    fn solve(&self, cfg: &CbfConfig, view: &LawView<'_>, v_d: Vector2<f64>) -> Outcome {
        self.solve_for(cfg, view, v_d, |o| o)
    }

    /// [`Self::solve`], handing back `pick` of the outcome: only that leaves the thread-local
    /// access (copying the whole outcome out of it stalled on every solve, a load across the
    /// fields' separate stores).
    #[inline(always)]
    fn solve_for<R>(
        &self,
        cfg: &CbfConfig,
        view: &LawView<'_>,
        v_d: Vector2<f64>,
        pick: impl FnOnce(Outcome) -> R,
    ) -> R {
        let mut guess = self.guess.get();
        let r =
            SCRATCH.with_borrow_mut(|s| pick(cbf_from(cfg, self.body, view, v_d, s, &mut guess)));
        self.guess.set(guess);
        r
    }

    fn filtered_variable(&self, cfg: &CbfConfig, view: &LawView<'_>, v: Velocity) -> Vector2<f64> {
        filtered_variable(self.body, view.own.facing, cfg.look_ahead, v)
    }

    /// The filter's velocity for the law's velocity `v` at this view: the sample's when this
    /// is the evaluation at the sample (see [`SampleMemo`]).
    fn filter(&self, cfg: &CbfConfig, view: &LawView<'_>, v: Velocity) -> Vector2<f64> {
        if cfg.solve_every == SolveEvery::ControlPeriod
            && let Some(o) = self.held.peek()
        {
            return o.velocity;
        }
        let v_d = super::right_hand(cfg, view, self.filtered_variable(cfg, view, v));
        let kept = self.sampled.take(MemoKey::of(view, v_d));
        match kept.filter(|_| view.at_sample()) {
            Some(o) => o.velocity,
            None => self.solve_for(cfg, view, v_d, |o| o.velocity),
        }
    }
}

impl<K: KinematicLaw> KinematicLaw for Filtered<K> {
    fn reads_neighbour_velocities(&self) -> bool {
        self.law.reads_neighbour_velocities()
    }

    fn sensing_radius(&self) -> f64 {
        let own = self.cbf.map_or(0.0, |c| c.sensing_radius);
        self.law.sensing_radius().max(own)
    }

    fn is_function_of_view(&self) -> bool {
        self.law.is_function_of_view()
    }

    fn velocity(&self, view: &LawView<'_>) -> Velocity {
        let v = self.law.velocity(view);
        match &self.cbf {
            Some(cfg) => Velocity::Point(self.filter(cfg, view, v)),
            None => v,
        }
    }

    fn potential_gradient(&self, view: &LawView<'_>) -> Option<Vector2<f64>> {
        self.law.potential_gradient(view)
    }

    fn velocity_and_gradient(&self, view: &LawView<'_>) -> (Velocity, Option<Vector2<f64>>) {
        let (v, grad) = self.law.velocity_and_gradient(view);
        match &self.cbf {
            Some(cfg) => (Velocity::Point(self.filter(cfg, view, v)), grad),
            None => (v, grad),
        }
    }
}

/// Names of the sampled state a [`Guarded`] law keeps with the CBF filter on (per robot,
/// updated once per control period): control periods at whose start the filter changed the
/// velocity, those at which its program was infeasible, the smallest `h` it saw (m²), and the
/// control periods evaluated.
pub const COUNTERS: [&str; 4] = [
    "cbf_active_steps",
    "cbf_infeasible",
    "cbf_h_min",
    "cbf_periods",
];

/// A velocity-level law through the scenario's safety filter and the [`Kinematic`] adapter's
/// dynamic adaptive layer: the whole pipeline of the module doc of [`crate::safety`] for one
/// robot.
///
/// ```
/// use flotilla::control::{KinematicLaw, LawView, Velocity};
/// use flotilla::safety::Guarded;
/// use flotilla::sim::{self, PlantKind, RunOptions};
///
/// /// Every robot heads for the origin.
/// struct Home;
/// impl KinematicLaw for Home {
///     fn velocity(&self, view: &LawView<'_>) -> Velocity {
///         Velocity::Point(-0.2 * view.own.position)
///     }
/// }
///
/// let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/assets/scenarios/holonomic_square.toml"))?
///     + "\n[safety]\nfilter = \"cbf\"\nsafety_distance_m = 0.35\n";
/// let path = std::path::Path::new("square_cbf.toml");
/// let model = flotilla::scenario::parse(&text, path, flotilla::Overrides {
///     duration_secs: Some(10.0), ..Default::default() })?;
/// let laws: Vec<_> = (0..model.len()).map(|i| model.guarded(Home, i)).collect();
/// let r = sim::run_with_laws(&model, &laws, PlantKind::Ideal, &mut [], RunOptions::default());
/// let s = r.metrics.safety.expect("a [safety] section reports");
/// assert!(s.cbf_active_steps.expect("cbf") > 0);
/// // the four robots start 0.41 m or more apart; all head for one point, and every pair
/// // stays D = 0.35 m apart (to the dynamic layer's lag)
/// assert!(r.metrics.every_step.min_center_distance > 0.34);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Guarded<K> {
    /// The filtered law and its dynamic layer.
    pub inner: Kinematic<Filtered<K>>,
}

impl<K: KinematicLaw> Guarded<K> {
    /// `law` on `body` with gain `K_D`, filtered by `filter`.
    pub fn new(law: K, body: Body, k_d: f64, filter: Filter) -> Self {
        let cbf = match filter {
            Filter::None => None,
            Filter::Cbf(c) => Some(c),
        };
        let mut inner = Kinematic::new(Filtered::new(law, body, cbf), body, k_d);
        if let Some(c) = cbf {
            inner.look_ahead = c.look_ahead;
        }
        Self { inner }
    }
}

impl<K: KinematicLaw> FormationLaw for Guarded<K> {
    fn reads_neighbour_velocities(&self) -> bool {
        self.inner.reads_neighbour_velocities()
    }

    fn sensing_radius(&self) -> f64 {
        self.inner.sensing_radius()
    }

    fn is_function_of_view(&self) -> bool {
        self.inner.is_function_of_view()
    }

    fn state(&self) -> LawState {
        let mut s = match self.inner.body {
            Body::PointMass => LawState::default(),
            Body::Unicycle { .. } => self.inner.state(),
        };
        if self.inner.law.cbf.is_some() {
            s.sampled = vec![
                StateVar::new(COUNTERS[0], 0.0),
                StateVar::new(COUNTERS[1], 0.0),
                StateVar::new(COUNTERS[2], f64::INFINITY),
                StateVar::new(COUNTERS[3], 0.0),
            ];
        }
        s
    }

    fn init_state(&self, view: &LawView<'_>, state: &mut [f64]) {
        if let Body::Unicycle { .. } = self.inner.body {
            self.inner.init_state(view, state)
        }
    }

    fn command(&self, view: &LawView<'_>, state_rate: &mut [f64]) -> Command {
        let Body::PointMass = self.inner.body else {
            return self.inner.command(view, state_rate);
        };
        // point masses: ż_d the filtered velocity, s = ż − ż_d (9), τ = Y θ̂ − K_D s (13) with
        // Y = z̈_r for leaders and 0 for followers, as Section 3.2 (23): the filter's output
        // has no analytic rate, and its dirty derivative made θ̂ drift to M_θ in deadlocks
        let (v, grad) = self.inner.law.velocity_and_gradient(view);
        let z_d_dot = match v {
            Velocity::Point(p) => p,
            Velocity::Unicycle { speed, .. } => speed * view.own.facing,
        };
        let mut y = Regressor::zeros();
        if let Some(r) = view.leader {
            y.set_column(0, &r.accel);
        }
        let s = view.own.velocity - z_d_dot;
        Command {
            force: y * view.theta_hat - self.inner.k_d * s,
            regressor: y,
            s,
            nu_d: z_d_dot,
            grad: grad.unwrap_or(Vector2::repeat(f64::NAN)),
        }
    }

    fn update_sampled(&self, view: &LawView<'_>, sampled: &mut [f64]) {
        if let Some(o) = self.inner.law.sample(view) {
            sampled[0] += f64::from(u8::from(o.active));
            sampled[1] += f64::from(u8::from(o.infeasible));
            sampled[2] = sampled[2].min(o.h_min);
            sampled[3] += 1.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::adaptation::{AdaptiveLaw, Theta};
    use crate::control::{LocalField, OwnView, SensedEntry, SensedId};
    use crate::safety::ClassK;

    /// Asks for 1 m/s along +x.
    struct Ahead;

    impl KinematicLaw for Ahead {
        fn velocity(&self, _: &LawView<'_>) -> Velocity {
            Velocity::Point(Vector2::new(1.0, 0.0))
        }
    }

    fn ahead(rel: Vector2<f64>) -> SensedEntry {
        SensedEntry {
            id: SensedId::Robot(1),
            neighbour: false,
            relative_position: rel,
            distance: rel.norm() - 0.25,
            normal: rel.normalize(),
            velocity: Vector2::zeros(),
        }
    }

    /// The filter's outcome kept at a sample serves the evaluation at the sample's view, and
    /// an evaluation elsewhere (the robot moved, and so did what it senses) gets its own: both
    /// are what a law that never sampled computes.
    #[test]
    fn a_samples_outcome_serves_only_the_evaluation_at_the_sample() {
        let cfg = CbfConfig {
            gamma: 1.0,
            class_k: ClassK::Linear,
            safety_distance: 0.25,
            obstacle_distance: 0.125,
            max_speed: 1.0,
            sensing_radius: 1.0,
            look_ahead: 0.05,
            solve_every: SolveEvery::Evaluation,
            right_hand: 0.0,
        };
        let guarded = || Guarded::new(Ahead, Body::PointMass, 10.0, Filter::Cbf(cfg));
        let (field, theta) = (LocalField::default(), Theta::zeros());
        let adapt = AdaptiveLaw::paper(Vector3::repeat(1.0), 50.0);
        let here = OwnView::default();
        let there = OwnView {
            position: Vector2::new(0.04, 0.0),
            ..OwnView::default()
        };
        let (near, nearer) = (
            [ahead(Vector2::new(-0.3, 0.0))],
            [ahead(Vector2::new(-0.26, 0.0))],
        );
        let at = |own, sensed| {
            LawView::new(0, 0.0, own, &[], None, &field, &theta, &adapt).with_sensed(sensed)
        };
        let (a, b) = (at(&here, &near), at(&there, &nearer));
        let fresh = |v: &LawView<'_>| guarded().command(v, &mut []).nu_d;
        assert_ne!(
            fresh(&a),
            fresh(&b),
            "the two views must filter differently"
        );
        for (next, label) in [(&a, "at the sample"), (&b, "elsewhere")] {
            let law = guarded();
            let mut counters = [0.0, 0.0, f64::INFINITY, 0.0];
            law.update_sampled(&a, &mut counters);
            assert_eq!(counters, [1.0, 0.0, 0.3 * 0.3 - 0.25 * 0.25, 1.0]);
            assert_eq!(law.command(next, &mut []).nu_d, fresh(next), "{label}");
        }
    }
}
