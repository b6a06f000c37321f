//! A leader–follower law, written outside the crate: robot 0 tracks its virtual leader and
//! every other robot keeps an offset from robot 0, which it finds among its neighbours **by
//! index** (four point masses of `holonomic_square`, 10 kg, complete graph).
//!
//! * robot 0 (the paper's holonomic law on the tracking term alone, (9)-(15)):
//!   `ż_d = ṗ_r − k (p − p_r)`, `s = ṗ − ż_d`, `τ = Y θ̂ − K_D s`, `Y = [z̈_d, 0, 0]`,
//!   `z̈_d = p̈_r − k (ṗ − ṗ_r)`, and `θ̂` (its mass) adapts by (15)-(16);
//! * robot `j ≠ 0`: `ṗ_d = ṗ_0 − k (p_j − p_0 − δ_j)` with `p_j − p_0` the sensed relative
//!   position of neighbour 0 and `ṗ_0` its sensed velocity, `τ = −K_D (ṗ − ṗ_d)`; its own
//!   virtual leader (robot 1 has one in this scenario) is ignored.
//!
//! `cargo run --release --example law_leader_follower` (`FLOTILLA_EXAMPLE_SHORT=1`: 60 s).
//! Writes `out/law_leader_follower/{ideal,physics}/` and, with the `rerun` feature,
//! `out/law_leader_follower.rrd`.

mod support;

use flotilla::adaptation::Regressor;
use flotilla::control::{Command, FormationLaw, LawView};
use nalgebra::Vector2;

/// The robot everyone follows.
const LEADER: usize = 0;

struct LeaderFollower {
    /// `δ_j = c_j − c_0`, this robot's offset from the leader robot, m.
    offset: Vector2<f64>,
    k: f64,
    k_d: f64,
}

impl FormationLaw for LeaderFollower {
    fn reads_neighbour_velocities(&self) -> bool {
        true
    }

    fn command(&self, view: &LawView<'_>, _state_rate: &mut [f64]) -> Command {
        let own = view.own;
        if view.index == LEADER {
            let Some(r) = view.leader else {
                return Command::default();
            };
            let z_d_dot = r.velocity - self.k * (own.position - r.position);
            let s = own.velocity - z_d_dot;
            let mut y = Regressor::zeros();
            y.set_column(0, &(r.accel - self.k * (own.velocity - r.velocity)));
            return Command {
                force: y * view.theta_hat - self.k_d * s,
                regressor: y,
                s,
                nu_d: z_d_dot,
                ..Command::default()
            };
        }
        // the leader robot, by index, among the neighbours
        let Some(lead) = view.neighbours().find(|n| n.index == LEADER) else {
            return Command::default(); // not connected to it: stand by
        };
        let e = lead.relative_position - self.offset; // p_j − p_0 − δ_j
        let p_d_dot = lead.velocity - self.k * e;
        let s = own.velocity - p_d_dot;
        Command {
            force: -self.k_d * s,
            s,
            nu_d: p_d_dot,
            ..Command::default()
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = support::scenario("holonomic_square.toml", 60.0)?;
    // the square of side 0.5 m behind robot 0: its corners as offsets from robot 0
    let corners = [(0.0, 0.0), (0.5, 0.0), (0.5, -0.5), (0.0, -0.5)];
    let laws: Vec<LeaderFollower> = corners
        .iter()
        .take(model.len())
        .map(|&(x, y)| LeaderFollower {
            offset: Vector2::new(x, y),
            k: 1.0,
            k_d: model.controllers()[0].gains.k_d,
        })
        .collect();
    let runs = support::run_both("law_leader_follower", &model, &laws)?;
    for (plant, r) in &runs {
        let p0 = r.robots[LEADER].position;
        for (j, l) in laws.iter().enumerate().skip(1) {
            let err = (r.robots[j].position - p0 - l.offset).norm();
            assert!(err < 0.02, "{} robot {j}: {err}", plant.name());
        }
    }
    Ok(())
}
