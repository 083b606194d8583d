//! IEC 61131-7 Fuzzy Control Language (`.fcl`), as PLC tools and fuzzylite write it.
//!
//! ```text
//! FUNCTION_BLOCK name
//! VAR_INPUT x : REAL; END_VAR          VAR_OUTPUT y : REAL; END_VAR
//! FUZZIFY x  RANGE := (0 .. 10);  TERM low := (0, 1) (5, 0);  TERM mid := Triangle 2 5 8;  END_FUZZIFY
//! DEFUZZIFY y  TERM t := 5.0;  METHOD : CoG | CoGS | CoA | LM | RM | MM;  ACCU : MAX | BSUM | NSUM | …;
//!              DEFAULT := 0 [| NC];  RANGE := (0 .. 30);  LOCK : RANGE;  END_DEFUZZIFY
//! RULEBLOCK rb  AND : MIN | PROD | BDIF | …;  OR : MAX | ASUM | BSUM | …;  ACT : MIN | PROD;  ACCU : MAX;
//!               RULE 1 : IF x IS low THEN y IS t WITH 0.5;  END_RULEBLOCK
//! END_FUNCTION_BLOCK
//! ```
//! Terms are the standard's points `(x, μ)` and singletons, or fuzzylite's named shapes; keywords
//! are case-insensitive; `(* … *)` and `//` are comments. A variable without `RANGE` spans its terms'
//! points; `ACCU` in a rule block applies to the outputs its rules conclude on (the standard's place),
//! in `DEFUZZIFY` to that output (fuzzylite's). `NC` (no change) keeps the previous value.
//!
//! Semantics are fuzzylite's (resolution 100 for CoG) unless a pragma says otherwise. The standard
//! has no word for them, so this project writes its settings as line comments FCL tools skip
//! (fuzzylite accepts `//` lines, not `(* *)` inside blocks nor `{ }` pragmas) —
//! `// workcell: semantics = matlab` after `FUNCTION_BLOCK`, `// workcell: resolution = 200` (or
//! `exact`) in a `DEFUZZIFY`, `// workcell: lock = range` in a `FUZZIFY` (fuzzylite's FCL has `LOCK`
//! for outputs only), `// workcell: activation = Highest 2` in a `RULEBLOCK` — and reads them back
//! (also as `(* workcell: … *)` or an IEC 61131-3 pragma `{ workcell: … }`), so an exported
//! controller loads here with the same outputs and still loads in fuzzylite. Other pragmas are ignored.

use super::build::{
    opt_snorm, opt_tnorm, parse_defuzz, Draft, DraftBlock, DraftOutput, DraftTerm, DraftVar, TermSrc,
};
use super::engine::{Defuzz, Semantics};
use super::fll::{number, term_from_words};
use super::mf::Mf;
use super::ops::{Activation, SNorm};
use super::FuzzyError;

enum Block {
    Top,
    Vars,
    Var(bool, usize),
    Rules(usize),
}

/// Removes `(* … *)` and `//` comments; keeps `{ … }` pragmas, and comments that are this
/// project's settings (`// workcell: …`, `(* workcell: … *)`), as statements of their own.
fn strip_comments(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while !rest.is_empty() {
        if let Some(r) = rest.strip_prefix("(*") {
            let end = r.find("*)").unwrap_or(r.len());
            let body = r[..end].trim();
            if body.starts_with("workcell:") {
                out.push_str("\n{");
                out.push_str(&body.replace('\n', " "));
                out.push_str("}\n");
            }
            rest = r.get(end + 2..).unwrap_or("");
        } else if let Some(r) = rest.strip_prefix("//") {
            let end = r.find('\n').unwrap_or(r.len());
            let body = r[..end].trim();
            if body.starts_with("workcell:") {
                out.push_str("\n{");
                out.push_str(body);
                out.push_str("}\n");
            }
            rest = &r[end..];
        } else if let Some(r) = rest.strip_prefix('{') {
            let end = r.find('}').unwrap_or(r.len());
            out.push_str("\n{");
            out.push_str(&r[..end].replace('\n', " "));
            out.push_str("}\n");
            rest = r.get(end + 1..).unwrap_or("");
        } else {
            // cannot fire: `rest` is not empty.
            let c = rest.chars().next().expect("non-empty");
            out.push(c);
            rest = &rest[c.len_utf8()..];
        }
    }
    out
}

fn points(spec: &str) -> Result<Vec<f64>, String> {
    let mut out = Vec::new();
    for group in spec.split('(').map(str::trim).filter(|g| !g.is_empty()) {
        let inner = group
            .strip_suffix(')')
            .ok_or_else(|| format!("`({group}` is not `(x, μ)`"))?;
        let nums: Vec<f64> = inner
            .split([',', ' '])
            .filter(|t| !t.trim().is_empty())
            .map(|t| number(t.trim()))
            .collect::<Result<_, _>>()?;
        if nums.len() != 2 {
            return Err(format!("`({inner})` is not `(x, μ)`"));
        }
        out.extend(nums);
    }
    Ok(out)
}

fn term(name: &str, spec: &str) -> Result<DraftTerm, String> {
    let spec = spec.trim();
    if spec.starts_with('(') {
        let p = points(spec).map_err(|e| format!("term `{name}`: {e}"))?;
        let mf = Mf::from_params("discrete", &p).map_err(|e| format!("term `{name}`: {e}"))?;
        return Ok(DraftTerm {
            name: name.to_string(),
            src: TermSrc::Mf(mf),
            height: 1.0,
        });
    }
    if let Ok(v) = number(spec) {
        if !v.is_finite() {
            return Err(format!("term `{name}`: a singleton must be finite"));
        }
        return Ok(DraftTerm {
            name: name.to_string(),
            src: TermSrc::Mf(Mf::Constant { v }),
            height: 1.0,
        });
    }
    term_from_words(&format!("{name} {spec}"))
}

/// `(a .. b)`.
fn range(v: &str) -> Result<(f64, f64), String> {
    let inner = v.trim().trim_start_matches('(').trim_end_matches(')');
    let (a, b) = inner
        .split_once("..")
        .ok_or_else(|| format!("range `{v}` is not `(min .. max)`"))?;
    Ok((number(a.trim())?, number(b.trim())?))
}

/// `KEY : value` or `KEY := value` → (KEY upper-cased, value).
fn key_value(s: &str) -> Option<(String, &str)> {
    let (k, v) = s.split_once(':')?;
    let v = v.strip_prefix('=').unwrap_or(v);
    Some((k.trim().to_ascii_uppercase(), v.trim()))
}

/// A `{ workcell: key = value }` pragma → (key, value); other pragmas → None (ignored).
fn pragma(s: &str) -> Option<(String, String)> {
    let inner = s.strip_prefix('{')?.strip_suffix('}')?.trim();
    let body = inner.strip_prefix("workcell:")?.trim();
    let (k, v) = body.split_once('=')?;
    Some((k.trim().to_ascii_lowercase(), v.trim().to_string()))
}

/// Parses `.fcl` text; `file` names the source in errors.
pub fn parse_fcl(text: &str, file: &str) -> Result<super::System, FuzzyError> {
    let text = strip_comments(text);
    let mut name = String::new();
    let mut semantics = Semantics::Fuzzylite;
    let mut declared: Vec<(String, bool)> = Vec::new();
    let mut var_output = false;
    let mut inputs: Vec<DraftVar> = Vec::new();
    let mut outputs: Vec<DraftOutput> = Vec::new();
    let mut accu_set = Vec::<bool>::new();
    let mut blocks: Vec<(DraftBlock, Option<SNorm>)> = Vec::new();
    let mut block = Block::Top;
    let mut resolution_pragma: Vec<Option<Option<usize>>> = Vec::new();
    for (ln, raw_line) in text.lines().enumerate() {
        let err = |message: String| FuzzyError::File {
            file: file.into(),
            message: format!("line {}: {message}", ln + 1),
        };
        let line = raw_line.trim();
        if line.is_empty() {
            continue;
        }
        let statements: Vec<&str> = if line.starts_with('{') {
            vec![line]
        } else {
            line.split(';').map(str::trim).filter(|s| !s.is_empty()).collect()
        };
        for st in statements {
            let mut words = st.split_whitespace();
            let first = words.next().unwrap_or("").to_ascii_uppercase();
            let rest_name = words.next().unwrap_or("").to_string();
            if st.starts_with('{') {
                let Some((k, v)) = pragma(st) else { continue };
                match (k.as_str(), &block) {
                    ("semantics", _) => semantics = super::parse_semantics(&v).map_err(err)?,
                    ("resolution", Block::Var(true, o)) => {
                        resolution_pragma[*o] = Some(if v.eq_ignore_ascii_case("exact") {
                            None
                        } else {
                            Some(
                                v.parse::<usize>()
                                    .map_err(|_| err(format!("resolution `{v}` is not a whole number")))?,
                            )
                        });
                    }
                    ("activation", Block::Rules(b)) => {
                        blocks[*b].0.activation = Activation::parse(&v).map_err(err)?
                    }
                    ("lock", Block::Var(false, i)) if v.eq_ignore_ascii_case("range") => {
                        inputs[*i].lock_range = true
                    }
                    (k, _) => return Err(err(format!("unknown or misplaced workcell pragma `{k}`"))),
                }
                continue;
            }
            match first.as_str() {
                "FUNCTION_BLOCK" => {
                    name = rest_name;
                    continue;
                }
                "END_FUNCTION_BLOCK" => continue,
                "VAR_INPUT" | "VAR_OUTPUT" => {
                    var_output = first == "VAR_OUTPUT";
                    block = Block::Vars;
                    continue;
                }
                "END_VAR" | "END_FUZZIFY" | "END_DEFUZZIFY" | "END_RULEBLOCK" => {
                    block = Block::Top;
                    continue;
                }
                "FUZZIFY" | "DEFUZZIFY" => {
                    let out = first == "DEFUZZIFY";
                    if rest_name.is_empty() {
                        return Err(err(format!("{first} needs a variable name")));
                    }
                    if !declared.iter().any(|(n, o)| *n == rest_name && *o == out) {
                        return Err(err(format!(
                            "`{rest_name}` is not declared in {}",
                            if out { "VAR_OUTPUT" } else { "VAR_INPUT" }
                        )));
                    }
                    let var = DraftVar {
                        name: rest_name,
                        min: f64::NAN,
                        max: f64::NAN,
                        lock_range: false,
                        terms: Vec::new(),
                    };
                    if out {
                        outputs.push(DraftOutput {
                            var,
                            default: Some(f64::NAN),
                            aggregation: None,
                            defuzz: Defuzz::Centroid,
                            resolution: None,
                            lock_previous: false,
                        });
                        accu_set.push(false);
                        resolution_pragma.push(None);
                        block = Block::Var(true, outputs.len() - 1);
                    } else {
                        inputs.push(var);
                        block = Block::Var(false, inputs.len() - 1);
                    }
                    continue;
                }
                "RULEBLOCK" => {
                    blocks.push((
                        DraftBlock {
                            name: rest_name,
                            conjunction: None,
                            disjunction: None,
                            implication: None,
                            activation: Activation::General,
                            rules: Vec::new(),
                        },
                        None,
                    ));
                    block = Block::Rules(blocks.len() - 1);
                    continue;
                }
                _ => {}
            }
            match block {
                Block::Top => return Err(err(format!("unexpected `{st}`"))),
                Block::Vars => {
                    let (n, ty) = st
                        .split_once(':')
                        .ok_or_else(|| err(format!("expected `name : REAL`, found `{st}`")))?;
                    if !ty.trim().eq_ignore_ascii_case("REAL") {
                        return Err(err(format!(
                            "variable `{}` has type `{}`, not REAL",
                            n.trim(),
                            ty.trim()
                        )));
                    }
                    declared.push((n.trim().to_string(), var_output));
                }
                Block::Var(out, i) => {
                    if first == "TERM" {
                        let (tname, spec) = st["TERM".len()..]
                            .split_once(":=")
                            .ok_or_else(|| err(format!("expected `TERM name := …`, found `{st}`")))?;
                        let t = term(tname.trim(), spec).map_err(err)?;
                        if out {
                            outputs[i].var.terms.push(t);
                        } else {
                            inputs[i].terms.push(t);
                        }
                        continue;
                    }
                    let (k, v) = key_value(st).ok_or_else(|| err(format!("unexpected `{st}`")))?;
                    let var = if out { &mut outputs[i].var } else { &mut inputs[i] };
                    match k.as_str() {
                        "RANGE" => (var.min, var.max) = range(v).map_err(err)?,
                        "LOCK" => {
                            for w in v.split('|').map(str::trim) {
                                match w.to_ascii_uppercase().as_str() {
                                    "RANGE" => var.lock_range = true,
                                    "PREVIOUS" | "VALID" if out => {}
                                    o => return Err(err(format!("LOCK `{o}` is not RANGE or PREVIOUS"))),
                                }
                            }
                            if out
                                && v.split('|').any(|w| {
                                    matches!(w.trim().to_ascii_uppercase().as_str(), "PREVIOUS" | "VALID")
                                })
                            {
                                outputs[i].lock_previous = true;
                            }
                        }
                        _ if !out => return Err(err(format!("unexpected `{st}` in FUZZIFY"))),
                        "METHOD" => {
                            let (d, r) = parse_defuzz(v).map_err(err)?;
                            outputs[i].defuzz = d;
                            outputs[i].resolution = r;
                        }
                        "ACCU" => {
                            outputs[i].aggregation = opt_snorm(v, "ACCU").map_err(err)?;
                            accu_set[i] = true;
                        }
                        "DEFAULT" => {
                            for w in v.split('|').map(str::trim) {
                                if w.eq_ignore_ascii_case("NC") {
                                    outputs[i].lock_previous = true;
                                } else {
                                    outputs[i].default = Some(number(w).map_err(err)?);
                                }
                            }
                        }
                        _ => return Err(err(format!("unexpected `{st}` in DEFUZZIFY"))),
                    }
                }
                Block::Rules(b) => {
                    if first == "RULE" {
                        let (_, text) = st
                            .split_once(':')
                            .ok_or_else(|| err(format!("expected `RULE n : …`, found `{st}`")))?;
                        blocks[b].0.rules.push(text.trim().to_string());
                        continue;
                    }
                    let (k, v) = key_value(st).ok_or_else(|| err(format!("unexpected `{st}`")))?;
                    let blk = &mut blocks[b];
                    match k.as_str() {
                        "AND" => blk.0.conjunction = opt_tnorm(v, "AND").map_err(err)?,
                        "OR" => blk.0.disjunction = opt_snorm(v, "OR").map_err(err)?,
                        "ACT" => blk.0.implication = opt_tnorm(v, "ACT").map_err(err)?,
                        "ACCU" => blk.1 = opt_snorm(v, "ACCU").map_err(err)?,
                        _ => return Err(err(format!("unexpected `{st}` in RULEBLOCK"))),
                    }
                }
            }
        }
    }
    let err = |message: String| FuzzyError::File {
        file: file.into(),
        message,
    };
    // Every declared variable needs its FUZZIFY / DEFUZZIFY.
    for (n, out) in &declared {
        let found = if *out {
            outputs.iter().any(|o| o.var.name == *n)
        } else {
            inputs.iter().any(|v| v.name == *n)
        };
        if !found {
            return Err(err(format!(
                "`{n}` is declared but has no {}",
                if *out { "DEFUZZIFY" } else { "FUZZIFY" }
            )));
        }
    }
    // A variable without RANGE spans its terms' points.
    for v in inputs.iter_mut().chain(outputs.iter_mut().map(|o| &mut o.var)) {
        if v.min.is_nan() && v.max.is_nan() {
            let xs: Vec<f64> = v
                .terms
                .iter()
                .flat_map(|t| match &t.src {
                    TermSrc::Mf(Mf::Points(p)) => p.iter().map(|q| q.0).collect(),
                    TermSrc::Mf(Mf::Constant { v }) => vec![*v],
                    TermSrc::Mf(m) => super::fll::class_of(m).1,
                    TermSrc::Formula(_) => Vec::new(),
                })
                .collect();
            v.min = xs.iter().copied().fold(f64::INFINITY, f64::min);
            v.max = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        }
    }
    // The standard's ACCU in a rule block: for the outputs its rules conclude on.
    let names: Vec<String> = outputs.iter().map(|o| o.var.name.clone()).collect();
    for (b, accu) in &blocks {
        let Some(a) = accu else { continue };
        for (o, n) in names.iter().enumerate() {
            let concluded = b.rules.iter().any(|r| {
                r.to_ascii_lowercase()
                    .split_once("then")
                    .is_some_and(|(_, c)| c.split_whitespace().any(|w| w.eq_ignore_ascii_case(n)))
            });
            if concluded && !accu_set[o] {
                outputs[o].aggregation = Some(*a);
            }
        }
    }
    for (o, r) in outputs.iter_mut().zip(resolution_pragma) {
        if let Some(r) = r {
            o.resolution = r;
        }
    }
    let notes = Vec::new();
    super::build::build(Draft {
        name,
        notes,
        semantics,
        inputs,
        outputs,
        blocks: blocks.into_iter().map(|(b, _)| b).collect(),
    })
    .map_err(err)
}
