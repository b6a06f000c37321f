//! [`Model::with_overrides`]: an override is the same as writing the value in the file, a bad
//! one is refused naming its flag, and the model it starts from stays as it was.

use std::path::{Path, PathBuf};

use super::{Integrator, Model, Overrides, ScenarioError, parse};

fn asset(name: &str) -> (String, PathBuf) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets/scenarios")
        .join(name);
    (std::fs::read_to_string(&path).expect("asset"), path)
}

fn model(name: &str, ov: Overrides) -> Model {
    let (text, path) = asset(name);
    parse(&text, &path, ov).expect("valid")
}

/// The file with `from` replaced by `to` (once, and it must be there).
fn written(name: &str, edits: &[(&str, &str)]) -> Model {
    let (mut text, path) = asset(name);
    for (from, to) in edits {
        assert_eq!(text.matches(from).count(), 1, "{from:?} once in {name}");
        text = text.replace(from, to);
    }
    parse(&text, &path, Overrides::default()).expect("valid")
}

fn field(e: &ScenarioError) -> &str {
    match e {
        ScenarioError::Invalid { field, .. } => field,
        other => panic!("not a refused value: {other}"),
    }
}

#[test]
fn an_override_is_the_value_written_in_the_file() {
    let base = model("paper_circle.toml", Overrides::default());
    let shorter = base
        .with_overrides(&Overrides {
            duration_secs: Some(10.0),
            ..Default::default()
        })
        .expect("valid");
    let in_file = written(
        "paper_circle.toml",
        &[("duration_secs = 600.0", "duration_secs = 10.0")],
    );
    assert_eq!(shorter, in_file);
    // the same as the override given to parse at once
    assert_eq!(
        shorter,
        model(
            "paper_circle.toml",
            Overrides {
                duration_secs: Some(10.0),
                ..Default::default()
            }
        )
    );
}

#[test]
fn a_scaled_physics_step_scales_the_control_period_as_if_written() {
    let base = model("paper_circle_rough.toml", Overrides::default());
    let twice = base
        .with_overrides(&Overrides {
            physics_step_factor: Some(2.0),
            ..Default::default()
        })
        .expect("valid");
    let in_file = written(
        "paper_circle_rough.toml",
        &[(
            "[physics]\ndt_secs = 0.001\ncontrol_period_secs = 0.01\n",
            "[physics]\ndt_secs = 0.002\ncontrol_period_secs = 0.02\n",
        )],
    );
    assert_eq!(twice, in_file);
    assert_eq!(
        twice.physics.dt.to_bits(),
        (2.0 * base.physics.dt).to_bits()
    );
    assert_eq!(
        twice.physics.steps_per_control,
        base.physics.steps_per_control
    );
}

#[test]
fn overrides_add_to_the_ones_a_model_was_built_with() {
    // `compare --dt 0.004` then a sweep step of 2×: the physics step is 2 × 0.004 s, and the
    // duration given at first stays
    let base = model(
        "holonomic_square.toml",
        Overrides {
            duration_secs: Some(5.0),
            dt_secs: Some(0.004),
            dt_is_physics: true,
            ..Default::default()
        },
    );
    let step = base
        .with_overrides(&Overrides {
            physics_step_factor: Some(2.0),
            ..Default::default()
        })
        .expect("valid");
    assert_eq!(step.physics.dt, 0.008);
    assert_eq!(step.duration, 5.0);
    assert_eq!(step.dt, base.dt, "the ideal step is the file's");
    // a later physics step replaces the earlier one
    let finer = base
        .with_overrides(&Overrides {
            dt_secs: Some(0.002),
            dt_is_physics: true,
            ..Default::default()
        })
        .expect("valid");
    assert_eq!((finer.physics.dt, finer.duration), (0.002, 5.0));
}

#[test]
fn an_invalid_override_is_refused_naming_the_flag() {
    let base = model(
        "holonomic_square.toml",
        Overrides {
            dt_secs: Some(0.004),
            dt_is_physics: true,
            ..Default::default()
        },
    );
    // 0.016 s does not divide the 1 s output interval (62.5 steps)
    let e = base
        .with_overrides(&Overrides {
            physics_step_factor: Some(4.0),
            ..Default::default()
        })
        .expect_err("refused");
    assert_eq!(field(&e), "--dt-sweep (overrides physics.dt_secs)");
    assert!(e.to_string().contains("is 0.016 s"), "{e}");
    assert!(e.to_string().contains("not a whole multiple"), "{e}");
    let e = base
        .with_overrides(&Overrides {
            duration_secs: Some(-1.0),
            ..Default::default()
        })
        .expect_err("refused");
    assert_eq!(field(&e), "--duration (overrides simulation.duration_secs)");
    let e = base
        .with_overrides(&Overrides {
            max_tolerance: Some(0.0),
            ..Default::default()
        })
        .expect_err("refused");
    assert!(field(&e).starts_with("the tolerance cap"), "{e}");
    // a written control period that the scaled step no longer divides names the sweep too
    let rough = model("paper_circle_rough.toml", Overrides::default());
    let e = rough
        .with_overrides(&Overrides {
            physics_step_factor: Some(0.3),
            ..Default::default()
        })
        .expect_err("refused");
    assert!(
        field(&e).starts_with("--dt-sweep (overrides physics."),
        "{e}"
    );
}

#[test]
fn the_model_an_override_starts_from_is_untouched() {
    let base = model(
        "paper_circle.toml",
        Overrides {
            duration_secs: Some(20.0),
            ..Default::default()
        },
    );
    let before = base.clone();
    let before_debug = format!("{base:?}");
    let _ok = base
        .with_overrides(&Overrides {
            physics_step_factor: Some(2.0),
            integrator: Some(super::IntegratorName::Dop853),
            ..Default::default()
        })
        .expect("valid");
    let _refused = base.with_overrides(&Overrides {
        dt_secs: Some(-1.0),
        ..Default::default()
    });
    assert_eq!(base, before);
    assert_eq!(format!("{base:?}"), before_debug, "origin included");
    assert_eq!(base.overrides().duration_secs, Some(20.0));
    assert_eq!(base.physics.dt, 0.001);
    assert_eq!(base.integrator, Integrator::Rk4);
}

#[test]
fn a_tolerance_cap_tightens_an_error_controlled_integrator_only() {
    let cap = Overrides {
        max_tolerance: Some(1e-9),
        ..Default::default()
    };
    let rk4 = model("paper_circle.toml", Overrides::default());
    assert_eq!(rk4.with_overrides(&cap).expect("valid"), rk4);
    let loose = model(
        "paper_circle.toml",
        Overrides {
            integrator: Some(super::IntegratorName::Dop853),
            rtol: Some(1e-6),
            atol: Some(1e-12),
            ..Default::default()
        },
    );
    let tight = loose.with_overrides(&cap).expect("valid");
    match tight.integrator {
        Integrator::Embedded { tol, .. } => assert_eq!((tol.rtol, tol.atol), (1e-9, 1e-12)),
        Integrator::Rk4 => panic!("still error-controlled"),
    }
}

#[test]
fn the_control_period_is_steps_times_the_step() {
    for name in [
        "paper_circle.toml",
        "paper_circle_rough.toml",
        "swarm_hex.toml",
    ] {
        let m = model(name, Overrides::default());
        let p = &m.physics;
        assert_eq!(
            p.control_period().to_bits(),
            (p.dt * p.steps_per_control as f64).to_bits(),
            "{name}"
        );
    }
    let rough = model("paper_circle_rough.toml", Overrides::default());
    assert!((rough.physics.control_period() - 0.01).abs() < 1e-15);
}

/// `paper_circle.toml` with the fields set by path.
fn set(fields: &[(&str, super::FieldValue)]) -> Result<Model, ScenarioError> {
    let (text, path) = asset("paper_circle.toml");
    let mut set = super::FieldOverrides::default();
    for (p, v) in fields {
        set.set(*p, v.clone());
    }
    super::parse_with(&text, &path, Overrides::default(), &set)
}

#[test]
fn a_field_set_by_path_is_the_value_written_in_the_file() {
    let by_path = set(&[
        ("controller.k_f", 2.0.into()),
        ("robots[2].pose", [1.0, -0.5, 1.5].into()),
    ])
    .expect("valid");
    let in_file = written(
        "paper_circle.toml",
        &[
            ("k_f = 1.0", "k_f = 2.0"),
            (
                "pose = [1.1, -0.6, 1.5707963267948966]",
                "pose = [1.0, -0.5, 1.5]",
            ),
        ],
    );
    assert_eq!(by_path, in_file);
    assert_eq!(by_path.file.controller.k_f, 2.0);
    // an integer reads into a number field as the same number
    assert_eq!(
        set(&[("controller.k_f", 2.into())])
            .expect("valid")
            .file
            .controller
            .k_f,
        2.0
    );
    // the value the file already has gives the file's model
    assert_eq!(
        set(&[("controller.k_f", 1.0.into())]).expect("valid"),
        model("paper_circle.toml", Overrides::default())
    );
    // a later set of the same field wins
    assert_eq!(
        set(&[
            ("controller.k_f", 3.0.into()),
            ("controller.k_f", 2.0.into())
        ])
        .expect("valid")
        .file
        .controller
        .k_f,
        2.0
    );
}

#[test]
fn every_entry_and_a_missing_section_can_be_set_by_path() {
    let all = set(&[("robots[*].theta_hat0", [12.0, 0.5, 1.0].into())]).expect("valid");
    let shared = written(
        "paper_circle.toml",
        &[(
            "theta_hat0 = [10.0, 0.0, 0.0]",
            "theta_hat0 = [12.0, 0.5, 1.0]",
        )],
    );
    assert_eq!(all.theta_hat0, shared.theta_hat0);
    assert_eq!(all.theta_hat0.len(), 3);
    // paper_circle.toml has no [physics]: setting a field in it creates the section
    let (text, _) = asset("paper_circle.toml");
    assert!(!text.contains("[physics]"));
    let physics = set(&[("physics.dt_secs", 0.002.into())]).expect("valid");
    let (text, path) = asset("paper_circle.toml");
    let in_file = parse(
        &format!("{text}\n[physics]\ndt_secs = 0.002\n"),
        &path,
        Overrides::default(),
    )
    .expect("valid");
    assert_eq!(physics, in_file);
}

#[test]
fn a_bad_value_set_by_path_is_refused_as_in_the_file_naming_the_path() {
    let e = set(&[("controller.k_f", (-1.0).into())]).expect_err("k_f > 0");
    let (text, path) = asset("paper_circle.toml");
    let in_file = parse(
        &text.replace("k_f = 1.0", "k_f = -1.0"),
        &path,
        Overrides::default(),
    )
    .expect_err("k_f > 0");
    let (
        ScenarioError::Invalid {
            field,
            line_col,
            reason,
            ..
        },
        ScenarioError::Invalid {
            field: f2,
            line_col: lc2,
            reason: r2,
            ..
        },
    ) = (&e, &in_file)
    else {
        panic!("refused values: {e} / {in_file}");
    };
    assert_eq!((field.as_str(), reason), (f2.as_str(), r2));
    assert_eq!(field, "controller.k_f");
    // not in the file: no line and column; the file's own refusal has them
    assert_eq!(*line_col, None);
    assert!(lc2.is_some());
    // inside the field set: its element is refused under the path
    let e = set(&[("robots[1].pose", [0.0, f64::NAN, 0.0].into())]).expect_err("finite");
    assert!(field_of(&e).starts_with("robots[1].pose"), "{e}");
    // a key the scenario does not have, a type it does not take
    let e = set(&[("controller.k_ff", 2.0.into())]).expect_err("unknown");
    assert_eq!(field_of(&e), "controller.k_ff", "{e}");
    let e = set(&[("controller.k_f", "fast".into())]).expect_err("a number");
    assert_eq!(field_of(&e), "controller.k_f", "{e}");
}

fn field_of(e: &ScenarioError) -> &str {
    field(e)
}

#[test]
fn a_path_that_reaches_no_field_is_refused_naming_it() {
    for (p, why) in [
        (
            "robots[3].pose",
            "does not exist: the scenario has 3 entries",
        ),
        ("controller..k_f", "is not a field path"),
        ("controller.k_f.x", "not a table"),
        ("name[0]", "not an array"),
        ("formation[0].count", "the scenario has no `formation`"),
    ] {
        let e = set(&[(p, 1.0.into())]).expect_err(p);
        let ScenarioError::Invalid {
            field,
            line_col,
            reason,
            ..
        } = &e
        else {
            panic!("{e}");
        };
        assert_eq!((field.as_str(), *line_col), (p, None), "{e}");
        assert!(reason.contains(why), "{p}: {reason}");
    }
}

#[test]
fn a_refusal_elsewhere_keeps_its_place_in_the_file() {
    let (text, path) = asset("paper_circle.toml");
    let bad = text.replace("k_d = 100.0", "k_d = -100.0");
    let plain = parse(&bad, &path, Overrides::default()).expect_err("k_d > 0");
    let mut k_f = super::FieldOverrides::default();
    k_f.set("controller.k_f", 2.0);
    let with_set = super::parse_with(&bad, &path, Overrides::default(), &k_f).expect_err("k_d > 0");
    assert_eq!(with_set, plain);
    assert!(matches!(
        plain,
        ScenarioError::Invalid {
            line_col: Some(_),
            ..
        }
    ));
}

#[test]
fn fields_set_by_path_stay_with_the_model() {
    let mut k_f = super::FieldOverrides::default();
    k_f.set("controller.k_f", 2.0);
    let (text, path) = asset("paper_circle.toml");
    let m = super::parse_with(&text, &path, Overrides::default(), &k_f).expect("valid");
    let shorter = m
        .with_overrides(&Overrides {
            duration_secs: Some(10.0),
            ..Default::default()
        })
        .expect("valid");
    let in_file = written(
        "paper_circle.toml",
        &[
            ("k_f = 1.0", "k_f = 2.0"),
            ("duration_secs = 600.0", "duration_secs = 10.0"),
        ],
    );
    assert_eq!(shorter, in_file);
    assert_eq!(shorter.fields(), &k_f);
    // more fields on top: the later one wins
    let mut k_f3 = super::FieldOverrides::default();
    k_f3.set("controller.k_f", 3.0);
    assert_eq!(
        m.with_fields(&k_f3).expect("valid").file.controller.k_f,
        3.0
    );
}
