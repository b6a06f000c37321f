//! The limits every scenario is held to, the same for explicit `[[robots]]` and a generated
//! `[formation]`: what is refused before anything is allocated, and when a run counts as
//! diverged. Each is far beyond any scenario that makes sense, and well inside what a machine
//! of a few GiB can hold.

/// Largest scenario file read, bytes. Parsing costs about 95× the file in memory, so 8 MiB
/// stays under 1 GiB; 100,000 explicit robots take about 6 MiB.
pub const MAX_FILE_BYTES: u64 = 8 * 1024 * 1024;
/// Largest magnitude of any number in a scenario. Nothing in these dynamics is sensible beyond
/// it (masses, gains, lengths, times), and it keeps every product of two of them finite.
pub const MAX_MAGNITUDE: f64 = 1e12;
/// Most robots in a scenario (each costs a few hundred bytes per evaluation).
pub const MAX_ROBOTS: usize = 100_000;
/// Most robot-steps of a run (robots × steps, for each of the scenario's steps): about 6 h at
/// 0.2 µs per robot-step, the physics plant's cost at 1,000 robots. The step count alone
/// ([`super::MAX_STEPS`]) let `swarm_1000` at `physics.dt_secs = 1e-9` for 1 s through: days.
pub const MAX_ROBOT_STEPS: f64 = 1e11;
/// Most edges in the communication graph, checked before a complete graph is built (about
/// 140 bytes each, so 280 MB at the limit; a complete graph of 2,000 robots has 2.0 M).
pub const MAX_EDGES: usize = 2_000_000;
/// Most obstacle-robot pairs (every robot evaluates every obstacle's field at every step).
pub const MAX_OBSTACLE_PAIRS: usize = 10_000_000;
/// Most pairs of robots within `avoidance.robot_cutoff_m` of each other at the start (each
/// pair is evaluated at every step, as an obstacle-robot pair is): a cutoff of 10¹² m with
/// 100,000 robots made one kinematic step run for more than 300 s.
pub const MAX_CLOSE_PAIRS: usize = 10_000_000;
/// Most pairs of robots within `safety.sensing_radius_m` of each other (between their shapes)
/// at the start, with the CBF filter on: each such pair is a constraint of both robots'
/// programs at every evaluation of the laws, and a robot that senses more than
/// [`crate::safety::qp::SHORT_WAY_MAX`] others solves its program by the whole enumeration,
/// so the cost per pair grows with the radius too. Measured on `swarm_1000` (0.1 s on the
/// ideal plant, 250 evaluations, CPU time): 8,448 pairs at the default 1 m, 0.58 s; 18,728
/// at 1.5 m, 3.3 s; 31,812 at 2 m, 9.1 s; 62,754 at 3 m, 34 s; 145,843 at 5 m, 107 s;
/// 377,948 at 10 m, 335 s. At the limit an evaluation takes up to about 0.3 s, a 30-s run of
/// `swarm_1000` some hours (as [`MAX_ROBOT_STEPS`] allows); beyond it, days.
pub const MAX_SENSED_PAIRS: usize = 100_000;
/// Smallest `safety.look_ahead_m` of a unicycle, as a fraction of its half-track `b`. The
/// filter works on the velocity `v = u h + ℓ ω n` of the point `ℓ` ahead of the axle and hands
/// back `ω = nᵀv / ℓ`: the rounding of `v` (`ε |v|`, `ε = 2.2·10⁻¹⁶`) becomes `ε |v| / ℓ` in
/// the turn rate, and `ε (b/ℓ)` of the speed in the wheels (`v_R − v_L = 2bω`). At `ℓ = 10⁻⁶ b`
/// that is `2·10⁻¹⁰` of the speed, below every tolerance of the crate. Measured on
/// `paper_circle` (`b` = 0.1 m, so `ℓ ≥ 10⁻⁷` m) with the filter at `D` = 0.295 m, 30 s, all
/// three plants: the final tracking error agrees with `ℓ` = 0.05 m's to 2·10⁻¹⁰ m down to
/// `ℓ` = 10⁻⁹ m and to 2·10⁻⁷ m at 10⁻¹² m (the filter only shortens `hᵀv` for a unicycle,
/// whose constraints all have normals along `h`, so away from the speed bound `ℓ` cancels but
/// for the rounding); at
/// `ℓ` = 10⁻⁵⁰ m the rounding of a 1-cm/s speed asked for 10³² m/s and the run diverged at
/// the first step.
pub const MIN_LOOK_AHEAD_FRACTION: f64 = 1e-6;
/// Smallest robot mass, kg: below it no force in range moves the robot sensibly.
pub const MIN_MASS_KG: f64 = 1e-6;
/// A robot faster than this has diverged, m/s. Rapier caps a body's speed at 400 m/s, so a
/// physics body at the cap would otherwise look like a completed run.
pub const MAX_SPEED_MPS: f64 = 300.0;
/// A robot farther than this from the origin has diverged, m.
pub const MAX_POSITION_M: f64 = 1e6;
/// `--threads` may ask for at most this many threads per core.
pub const MAX_THREADS_PER_CORE: usize = 4;
/// How deep two collision shapes may overlap at the start, as a fraction of the smaller
/// shape's [`crate::shape::ShapeKind::inner_radius`] (robot against robot, and robot against
/// obstacle). Rapier resolves a start this deep in a step or two, but a start of discs packed a
/// few centimetres apart (a 1-cm lattice of 0.125-m discs) gives every robot dozens of deep
/// contacts: one 2-ms physics step then took 4 s with 250 robots, 65 s with 500 and 428 s with
/// 2.15 GB with 1,000. The ideal plant treats robots as points, but the scenario describes
/// bodies, and is refused on both plants alike.
pub const MAX_START_OVERLAP: f64 = 0.1;

/// Why `duration / dt` steps of `robots` robots are too many to run ([`super::MAX_STEPS`],
/// [`MAX_ROBOT_STEPS`]), or `None`.
pub fn step_budget(duration: f64, dt: f64, robots: usize) -> Option<String> {
    let steps = duration / dt;
    if steps > super::MAX_STEPS {
        return Some(format!(
            "gives {steps:.3e} steps for {duration} s; at most {:e} steps are accepted",
            super::MAX_STEPS
        ));
    }
    let robot_steps = robots.max(1) as f64 * steps;
    (robot_steps > MAX_ROBOT_STEPS).then(|| {
        format!(
            "gives {robot_steps:.3e} robot-steps ({robots} robots × {steps:.3e} steps for {duration} s); at most {:e} robot-steps are accepted (limits::MAX_ROBOT_STEPS, about 6 h of the physics plant)",
            MAX_ROBOT_STEPS
        )
    })
}
