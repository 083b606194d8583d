//! fuzzylite's own language (`.fll`): `Engine:`, `InputVariable:`, `OutputVariable:`, `RuleBlock:`
//! sections of `key: value` lines. Loads with fuzzylite semantics (see `engine`).

use super::build::{
    opt_snorm, opt_tnorm, parse_defuzz, Draft, DraftBlock, DraftOutput, DraftTerm, DraftVar, TermSrc,
};
use super::engine::Semantics;
use super::mf::Mf;
use super::ops::Activation;
use super::FuzzyError;

/// fuzzylite's term classes and how many parameters each takes before its optional height
/// (None: variable — discrete pairs, linear coefficients).
const CLASSES: [(&str, Option<usize>); 21] = [
    ("Bell", Some(3)),
    ("Binary", Some(2)),
    ("Concave", Some(2)),
    ("Constant", Some(1)),
    ("Cosine", Some(2)),
    ("Discrete", None),
    ("Gaussian", Some(2)),
    ("GaussianProduct", Some(4)),
    ("Linear", None),
    ("PiShape", Some(4)),
    ("Ramp", Some(2)),
    ("Rectangle", Some(2)),
    ("SShape", Some(2)),
    ("Sigmoid", Some(2)),
    ("SigmoidDifference", Some(4)),
    ("SigmoidProduct", Some(4)),
    ("Spike", Some(2)),
    ("Trapezoid", Some(4)),
    ("Triangle", Some(3)),
    ("ZShape", Some(2)),
    ("Function", None),
];

/// A term from fuzzylite's class name and parameters (fuzzylite's parameter order); returns the
/// term and its height. `Function` is not handled here (its parameter is a formula).
pub fn mf_from_class(class: &str, p: &[f64]) -> Result<(Mf, f64), String> {
    let (name, count) = CLASSES
        .iter()
        .find(|(c, _)| c.eq_ignore_ascii_case(class))
        .copied()
        .ok_or_else(|| format!("unknown term class `{class}`"))?;
    let (p, height) = match count {
        Some(n) if p.len() == n + 1 => (&p[..n], p[n]),
        Some(n) if p.len() == n => (p, 1.0),
        Some(n) => {
            return Err(format!(
                "`{name}` takes {n} parameters (and an optional height), got {}",
                p.len()
            ))
        }
        None if name == "Discrete" && p.len() % 2 == 1 => (&p[..p.len() - 1], p[p.len() - 1]),
        None => (p, 1.0),
    };
    let g = |k: &str, q: &[f64]| Mf::from_params(k, q).map_err(|e| e.to_string());
    let mf = match name {
        "Bell" => g("bell", &[p[1], p[2], p[0]])?,
        "Gaussian" => g("gaussian", &[p[1], p[0]])?,
        "GaussianProduct" => g("gaussian2", &[p[1], p[0], p[3], p[2]])?,
        "Sigmoid" => g("sigmoid", &[p[1], p[0]])?,
        "PiShape" => g("pi", p)?,
        "SShape" => g("s", p)?,
        "ZShape" => g("z", p)?,
        "SigmoidDifference" => g("sigmoid_difference", p)?,
        "SigmoidProduct" => g("sigmoid_product", p)?,
        other => g(&other.to_ascii_lowercase(), p)?,
    };
    Ok((mf, height))
}

/// fuzzylite's class name and parameters of a term (the inverse of [`mf_from_class`], height
/// excluded); the book's singleton, which fuzzylite lacks, is written as a Rectangle of zero width.
pub fn class_of(mf: &Mf) -> (&'static str, Vec<f64>) {
    match *mf {
        Mf::Triangle { a, b, c } => ("Triangle", vec![a, b, c]),
        Mf::Trapezoid { a, b, c, d } => ("Trapezoid", vec![a, b, c, d]),
        Mf::Gaussian { sigma, c } => ("Gaussian", vec![c, sigma]),
        Mf::Gaussian2 { s1, c1, s2, c2 } => ("GaussianProduct", vec![c1, s1, c2, s2]),
        Mf::Bell { a, b, c } => ("Bell", vec![c, a, b]),
        Mf::Sigmoid { a, c } => ("Sigmoid", vec![c, a]),
        Mf::S { a, b } => ("SShape", vec![a, b]),
        Mf::Z { a, b } => ("ZShape", vec![a, b]),
        Mf::Pi { a, b, c, d } => ("PiShape", vec![a, b, c, d]),
        Mf::Points(ref pts) => ("Discrete", pts.iter().flat_map(|p| [p.0, p.1]).collect()),
        Mf::Singleton { v } => ("Rectangle", vec![v, v]),
        Mf::Constant { v } => ("Constant", vec![v]),
        Mf::Linear { ref coefs } => ("Linear", coefs.clone()),
        Mf::Ramp { start, end } => ("Ramp", vec![start, end]),
        Mf::Cosine { center, width } => ("Cosine", vec![center, width]),
        Mf::Concave { inflection, end } => ("Concave", vec![inflection, end]),
        Mf::Spike { center, width } => ("Spike", vec![center, width]),
        Mf::Rectangle { start, end } => ("Rectangle", vec![start, end]),
        Mf::Binary { start, direction } => ("Binary", vec![start, direction]),
        Mf::SigmoidDifference {
            left,
            rising,
            falling,
            right,
        } => ("SigmoidDifference", vec![left, rising, falling, right]),
        Mf::SigmoidProduct {
            left,
            rising,
            falling,
            right,
        } => ("SigmoidProduct", vec![left, rising, falling, right]),
        Mf::Function(_) => ("Function", Vec::new()),
    }
}

/// Parses a number as fuzzylite writes them (`nan`, `inf`, `-inf` included).
pub fn number(t: &str) -> Result<f64, String> {
    match t.to_ascii_lowercase().as_str() {
        "nan" => Ok(f64::NAN),
        "inf" | "+inf" => Ok(f64::INFINITY),
        "-inf" => Ok(f64::NEG_INFINITY),
        _ => t.parse::<f64>().map_err(|_| format!("`{t}` is not a number")),
    }
}

/// A term from `NAME Class params…` (fuzzylite's term line, after `term:`).
pub fn term_from_words(text: &str) -> Result<DraftTerm, String> {
    let mut it = text.split_whitespace();
    let name = it.next().ok_or("a term needs a name")?.to_string();
    let class = it.next().ok_or_else(|| format!("term `{name}` needs a class"))?;
    if class.eq_ignore_ascii_case("Function") {
        let formula = text
            .trim_start()
            .strip_prefix(name.as_str())
            .map(str::trim_start)
            .and_then(|r| r.get(class.len()..))
            .unwrap_or("")
            .trim()
            .to_string();
        return Ok(DraftTerm {
            name,
            src: TermSrc::Formula(formula),
            height: 1.0,
        });
    }
    let params = it
        .map(number)
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| format!("term `{name}`: {e}"))?;
    let (mf, height) = mf_from_class(class, &params).map_err(|e| format!("term `{name}`: {e}"))?;
    Ok(DraftTerm {
        name,
        src: TermSrc::Mf(mf),
        height,
    })
}

fn boolean(v: &str, key: &str) -> Result<bool, String> {
    match v.trim() {
        "true" => Ok(true),
        "false" => Ok(false),
        o => Err(format!("{key}: `{o}` is not true or false")),
    }
}

fn range(v: &str) -> Result<(f64, f64), String> {
    let p: Vec<f64> = v.split_whitespace().map(number).collect::<Result<_, _>>()?;
    match p[..] {
        [a, b] => Ok((a, b)),
        _ => Err(format!("range `{v}` needs two numbers")),
    }
}

/// The section a line is in.
#[derive(Debug, Clone, Copy)]
enum Section {
    None,
    Input,
    Output,
    Block,
}

/// Parses `.fll` text; `file` names the source in errors. Disabled variables and blocks are refused
/// (say so rather than evaluate something else).
pub fn parse_fll(text: &str, file: &str) -> Result<super::System, FuzzyError> {
    let mut reader = Reader {
        name: String::new(),
        inputs: Vec::new(),
        outputs: Vec::new(),
        blocks: Vec::new(),
        section: Section::None,
    };
    for (ln, raw) in text.lines().enumerate() {
        reader.line(raw).map_err(|message| FuzzyError::File {
            file: file.into(),
            message: format!("line {}: {message}", ln + 1),
        })?;
    }
    let notes = Vec::new();
    super::build::build(Draft {
        name: reader.name,
        notes,
        semantics: Semantics::Fuzzylite,
        inputs: reader.inputs,
        outputs: reader.outputs,
        blocks: reader.blocks,
    })
    .map_err(|message| FuzzyError::File {
        file: file.into(),
        message,
    })
}

/// What [`parse_fll`] has read so far.
struct Reader {
    name: String,
    inputs: Vec<DraftVar>,
    outputs: Vec<DraftOutput>,
    blocks: Vec<DraftBlock>,
    section: Section,
}

impl Reader {
    /// One `key: value` line (`#` starts a comment).
    fn line(&mut self, raw: &str) -> Result<(), String> {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            return Ok(());
        }
        let (key, value) = line
            .split_once(':')
            .map(|(k, v)| (k.trim(), v.trim()))
            .ok_or_else(|| format!("expected `key: value`, found `{line}`"))?;
        if self.open_section(key, value) {
            return Ok(());
        }
        match self.section {
            Section::None => return Err(format!("`{key}` outside a section")),
            Section::Input => {
                // cannot fire: a section is entered only after pushing its variable.
                let var = self.inputs.last_mut().expect("input");
                if !variable_key(var, key, value)? {
                    return Err(format!("unknown input key `{key}`"));
                }
            }
            Section::Output => {
                // cannot fire: a section is entered only after pushing its variable.
                let out = self.outputs.last_mut().expect("output");
                if !variable_key(&mut out.var, key, value)? {
                    output_key(out, key, value)?;
                }
            }
            // cannot fire: the block section is entered only after pushing its block.
            Section::Block => block_key(self.blocks.last_mut().expect("block"), key, value)?,
        }
        Ok(())
    }

    /// A line that opens a section (or a `description`, skipped); false for any other key.
    fn open_section(&mut self, key: &str, value: &str) -> bool {
        let new_var = |n: &str| DraftVar {
            name: n.to_string(),
            min: f64::NAN,
            max: f64::NAN,
            lock_range: false,
            terms: Vec::new(),
        };
        match key {
            "Engine" => {
                self.name = value.to_string();
                self.section = Section::None;
            }
            "InputVariable" => {
                self.inputs.push(new_var(value));
                self.section = Section::Input;
            }
            "OutputVariable" => {
                self.outputs.push(DraftOutput {
                    var: new_var(value),
                    default: Some(f64::NAN),
                    aggregation: None,
                    defuzz: super::Defuzz::Centroid,
                    resolution: None,
                    lock_previous: false,
                });
                self.section = Section::Output;
            }
            "RuleBlock" => {
                self.blocks.push(DraftBlock {
                    name: value.to_string(),
                    conjunction: None,
                    disjunction: None,
                    implication: None,
                    activation: Activation::General,
                    rules: Vec::new(),
                });
                self.section = Section::Block;
            }
            "description" => {}
            _ => return false,
        }
        true
    }
}

/// A key inputs and outputs share; false when `key` is not one of them.
fn variable_key(var: &mut DraftVar, key: &str, value: &str) -> Result<bool, String> {
    match key {
        "enabled" => {
            if !boolean(value, key)? {
                return Err(format!("variable `{}` is disabled", var.name));
            }
        }
        "range" => (var.min, var.max) = range(value)?,
        "lock-range" => var.lock_range = boolean(value, key)?,
        "term" => var.terms.push(term_from_words(value)?),
        _ => return Ok(false),
    }
    Ok(true)
}

/// A key of outputs only.
fn output_key(out: &mut DraftOutput, key: &str, value: &str) -> Result<(), String> {
    match key {
        "aggregation" => out.aggregation = opt_snorm(value, key)?,
        "defuzzifier" => {
            if value.eq_ignore_ascii_case("none") {
                return Err(format!("output `{}` has no defuzzifier", out.var.name));
            }
            (out.defuzz, out.resolution) = parse_defuzz(value)?;
        }
        "default" => out.default = Some(number(value)?),
        "lock-previous" | "lock-valid" => out.lock_previous = boolean(value, key)?,
        _ => return Err(format!("unknown output key `{key}`")),
    }
    Ok(())
}

/// A key of a rule block.
fn block_key(b: &mut DraftBlock, key: &str, value: &str) -> Result<(), String> {
    match key {
        "enabled" => {
            if !boolean(value, key)? {
                return Err(format!("rule block `{}` is disabled", b.name));
            }
        }
        "conjunction" => b.conjunction = opt_tnorm(value, key)?,
        "disjunction" => b.disjunction = opt_snorm(value, key)?,
        "implication" => b.implication = opt_tnorm(value, key)?,
        "activation" => b.activation = Activation::parse(value)?,
        "rule" => b.rules.push(value.to_string()),
        _ => return Err(format!("unknown rule block key `{key}`")),
    }
    Ok(())
}
