//! The physics plant against the ideal model, where nothing touches.
//!
//! The physics plant integrates with Rapier's first-order scheme and holds each command over a
//! step, so it converges to the ideal model at first order in its step: halving the step must
//! about halve the deviation (observed ratio 1.6–2.6 for order 1 ± 0.3). On the paper scenario at
//! the default 1 ms step the deviation must stay under 1 mm (issue: "well under 1 cm").

use flotilla::Overrides;
use flotilla::app::{CompareOptions, compare};
use flotilla::scenario;
use flotilla::sim::PlantKind;

#[test]
fn physics_follows_the_ideal_model_on_the_paper_scenario() {
    let m =
        scenario::load(&crate::scenario("paper_circle.toml"), Overrides::default()).expect("loads");
    let c = compare(&m, CompareOptions::default()).expect("both runs finish");
    assert!(
        c.comparison.max_position_deviation_m < 1e-3,
        "{:?}",
        c.comparison.robots
    );
    let physics = c
        .comparison
        .metrics_of(PlantKind::Physics)
        .expect("physics metrics");
    assert_eq!(physics.contact_count, Some(0));
}

/// With `physics.concurrent_control` too: its one period of computation delay is another
/// first-order error, so the deviation still halves with the step (measured 2.6e-4 m at 1 ms
/// over 600 s, 3.2× the sequential plant's); the 1 mm bound at 1 ms over 60 s is half the
/// paper scenario's smallest clearance.
#[test]
fn deviation_shrinks_at_first_order_with_the_physics_step() {
    for concurrent in [false, true] {
        // through the overrides, so that the sweep's models (validated again from the file)
        // keep it
        let m = scenario::load(
            &crate::scenario("paper_circle.toml"),
            Overrides {
                duration_secs: Some(60.0),
                concurrent_control: Some(concurrent),
                ..Default::default()
            },
        )
        .expect("loads");
        let c = compare(
            &m,
            CompareOptions {
                dt_sweep: true,
                ..Default::default()
            },
        )
        .expect("runs finish");
        let sweep = &c.comparison.dt_sweep;
        assert_eq!(sweep.len(), 4);
        for w in sweep.windows(2) {
            assert!(
                w[1].max_position_deviation_m < w[0].max_position_deviation_m,
                "concurrent = {concurrent}: {sweep:?}"
            );
        }
        for p in &sweep[1..] {
            let o = p.observed_order.expect("order after the first");
            assert!(
                (0.7..1.4).contains(&o),
                "concurrent = {concurrent}: observed order {o} at dt = {}: {sweep:?}",
                p.dt_secs
            );
        }
        let at_1ms = sweep
            .iter()
            .find(|p| (p.dt_secs - 1e-3).abs() < 1e-12)
            .expect("1 ms in the sweep");
        assert!(
            at_1ms.max_position_deviation_m < 1e-3,
            "concurrent = {concurrent}: {sweep:?}"
        );
    }
}
