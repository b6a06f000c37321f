//! Benchmarks: the paper scenario on the ideal plant, one physics-plant step (controller,
//! constraint and contacts included) for 3, 100 and 1000 robots, and a bare Rapier world with
//! the same bodies and no controller, so the overhead is a ratio measured in one run.
//!
//! `cargo bench --bench plants`; quick look: `cargo bench --bench plants -- --quick`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use flotilla::Overrides;
use flotilla::adaptation::Theta;
use flotilla::control::Command;
use flotilla::plant::ideal::LoopState;
use flotilla::plant::physics::{PhysicsPlant, PhysicsReport};
use flotilla::scenario::{self, Model};
use flotilla::sim::{self, Controllers, PlantKind, RunOptions};
use rapier2d_f64::prelude::*;

/// A square lattice of `n` unicycles of the paper's model, 4-neighbour graph at 0.5 m, two
/// leaders on a slow circle, all at rest slightly off the lattice.
fn lattice_scenario(n: usize) -> Model {
    let side = (n as f64).sqrt().ceil() as usize;
    let d = 0.5;
    let mut robots = String::new();
    let mut edges = String::new();
    for k in 0..n {
        let (i, j) = (k % side, k / side);
        let jitter = 0.01 * (((k * 7919) % 13) as f64 / 13.0 - 0.5);
        robots.push_str(&format!(
            "[[robots]]\npose = [{}, {}, 1.5707963267948966]\n",
            1.0 + d * i as f64 + jitter,
            -(d * j as f64) - jitter
        ));
        if i + 1 < side && k + 1 < n {
            edges.push_str(&format!(
                "  {{ i = {k}, j = {}, spacing_m = {d} }},\n",
                k + 1
            ));
        }
        if k + side < n {
            edges.push_str(&format!(
                "  {{ i = {k}, j = {}, spacing_m = {d} }},\n",
                k + side
            ));
        }
    }
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/scenarios/paper_circle.toml"
    ))
    .expect("asset");
    let head = &base[..base.find("[[robots]]").expect("robots")];
    let tail = &base[base.find("[potential]").expect("potential")..];
    // leader 2 is robot 1, one lattice step along +x of leader 1: its offset in leader 1's frame
    // (heading +y) is 0.5 m to the right, (0, −0.5)
    let tail = tail.replace("offset_m = [0.0, -0.3]", "offset_m = [0.0, -0.5]");
    let text = format!("{head}{robots}\n[graph]\nkind = \"edges\"\nedges = [\n{edges}]\n\n{tail}");
    scenario::parse(
        &text,
        std::path::Path::new("lattice.toml"),
        Overrides::default(),
    )
    .expect("lattice scenario")
}

fn bench_ideal_paper(c: &mut Criterion) {
    let m = scenario::load(
        std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/assets/scenarios/paper_circle.toml"
        )),
        Overrides::default(),
    )
    .expect("asset");
    let mut g = c.benchmark_group("ideal_plant");
    g.sample_size(10);
    g.bench_function("paper_circle_600s_dt1ms", |b| {
        b.iter(|| black_box(sim::run(&m, PlantKind::Ideal, &mut [], RunOptions::default()).robots))
    });
    g.finish();
}

fn bench_physics_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("physics_step");
    for n in [3usize, 100, 1000] {
        let m = if n == 3 {
            scenario::load(
                std::path::Path::new(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/assets/scenarios/paper_circle.toml"
                )),
                Overrides::default(),
            )
            .expect("asset")
        } else {
            lattice_scenario(n)
        };
        // flotilla: sense → control → actuate → step → constraint → contacts → adapt
        let mut plant = PhysicsPlant::new(&m);
        let mut ctrl = Controllers::new(&m);
        let mut state = LoopState {
            robots: m.initial.clone(),
            theta_hat: m.theta_hat0.clone(),
        };
        let mut report = PhysicsReport::new();
        let mut cmds = vec![Command::default(); m.len()];
        let mut rates = vec![Theta::zeros(); m.len()];
        let dt = m.physics.dt;
        let mut k = 0usize;
        let mut step = |plant: &mut PhysicsPlant,
                        state: &mut LoopState,
                        report: &mut PhysicsReport,
                        k: &mut usize| {
            plant.advance(
                *k as f64 * dt,
                state,
                report,
                |t, sensed, th, forces, th_rates| {
                    ctrl.evaluate(t, sensed, th, &mut cmds, &mut rates);
                    for i in 0..sensed.len() {
                        forces[i] = cmds[i].force;
                        th_rates[i] = rates[i];
                    }
                },
            );
            *k += 1;
        };
        for _ in 0..100 {
            step(&mut plant, &mut state, &mut report, &mut k);
        }
        g.bench_function(format!("flotilla/{n}"), |b| {
            b.iter(|| step(&mut plant, &mut state, &mut report, &mut k))
        });

        // bare Rapier: the same bodies and colliders, one force and one velocity projection each
        let mut bare = BareWorld::new(&m);
        for _ in 0..100 {
            bare.step();
        }
        g.bench_function(format!("bare_rapier/{n}"), |b| b.iter(|| bare.step()));
    }
    g.finish();
}

/// A Rapier world with the same bodies as the physics plant and nothing else.
struct BareWorld {
    bodies: RigidBodySet,
    colliders: ColliderSet,
    params: IntegrationParameters,
    pipeline: PhysicsPipeline,
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    ij: ImpulseJointSet,
    mj: MultibodyJointSet,
    soft: SoftBodySet,
    ccd: CCDSolver,
    handles: Vec<RigidBodyHandle>,
}

impl BareWorld {
    fn new(m: &Model) -> Self {
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        let mut handles = Vec::new();
        for (i, s) in m.initial.iter().enumerate() {
            let flotilla::plant::RobotModel::Unicycle(p) = m.robots[i] else {
                panic!("unicycles")
            };
            let h = bodies.insert(
                RigidBodyBuilder::dynamic()
                    .translation(Vector::new(s.position.x, s.position.y))
                    .rotation(s.heading)
                    .can_sleep(false)
                    .additional_mass_properties(MassProperties::new(
                        Vector::new(p.com_offset, 0.0),
                        p.mass,
                        p.yaw_inertia_com,
                    )),
            );
            colliders.insert_with_parent(
                ColliderBuilder::ball(0.125)
                    .translation(Vector::new(p.com_offset, 0.0))
                    .density(0.0),
                h,
                &mut bodies,
            );
            handles.push(h);
        }
        Self {
            bodies,
            colliders,
            params: IntegrationParameters {
                dt: m.physics.dt,
                contact_recycling: false,
                ..Default::default()
            },
            pipeline: PhysicsPipeline::new(),
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
            ij: ImpulseJointSet::new(),
            mj: MultibodyJointSet::new(),
            soft: SoftBodySet::new(),
            ccd: CCDSolver::new(),
            handles,
        }
    }

    fn step(&mut self) {
        for &h in &self.handles {
            let b = &mut self.bodies[h];
            b.reset_forces(false);
            let a = b.rotation().angle();
            b.add_force(Vector::new(a.cos(), a.sin()) * 0.1, true);
        }
        self.pipeline.step(
            Vector::ZERO,
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.ij,
            &mut self.mj,
            &mut self.soft,
            &mut self.ccd,
            &(),
            &(),
        );
        for &h in &self.handles {
            let b = &mut self.bodies[h];
            let a = b.rotation().angle();
            let n = Vector::new(-a.sin(), a.cos());
            let v = b.linvel();
            b.set_linvel(v - n * v.dot(n), false);
        }
    }
}

criterion_group!(benches, bench_ideal_paper, bench_physics_step);
criterion_main!(benches);
