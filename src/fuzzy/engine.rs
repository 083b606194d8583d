//! Inference: fuzzification, rule evaluation, implication, aggregation, defuzzification.
//!
//! Semantics follow MATLAB's Fuzzy Logic Toolbox (`evalfis`): each rule's firing strength is its
//! antecedent (AND/OR/NOT = 1 − μ) times its weight; Mamdani outputs imply (clip or scale) each rule's
//! consequent set, aggregate over rules, and defuzzify over the output range; Sugeno outputs are the
//! weighted average (or sum) of the rule outputs. Centroid, bisector and the maxima are computed
//! **exactly** when every consequent set is piecewise linear and aggregation is max or sum; otherwise, or
//! when `resolution` is set, on `resolution` evenly spaced points including both ends (MATLAB uses 101).

use super::mf::Mf;
use super::rules::{Expr, Rule};
use super::FuzzyError;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Mamdani,
    Sugeno,
}
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AndOp {
    Min,
    Product,
}
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OrOp {
    Max,
    ProbOr,
}
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Implication {
    Min,
    Product,
}
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Aggregation {
    Max,
    Sum,
    ProbOr,
}
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Defuzz {
    Centroid,
    Bisector,
    MeanOfMax,
    SmallestOfMax,
    LargestOfMax,
    /// The book's "COG": Σ μ·s / Σ μ over the fired rules, s = the consequent term's peak or singleton
    /// (MATLAB `wtaver` for Sugeno).
    WeightedAverage,
    /// Σ μ·s (MATLAB `wtsum`).
    WeightedSum,
}

/// A named fuzzy set.
#[derive(Debug, Clone, PartialEq)]
pub struct Term {
    pub name: String,
    pub mf: Mf,
}

/// A linguistic variable.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    pub name: String,
    pub min: f64,
    pub max: f64,
    pub terms: Vec<Term>,
}

impl Variable {
    pub fn term_index(&self, name: &str) -> Option<usize> {
        self.terms.iter().position(|t| t.name == name)
    }
}

/// An output variable with the value used when no rule fires.
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    pub var: Variable,
    pub default: f64,
}

/// A validated fuzzy inference system.
#[derive(Debug, Clone, PartialEq)]
pub struct System {
    pub name: String,
    pub kind: Kind,
    pub and: AndOp,
    pub or: OrOp,
    pub implication: Implication,
    pub aggregation: Aggregation,
    pub defuzz: Defuzz,
    /// None: exact where possible (else 1001 samples); Some(n): always n samples.
    pub resolution: Option<usize>,
    pub inputs: Vec<Variable>,
    pub outputs: Vec<Output>,
    pub rules: Vec<Rule>,
}

/// Samples used when exact defuzzification is impossible and no resolution was configured.
pub const DEFAULT_SAMPLES: usize = 1001;

/// Result of an evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    pub outputs: Vec<f64>,
    pub warnings: Vec<String>,
}

/// Everything that produced an output.
#[derive(Debug, Clone, PartialEq)]
pub struct Explanation {
    /// Per input: (term, μ).
    pub memberships: Vec<Vec<(String, f64)>>,
    /// Per rule: firing strength (weight included).
    pub firing: Vec<f64>,
    /// Per output: the aggregated shape sampled at 101 points, (x, μ) (Mamdani only).
    pub aggregated: Vec<Vec<(f64, f64)>>,
}

fn eval_expr(e: &Expr, mu: &[Vec<f64>], and: AndOp, or: OrOp) -> f64 {
    match e {
        Expr::Is { var, term } => mu[*var][*term],
        Expr::Not(inner) => 1.0 - eval_expr(inner, mu, and, or),
        Expr::And(parts) => {
            let it = parts.iter().map(|p| eval_expr(p, mu, and, or));
            match and {
                AndOp::Min => it.fold(1.0, f64::min),
                AndOp::Product => it.product(),
            }
        }
        Expr::Or(parts) => {
            let it = parts.iter().map(|p| eval_expr(p, mu, and, or));
            match or {
                OrOp::Max => it.fold(0.0, f64::max),
                OrOp::ProbOr => it.fold(0.0, |a, b| a + b - a * b),
            }
        }
    }
}

/// A piecewise-linear function as increasing (x, y) points.
type Pl = Vec<(f64, f64)>;

fn pl_eval(f: &Pl, x: f64) -> f64 {
    if x <= f[0].0 {
        return f[0].1;
    }
    for w in f.windows(2) {
        if x <= w[1].0 {
            let (x0, y0) = w[0];
            let (x1, y1) = w[1];
            return if x1 == x0 {
                y1
            } else {
                y0 + (y1 - y0) * (x - x0) / (x1 - x0)
            };
        }
    }
    f[f.len() - 1].1
}

/// The MF restricted to [lo, hi] as a PL function.
fn pl_on_range(pts: &[(f64, f64)], lo: f64, hi: f64) -> Pl {
    let base: Pl = pts.to_vec();
    let mut out: Pl = vec![(lo, pl_eval(&base, lo))];
    out.extend(base.iter().copied().filter(|p| p.0 > lo && p.0 < hi));
    out.push((hi, pl_eval(&base, hi)));
    out
}

fn pl_clip(f: &Pl, level: f64) -> Pl {
    let mut out: Pl = Vec::with_capacity(f.len() * 2);
    for (i, &(x, y)) in f.iter().enumerate() {
        if i > 0 {
            let (x0, y0) = f[i - 1];
            if (y0 - level) * (y - level) < 0.0 {
                let t = (level - y0) / (y - y0);
                out.push((x0 + t * (x - x0), level));
            }
        }
        out.push((x, y.min(level)));
    }
    out
}

/// Merges PL functions with `op` (max or sum), inserting crossing points for max.
fn pl_combine(fs: &[Pl], max: bool) -> Pl {
    let mut xs: Vec<f64> = fs.iter().flat_map(|f| f.iter().map(|p| p.0)).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let mut out: Pl = Vec::new();
    for (k, &x) in xs.iter().enumerate() {
        if k > 0 && max {
            let x0 = xs[k - 1];
            // Crossings between pairs inside (x0, x).
            let mut cross: Vec<f64> = Vec::new();
            for i in 0..fs.len() {
                for j in i + 1..fs.len() {
                    let (a0, a1) = (pl_eval(&fs[i], x0), pl_eval_left(&fs[i], x));
                    let (b0, b1) = (pl_eval(&fs[j], x0), pl_eval_left(&fs[j], x));
                    let d0 = a0 - b0;
                    let d1 = a1 - b1;
                    if d0 * d1 < 0.0 {
                        cross.push(x0 + (x - x0) * d0 / (d0 - d1));
                    }
                }
            }
            cross.sort_by(f64::total_cmp);
            for c in cross {
                out.push((c, fs.iter().map(|f| pl_eval(f, c)).fold(0.0, f64::max)));
            }
        }
        if max {
            // Vertical steps (two points with the same x) are kept by evaluating from both sides.
            let left = fs.iter().map(|f| pl_eval_left(f, x)).fold(0.0, f64::max);
            let right = fs.iter().map(|f| pl_eval(f, x)).fold(0.0, f64::max);
            if k > 0 && left != right {
                out.push((x, left));
            }
            out.push((x, right));
        } else {
            let left: f64 = fs.iter().map(|f| pl_eval_left(f, x)).sum();
            let right: f64 = fs.iter().map(|f| pl_eval(f, x)).sum();
            if k > 0 && left != right {
                out.push((x, left));
            }
            out.push((x, right));
        }
    }
    out
}

/// Limit from the left at x (differs from `pl_eval` only at vertical steps).
fn pl_eval_left(f: &Pl, x: f64) -> f64 {
    if x <= f[0].0 {
        return f[0].1;
    }
    for w in f.windows(2) {
        if x <= w[1].0 && w[0].0 < x {
            let (x0, y0) = w[0];
            let (x1, y1) = w[1];
            return y0 + (y1 - y0) * (x - x0) / (x1 - x0);
        }
    }
    pl_eval(f, x)
}

/// Exact centroid, bisector and maxima of a PL function.
fn pl_defuzz(f: &Pl, d: Defuzz) -> Option<f64> {
    let mut area = 0.0;
    let mut moment = 0.0;
    for w in f.windows(2) {
        let ((x0, y0), (x1, y1)) = (w[0], w[1]);
        let dx = x1 - x0;
        area += 0.5 * (y0 + y1) * dx;
        moment += dx / 6.0 * (x0 * (2.0 * y0 + y1) + x1 * (y0 + 2.0 * y1));
    }
    if area <= 0.0 {
        return None;
    }
    match d {
        Defuzz::Centroid => Some(moment / area),
        Defuzz::Bisector => {
            let half = 0.5 * area;
            let mut acc = 0.0;
            for w in f.windows(2) {
                let ((x0, y0), (x1, y1)) = (w[0], w[1]);
                let seg = 0.5 * (y0 + y1) * (x1 - x0);
                if acc + seg >= half && seg > 0.0 {
                    // Solve ∫_{x0}^{x0+t} (y0 + s·t') dt' = need for t.
                    let need = half - acc;
                    let s = (y1 - y0) / (x1 - x0);
                    let t = if s.abs() < 1e-300 {
                        need / y0
                    } else {
                        (-y0 + (y0 * y0 + 2.0 * s * need).max(0.0).sqrt()) / s
                    };
                    return Some(x0 + t);
                }
                acc += seg;
            }
            Some(f[f.len() - 1].0)
        }
        Defuzz::MeanOfMax | Defuzz::SmallestOfMax | Defuzz::LargestOfMax => {
            let m = f.iter().map(|p| p.1).fold(0.0, f64::max);
            let tol = 1e-12 * m.max(1.0);
            let at_max: Vec<f64> = f.iter().filter(|p| (p.1 - m).abs() <= tol).map(|p| p.0).collect();
            match d {
                Defuzz::SmallestOfMax => at_max.first().copied(),
                Defuzz::LargestOfMax => at_max.last().copied(),
                _ => {
                    // Mean over the maximising set: plateaus weighted by length, else isolated peaks.
                    let mut len = 0.0;
                    let mut mom = 0.0;
                    for w in f.windows(2) {
                        if (w[0].1 - m).abs() <= tol && (w[1].1 - m).abs() <= tol {
                            let l = w[1].0 - w[0].0;
                            len += l;
                            mom += l * 0.5 * (w[0].0 + w[1].0);
                        }
                    }
                    if len > 0.0 {
                        Some(mom / len)
                    } else {
                        Some(at_max.iter().sum::<f64>() / at_max.len() as f64)
                    }
                }
            }
        }
        Defuzz::WeightedAverage | Defuzz::WeightedSum => None,
    }
}

/// MATLAB-style sampled defuzzification on `n` points over [lo, hi].
fn sampled_defuzz(lo: f64, hi: f64, n: usize, mu: impl Fn(f64) -> f64, d: Defuzz) -> Option<f64> {
    let n = n.max(2);
    let xs: Vec<f64> = (0..n)
        .map(|k| lo + (hi - lo) * k as f64 / (n - 1) as f64)
        .collect();
    let ys: Vec<f64> = xs.iter().map(|&x| mu(x)).collect();
    let total: f64 = ys.iter().sum();
    if total <= 0.0 {
        return None;
    }
    match d {
        Defuzz::Centroid => Some(xs.iter().zip(&ys).map(|(x, y)| x * y).sum::<f64>() / total),
        Defuzz::Bisector => {
            let mut acc = 0.0;
            for (x, y) in xs.iter().zip(&ys) {
                acc += y;
                if acc >= total / 2.0 {
                    return Some(*x);
                }
            }
            Some(hi)
        }
        Defuzz::MeanOfMax | Defuzz::SmallestOfMax | Defuzz::LargestOfMax => {
            let m = ys.iter().cloned().fold(0.0, f64::max);
            let at: Vec<f64> = xs
                .iter()
                .zip(&ys)
                .filter(|(_, y)| **y == m)
                .map(|(x, _)| *x)
                .collect();
            match d {
                Defuzz::SmallestOfMax => at.first().copied(),
                Defuzz::LargestOfMax => at.last().copied(),
                _ => Some(at.iter().sum::<f64>() / at.len() as f64),
            }
        }
        Defuzz::WeightedAverage | Defuzz::WeightedSum => None,
    }
}

impl System {
    /// Input memberships after clamping; warnings for clamped inputs.
    fn fuzzify(
        &self,
        x: &[f64],
        warnings: &mut Vec<String>,
    ) -> Result<(Vec<f64>, Vec<Vec<f64>>), FuzzyError> {
        if x.len() != self.inputs.len() {
            return Err(FuzzyError::BadInput(format!(
                "expected {} inputs, got {}",
                self.inputs.len(),
                x.len()
            )));
        }
        let mut clamped = Vec::with_capacity(x.len());
        let mut mu = Vec::with_capacity(x.len());
        for (v, &xi) in self.inputs.iter().zip(x) {
            if !xi.is_finite() {
                return Err(FuzzyError::BadInput(format!(
                    "input `{}` is not finite ({xi})",
                    v.name
                )));
            }
            let c = xi.clamp(v.min, v.max);
            if c != xi {
                warnings.push(format!(
                    "input `{}` = {xi} is outside [{}, {}]; clamped to {c}",
                    v.name, v.min, v.max
                ));
            }
            clamped.push(c);
            mu.push(v.terms.iter().map(|t| t.mf.eval(c)).collect());
        }
        Ok((clamped, mu))
    }

    fn firing(&self, mu: &[Vec<f64>]) -> Vec<f64> {
        self.rules
            .iter()
            .map(|r| eval_expr(&r.antecedent, mu, self.and, self.or) * r.weight)
            .collect()
    }

    /// Whether output `o` can be defuzzified exactly.
    fn exact_possible(&self, o: usize) -> bool {
        self.resolution.is_none()
            && self.aggregation != Aggregation::ProbOr
            && self.outputs[o]
                .var
                .terms
                .iter()
                .all(|t| t.mf.linear_pieces().is_some())
    }

    /// The aggregated membership at x for output `o` (Mamdani).
    fn aggregated_at(&self, o: usize, firing: &[f64], x: f64) -> f64 {
        let out = &self.outputs[o].var;
        let mut acc: f64 = 0.0;
        for (r, &w) in self.rules.iter().zip(firing) {
            for &(oi, ti) in &r.consequents {
                if oi != o || w <= 0.0 {
                    continue;
                }
                let m = out.terms[ti].mf.eval(x);
                let v = match self.implication {
                    Implication::Min => m.min(w),
                    Implication::Product => m * w,
                };
                acc = match self.aggregation {
                    Aggregation::Max => acc.max(v),
                    Aggregation::Sum => acc + v,
                    Aggregation::ProbOr => acc + v - acc * v,
                };
            }
        }
        acc
    }

    fn defuzz_output(&self, o: usize, x: &[f64], firing: &[f64]) -> Option<f64> {
        let out = &self.outputs[o].var;
        let fired: Vec<(f64, usize)> = self
            .rules
            .iter()
            .zip(firing)
            .flat_map(|(r, &w)| {
                r.consequents
                    .iter()
                    .filter(move |c| c.0 == o)
                    .map(move |c| (w, c.1))
            })
            .filter(|(w, _)| *w > 0.0)
            .collect();
        if fired.is_empty() {
            return None;
        }
        let value = |ti: usize| match &out.terms[ti].mf {
            Mf::Linear { coefs } => {
                coefs.iter().zip(x).map(|(c, xi)| c * xi).sum::<f64>() + coefs.last().copied().unwrap_or(0.0)
            }
            mf => mf.peak(),
        };
        if self.kind == Kind::Sugeno || matches!(self.defuzz, Defuzz::WeightedAverage | Defuzz::WeightedSum) {
            let num: f64 = fired.iter().map(|&(w, t)| w * value(t)).sum();
            let den: f64 = fired.iter().map(|&(w, _)| w).sum();
            return match self.defuzz {
                Defuzz::WeightedSum => Some(num),
                _ => (den > 0.0).then(|| num / den),
            };
        }
        if self.exact_possible(o) {
            let shapes: Vec<Pl> = fired
                .iter()
                .map(|&(w, t)| {
                    let base = pl_on_range(
                        // cannot fire: this path is taken only after the loader checked the terms are piecewise linear.
                        &out.terms[t].mf.linear_pieces().expect("checked"),
                        out.min,
                        out.max,
                    );
                    match self.implication {
                        Implication::Min => pl_clip(&base, w),
                        Implication::Product => base.into_iter().map(|(x, y)| (x, y * w)).collect(),
                    }
                })
                .collect();
            let agg = pl_combine(&shapes, self.aggregation == Aggregation::Max);
            return pl_defuzz(&agg, self.defuzz);
        }
        let n = self.resolution.unwrap_or(DEFAULT_SAMPLES);
        sampled_defuzz(
            out.min,
            out.max,
            n,
            |xv| self.aggregated_at(o, firing, xv),
            self.defuzz,
        )
    }

    /// Evaluates the system for crisp inputs (in input order).
    pub fn evaluate(&self, x: &[f64]) -> Result<Evaluation, FuzzyError> {
        let mut warnings = Vec::new();
        let (clamped, mu) = self.fuzzify(x, &mut warnings)?;
        let firing = self.firing(&mu);
        let mut outputs = Vec::with_capacity(self.outputs.len());
        for (o, out) in self.outputs.iter().enumerate() {
            match self.defuzz_output(o, &clamped, &firing) {
                Some(v) => outputs.push(v),
                None => {
                    warnings.push(format!(
                        "no rule fired for output `{}`; using its default {}",
                        out.var.name, out.default
                    ));
                    outputs.push(out.default);
                }
            }
        }
        Ok(Evaluation { outputs, warnings })
    }

    /// Input memberships (per input, per term) and rule firing strengths for `x` (clamped).
    pub fn memberships_and_firing(&self, x: &[f64]) -> Result<(Vec<Vec<f64>>, Vec<f64>), FuzzyError> {
        let mut warnings = Vec::new();
        let (_, mu) = self.fuzzify(x, &mut warnings)?;
        let firing = self.firing(&mu);
        Ok((mu, firing))
    }

    /// Memberships, firing strengths and aggregated shapes for `x`.
    pub fn explain(&self, x: &[f64]) -> Result<Explanation, FuzzyError> {
        let (mu, firing) = self.memberships_and_firing(x)?;
        let memberships = self
            .inputs
            .iter()
            .zip(&mu)
            .map(|(v, m)| v.terms.iter().zip(m).map(|(t, &u)| (t.name.clone(), u)).collect())
            .collect();
        let aggregated = (0..self.outputs.len())
            .map(|o| {
                if self.kind == Kind::Sugeno {
                    return Vec::new();
                }
                let v = &self.outputs[o].var;
                (0..101)
                    .map(|k| {
                        let xv = v.min + (v.max - v.min) * k as f64 / 100.0;
                        (xv, self.aggregated_at(o, &firing, xv))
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
