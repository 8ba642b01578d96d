//! `docs/experiments.md` is the committed output of `rehab-console experiments`: it must be
//! what the code prints now. Numbers are compared to 1 % so that a last-bit difference in a
//! libm on another processor does not fail the build; text must match exactly.
//! To refresh: `cargo run --release -- experiments --out docs/experiments.md`.

// Tests may panic: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rehab_console::scenario::experiments::run_all;

fn tokens(text: &str) -> Vec<String> {
    text.split(|c: char| c.is_whitespace() || c == '|' || c == '(' || c == ')' || c == ',')
        .filter(|t| !t.is_empty())
        .map(|t| t.trim_end_matches(['.', ':', ';']).to_string())
        .collect()
}

#[test]
fn committed_experiments_match_what_the_code_prints() {
    let committed =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/experiments.md"))
            .unwrap();
    let mut progress = Vec::new();
    let fresh = run_all(&mut progress).unwrap();
    assert!(!progress.is_empty(), "long work reports progress");
    let (a, b) = (tokens(&committed), tokens(&fresh));
    assert_eq!(
        a.len(),
        b.len(),
        "docs/experiments.md is stale: regenerate it"
    );
    for (x, y) in a.iter().zip(&b) {
        match (x.parse::<f64>(), y.parse::<f64>()) {
            (Ok(u), Ok(v)) => assert!(
                (u - v).abs() <= 0.01 * u.abs().max(v.abs()) + 1e-12,
                "docs/experiments.md is stale: {u} there, {v} now"
            ),
            _ => assert_eq!(x, y, "docs/experiments.md is stale: regenerate it"),
        }
    }
}
