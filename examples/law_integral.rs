//! A law with integral action, written outside the crate: the integral of the formation error
//! is continuous law state, integrated with the robots by whichever integrator moves the plant
//! (RK4's stages or an error-controlled pair on the ideal plant, one step per control period on
//! Rapier), and written to `trajectory.csv` as the columns `int_ex`, `int_ey`.
//!
//! Four point masses (`holonomic_square`, 10 kg) hold the square `c = {(0,0), (0.5,0),
//! (0.5,−0.5), (0,−0.5)}` (displacements in the world frame, by neighbour index) while robot 0
//! tracks its virtual leader, pushed by a constant force the law does not know (`bias`,
//! standing in for a slope or a sticking wheel: the law sees it only through the error it
//! causes):
//!
//! `e_i = Σ_{j∈N_i} (p_i − p_j − (c_i − c_j)) + (p_i − p_r)`,
//! `τ_i = −k_p e_i − k_i ∫e_i − k_v (ṗ_i − ṗ_r) + bias` (the `p_r` terms for robot 0).
//!
//! Without the integral the bias leaves a steady error `bias/k_p`; with it the error goes to
//! zero. `cargo run --release --example law_integral` (`FLOTILLA_EXAMPLE_SHORT=1`: 60 s).
//! Writes `out/law_integral/{ideal,physics}/` and, with the `rerun` feature,
//! `out/law_integral.rrd` (the integral under `plots/int_ex`, `plots/int_ey`).

mod support;

use flotilla::control::{Command, FormationLaw, LawState, LawView, StateVar};
use nalgebra::Vector2;

struct Integral {
    places: Vec<Vector2<f64>>,
    k_p: f64,
    k_i: f64,
    k_v: f64,
    /// The unknown push (a disturbance added to the command).
    bias: Vector2<f64>,
}

impl FormationLaw for Integral {
    fn state(&self) -> LawState {
        LawState {
            continuous: vec![StateVar::new("int_ex", 0.0), StateVar::new("int_ey", 0.0)],
            sampled: Vec::new(),
        }
    }

    fn command(&self, view: &LawView<'_>, state_rate: &mut [f64]) -> Command {
        let c_i = self.places[view.index];
        let mut e = Vector2::zeros();
        for nb in view.neighbours() {
            e += nb.relative_position - (c_i - self.places[nb.index]);
        }
        let mut v_ref = Vector2::zeros();
        if let (0, Some(r)) = (view.index, view.leader) {
            e += view.own.position - r.position;
            v_ref = r.velocity;
        }
        state_rate.copy_from_slice(e.as_slice()); // d/dt ∫e = e
        let int = Vector2::new(view.state[0], view.state[1]);
        Command {
            force: -self.k_p * e - self.k_i * int - self.k_v * (view.own.velocity - v_ref)
                + self.bias,
            ..Command::default()
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = support::scenario("holonomic_square.toml", 60.0)?;
    let places: Vec<Vector2<f64>> = [(0.0, 0.0), (0.5, 0.0), (0.5, -0.5), (0.0, -0.5)]
        .iter()
        .map(|&(x, y)| Vector2::new(x, y))
        .collect();
    let laws: Vec<Integral> = (0..model.len())
        .map(|_| Integral {
            places: places.clone(),
            k_p: 20.0,
            k_i: 5.0,
            k_v: 30.0,
            bias: Vector2::new(2.0, -1.0),
        })
        .collect();
    let runs = support::run_both("law_integral", &model, &laws)?;
    for (plant, r) in &runs {
        // the integral cancels the bias: k_i ∫e → bias, the error → 0
        let err = r.metrics.formation_error_max_abs_last_quarter;
        assert!(err < 1e-2, "{}: {err}", plant.name());
        for (i, int) in r.law_state.chunks(2).enumerate() {
            println!(
                "  {} robot {i}: ∫e = ({:+.4}, {:+.4}) m·s",
                plant.name(),
                int[0],
                int[1]
            );
        }
    }
    Ok(())
}
