//! Fuzzy engine and gripper: the book's Chapter 12 examples, MATLAB semantics and `.fis` import,
//! exact centroid against numeric integration, validation errors, and gripper properties.

use proptest::prelude::*;
use std::path::PathBuf;
use workcell::fuzzy::gripper::{GripError, GripInput, Gripper};
use workcell::fuzzy::mf::{parse_points, Mf};
use workcell::fuzzy::{self, FuzzyError, System};

fn path(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn gripper() -> Gripper {
    Gripper::load(&path("calibration/gripper.toml")).unwrap()
}

#[test]
fn fz_mf_piecewise_linear_book_sets() {
    let very_fast = Mf::from_params("points", &parse_points("@70,0, @100,1, @120,1").unwrap()).unwrap();
    let fast = Mf::from_params("points", &parse_points("@50,0 @70,1 @100,0").unwrap()).unwrap();
    for (speed, f, vf) in [
        (26.0, 0.0, 0.0),
        (60.0, 0.5, 0.0),
        (85.0, 0.5, 0.5),
        (110.0, 0.0, 1.0),
        (120.0, 0.0, 1.0),
    ] {
        assert!((fast.eval(speed) - f).abs() < 1e-12, "FAST({speed})");
        assert!((very_fast.eval(speed) - vf).abs() < 1e-12, "VERY-FAST({speed})");
    }
}

#[test]
fn matlab_membership_functions() {
    let cases: [(&str, &[f64], f64, f64); 10] = [
        ("trimf", &[0.0, 5.0, 10.0], 2.5, 0.5),
        ("trimf", &[0.0, 0.0, 10.0], 0.0, 1.0),
        ("trapmf", &[0.0, 2.0, 4.0, 8.0], 6.0, 0.5),
        ("gaussmf", &[2.0, 5.0], 7.0, (-0.5f64).exp()),
        ("gauss2mf", &[1.0, 3.0, 2.0, 5.0], 4.0, 1.0),
        ("gbellmf", &[2.0, 4.0, 6.0], 8.0, 0.5),
        ("sigmf", &[2.0, 4.0], 4.0, 0.5),
        ("smf", &[1.0, 8.0], 4.5, 0.5),
        ("zmf", &[1.0, 8.0], 2.75, 1.0 - 2.0 * 0.25 * 0.25),
        ("pimf", &[1.0, 4.0, 5.0, 10.0], 4.5, 1.0),
    ];
    for (kind, p, x, want) in cases {
        let m = Mf::from_params(kind, p).unwrap();
        assert!(
            (m.eval(x) - want).abs() < 1e-12,
            "{kind}{p:?}({x}) = {} want {want}",
            m.eval(x)
        );
    }
    assert!(Mf::from_params("trimf", &[3.0, 2.0, 1.0]).is_err());
    assert!(Mf::from_params("gaussmf", &[0.0, 1.0]).is_err());
    assert!(Mf::from_params("nosuch", &[1.0]).is_err());
}

/// A one-input system whose rules fire LOW at 0.4 and MEDIUM at 0.6.
fn cog_system() -> System {
    fuzzy::load_toml_str(
        r#"
rules = ["if x is a then out is low", "if x is b then out is medium"]
[system]
name = "cog"
defuzzification = "weighted_average"
[[inputs]]
name = "x"
range = [0.0, 1.0]
terms = [{ name = "a", mf = "trapezoid", params = [0.0, 0.0, 0.0, 1.0] }, { name = "b", mf = "trapezoid", params = [0.0, 1.0, 1.0, 1.0] }]
[[outputs]]
name = "out"
range = [0.0, 100.0]
terms = [{ name = "low", mf = "singleton", params = [30.0] }, { name = "medium", mf = "singleton", params = [50.0] }]
"#,
        "cog",
    )
    .unwrap()
}

#[test]
fn fz_cog_1_weighted_average_of_singletons() {
    let s = cog_system();
    let ex = s.explain(&[0.6]).unwrap();
    assert!((ex.firing[0] - 0.4).abs() < 1e-12 && (ex.firing[1] - 0.6).abs() < 1e-12);
    let out = s.evaluate(&[0.6]).unwrap();
    assert!((out.outputs[0] - 42.0).abs() < 1e-12);
}

#[test]
fn fz_ex12_1_wheelchair_full_chain() {
    let s = fuzzy::load(&path("tests/fuzzy/ex12_1.toml")).unwrap();
    // §12.6: rules = product of set counts; the file encodes the complete 4 × 3 table.
    assert_eq!(s.rules.len(), 4 * 3);
    let ex = s.explain(&[4.3, 2.75]).unwrap();
    let mu = |v: usize, t: &str| ex.memberships[v].iter().find(|(n, _)| n == t).unwrap().1;
    assert!((mu(0, "near") - 0.65).abs() < 1e-12 && (mu(0, "close") - 0.2).abs() < 1e-12);
    assert!(mu(0, "far") == 0.0 && mu(0, "adjacent") == 0.0);
    assert!((mu(1, "fast") - 0.75).abs() < 1e-12 && mu(1, "slow") == 0.0 && mu(1, "very_fast") == 0.0);
    for (i, f) in ex.firing.iter().enumerate() {
        let want = match i + 1 {
            5 => 0.2,
            8 => 0.65,
            _ => 0.0,
        };
        assert!((f - want).abs() < 1e-12, "rule {} fired {f}", i + 1);
    }
    let out = s.evaluate(&[4.3, 2.75]).unwrap();
    assert!(
        (out.outputs[0] - 45.294_117_647).abs() < 1e-6,
        "{}",
        out.outputs[0]
    );
}

#[test]
fn fz_ex12_1_mamdani_with_derived_triangles() {
    // DERIVED (worked-examples): MEDIUM (20,30,40) clipped at 0.2, HIGH (40,50,60) at 0.65 → 44.18 %.
    let text = std::fs::read_to_string(path("tests/fuzzy/ex12_1.toml"))
        .unwrap()
        .replace(
            "defuzzification = \"weighted_average\"",
            "defuzzification = \"centroid\"",
        )
        .replace(
            r#"mf = "singleton", params = [30.0]"#,
            r#"mf = "triangle", params = [20.0, 30.0, 40.0]"#,
        )
        .replace(
            r#"mf = "singleton", params = [50.0]"#,
            r#"mf = "triangle", params = [40.0, 50.0, 60.0]"#,
        )
        .replace(
            r#"mf = "singleton", params = [10.0]"#,
            r#"mf = "triangle", params = [0.0, 10.0, 20.0]"#,
        )
        .replace(
            r#"mf = "singleton", params = [70.0]"#,
            r#"mf = "triangle", params = [60.0, 70.0, 80.0]"#,
        )
        .replace(
            r#"mf = "singleton", params = [90.0]"#,
            r#"mf = "triangle", params = [80.0, 90.0, 100.0]"#,
        );
    let s = fuzzy::load_toml_str(&text, "mamdani").unwrap();
    let out = s.evaluate(&[4.3, 2.75]).unwrap().outputs[0];
    assert!((out - 44.18).abs() < 0.01, "{out}");
    // The exact value: area and moment of the clipped triangles, computed by hand.
    let exact = centroid_numeric(&s, &[4.3, 2.75], 100_000);
    assert!((out - exact).abs() < 1e-6, "{out} vs {exact}");
}

/// Midpoint-rule integration of the aggregated output shape with `n` points.
fn centroid_numeric(s: &System, x: &[f64], n: usize) -> f64 {
    let ex = s.explain(x).unwrap();
    let v = &s.outputs[0].var;
    let mut area = 0.0;
    let mut moment = 0.0;
    let dx = (v.max - v.min) / n as f64;
    for k in 0..n {
        let xv = v.min + (k as f64 + 0.5) * dx;
        let mut acc: f64 = 0.0;
        for (r, &w) in s.rules.iter().zip(&ex.firing) {
            for &(o, t) in &r.consequents {
                if o == 0 && w > 0.0 {
                    let m = v.terms[t].mf.eval(xv);
                    let imp = match s.implication {
                        fuzzy::Implication::Min => m.min(w),
                        fuzzy::Implication::Product => m * w,
                    };
                    acc = match s.aggregation {
                        fuzzy::Aggregation::Max => acc.max(imp),
                        fuzzy::Aggregation::Sum => acc + imp,
                        fuzzy::Aggregation::ProbOr => acc + imp - acc * imp,
                    };
                }
            }
        }
        area += acc * dx;
        moment += acc * xv * dx;
    }
    moment / area
}

#[test]
fn fis_import_equals_the_toml_controller() {
    let a = fuzzy::load(&path("tests/fuzzy/tipper.fis")).unwrap();
    let b = fuzzy::load(&path("tests/fuzzy/tipper.toml")).unwrap();
    assert_eq!(a.rules.len(), 3);
    for i in 0..=10 {
        for j in 0..=10 {
            let x = [i as f64, j as f64];
            let (ea, eb) = (a.evaluate(&x).unwrap(), b.evaluate(&x).unwrap());
            assert_eq!(ea.outputs, eb.outputs, "at {x:?}");
        }
    }
    // Symmetric inputs give the middle of the range.
    assert!((a.evaluate(&[5.0, 5.0]).unwrap().outputs[0] - 15.0).abs() < 1e-9);
}

#[test]
fn sugeno_zero_and_first_order() {
    let s = fuzzy::load_toml_str(
        r#"
rules = ["if x is lo then y is c", "if x is hi then y is l"]
[system]
name = "sug"
type = "sugeno"
and = "product"
defuzzification = "weighted_average"
[[inputs]]
name = "x"
range = [0.0, 10.0]
terms = [{ name = "lo", mf = "trimf", params = [0.0, 0.0, 10.0] }, { name = "hi", mf = "trimf", params = [0.0, 10.0, 10.0] }]
[[outputs]]
name = "y"
range = [0.0, 100.0]
terms = [{ name = "c", mf = "constant", params = [10.0] }, { name = "l", mf = "linear", params = [2.0, 5.0] }]
"#,
        "sug",
    )
    .unwrap();
    // x = 4: w_lo = 0.6, w_hi = 0.4; z_lo = 10, z_hi = 2·4 + 5 = 13 → 0.6·10 + 0.4·13 = 11.2.
    assert!((s.evaluate(&[4.0]).unwrap().outputs[0] - 11.2).abs() < 1e-12);
}

#[test]
fn rule_errors_name_the_rule_and_position() {
    let base = std::fs::read_to_string(path("tests/fuzzy/ex12_1.toml")).unwrap();
    let bad = base.replace(
        "if distance is far and speed is slow then resistance is low",
        "if distance is farr and speed is slow then resistance is low",
    );
    let e = fuzzy::load_toml_str(&bad, "x.toml").unwrap_err().to_string();
    assert!(
        e.contains("rule 1") && e.contains("character 15") && e.contains("farr"),
        "{e}"
    );
    let bad = base.replace(
        "if distance is far and speed is fast then resistance is low",
        "if distance is far and (speed is fast then resistance is low",
    );
    let e = fuzzy::load_toml_str(&bad, "x.toml").unwrap_err().to_string();
    assert!(e.contains("rule 2") && e.contains("expected `)`"), "{e}");
    let bad = base.replace(
        "then resistance is low\",\n  \"if distance is far and speed is fast",
        "then pressure is low\",\n  \"if distance is far and speed is fast",
    );
    let e = fuzzy::load_toml_str(&bad, "x.toml").unwrap_err().to_string();
    assert!(e.contains("unknown output variable `pressure`"), "{e}");
}

#[test]
fn rules_with_not_or_parentheses_and_weights() {
    let s = fuzzy::load_toml_str(
        r#"
rules = ["if a is hi and (b is hi or not c is hi) then y is one [weight 0.5]", "if a is not hi then y is zero with 1.0"]
[system]
name = "p"
[[inputs]]
name = "a"
range = [0.0, 1.0]
terms = [{ name = "hi", mf = "trimf", params = [0.0, 1.0, 1.0] }]
[[inputs]]
name = "b"
range = [0.0, 1.0]
terms = [{ name = "hi", mf = "trimf", params = [0.0, 1.0, 1.0] }]
[[inputs]]
name = "c"
range = [0.0, 1.0]
terms = [{ name = "hi", mf = "trimf", params = [0.0, 1.0, 1.0] }]
[[outputs]]
name = "y"
range = [0.0, 1.0]
terms = [{ name = "one", mf = "singleton", params = [1.0] }, { name = "zero", mf = "singleton", params = [0.0] }]
"#,
        "p",
    )
    .unwrap();
    let ex = s.explain(&[0.8, 0.3, 0.9]).unwrap();
    // min(0.8, max(0.3, 1 − 0.9)) · 0.5 = 0.15; 1 − 0.8 = 0.2.
    assert!((ex.firing[0] - 0.15).abs() < 1e-12 && (ex.firing[1] - 0.2).abs() < 1e-12);
}

#[test]
fn validation_on_load() {
    let base = std::fs::read_to_string(path("tests/fuzzy/ex12_1.toml")).unwrap();
    let cases = [
        (
            base.replace("range = [0.0, 10.0]", "range = [10.0, 10.0]"),
            "empty or invalid range",
        ),
        (
            base.replace("name = \"speed\"", "name = \"distance\""),
            "used twice",
        ),
        (
            base.replace("{ name = \"near\"", "{ name = \"adjacent\""),
            "two terms named",
        ),
        (
            base.replace("\"triangle\"", "\"nosuch\""),
            "unknown membership function",
        ),
        (
            base.replace(
                "defuzzification = \"weighted_average\"",
                "defuzzification = \"median\"",
            ),
            "defuzzification",
        ),
    ];
    for (text, want) in cases {
        let e = fuzzy::load_toml_str(&text, "ctl.toml").unwrap_err();
        assert!(matches!(e, FuzzyError::File { .. }));
        let msg = e.to_string();
        assert!(
            msg.contains("ctl.toml") && msg.contains(want),
            "expected `{want}` in `{msg}`"
        );
    }
}

#[test]
fn out_of_range_input_is_clamped_and_no_rule_gives_default() {
    let s = fuzzy::load(&path("tests/fuzzy/ex12_1.toml")).unwrap();
    let out = s.evaluate(&[12.0, 2.75]).unwrap();
    assert!(out.warnings.iter().any(|w| w.contains("clamped")));
    assert_eq!(out.outputs, s.evaluate(&[10.0, 2.75]).unwrap().outputs);
    // In a gap between sets nothing fires: the configured default with a warning.
    let gap = fuzzy::load_toml_str(
        r#"
rules = ["if x is a then y is p"]
[system]
name = "gap"
[[inputs]]
name = "x"
range = [0.0, 10.0]
terms = [{ name = "a", mf = "triangle", params = [0.0, 1.0, 2.0] }]
[[outputs]]
name = "y"
range = [0.0, 1.0]
default = 0.25
terms = [{ name = "p", mf = "triangle", params = [0.5, 0.75, 1.0] }]
"#,
        "gap",
    )
    .unwrap();
    let out = gap.evaluate(&[5.0]).unwrap();
    assert_eq!(out.outputs[0], 0.25);
    assert!(out.warnings.iter().any(|w| w.contains("no rule fired")));
    assert!(matches!(
        s.evaluate(&[f64::NAN, 1.0]),
        Err(FuzzyError::BadInput(_))
    ));
    assert!(matches!(s.evaluate(&[1.0]), Err(FuzzyError::BadInput(_))));
}

#[test]
fn gripper_command_is_reasonable_and_explained() {
    let g = gripper();
    assert_eq!(g.system.rules.len(), 3 * 3 * 2 * 2, "complete rule table");
    let sure = g
        .command(&GripInput {
            width_m: 0.03,
            mass_kg: 0.5,
            fragility: 0.1,
            confidence: 0.95,
        })
        .unwrap();
    let unsure = g
        .command(&GripInput {
            width_m: 0.03,
            mass_kg: 0.5,
            fragility: 0.1,
            confidence: 0.2,
        })
        .unwrap();
    assert!(
        sure.opening_m > 0.03 && sure.opening_m < unsure.opening_m,
        "clearance grows with uncertainty"
    );
    let fragile = g
        .command(&GripInput {
            width_m: 0.03,
            mass_kg: 0.5,
            fragility: 0.95,
            confidence: 0.95,
        })
        .unwrap();
    assert!(fragile.force_n < sure.force_n && fragile.speed_m_s < sure.speed_m_s);
    assert!(!sure.fired_rules.is_empty() && sure.memberships.len() == 4);
    assert!(matches!(
        g.command(&GripInput {
            width_m: 0.2,
            mass_kg: 0.5,
            fragility: 0.1,
            confidence: 0.9
        }),
        Err(GripError::PartTooWide { .. })
    ));
    assert!(g
        .command(&GripInput {
            width_m: f64::NAN,
            mass_kg: 0.5,
            fragility: 0.1,
            confidence: 0.9
        })
        .is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn gripper_outputs_stay_in_limits(w in 0.0..0.085f64, m in -1.0..5.0f64, f in -0.5..1.5f64, c in -0.5..1.5f64) {
        let g = gripper();
        let cmd = g.command(&GripInput { width_m: w, mass_kg: m, fragility: f, confidence: c }).unwrap();
        let l = &g.limits;
        prop_assert!(cmd.opening_m >= w.min(l.stroke_m) && cmd.opening_m <= l.stroke_m);
        prop_assert!(cmd.force_n >= l.min_force_n && cmd.force_n <= l.max_force_n);
        prop_assert!(cmd.speed_m_s >= l.min_speed_m_s && cmd.speed_m_s <= l.max_speed_m_s);
    }

    #[test]
    fn heavier_never_means_less_force(w in 0.0..0.085f64, m in 0.0..3.0f64, dm in 0.0..1.0f64, f in 0.0..1.0f64, c in 0.0..1.0f64) {
        let g = gripper();
        let a = g.command(&GripInput { width_m: w, mass_kg: m, fragility: f, confidence: c }).unwrap();
        let b = g.command(&GripInput { width_m: w, mass_kg: (m + dm).min(3.0), fragility: f, confidence: c }).unwrap();
        prop_assert!(b.force_n >= a.force_n - 1e-9, "{} < {}", b.force_n, a.force_n);
    }

    #[test]
    fn exact_centroid_equals_numeric_integration(d in 0.0..10.0f64, s in 0.0..5.0f64, prod in proptest::bool::ANY) {
        // Mamdani min/max (and product/sum) with trapezoid and triangle consequents.
        let mut text = std::fs::read_to_string(path("tests/fuzzy/ex12_1.toml")).unwrap()
            .replace("defuzzification = \"weighted_average\"", "defuzzification = \"centroid\"");
        for (c, tri) in [(10.0, "[0.0, 5.0, 12.0, 25.0]"), (30.0, "[15.0, 30.0, 45.0]"), (50.0, "[35.0, 50.0, 65.0]"), (70.0, "[55.0, 70.0, 80.0, 90.0]"), (90.0, "[80.0, 95.0, 100.0, 100.0]")] {
            let kind = if tri.matches(',').count() == 3 { "trapezoid" } else { "triangle" };
            text = text.replace(&format!("mf = \"singleton\", params = [{c:.1}]"), &format!("mf = \"{kind}\", params = {tri}"));
        }
        if prod {
            text = text.replace("or = \"max\"", "or = \"max\"\nimplication = \"product\"\naggregation = \"sum\"");
        }
        let sys = fuzzy::load_toml_str(&text, "pl").unwrap();
        let out = sys.evaluate(&[d, s]).unwrap();
        prop_assume!(out.warnings.is_empty());
        let num = centroid_numeric(&sys, &[d, s], 100_000);
        prop_assert!((out.outputs[0] - num).abs() < 1e-6, "{} vs {}", out.outputs[0], num);
    }
}
