//! Diagnostics: each kind of mistake gives the right message at the right `line:col`, rendered by
//! codespan-reporting (snapshots in `snapshots/rules/`), and all errors of a file come at once.
use roadcode::rules::{RuleSet, Severity, compile_str_diagnostics};

const HEAD: &str = "standard \"T\" version \"1\"\n";

/// Compiles `src`, asserts that an error with `code` is reported at `line:col` with a message
/// containing `msg`, and snapshots the rendered diagnostics.
fn expect(name: &str, src: &str, code: &str, line: usize, col: usize, msg: &str) {
    let out = compile_str_diagnostics("test.rules", src);
    assert!(out.has_errors() && out.rules.is_none(), "{name}: expected errors");
    let d = out
        .diagnostics
        .iter()
        .find(|d| d.code == code)
        .unwrap_or_else(|| panic!("{name}: no `{code}` diagnostic in:\n{}", out.render()));
    assert_eq!(d.severity, Severity::Error);
    assert_eq!(out.sources.line_col(d.span.file, d.span.start), (line, col), "{name}:\n{}", out.render());
    assert!(d.message.contains(msg), "{name}: message `{}` lacks `{msg}`", d.message);
    // the one-line summary of the Err names file:line:col
    let err = RuleSet::compile_str("test.rules", src).unwrap_err();
    assert!(err.to_string().starts_with("test.rules:"), "{err}");
    insta::with_settings!({snapshot_path => concat!(env!("CARGO_MANIFEST_DIR"), "/snapshots/rules"), prepend_module_to_snapshot => false}, {
        insta::assert_snapshot!(name, out.render());
    });
}

#[test]
fn missing_brace() {
    expect(
        "missing_brace",
        &format!("{HEAD}class lane_line {{\n  when width < 0.3 m\nclass stop_line {{ when across > 2.5 m }}\n"),
        "syntax",
        4,
        1,
        "expected",
    );
}

#[test]
fn unknown_feature_with_suggestion() {
    let src = format!("{HEAD}class lane_line {{ when widht < 0.3 m }}\n");
    expect("unknown_feature", &src, "unknown-name", 2, 24, "unknown feature or constant `widht`");
    let out = compile_str_diagnostics("test.rules", &src);
    assert_eq!(out.diagnostics[0].hint.as_deref(), Some("did you mean `width`?"));
}

#[test]
fn unit_mismatch_bare_number() {
    expect(
        "unit_mismatch_bare",
        &format!("{HEAD}class lane_line {{ when width < 2 }}\n"),
        "unit-mismatch",
        2,
        24,
        "`width` is a length (m) but `2` is a pure number",
    );
}

#[test]
fn unit_mismatch_angle_vs_length() {
    expect(
        "unit_mismatch_angle",
        &format!("{HEAD}class stop_line {{\n  when angle_to_track > 0.5 m\n}}\n"),
        "unit-mismatch",
        3,
        8,
        "an angle (deg)",
    );
}

#[test]
fn inverted_range() {
    expect(
        "inverted_range",
        &format!("{HEAD}class crosswalk_line {{ when width in 0.60 m .. 0.30 m }}\n"),
        "inverted-range",
        2,
        38,
        "range is inverted",
    );
}

#[test]
fn duplicate_class() {
    expect(
        "duplicate_class",
        &format!("{HEAD}class text {{ when fill_ratio < 0.5 }}\nclass text {{ when fill_ratio < 0.4 }}\n"),
        "duplicate-class",
        3,
        7,
        "class `text` is defined twice",
    );
}

#[test]
fn duplicate_constant() {
    expect(
        "duplicate_constant",
        &format!("{HEAD}const tol = 5 cm\nconst tol = 3 cm\n"),
        "duplicate-constant",
        3,
        7,
        "constant `tol` is defined twice",
    );
}

#[test]
fn unknown_constant_with_suggestion() {
    expect(
        "unknown_constant",
        &format!("{HEAD}const lane_width = 10 cm\nclass lane_line {{ when width < lane_wdth }}\n"),
        "unknown-name",
        3,
        32,
        "`lane_wdth`",
    );
}

#[test]
fn unknown_output_class() {
    expect(
        "unknown_output",
        &format!("{HEAD}class edge_line output lane_lin {{ when width < 0.3 m }}\n"),
        "unknown-output",
        2,
        24,
        "unknown output class `lane_lin`",
    );
}

#[test]
fn class_without_output() {
    expect(
        "missing_output",
        &format!("{HEAD}class edge_line {{ when width < 0.3 m }}\n"),
        "unknown-output",
        2,
        7,
        "does not say which output class",
    );
}

#[test]
fn missing_when() {
    expect(
        "missing_when",
        &format!("{HEAD}class arrow {{ attr color = \"white\" }}\n"),
        "missing-when",
        2,
        7,
        "has no `when` predicate",
    );
}

#[test]
fn missing_standard() {
    expect(
        "missing_standard",
        "class arrow { when fill_ratio < 0.5 }\n",
        "missing-standard",
        1,
        1,
        "no `standard` header",
    );
}

#[test]
fn bad_include() {
    expect(
        "bad_include",
        &format!("{HEAD}include \"no/such/file.rules\"\n"),
        "bad-include",
        2,
        9,
        "cannot read `no/such/file.rules`",
    );
}

#[test]
fn unknown_anchor_class() {
    let src = format!(
        "{HEAD}tier marking rank 1 confidence 0.8\nevidence stop_line tier marking\nnode stop_at_junction {{\n  anchor stop_lin\n  place -2 m\n}}\n"
    );
    expect("unknown_anchor", &src, "unknown-anchor", 5, 10, "unknown anchor class `stop_lin`");
}

#[test]
fn unknown_tier() {
    expect(
        "unknown_tier",
        &format!("{HEAD}tier marking rank 1 confidence 0.8\nevidence stop_line tier markng\n"),
        "unknown-tier",
        3,
        25,
        "unknown tier `markng`",
    );
}

#[test]
fn missing_place() {
    let src = format!(
        "{HEAD}tier marking rank 1 confidence 0.8\nevidence crosswalk tier marking\nnode yield_at_crosswalk {{ anchor crosswalk }}\n"
    );
    expect("missing_place", &src, "missing-place", 4, 6, "has no `place` offset");
}

#[test]
fn unknown_node_in_group() {
    let src = format!(
        "{HEAD}tier marking rank 1 confidence 0.8\nevidence crosswalk tier marking\nnode yield_at_crosswalk {{ anchor crosswalk place -10.5 m }}\ngroup yield = yield_at_crosswlk\n"
    );
    expect("unknown_node", &src, "unknown-node", 5, 15, "unknown node `yield_at_crosswlk`");
}

#[test]
fn comparison_of_constants() {
    expect(
        "constant_comparison",
        &format!("{HEAD}const a = 1 m\nclass arrow {{ when a > 0.5 m }}\n"),
        "comparison-of-constants",
        3,
        20,
        "reads no feature",
    );
}

#[test]
fn constant_cycle() {
    expect(
        "constant_cycle",
        &format!("{HEAD}const a = b + 1 m\nconst b = a\n"),
        "constant-cycle",
        2,
        7,
        "depends on itself",
    );
}

#[test]
fn feature_in_constant() {
    expect(
        "feature_in_constant",
        &format!("{HEAD}const w = width * 2\n"),
        "feature-in-constant",
        2,
        11,
        "must not depend on features",
    );
}

#[test]
fn non_constant_range_bound() {
    expect(
        "non_constant_bound",
        &format!("{HEAD}class arrow {{ when width in 0 m .. length }}\n"),
        "non-constant-bound",
        2,
        36,
        "must be a constant",
    );
}

#[test]
fn unreachable_derive() {
    let src = format!(
        "{HEAD}class lane_line {{\n  when width < 0.3 m\n  derive style = \"solid\" otherwise\n  derive style = \"dashed\" when gap_mean > 2 m\n}}\n"
    );
    expect("unreachable_derive", &src, "unreachable-derive", 5, 3, "can never apply");
}

#[test]
fn misspelled_keyword() {
    let src = format!("{HEAD}clas lane_line {{ when width < 0.3 m }}\n");
    expect("misspelled_keyword", &src, "syntax", 2, 1, "expected");
    let out = compile_str_diagnostics("test.rules", &src);
    assert_eq!(out.diagnostics[0].hint.as_deref(), Some("did you mean the keyword `class`?"));
}

#[test]
fn keyword_boundary_is_a_syntax_error() {
    // dependency-notes §6: `ordinal` must not parse as `or dinal`
    expect(
        "keyword_boundary",
        &format!("{HEAD}class arrow {{ when width < 3 m ordinal < 2 }}\n"),
        "syntax",
        2,
        32,
        "expected",
    );
}

#[test]
fn all_errors_of_a_file_at_once() {
    let src = format!(
        "{HEAD}class lane_line {{ when widht < 0.3 m }}\nclass stop_line {{ when across > 2 }}\nclass text {{ when (fill_ratio < }}\nclass arrow {{ when width in 2 m .. 1 m }}\nclass arrow {{ when width > 1 m }}\n"
    );
    let out = compile_str_diagnostics("test.rules", &src);
    let codes: Vec<&str> = out.diagnostics.iter().map(|d| d.code).collect();
    assert_eq!(
        codes,
        ["unknown-name", "unit-mismatch", "syntax", "inverted-range", "duplicate-class"],
        "{}",
        out.render()
    );
    let err = RuleSet::compile_str("test.rules", &src).unwrap_err();
    assert!(err.to_string().ends_with("(+4 more)"), "{err}");
    assert!(err.to_string().starts_with("test.rules:2:24: "), "{err}");
}

#[test]
fn json_diagnostics() {
    let out = compile_str_diagnostics("test.rules", &format!("{HEAD}class lane_line {{ when widht < 0.3 m }}\n"));
    let v: serde_json::Value = serde_json::from_str(&out.render_json()).unwrap();
    assert_eq!(v[0]["code"], "unknown-name");
    assert_eq!(v[0]["file"], "test.rules");
    assert_eq!(v[0]["line"], 2);
    assert_eq!(v[0]["column"], 24);
    assert_eq!(v[0]["severity"], "error");
    assert_eq!(v[0]["hint"], "did you mean `width`?");
}

#[test]
fn chain_feature_in_class_is_a_warning() {
    let out = compile_str_diagnostics("test.rules", &format!("{HEAD}class lane_line {{ when dash_mean > 3 m }}\n"));
    assert!(!out.has_errors());
    assert_eq!(out.diagnostics[0].code, "chain-feature");
    assert_eq!(out.sources.line_col(0, out.diagnostics[0].span.start), (2, 24));
}

#[test]
fn group_clause_errors() {
    // A misspelled word of the clause: the caret under it, the keyword suggested.
    let src = format!("{HEAD}class text {{\n  when length < 3 m\n  group within 0.35 m maximum 2.7 m x 1.7 m\n}}\n");
    expect("group_misspelled_max", &src, "syntax", 4, 23, "expected `max`");
    let out = compile_str_diagnostics("test.rules", &src);
    assert!(out.diagnostics[0].hint.as_deref().unwrap().contains("`group within DISTANCE max LENGTH x WIDTH`"));
    let near = src.replace("maximum", "mx");
    let out = compile_str_diagnostics("test.rules", &near);
    assert_eq!(out.diagnostics[0].hint.as_deref(), Some("did you mean the keyword `max`?"));
    // A bare number where a length belongs.
    expect(
        "group_unit_mismatch",
        &format!("{HEAD}class text {{\n  when length < 3 m\n  group within 0.35 m max 2.7 m x 1.7\n}}\n"),
        "unit-mismatch",
        4,
        35,
        "a side of the largest group box must be a length",
    );
}

#[test]
fn calibrate_clause_errors() {
    // Knots must ascend in confidence with precision never falling.
    expect(
        "calibrate_falling_precision",
        &format!("{HEAD}class text {{\n  when length < 3 m\n  calibrate 0.5 -> 0.9, 0.7 -> 0.8\n}}\n"),
        "bad-calibration",
        4,
        25,
        "precision never falling",
    );
    // A knot is a plain number in [0, 1].
    expect(
        "calibrate_out_of_range",
        &format!("{HEAD}class text {{\n  when length < 3 m\n  calibrate 0.5 -> 1.2\n}}\n"),
        "bad-calibration",
        4,
        20,
        "a number in [0, 1]",
    );
}
