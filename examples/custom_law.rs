//! Bring your own controller: two formation laws written outside the crate, through its public
//! API only, run on both plants of the paper's scenario and compared with the paper's adaptive
//! law in the terminal and in Rerun.
//!
//! * **known parameters**: the paper's law (Section 4) with `θ̂` replaced by the true `θ*` and
//!   no adaptation: the computed-torque law that the adaptive law is up against.
//! * **consensus**: a gradient (consensus) formation law for single integrators,
//!   `ṗ_d = ṗ_r − k ∇J` (leaders) or `−k ∇J` (followers), mapped to the unicycle by steering
//!   towards `ṗ_d` and servoing the wheel speeds, with the Coriolis term cancelled by the true
//!   `c`: `τ = C(ω) ν − K_D (ν − ν_d)`. No feed-forward of `ν̇_d`, no adaptation.
//!
//! A law is a type implementing [`FormationLaw`]: it gets its robot's local view
//! ([`LawView`]: own state, neighbours by index with their relative positions and pair terms,
//! its virtual leader, the sensed field) and returns the force and what the adaptive law needs
//! (`Y = 0`: nothing to adapt). The `law_*` examples use the rest of the view, law state and
//! the kinematic adapter.
//!
//! `cargo run --release --example custom_law` (`FLOTILLA_EXAMPLE_SHORT=1`: 60 s). Writes
//! `out/custom_law.rrd` (the consensus robots in colour, the paper's law as grey ghosts).

use std::path::Path;
use std::time::Instant;

use flotilla::adaptation::{Regressor, Theta};
use flotilla::control::{Body, Command, FormationLaw, LawView, RobotController};
use flotilla::metrics::Metrics;
use flotilla::scenario::{self, Model, Overrides};
use flotilla::sim::{self, Observer, PlantKind, RunOptions};
use nalgebra::Vector2;

/// The paper's law given the true parameters: `τ = Y θ* − K_D s`, no adaptation.
#[derive(Debug, Clone, PartialEq)]
struct KnownParameters {
    paper: RobotController,
    theta_star: Theta,
}

impl FormationLaw for KnownParameters {
    fn reads_neighbour_velocities(&self) -> bool {
        self.paper.reads_neighbour_velocities()
    }

    fn command(&self, view: &LawView<'_>, _state_rate: &mut [f64]) -> Command {
        let c = self.paper.command(
            view.own,
            view.neighbours(),
            view.leader,
            view.field,
            &self.theta_star,
        );
        // nothing to estimate: θ̂ stays where it starts
        Command {
            regressor: Regressor::zeros(),
            ..c
        }
    }
}

/// A consensus (gradient) formation law on a unicycle (see the module doc).
#[derive(Debug, Clone, PartialEq)]
struct Consensus {
    /// Gradient gain `k`, 1/s.
    k: f64,
    /// Steering gain, rad/s.
    k_w: f64,
    /// Wheel-speed gain `K_D`, N·s/m.
    k_d: f64,
    /// Half the wheel track `b`, m.
    half_track: f64,
    /// `c = m d_c / (2b)`, kg: the Coriolis coefficient, known.
    c: f64,
}

impl FormationLaw for Consensus {
    fn reads_neighbour_velocities(&self) -> bool {
        false
    }

    fn command(&self, view: &LawView<'_>, _state_rate: &mut [f64]) -> Command {
        let own = view.own;
        // ∇J at p_i: the pair terms (already 2 ∇J_ij), the sensed field, the tracking term
        let mut g = view.field.gradient;
        for nb in view.neighbours() {
            g += nb.term.grad;
        }
        let mut v_d = Vector2::zeros();
        let mut w_ff = 0.0;
        if let Some(r) = view.leader {
            g += 2.0 * (own.position - r.position);
            v_d = r.velocity;
            w_ff = r.turn_rate;
        }
        v_d -= self.k * g;
        // steer towards ṗ_d, drive along the heading with its projection
        let h = own.facing;
        let speed = v_d.norm();
        let sin_err = if speed > 1e-9 {
            (h.x * v_d.y - h.y * v_d.x) / speed
        } else {
            0.0
        };
        let u_d = v_d.dot(&h);
        let w_d = w_ff + self.k_w * sin_err;
        let b = self.half_track;
        let nu_d = Vector2::new(u_d + b * w_d, u_d - b * w_d);
        let s = own.nu - nu_d;
        // C(ω) ν = c ω (v_L, −v_R), cancelled
        let c_nu = self.c * own.turn_rate * Vector2::new(own.nu.y, -own.nu.x);
        Command {
            force: c_nu - self.k_d * s,
            regressor: Regressor::zeros(),
            s,
            nu_d,
            grad: g,
        }
    }
}

/// One law per robot of `model`, built from its scenario's laws and true parameters.
fn known_parameters(model: &Model) -> Vec<KnownParameters> {
    (model.controllers().iter().zip(model.robots()))
        .map(|(c, r)| KnownParameters {
            paper: c.clone(),
            theta_star: r.theta_star(),
        })
        .collect()
}

fn consensus(model: &Model) -> Vec<Consensus> {
    (model.controllers().iter().zip(model.robots()))
        .map(|(c, r)| {
            let Body::Unicycle { half_track } = c.body else {
                panic!("this example's consensus law is written for unicycles")
            };
            Consensus {
                k: 0.5,
                k_w: 2.0,
                k_d: c.gains.k_d,
                half_track,
                c: r.theta_star().z,
            }
        })
        .collect()
}

/// One run's figures for the table.
struct Row {
    law: &'static str,
    plant: PlantKind,
    metrics: Metrics,
    wall: f64,
}

fn run<L: FormationLaw>(
    model: &Model,
    law: &'static str,
    laws: &[L],
    plant: PlantKind,
    observers: &mut [&mut dyn Observer],
) -> Row {
    let t0 = Instant::now();
    let r = sim::run_with_laws(model, laws, plant, observers, RunOptions::default());
    assert!(
        r.error.is_none(),
        "{law} on {}: {:?}",
        plant.name(),
        r.error
    );
    Row {
        law,
        plant,
        metrics: r.metrics,
        wall: t0.elapsed().as_secs_f64(),
    }
}

/// The observers of `v`, borrowed for one run.
fn as_refs(v: &mut [Box<dyn Observer>]) -> Vec<&mut dyn Observer> {
    v.iter_mut()
        .map(|o| &mut **o as &mut dyn Observer)
        .collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let short = std::env::var_os("FLOTILLA_EXAMPLE_SHORT").is_some();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
    let model = scenario::load(
        &path,
        Overrides {
            duration_secs: short.then_some(60.0),
            ..Default::default()
        },
    )?;
    let (known, cons) = (known_parameters(&model), consensus(&model));

    #[cfg(feature = "rerun")]
    let viewer = {
        std::fs::create_dir_all("out")?;
        flotilla::viewer::Viewer::new(
            flotilla::viewer::Sink::Save("out/custom_law.rrd".into()),
            &flotilla::viewer::Layout::run(&model),
        )?
    };
    let mut rows = Vec::new();
    for plant in [PlantKind::Ideal, PlantKind::Physics] {
        // the physics runs go to the viewer: consensus in colour, the paper's law as ghosts
        let mut paper_obs: Vec<Box<dyn Observer>> = Vec::new();
        let mut cons_obs: Vec<Box<dyn Observer>> = Vec::new();
        #[cfg(feature = "rerun")]
        if plant == PlantKind::Physics {
            paper_obs.push(Box::new(viewer.observer(&model, "paper", true)));
            cons_obs.push(Box::new(viewer.observer(&model, "consensus", false)));
        }
        let paper = model.controllers();
        rows.push(run(
            &model,
            "paper (adaptive)",
            paper,
            plant,
            &mut as_refs(&mut paper_obs),
        ));
        rows.push(run(&model, "known parameters", &known, plant, &mut []));
        rows.push(run(
            &model,
            "consensus",
            &cons,
            plant,
            &mut as_refs(&mut cons_obs),
        ));
    }
    #[cfg(feature = "rerun")]
    {
        viewer.finish()?;
        println!("wrote out/custom_law.rrd (open it with `rerun out/custom_law.rrd`)");
    }

    println!(
        "\n{:<18} {:<8} {:>16} {:>18} {:>12} {:>9}",
        "law", "plant", "tracking err, m", "formation err, m", "max |θ̂|", "wall, s"
    );
    for r in &rows {
        let m = &r.metrics;
        println!(
            "{:<18} {:<8} {:>16.2e} {:>18.2e} {:>12.3} {:>9.3}",
            r.law,
            r.plant.name(),
            m.tracking_error_final.iter().copied().fold(0.0, f64::max),
            m.formation_error_max_abs_last_quarter,
            m.theta_norm_max,
            r.wall
        );
    }
    println!(
        "tracking err: largest leader error at the end; formation err: largest |‖p_i − p_j‖ − d_ij| in the last quarter"
    );

    // what each law must show (the paper's claims for its own; the others are checked to run
    // and to hold a formation, not to match it)
    for r in &rows {
        let m = &r.metrics;
        assert!(m.status.is_completed(), "{}: {}", r.law, m.status);
        let tracking = m.tracking_error_final.iter().copied().fold(0.0, f64::max);
        assert!(tracking.is_finite() && m.formation_error_max_abs_last_quarter.is_finite());
        if r.law != "consensus" {
            // the paper's law, adaptive or given θ*, tracks to within a centimetre
            assert!(
                tracking < 1e-2,
                "{} on {}: {tracking}",
                r.law,
                r.plant.name()
            );
        }
    }
    // the known-parameter law leaves θ̂ where it started: nothing adapts
    let theta0 = model
        .theta_hat0()
        .iter()
        .map(|t| t.norm())
        .fold(0.0, f64::max);
    for r in rows.iter().filter(|r| r.law != "paper (adaptive)") {
        assert!(
            (r.metrics.theta_norm_max - theta0).abs() < 1e-12,
            "{}",
            r.law
        );
    }
    Ok(())
}
