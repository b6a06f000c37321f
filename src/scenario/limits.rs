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
