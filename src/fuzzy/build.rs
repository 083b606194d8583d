//! What every loader (TOML, `.fis`, `.fll`, `.fcl`) produces before validation: a draft system
//! whose function terms and rules are still text. [`build`] resolves names and checks it.

use super::engine::{
    Defuzz, Output, RuleBlock, Semantics, System, Term, Variable, WeightedKind, MAX_RESOLUTION,
};
use super::expr::Formula;
use super::mf::{Mf, Slots};
use super::ops::{Activation, SNorm, TNorm};
use super::rules;

/// A term before name resolution.
#[derive(Debug, Clone)]
pub enum TermSrc {
    Mf(Mf),
    /// A function term's formula text.
    Formula(String),
}

#[derive(Debug, Clone)]
pub struct DraftTerm {
    pub name: String,
    pub src: TermSrc,
    pub height: f64,
}

#[derive(Debug, Clone)]
pub struct DraftVar {
    pub name: String,
    pub min: f64,
    pub max: f64,
    pub lock_range: bool,
    pub terms: Vec<DraftTerm>,
}

#[derive(Debug, Clone)]
pub struct DraftOutput {
    pub var: DraftVar,
    /// None: the semantics' default (MATLAB mid-range, fuzzylite NaN).
    pub default: Option<f64>,
    pub aggregation: Option<SNorm>,
    pub defuzz: Defuzz,
    pub resolution: Option<usize>,
    pub lock_previous: bool,
}

#[derive(Debug, Clone)]
pub struct DraftBlock {
    pub name: String,
    pub conjunction: Option<TNorm>,
    pub disjunction: Option<SNorm>,
    pub implication: Option<TNorm>,
    pub activation: Activation,
    pub rules: Vec<String>,
}

#[derive(Debug, Clone)]
pub struct Draft {
    pub name: String,
    /// What the loader changed or dropped, said once per load (see [`System::notes`]).
    pub notes: Vec<String>,
    pub semantics: Semantics,
    pub inputs: Vec<DraftVar>,
    pub outputs: Vec<DraftOutput>,
    pub blocks: Vec<DraftBlock>,
}

/// Parses a defuzzifier name (ours, MATLAB's, fuzzylite's, FCL's) with fuzzylite's optional
/// parameter (a resolution, or a weighted type); returns it and the resolution if one was given.
pub fn parse_defuzz(text: &str) -> Result<(Defuzz, Option<usize>), String> {
    let mut it = text.split_whitespace();
    let name = it.next().unwrap_or("");
    let param = it.next();
    let weighted = |p: Option<&str>| -> Result<WeightedKind, String> {
        Ok(match p.map(|s| s.to_ascii_lowercase()) {
            None => WeightedKind::Automatic,
            Some(p) if p == "automatic" => WeightedKind::Automatic,
            Some(p) if p == "takagisugeno" => WeightedKind::TakagiSugeno,
            Some(p) if p == "tsukamoto" => WeightedKind::Tsukamoto,
            Some(p) => {
                return Err(format!(
                    "weighted defuzzifier type `{p}` is not Automatic, TakagiSugeno or Tsukamoto"
                ))
            }
        })
    };
    let d = match name.to_ascii_lowercase().as_str() {
        "centroid" | "cog" => Defuzz::Centroid,
        "bisector" | "coa" => Defuzz::Bisector,
        "mom" | "meanofmaximum" | "mm" => Defuzz::MeanOfMax,
        "som" | "smallestofmaximum" | "lm" => Defuzz::SmallestOfMax,
        "lom" | "largestofmaximum" | "rm" => Defuzz::LargestOfMax,
        "wtaver" | "weighted_average" | "weightedaverage" | "cogs" => {
            return Ok((Defuzz::WeightedAverage(weighted(param)?), None))
        }
        "wtsum" | "weighted_sum" | "weightedsum" | "cogss" => return Ok((Defuzz::WeightedSum(weighted(param)?), None)),
        other => {
            return Err(format!(
                "defuzzification `{other}` is not centroid, bisector, mom, som, lom, weighted_average or weighted_sum"
            ))
        }
    };
    let res = match param {
        None => None,
        Some(p) => Some(
            p.parse::<f64>()
                .ok()
                .filter(|v| v.fract() == 0.0 && *v >= 1.0)
                .map(|v| v as usize)
                .ok_or_else(|| format!("resolution `{p}` is not a whole number ≥ 1"))?,
        ),
    };
    Ok((d, res))
}

/// `none` (any case) or empty → None; else a t-norm name.
pub fn opt_tnorm(s: &str, what: &str) -> Result<Option<TNorm>, String> {
    let s = s.trim();
    if s.is_empty() || s.eq_ignore_ascii_case("none") {
        return Ok(None);
    }
    TNorm::parse(s)
        .map(Some)
        .ok_or_else(|| format!("{what} `{s}` is not a known t-norm (min, product, bounded_difference, drastic_product, einstein_product, hamacher_product, nilpotent_minimum)"))
}

/// `none` (any case) or empty → None; else an s-norm name.
pub fn opt_snorm(s: &str, what: &str) -> Result<Option<SNorm>, String> {
    let s = s.trim();
    if s.is_empty() || s.eq_ignore_ascii_case("none") {
        return Ok(None);
    }
    SNorm::parse(s)
        .map(Some)
        .ok_or_else(|| format!("{what} `{s}` is not a known s-norm (max, probor, sum, bounded_sum, drastic_sum, einstein_sum, hamacher_sum, nilpotent_maximum, normalized_sum)"))
}

fn check_var(v: &DraftVar, seen: &mut std::collections::BTreeSet<String>) -> Result<(), String> {
    if !(v.min.is_finite() && v.max.is_finite() && v.min < v.max) {
        return Err(format!(
            "variable `{}` has an empty or invalid range [{}, {}]",
            v.name, v.min, v.max
        ));
    }
    // The width enters every sampled integral: beyond f64 it is infinite and the answer NaN.
    if !(v.max - v.min).is_finite() {
        return Err(format!(
            "variable `{}`: the range [{}, {}] is wider than a number can hold",
            v.name, v.min, v.max
        ));
    }
    if v.name.is_empty() {
        return Err("a variable has no name".into());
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
        if !(t.height.is_finite() && (0.0..=1.0).contains(&t.height)) {
            return Err(format!(
                "term `{}` of `{}`: height {} is outside [0, 1]",
                t.name, v.name, t.height
            ));
        }
    }
    Ok(())
}

/// Samples × conclusions one integrated output may take per evaluation: bounds the work of one
/// evaluation (issue 33: a resolution of 10⁶ over 3·10⁴ rules took over a minute).
pub const MAX_WORK: usize = 20_000_000;

/// Every output defuzzified by integration: its samples times the rules concluding on it within
/// [`MAX_WORK`].
fn check_work(outputs: &[Output], targets: &[usize]) -> Result<(), String> {
    for (o, &n) in outputs.iter().zip(targets) {
        let samples = o
            .resolution
            .unwrap_or(super::engine::DEFAULT_SAMPLES.max(super::engine::FUZZYLITE_RESOLUTION));
        let work = samples.saturating_mul(n);
        if !o.defuzz.is_weighted() && work > MAX_WORK {
            return Err(format!(
                "output `{}`: resolution {samples} × {n} rules concluding on it is {work} samples per evaluation, over {MAX_WORK}",
                o.var.name
            ));
        }
    }
    Ok(())
}

/// Validates a draft and resolves its formulas and rules.
pub fn build(d: Draft) -> Result<System, String> {
    let mut seen = std::collections::BTreeSet::new();
    for v in d.inputs.iter().chain(d.outputs.iter().map(|o| &o.var)) {
        check_var(v, &mut seen)?;
    }
    if d.inputs.is_empty() || d.outputs.is_empty() {
        return Err("a system needs at least one input and one output".into());
    }
    let in_names: Vec<String> = d.inputs.iter().map(|v| v.name.clone()).collect();
    let out_names: Vec<String> = d.outputs.iter().map(|o| o.var.name.clone()).collect();
    let slots = Slots {
        inputs: &in_names,
        outputs: &out_names,
    };
    let n_in = d.inputs.len();
    let inputs = d
        .inputs
        .into_iter()
        .map(|v| resolve_var(v, &slots, n_in))
        .collect::<Result<Vec<_>, _>>()?;
    let mut outputs = Vec::with_capacity(d.outputs.len());
    for o in d.outputs {
        outputs.push(resolve_output(o, d.semantics, &slots, n_in)?);
    }
    let names = rule_names(&inputs, &outputs);
    let mut blocks = Vec::with_capacity(d.blocks.len());
    let mut index = 0;
    let mut targets = vec![0usize; outputs.len()];
    for b in d.blocks {
        blocks.push(parse_block(b, &mut index, &names, &outputs, &mut targets)?);
    }
    check_work(&outputs, &targets)?;
    if index == 0 {
        return Err("a system needs at least one rule".into());
    }
    check_aggregation(&outputs, &targets)?;
    Ok(System {
        name: d.name,
        notes: d.notes,
        semantics: d.semantics,
        inputs,
        outputs,
        blocks,
    })
}

/// A variable with its function terms' formulas parsed (over `slots`) and its linear terms'
/// coefficients counted (one per input, `n_in`, and a constant).
fn resolve_var(v: DraftVar, slots: &Slots, n_in: usize) -> Result<Variable, String> {
    let mut terms = Vec::with_capacity(v.terms.len());
    for t in v.terms {
        let mf = match t.src {
            TermSrc::Mf(m) => m,
            TermSrc::Formula(f) => Mf::Function(
                Formula::parse(&f, &|n| slots.slot(n))
                    .map_err(|e| format!("term `{}` of `{}`: {e}", t.name, v.name))?,
            ),
        };
        if let Mf::Linear { coefs } = &mf {
            if coefs.len() != n_in + 1 {
                return Err(format!(
                    "linear term `{}` needs {} coefficients",
                    t.name,
                    n_in + 1
                ));
            }
        }
        terms.push(Term {
            name: t.name,
            mf,
            height: t.height,
        });
    }
    Ok(Variable {
        name: v.name,
        min: v.min,
        max: v.max,
        terms,
        lock_range: v.lock_range,
    })
}

/// An output resolved as [`resolve_var`], its resolution checked and its default decided (the
/// semantics' when the draft has none).
fn resolve_output(
    o: DraftOutput,
    semantics: Semantics,
    slots: &Slots,
    n_in: usize,
) -> Result<Output, String> {
    if let Some(n) = o.resolution {
        if !(2..=MAX_RESOLUTION).contains(&n) {
            return Err(format!("resolution {n} is outside [2, {MAX_RESOLUTION}]"));
        }
    }
    let default = o.default.unwrap_or(match semantics {
        Semantics::Matlab => 0.5 * (o.var.min + o.var.max),
        Semantics::Fuzzylite => f64::NAN,
    });
    if default.is_infinite() {
        return Err(format!("output `{}`: default must be finite or nan", o.var.name));
    }
    Ok(Output {
        var: resolve_var(o.var, slots, n_in)?,
        default,
        aggregation: o.aggregation,
        defuzz: o.defuzz,
        resolution: o.resolution,
        lock_previous: o.lock_previous,
    })
}

/// The variable and term names rules refer to.
fn rule_names<'a>(inputs: &'a [Variable], outputs: &'a [Output]) -> rules::Names<'a> {
    rules::Names {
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
    }
}

/// A block with its rules parsed (`index`: the rules before them, counted on), each checked
/// against the block's operators; `targets` counts the rules concluding on each output.
fn parse_block(
    b: DraftBlock,
    index: &mut usize,
    names: &rules::Names,
    outputs: &[Output],
    targets: &mut [usize],
) -> Result<RuleBlock, String> {
    let mut parsed = Vec::with_capacity(b.rules.len());
    for r in &b.rules {
        let rule = rules::parse_rule(r, *index, names).map_err(|e| e.to_string())?;
        *index += 1;
        let index = *index;
        let block = if b.name.is_empty() {
            String::new()
        } else {
            format!(" (block `{}`)", b.name)
        };
        if rule.antecedent.uses(true) && b.conjunction.is_none() {
            return Err(format!(
                "rule {index}{block} uses `and` but its block has no conjunction"
            ));
        }
        if rule.antecedent.uses(false) && b.disjunction.is_none() {
            return Err(format!(
                "rule {index}{block} uses `or` but its block has no disjunction"
            ));
        }
        for c in &rule.consequents {
            targets[c.output] += 1;
            if !outputs[c.output].defuzz.is_weighted() && b.implication.is_none() {
                return Err(format!(
                    "rule {index}{block} concludes on `{}`, defuzzified by integration, but its block has no implication",
                    outputs[c.output].var.name
                ));
            }
        }
        parsed.push(rule);
    }
    Ok(RuleBlock {
        name: b.name,
        conjunction: b.conjunction,
        disjunction: b.disjunction,
        implication: b.implication,
        activation: b.activation,
        rules: parsed,
    })
}

/// Every output defuzzified by integration that more than one rule concludes on has an aggregation.
fn check_aggregation(outputs: &[Output], targets: &[usize]) -> Result<(), String> {
    for (o, &n) in outputs.iter().zip(targets) {
        if n > 1 && !o.defuzz.is_weighted() && o.aggregation.is_none() {
            return Err(format!(
                "output `{}` is concluded by {n} rules and defuzzified by integration: it needs an aggregation",
                o.var.name
            ));
        }
    }
    Ok(())
}
