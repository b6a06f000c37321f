//! The paper's Lyapunov functions, evaluated on a run's output samples: (17) for point masses
//! (Section 3) and (46) for unicycles (Section 4).
//!
//! **Point masses**, (17): `2V = Σ_i (s_iᵀ M_i s_i + θ̃_iᵀ Γ⁻¹ θ̃_i) + 2α J(z)`, with
//! `M_i = m_i I₂`.
//!
//! **Unicycles**, (46):
//!
//! ```text
//! V = Σ_i ½ (s_iᵀ M_R s_i + θ̃_iᵀ Γ⁻¹ θ̃_i) + α J(z)
//!   + α Σ_{leaders} (1 − cos(ψ_ri − ψ_i) + (k_r/2) ē_ri²)
//!   + α Σ_{followers} ½ e_ψf,i²
//! ```
//!
//! with `M_R = [[m11, m12], [m12, m11]]` built from the robot's true `θ* = (m11, m12, c)`,
//! `ē_ri = (p_ri − p_i)·n_i` (the lateral error of the pinned (37), spec erratum 3) and
//! `e_ψf = sin(ψ_i − ψ_f)`, `ψ_f = atan2(−g_y, −g_x)`, taken as 0 where
//! `|g| <` [`FOLLOWER_TURN_DEADBAND`] (spec erratum 4).
//!
//! In both, `J(z) = Σ_i J_i + Σ_{leaders} J_ri` with `J_i = Σ_{j∈N_i} J_ij(p_i − p_j)`, so each
//! undirected edge counts twice (spec erratum 5), and `J_ri = |p_i − p_ri|²` (erratum 9). `J`
//! is the formation potential only: the obstacle and non-neighbour repulsion fields the
//! controllers also sense are not part of it.
//!
//! `V` is only as low as `J` allows: the paper's soft potential has a positive minimum
//! `(a/2)(d² + c)` at `|z| = d`, so with it `V` never reaches 0; the Definition-1 barrier
//! potential has minimum 0, and then `V = 0` exactly at a perfect equilibrium.
//!
//! | code name   | symbol            | meaning / unit                                        |
//! |-------------|-------------------|-------------------------------------------------------|
//! | `alpha`     | `α`               | weight of the potential terms (the theorems' small α) |
//! | `s`         | `s_i`             | `Command::s`: `ż − ż_d` (m/s) or `ν − ν_d` (m/s)      |
//! | `m_r`       | `M_i`, `M_R`      | `m I₂` (kg), or `[[m11, m12], [m12, m11]]` (kg)       |
//! | `theta_err` | `θ̃_i = θ̂_i − θ*_i` | only the slots the model uses (1 or 3)               |
//! | `gamma`     | `Γ`               | diagonal, `AdaptiveLaw::gamma`                        |
//! | `j`         | `J(z)`            | formation potential, m²/s² (paper potential)          |
//! | `e_bar`     | `ē_ri`            | lateral tracking error, m                             |
//! | `k_r`       | `k_r`             | rad/m²                                                |
//! | `e_psi_f`   | `e_ψf`            | follower heading error, dimensionless                 |

use nalgebra::{Matrix2, Vector2};

use crate::adaptation::Theta;
use crate::control::FOLLOWER_TURN_DEADBAND;
use crate::potential;
use crate::reference::perp;
use crate::scenario::{Model, RobotKind};
use crate::sim::Snapshot;

/// Number of estimate slots a model uses.
fn used_slots(model: &Model) -> usize {
    model.kind().n_params()
}

/// `θ̃ᵀ Γ⁻¹ θ̃` over the used slots.
fn estimate_term(model: &Model, theta_hat: &Theta, theta_star: &Theta) -> f64 {
    (0..used_slots(model))
        .map(|k| {
            let e = theta_hat[k] - theta_star[k];
            e * e / model.adaptation().gamma[k]
        })
        .sum()
}

/// `J(z)`: the formation potential, each edge counted twice, plus the leaders' tracking terms.
pub fn formation_potential(model: &Model, s: &Snapshot<'_>) -> f64 {
    let edges: f64 = model
        .graph()
        .edges()
        .iter()
        .zip(model.edge_potentials())
        .map(|(e, pot)| 2.0 * pot.value(s.robots[e.i].position - s.robots[e.j].position))
        .sum();
    let tracking: f64 = model
        .leader_robots()
        .iter()
        .zip(s.leaders)
        .map(|(&i, r)| potential::tracking(s.robots[i].position - r.position).value)
        .sum();
    edges + tracking
}

/// `V` of the sample `s`: (17) for point masses, (46) for unicycles, with weight `alpha` (`α`)
/// on the potential terms. Non-negative whenever the pair potentials are (both of the crate's
/// are).
pub fn lyapunov(model: &Model, s: &Snapshot<'_>, alpha: f64) -> f64 {
    let mut v = alpha * formation_potential(model, s);
    for (i, rm) in model.robots().iter().enumerate() {
        let th_star = rm.theta_star();
        let si = s.commands[i].s;
        let m_r = match model.kind() {
            RobotKind::PointMass => Matrix2::identity() * rm.mass(),
            RobotKind::Unicycle => Matrix2::new(th_star.x, th_star.y, th_star.y, th_star.x),
        };
        v += 0.5 * (si.dot(&(m_r * si)) + estimate_term(model, &s.theta_hat[i], &th_star));
    }
    if model.kind() == RobotKind::Unicycle {
        for (i, r) in s.robots.iter().enumerate() {
            let n_i = perp(Vector2::new(r.heading.cos(), r.heading.sin()));
            match model.leader_of()[i] {
                Some(k) => {
                    let l = &s.leaders[k];
                    let e_bar = (l.position - r.position).dot(&n_i);
                    let k_r = model.controllers()[i].gains.k_r;
                    v += alpha * (1.0 - (l.heading - r.heading).cos() + 0.5 * k_r * e_bar * e_bar);
                }
                None => {
                    let g = s.commands[i].grad;
                    let e_psi_f = if g.norm() < FOLLOWER_TURN_DEADBAND {
                        0.0
                    } else {
                        (r.heading - (-g.y).atan2(-g.x)).sin()
                    };
                    v += alpha * 0.5 * e_psi_f * e_psi_f;
                }
            }
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Command;
    use crate::plant::RobotState;
    use crate::recording::MemoryObserver;
    use crate::sim::{self, Controllers, PlantKind, RunOptions};
    use crate::{Overrides, scenario};
    use proptest::prelude::*;
    use std::path::Path;

    fn asset(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets/scenarios")
            .join(name)
    }

    fn load(name: &str, duration: f64) -> Model {
        scenario::load(
            &asset(name),
            Overrides {
                duration_secs: Some(duration),
                dt_secs: Some(0.01),
                dt_is_physics: false,
                ..Default::default()
            },
        )
        .expect("asset scenario loads")
    }

    /// V of the state `robots`, `theta` at `t`, with the commands the controllers give there.
    fn v_at(model: &Model, t: f64, robots: &[RobotState], theta: &[Theta], alpha: f64) -> f64 {
        let n = model.len();
        let mut ctrl = Controllers::new(model);
        let mut cmds = vec![Command::default(); n];
        let mut rates = vec![Theta::zeros(); n];
        ctrl.evaluate(t, robots, theta, &mut cmds, &mut rates);
        let snap = Snapshot {
            t,
            index: 0,
            robots,
            theta_hat: theta,
            leaders: ctrl.leaders(),
            commands: &cmds,
            plant: Default::default(),
            law: Default::default(),
        };
        lyapunov(model, &snap, alpha)
    }

    /// A resting reference, a barrier potential (minimum 0 at `d`), robots exactly at their
    /// places and at rest, estimates exact.
    const EQUILIBRIUM_POINT_MASSES: &str = r#"
        [simulation]
        duration_secs = 1.0
        dt_secs = 0.01
        output_every_secs = 0.1
        [robot]
        kind = "point_mass"
        mass_kg = 10.0
        [[robots]]
        pose = [1.0, 0.0]
        [[robots]]
        pose = [1.0, -0.5]
        [[robots]]
        pose = [1.5, -0.5]
        [graph]
        kind = "path"
        spacing_m = 0.5
        [potential]
        kind = "barrier"
        gain = 1.0
        [controller]
        variant = "without_neighbour_velocity"
        k_d = 100.0
        k_f = 1.0
        [adaptation]
        gamma = 20.0
        bound = 50.0
        theta_hat0 = [10.0]
        [reference]
        kind = "unicycle"
        start = [1.0, 0.0, 1.5707963267948966]
        segments = [{ speed_mps = 0.0, turn_rate_radps = 0.0 }]
        [[leaders]]
        robot = 0
        [[leaders]]
        robot = 1
        offset_m = [0.0, 0.5]
    "#;

    #[test]
    fn point_mass_v_is_zero_at_a_perfect_equilibrium() {
        let m = scenario::parse(
            EQUILIBRIUM_POINT_MASSES,
            Path::new("eq.toml"),
            Overrides::default(),
        )
        .expect("valid");
        // leaders where the reference says (δ = (0, 0.5) at heading π/2 puts leader 2 at
        // (0.5, 0)), robot 2 on the same line 0.5 m beyond robot 1
        let r0 = m.leaders().sample(0, 0.0).position;
        let r1 = m.leaders().sample(1, 0.0).position;
        let p2 = r1 + (r1 - r0); // 1 m from robot 0, which is no neighbour
        let robots: Vec<RobotState> = [r0, r1, p2]
            .iter()
            .map(|&p| RobotState {
                position: p,
                ..RobotState::default()
            })
            .collect();
        let theta: Vec<Theta> = m.robots().iter().map(|r| r.theta_star()).collect();
        let v = v_at(&m, 0.0, &robots, &theta, 1.0);
        assert!(v.abs() < 1e-20, "V = {v}");
        // any disturbance makes it positive
        let mut moved = robots.clone();
        moved[2].nu.x = 0.1;
        assert!(v_at(&m, 0.0, &moved, &theta, 1.0) > 1e-3);
        let mut wrong = theta.clone();
        wrong[1].x += 1.0;
        let dv = v_at(&m, 0.0, &robots, &wrong, 1.0);
        assert!((dv - 0.5 / 20.0).abs() < 1e-12, "{dv}");
    }

    #[test]
    fn unicycle_v_is_zero_at_a_perfect_equilibrium() {
        let text = EQUILIBRIUM_POINT_MASSES
            .replace(
                "kind = \"point_mass\"\n        mass_kg = 10.0",
                "kind = \"unicycle\"\n        mass_kg = 45.76\n        yaw_inertia_com_kgm2 = 0.368\n        com_offset_m = 0.0347\n        half_track_m = 0.1",
            )
            .replace("pose = [1.0, 0.0]", "pose = [1.0, 0.0, 0.0]")
            .replace("pose = [1.0, -0.5]", "pose = [1.0, -0.5, 0.0]")
            .replace("pose = [1.5, -0.5]", "pose = [1.5, -0.5, 0.0]")
            .replace("k_f = 1.0", "k_f = 1.0\n        k_w = 0.1\n        k_r = 100.0")
            .replace("theta_hat0 = [10.0]", "theta_hat0 = [10.0, 0.0, 0.0]");
        let m = scenario::parse(&text, Path::new("eq.toml"), Overrides::default()).expect("valid");
        assert_eq!(m.kind(), RobotKind::Unicycle);
        let l0 = m.leaders().sample(0, 0.0);
        let l1 = m.leaders().sample(1, 0.0);
        let p2 = l1.position + (l1.position - l0.position);
        let pose = |p: Vector2<f64>, psi: f64| RobotState {
            position: p,
            heading: psi,
            nu: Vector2::zeros(),
        };
        // leaders aligned with their virtual leaders; the follower has g = 0 (any heading)
        let robots = vec![
            pose(l0.position, l0.heading),
            pose(l1.position, l1.heading),
            pose(p2, 0.3),
        ];
        let theta: Vec<Theta> = m.robots().iter().map(|r| r.theta_star()).collect();
        let v = v_at(&m, 0.0, &robots, &theta, 1.0);
        assert!(v.abs() < 1e-20, "V = {v}");
        // a leader turned by 0.2 rad adds α(1 − cos 0.2), plus what the law's s becomes
        let mut turned = robots.clone();
        turned[0].heading += 0.2;
        assert!(v_at(&m, 0.0, &turned, &theta, 1.0) >= 1.0 - 0.2f64.cos() - 1e-12);
    }

    fn arb_state(n: usize, unicycle: bool) -> impl Strategy<Value = (Vec<RobotState>, Vec<Theta>)> {
        (
            prop::collection::vec(prop::array::uniform5(-2.0f64..2.0), n),
            prop::collection::vec(prop::array::uniform3(-30.0f64..30.0), n),
        )
            .prop_map(move |(st, th)| {
                let robots = st
                    .iter()
                    .map(|a| RobotState {
                        position: Vector2::new(a[0], a[1]),
                        heading: if unicycle { 3.0 * a[2] } else { 0.0 },
                        nu: Vector2::new(a[3], a[4]),
                    })
                    .collect();
                let theta = th
                    .iter()
                    .map(|a| {
                        if unicycle {
                            Theta::from(*a)
                        } else {
                            Theta::new(a[0], 0.0, 0.0)
                        }
                    })
                    .collect();
                (robots, theta)
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn v_is_non_negative_for_unicycles((robots, theta) in arb_state(3, true), t in 0.0f64..100.0) {
            let m = load("paper_circle.toml", 10.0);
            prop_assert!(v_at(&m, t, &robots, &theta, 1.0) >= 0.0);
            prop_assert!(v_at(&m, t, &robots, &theta, 1e-3) >= 0.0);
        }

        #[test]
        fn v_is_non_negative_for_point_masses((robots, theta) in arb_state(4, false), t in 0.0f64..100.0) {
            let m = load("holonomic_square.toml", 10.0);
            prop_assert!(v_at(&m, t, &robots, &theta, 1.0) >= 0.0);
        }
    }

    fn v_series(name: &str, duration: f64, alpha: f64) -> Vec<f64> {
        let m = load(name, duration);
        let mut mem = MemoryObserver::default();
        let r = sim::run(&m, PlantKind::Ideal, &mut [&mut mem], RunOptions::default());
        assert!(r.error.is_none(), "{:?}", r.error);
        (0..mem.t.len())
            .map(|k| {
                let snap = Snapshot {
                    t: mem.t[k],
                    index: k,
                    robots: &mem.robots[k],
                    theta_hat: &mem.theta_hat[k],
                    leaders: &mem.leaders[k],
                    commands: &mem.commands[k],
                    plant: Default::default(),
                    law: Default::default(),
                };
                lyapunov(&m, &snap, alpha)
            })
            .collect()
    }

    /// From the start of the point-mass square, V falls: at every output and overall.
    #[test]
    fn v_decreases_on_the_holonomic_square() {
        let v = v_series("holonomic_square.toml", 5.0, 1.0);
        assert!(v.iter().all(|x| x.is_finite() && *x >= 0.0));
        for w in v.windows(2) {
            assert!(w[1] <= w[0] * (1.0 + 1e-9), "{v:?}");
        }
        // what is left is mostly ½θ̃ᵀΓ⁻¹θ̃ = 4 · ½ · 5²/20 = 2.5 (θ̂ adapts slowly) and J's floor
        assert!(v[v.len() - 1] < v[0] - 1.0, "{v:?}");
    }

    /// From the start of the paper's unicycle run, V falls over the first seconds.
    #[test]
    fn v_decreases_on_the_paper_circle() {
        let v = v_series("paper_circle.toml", 5.0, 1.0);
        assert!(v.iter().all(|x| x.is_finite() && *x >= 0.0));
        for w in v.windows(2) {
            assert!(w[1] <= w[0] * (1.0 + 1e-9), "{v:?}");
        }
        assert!(v[v.len() - 1] < v[0], "{v:?}");
    }
}
