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
    assert_eq!(s.rules().count(), 4 * 3);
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
        for (r, &w) in s.rules().zip(&ex.firing) {
            for c in &r.consequents {
                if c.output == 0 && w > 0.0 {
                    let m = v.terms[c.term].mf.eval(xv);
                    let imp = match s.blocks[0].implication {
                        Some(fuzzy::TNorm::Minimum) => m.min(w),
                        Some(fuzzy::TNorm::AlgebraicProduct) => m * w,
                        other => panic!("implication {other:?}"),
                    };
                    acc = match s.outputs[0].aggregation {
                        Some(fuzzy::SNorm::Maximum) => acc.max(imp),
                        Some(fuzzy::SNorm::UnboundedSum) => acc + imp,
                        Some(fuzzy::SNorm::AlgebraicSum) => acc + imp - acc * imp,
                        other => panic!("aggregation {other:?}"),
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
    assert_eq!(a.rules().count(), 3);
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

/// A rule nested 4,000 parentheses or 5,000 `not`s deep (issue 33: it overflowed the stack and
/// aborted the service) is refused with its position in every format that holds rules; nesting up to
/// the formulas' limit still loads.
#[test]
fn deeply_nested_rules_are_refused_in_every_format_not_a_stack_overflow() {
    let base = std::fs::read_to_string(path("calibration/gripper.toml")).unwrap();
    let fcl = std::fs::read_to_string(path("calibration/gripper.fcl")).unwrap();
    let plain = "width_m is narrow and mass_kg is light and fragility is robust and confidence is low";
    let deep = |n: usize, not: bool| {
        if not {
            format!("{}{plain}", "not ".repeat(n))
        } else {
            format!("{}{plain}{}", "(".repeat(n), ")".repeat(n))
        }
    };
    let limit = fuzzy::expr::MAX_DEPTH;
    for (n, not) in [(4000, false), (5000, true), (100_000, false), (limit + 1, false)] {
        let bad = base.replacen(plain, &deep(n, not), 1);
        let e = fuzzy::load_toml_str(&bad, "g.toml").unwrap_err();
        assert_eq!(e.code(), workcell::error::ErrorCode::BadConfig, "{e}");
        assert!(
            e.to_string().contains(&format!("nested deeper than {limit}")),
            "{e}"
        );
        let bad = fcl.replacen(plain, &deep(n, not), 1);
        let e = fuzzy::load_str(&bad, fuzzy::Format::Fcl, "g.fcl").unwrap_err();
        assert!(e.to_string().contains("nested deeper"), "fcl {n}: {e}");
    }
    // At the limit the rule loads and means what it says: the same command as without the nesting.
    let nested = fuzzy::load_toml_str(&base.replacen(plain, &deep(limit, false), 1), "g.toml").unwrap();
    let flat = fuzzy::load_toml_str(&base, "g.toml").unwrap();
    let x = [0.03, 0.2, 0.1, 0.2];
    assert_eq!(
        nested.evaluate(&x).unwrap().outputs,
        flat.evaluate(&x).unwrap().outputs
    );
    let sys = fuzzy::load_toml_str(&base.replacen(plain, &deep(limit - 1, true), 1), "g.toml");
    assert!(sys.is_ok(), "{:?}", sys.err());
}

/// The work of one evaluation is bounded at load (issue 33: a resolution of 10⁶ over 3·10⁴ rules
/// ran for over a minute), and a range wider than a number can hold is refused (it gave NaN).
#[test]
fn an_evaluation_too_large_and_a_range_too_wide_are_refused_at_load() {
    let base = std::fs::read_to_string(path("calibration/gripper.toml")).unwrap();
    let heavy = base.replace(
        "defuzzification = \"centroid\"\n",
        "defuzzification = \"centroid\"\nresolution = 1000000\n",
    );
    assert_ne!(heavy, base);
    let e = fuzzy::load_toml_str(&heavy, "g.toml").unwrap_err().to_string();
    assert!(
        e.contains("samples per evaluation") && e.contains("36 rules"),
        "{e}"
    );
    let light = base.replace(
        "defuzzification = \"centroid\"\n",
        "defuzzification = \"centroid\"\nresolution = 10000\n",
    );
    assert!(fuzzy::load_toml_str(&light, "g.toml").is_ok());
    let wide = base.replace("range = [0.0, 0.03]", "range = [-1.7e308, 1.7e308]");
    assert_ne!(wide, base);
    let e = fuzzy::load_toml_str(&wide, "g.toml").unwrap_err().to_string();
    assert!(e.contains("wider than a number can hold"), "{e}");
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
    assert_eq!(g.system.rules().count(), 3 * 3 * 2 * 2, "complete rule table");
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

// ------------------------------------------------------------------------------------------------
// Against Debian's `fuzzylite` command (fuzzylite 6.0): every example controller the package ships,
// loaded from each of its three formats, evaluated on a grid by the command and by us.

const FUZZYLITE_EXAMPLES: &str = "/usr/share/doc/fuzzylite/examples";

fn fuzzylite_command() -> Option<PathBuf> {
    std::env::var_os("PATH")?
        .to_str()?
        .split(':')
        .map(|d| PathBuf::from(d).join("fuzzylite"))
        .find(|p| p.is_file())
}

/// The `.fll` files under the package's examples, sorted.
fn fuzzylite_examples() -> Vec<PathBuf> {
    fn walk(dir: &std::path::Path, out: &mut Vec<PathBuf>) {
        let Ok(rd) = std::fs::read_dir(dir) else { return };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "fll") {
                out.push(p);
            }
        }
    }
    let mut out = Vec::new();
    walk(std::path::Path::new(FUZZYLITE_EXAMPLES), &mut out);
    out.sort();
    out
}

/// A grid over the inputs' ranges, about 400 points (at least 2 per input), row-major.
fn grid(sys: &System) -> Vec<Vec<f64>> {
    let k = sys.inputs.len() as i32;
    let n = ((400f64).powf(1.0 / k as f64).round() as usize).max(2);
    let mut rows = vec![Vec::new()];
    for v in &sys.inputs {
        let mut next = Vec::new();
        for r in &rows {
            for i in 0..n {
                let mut r2 = r.clone();
                r2.push(v.min + (v.max - v.min) * i as f64 / (n - 1) as f64);
                next.push(r2);
            }
        }
        rows = next;
    }
    rows
}

/// Runs `fuzzylite` on `file` (format `fmt`) for the rows; its outputs per row (NaN where it wrote nan).
fn fuzzylite_table(
    cmd: &std::path::Path,
    file: &std::path::Path,
    fmt: &str,
    sys: &System,
    rows: &[Vec<f64>],
) -> Vec<Vec<f64>> {
    static SEQ: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "workcell-fuzzylite-{}-{}",
        std::process::id(),
        SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join("in.fld");
    let output = dir.join("out.fld");
    let mut text = sys
        .inputs
        .iter()
        .map(|v| v.name.as_str())
        .collect::<Vec<_>>()
        .join(" ")
        + "\n";
    for r in rows {
        text += &(r.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(" ") + "\n");
    }
    std::fs::write(&input, text).unwrap();
    let st = std::process::Command::new(cmd)
        .args(["-i"])
        .arg(file)
        .args(["-if", fmt, "-of", "fld", "-decimals", "9", "-d"])
        .arg(&input)
        .arg("-o")
        .arg(&output)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "fuzzylite failed on {}: {}",
        file.display(),
        String::from_utf8_lossy(&st.stderr)
    );
    let out = std::fs::read_to_string(&output).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let width = sys.inputs.len() + sys.outputs.len();
    let table: Vec<Vec<f64>> = out
        .lines()
        .skip(1)
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .filter(|w| {
            w.len() == width
                && w.iter()
                    .all(|t| t.parse::<f64>().is_ok() || t.eq_ignore_ascii_case("nan"))
        })
        .map(|w| {
            w[sys.inputs.len()..]
                .iter()
                .map(|t| t.parse::<f64>().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    assert_eq!(
        table.len(),
        rows.len(),
        "fuzzylite wrote {} rows for {} on {}",
        table.len(),
        rows.len(),
        file.display()
    );
    table
}

/// Our outputs on the rows, one engine state carried row to row (as the command does).
fn our_table(sys: &System, rows: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut state = fuzzy::State::new(sys);
    rows.iter()
        .map(|r| sys.evaluate_with(r, &mut state).unwrap().outputs)
        .collect()
}

/// Worst |a − b| over the tables as a fraction of each output's range (∞ where one is NaN and the other not).
fn worst_fraction(sys: &System, a: &[Vec<f64>], b: &[Vec<f64>]) -> (f64, String) {
    let mut worst = (0.0, String::new());
    for (row, (ra, rb)) in a.iter().zip(b).enumerate() {
        for (o, (x, y)) in ra.iter().zip(rb).enumerate() {
            let var = &sys.outputs[o].var;
            let d = if x.is_nan() && y.is_nan() {
                0.0
            } else if x.is_nan() || y.is_nan() {
                f64::INFINITY
            } else {
                (x - y).abs() / (var.max - var.min)
            };
            if d > worst.0 {
                worst = (d, format!("row {row}, `{}`: {x} vs {y}", var.name));
            }
        }
    }
    worst
}

#[test]
fn every_fuzzylite_example_matches_the_fuzzylite_command_in_every_format() {
    let Some(cmd) = fuzzylite_command() else {
        eprintln!("SKIPPED: the `fuzzylite` command is not installed (scripts/install-deps.sh installs it)");
        return;
    };
    let examples = fuzzylite_examples();
    assert!(
        examples.len() >= 30,
        "the fuzzylite package is installed but {FUZZYLITE_EXAMPLES} holds {} .fll files",
        examples.len()
    );
    let mut failures = Vec::new();
    let mut checked = 0;
    for fll in &examples {
        for fmt in ["fll", "fis", "fcl"] {
            let file = fll.with_extension(fmt);
            if !file.exists() {
                continue; // `original/` ships some controllers in fewer formats
            }
            let name = file
                .strip_prefix(FUZZYLITE_EXAMPLES)
                .unwrap()
                .display()
                .to_string();
            // A .fis fuzzylite did not write loads with MATLAB semantics; compared with fuzzylite
            // under the per-file override (and how far MATLAB's numbers are, printed).
            let own = fuzzy::load(&file);
            if let Ok(s) = &own {
                if s.semantics == fuzzy::Semantics::Matlab {
                    let rows = grid(s);
                    let (w, _) = worst_fraction(
                        s,
                        &fuzzylite_table(&cmd, &file, fmt, s, &rows),
                        &our_table(s, &rows),
                    );
                    eprintln!("{name:60} MATLAB semantics: worst {w:.2e} of range from fuzzylite's");
                }
            }
            if let (Err(e), "fis") = (&own, fmt) {
                eprintln!("{name:60} MATLAB semantics: does not load ({e})");
            }
            let sys = match own
                .ok()
                .filter(|s| s.semantics == fuzzy::Semantics::Fuzzylite)
                .map(Ok)
                .unwrap_or_else(|| fuzzy::load_as(&file, Some(fuzzy::Semantics::Fuzzylite)))
            {
                Ok(s) => s,
                Err(e) => {
                    failures.push(format!("{name}: does not load: {e}"));
                    continue;
                }
            };
            let rows = grid(&sys);
            let theirs = fuzzylite_table(&cmd, &file, fmt, &sys, &rows);
            let ours = our_table(&sys, &rows);
            let (w, at) = worst_fraction(&sys, &theirs, &ours);
            eprintln!("{name:60} {:>4} rows  worst {w:.2e} of range", rows.len());
            if w > 1e-3 {
                failures.push(format!("{name}: {w:.3e} of the output range at {at}"));
            }
            checked += 1;
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} differ:\n{}",
        failures.len(),
        failures.len() + checked,
        failures.join("\n")
    );
    assert!(checked >= 75, "only {checked} example files checked");
}

/// Every controller: export → load → the same outputs on its grid (to rounding).
fn assert_round_trip(sys: &System, format: fuzzy::Format, what: &str) {
    let text = fuzzy::export(sys, format).unwrap_or_else(|e| panic!("{what}: export: {e}"));
    let back = fuzzy::load_str(&text, format, what).unwrap_or_else(|e| panic!("{what}: reload: {e}\n{text}"));
    let rows = grid(sys);
    let (w, at) = worst_fraction(sys, &our_table(sys, &rows), &our_table(&back, &rows));
    assert!(
        w <= 1e-12,
        "{what} via {format:?}: {w:e} of range at {at}\n{text}"
    );
}

#[test]
fn fcl_and_toml_round_trips_keep_every_output() {
    let mut systems: Vec<(String, System)> = vec![("gripper".into(), gripper().system)];
    for fll in fuzzylite_examples() {
        for fmt in ["fll", "fis", "fcl"] {
            let f = fll.with_extension(fmt);
            if f.exists() {
                for sem in [
                    None,
                    Some(fuzzy::Semantics::Fuzzylite),
                    Some(fuzzy::Semantics::Matlab),
                ] {
                    if let Ok(s) = fuzzy::load_as(&f, sem) {
                        systems.push((format!("{} ({sem:?})", f.display()), s));
                    }
                }
            }
        }
    }
    for (what, sys) in &systems {
        assert_round_trip(sys, fuzzy::Format::Fcl, what);
        assert_round_trip(sys, fuzzy::Format::Toml, what);
    }
    // .fis where the format can say it (one defuzzifier for all outputs, flat rules).
    let mut fis = 0;
    for (what, sys) in &systems {
        if fuzzy::export(sys, fuzzy::Format::Fis).is_ok() {
            assert_round_trip(sys, fuzzy::Format::Fis, what);
            fis += 1;
        }
    }
    assert!(
        fis >= systems.len() / 2,
        "only {fis} of {} export to .fis",
        systems.len()
    );
}

#[test]
fn fuzzylite_reads_the_fcl_we_write() {
    let Some(cmd) = fuzzylite_command() else {
        eprintln!("SKIPPED: the `fuzzylite` command is not installed");
        return;
    };
    let dir = std::env::temp_dir().join(format!("workcell-fcl-out-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (mut same, mut settings) = (0, 0);
    for (i, fll) in fuzzylite_examples().iter().enumerate() {
        let sys = fuzzy::load(fll).unwrap();
        let text = fuzzy::export(&sys, fuzzy::Format::Fcl).unwrap();
        let file = dir.join(format!("{i}.fcl"));
        std::fs::write(&file, &text).unwrap();
        let rows = grid(&sys);
        // fuzzylite must load what we write, comments with our settings included.
        let theirs = fuzzylite_table(&cmd, &file, "fcl", &sys, &rows);
        if text.contains("workcell: resolution") {
            settings += 1; // fuzzylite skips the comment: its default resolution, not the file's
            continue;
        }
        let (w, at) = worst_fraction(&sys, &theirs, &our_table(&sys, &rows));
        assert!(
            w <= 1e-6,
            "{}: fuzzylite on our FCL differs by {w:e} of range at {at}\n{text}",
            fll.display()
        );
        same += 1;
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        same >= 15,
        "only {same} exports compared ({settings} carry a resolution)"
    );
}

#[test]
fn the_shipped_gripper_controller_in_fcl_is_current_and_equal() {
    let g = gripper();
    let fcl = std::fs::read_to_string(path("calibration/gripper.fcl")).unwrap();
    assert_eq!(
        fcl,
        fuzzy::export(&g.system, fuzzy::Format::Fcl).unwrap(),
        "calibration/gripper.fcl is stale: workcell fuzzy --rules calibration/gripper.toml --export fcl > calibration/gripper.fcl"
    );
    let back = fuzzy::load(&path("calibration/gripper.fcl")).unwrap();
    assert_eq!(back.semantics, fuzzy::Semantics::Matlab);
    let rows = grid(&g.system);
    assert_eq!(rows.len(), 4usize.pow(4), "a 4×4×4×4 grid");
    assert_eq!(our_table(&g.system, &rows), our_table(&back, &rows));
}

/// IEC 61131-7 as a PLC programmer writes it (not fuzzylite's dialect): points terms, singletons,
/// no RANGE (spans the terms), ACCU in the RULEBLOCK, upper-case keywords, `;` after rules, comments,
/// DEFAULT with NC — against the same controller written in our TOML.
#[test]
fn iec_61131_7_fcl_as_plc_tools_write_it() {
    let fcl = r#"
(* Tank level controller, IEC 61131-7 style *)
FUNCTION_BLOCK tank
VAR_INPUT
    level : REAL; (* m *)
    rate : REAL;
END_VAR
VAR_OUTPUT
    valve : REAL;
END_VAR
FUZZIFY level
    TERM low := (0, 1) (0.5, 1) (1.0, 0);
    TERM ok := (0.5, 0) (1.0, 1) (1.5, 0);
    TERM high := (1.0, 0) (1.5, 1) (2.0, 1);
END_FUZZIFY
FUZZIFY rate
    TERM falling := (-1, 1) (0, 0);
    TERM rising := (0, 0) (1, 1);
END_FUZZIFY
DEFUZZIFY valve
    TERM close := (0, 1) (50, 0);
    TERM hold := (25, 0) (50, 1) (75, 0);
    TERM open := (50, 0) (100, 1);
    METHOD : CoG;
    DEFAULT := 50 | NC;
END_DEFUZZIFY
RULEBLOCK control
    AND : MIN;
    OR : MAX;
    ACT : MIN;
    ACCU : MAX;
    RULE 1 : IF level IS low OR rate IS falling THEN valve IS open;
    RULE 2 : IF level IS ok THEN valve IS hold;
    // a comment line between rules
    RULE 3 : IF level IS high AND rate IS rising THEN valve IS close WITH 0.8;
END_RULEBLOCK
END_FUNCTION_BLOCK
"#;
    let toml = r#"
rules = [
  "if level is low or rate is falling then valve is open",
  "if level is ok then valve is hold",
  "if level is high and rate is rising then valve is close with 0.8",
]
[system]
name = "tank"
semantics = "fuzzylite"
[[inputs]]
name = "level"
range = [0.0, 2.0]
terms = [ { name = "low", mf = "discrete", params = [0.0, 1.0, 0.5, 1.0, 1.0, 0.0] },
          { name = "ok", mf = "discrete", params = [0.5, 0.0, 1.0, 1.0, 1.5, 0.0] },
          { name = "high", mf = "discrete", params = [1.0, 0.0, 1.5, 1.0, 2.0, 1.0] } ]
[[inputs]]
name = "rate"
range = [-1.0, 1.0]
terms = [ { name = "falling", mf = "discrete", params = [-1.0, 1.0, 0.0, 0.0] },
          { name = "rising", mf = "discrete", params = [0.0, 0.0, 1.0, 1.0] } ]
[[outputs]]
name = "valve"
range = [0.0, 100.0]
default = 50.0
lock_previous = true
terms = [ { name = "close", mf = "discrete", params = [0.0, 1.0, 50.0, 0.0] },
          { name = "hold", mf = "discrete", params = [25.0, 0.0, 50.0, 1.0, 75.0, 0.0] },
          { name = "open", mf = "discrete", params = [50.0, 0.0, 100.0, 1.0] } ]
"#;
    let a = fuzzy::load_str(fcl, fuzzy::Format::Fcl, "tank.fcl").unwrap();
    let b = fuzzy::load_str(toml, fuzzy::Format::Toml, "tank.toml").unwrap();
    assert_eq!(
        (a.inputs[0].min, a.inputs[0].max),
        (0.0, 2.0),
        "RANGE from the terms"
    );
    assert_eq!(
        a.outputs[0].aggregation,
        Some(fuzzy::SNorm::Maximum),
        "ACCU of the rule block"
    );
    assert!(a.outputs[0].lock_previous && a.outputs[0].default == 50.0);
    assert_eq!(a.rules().count(), 3);
    let rows = grid(&a);
    assert_eq!(our_table(&a, &rows), our_table(&b, &rows));
    // A rule naming an undeclared variable, a missing END, a bad ACCU: refused with the line.
    for (bad, says) in [
        (
            fcl.replace("IF level IS ok", "IF depth IS ok"),
            "unknown variable `depth`",
        ),
        (fcl.replace("ACCU : MAX;", "ACCU : MOST;"), "line 31: ACCU `MOST`"),
        (
            fcl.replace("FUZZIFY rate", "FUZZIFY speed"),
            "`speed` is not declared",
        ),
    ] {
        let e = fuzzy::load_str(&bad, fuzzy::Format::Fcl, "tank.fcl")
            .unwrap_err()
            .to_string();
        assert!(e.contains(says), "{e}");
    }
}

#[test]
fn a_matlab_fis_reads_under_fuzzylite_semantics_on_request() {
    let f = path("tests/fuzzy/tipper.fis");
    let m = fuzzy::load(&f).unwrap();
    let l = fuzzy::load_as(&f, Some(fuzzy::Semantics::Fuzzylite)).unwrap();
    assert_eq!(
        (m.semantics, l.semantics),
        (fuzzy::Semantics::Matlab, fuzzy::Semantics::Fuzzylite)
    );
    assert_eq!(m.outputs[0].resolution, Some(101));
    assert_eq!(
        l.outputs[0].resolution, None,
        "fuzzylite's default 100 cell midpoints"
    );
    let x = [3.0, 8.0];
    let (ym, yl) = (
        m.evaluate(&x).unwrap().outputs[0],
        l.evaluate(&x).unwrap().outputs[0],
    );
    assert!(ym != yl && (ym - yl).abs() < 0.05, "{ym} vs {yl}");
    // Other formats state their semantics in the file.
    assert!(fuzzy::load_as(
        &path("calibration/gripper.fcl"),
        Some(fuzzy::Semantics::Fuzzylite)
    )
    .is_err());
}

// Tests of the library's internal helpers (moved from its `#[cfg(test)]` modules, so the library is
// built once for the suite, not a second time as its own unit-test binary).

mod ops_units {
    use workcell::fuzzy::ops::{Activation, Comparison, Hedge, SNorm, TNorm};

    #[test]
    fn norms_meet_their_boundary_conditions() {
        for t in TNorm::ALL {
            for a in [0.0, 0.25, 0.5, 1.0] {
                assert!((t.compute(a, 1.0) - a).abs() < 1e-12, "{t:?} identity at {a}");
                assert_eq!(t.compute(a, 0.0), 0.0, "{t:?} zero at {a}");
            }
            assert_eq!(TNorm::parse(t.fll_name()), Some(t));
            assert_eq!(TNorm::parse(t.fis_name()), Some(t));
            assert_eq!(TNorm::parse(t.fcl_name()), Some(t));
        }
        for s in SNorm::ALL {
            for a in [0.0, 0.25, 0.5, 1.0] {
                assert!((s.compute(a, 0.0) - a).abs() < 1e-12, "{s:?} identity at {a}");
            }
            assert_eq!(SNorm::parse(s.fll_name()), Some(s));
            assert_eq!(SNorm::parse(s.fcl_name()), Some(s));
        }
        assert!((TNorm::EinsteinProduct.compute(0.5, 0.5) - 0.2).abs() < 1e-12);
        assert!((SNorm::EinsteinSum.compute(0.5, 0.5) - 0.8).abs() < 1e-12);
        assert!((Hedge::Extremely.apply(0.25) - 0.125).abs() < 1e-12);
        assert!((Hedge::Seldom.apply(0.5) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn activation_text_round_trips() {
        for a in [
            Activation::General,
            Activation::First {
                rules: 2,
                threshold: 0.25,
            },
            Activation::Last {
                rules: 1,
                threshold: 0.0,
            },
            Activation::Highest { rules: 3 },
            Activation::Lowest { rules: 1 },
            Activation::Proportional,
            Activation::Threshold {
                comparison: Comparison::Gt,
                value: 0.5,
            },
        ] {
            assert_eq!(Activation::parse(&a.fll_text()), Ok(a));
        }
        assert!(Activation::parse("Sometimes").is_err());
    }
}

mod expr_units {
    use workcell::fuzzy::expr::Formula;

    fn slot(n: &str) -> Option<usize> {
        ["x", "inputX", "outputFx"].iter().position(|s| *s == n)
    }

    #[test]
    fn evaluates_fuzzylites_example_functions() {
        let f = Formula::parse("sin(inputX)/inputX", &slot).unwrap();
        assert!((f.eval(&[0.0, 2.0, 0.0]) - 2f64.sin() / 2.0).abs() < 1e-15);
        let g = Formula::parse("fabs ( outputFx-inputX )", &slot).unwrap();
        assert_eq!(g.eval(&[0.0, 0.25, 1.0]), 0.75);
        let h = Formula::parse("-2^2 + 3*(x - 1) % 2 + pow(2, 3) + (x >= 1) + 1e-3", &slot).unwrap();
        assert!((h.eval(&[2.0, 0.0, 0.0]) - (-4.0 + 1.0 + 8.0 + 1.0 + 1e-3)).abs() < 1e-12);
    }

    #[test]
    fn refuses_what_it_does_not_know_and_bounds_nesting() {
        assert!(Formula::parse("system(\"rm\")", &slot).is_err());
        assert!(Formula::parse("y + 1", &slot).is_err());
        assert!(Formula::parse("sin(1, 2)", &slot).is_err());
        assert!(Formula::parse("1 +", &slot).is_err());
        assert!(Formula::parse("(1))", &slot).is_err());
        let deep = format!("{}1{}", "(".repeat(200), ")".repeat(200));
        assert!(Formula::parse(&deep, &slot).unwrap_err().contains("nested"));
        assert!(Formula::parse(&"-".repeat(300), &slot).is_err());
        assert!(Formula::parse(&"1+".repeat(3000), &slot)
            .unwrap_err()
            .contains("longer"));
    }
}
