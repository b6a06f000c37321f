//! Every shipped scenario loads, and survives a round trip through TOML unchanged.

use flotilla::Overrides;
use flotilla::scenario::{self, file::ScenarioFile};

#[test]
fn every_asset_scenario_loads_and_round_trips() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).expect("assets/scenarios") {
        let path = entry.expect("entry").path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let m = scenario::load(&path, Overrides::default()).unwrap_or_else(|e| panic!("{e}"));
        let text = toml::to_string(m.file()).expect("serializes");
        let back: ScenarioFile = toml::from_str(&text).expect("parses back");
        assert_eq!(&back, m.file(), "{}", path.display());
        let again = scenario::parse(&text, &path, Overrides::default()).expect("validates again");
        assert_eq!(again.initial(), m.initial());
        count += 1;
    }
    assert!(count >= 3, "only {count} scenarios found");
}

#[test]
fn paper_circle_is_spec_section_6() {
    let m =
        scenario::load(&crate::scenario("paper_circle.toml"), Overrides::default()).expect("loads");
    assert_eq!(m.len(), 3);
    let th = m.robots()[0].theta_star();
    assert!(
        (th - flotilla::adaptation::Theta::new(22.02, 0.86, 7.94)).norm() < 1e-12,
        "{th}"
    );
    assert_eq!(m.graph().edges().len(), 3);
    assert!(m.graph().edges().iter().all(|e| e.spacing == 0.3));
    assert_eq!(m.leader_robots(), vec![0, 1]);
    assert_eq!(m.leaders().offsets[1], nalgebra::Vector2::new(0.0, -0.3));
    assert_eq!((m.duration(), m.output_every()), (600.0, 1.0));
    let r1 = m.leaders().sample(0, 0.0);
    assert_eq!(r1.position, nalgebra::Vector2::new(1.0, 0.0));
    assert_eq!(r1.heading, std::f64::consts::FRAC_PI_2);
}
