//! Fuzzy inference (Mamdani and Sugeno) and the fuzzy gripper command.
//!
//! Controllers load from our TOML format ([`load_toml_str`]) or from MATLAB `.fis` files
//! ([`fis::parse_fis`]); both produce the same validated [`engine::System`].

pub mod engine;
pub mod fis;
pub mod gripper;
pub mod mf;
pub mod rules;

pub use engine::{Aggregation, AndOp, Defuzz, Evaluation, Explanation, Implication, Kind, OrOp, System};

use engine::{Output, Term, Variable};
use serde::Deserialize;

/// Errors of the fuzzy area.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FuzzyError {
    #[error("{file}: {message}")]
    File { file: String, message: String },
    #[error("bad membership function: {0}")]
    BadTerm(String),
    #[error("rule {index} (`{text}`), at character {pos}: {message}")]
    Rule {
        index: usize,
        text: String,
        pos: usize,
        message: String,
    },
    #[error("bad input: {0}")]
    BadInput(String),
}

impl FuzzyError {
    pub fn code(&self) -> crate::error::ErrorCode {
        match self {
            FuzzyError::File { .. } | FuzzyError::BadTerm(_) | FuzzyError::Rule { .. } => {
                crate::error::ErrorCode::BadConfig
            }
            FuzzyError::BadInput(_) => crate::error::ErrorCode::BadInput,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTerm {
    name: String,
    mf: String,
    #[serde(default)]
    params: Vec<f64>,
    /// The book's `@x,μ` list, for `mf = "points"`.
    points: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVar {
    name: String,
    range: [f64; 2],
    terms: Vec<RawTerm>,
    /// Outputs only: value when no rule fires (default: mid-range, as MATLAB).
    default: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSystem {
    name: String,
    #[serde(rename = "type", default = "default_type")]
    kind: String,
    #[serde(default = "default_and")]
    and: String,
    #[serde(default = "default_or")]
    or: String,
    #[serde(default = "default_imp")]
    implication: String,
    #[serde(default = "default_agg")]
    aggregation: String,
    #[serde(default = "default_defuzz")]
    defuzzification: String,
    resolution: Option<usize>,
}

fn default_type() -> String {
    "mamdani".into()
}
fn default_and() -> String {
    "min".into()
}
fn default_or() -> String {
    "max".into()
}
fn default_imp() -> String {
    "min".into()
}
fn default_agg() -> String {
    "max".into()
}
fn default_defuzz() -> String {
    "centroid".into()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    system: RawSystem,
    inputs: Vec<RawVar>,
    outputs: Vec<RawVar>,
    rules: Vec<String>,
}

/// Operator names accepted in files (ours and MATLAB's).
pub(crate) fn parse_ops(
    kind: &str,
    and: &str,
    or: &str,
    imp: &str,
    agg: &str,
    defuzz: &str,
) -> Result<(Kind, AndOp, OrOp, Implication, Aggregation, Defuzz), String> {
    let kind = match kind.to_ascii_lowercase().as_str() {
        "mamdani" => Kind::Mamdani,
        "sugeno" => Kind::Sugeno,
        k => return Err(format!("type `{k}` is not mamdani or sugeno")),
    };
    let and = match and {
        "min" => AndOp::Min,
        "prod" | "product" => AndOp::Product,
        a => return Err(format!("and `{a}` is not min or product")),
    };
    let or = match or {
        "max" => OrOp::Max,
        "probor" => OrOp::ProbOr,
        o => return Err(format!("or `{o}` is not max or probor")),
    };
    let imp = match imp {
        "min" => Implication::Min,
        "prod" | "product" => Implication::Product,
        i => return Err(format!("implication `{i}` is not min or product")),
    };
    let agg = match agg {
        "max" => Aggregation::Max,
        "sum" => Aggregation::Sum,
        "probor" => Aggregation::ProbOr,
        a => return Err(format!("aggregation `{a}` is not max, sum or probor")),
    };
    let defuzz = match defuzz {
        "centroid" => Defuzz::Centroid,
        "bisector" => Defuzz::Bisector,
        "mom" => Defuzz::MeanOfMax,
        "som" => Defuzz::SmallestOfMax,
        "lom" => Defuzz::LargestOfMax,
        "wtaver" | "weighted_average" => Defuzz::WeightedAverage,
        "wtsum" | "weighted_sum" => Defuzz::WeightedSum,
        d => return Err(format!("defuzzification `{d}` is not centroid, bisector, mom, som, lom, weighted_average or weighted_sum")),
    };
    if kind == Kind::Sugeno && !matches!(defuzz, Defuzz::WeightedAverage | Defuzz::WeightedSum) {
        return Err("a sugeno system defuzzifies with weighted_average or weighted_sum".into());
    }
    Ok((kind, and, or, imp, agg, defuzz))
}

/// Validates variables (ranges, unique names) — shared by TOML and `.fis` loading.
pub(crate) fn build_system(
    name: String,
    ops: (Kind, AndOp, OrOp, Implication, Aggregation, Defuzz),
    resolution: Option<usize>,
    inputs: Vec<Variable>,
    outputs: Vec<Output>,
    rule_texts: &[String],
) -> Result<System, String> {
    let mut seen = std::collections::BTreeSet::new();
    for v in inputs.iter().chain(outputs.iter().map(|o| &o.var)) {
        if !(v.min.is_finite() && v.max.is_finite() && v.min < v.max) {
            return Err(format!(
                "variable `{}` has an empty or invalid range [{}, {}]",
                v.name, v.min, v.max
            ));
        }
        if !seen.insert(v.name.clone()) {
            return Err(format!("variable name `{}` is used twice", v.name));
        }
        if v.terms.is_empty() {
            return Err(format!("variable `{}` has no terms", v.name));
        }
        let mut tn = std::collections::BTreeSet::new();
        for t in &v.terms {
            if !tn.insert(t.name.as_str()) {
                return Err(format!("variable `{}` has two terms named `{}`", v.name, t.name));
            }
            if let mf::Mf::Linear { coefs } = &t.mf {
                if coefs.len() != inputs.len() + 1 {
                    return Err(format!(
                        "linear term `{}` needs {} coefficients",
                        t.name,
                        inputs.len() + 1
                    ));
                }
            }
        }
    }
    if inputs.is_empty() || outputs.is_empty() {
        return Err("a system needs at least one input and one output".into());
    }
    if let Some(n) = resolution {
        if !(2..=1_000_000).contains(&n) {
            return Err(format!("resolution {n} is outside [2, 1000000]"));
        }
    }
    let names = rules::Names {
        inputs: inputs
            .iter()
            .map(|v| (v.name.as_str(), v.terms.iter().map(|t| t.name.as_str()).collect()))
            .collect(),
        outputs: outputs
            .iter()
            .map(|o| {
                (
                    o.var.name.as_str(),
                    o.var.terms.iter().map(|t| t.name.as_str()).collect(),
                )
            })
            .collect(),
    };
    let mut parsed = Vec::with_capacity(rule_texts.len());
    for (i, r) in rule_texts.iter().enumerate() {
        parsed.push(rules::parse_rule(r, i, &names).map_err(|e| e.to_string())?);
    }
    if parsed.is_empty() {
        return Err("a system needs at least one rule".into());
    }
    let (kind, and, or, implication, aggregation, defuzz) = ops;
    Ok(System {
        name,
        kind,
        and,
        or,
        implication,
        aggregation,
        defuzz,
        resolution,
        inputs,
        outputs,
        rules: parsed,
    })
}

fn raw_var(v: RawVar) -> Result<(Variable, Option<f64>), String> {
    let mut terms = Vec::with_capacity(v.terms.len());
    for t in v.terms {
        let params = match (&t.points, t.mf.as_str()) {
            (Some(p), "points") => mf::parse_points(p).map_err(|e| format!("term `{}`: {e}", t.name))?,
            (Some(_), other) => {
                return Err(format!(
                    "term `{}`: `points` only goes with mf = \"points\", not `{other}`",
                    t.name
                ))
            }
            (None, _) => t.params.clone(),
        };
        let f = mf::Mf::from_params(&t.mf, &params)
            .map_err(|e| format!("variable `{}`, term `{}`: {e}", v.name, t.name))?;
        terms.push(Term { name: t.name, mf: f });
    }
    Ok((
        Variable {
            name: v.name,
            min: v.range[0],
            max: v.range[1],
            terms,
        },
        v.default,
    ))
}

/// Loads our TOML format; `file` names the source in errors.
pub fn load_toml_str(text: &str, file: &str) -> Result<System, FuzzyError> {
    let err = |message: String| FuzzyError::File {
        file: file.into(),
        message,
    };
    let raw: RawFile = toml::from_str(text).map_err(|e| err(e.message().to_string()))?;
    let s = &raw.system;
    let ops = parse_ops(
        &s.kind,
        &s.and,
        &s.or,
        &s.implication,
        &s.aggregation,
        &s.defuzzification,
    )
    .map_err(err)?;
    let mut inputs = Vec::new();
    for v in raw.inputs {
        inputs.push(raw_var(v).map_err(err)?.0);
    }
    let mut outputs = Vec::new();
    for v in raw.outputs {
        let (var, default) = raw_var(v).map_err(err)?;
        let default = default.unwrap_or(0.5 * (var.min + var.max));
        outputs.push(Output { var, default });
    }
    build_system(
        raw.system.name,
        ops,
        raw.system.resolution,
        inputs,
        outputs,
        &raw.rules,
    )
    .map_err(err)
}

/// Loads a controller file: `.fis` (MATLAB) or TOML by extension.
pub fn load(path: &std::path::Path) -> Result<System, FuzzyError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| FuzzyError::File {
        file: file.clone(),
        message: e.to_string(),
    })?;
    if path.extension().is_some_and(|e| e == "fis") {
        fis::parse_fis(&text, &file)
    } else {
        load_toml_str(&text, &file)
    }
}
