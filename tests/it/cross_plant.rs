//! The physics plant against the ideal model, where nothing touches.
//!
//! The physics plant integrates with Rapier's first-order scheme and holds each command over a
//! step, so it converges to the ideal model at first order in its step: halving the step must
//! about halve the deviation (observed ratio 1.6–2.6 for order 1 ± 0.3). On the paper scenario at
//! the default 1 ms step the deviation must stay under 1 mm (issue: "well under 1 cm").

use flotilla::Overrides;
use flotilla::app::{CompareOptions, compare};
use flotilla::scenario;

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
    assert_eq!(c.comparison.physics.contact_count, Some(0));
}

#[test]
fn deviation_shrinks_at_first_order_with_the_physics_step() {
    let m = scenario::load(
        &crate::scenario("paper_circle.toml"),
        Overrides {
            duration_secs: Some(60.0),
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
            "{sweep:?}"
        );
    }
    for p in &sweep[1..] {
        let o = p.observed_order.expect("order after the first");
        assert!(
            (0.7..1.4).contains(&o),
            "observed order {o} at dt = {}: {sweep:?}",
            p.dt_secs
        );
    }
}
