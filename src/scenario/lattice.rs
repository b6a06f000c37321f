//! A generated scenario: a square lattice of the paper's unicycles, for runs at scale.

use std::path::Path;

use super::{Model, Overrides, ScenarioError, parse};

/// A square lattice of `n ≥ 2` unicycles of the paper's model, 4-neighbour graph at 0.5 m, two
/// leaders on a slow circle, all at rest slightly off the lattice (the scenario of
/// `benches/plants.rs`, `flotilla bench` and the scale example).
///
/// ```
/// let m = flotilla::scenario::lattice(100)?;
/// assert_eq!((m.len(), m.graph().edges().len()), (100, 180));
/// # Ok::<(), flotilla::ScenarioError>(())
/// ```
pub fn lattice(n: usize) -> Result<Model, ScenarioError> {
    use std::fmt::Write as _;
    let file = Path::new("lattice.toml");
    let refuse = |reason: String| ScenarioError::Invalid {
        file: file.to_path_buf(),
        field: "n".into(),
        line_col: None,
        reason,
    };
    if n < 2 {
        return Err(refuse(format!(
            "a lattice needs at least 2 robots, not {n}"
        )));
    }
    let side = (n as f64).sqrt().ceil() as usize;
    let d = 0.5;
    let mut robots = String::new();
    let mut edges = String::new();
    for k in 0..n {
        let (i, j) = (k % side, k / side);
        let jitter = 0.01 * (((k * 7919) % 13) as f64 / 13.0 - 0.5);
        let _ = write!(
            robots,
            "[[robots]]\npose = [{}, {}, 1.5707963267948966]\n",
            1.0 + d * i as f64 + jitter,
            -(d * j as f64) - jitter
        );
        if i + 1 < side && k + 1 < n {
            let _ = writeln!(edges, "  {{ i = {k}, j = {}, spacing_m = {d} }},", k + 1);
        }
        if k + side < n {
            let _ = writeln!(edges, "  {{ i = {k}, j = {}, spacing_m = {d} }},", k + side);
        }
    }
    let base = include_str!("../../assets/scenarios/paper_circle.toml");
    let (Some(r0), Some(p0)) = (base.find("[[robots]]"), base.find("[potential]")) else {
        return Err(refuse(
            "the built-in paper scenario has no [[robots]] or [potential]".into(),
        ));
    };
    let head = base[..r0].replace(
        "name = \"paper_circle\"",
        &format!("name = \"lattice_{n}\""),
    );
    // leader 2 is robot 1, one lattice step along +x of leader 1: its offset in leader 1's frame
    // (heading +y) is 0.5 m to the right, (0, −0.5)
    let tail = base[p0..].replace("offset_m = [0.0, -0.3]", "offset_m = [0.0, -0.5]");
    let text = format!("{head}{robots}\n[graph]\nkind = \"edges\"\nedges = [\n{edges}]\n\n{tail}");
    parse(&text, file, Overrides::default())
}
