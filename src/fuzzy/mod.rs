//! Fuzzy inference (Mamdani, Sugeno, Tsukamoto and hybrid systems) and the fuzzy gripper command.
//!
//! Controllers load from our TOML format ([`load_toml_str`]), MATLAB / fuzzylite `.fis`
//! ([`fis::parse_fis`]), fuzzylite's `.fll` ([`fll::parse_fll`]) and IEC 61131-7 `.fcl`
//! ([`fcl::parse_fcl`]); all produce the same validated [`engine::System`], and [`export`] writes any
//! of them back out.

pub mod build;
pub mod defuzz;
pub mod engine;
pub mod export;
pub mod expr;
pub mod fcl;
pub mod fis;
pub mod fll;
pub mod gripper;
pub mod mf;
pub mod ops;
pub mod rules;

pub use engine::{Defuzz, Evaluation, Explanation, Kind, Semantics, State, System, WeightedKind};
pub use ops::{Activation, Hedge, SNorm, TNorm};

use build::{
    opt_snorm, opt_tnorm, parse_defuzz, Draft, DraftBlock, DraftOutput, DraftTerm, DraftVar, TermSrc,
};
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
    /// The formula of `mf = "function"`.
    formula: Option<String>,
    /// Scales the term (fuzzylite's height); default 1.
    height: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVar {
    name: String,
    range: [f64; 2],
    terms: Vec<RawTerm>,
    /// Outputs only: value when no rule fires (default: mid-range under MATLAB semantics, NaN under
    /// fuzzylite's); the string "nan" is accepted.
    default: Option<toml::Value>,
    /// Clamp values to the range (inputs: always under MATLAB semantics).
    #[serde(default)]
    lock_range: bool,
    /// Outputs only: keep the previous value when no rule fires.
    #[serde(default)]
    lock_previous: bool,
    /// Outputs only: override the system's aggregation / defuzzification / resolution.
    aggregation: Option<String>,
    defuzzification: Option<String>,
    resolution: Option<usize>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSystem {
    name: String,
    /// mamdani, sugeno, tsukamoto or hybrid: informational except that sugeno requires weighted
    /// defuzzification.
    #[serde(rename = "type", default = "default_type")]
    kind: String,
    /// "matlab" (default) or "fuzzylite" (see `engine`).
    #[serde(default = "default_semantics")]
    semantics: String,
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
    #[serde(default = "default_activation")]
    activation: String,
    resolution: Option<usize>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBlock {
    #[serde(default)]
    name: String,
    and: Option<String>,
    or: Option<String>,
    implication: Option<String>,
    activation: Option<String>,
    rules: Vec<String>,
}

fn default_type() -> String {
    "mamdani".into()
}
fn default_semantics() -> String {
    "matlab".into()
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
fn default_activation() -> String {
    "General".into()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    system: RawSystem,
    inputs: Vec<RawVar>,
    outputs: Vec<RawVar>,
    /// The rules of one block using the system's operators …
    #[serde(default)]
    rules: Vec<String>,
    /// … and / or further blocks with their own.
    #[serde(default)]
    blocks: Vec<RawBlock>,
}

/// A system type name: mamdani, sugeno, tsukamoto or hybrid.
pub(crate) fn parse_kind(kind: &str) -> Result<Kind, String> {
    Ok(match kind.to_ascii_lowercase().as_str() {
        "mamdani" => Kind::Mamdani,
        "sugeno" | "takagi-sugeno" | "takagisugeno" => Kind::Sugeno,
        "tsukamoto" => Kind::Tsukamoto,
        "hybrid" => Kind::Hybrid,
        k => return Err(format!("type `{k}` is not mamdani, sugeno, tsukamoto or hybrid")),
    })
}

pub(crate) fn parse_semantics(s: &str) -> Result<Semantics, String> {
    match s.to_ascii_lowercase().as_str() {
        "matlab" => Ok(Semantics::Matlab),
        "fuzzylite" => Ok(Semantics::Fuzzylite),
        o => Err(format!("semantics `{o}` is not matlab or fuzzylite")),
    }
}

fn raw_var(v: RawVar) -> Result<DraftVar, String> {
    let mut terms = Vec::with_capacity(v.terms.len());
    for t in v.terms {
        let src = match (&t.points, &t.formula, t.mf.as_str()) {
            (None, Some(f), "function") => TermSrc::Formula(f.clone()),
            (Some(p), None, "points") => {
                let params = mf::parse_points(p).map_err(|e| format!("term `{}`: {e}", t.name))?;
                TermSrc::Mf(
                    mf::Mf::from_params("points", &params)
                        .map_err(|e| format!("variable `{}`, term `{}`: {e}", v.name, t.name))?,
                )
            }
            (Some(_), _, other) => {
                return Err(format!(
                    "term `{}`: `points` only goes with mf = \"points\", not `{other}`",
                    t.name
                ))
            }
            (_, Some(_), other) => {
                return Err(format!(
                    "term `{}`: `formula` only goes with mf = \"function\", not `{other}`",
                    t.name
                ))
            }
            (None, None, "function") => {
                return Err(format!("term `{}`: mf = \"function\" needs `formula`", t.name))
            }
            (None, None, kind) => TermSrc::Mf(
                mf::Mf::from_params(kind, &t.params)
                    .map_err(|e| format!("variable `{}`, term `{}`: {e}", v.name, t.name))?,
            ),
        };
        terms.push(DraftTerm {
            name: t.name,
            src,
            height: t.height.unwrap_or(1.0),
        });
    }
    Ok(DraftVar {
        name: v.name,
        min: v.range[0],
        max: v.range[1],
        lock_range: v.lock_range,
        terms,
    })
}

/// Loads our TOML format; `file` names the source in errors. A gripper file (`[limits]` beside the
/// controller) loads as its controller.
pub fn load_toml_str(text: &str, file: &str) -> Result<System, FuzzyError> {
    let err = |message: String| FuzzyError::File {
        file: file.into(),
        message,
    };
    let mut table: toml::Table = toml::from_str(text).map_err(|e| err(e.message().to_string()))?;
    table.remove("limits");
    let raw: RawFile = table
        .try_into()
        .map_err(|e: toml::de::Error| err(e.message().to_string()))?;
    let s = &raw.system;
    let kind = parse_kind(&s.kind).map_err(err)?;
    let semantics = parse_semantics(&s.semantics).map_err(err)?;
    let inherited = Inherited::of(s).map_err(err)?;
    let inputs = raw
        .inputs
        .into_iter()
        .map(raw_var)
        .collect::<Result<Vec<_>, _>>()
        .map_err(err)?;
    let mut outputs = Vec::new();
    for v in raw.outputs {
        outputs.push(raw_output(v, &inherited).map_err(err)?);
    }
    if kind == Kind::Sugeno && outputs.iter().any(|o| !o.defuzz.is_weighted()) {
        return Err(err(
            "a sugeno system defuzzifies with weighted_average or weighted_sum".into(),
        ));
    }
    let blocks = raw_blocks(raw.rules, raw.blocks, &inherited).map_err(err)?;
    build::build(Draft {
        name: raw.system.name,
        notes: Vec::new(),
        semantics,
        inputs,
        outputs,
        blocks,
    })
    .map_err(err)
}

/// What `[system]` gives the outputs and rule blocks that do not say otherwise.
struct Inherited {
    defuzz: Defuzz,
    /// The resolution `defuzzification` names (fuzzylite's parameter), if any.
    defuzz_resolution: Option<usize>,
    /// `resolution`.
    resolution: Option<usize>,
    aggregation: Option<SNorm>,
    conjunction: Option<TNorm>,
    disjunction: Option<SNorm>,
    implication: Option<TNorm>,
    activation: Activation,
}

impl Inherited {
    /// The settings of `[system]`.
    fn of(s: &RawSystem) -> Result<Inherited, String> {
        let (defuzz, defuzz_resolution) = parse_defuzz(&s.defuzzification)?;
        Ok(Inherited {
            defuzz,
            defuzz_resolution,
            resolution: s.resolution,
            aggregation: opt_snorm(&s.aggregation, "aggregation")?,
            conjunction: opt_tnorm(&s.and, "and")?,
            disjunction: opt_snorm(&s.or, "or")?,
            implication: opt_tnorm(&s.implication, "implication")?,
            activation: ops::Activation::parse(&s.activation)?,
        })
    }
}

/// An `[[outputs]]` entry, with what it does not set from `[system]`.
fn raw_output(v: RawVar, inherited: &Inherited) -> Result<DraftOutput, String> {
    let default = match &v.default {
        None => None,
        Some(toml::Value::Float(f)) => Some(*f),
        Some(toml::Value::Integer(i)) => Some(*i as f64),
        Some(toml::Value::String(t)) if t.eq_ignore_ascii_case("nan") => Some(f64::NAN),
        Some(other) => {
            return Err(format!(
                "output `{}`: default `{other}` is not a number or \"nan\"",
                v.name
            ))
        }
    };
    let aggregation = match &v.aggregation {
        Some(a) => opt_snorm(a, "aggregation")?,
        None => inherited.aggregation,
    };
    let (defuzz, res) = match &v.defuzzification {
        Some(d) => parse_defuzz(d)?,
        None => (inherited.defuzz, inherited.defuzz_resolution),
    };
    let resolution = v.resolution.or(res).or(inherited.resolution);
    let lock_previous = v.lock_previous;
    Ok(DraftOutput {
        var: raw_var(v)?,
        default,
        aggregation,
        defuzz,
        resolution,
        lock_previous,
    })
}

/// The top-level `rules` (a block with the system's operators, when there are any), then the
/// `[[blocks]]`, each operator the system's unless the block gives its own.
fn raw_blocks(
    rules: Vec<String>,
    raw: Vec<RawBlock>,
    inherited: &Inherited,
) -> Result<Vec<DraftBlock>, String> {
    let mut blocks = Vec::new();
    if !rules.is_empty() {
        blocks.push(DraftBlock {
            name: String::new(),
            conjunction: inherited.conjunction,
            disjunction: inherited.disjunction,
            implication: inherited.implication,
            activation: inherited.activation,
            rules,
        });
    }
    for b in raw {
        blocks.push(DraftBlock {
            name: b.name,
            conjunction: match &b.and {
                Some(a) => opt_tnorm(a, "and")?,
                None => inherited.conjunction,
            },
            disjunction: match &b.or {
                Some(o) => opt_snorm(o, "or")?,
                None => inherited.disjunction,
            },
            implication: match &b.implication {
                Some(i) => opt_tnorm(i, "implication")?,
                None => inherited.implication,
            },
            activation: match &b.activation {
                Some(a) => ops::Activation::parse(a)?,
                None => inherited.activation,
            },
            rules: b.rules,
        });
    }
    Ok(blocks)
}

/// The controller formats, by file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Toml,
    Fis,
    Fll,
    Fcl,
}

impl Format {
    pub fn from_path(path: &std::path::Path) -> Format {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .as_deref()
        {
            Some("fis") => Format::Fis,
            Some("fll") => Format::Fll,
            Some("fcl") => Format::Fcl,
            _ => Format::Toml,
        }
    }

    pub fn parse(name: &str) -> Option<Format> {
        match name.to_ascii_lowercase().as_str() {
            "toml" => Some(Format::Toml),
            "fis" => Some(Format::Fis),
            "fll" => Some(Format::Fll),
            "fcl" => Some(Format::Fcl),
            _ => None,
        }
    }
}

/// Largest controller file read (a controller is text of a few kB; this bounds the parse).
pub const MAX_FILE_BYTES: u64 = 4 << 20;

/// Parses controller text in `format`; `file` names the source in errors.
pub fn load_str(text: &str, format: Format, file: &str) -> Result<System, FuzzyError> {
    match format {
        Format::Toml => load_toml_str(text, file),
        Format::Fis => fis::parse_fis(text, file),
        Format::Fll => fll::parse_fll(text, file),
        Format::Fcl => fcl::parse_fcl(text, file),
    }
}

/// Writes a system in `format` (TOML, `.fis`, `.fll` or `.fcl`); loading the text back gives the
/// same outputs (tests/fuzzy.rs checks every fuzzylite example and the gripper controller).
pub fn export(sys: &System, format: Format) -> Result<String, FuzzyError> {
    match format {
        Format::Toml => Ok(export::to_toml(sys)),
        Format::Fis => export::to_fis(sys),
        Format::Fll => Ok(export::to_fll(sys)),
        Format::Fcl => export::to_fcl(sys),
    }
}

/// Loads a controller file: `.fis` (MATLAB / fuzzylite), `.fll` (fuzzylite), `.fcl` (IEC 61131-7),
/// else TOML.
pub fn load(path: &std::path::Path) -> Result<System, FuzzyError> {
    load_as(path, None)
}

/// [`load`], with a `.fis` file read under `semantics` instead of its own (other formats state
/// theirs in the file: refused here when asked to differ).
pub fn load_as(path: &std::path::Path, semantics: Option<Semantics>) -> Result<System, FuzzyError> {
    let file = path.display().to_string();
    let io = |e: std::io::Error| FuzzyError::File {
        file: file.clone(),
        message: e.to_string(),
    };
    let len = std::fs::metadata(path).map_err(io)?.len();
    if len > MAX_FILE_BYTES {
        return Err(FuzzyError::File {
            file: file.clone(),
            message: format!("{len} bytes: larger than {MAX_FILE_BYTES}"),
        });
    }
    let text = std::fs::read_to_string(path).map_err(io)?;
    let format = Format::from_path(path);
    if format == Format::Fis {
        return fis::parse_fis_as(&text, &file, semantics);
    }
    let sys = load_str(&text, format, &file)?;
    match semantics {
        Some(s) if s != sys.semantics => Err(FuzzyError::File {
            file,
            message: "only a .fis file can be read under other semantics than it states".into(),
        }),
        _ => Ok(sys),
    }
}
