//! A velocity-level law (what Robotarium or IR-SIM users write) on the dynamic plants,
//! unchanged, through the kinematic adapter ([`flotilla::control::Kinematic`]): the adapter
//! maps `ṗ_d` to the unicycle's `(u_d, ω_d)` and closes it with the paper's dynamic adaptive
//! layer (42)-(45) with (15)-(16), so the law runs on the ideal dynamic model and on Rapier
//! with the mass unknown to it (`θ̂(0) = (10, 0, 0)` against `θ* = (22.02, 0.86, 7.94)`).
//!
//! The law, on the paper's three unicycles (`paper_circle`): the distance-based gradient flow
//! on the sensed relative positions, leaders also tracking their virtual leaders,
//! `ṗ_d,i = −k Σ_{j∈N_i} (|z_ij|² − d_ij²) z_ij + (ṗ_ri − k_l (p_i − p_ri))`,
//! `z_ij = p_i − p_j`, `d_ij` the scenario's spacing of the edge to neighbour `j` (by index).
//!
//! It has no potential the Lyapunov figures know: its commands' `grad` is NaN and the
//! unicycle `V` of (46) shows as a gap, not a zero (see `control::kinematic`).
//!
//! `cargo run --release --example law_kinematic` (`FLOTILLA_EXAMPLE_SHORT=1`: 60 s). Writes
//! `out/law_kinematic/{ideal,physics}/` (the adapter's filter state as `xi_0`, `xi_1`) and,
//! with the `rerun` feature, `out/law_kinematic.rrd`.

mod support;

use flotilla::control::{Kinematic, KinematicLaw, LawView, Velocity};
use flotilla::scenario::Model;
use nalgebra::Vector2;

struct Consensus {
    /// `(j, d_ij)` for every neighbour `j`.
    spacing: Vec<(usize, f64)>,
    k: f64,
    k_l: f64,
}

impl KinematicLaw for Consensus {
    fn velocity(&self, view: &LawView<'_>) -> Velocity {
        let mut v = Vector2::zeros();
        for nb in view.neighbours() {
            let d = self
                .spacing
                .iter()
                .find(|o| o.0 == nb.index)
                .map_or(0.0, |o| o.1);
            let r = nb.distance();
            v -= self.k * (r * r - d * d) * nb.relative_position;
        }
        if let Some(r) = view.leader {
            v += r.velocity - self.k_l * (view.own.position - r.position);
        }
        Velocity::Point(v)
    }
}

fn laws(model: &Model) -> Vec<Kinematic<Consensus>> {
    (0..model.len())
        .map(|i| {
            let spacing = (model.graph().neighbours(i).iter())
                .map(|nb| (nb.robot, model.edge_potentials()[nb.edge].spacing()))
                .collect();
            let c = &model.controllers()[i];
            Kinematic::new(
                Consensus {
                    spacing,
                    k: 10.0,
                    k_l: 2.0,
                },
                c.body,
                c.gains.k_d,
            )
        })
        .collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = support::scenario("paper_circle.toml", 60.0)?;
    let runs = support::run_both("law_kinematic", &model, &laws(&model))?;
    for (plant, r) in &runs {
        let tracking = r
            .metrics
            .tracking_error_final
            .iter()
            .copied()
            .fold(0.0, f64::max);
        assert!(tracking < 0.05, "{}: {tracking}", plant.name());
        println!("  {} final θ̂: {:?}", plant.name(), r.theta_hat);
    }
    Ok(())
}
