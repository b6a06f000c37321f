//! Bad input is refused with a message that names the file, the field (or the command-line
//! flag), the line and column where the field is, and the reason; the CLI exits with code 2.
//!
//! Every bad scenario is the text of a real asset with one textual edit, so each test says
//! exactly what is wrong and the rest of the file stays valid.

use std::path::Path;
use std::process::{Command, Output};

use flotilla::scenario::{self, Overrides};
use flotilla::sim::PlantKind;

const PAPER: &str = "paper_circle.toml";
const SQUARE: &str = "holonomic_square.toml";

fn asset(name: &str) -> String {
    std::fs::read_to_string(crate::scenario(name)).expect("asset readable")
}

/// The asset `name` with the first occurrence of `old` replaced by `new`.
fn edit(name: &str, old: &str, new: &str) -> String {
    edit_text(&asset(name), old, new)
}

fn edit_text(text: &str, old: &str, new: &str) -> String {
    assert!(text.contains(old), "`{old}` not found in the text");
    text.replacen(old, new, 1)
}

/// 1-based line of the first occurrence of `needle` in `text`.
fn line_of(text: &str, needle: &str) -> usize {
    let at = text
        .find(needle)
        .unwrap_or_else(|| panic!("`{needle}` not in the text"));
    text[..at].matches('\n').count() + 1
}

/// 1-based line of the last occurrence of `needle` in `text`.
fn last_line_of(text: &str, needle: &str) -> usize {
    let at = text
        .rfind(needle)
        .unwrap_or_else(|| panic!("`{needle}` not in the text"));
    text[..at].matches('\n').count() + 1
}

/// The message of the refusal of `text` (panics if it is accepted).
fn refusal_with(text: &str, ov: Overrides) -> String {
    match scenario::parse(text, Path::new("bad.toml"), ov) {
        Ok(_) => panic!("accepted a bad scenario:\n{text}"),
        Err(e) => e.to_string(),
    }
}

fn refusal(text: &str) -> String {
    refusal_with(text, Overrides::default())
}

/// Asserts that `text` is refused naming `field` at the line holding `at` (if given) and saying
/// each of `words`.
fn check(text: &str, field: &str, at: Option<&str>, words: &[&str]) {
    let msg = refusal(text);
    assert_message(&msg, field, at.map(|a| line_of(text, a)), words);
}

fn assert_message(msg: &str, field: &str, line: Option<usize>, words: &[&str]) {
    assert!(msg.starts_with("bad.toml: "), "no file name in: {msg}");
    assert!(
        msg.contains(&format!(": {field} (line ")) || msg.contains(&format!(": {field}: ")),
        "field `{field}` not named in: {msg}"
    );
    match line {
        Some(l) => assert!(
            msg.contains(&format!("(line {l}, column ")),
            "line {l} not given in: {msg}"
        ),
        None => assert!(!msg.contains("(line "), "unexpected line in: {msg}"),
    }
    for w in words {
        assert!(msg.contains(w), "`{w}` not said in: {msg}");
    }
}

#[test]
fn the_assets_are_valid() {
    for name in [PAPER, SQUARE, "holonomic_square_nv.toml"] {
        let text = asset(name);
        if let Err(e) = scenario::parse(&text, Path::new(name), Overrides::default()) {
            panic!("{name} refused: {e}");
        }
    }
}

// --- syntax, unknown keys, missing fields, wrong types

#[test]
fn toml_syntax_error_gives_line() {
    let text = edit(PAPER, "k_d = 100.0", "k_d = [100.0");
    let msg = refusal(&text);
    assert!(msg.starts_with("bad.toml: "), "{msg}");
    assert!(msg.contains("line "), "{msg}");
}

/// Issue 34, item 6: text handed over from code is held to the file limit (8 MiB), as a file
/// read is, and so is a scenario with its fields set by path written in; `flotilla.load(text)`
/// aborted on 54 MB (an allocation failure), and a million robots set by path took 31 s and
/// 4.7 GB before "at most 100000".
#[test]
fn text_from_code_and_overridden_fields_are_held_to_the_file_limit() {
    let too_long = format!("{}\n# {}\n", asset(PAPER), "x".repeat(8 << 20));
    let msg = refusal(&too_long);
    assert_eq!(
        msg,
        "bad.toml: cannot read the scenario: holds more than 8388608 bytes; larger files are refused, read no further (limits::MAX_FILE_BYTES)"
    );
    let mut fields = scenario::FieldOverrides::default();
    fields.set("description", "x".repeat(8 << 20));
    let e = scenario::parse_with(
        &asset(PAPER),
        Path::new("paper.toml"),
        Overrides::default(),
        &fields,
    )
    .expect_err("too large with its override");
    assert_eq!(
        e.to_string(),
        "paper.toml: cannot read the scenario: with the fields set by path written in, it holds more than 8388608 bytes; larger files are refused, read no further (limits::MAX_FILE_BYTES)"
    );
}

/// Issue 34, item 7: a syntax error on a long line quotes a window around its column, not the
/// whole line (an 8 MB line gave 16 MB of message); a short line is quoted whole, as the parser
/// writes it.
#[test]
fn a_syntax_error_on_a_long_line_quotes_a_window_around_it() {
    let long = format!("name = \"{}\" ?\n", "x".repeat(4 << 20));
    let msg = refusal(&format!("{long}{}", asset(PAPER)));
    assert!(msg.len() < 1_000, "{} bytes: {}", msg.len(), &msg[..300]);
    assert!(
        msg.starts_with("bad.toml: TOML parse error at line 1, column "),
        "{msg}"
    );
    let column: usize = msg["bad.toml: TOML parse error at line 1, column ".len()..]
        .split('\n')
        .next()
        .and_then(|c| c.parse().ok())
        .expect("a column");
    assert!(column > 4 * 1024 * 1024, "{msg}");
    // the caret sits under the character at that column, in the quoted window
    let lines: Vec<&str> = msg.lines().collect();
    let quoted = lines[2].split_once(" | ").expect("the quoted line").1;
    let caret = lines[3].split_once(" | ").expect("the caret line").1;
    assert_eq!(
        quoted.chars().nth(caret.chars().count() - 1),
        long.chars().nth(column - 1),
        "{msg}"
    );
    assert!(quoted.starts_with('…'), "{msg}");

    // a short line: the parser's own message (and text beyond the file limit is not parsed,
    // below)
    let short = refusal(&edit(PAPER, "k_d = 100.0", "k_d = 100.0 ?"));
    assert!(short.contains("k_d = 100.0 ?"), "{short}");
}

#[test]
fn unknown_keys() {
    let t = edit(
        PAPER,
        "name = \"paper_circle\"",
        "name = \"paper_circle\"\ncolour = \"red\"",
    );
    check(
        &t,
        "colour",
        Some("colour"),
        &["unknown field `colour`", "expected one of"],
    );

    let t = edit(PAPER, "k_f = 1.0", "k_f = 1.0\nk_q = 1");
    check(
        &t,
        "controller.k_q",
        Some("k_q"),
        &["unknown field `k_q`", "`k_d`"],
    );

    let t = edit(PAPER, "dt_secs = 0.001", "dt_secs = 0.001\nsteps = 10");
    check(
        &t,
        "simulation.steps",
        Some("steps = 10"),
        &["unknown field `steps`"],
    );

    let t = edit(
        PAPER,
        "[[leaders]]\nrobot = 0",
        "[[leaders]]\nrobot = 0\nrole = 1",
    );
    check(
        &t,
        "leaders[0].role",
        Some("role"),
        &["unknown field `role`"],
    );

    let t = edit(
        PAPER,
        "[controller]",
        "[phyiscs]\ndt_secs = 0.001\n\n[controller]",
    );
    check(
        &t,
        "phyiscs",
        Some("[phyiscs]"),
        &["unknown field `phyiscs`"],
    );

    // inside sections whose layout depends on `kind`
    let t = edit(PAPER, "spacing_m = 0.3", "spacing_m = 0.3\nspacing = 0.3");
    check(
        &t,
        "graph.spacing",
        Some("spacing = "),
        &["unknown field `spacing`"],
    );

    let t = edit(
        PAPER,
        "radius_m = 0.125 }",
        "radius_m = 0.125, colour = 1 }",
    );
    check(
        &t,
        "robot.shape.colour",
        Some("colour"),
        &["unknown field `colour`"],
    );

    let t = edit(
        SQUARE,
        "{ i = 2, j = 3, spacing_m = 0.5 }",
        "{ i = 2, j = 3, spacing_m = 0.5, weight = 1 }",
    );
    check(
        &t,
        "graph.edges[2].weight",
        Some("weight"),
        &["unknown field `weight`"],
    );

    let t = edit(
        PAPER,
        "turn_rate_radps = 0.01 }",
        "turn_rate_radps = 0.01, accel = 0 }",
    );
    check(
        &t,
        "reference.segments[0].accel",
        Some("accel"),
        &["unknown field"],
    );
}

#[test]
fn missing_fields() {
    let t = edit(PAPER, "k_d = 100.0\n", "");
    check(
        &t,
        "controller.k_d",
        Some("[controller]"),
        &["missing field `k_d`"],
    );

    // an entry of an array of tables is located by its header
    let t = edit(PAPER, "pose = [1.45, -0.15, 1.77]", "velocity = [0.0, 0.0]");
    let line = line_of(&t, "velocity = [0.0") - 1;
    assert_message(
        &refusal(&t),
        "robots[1].pose",
        Some(line),
        &["missing field `pose`"],
    );

    let t = edit(PAPER, "spacing_m = 0.3\n", "");
    check(
        &t,
        "graph.spacing_m",
        Some("[graph]"),
        &["missing field `spacing_m`"],
    );

    let t = edit(
        SQUARE,
        "{ i = 2, j = 3, spacing_m = 0.5 }",
        "{ i = 2, j = 3 }",
    );
    check(
        &t,
        "graph.edges[2].spacing_m",
        Some("{ i = 2, j = 3 }"),
        &["missing field"],
    );

    let t = edit(
        PAPER,
        "[[leaders]]\nrobot = 0\n[[leaders]]\nrobot = 1\noffset_m = [0.0, -0.3]",
        "",
    );
    // absent from the top level: placed at line 1, where the top-level table begins
    assert_message(
        &refusal(&t),
        "leaders",
        Some(1),
        &["missing field `leaders`"],
    );

    // a whole section missing: placed at line 1 too, and the reason says it is a section
    for (section, header, next) in [
        ("simulation", "[simulation]\n", "# The robot of"),
        ("controller", "[controller]\n", "[adaptation]"),
    ] {
        let text = asset(PAPER);
        let from = text.find(header).expect("section");
        let to = text.find(next).expect("next section");
        let t = format!("{}{}", &text[..from], &text[to..]);
        assert_message(
            &refusal(&t),
            section,
            Some(1),
            &[
                &format!("missing field `{section}`"),
                &format!("a [{section}] section"),
            ],
        );
    }

    // optional in the file, required by the unicycle model
    let t = edit(PAPER, "k_w = 0.1\n", "");
    check(
        &t,
        "controller.k_w",
        Some("[controller]"),
        &["missing", "unicycle"],
    );
    let t = edit(PAPER, "half_track_m = 0.1\n", "");
    check(
        &t,
        "robot.half_track_m",
        Some("[robot]"),
        &["missing", "unicycle"],
    );
}

#[test]
fn wrong_types() {
    let t = edit(PAPER, "k_d = 100.0", "k_d = \"fast\"");
    check(
        &t,
        "controller.k_d",
        Some("k_d"),
        &["invalid type: string", "expected a number"],
    );

    let t = edit(PAPER, "duration_secs = 600.0", "duration_secs = \"600\"");
    check(
        &t,
        "simulation.duration_secs",
        Some("duration_secs"),
        &["invalid type"],
    );

    let t = edit(PAPER, "robot = 0", "robot = \"zero\"");
    check(&t, "leaders[0].robot", Some("\"zero\""), &["invalid type"]);

    let t = edit(
        PAPER,
        "pose = [0.8, -0.2, 1.27]",
        "pose = [0.8, \"x\", 1.27]",
    );
    check(
        &t,
        "robots[0].pose[1]",
        Some("\"x\""),
        &["invalid type", "a number"],
    );

    let t = edit(PAPER, "gamma = 20.0", "gamma = \"big\"");
    check(
        &t,
        "adaptation.gamma",
        Some("\"big\""),
        &["a number or an array of numbers"],
    );

    let t = edit(PAPER, "gamma = 20.0", "gamma = [20.0, true, 20.0]");
    check(
        &t,
        "adaptation.gamma[1]",
        Some("gamma"),
        &["invalid type: boolean"],
    );

    let t = edit(
        PAPER,
        "theta_hat0 = [10.0",
        "enabled = \"yes\"\ntheta_hat0 = [10.0",
    );
    check(&t, "adaptation.enabled", Some("enabled"), &["invalid type"]);

    let t = edit(
        PAPER,
        "pose = [0.8, -0.2, 1.27]",
        "pose = [0.8, -0.2, 1.27]\nvelocity = [1.0, 2.0, 3.0]",
    );
    check(
        &t,
        "robots[0].velocity",
        Some("velocity"),
        &["invalid length 3"],
    );

    // inside sections whose layout depends on `kind`
    let t = edit(PAPER, "spacing_m = 0.3", "spacing_m = \"0.3\"");
    check(
        &t,
        "graph.spacing_m",
        Some("spacing_m"),
        &["invalid type: string \"0.3\""],
    );

    let t = edit(PAPER, "speed_mps = 0.01", "speed_mps = \"slow\"");
    check(
        &t,
        "reference.segments[0].speed_mps",
        Some("\"slow\""),
        &["invalid type"],
    );

    let t = edit(SQUARE, "{ i = 0, j = 1,", "{ i = -1, j = 1,");
    check(
        &t,
        "graph.edges[0].i",
        Some("i = -1"),
        &["-1", "non-negative integer"],
    );

    let t = edit(
        PAPER,
        "start = [1.0, 0.0, 1.5707963267948966]",
        "start = [1.0, 0.0]",
    );
    check(
        &t,
        "reference.start",
        Some("start = "),
        &["invalid length 2"],
    );
}

#[test]
fn fixed_arrays_refuse_extra_values() {
    let t = edit(
        PAPER,
        "offset_m = [0.0, -0.3]",
        "offset_m = [0.0, -0.3, 0.0]",
    );
    check(
        &t,
        "leaders[1].offset_m",
        Some("offset_m = [0.0, -0.3, 0.0]"),
        &["invalid length 3", "exactly 2 numbers"],
    );

    let t = edit(
        PAPER,
        "start = [1.0, 0.0, 1.5707963267948966]",
        "start = [1.0, 0.0, 1.5707963267948966, 0.0]",
    );
    check(
        &t,
        "reference.start",
        Some("start = "),
        &["invalid length 4", "exactly 3 numbers"],
    );

    let t = edit(
        PAPER,
        "radius_m = 0.125 }",
        "radius_m = 0.125, offset_m = [0.0] }",
    );
    check(
        &t,
        "robot.shape.offset_m",
        Some("shape = "),
        &["invalid length 1"],
    );

    let obstacle = "\n[[obstacles]]\nposition_m = [3.0, 0.0, 1.0]\nshape = { kind = \"disc\", radius_m = 0.2 }\n";
    let t = format!("{}{obstacle}", asset(SQUARE));
    check(
        &t,
        "obstacles[0].position_m",
        Some("position_m = [3.0"),
        &["invalid length 3"],
    );
}

#[test]
fn unknown_kinds() {
    let t = edit(PAPER, "kind = \"complete\"", "kind = \"star\"");
    check(
        &t,
        "graph.kind",
        Some("\"star\""),
        &["unknown variant `star`", "`ring`"],
    );

    let t = edit(PAPER, "kind = \"paper\"", "kind = \"lennard_jones\"");
    check(
        &t,
        "potential.kind",
        Some("lennard_jones"),
        &["unknown variant", "`barrier`"],
    );

    let t = edit(
        PAPER,
        "kind = \"unicycle\"\nstart",
        "kind = \"circle\"\nstart",
    );
    check(
        &t,
        "reference.kind",
        Some("\"circle\""),
        &["unknown variant", "`waypoints`"],
    );

    let t = edit(
        PAPER,
        "kind = \"unicycle\"\nmass_kg",
        "kind = \"tank\"\nmass_kg",
    );
    check(
        &t,
        "robot.kind",
        Some("\"tank\""),
        &["unknown variant", "`point_mass`"],
    );

    let t = edit(PAPER, "kind = \"disc\"", "kind = \"circle\"");
    check(
        &t,
        "robot.shape.kind",
        Some("\"circle\""),
        &["unknown variant", "`polygon`"],
    );

    let t = edit(
        PAPER,
        "variant = \"without_neighbour_velocity\"",
        "variant = \"fast\"",
    );
    check(
        &t,
        "controller.variant",
        Some("\"fast\""),
        &["unknown variant"],
    );
}

// --- numbers

#[test]
fn non_finite_numbers_anywhere() {
    let cases: &[(&str, &str, &str, &str, &str)] = &[
        (PAPER, "k_d = 100.0", "k_d = nan", "controller.k_d", "nan"),
        (
            PAPER,
            "duration_secs = 600.0",
            "duration_secs = inf",
            "simulation.duration_secs",
            "inf",
        ),
        (
            PAPER,
            "mass_kg = 45.76",
            "mass_kg = -inf",
            "robot.mass_kg",
            "-inf",
        ),
        (
            PAPER,
            "bound = 50.0",
            "bound = +inf",
            "adaptation.bound",
            "+inf",
        ),
        (
            PAPER,
            "pose = [0.8, -0.2, 1.27]",
            "pose = [0.8, -0.2, inf]",
            "robots[0].pose[2]",
            "inf]",
        ),
        (
            PAPER,
            "gamma = 20.0",
            "gamma = [20.0, -nan, 20.0]",
            "adaptation.gamma[1]",
            "-nan",
        ),
        (
            PAPER,
            "[10.0, 0.0, 0.0]",
            "[10.0, 0.0, nan]",
            "adaptation.theta_hat0[2]",
            "nan]",
        ),
        (
            PAPER,
            "offset_m = [0.0, -0.3]",
            "offset_m = [0.0, -inf]",
            "leaders[1].offset_m[1]",
            "-inf",
        ),
        (
            PAPER,
            "radius_m = 0.125 }",
            "radius_m = nan }",
            "robot.shape.radius_m",
            "nan",
        ),
        (
            PAPER,
            "{ speed_mps = 0.01,",
            "{ speed_mps = -inf,",
            "reference.segments[0].speed_mps",
            "-inf",
        ),
        (
            PAPER,
            "start = [1.0,",
            "start = [inf,",
            "reference.start[0]",
            "inf",
        ),
        (
            PAPER,
            "spacing_m = 0.3",
            "spacing_m = nan",
            "graph.spacing_m",
            "nan",
        ),
        (
            PAPER,
            "repulsion = 10.0",
            "repulsion = 1e999",
            "potential.repulsion",
            "1e999",
        ),
        (
            SQUARE,
            "{ i = 1, j = 3, spacing_m = 0.7071067811865476 }",
            "{ i = 1, j = 3, spacing_m = nan }",
            "graph.edges[5].spacing_m",
            "nan }",
        ),
    ];
    for &(name, old, new, field, at) in cases {
        let t = edit(name, old, new);
        check(&t, field, Some(at), &["finite"]);
    }
}

#[test]
fn non_positive_gains() {
    let cases: &[(&str, &str, &str)] = &[
        ("k_d = 100.0", "k_d = 0.0", "controller.k_d"),
        ("k_d = 100.0", "k_d = -100.0", "controller.k_d"),
        ("k_f = 1.0", "k_f = 0", "controller.k_f"),
        ("k_f = 1.0", "k_f = -1.0", "controller.k_f"),
        ("k_w = 0.1", "k_w = 0.0", "controller.k_w"),
        ("k_r = 100.0", "k_r = -100.0", "controller.k_r"),
        ("gamma = 20.0", "gamma = 0.0", "adaptation.gamma"),
        ("gamma = 20.0", "gamma = -20.0", "adaptation.gamma"),
        (
            "gamma = 20.0",
            "gamma = [20.0, -1.0, 20.0]",
            "adaptation.gamma[1]",
        ),
        (
            "gamma = 20.0",
            "gamma = [20.0, 20.0, 0.0]",
            "adaptation.gamma[2]",
        ),
        ("bound = 50.0", "bound = 0.0", "adaptation.bound"),
        ("bound = 50.0", "bound = -50.0", "adaptation.bound"),
        (
            "attraction = 0.01",
            "attraction = 0.0",
            "potential.attraction",
        ),
    ];
    for &(old, new, field) in cases {
        let t = edit(PAPER, old, new);
        let key = new.split(" =").next().expect("key");
        check(&t, field, Some(&format!("{key} =")), &["must be > 0"]);
    }
    let t = edit(PAPER, "repulsion = 10.0", "repulsion = 0.001");
    check(
        &t,
        "potential.repulsion",
        Some("repulsion ="),
        &["must exceed"],
    );
}

#[test]
fn non_positive_masses() {
    let cases: &[(&str, &str, &str, &str)] = &[
        (PAPER, "mass_kg = 45.76", "mass_kg = 0.0", "robot.mass_kg"),
        (
            PAPER,
            "mass_kg = 45.76",
            "mass_kg = -45.76",
            "robot.mass_kg",
        ),
        (
            PAPER,
            "yaw_inertia_com_kgm2 = 0.3680919580419581",
            "yaw_inertia_com_kgm2 = 0.0",
            "robot.yaw_inertia_com_kgm2",
        ),
        (
            PAPER,
            "half_track_m = 0.1",
            "half_track_m = -0.1",
            "robot.half_track_m",
        ),
        (
            PAPER,
            "half_track_m = 0.1",
            "half_track_m = 0.0",
            "robot.half_track_m",
        ),
        (SQUARE, "mass_kg = 10.0", "mass_kg = -10.0", "robot.mass_kg"),
        (
            SQUARE,
            "pose = [1.6, 0.1]",
            "pose = [1.6, 0.1]\nmass_kg = 0.0",
            "robots[1].mass_kg",
        ),
        (
            SQUARE,
            "pose = [0.8, -0.5]",
            "pose = [0.8, -0.5]\nmass_kg = -3.0",
            "robots[3].mass_kg",
        ),
    ];
    for &(name, old, new, field) in cases {
        let t = edit(name, old, new);
        let at = new.lines().last().expect("line");
        check(&t, field, Some(at), &["must be > 0"]);
    }
    // a unicycle's mass comes from [robot]
    let t = edit(
        PAPER,
        "pose = [1.45, -0.15, 1.77]",
        "pose = [1.45, -0.15, 1.77]\nmass_kg = 40.0",
    );
    check(
        &t,
        "robots[1].mass_kg",
        Some("mass_kg = 40.0"),
        &["point masses"],
    );
}

// --- graph

#[test]
fn bad_edges() {
    let edge2 = "{ i = 2, j = 3, spacing_m = 0.5 }";
    let t = edit(SQUARE, edge2, "{ i = 2, j = 7, spacing_m = 0.5 }");
    check(
        &t,
        "graph.edges[2]",
        Some("j = 7"),
        &["robot 7", "does not exist", "4 robots"],
    );

    let t = edit(SQUARE, edge2, "{ i = 2, j = 2, spacing_m = 0.5 }");
    check(&t, "graph.edges[2]", Some("{ i = 2, j = 2"), &["self-loop"]);

    let last = "{ i = 1, j = 3, spacing_m = 0.7071067811865476 }";
    let t = edit(SQUARE, last, "{ i = 0, j = 1, spacing_m = 0.5 }");
    let line = last_line_of(&t, "{ i = 0, j = 1,");
    assert_message(
        &refusal(&t),
        "graph.edges[5]",
        Some(line),
        &["repeats edge 0"],
    );

    let t = edit(SQUARE, last, "{ i = 1, j = 0, spacing_m = 0.5 }");
    check(
        &t,
        "graph.edges[5]",
        Some("{ i = 1, j = 0"),
        &["repeats edge 0", "undirected"],
    );

    let t = edit(SQUARE, "{ i = 1, j = 2, spacing_m = 0.5 },\n", "");
    let t = edit_text(&t, "{ i = 3, j = 0, spacing_m = 0.5 },\n", "");
    let t = edit_text(
        &t,
        "{ i = 0, j = 2, spacing_m = 0.7071067811865476 },\n",
        "",
    );
    let t = edit_text(&t, &format!("{last},\n"), "");
    check(
        &t,
        "graph.edges",
        Some("edges = ["),
        &["not connected", "[2, 3]"],
    );

    let t = edit(SQUARE, edge2, "{ i = 2, j = 3, spacing_m = 0.0 }");
    check(
        &t,
        "graph.edges[2]",
        Some("spacing_m = 0.0"),
        &["spacing", "> 0"],
    );

    let t = edit(PAPER, "spacing_m = 0.3", "spacing_m = -0.3");
    check(&t, "graph.spacing_m", Some("spacing_m"), &["> 0"]);
}

// --- leaders

#[test]
fn bad_leaders() {
    let t = edit(
        PAPER,
        "offset_m = [0.0, -0.3]",
        "offset_m = [0.0, -0.3]\n[[leaders]]\nrobot = 2\noffset_m = [0.0, 0.3]\n[[leaders]]\nrobot = 2",
    );
    check(
        &t,
        "leaders",
        Some("[[leaders]]"),
        &["4 leaders for 3 robots", "at most one per robot"],
    );

    let t = edit(PAPER, "robot = 0", "robot = 3");
    check(
        &t,
        "leaders[0].robot",
        Some("robot = 3"),
        &["is 3", "does not exist", "3 robots"],
    );

    let t = edit(PAPER, "robot = 1", "robot = 0");
    let line = last_line_of(&t, "robot = 0");
    assert_message(
        &refusal(&t),
        "leaders[1].robot",
        Some(line),
        &["robot 0 already tracks virtual leader 1"],
    );

    let t = edit(
        PAPER,
        "\n[[leaders]]\nrobot = 0\n[[leaders]]\nrobot = 1\noffset_m = [0.0, -0.3]",
        "",
    );
    let t = edit_text(
        &t,
        "name = \"paper_circle\"",
        "name = \"paper_circle\"\nleaders = []",
    );
    check(
        &t,
        "leaders",
        Some("leaders = []"),
        &["at least one leader"],
    );
}

/// Issue 34, item 2: the step budget counts robots. `swarm_1000` at a physics step of 1 ns for
/// 1 s (10⁹ steps, within the 2·10⁹ of the step count alone) passed `check` and would take
/// days; the physics plant refuses it naming the step and the robot-steps.
#[test]
fn the_step_budget_counts_robot_steps() {
    let text = std::fs::read_to_string(crate::scenario("swarm_1000.toml")).expect("swarm");
    let tiny = |dt: f64| Overrides {
        duration_secs: Some(1.0),
        physics_dt_secs: Some(dt),
        output_every_secs: Some(1.0),
        ..Default::default()
    };
    let m = scenario::parse(&text, Path::new("swarm_1000.toml"), tiny(1e-9)).expect("loads");
    let e = PlantKind::Physics
        .check(&m)
        .expect_err("refused")
        .to_string();
    assert!(
        e.contains("physics.dt_secs") && e.contains("1.000e12 robot-steps (1000 robots × 1.000e9 steps for 1 s); at most 1e11 robot-steps"),
        "{e}"
    );
    // the same step for 3 robots is within the budget
    let paper = scenario::parse(&asset(PAPER), Path::new("paper.toml"), tiny(1e-9)).expect("loads");
    assert_eq!(PlantKind::Physics.check(&paper), Ok(()));
}

/// The field, place and reason of a validation refusal (panics on any other error).
fn invalid_parts(e: &scenario::ScenarioError) -> (&str, Option<(usize, usize)>, &str) {
    match e {
        scenario::ScenarioError::Invalid {
            field,
            line_col,
            reason,
            ..
        } => (field, *line_col, reason),
        other => panic!("{other:?}"),
    }
}

/// Issue 34, item 2: only the step of the plant that runs is held to the budget. A kinematic
/// (or ideal) run does not take `physics.dt_secs`, so a physics step of 1e-12 s does not refuse
/// it (it was refused, at "line 1, column 1" when only `--set` wrote the field); the physics
/// plant refuses it, and so does `check` unless it is told the plant.
#[test]
fn only_the_step_of_the_plant_that_runs_is_budgeted() {
    let m = flotilla::load(
        &crate::scenario(PAPER),
        Overrides {
            duration_secs: Some(1.0),
            ..Default::default()
        },
    )
    .expect("paper");
    let mut tiny = scenario::FieldOverrides::default();
    tiny.set("physics.dt_secs", 1e-12);
    let m = m
        .with_fields(&tiny)
        .expect("a step no plant that runs takes is not refused");
    assert_eq!(PlantKind::Kinematic.check(&m), Ok(()));
    assert_eq!(PlantKind::Ideal.check(&m), Ok(()));
    let e = PlantKind::Physics.check(&m).expect_err("refused");
    let (field, line_col, reason) = invalid_parts(&e);
    assert_eq!(field, "physics.dt_secs");
    // set by path: the value is not in the file, so no place in it
    assert_eq!(line_col, None, "{e}");
    assert!(reason.contains("1.000e12 steps for 1 s"), "{reason}");
    // the kinematic run runs; the physics run is refused before anything is written
    let dir = tempfile::tempdir().expect("tempdir");
    let out = |plant: &str| {
        let d = dir.path().join(plant);
        let o = flotilla(&[
            "run",
            "assets/scenarios/paper_circle.toml",
            "--set",
            "physics.dt_secs=1e-12",
            "--duration",
            "1",
            "--quiet",
            "--plant",
            plant,
            "--out",
            d.to_str().expect("utf-8"),
        ]);
        (o, d)
    };
    let (kin, d) = out("kinematic");
    assert!(kin.status.success(), "{}", stderr(&kin));
    assert!(d.join("metrics.json").is_file());
    let (phys, d) = out("physics");
    assert_eq!(phys.status.code(), Some(2), "{}", stderr(&phys));
    assert!(
        stderr(&phys).contains("physics.dt_secs: gives 1.000e12 steps"),
        "{}",
        stderr(&phys)
    );
    assert!(!d.exists(), "nothing written for a refused run");
    // `check` answers for every plant unless it is told one
    let file = dir.path().join("tiny.toml");
    std::fs::write(&file, asset(PAPER) + "\n[physics]\ndt_secs = 1e-12\n").expect("write");
    let f = file.to_str().expect("utf-8");
    let all = flotilla(&["check", f]);
    assert_eq!(all.status.code(), Some(2), "{}", stderr(&all));
    assert!(
        stderr(&all).contains("physics.dt_secs (line ")
            && stderr(&all)
                .contains("(the step of the physics plant; `flotilla check --plant NAME`"),
        "{}",
        stderr(&all)
    );
    let kin = flotilla(&["check", f, "--plant", "kinematic"]);
    assert!(kin.status.success(), "{}", stderr(&kin));
}

/// Issue 34, item 8: a table that only a `--set` path created has no place in the file either
/// (`safety.cbf`, unknown, was placed at "line 1, column 1" of a file without `[safety]`).
#[test]
fn a_table_only_an_override_wrote_has_no_line_and_column() {
    let m = flotilla::load(&crate::scenario(PAPER), Overrides::default()).expect("paper");
    let mut set = scenario::FieldOverrides::default();
    set.set("safety.cbf.gamma", 1.0);
    let e = m.with_fields(&set).expect_err("refused");
    let (field, line_col, reason) = invalid_parts(&e);
    assert_eq!(field, "safety.cbf");
    assert_eq!(line_col, None, "{e}");
    assert!(reason.contains("unknown field `cbf`"), "{reason}");
    // a field of the file keeps its place when a path writes another table
    let text = edit(PAPER, "k_f = 1.0", "k_f = -1.0");
    let mut other = scenario::FieldOverrides::default();
    other.set("physics.friction", 0.5);
    let e = scenario::parse_with(&text, Path::new("p.toml"), Overrides::default(), &other)
        .expect_err("refused");
    let at = line_of(&text, "k_f = -1.0");
    assert!(
        matches!(&e, scenario::ScenarioError::Invalid { field, line_col: Some((l, 7)), .. } if field == "controller.k_f" && *l == at),
        "{e}"
    );
}

/// Issue 34, item 1: a non-neighbour cutoff that puts more than 10⁷ pairs of robots within it
/// at the start is refused at load (10¹² m with 100,000 robots passed `check`, and one
/// kinematic step ran for more than 300 s); the lattice's own cutoff passes.
#[test]
fn a_cutoff_that_holds_every_pair_is_refused() {
    let m = scenario::lattice(5000).expect("lattice");
    let mut huge = scenario::FieldOverrides::default();
    huge.set("avoidance.robot_cutoff_m", 1e12);
    let started = std::time::Instant::now();
    let e = m.with_fields(&huge).expect_err("refused").to_string();
    assert!(
        e.contains("avoidance.robot_cutoff_m")
            && e.contains("more than 10000000 pairs of the 5000 robots start within it"),
        "{e}"
    );
    assert!(started.elapsed().as_secs() < 30, "{:?}", started.elapsed());
    let mut near = scenario::FieldOverrides::default();
    near.set("avoidance.robot_cutoff_m", 1.0);
    assert!(m.with_fields(&near).is_ok());
}

/// The asset `name` with a `[safety]` section of the CBF filter and `extra` in it.
fn with_cbf(name: &str, extra: &str) -> String {
    format!("{}\n[safety]\nfilter = \"cbf\"\n{extra}", asset(name))
}

fn accepted(text: &str) -> bool {
    scenario::parse(text, Path::new("ok.toml"), Overrides::default()).is_ok()
}

/// Issue "Safety that still gets there", item 5: a CBF gain whose discrete-time condition fails
/// at the step every plant samples the filter at is refused at load. Linear: `γ·dt ≥ 1`
/// (`h_{k+1} ≥ (1 − γ dt) h_k`; the kinematic plant reached h < 0 at γ = 10⁴ /s, dt = 1 ms).
/// Cubic: `γ·dt·h_reach² ≥ 1`, with `h_reach = (D + 2 v_max dt)² − D²` = 1.004·10⁻³ m² here
/// (D = 0.25 m, v_max = 1 m/s, dt = 1 ms), so `γ < 9.92·10⁸`. The shorter of
/// `simulation.dt_secs` and the physics control period decides; a gain that breaks only the
/// slower plant's step is judged per plant (README) and accepted.
#[test]
fn a_cbf_gain_that_breaks_the_sampled_certificate_is_refused() {
    let text = with_cbf(SQUARE, "gamma = 1000.0\n");
    check(
        &text,
        "safety.gamma",
        Some("gamma = 1000.0"),
        &[
            "γ·dt = 1.0000 ≥ 1 with dt = 0.001 s (simulation.dt_secs)",
            "h_{k+1} ≥ (1 − γ·dt)·h_k",
            "γ must be below 1.0000e3 /s",
        ],
    );
    assert!(accepted(&with_cbf(SQUARE, "gamma = 999.0\n")));
    // the physics plant sampled every 10 ms: γ = 500 /s breaks its step only, not the
    // kinematic plant's
    let slow = |g: &str| {
        format!(
            "{}\n[physics]\ncontrol_period_secs = 0.01\n",
            with_cbf(SQUARE, g)
        )
    };
    assert!(accepted(&slow("gamma = 500.0\n")));
    check(
        &slow("gamma = 1000.0\n"),
        "safety.gamma",
        Some("gamma = 1000.0"),
        &[
            "with dt = 0.001 s (simulation.dt_secs)",
            "the physics control period, 0.01 s",
        ],
    );
    // the other way round: the ideal and kinematic step 10 ms, the physics plant's 1 ms decides
    let coarse = edit_text(
        &with_cbf(SQUARE, "gamma = 1000.0\n"),
        "dt_secs = 0.001",
        "dt_secs = 0.01",
    );
    check(
        &coarse,
        "safety.gamma",
        Some("gamma = 1000.0"),
        &["with dt = 0.001 s (the physics control period)"],
    );
    assert!(accepted(&coarse.replace("gamma = 1000.0", "gamma = 500.0")));
    // cubic
    let cubic = |g: &str| with_cbf(SQUARE, &format!("class_k = \"cubic\"\ngamma = {g}\n"));
    check(
        &cubic("1e9"),
        "safety.gamma",
        Some("gamma = 1e9"),
        &[
            "γ·dt·h_reach²",
            "1.004e-3 m²",
            "h_k·(1 − γ·dt·h_k²)",
            "/(s·m⁴)",
        ],
    );
    assert!(accepted(&cubic("9.9e8")));
}

/// Item 5: a unicycle's look-ahead below 10⁻⁶ of its half-track is refused (1e-50 m made the
/// rounding of a 1-cm/s speed ask for 10³² m/s, and the run diverged at the first step); point
/// masses have no look-ahead, and are not held to it.
#[test]
fn a_look_ahead_below_the_minimum_is_refused() {
    check(
        &with_cbf(PAPER, "look_ahead_m = 1e-50\n"),
        "safety.look_ahead_m",
        Some("look_ahead_m = 1e-50"),
        &[
            "is 1e-50 m; at least 1e-7 m",
            "half-track b = 0.1 m",
            "MIN_LOOK_AHEAD_FRACTION",
        ],
    );
    assert!(accepted(&with_cbf(PAPER, "look_ahead_m = 1e-7\n")));
    assert!(accepted(&with_cbf(SQUARE, "look_ahead_m = 1e-50\n")));
}

/// Item 5: a sensing radius that puts more than 10⁵ pairs of robots within it at the start is
/// refused at load, counted as the non-neighbour cutoff's pairs are (`swarm_1000` at 10 m:
/// 377,948 pairs, and a 0.1-s run took 335 s of CPU against 0.58 s at the default 1 m).
#[test]
fn a_sensing_radius_that_holds_too_many_pairs_is_refused() {
    let text = with_cbf("swarm_1000.toml", "sensing_radius_m = 10.0\n");
    let started = std::time::Instant::now();
    check(
        &text,
        "safety.sensing_radius_m",
        Some("sensing_radius_m = 10.0"),
        &[
            "is 10 m: more than 100000 pairs of the 1000 robots start within it",
            "MAX_SENSED_PAIRS",
        ],
    );
    assert!(started.elapsed().as_secs() < 30, "{:?}", started.elapsed());
    // 62,754 pairs at 3 m
    assert!(accepted(&with_cbf(
        "swarm_1000.toml",
        "sensing_radius_m = 3.0\n"
    )));
}

#[test]
fn leader_offsets_must_match_the_spacing() {
    // (8): two leaders that are neighbours must be d_ij apart
    let t = edit(SQUARE, "offset_m = [0.0, -0.5]", "offset_m = [0.0, -0.6]");
    check(
        &t,
        "leaders[1].offset_m",
        Some("offset_m = [0.0, -0.6]"),
        &[
            "(8)",
            "robots 0 and 1",
            "0.5 m",
            "0.6 m apart",
            "graph.edges[0]",
        ],
    );

    let t = edit(PAPER, "offset_m = [0.0, -0.3]", "offset_m = [0.0, -0.4]");
    check(
        &t,
        "leaders[1].offset_m",
        Some("offset_m = [0.0, -0.4]"),
        &["(8)", "0.3 m", "0.4 m apart", "graph.spacing_m"],
    );

    // the default offset [0, 0] puts both virtual leaders on the same point
    let t = edit(PAPER, "offset_m = [0.0, -0.3]", "");
    check(
        &t,
        "leaders[1].offset_m",
        Some("[[leaders]]\nrobot = 1"),
        &["(8)", "0 m apart"],
    );
}

// --- time

#[test]
fn bad_durations_and_steps() {
    // 1e7 s is accepted as a duration, but not in 1e10 steps: the plants that take the step
    // (ideal, kinematic) refuse it, naming it where it is written
    let text = edit(PAPER, "duration_secs = 600.0", "duration_secs = 1e7");
    let m = scenario::parse(&text, Path::new("bad.toml"), Overrides::default()).expect("loads");
    for plant in [PlantKind::Ideal, PlantKind::Kinematic] {
        let msg = plant.check(&m).expect_err("refused").to_string();
        assert_message(
            &msg,
            "simulation.dt_secs",
            Some(line_of(&text, "dt_secs = 0.001")),
            &["1.000e10 steps for 10000000 s"],
        );
    }
    let cases: &[(&str, &str, &str, &str)] = &[
        (
            "duration_secs = 600.0",
            "duration_secs = 0.0",
            "simulation.duration_secs",
            "must be > 0",
        ),
        (
            "duration_secs = 600.0",
            "duration_secs = -600.0",
            "simulation.duration_secs",
            "must be > 0",
        ),
        (
            "duration_secs = 600.0",
            "duration_secs = 1e9",
            "simulation.duration_secs",
            "not a sensible run",
        ),
        (
            "dt_secs = 0.001",
            "dt_secs = 0.0",
            "simulation.dt_secs",
            "must be > 0",
        ),
        (
            "dt_secs = 0.001",
            "dt_secs = -0.001",
            "simulation.dt_secs",
            "must be > 0",
        ),
        (
            "dt_secs = 0.001",
            "dt_secs = 1.0",
            "simulation.dt_secs",
            "absurd",
        ),
        (
            "output_every_secs = 1.0",
            "output_every_secs = 0.0",
            "simulation.output_every_secs",
            "> 0",
        ),
        (
            "output_every_secs = 1.0",
            "output_every_secs = 1000.0",
            "simulation.output_every_secs",
            "at most the duration",
        ),
        (
            "output_every_secs = 1.0",
            "output_every_secs = 1.0005",
            "simulation.output_every_secs",
            "not a whole multiple of the step",
        ),
        (
            "duration_secs = 600.0",
            "duration_secs = 600.0005",
            "simulation.duration_secs",
            "not a whole multiple",
        ),
    ];
    for &(old, new, field, word) in cases {
        let t = edit(PAPER, old, new);
        let at = if field == "simulation.dt_secs" {
            "dt_secs ="
        } else {
            new
        };
        check(&t, field, Some(at), &[word]);
    }

    let physics = |body: &str| {
        edit(
            PAPER,
            "[controller]",
            &format!("[physics]\n{body}\n\n[controller]"),
        )
    };
    let t = physics("dt_secs = 0.0");
    let line = last_line_of(&t, "dt_secs = 0.0");
    assert_message(
        &refusal(&t),
        "physics.dt_secs",
        Some(line),
        &["must be > 0"],
    );
    let t = physics("dt_secs = 0.3");
    check(&t, "physics.dt_secs", Some("dt_secs = 0.3"), &["absurd"]);
    let t = physics("dt_secs = 0.001\ncontrol_period_secs = 0.0015");
    check(
        &t,
        "physics.control_period_secs",
        Some("control_period_secs"),
        &["whole multiple"],
    );
}

// --- poses, estimates, bounds, shapes, references

#[test]
fn wrong_number_of_values() {
    let t = edit(
        PAPER,
        "pose = [1.1, -0.6, 1.5707963267948966]",
        "pose = [1.1, -0.6]",
    );
    check(
        &t,
        "robots[2].pose",
        Some("pose = [1.1, -0.6]"),
        &["has 2 values", "expected 3"],
    );

    let t = edit(SQUARE, "pose = [0.9, -0.1]", "pose = [0.9, -0.1, 0.0]");
    check(
        &t,
        "robots[0].pose",
        Some("pose = [0.9"),
        &["has 3 values", "expected 2"],
    );

    let t = edit(
        PAPER,
        "theta_hat0 = [10.0, 0.0, 0.0]",
        "theta_hat0 = [10.0, 0.0]",
    );
    check(
        &t,
        "adaptation.theta_hat0",
        Some("theta_hat0"),
        &["has 2 values", "3 parameter"],
    );

    let t = edit(SQUARE, "theta_hat0 = [5.0]", "theta_hat0 = [5.0, 0.0]");
    check(
        &t,
        "adaptation.theta_hat0",
        Some("theta_hat0"),
        &["has 2 values", "1 parameter"],
    );

    let t = edit(
        PAPER,
        "pose = [1.45, -0.15, 1.77]",
        "pose = [1.45, -0.15, 1.77]\ntheta_hat0 = [10.0]",
    );
    check(
        &t,
        "robots[1].theta_hat0",
        Some("theta_hat0 = [10.0]"),
        &["has 1 values", "3 parameter"],
    );

    let t = edit(PAPER, "gamma = 20.0", "gamma = [20.0, 20.0]");
    check(&t, "adaptation.gamma", Some("gamma"), &["has 2 values"]);
}

#[test]
fn projection_bound() {
    // θ* = (22.02, 0.86, 7.94), |θ*| ≈ 23.4
    let t = edit(PAPER, "bound = 50.0", "bound = 20.0");
    check(&t, "adaptation.bound", Some("bound"), &["M_θ > |θ*|"]);

    let t = edit(
        PAPER,
        "theta_hat0 = [10.0, 0.0, 0.0]",
        "theta_hat0 = [60.0, 0.0, 0.0]",
    );
    check(
        &t,
        "adaptation.theta_hat0",
        Some("theta_hat0"),
        &["|θ̂(0)| = 60", "outside the projection ball"],
    );

    let t = edit(
        PAPER,
        "pose = [1.1, -0.6, 1.5707963267948966]",
        "pose = [1.1, -0.6, 1.5707963267948966]\ntheta_hat0 = [0.0, 0.0, 51.0]",
    );
    check(
        &t,
        "robots[2].theta_hat0",
        Some("theta_hat0 = [0.0"),
        &["outside the projection ball"],
    );

    let t = edit(SQUARE, "bound = 50.0", "bound = 9.0");
    check(&t, "adaptation.bound", Some("bound"), &["|θ*| = 10"]);
}

#[test]
fn bad_polygons() {
    let shape = "shape = { kind = \"disc\", radius_m = 0.125 }";
    let dented = "shape = { kind = \"polygon\", vertices_m = [[0.1, -0.1], [0.1, 0.1], [0.0, 0.0], [-0.1, 0.1], [-0.1, -0.1]] }";
    let t = edit(PAPER, shape, dented);
    check(
        &t,
        "robot.shape.vertices_m",
        Some("vertices_m"),
        &["convex", "counter-clockwise"],
    );

    let clockwise = "shape = { kind = \"polygon\", vertices_m = [[0.1, 0.1], [0.1, -0.1], [-0.1, -0.1], [-0.1, 0.1]] }";
    let t = edit(PAPER, shape, clockwise);
    check(
        &t,
        "robot.shape.vertices_m",
        Some("vertices_m"),
        &["counter-clockwise"],
    );

    let obstacle = "\n[[obstacles]]\nposition_m = [3.0, 0.0]\nshape = { kind = \"polygon\", vertices_m = [[0.0, 0.0], [1.0, 0.0]] }\n";
    let t = format!("{}{obstacle}", asset(SQUARE));
    check(
        &t,
        "obstacles[0].shape.vertices_m",
        Some("vertices_m"),
        &["at least 3 vertices"],
    );

    let t = edit(PAPER, shape, "shape = { kind = \"disc\", radius_m = 0.0 }");
    check(
        &t,
        "robot.shape.radius_m",
        Some("radius_m"),
        &["must be > 0"],
    );
}

#[test]
fn waypoint_times_must_increase() {
    let unicycle = "kind = \"unicycle\"\nstart = [1.0, 0.0, 1.5707963267948966]\nsegments = [{ speed_mps = 0.01, turn_rate_radps = 0.01 }]";
    let waypoints = |rows: &str| {
        edit(
            PAPER,
            unicycle,
            &format!("kind = \"waypoints\"\npoints = [\n{rows}\n]"),
        )
    };
    let ok = waypoints("  [0.0, 1.0, 0.0],\n  [300.0, 0.0, 1.0],\n  [600.0, -1.0, 0.0],");
    scenario::parse(&ok, Path::new("ok.toml"), Overrides::default()).expect("valid waypoints");

    let t = waypoints("  [0.0, 1.0, 0.0],\n  [300.0, 0.0, 1.0],\n  [300.0, -1.0, 0.0],");
    check(
        &t,
        "reference.points[2]",
        Some("[300.0, -1.0"),
        &["300 s does not follow 300 s", "increase strictly"],
    );

    let t = waypoints("  [0.0, 1.0, 0.0],\n  [-10.0, 0.0, 1.0],");
    check(
        &t,
        "reference.points[1]",
        Some("[-10.0"),
        &["increase strictly"],
    );

    let t = edit(
        PAPER,
        "segments = [{ speed_mps = 0.01,",
        "segments = [{ duration_secs = 0.0, speed_mps = 0.01,",
    );
    check(
        &t,
        "reference.segments[0].duration_secs",
        Some("segments"),
        &["must be > 0"],
    );
}

// --- command-line overrides name the flag

#[test]
fn overrides_name_the_flag() {
    let text = asset(PAPER);
    let cases: &[(Overrides, &str, &str)] = &[
        (
            Overrides {
                dt_secs: Some(0.0),
                ..Default::default()
            },
            "--dt (overrides simulation.dt_secs)",
            "must be > 0",
        ),
        (
            Overrides {
                dt_secs: Some(-0.001),
                ..Default::default()
            },
            "--dt (overrides simulation.dt_secs)",
            "must be > 0",
        ),
        (
            Overrides {
                dt_secs: Some(f64::NAN),
                ..Default::default()
            },
            "--dt (overrides simulation.dt_secs)",
            "must be > 0",
        ),
        (
            Overrides {
                dt_secs: Some(0.5),
                ..Default::default()
            },
            "--dt (overrides simulation.dt_secs)",
            "absurd",
        ),
        (
            Overrides {
                dt_secs: Some(0.0003),
                ..Default::default()
            },
            "--dt (overrides simulation.dt_secs)",
            "not a whole multiple",
        ),
        (
            Overrides {
                dt_secs: Some(0.0),
                dt_is_physics: true,
                ..Default::default()
            },
            "--dt (overrides physics.dt_secs)",
            "must be > 0",
        ),
        (
            Overrides {
                duration_secs: Some(-5.0),
                ..Default::default()
            },
            "--duration (overrides simulation.duration_secs)",
            "must be > 0",
        ),
        (
            Overrides {
                duration_secs: Some(0.0),
                ..Default::default()
            },
            "--duration (overrides simulation.duration_secs)",
            "must be > 0",
        ),
        (
            Overrides {
                duration_secs: Some(f64::INFINITY),
                ..Default::default()
            },
            "--duration (overrides simulation.duration_secs)",
            "not a sensible run",
        ),
        (
            Overrides {
                duration_secs: Some(600.0005),
                ..Default::default()
            },
            "--duration (overrides simulation.duration_secs)",
            "not a whole multiple",
        ),
    ];
    for &(ov, field, word) in cases {
        let msg = refusal_with(&text, ov);
        assert_message(&msg, field, None, &[word]);
    }
    // a valid override is accepted
    let ov = Overrides {
        duration_secs: Some(5.0),
        dt_secs: Some(0.002),
        dt_is_physics: false,
        ..Default::default()
    };
    let m = scenario::parse(&text, Path::new("ok.toml"), ov).expect("valid overrides");
    assert_eq!((m.duration(), m.dt()), (5.0, 0.002));
}

// --- the command line

fn flotilla(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("flotilla runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn cli_refuses_bad_files_with_exit_code_2() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("bad.toml");
    let text = edit(PAPER, "k_f = 1.0", "k_f = 1.0\nk_q = 1");
    std::fs::write(&bad, &text).expect("write");
    let bad_s = bad.to_str().expect("utf-8 path");
    let line = line_of(&text, "k_q");
    let out = dir.path().join("out");
    let out_s = out.to_str().expect("utf-8 path");

    for args in [vec!["check", bad_s], vec!["run", bad_s, "--out", out_s]] {
        let o = flotilla(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{err}");
        assert!(err.contains(bad_s), "{err}");
        assert!(err.contains("controller.k_q"), "{err}");
        assert!(err.contains(&format!("line {line}")), "{err}");
        assert!(err.contains("unknown field"), "{err}");
    }
    assert!(
        !out.exists(),
        "a refused run must not create its output folder"
    );

    // a validation error
    std::fs::write(&bad, edit(PAPER, "k_d = 100.0", "k_d = -1.0")).expect("write");
    let o = flotilla(&["check", bad_s]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("controller.k_d") && err.contains("must be > 0"),
        "{err}"
    );

    // a missing file
    let missing = dir.path().join("nowhere.toml");
    let missing_s = missing.to_str().expect("utf-8 path");
    for args in [
        vec!["check", missing_s],
        vec!["run", missing_s, "--out", out_s],
    ] {
        let o = flotilla(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(missing_s) && err.contains("cannot read"),
            "{err}"
        );
    }
}

#[test]
fn cli_refuses_bad_flags_with_exit_code_2() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let out_s = out.to_str().expect("utf-8 path");
    let paper = "assets/scenarios/paper_circle.toml";
    for (args, flag) in [
        (vec!["run", paper, "--dt", "0", "--out", out_s], "--dt"),
        (
            vec![
                "run", paper, "--plant", "physics", "--dt", "0", "--out", out_s,
            ],
            "--dt",
        ),
        (
            vec!["run", paper, "--duration=-5", "--out", out_s],
            "--duration",
        ),
    ] {
        let o = flotilla(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(paper), "{err}");
        assert!(err.contains(flag) && err.contains("must be > 0"), "{err}");
    }
    assert!(
        !out.exists(),
        "a refused run must not create its output folder"
    );
}

#[test]
fn cli_accepts_a_valid_scenario() {
    let o = flotilla(&["check", "assets/scenarios/paper_circle.toml"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("ok") && out.contains("paper_circle"), "{out}");
}

/// A run whose state diverges stops with the robot, the time and the quantity (exit 1, not 2:
/// the input was valid), and keeps what it wrote.
#[test]
fn a_diverging_run_stops_and_keeps_its_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    // K_D/m = 1e4 1/s with dt = 0.01 s: far outside RK4's stability region
    let text = std::fs::read_to_string(crate::scenario("holonomic_square.toml"))
        .expect("asset")
        .replace("k_d = 100.0", "k_d = 100000.0")
        .replace("dt_secs = 0.001", "dt_secs = 0.01");
    let scen = dir.path().join("diverge.toml");
    std::fs::write(&scen, text).expect("write");
    let out_dir = dir.path().join("out");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .args([
            "run",
            scen.to_str().expect("utf-8"),
            "--quiet",
            "--out",
            out_dir.to_str().expect("utf-8"),
        ])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    // the speed passes any sensible scale (limits::MAX_SPEED_MPS) after one step, long before
    // it becomes non-finite (at t = 0.4 s, before divergence was checked)
    assert!(
        err.contains("robot 0") && err.contains("diverged") && err.contains("t = 0.01 s"),
        "{err}"
    );
    let csv = std::fs::read_to_string(out_dir.join("trajectory.csv")).expect("kept");
    assert!(csv.lines().count() > 1, "the rows before the stop are kept");
    let metrics = std::fs::read_to_string(out_dir.join("metrics.json")).expect("kept");
    assert!(
        metrics.contains("\"status\": \"stopped: robot 0"),
        "{metrics}"
    );
    assert!(!out_dir.join("trajectory.csv.partial").exists());
}

/// `--set PATH=VALUE` is the studies' `[set]` on the command line: the run is the one of the
/// file with the field written in, to the byte; a refused value, a path that reaches nothing
/// and a malformed setting each exit 2 naming the path.
#[test]
fn set_on_the_command_line_is_the_field_written_in_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let edited = dir.path().join("paper_circle.toml");
    std::fs::write(&edited, edit(PAPER, "k_f = 1.0", "k_f = 2.0")).expect("write");
    let run = |scenario: &Path, out: &str, extra: &[&str]| -> Output {
        Command::new(env!("CARGO_BIN_EXE_flotilla"))
            .arg("run")
            .arg(scenario)
            .args(["--duration", "2", "--quiet", "--out"])
            .arg(dir.path().join(out))
            .args(extra)
            .output()
            .expect("runs")
    };
    assert!(run(&edited, "file", &[]).status.success());
    let set = run(
        &crate::scenario(PAPER),
        "set",
        &["--set", "controller.k_f=2.0"],
    );
    assert!(
        set.status.success(),
        "{}",
        String::from_utf8_lossy(&set.stderr)
    );
    let csv = |out: &str| std::fs::read(dir.path().join(out).join("trajectory.csv")).expect("csv");
    assert_eq!(csv("file"), csv("set"));
    // and it changes the run: k_f = 1.0 is the file's own value
    assert!(run(&crate::scenario(PAPER), "plain", &[]).status.success());
    assert_ne!(csv("plain"), csv("set"));

    for (setting, says) in [
        (
            "robot.mass_kg=-1",
            "paper_circle.toml: robot.mass_kg: is -1; it must be > 0",
        ),
        ("controller.kf=2", "controller.kf: unknown field `kf`"),
        (
            "robots[7].pose=[1,2,3]",
            "robots[7].pose: `robots[7]` does not exist: the scenario has 3 entries",
        ),
        ("k_f", "`k_f` is not PATH=VALUE"),
        ("controller.k_f=[1,", "`[1,` is not a TOML value"),
        // issue 34, item 8: TOML after the value was dropped, and the run went on (exit 0)
        (
            "controller.k_f=2.0\n[controller]\nk_w=-5",
            "is not one TOML value: it goes on after the value with `controller`",
        ),
    ] {
        let o = run(&crate::scenario(PAPER), "refused", &["--set", setting]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{setting}: {err}");
        assert!(err.contains(says), "{setting}: {err}");
        assert!(!dir.path().join("refused").join("trajectory.csv").exists());
    }
}
