//! Inference: fuzzification, rule blocks and their activation, implication, aggregation,
//! defuzzification — under one of two documented semantics.
//!
//! **MATLAB** (`Semantics::Matlab`, our TOML files and MATLAB-written `.fis`): `evalfis`. Inputs are
//! clamped to their range; each rule's strength is its antecedent (AND/OR/NOT = 1 − μ) times its
//! weight; Mamdani outputs imply (clip or scale) each fired rule's set, aggregate, and defuzzify over
//! the output range; weighted outputs are the weighted average (or sum) of the rule outputs (a linear
//! or constant term's value, a shaped term's peak). Centroid, bisector and the maxima are **exact**
//! when every consequent set is piecewise linear and aggregation is max or sum; otherwise, or when a
//! resolution is set, on that many evenly spaced points including both ends (MATLAB uses 101). When no
//! rule fires an output takes its default (mid-range unless given).
//!
//! **fuzzylite** (`Semantics::Fuzzylite`, `.fll`, `.fcl`, and `.fis` files fuzzylite wrote): fuzzylite
//! 6's engine. Rule blocks run in order, each with its own conjunction, disjunction, implication and
//! activation method; a rule fires when its degree exceeds 10⁻⁶; hedges (`very`, `somewhat`,
//! `extremely`, `seldom`, `not`, `any`) modify propositions; an antecedent may read an output's fuzzy
//! set as fired so far (chained controllers). Each output has its own aggregation, defuzzifier and
//! resolution (default 100): integral defuzzifiers sample the midpoints of `resolution` equal cells;
//! `WeightedAverage`/`WeightedSum` are Takagi-Sugeno (a term's value at the degree: constant, linear,
//! function) or Tsukamoto (the x where a monotonic term reaches the degree). Inputs are clamped only
//! with `lock-range`; an output with no fired rule keeps its previous value with `lock-previous`
//! (across calls of one [`State`]), else its default (NaN unless given).

use super::defuzz::{fl_integral, pl_clip, pl_combine, pl_defuzz, pl_on_range, sampled_defuzz, Pl};
pub use super::defuzz::{Defuzz, WeightedKind};
use super::mf::{Ctx, Mf};
use super::ops::{fl_gt, fl_lt, Activation, SNorm, TNorm};
use super::rules::{Expr, Rule, VarRef};
use super::FuzzyError;

/// Which engine's numbers a system reproduces (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Semantics {
    Matlab,
    Fuzzylite,
}

/// The broad type of a system, derived from its outputs' defuzzifiers and terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Mamdani,
    Sugeno,
    Tsukamoto,
    /// Outputs of more than one of the kinds above (fuzzylite's hybrid systems).
    Hybrid,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Mamdani => "mamdani",
            Kind::Sugeno => "sugeno",
            Kind::Tsukamoto => "tsukamoto",
            Kind::Hybrid => "hybrid",
        }
    }
}

/// A named fuzzy set (or value term), scaled by `height` (fuzzylite's optional last parameter).
#[derive(Debug, Clone, PartialEq)]
pub struct Term {
    pub name: String,
    pub mf: Mf,
    pub height: f64,
}

impl Term {
    pub fn new(name: impl Into<String>, mf: Mf) -> Term {
        Term {
            name: name.into(),
            mf,
            height: 1.0,
        }
    }
}

/// A linguistic variable.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    pub name: String,
    pub min: f64,
    pub max: f64,
    pub terms: Vec<Term>,
    /// Clamp values to [min, max] (MATLAB semantics always clamp inputs).
    pub lock_range: bool,
}

impl Variable {
    pub fn term_index(&self, name: &str) -> Option<usize> {
        self.terms.iter().position(|t| t.name == name)
    }
}

/// An output variable: its defuzzification and what it answers when no rule fires.
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    pub var: Variable,
    /// The value when no rule fires (NaN allowed: fuzzylite's usual default).
    pub default: f64,
    /// None: fuzzylite's `none` (weighted defuzzifiers sum the degrees of equal terms).
    pub aggregation: Option<SNorm>,
    pub defuzz: Defuzz,
    /// Integral defuzzifiers: MATLAB — None exact where possible (else 1001 points), Some(n) n points
    /// including both ends; fuzzylite — n cell midpoints, None = 100.
    pub resolution: Option<usize>,
    /// fuzzylite: keep the previous value (of the same [`State`]) when no rule fires.
    pub lock_previous: bool,
}

/// A block of rules sharing operators and an activation method.
#[derive(Debug, Clone, PartialEq)]
pub struct RuleBlock {
    pub name: String,
    pub conjunction: Option<TNorm>,
    pub disjunction: Option<SNorm>,
    /// None only when every consequent goes to a weighted output.
    pub implication: Option<TNorm>,
    pub activation: Activation,
    pub rules: Vec<Rule>,
}

/// A validated fuzzy inference system.
#[derive(Debug, Clone, PartialEq)]
pub struct System {
    pub name: String,
    /// What loading changed or dropped (e.g. a `.fis` rule fuzzylite itself cannot load), reported
    /// with every answer's warnings.
    pub notes: Vec<String>,
    pub semantics: Semantics,
    pub inputs: Vec<Variable>,
    pub outputs: Vec<Output>,
    pub blocks: Vec<RuleBlock>,
}

/// Samples used by MATLAB semantics when exact defuzzification is impossible and no resolution was set.
pub const DEFAULT_SAMPLES: usize = 1001;
/// fuzzylite's default resolution of integral defuzzifiers.
pub const FUZZYLITE_RESOLUTION: usize = 100;
/// Largest resolution accepted (bounds the work of one evaluation).
pub const MAX_RESOLUTION: usize = 1_000_000;

/// Result of an evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// One per output; NaN where an output has no fired rule and a NaN default.
    pub outputs: Vec<f64>,
    pub warnings: Vec<String>,
}

/// Everything that produced an output.
#[derive(Debug, Clone, PartialEq)]
pub struct Explanation {
    /// Per input: (term, μ).
    pub memberships: Vec<Vec<(String, f64)>>,
    /// Per rule (blocks in order): activation degree (weight included; 0 when not triggered).
    pub firing: Vec<f64>,
    /// Per output: the aggregated shape sampled at 101 points, (x, μ) (integral defuzzifiers only).
    pub aggregated: Vec<Vec<(f64, f64)>>,
}

/// Values kept between evaluations: outputs' last values (fuzzylite's `lock-previous`, and what a
/// function term reads of an output not yet computed in this evaluation).
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    values: Vec<f64>,
    previous: Vec<f64>,
}

impl State {
    pub fn new(sys: &System) -> State {
        State {
            values: vec![f64::NAN; sys.outputs.len()],
            previous: vec![f64::NAN; sys.outputs.len()],
        }
    }
}

/// A fired consequent: (term index, degree, implication).
#[derive(Debug, Clone, Copy)]
struct Activated {
    term: usize,
    degree: f64,
    implication: Option<TNorm>,
}

struct Run<'a> {
    sys: &'a System,
    inputs: Vec<f64>,
    /// Per input, per term: membership at the (possibly clamped) input.
    mu: Vec<Vec<f64>>,
    fired: Vec<Vec<Activated>>,
    values: Vec<f64>,
}

impl Run<'_> {
    fn ctx(&self) -> Ctx<'_> {
        Ctx {
            inputs: &self.inputs,
            outputs: &self.values,
        }
    }

    /// A term's degree at x under the system's semantics.
    fn term_at(&self, var: &Variable, t: usize, x: f64) -> f64 {
        let term = &var.terms[t];
        term.height
            * match self.sys.semantics {
                Semantics::Matlab => term.mf.eval(x),
                Semantics::Fuzzylite => term.mf.value(x, &self.ctx()),
            }
    }

    /// fuzzylite's `Aggregated::activationDegree(term)`: how strongly `term` of output `o` fired so far.
    fn output_degree(&self, o: usize, term: usize) -> f64 {
        let agg = self.sys.outputs[o].aggregation;
        self.fired[o]
            .iter()
            .filter(|a| a.term == term)
            .fold(0.0, |acc, a| match agg {
                Some(s) => s.compute(acc, a.degree),
                None => acc + a.degree,
            })
    }

    fn expr(&self, e: &Expr, b: &RuleBlock) -> f64 {
        match e {
            Expr::Is { var, term, hedges } => {
                if hedges.last() == Some(&super::ops::Hedge::Any) {
                    return hedges.iter().rev().fold(f64::NAN, |m, h| h.apply(m));
                }
                let m = match (var, term) {
                    (VarRef::Input(i), Some(t)) => self.mu[*i][*t],
                    (VarRef::Output(o), Some(t)) => self.output_degree(*o, *t),
                    (_, None) => 1.0,
                };
                hedges.iter().rev().fold(m, |m, h| h.apply(m))
            }
            Expr::Not(inner) => 1.0 - self.expr(inner, b),
            Expr::And(parts) => {
                // cannot fire: the loader refuses `and` in a block without a conjunction.
                let t = b.conjunction.unwrap_or(TNorm::Minimum);
                let mut it = parts.iter().map(|p| self.expr(p, b));
                let first = it.next().unwrap_or(1.0);
                it.fold(first, |acc, v| t.compute(acc, v))
            }
            Expr::Or(parts) => {
                // cannot fire: the loader refuses `or` in a block without a disjunction.
                let s = b.disjunction.unwrap_or(SNorm::Maximum);
                let mut it = parts.iter().map(|p| self.expr(p, b));
                let first = it.next().unwrap_or(0.0);
                it.fold(first, |acc, v| s.compute(acc, v))
            }
        }
    }

    fn fires(&self, degree: f64) -> bool {
        match self.sys.semantics {
            Semantics::Matlab => degree > 0.0,
            Semantics::Fuzzylite => fl_gt(degree, 0.0),
        }
    }

    fn trigger(&mut self, r: &Rule, degree: f64, implication: Option<TNorm>) {
        // fuzzylite applies a consequent's hedges to the degree it passes on to later consequents too.
        let mut d = degree;
        for c in &r.consequents {
            d = c.hedges.iter().rev().fold(d, |m, h| h.apply(m));
            self.fired[c.output].push(Activated {
                term: c.term,
                degree: d,
                implication,
            });
        }
    }

    /// Runs one block's activation method; returns each rule's activation degree (0 if not triggered).
    fn activate(&mut self, b: &RuleBlock) -> Vec<f64> {
        let n = b.rules.len();
        let degree = |run: &Run, r: &Rule| r.weight * run.expr(&r.antecedent, b);
        let mut out = vec![0.0; n];
        match b.activation {
            Activation::General => {
                // Rule by rule: a later rule may read an output an earlier one fired.
                for (i, r) in b.rules.iter().enumerate() {
                    let d = degree(self, r);
                    if self.fires(d) {
                        self.trigger(r, d, b.implication);
                        out[i] = d;
                    }
                }
            }
            _ => {
                let ds: Vec<f64> = b.rules.iter().map(|r| degree(self, r)).collect();
                let mut chosen: Vec<(usize, f64)> = Vec::new();
                match b.activation {
                    Activation::First { rules, threshold } | Activation::Last { rules, threshold } => {
                        let order: Vec<usize> = if matches!(b.activation, Activation::First { .. }) {
                            (0..n).collect()
                        } else {
                            (0..n).rev().collect()
                        };
                        for i in order {
                            if chosen.len() < rules && fl_gt(ds[i], 0.0) && !fl_lt(ds[i], threshold) {
                                chosen.push((i, ds[i]));
                            }
                        }
                    }
                    Activation::Highest { rules } | Activation::Lowest { rules } => {
                        let mut idx: Vec<usize> = (0..n).filter(|&i| fl_gt(ds[i], 0.0)).collect();
                        if matches!(b.activation, Activation::Highest { .. }) {
                            idx.sort_by(|&a, &c| ds[c].total_cmp(&ds[a]));
                        } else {
                            idx.sort_by(|&a, &c| ds[a].total_cmp(&ds[c]));
                        }
                        chosen.extend(idx.into_iter().take(rules).map(|i| (i, ds[i])));
                    }
                    Activation::Proportional => {
                        let sum: f64 = ds.iter().sum();
                        if sum > 0.0 {
                            chosen.extend((0..n).map(|i| (i, ds[i] / sum)).filter(|p| fl_gt(p.1, 0.0)));
                        }
                    }
                    Activation::Threshold { comparison, value } => {
                        chosen.extend(
                            (0..n)
                                .filter(|&i| comparison.holds(ds[i], value))
                                .map(|i| (i, ds[i])),
                        );
                    }
                    Activation::General => {}
                }
                for (i, d) in chosen {
                    self.trigger(&b.rules[i], d, b.implication);
                    out[i] = d;
                }
            }
        }
        out
    }

    /// The aggregated fuzzy set of output `o` at x.
    fn aggregated_at(&self, o: usize, x: f64) -> f64 {
        let out = &self.sys.outputs[o];
        let mut acc = 0.0;
        for (k, a) in self.fired[o].iter().enumerate() {
            let m = self.term_at(&out.var, a.term, x);
            // cannot fire: the loader requires an implication for rules into integral outputs.
            let v = a.implication.unwrap_or(TNorm::Minimum).compute(m, a.degree);
            acc = match out.aggregation {
                Some(s) => s.compute(acc, v),
                None if k == 0 => v,
                // cannot fire: the loader requires an aggregation where several rules meet.
                None => acc.max(v),
            };
        }
        acc
    }

    fn weighted(&self, o: usize, d: Defuzz) -> Option<f64> {
        let out = &self.sys.outputs[o];
        let fired = &self.fired[o];
        let (mut num, mut den) = (0.0, 0.0);
        let kind = match d {
            Defuzz::WeightedAverage(k) | Defuzz::WeightedSum(k) => k,
            _ => WeightedKind::Automatic,
        };
        let ctx = self.ctx();
        let kind = match kind {
            WeightedKind::Automatic => {
                if out.var.terms[fired[0].term].mf.is_value_term() {
                    WeightedKind::TakagiSugeno
                } else {
                    WeightedKind::Tsukamoto
                }
            }
            k => k,
        };
        for a in fired {
            let term = &out.var.terms[a.term];
            let w = a.degree;
            let z = match self.sys.semantics {
                Semantics::Matlab => {
                    if term.mf.is_value_term() {
                        term.mf.value(w, &ctx)
                    } else {
                        term.mf.peak()
                    }
                }
                Semantics::Fuzzylite => match kind {
                    WeightedKind::Tsukamoto => {
                        term.mf.tsukamoto(w, out.var.min, out.var.max, term.height, &ctx)
                    }
                    _ => term.height * term.mf.value(w, &ctx),
                },
            };
            num += w * z;
            den += w;
        }
        match d {
            Defuzz::WeightedSum(_) => Some(num),
            _ => match self.sys.semantics {
                Semantics::Matlab => (den > 0.0).then(|| num / den),
                Semantics::Fuzzylite => Some(num / den),
            },
        }
    }

    fn exact_possible(&self, o: usize) -> bool {
        let out = &self.sys.outputs[o];
        out.resolution.is_none()
            && matches!(out.aggregation, Some(SNorm::Maximum) | Some(SNorm::UnboundedSum))
            && self.fired[o].iter().all(|a| {
                matches!(
                    a.implication,
                    Some(TNorm::Minimum) | Some(TNorm::AlgebraicProduct)
                )
            })
            && out
                .var
                .terms
                .iter()
                .all(|t| t.mf.linear_pieces().is_some() && t.height == 1.0)
    }

    fn defuzz(&self, o: usize) -> Option<f64> {
        let out = &self.sys.outputs[o];
        if self.fired[o].is_empty() {
            return None;
        }
        if out.defuzz.is_weighted() {
            return self.weighted(o, out.defuzz);
        }
        let (lo, hi) = (out.var.min, out.var.max);
        match self.sys.semantics {
            Semantics::Fuzzylite => Some(fl_integral(
                lo,
                hi,
                out.resolution.unwrap_or(FUZZYLITE_RESOLUTION),
                |x| self.aggregated_at(o, x),
                out.defuzz,
            )),
            Semantics::Matlab if self.exact_possible(o) => {
                let shapes: Vec<Pl> = self.fired[o]
                    .iter()
                    .map(|a| {
                        // cannot fire: `exact_possible` checked every term is piecewise linear.
                        let pieces = out.var.terms[a.term].mf.linear_pieces().expect("checked");
                        let base = pl_on_range(&pieces, lo, hi);
                        match a.implication {
                            Some(TNorm::AlgebraicProduct) => {
                                base.into_iter().map(|(x, y)| (x, y * a.degree)).collect()
                            }
                            _ => pl_clip(&base, a.degree),
                        }
                    })
                    .collect();
                let agg = pl_combine(&shapes, out.aggregation == Some(SNorm::Maximum));
                pl_defuzz(&agg, out.defuzz)
            }
            Semantics::Matlab => sampled_defuzz(
                lo,
                hi,
                out.resolution.unwrap_or(DEFAULT_SAMPLES),
                |x| self.aggregated_at(o, x),
                out.defuzz,
            ),
        }
    }
}

impl System {
    /// The system's broad type (see [`Kind`]).
    pub fn kind(&self) -> Kind {
        let kinds: Vec<Kind> = self
            .outputs
            .iter()
            .map(|o| {
                if !o.defuzz.is_weighted() {
                    Kind::Mamdani
                } else if o.var.terms.iter().all(|t| t.mf.is_value_term()) {
                    Kind::Sugeno
                } else if o.var.terms.iter().all(|t| t.mf.is_monotonic()) {
                    Kind::Tsukamoto
                } else {
                    Kind::Sugeno
                }
            })
            .collect();
        match kinds.first() {
            Some(&k) if kinds.iter().all(|&x| x == k) => k,
            _ => Kind::Hybrid,
        }
    }

    /// Every rule, blocks in order.
    pub fn rules(&self) -> impl Iterator<Item = &Rule> {
        self.blocks.iter().flat_map(|b| b.rules.iter())
    }

    fn run(&self, x: &[f64], state: &State, warnings: &mut Vec<String>) -> Result<Run<'_>, FuzzyError> {
        if x.len() != self.inputs.len() {
            return Err(FuzzyError::BadInput(format!(
                "expected {} inputs, got {}",
                self.inputs.len(),
                x.len()
            )));
        }
        let mut inputs = Vec::with_capacity(x.len());
        for (v, &xi) in self.inputs.iter().zip(x) {
            if !xi.is_finite() {
                return Err(FuzzyError::BadInput(format!(
                    "input `{}` is not finite ({xi})",
                    v.name
                )));
            }
            let clamp = self.semantics == Semantics::Matlab || v.lock_range;
            let c = if clamp { xi.clamp(v.min, v.max) } else { xi };
            if xi < v.min || xi > v.max {
                warnings.push(if clamp {
                    format!(
                        "input `{}` = {xi} is outside [{}, {}]; clamped to {c}",
                        v.name, v.min, v.max
                    )
                } else {
                    format!(
                        "input `{}` = {xi} is outside [{}, {}]; evaluated there (no lock-range)",
                        v.name, v.min, v.max
                    )
                });
            }
            inputs.push(c);
        }
        let mut run = Run {
            sys: self,
            inputs,
            mu: Vec::new(),
            fired: vec![Vec::new(); self.outputs.len()],
            values: state.values.clone(),
        };
        run.mu = self
            .inputs
            .iter()
            .enumerate()
            .map(|(i, v)| {
                (0..v.terms.len())
                    .map(|t| run.term_at(v, t, run.inputs[i]))
                    .collect()
            })
            .collect();
        Ok(run)
    }

    /// Evaluates for crisp inputs (in input order), from a fresh [`State`].
    pub fn evaluate(&self, x: &[f64]) -> Result<Evaluation, FuzzyError> {
        self.evaluate_with(x, &mut State::new(self))
    }

    /// Evaluates, reading and updating `state` (fuzzylite's engine evaluated row after row).
    pub fn evaluate_with(&self, x: &[f64], state: &mut State) -> Result<Evaluation, FuzzyError> {
        let mut warnings = self.notes.clone();
        let mut run = self.run(x, state, &mut warnings)?;
        for b in &self.blocks {
            run.activate(b);
        }
        let mut outputs = Vec::with_capacity(self.outputs.len());
        for (o, out) in self.outputs.iter().enumerate() {
            if run.values[o].is_finite() {
                state.previous[o] = run.values[o];
            }
            let v = match run.defuzz(o) {
                Some(v) => v,
                None => {
                    let v = if out.lock_previous && !state.previous[o].is_nan() {
                        state.previous[o]
                    } else {
                        out.default
                    };
                    warnings.push(format!(
                        "no rule fired for output `{}`; using its {} {v}",
                        out.var.name,
                        if out.lock_previous && !state.previous[o].is_nan() {
                            "previous value"
                        } else {
                            "default"
                        }
                    ));
                    v
                }
            };
            let v = if out.var.lock_range && !v.is_nan() {
                v.clamp(out.var.min, out.var.max)
            } else {
                v
            };
            run.values[o] = v;
            outputs.push(v);
        }
        state.values.clone_from(&run.values);
        Ok(Evaluation { outputs, warnings })
    }

    /// Every block activated for `x` from a fresh state: the run and each rule's degree.
    fn activated(&self, x: &[f64]) -> Result<(Run<'_>, Vec<f64>), FuzzyError> {
        let mut warnings = Vec::new();
        let mut run = self.run(x, &State::new(self), &mut warnings)?;
        let mut firing = Vec::new();
        for b in &self.blocks {
            firing.extend(run.activate(b));
        }
        Ok((run, firing))
    }

    /// Input memberships (per input, per term) and rule activation degrees for `x`.
    pub fn memberships_and_firing(&self, x: &[f64]) -> Result<(Vec<Vec<f64>>, Vec<f64>), FuzzyError> {
        let (run, firing) = self.activated(x)?;
        Ok((run.mu, firing))
    }

    /// Memberships, activation degrees and aggregated shapes for `x`.
    pub fn explain(&self, x: &[f64]) -> Result<Explanation, FuzzyError> {
        let (run, firing) = self.activated(x)?;
        let memberships = self
            .inputs
            .iter()
            .zip(&run.mu)
            .map(|(v, m)| v.terms.iter().zip(m).map(|(t, &u)| (t.name.clone(), u)).collect())
            .collect();
        let aggregated = (0..self.outputs.len())
            .map(|o| {
                let out = &self.outputs[o];
                if out.defuzz.is_weighted() {
                    return Vec::new();
                }
                let v = &out.var;
                (0..101)
                    .map(|k| {
                        let xv = v.min + (v.max - v.min) * k as f64 / 100.0;
                        (xv, run.aggregated_at(o, xv))
                    })
                    .collect()
            })
            .collect();
        Ok(Explanation {
            memberships,
            firing,
            aggregated,
        })
    }

    /// Index of an input by name.
    pub fn input_index(&self, name: &str) -> Option<usize> {
        self.inputs.iter().position(|v| v.name == name)
    }

    /// Index of an output by name.
    pub fn output_index(&self, name: &str) -> Option<usize> {
        self.outputs.iter().position(|v| v.var.name == name)
    }
}
