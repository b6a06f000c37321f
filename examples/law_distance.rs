//! A distance-based formation law, written outside the crate, reading each neighbour's
//! distance by index: on four point masses (`holonomic_square`, 10 kg), the gradient of
//! `J_d = ¼ Σ_{j∈N_i} (|p_i − p_j|² − d_ij²)²` with damping, the leaders also tracking their
//! virtual leaders:
//!
//! `τ_i = −k_p Σ_j (|z_ij|² − d_ij²) z_ij − k_v (ṗ_i − ṗ_ri) − k_l (p_i − p_ri)`,
//! `z_ij = p_i − p_j` (the sensed relative position), `d_ij` the scenario's spacing of the
//! edge to neighbour `j` (looked up by the neighbour's index), the `ṗ_ri`/`p_ri` terms for
//! leaders only. No adaptation (`Y = 0`).
//!
//! `cargo run --release --example law_distance` (`FLOTILLA_EXAMPLE_SHORT=1`: 60 s). Writes
//! `out/law_distance/{ideal,physics}/` and, with the `rerun` feature, `out/law_distance.rrd`.

mod support;

use flotilla::control::{Command, FormationLaw, LawView};
use flotilla::scenario::Model;
use nalgebra::Vector2;

struct DistanceBased {
    /// `(j, d_ij)` for every neighbour `j`.
    spacing: Vec<(usize, f64)>,
    k_p: f64,
    k_v: f64,
    k_l: f64,
}

impl FormationLaw for DistanceBased {
    fn command(&self, view: &LawView<'_>, _state_rate: &mut [f64]) -> Command {
        let mut g = Vector2::zeros();
        for nb in view.neighbours() {
            let d = self
                .spacing
                .iter()
                .find(|(j, _)| *j == nb.index)
                .map_or(0.0, |s| s.1);
            let r = nb.distance();
            g += (r * r - d * d) * nb.relative_position;
        }
        let mut force = -self.k_p * g - self.k_v * view.own.velocity;
        if let Some(l) = view.leader {
            force += self.k_v * l.velocity - self.k_l * (view.own.position - l.position);
        }
        Command {
            force,
            grad: g, // ∇J_d: this law's potential
            ..Command::default()
        }
    }
}

fn laws(model: &Model) -> Vec<DistanceBased> {
    (0..model.len())
        .map(|i| DistanceBased {
            spacing: model
                .graph()
                .neighbours(i)
                .iter()
                .map(|nb| (nb.robot, model.edge_potentials()[nb.edge].spacing()))
                .collect(),
            k_p: 400.0,
            k_v: 60.0,
            k_l: 100.0,
        })
        .collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = support::scenario("holonomic_square.toml", 60.0)?;
    let runs = support::run_both("law_distance", &model, &laws(&model))?;
    for (plant, r) in &runs {
        // the square holds to within a few centimetres
        let err = r.metrics.formation_error_max_abs_last_quarter;
        assert!(err < 0.05, "{}: {err}", plant.name());
    }
    Ok(())
}
