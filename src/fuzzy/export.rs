//! Writes a loaded system as TOML (ours), `.fis` or `.fcl`. Loading the text back gives the same
//! outputs: what a format cannot say natively travels in its documented extension (FCL comments,
//! extra `.fis` keys), and what it cannot say at all (a hybrid system's per-output defuzzifiers in
//! `.fis`, for instance) is refused with the reason instead of written wrong.

use super::engine::{
    Defuzz, Output, RuleBlock, Semantics, System, Variable, WeightedKind, FUZZYLITE_RESOLUTION,
};
use super::fis::{hedge_code, MATLAB_SAMPLES};
use super::fll::class_of;
use super::mf::Mf;
use super::ops::{Activation, Hedge};
use super::rules::{Expr, Rule, VarRef};
use super::FuzzyError;
use std::fmt::Write;

fn num(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else {
        format!("{v}")
    }
}

fn quote(s: &str) -> String {
    let mut o = String::with_capacity(s.len() + 2);
    o.push('"');
    for c in s.chars() {
        match c {
            '"' => o.push_str("\\\""),
            '\\' => o.push_str("\\\\"),
            '\n' => o.push_str("\\n"),
            c => o.push(c),
        }
    }
    o.push('"');
    o
}

fn var_name(sys: &System, v: VarRef) -> &Variable {
    match v {
        VarRef::Input(i) => &sys.inputs[i],
        VarRef::Output(o) => &sys.outputs[o].var,
    }
}

fn prop(sys: &System, var: VarRef, term: Option<usize>, hedges: &[Hedge]) -> String {
    let v = var_name(sys, var);
    let mut words: Vec<&str> = hedges.iter().map(|h| h.name()).collect();
    if let Some(t) = term {
        words.push(&v.terms[t].name);
    }
    format!("{} is {}", v.name, words.join(" "))
}

fn expr_text(sys: &System, e: &Expr, parent_and: bool) -> String {
    match e {
        Expr::Is { var, term, hedges } => prop(sys, *var, *term, hedges),
        Expr::Not(inner) => match inner.as_ref() {
            Expr::Is { var, term, hedges } => {
                let mut h = vec![Hedge::Not];
                h.extend(hedges);
                prop(sys, *var, *term, &h)
            }
            other => format!("not ({})", expr_text(sys, other, false)),
        },
        Expr::And(p) => p
            .iter()
            .map(|x| expr_text(sys, x, true))
            .collect::<Vec<_>>()
            .join(" and "),
        Expr::Or(p) => {
            let t = p
                .iter()
                .map(|x| expr_text(sys, x, false))
                .collect::<Vec<_>>()
                .join(" or ");
            if parent_and {
                format!("({t})")
            } else {
                t
            }
        }
    }
}

/// A rule in canonical text (`if … then … with w`), readable by every loader here and by fuzzylite.
pub fn rule_text(sys: &System, r: &Rule) -> String {
    let cons: Vec<String> = r
        .consequents
        .iter()
        .map(|c| prop(sys, VarRef::Output(c.output), Some(c.term), &c.hedges))
        .collect();
    let mut t = format!(
        "if {} then {}",
        expr_text(sys, &r.antecedent, false),
        cons.join(" and ")
    );
    if r.weight != 1.0 {
        let _ = write!(t, " with {}", num(r.weight));
    }
    t
}

fn params(p: &[f64]) -> String {
    p.iter().map(|v| num(*v)).collect::<Vec<_>>().join(" ")
}

// ---------------------------------------------------------------------------------------------- TOML

fn toml_term(t: &super::engine::Term) -> String {
    let (mf, p): (&str, Vec<f64>) = match &t.mf {
        Mf::Triangle { a, b, c } => ("triangle", vec![*a, *b, *c]),
        Mf::Points(pts) => ("discrete", pts.iter().flat_map(|p| [p.0, p.1]).collect()),
        Mf::SigmoidDifference { .. } | Mf::SigmoidProduct { .. } => {
            let (class, p) = class_of(&t.mf);
            (
                if class == "SigmoidDifference" {
                    "sigmoid_difference"
                } else {
                    "sigmoid_product"
                },
                p,
            )
        }
        Mf::Trapezoid { a, b, c, d } => ("trapezoid", vec![*a, *b, *c, *d]),
        Mf::Gaussian { sigma, c } => ("gaussian", vec![*sigma, *c]),
        Mf::Gaussian2 { s1, c1, s2, c2 } => ("gaussian2", vec![*s1, *c1, *s2, *c2]),
        Mf::Bell { a, b, c } => ("bell", vec![*a, *b, *c]),
        Mf::Sigmoid { a, c } => ("sigmoid", vec![*a, *c]),
        Mf::S { a, b } => ("s", vec![*a, *b]),
        Mf::Z { a, b } => ("z", vec![*a, *b]),
        Mf::Pi { a, b, c, d } => ("pi", vec![*a, *b, *c, *d]),
        Mf::Singleton { v } => ("singleton", vec![*v]),
        Mf::Function(f) => {
            let mut s = format!(
                "{{ name = {}, mf = \"function\", formula = {}",
                quote(&t.name),
                quote(&f.text)
            );
            if t.height != 1.0 {
                let _ = write!(s, ", height = {:?}", t.height);
            }
            s.push_str(" }");
            return s;
        }
        other => class_of(other),
    };
    let mut s = format!(
        "{{ name = {}, mf = \"{}\", params = [{}]",
        quote(&t.name),
        mf.to_ascii_lowercase(),
        p.iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(", ")
    );
    if t.height != 1.0 {
        let _ = write!(s, ", height = {:?}", t.height);
    }
    s.push_str(" }");
    s
}

fn toml_defuzz(d: Defuzz) -> String {
    let w = |k: WeightedKind| match k {
        WeightedKind::Automatic => String::new(),
        k => format!(" {}", k.name()),
    };
    match d {
        Defuzz::Centroid => "centroid".into(),
        Defuzz::Bisector => "bisector".into(),
        Defuzz::MeanOfMax => "mom".into(),
        Defuzz::SmallestOfMax => "som".into(),
        Defuzz::LargestOfMax => "lom".into(),
        Defuzz::WeightedAverage(k) => format!("weighted_average{}", w(k)),
        Defuzz::WeightedSum(k) => format!("weighted_sum{}", w(k)),
    }
}

fn toml_var(out: &mut String, table: &str, v: &Variable, o: Option<&Output>) {
    let _ = writeln!(
        out,
        "\n[[{table}]]\nname = {}\nrange = [{:?}, {:?}]",
        quote(&v.name),
        v.min,
        v.max
    );
    if v.lock_range {
        out.push_str("lock_range = true\n");
    }
    if let Some(o) = o {
        let _ = writeln!(
            out,
            "default = {}\naggregation = \"{}\"\ndefuzzification = \"{}\"",
            if o.default.is_nan() {
                "\"nan\"".into()
            } else {
                format!("{:?}", o.default)
            },
            o.aggregation.map(|s| s.toml_name()).unwrap_or("none"),
            toml_defuzz(o.defuzz)
        );
        if let Some(r) = o.resolution {
            let _ = writeln!(out, "resolution = {r}");
        }
        if o.lock_previous {
            out.push_str("lock_previous = true\n");
        }
    }
    out.push_str("terms = [\n");
    for t in &v.terms {
        let _ = writeln!(out, "  {},", toml_term(t));
    }
    out.push_str("]\n");
}

/// Our TOML format.
pub fn to_toml(sys: &System) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "[system]\nname = {}\ntype = \"{}\"\nsemantics = \"{}\"",
        quote(&sys.name),
        sys.kind().name(),
        match sys.semantics {
            Semantics::Matlab => "matlab",
            Semantics::Fuzzylite => "fuzzylite",
        }
    );
    for v in &sys.inputs {
        toml_var(&mut out, "inputs", v, None);
    }
    for o in &sys.outputs {
        toml_var(&mut out, "outputs", &o.var, Some(o));
    }
    for b in &sys.blocks {
        let _ = writeln!(
            out,
            "\n[[blocks]]\nname = {}\nand = \"{}\"\nor = \"{}\"\nimplication = \"{}\"\nactivation = \"{}\"\nrules = [",
            quote(&b.name),
            b.conjunction.map(|t| t.toml_name()).unwrap_or("none"),
            b.disjunction.map(|t| t.toml_name()).unwrap_or("none"),
            b.implication.map(|t| t.toml_name()).unwrap_or("none"),
            b.activation.fll_text()
        );
        for r in &b.rules {
            let _ = writeln!(out, "  {},", quote(&rule_text(sys, r)));
        }
        out.push_str("]\n");
    }
    out
}

// ----------------------------------------------------------------------------------------------- FCL

fn fcl_term(t: &super::engine::Term) -> String {
    let spec = match &t.mf {
        Mf::Points(p) => p
            .iter()
            .map(|(x, y)| format!("({}, {})", num(*x), num(*y)))
            .collect::<Vec<_>>()
            .join(" "),
        Mf::Constant { v } | Mf::Singleton { v } => num(*v),
        Mf::Function(f) => format!("Function {}", f.text),
        m => {
            let (class, p) = class_of(m);
            format!("{class} {}", params(&p))
        }
    };
    if t.height != 1.0 && !matches!(t.mf, Mf::Function(_) | Mf::Constant { .. } | Mf::Singleton { .. }) {
        format!("TERM {} := {spec} {};", t.name, num(t.height))
    } else {
        format!("TERM {} := {spec};", t.name)
    }
}

fn fcl_method(o: &Output) -> String {
    // Name the weighted type only where fuzzylite's automatic choice would differ.
    let forced = |k: WeightedKind| {
        let all_values = o.var.terms.iter().all(|t| t.mf.is_value_term());
        match k {
            WeightedKind::TakagiSugeno if !all_values => " TakagiSugeno",
            WeightedKind::Tsukamoto if o.var.terms.iter().any(|t| t.mf.is_value_term()) => " Tsukamoto",
            _ => "",
        }
    };
    match o.defuzz {
        Defuzz::Centroid => "COG".into(),
        Defuzz::Bisector => "COA".into(),
        Defuzz::MeanOfMax => "MM".into(),
        Defuzz::SmallestOfMax => "LM".into(),
        Defuzz::LargestOfMax => "RM".into(),
        Defuzz::WeightedAverage(k) => format!("COGS{}", forced(k)),
        Defuzz::WeightedSum(k) => format!("COGSS{}", forced(k)),
    }
}

/// IEC 61131-7 FCL (with this project's pragmas where the standard has no word; see `fcl`).
pub fn to_fcl(sys: &System) -> Result<String, FuzzyError> {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "FUNCTION_BLOCK {}",
        sys.name.replace(char::is_whitespace, "_")
    );
    if sys.semantics == Semantics::Matlab {
        out.push_str("// workcell: semantics = matlab\n");
    }
    out.push_str("\nVAR_INPUT\n");
    for v in &sys.inputs {
        let _ = writeln!(out, "  {} : REAL;", v.name);
    }
    out.push_str("END_VAR\n\nVAR_OUTPUT\n");
    for o in &sys.outputs {
        let _ = writeln!(out, "  {} : REAL;", o.var.name);
    }
    out.push_str("END_VAR\n");
    for v in &sys.inputs {
        fcl_fuzzify(&mut out, v);
    }
    for o in &sys.outputs {
        fcl_defuzzify(&mut out, o, sys.semantics);
    }
    for b in &sys.blocks {
        fcl_rule_block(&mut out, sys, b);
    }
    out.push_str("\nEND_FUNCTION_BLOCK\n");
    Ok(out)
}

/// An input's `FUZZIFY` block.
fn fcl_fuzzify(out: &mut String, v: &Variable) {
    let _ = writeln!(
        out,
        "\nFUZZIFY {}\n  RANGE := ({} .. {});",
        v.name,
        num(v.min),
        num(v.max)
    );
    for t in &v.terms {
        let _ = writeln!(out, "  {}", fcl_term(t));
    }
    if v.lock_range {
        // fuzzylite's FCL has LOCK only for outputs.
        out.push_str("  // workcell: lock = range\n");
    }
    out.push_str("END_FUZZIFY\n");
}

/// An output's `DEFUZZIFY` block (a resolution pragma where it is not the `semantics`' default).
fn fcl_defuzzify(out: &mut String, o: &Output, semantics: Semantics) {
    let v = &o.var;
    let _ = writeln!(
        out,
        "\nDEFUZZIFY {}\n  RANGE := ({} .. {});",
        v.name,
        num(v.min),
        num(v.max)
    );
    for t in &v.terms {
        let _ = writeln!(out, "  {}", fcl_term(t));
    }
    let _ = writeln!(out, "  METHOD : {};", fcl_method(o));
    if let Some(a) = o.aggregation {
        let _ = writeln!(out, "  ACCU : {};", a.fcl_name());
    }
    let _ = writeln!(
        out,
        "  DEFAULT := {}{};",
        num(o.default),
        if o.lock_previous { " | NC" } else { "" }
    );
    if v.lock_range {
        out.push_str("  LOCK : RANGE;\n");
    }
    let default_res = match semantics {
        Semantics::Matlab => None,
        Semantics::Fuzzylite => Some(FUZZYLITE_RESOLUTION),
    };
    if !o.defuzz.is_weighted() && o.resolution.or(default_res) != default_res {
        let _ = writeln!(
            out,
            "  // workcell: resolution = {}",
            o.resolution
                .map(|r| r.to_string())
                .unwrap_or_else(|| "exact".into())
        );
    }
    out.push_str("END_DEFUZZIFY\n");
}

/// A `RULEBLOCK` (an activation pragma unless it is General).
fn fcl_rule_block(out: &mut String, sys: &System, b: &RuleBlock) {
    let _ = writeln!(out, "\nRULEBLOCK {}", b.name.replace(char::is_whitespace, "_"));
    if let Some(t) = b.conjunction {
        let _ = writeln!(out, "  AND : {};", t.fcl_name());
    }
    if let Some(s) = b.disjunction {
        let _ = writeln!(out, "  OR : {};", s.fcl_name());
    }
    if let Some(t) = b.implication {
        let _ = writeln!(out, "  ACT : {};", t.fcl_name());
    }
    if b.activation != Activation::General {
        let _ = writeln!(out, "  // workcell: activation = {}", b.activation.fll_text());
    }
    for (i, r) in b.rules.iter().enumerate() {
        let _ = writeln!(out, "  RULE {} : {};", i + 1, rule_text(sys, r));
    }
    out.push_str("END_RULEBLOCK\n");
}

// ----------------------------------------------------------------------------------------------- FIS

fn fis_mf(t: &super::engine::Term) -> Result<String, String> {
    if t.height != 1.0 {
        return Err(format!(
            "term `{}` has height {}: .fis has no heights",
            t.name, t.height
        ));
    }
    let (ty, p): (&str, Vec<f64>) = match &t.mf {
        Mf::Triangle { a, b, c } => ("trimf", vec![*a, *b, *c]),
        Mf::Trapezoid { a, b, c, d } => ("trapmf", vec![*a, *b, *c, *d]),
        Mf::Gaussian { sigma, c } => ("gaussmf", vec![*sigma, *c]),
        Mf::Gaussian2 { s1, c1, s2, c2 } => ("gauss2mf", vec![*s1, *c1, *s2, *c2]),
        Mf::Bell { a, b, c } => ("gbellmf", vec![*a, *b, *c]),
        Mf::Sigmoid { a, c } => ("sigmf", vec![*a, *c]),
        Mf::S { a, b } => ("smf", vec![*a, *b]),
        Mf::Z { a, b } => ("zmf", vec![*a, *b]),
        Mf::Pi { a, b, c, d } => ("pimf", vec![*a, *b, *c, *d]),
        Mf::SigmoidDifference {
            left,
            rising,
            falling,
            right,
        } => ("dsigmf", vec![*rising, *left, *falling, *right]),
        Mf::SigmoidProduct {
            left,
            rising,
            falling,
            right,
        } => ("psigmf", vec![*rising, *left, *falling, *right]),
        Mf::Constant { v } => ("constant", vec![*v]),
        Mf::Linear { coefs } => ("linear", coefs.clone()),
        Mf::Function(f) => return Ok(format!("'{}':'function',[{}]", t.name, f.text)),
        Mf::Singleton { v } => {
            return Err(format!(
                "term `{}` is a singleton at {v}: .fis has none (use constant)",
                t.name
            ))
        }
        m => {
            let (class, p) = class_of(m);
            let ty = match class {
                "Ramp" => "rampmf",
                "Cosine" => "cosinemf",
                "Concave" => "concavemf",
                "Spike" => "spikemf",
                "Rectangle" => "rectmf",
                "Binary" => "binarymf",
                _ => "discretemf",
            };
            (ty, p)
        }
    };
    Ok(format!("'{}':'{ty}',[{}]", t.name, params(&p)))
}

/// Flattens an antecedent into one code per input and a connection (1 and, 2 or), if `.fis` can say it.
fn fis_antecedent(sys: &System, e: &Expr, codes: &mut [f64]) -> Result<u8, String> {
    let atom = |e: &Expr, codes: &mut [f64]| -> Result<(), String> {
        let (neg, var, term, hedges) = match e {
            Expr::Is { var, term, hedges } => (false, *var, *term, hedges.clone()),
            Expr::Not(inner) => match inner.as_ref() {
                Expr::Is { var, term, hedges } => (true, *var, *term, hedges.clone()),
                _ => return Err("a negated group".into()),
            },
            _ => return Err("nested and / or".into()),
        };
        let VarRef::Input(i) = var else {
            return Err("an output in an antecedent".into());
        };
        let (neg, hedges) = match hedges.split_first() {
            Some((Hedge::Not, rest)) => (!neg, rest.to_vec()),
            _ => (neg, hedges),
        };
        let frac = hedge_code(&hedges).ok_or("a hedge combination .fis has no code for")?;
        if codes[i] != 0.0 {
            return Err(format!("input `{}` twice", sys.inputs[i].name));
        }
        let k = term.map(|t| t + 1).unwrap_or(0) as f64 + frac;
        codes[i] = if neg { -k } else { k };
        Ok(())
    };
    match e {
        Expr::And(p) | Expr::Or(p) => {
            for x in p {
                atom(x, codes)?;
            }
            Ok(if matches!(e, Expr::And(_)) { 1 } else { 2 })
        }
        single => atom(single, codes).map(|_| 1),
    }
}

/// MATLAB `.fis` (with fuzzylite's term names and hedge codes; `Semantics`, `Resolution`,
/// `Default`, `LockRange`, `LockPrevious` keys where the values are not the format's defaults).
pub fn to_fis(sys: &System) -> Result<String, FuzzyError> {
    let defuzz = fis_defuzz(sys)?;
    let mut out = String::new();
    let rules: Vec<&Rule> = sys.rules().collect();
    fis_system(&mut out, sys, defuzz, rules.len());
    for (i, v) in sys.inputs.iter().enumerate() {
        fis_var(&mut out, sys, format!("Input{}", i + 1), v, None)?;
    }
    for (i, o) in sys.outputs.iter().enumerate() {
        fis_var(&mut out, sys, format!("Output{}", i + 1), &o.var, Some(o))?;
    }
    out.push_str("\n[Rules]\n");
    for r in rules {
        fis_rule(&mut out, sys, r)?;
    }
    Ok(out)
}

/// Why `sys` cannot be written as `.fis`.
fn refuse(sys: &System, why: String) -> FuzzyError {
    FuzzyError::BadInput(format!(
        "`{}` cannot be written as .fis: {why}; export to fcl instead",
        sys.name
    ))
}

/// The one `DefuzzMethod` of `sys`, once its outputs and rule blocks are known to agree in what
/// `.fis` says once for all.
fn fis_defuzz(sys: &System) -> Result<&'static str, FuzzyError> {
    let first = &sys.outputs[0];
    if sys.outputs.iter().any(|o| {
        o.defuzz != first.defuzz || o.aggregation != first.aggregation || o.resolution != first.resolution
    }) {
        return Err(refuse(
            sys,
            "its outputs differ in defuzzifier, aggregation or resolution".into(),
        ));
    }
    let b0 = &sys.blocks[0];
    if sys.blocks.iter().any(|b| {
        b.conjunction != b0.conjunction || b.disjunction != b0.disjunction || b.implication != b0.implication
    }) {
        return Err(refuse(sys, "its rule blocks use different operators".into()));
    }
    if sys.blocks.iter().any(|b| b.activation != Activation::General) {
        return Err(refuse(sys, "a rule block activates other than General".into()));
    }
    Ok(match first.defuzz {
        Defuzz::Centroid => "centroid",
        Defuzz::Bisector => "bisector",
        Defuzz::MeanOfMax => "mom",
        Defuzz::SmallestOfMax => "som",
        Defuzz::LargestOfMax => "lom",
        Defuzz::WeightedAverage(WeightedKind::Automatic) => "wtaver",
        Defuzz::WeightedSum(WeightedKind::Automatic) => "wtsum",
        _ => return Err(refuse(sys, "its weighted defuzzifier forces a type".into())),
    })
}

/// The `[System]` section (`Semantics` and `Resolution` where they are not what the file implies).
fn fis_system(out: &mut String, sys: &System, defuzz: &str, n_rules: usize) {
    let first = &sys.outputs[0];
    let b0 = &sys.blocks[0];
    let kind = sys.kind();
    let _ = writeln!(
        out,
        "[System]\nName='{}'\nType='{}'\nVersion=2.0\nNumInputs={}\nNumOutputs={}\nNumRules={}\nAndMethod='{}'\nOrMethod='{}'\nImpMethod='{}'\nAggMethod='{}'\nDefuzzMethod='{defuzz}'",
        sys.name,
        kind.name(),
        sys.inputs.len(),
        sys.outputs.len(),
        n_rules,
        b0.conjunction.map(|t| t.fis_name()).unwrap_or(""),
        b0.disjunction.map(|t| t.fis_name()).unwrap_or(""),
        b0.implication.map(|t| t.fis_name()).unwrap_or(""),
        first.aggregation.map(|t| t.fis_name()).unwrap_or(""),
    );
    let detected = if matches!(kind, super::Kind::Tsukamoto | super::Kind::Hybrid) {
        Semantics::Fuzzylite
    } else {
        Semantics::Matlab
    };
    if sys.semantics != detected {
        let _ = writeln!(
            out,
            "Semantics='{}'",
            if sys.semantics == Semantics::Matlab {
                "matlab"
            } else {
                "fuzzylite"
            }
        );
    }
    let default_res = match sys.semantics {
        Semantics::Matlab => Some(MATLAB_SAMPLES),
        Semantics::Fuzzylite => None,
    };
    if first.resolution != default_res {
        let _ = writeln!(
            out,
            "Resolution={}",
            first
                .resolution
                .map(|r| r.to_string())
                .unwrap_or_else(|| "'exact'".into())
        );
    }
}

/// A variable's section `sec` (`[InputN]`, or `[OutputN]` with the output `o`).
fn fis_var(
    out: &mut String,
    sys: &System,
    sec: String,
    v: &Variable,
    o: Option<&Output>,
) -> Result<(), FuzzyError> {
    let _ = writeln!(
        out,
        "\n[{sec}]\nName='{}'\nRange=[{} {}]\nNumMFs={}",
        v.name,
        num(v.min),
        num(v.max),
        v.terms.len()
    );
    for (i, t) in v.terms.iter().enumerate() {
        let _ = writeln!(out, "MF{}={}", i + 1, fis_mf(t).map_err(|why| refuse(sys, why))?);
    }
    if v.lock_range && (o.is_some() || sys.semantics == Semantics::Fuzzylite) {
        out.push_str("LockRange=1\n");
    }
    if let Some(o) = o {
        let default = match sys.semantics {
            Semantics::Matlab => 0.5 * (v.min + v.max),
            Semantics::Fuzzylite => f64::NAN,
        };
        if !(o.default == default || o.default.is_nan() && default.is_nan()) {
            let _ = writeln!(out, "Default={}", num(o.default));
        }
        if o.lock_previous {
            out.push_str("LockPrevious=1\n");
        }
    }
    Ok(())
}

/// A `[Rules]` line: `i1 i2 ..., o1 o2 ... (w) : c`.
fn fis_rule(out: &mut String, sys: &System, r: &Rule) -> Result<(), FuzzyError> {
    let mut ins = vec![0.0; sys.inputs.len()];
    let conn = fis_antecedent(sys, &r.antecedent, &mut ins)
        .map_err(|why| refuse(sys, format!("rule `{}` has {why}", r.text)))?;
    let mut outs = vec![0.0; sys.outputs.len()];
    for c in &r.consequents {
        let (neg, hedges) = match c.hedges.split_first() {
            Some((Hedge::Not, rest)) => (true, rest),
            _ => (false, &c.hedges[..]),
        };
        let frac = hedge_code(hedges).ok_or_else(|| {
            refuse(
                sys,
                format!("rule `{}` has a consequent hedge .fis has no code for", r.text),
            )
        })?;
        if outs[c.output] != 0.0 {
            return Err(refuse(
                sys,
                format!("rule `{}` concludes twice on one output", r.text),
            ));
        }
        let k = (c.term + 1) as f64 + frac;
        outs[c.output] = if neg { -k } else { k };
    }
    let _ = writeln!(
        out,
        "{}, {} ({}) : {conn}",
        params(&ins),
        params(&outs),
        num(r.weight)
    );
    Ok(())
}

/// fuzzylite's FLL (for checking against the `fuzzylite` command; fuzzylite semantics only).
pub fn to_fll(sys: &System) -> String {
    let mut out = format!("Engine: {}\n", sys.name);
    let term = |t: &super::engine::Term| match &t.mf {
        Mf::Function(f) => format!("  term: {} Function {}\n", t.name, f.text),
        m => {
            let (class, p) = class_of(m);
            let h = if t.height != 1.0 {
                format!(" {}", num(t.height))
            } else {
                String::new()
            };
            format!("  term: {} {class} {}{h}\n", t.name, params(&p))
        }
    };
    for v in &sys.inputs {
        let _ = write!(
            out,
            "InputVariable: {}\n  enabled: true\n  range: {} {}\n  lock-range: {}\n",
            v.name,
            num(v.min),
            num(v.max),
            v.lock_range
        );
        v.terms.iter().for_each(|t| out.push_str(&term(t)));
    }
    for o in &sys.outputs {
        let v = &o.var;
        let d = match o.defuzz {
            Defuzz::Centroid => "Centroid",
            Defuzz::Bisector => "Bisector",
            Defuzz::MeanOfMax => "MeanOfMaximum",
            Defuzz::SmallestOfMax => "SmallestOfMaximum",
            Defuzz::LargestOfMax => "LargestOfMaximum",
            Defuzz::WeightedAverage(_) => "WeightedAverage",
            Defuzz::WeightedSum(_) => "WeightedSum",
        };
        let param = match o.defuzz {
            Defuzz::WeightedAverage(k) | Defuzz::WeightedSum(k) => k.name().to_string(),
            _ => o.resolution.unwrap_or(FUZZYLITE_RESOLUTION).to_string(),
        };
        let _ = write!(
            out,
            "OutputVariable: {}\n  enabled: true\n  range: {} {}\n  lock-range: {}\n  aggregation: {}\n  defuzzifier: {d} {param}\n  default: {}\n  lock-previous: {}\n",
            v.name,
            num(v.min),
            num(v.max),
            v.lock_range,
            o.aggregation.map(|s| s.fll_name()).unwrap_or("none"),
            num(o.default),
            o.lock_previous
        );
        v.terms.iter().for_each(|t| out.push_str(&term(t)));
    }
    for b in &sys.blocks {
        let _ = write!(
            out,
            "RuleBlock: {}\n  enabled: true\n  conjunction: {}\n  disjunction: {}\n  implication: {}\n  activation: {}\n",
            b.name,
            b.conjunction.map(|t| t.fll_name()).unwrap_or("none"),
            b.disjunction.map(|t| t.fll_name()).unwrap_or("none"),
            b.implication.map(|t| t.fll_name()).unwrap_or("none"),
            b.activation.fll_text()
        );
        for r in &b.rules {
            let _ = writeln!(out, "  rule: {}", rule_text(sys, r));
        }
    }
    out
}
