//! Membership functions: MATLAB Fuzzy Logic Toolbox's (trimf, trapmf, gaussmf, gauss2mf, gbellmf,
//! sigmf, dsigmf, psigmf, smf, zmf, pimf), fuzzylite's (ramp, cosine, concave, spike, rectangle,
//! binary, discrete), the book's piecewise-linear `@x,μ` points, singletons, and the Sugeno / fuzzylite
//! value terms (constant, linear, function).

use super::expr::Formula;
use super::FuzzyError;

/// What a value term (linear, function) reads: the input values and the outputs' current values.
#[derive(Debug, Clone, Copy, Default)]
pub struct Ctx<'a> {
    pub inputs: &'a [f64],
    pub outputs: &'a [f64],
}

/// A membership function.
#[derive(Debug, Clone, PartialEq)]
pub enum Mf {
    /// trimf [a b c].
    Triangle { a: f64, b: f64, c: f64 },
    /// trapmf [a b c d].
    Trapezoid { a: f64, b: f64, c: f64, d: f64 },
    /// gaussmf [σ c].
    Gaussian { sigma: f64, c: f64 },
    /// gauss2mf [σ1 c1 σ2 c2].
    Gaussian2 { s1: f64, c1: f64, s2: f64, c2: f64 },
    /// gbellmf [a b c].
    Bell { a: f64, b: f64, c: f64 },
    /// sigmf [a c].
    Sigmoid { a: f64, c: f64 },
    /// smf [a b].
    S { a: f64, b: f64 },
    /// zmf [a b].
    Z { a: f64, b: f64 },
    /// pimf [a b c d].
    Pi { a: f64, b: f64, c: f64, d: f64 },
    /// Piecewise-linear through (x, μ) points with increasing x (the book's `@x,μ` form). Outside the
    /// points μ keeps the end value (so an end at 0 stays 0 and a shoulder at 1 stays 1, the book's rule).
    Points(Vec<(f64, f64)>),
    /// μ = 1 at exactly `v`, else 0; for the weighted-average defuzzifier its value is `v`.
    Singleton { v: f64 },
    /// Sugeno output: constant (zero order).
    Constant { v: f64 },
    /// Sugeno output: Σ cᵢ·xᵢ + c₀ (first order); `coefs` has one entry per input, then c₀.
    Linear { coefs: Vec<f64> },
    /// fuzzylite Ramp: 0 at `start`, 1 at `end` (either direction).
    Ramp { start: f64, end: f64 },
    /// fuzzylite Cosine: ½(1 + cos(2π(x − c)/w)) within w/2 of the centre.
    Cosine { center: f64, width: f64 },
    /// fuzzylite Concave: (e − i)/(2e − i − x) before `end` (mirrored when i > e), 1 beyond.
    Concave { inflection: f64, end: f64 },
    /// fuzzylite Spike: exp(−|10(x − c)/w|).
    Spike { center: f64, width: f64 },
    /// 1 on [start, end], else 0.
    Rectangle { start: f64, end: f64 },
    /// 1 from `start` toward `direction` (x ≥ start when direction > start, else x ≤ start).
    Binary { start: f64, direction: f64 },
    /// dsigmf: |sig(rising, left) − sig(falling, right)|.
    SigmoidDifference {
        left: f64,
        rising: f64,
        falling: f64,
        right: f64,
    },
    /// psigmf: sig(rising, left) · sig(falling, right).
    SigmoidProduct {
        left: f64,
        rising: f64,
        falling: f64,
        right: f64,
    },
    /// fuzzylite Function: a formula over `x`, the inputs and the outputs (see [`Formula`]).
    Function(Formula),
}

/// The variable slots a [`Mf::Function`] formula reads: `x`, then the inputs, then the outputs.
pub struct Slots<'a> {
    pub inputs: &'a [String],
    pub outputs: &'a [String],
}

impl Slots<'_> {
    pub fn slot(&self, name: &str) -> Option<usize> {
        if name == "x" {
            return Some(0);
        }
        if let Some(i) = self.inputs.iter().position(|n| n == name) {
            return Some(1 + i);
        }
        self.outputs
            .iter()
            .position(|n| n == name)
            .map(|o| 1 + self.inputs.len() + o)
    }
}

impl Mf {
    /// Builds from a kind name (ours or MATLAB's) and parameters.
    pub fn from_params(kind: &str, p: &[f64]) -> Result<Mf, FuzzyError> {
        if p.iter().any(|v| !v.is_finite()) {
            return Err(FuzzyError::BadTerm(format!("`{kind}` parameters must be finite")));
        }
        let mf = Mf::matlab_shape(kind, p)
            .or_else(|| Mf::fuzzylite_shape(kind, p))
            .or_else(|| Mf::points_or_value(kind, p))
            .unwrap_or_else(|| {
                Err(FuzzyError::BadTerm(format!(
                    "unknown membership function `{kind}`"
                )))
            })?;
        mf.validate()?;
        Ok(mf)
    }

    /// MATLAB's shapes, by our name or MATLAB's; None when `kind` is not one of them.
    fn matlab_shape(kind: &str, p: &[f64]) -> Option<Result<Mf, FuzzyError>> {
        Some(match kind {
            "triangle" | "trimf" => fixed::<3>(kind, p).map(|[a, b, c]| Mf::Triangle { a, b, c }),
            "trapezoid" | "trapmf" => fixed::<4>(kind, p).map(|[a, b, c, d]| Mf::Trapezoid { a, b, c, d }),
            "gaussian" | "gaussmf" => fixed::<2>(kind, p).map(|[sigma, c]| Mf::Gaussian { sigma, c }),
            "gaussian2" | "gauss2mf" => {
                fixed::<4>(kind, p).map(|[s1, c1, s2, c2]| Mf::Gaussian2 { s1, c1, s2, c2 })
            }
            "bell" | "gbellmf" => fixed::<3>(kind, p).map(|[a, b, c]| Mf::Bell { a, b, c }),
            "sigmoid" | "sigmf" => fixed::<2>(kind, p).map(|[a, c]| Mf::Sigmoid { a, c }),
            "s" | "smf" => fixed::<2>(kind, p).map(|[a, b]| Mf::S { a, b }),
            "z" | "zmf" => fixed::<2>(kind, p).map(|[a, b]| Mf::Z { a, b }),
            "pi" | "pimf" => fixed::<4>(kind, p).map(|[a, b, c, d]| Mf::Pi { a, b, c, d }),
            // MATLAB's parameter order (a1 c1 a2 c2).
            "dsigmf" => fixed::<4>(kind, p).map(|[rising, left, falling, right]| Mf::SigmoidDifference {
                left,
                rising,
                falling,
                right,
            }),
            "psigmf" => fixed::<4>(kind, p).map(|[rising, left, falling, right]| Mf::SigmoidProduct {
                left,
                rising,
                falling,
                right,
            }),
            _ => return None,
        })
    }

    /// fuzzylite's shapes, by our name or its `.fis` name; None when `kind` is not one of them.
    fn fuzzylite_shape(kind: &str, p: &[f64]) -> Option<Result<Mf, FuzzyError>> {
        Some(match kind {
            "ramp" | "rampmf" => fixed::<2>(kind, p).map(|[start, end]| Mf::Ramp { start, end }),
            "cosine" | "cosinemf" => fixed::<2>(kind, p).map(|[center, width]| Mf::Cosine { center, width }),
            "concave" | "concavemf" => {
                fixed::<2>(kind, p).map(|[inflection, end]| Mf::Concave { inflection, end })
            }
            "spike" | "spikemf" => fixed::<2>(kind, p).map(|[center, width]| Mf::Spike { center, width }),
            "rectangle" | "rectmf" => fixed::<2>(kind, p).map(|[start, end]| Mf::Rectangle { start, end }),
            "binary" | "binarymf" => {
                fixed::<2>(kind, p).map(|[start, direction]| Mf::Binary { start, direction })
            }
            "discrete" | "discretemf" => discrete(p),
            // fuzzylite's parameter order (left, rising, falling, right).
            "sigmoid_difference" | "sigmoiddifference" => {
                fixed::<4>(kind, p).map(|[left, rising, falling, right]| Mf::SigmoidDifference {
                    left,
                    rising,
                    falling,
                    right,
                })
            }
            "sigmoid_product" | "sigmoidproduct" => {
                fixed::<4>(kind, p).map(|[left, rising, falling, right]| Mf::SigmoidProduct {
                    left,
                    rising,
                    falling,
                    right,
                })
            }
            _ => return None,
        })
    }

    /// The book's points, singletons and the value terms; None when `kind` is not one of them.
    fn points_or_value(kind: &str, p: &[f64]) -> Option<Result<Mf, FuzzyError>> {
        Some(match kind {
            "points" => {
                if p.len() < 4 || !p.len().is_multiple_of(2) {
                    return Some(Err(FuzzyError::BadTerm(
                        "`points` takes x,μ pairs (at least two)".into(),
                    )));
                }
                Ok(Mf::Points(p.chunks(2).map(|c| (c[0], c[1])).collect()))
            }
            "singleton" => fixed::<1>(kind, p).map(|[v]| Mf::Singleton { v }),
            "constant" => fixed::<1>(kind, p).map(|[v]| Mf::Constant { v }),
            "linear" => Ok(Mf::Linear { coefs: p.to_vec() }),
            _ => return None,
        })
    }

    fn validate(&self) -> Result<(), FuzzyError> {
        let bad = |m: &str| Err(FuzzyError::BadTerm(m.into()));
        match *self {
            Mf::Triangle { a, b, c } if !(a <= b && b <= c) => bad("triangle needs a ≤ b ≤ c"),
            Mf::Trapezoid { a, b, c, d } | Mf::Pi { a, b, c, d } if !(a <= b && b <= c && c <= d) => {
                bad("trapezoid / pi need a ≤ b ≤ c ≤ d")
            }
            Mf::Gaussian { sigma: 0.0, .. } => bad("gaussian σ must not be 0"),
            Mf::Gaussian2 { s1, s2, .. } if s1 == 0.0 || s2 == 0.0 => bad("gaussian2 σ must not be 0"),
            Mf::Bell { a: 0.0, .. } => bad("bell a must not be 0"),
            Mf::Cosine { width, .. } | Mf::Spike { width, .. } if width <= 0.0 => bad("width must be > 0"),
            Mf::Points(ref pts) => {
                if pts.windows(2).any(|w| w[1].0 < w[0].0) {
                    return bad("points need non-decreasing x");
                }
                if pts.iter().any(|p| !(0.0..=1.0).contains(&p.1)) {
                    return bad("points need 0 ≤ μ ≤ 1");
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// Membership degree at `x` (Sugeno outputs are not memberships: 0).
    pub fn eval(&self, x: f64) -> f64 {
        match *self {
            Mf::Triangle { a, b, c } => triangle(x, a, b, c),
            Mf::Trapezoid { a, b, c, d } => trapezoid(x, a, b, c, d),
            Mf::Gaussian { sigma, c } => (-(x - c).powi(2) / (2.0 * sigma * sigma)).exp(),
            Mf::Gaussian2 { s1, c1, s2, c2 } => gaussian2(x, s1, c1, s2, c2),
            Mf::Bell { a, b, c } => 1.0 / (1.0 + ((x - c) / a).abs().powf(2.0 * b)),
            Mf::Sigmoid { a, c } => sig(x, a, c),
            Mf::S { a, b } => smf(x, a, b),
            Mf::Z { a, b } => 1.0 - smf(x, a, b),
            Mf::Pi { a, b, c, d } => smf(x, a, b) * (1.0 - smf(x, c, d)),
            Mf::Points(ref pts) => points_eval(pts, x),
            Mf::Singleton { v } => {
                if x == v {
                    1.0
                } else {
                    0.0
                }
            }
            Mf::Constant { .. } | Mf::Linear { .. } | Mf::Function(_) => 0.0,
            Mf::Ramp { start, end } => ramp(x, start, end),
            Mf::Cosine { center, width } => cosine(x, center, width),
            Mf::Concave { inflection, end } => concave(x, inflection, end),
            Mf::Spike { center, width } => (-(10.0 / width * (x - center)).abs()).exp(),
            Mf::Rectangle { start, end } => {
                if x < start || x > end {
                    0.0
                } else {
                    1.0
                }
            }
            Mf::Binary { start, direction } => {
                if (direction > start && x >= start) || (direction < start && x <= start) {
                    1.0
                } else {
                    0.0
                }
            }
            Mf::SigmoidDifference {
                left,
                rising,
                falling,
                right,
            } => (sig(x, rising, left) - sig(x, falling, right)).abs(),
            Mf::SigmoidProduct {
                left,
                rising,
                falling,
                right,
            } => sig(x, rising, left) * sig(x, falling, right),
        }
    }

    /// fuzzylite's `membership(x)`: shaped terms as [`eval`](Self::eval); a constant is its value, a
    /// linear term Σ cᵢ·inputᵢ + c₀, a function its formula (with `x` bound).
    pub fn value(&self, x: f64, ctx: &Ctx) -> f64 {
        if x.is_nan() && !matches!(self, Mf::Constant { .. } | Mf::Linear { .. } | Mf::Function(_)) {
            return f64::NAN;
        }
        match self {
            Mf::Constant { v } => *v,
            Mf::Linear { coefs } => {
                coefs.iter().zip(ctx.inputs).map(|(c, v)| c * v).sum::<f64>()
                    + coefs.last().copied().unwrap_or(0.0)
            }
            Mf::Function(f) => {
                let mut vals = [f64::NAN; 64];
                let n = 1 + ctx.inputs.len() + ctx.outputs.len();
                if n > vals.len() {
                    let mut v = Vec::with_capacity(n);
                    v.push(x);
                    v.extend_from_slice(ctx.inputs);
                    v.extend_from_slice(ctx.outputs);
                    return f.eval(&v);
                }
                vals[0] = x;
                vals[1..1 + ctx.inputs.len()].copy_from_slice(ctx.inputs);
                vals[1 + ctx.inputs.len()..n].copy_from_slice(ctx.outputs);
                f.eval(&vals[..n])
            }
            _ => self.eval(x),
        }
    }

    /// Monotonic terms (Tsukamoto consequents): ramp, sigmoid, s, z, concave.
    pub fn is_monotonic(&self) -> bool {
        matches!(
            self,
            Mf::Ramp { .. } | Mf::Sigmoid { .. } | Mf::S { .. } | Mf::Z { .. } | Mf::Concave { .. }
        )
    }

    /// Is this a value term (constant, linear, function) rather than a fuzzy set?
    pub fn is_value_term(&self) -> bool {
        matches!(self, Mf::Constant { .. } | Mf::Linear { .. } | Mf::Function(_))
    }

    /// Tsukamoto: the x at which a monotonic term reaches degree `w`, as fuzzylite 6 computes it
    /// (bug for bug: its Concave divides by the membership *at w*, its S/Z shapes pick between two
    /// candidates, one past the end, by which membership is closer to w); for other terms fuzzylite's
    /// fallback, the term's value at `w`. `height` is the term's.
    pub fn tsukamoto(&self, w: f64, min: f64, max: f64, height: f64, ctx: &Ctx) -> f64 {
        use super::ops::fl_eq;
        match *self {
            Mf::Ramp { start, end } => start + w * (end - start),
            Mf::Sigmoid { a, c } => {
                if fl_eq(w, 1.0) {
                    if a >= 0.0 {
                        max
                    } else {
                        min
                    }
                } else if fl_eq(w, 0.0) {
                    if a >= 0.0 {
                        min
                    } else {
                        max
                    }
                } else {
                    c + (1.0 / w - 1.0).ln() / -a
                }
            }
            // fuzzylite's two candidates; the one whose membership is nearer w.
            Mf::S { a: s, b: e } | Mf::Z { a: s, b: e } => {
                let d2 = (e - s) * (e - s);
                let (from_start, from_end) = if matches!(self, Mf::S { .. }) {
                    (w, 1.0 - w)
                } else {
                    (1.0 - w, w)
                };
                let a = s + (0.5 * from_start * d2).sqrt();
                let b = e + (0.5 * from_end * d2).sqrt();
                let m = |x: f64| height * self.eval(x);
                if (w - m(a)).abs() < (w - m(b)).abs() {
                    a
                } else {
                    b
                }
            }
            Mf::Concave {
                inflection: i,
                end: e,
            } => (i - e) / (height * self.eval(w)) + 2.0 * e - i,
            _ => self.value(w, ctx),
        }
    }

    /// The value this term stands for in the weighted-average (book "COG") defuzzifier: the singleton
    /// value, or the centre of the peak (plateau midpoint) for shaped terms.
    pub fn peak(&self) -> f64 {
        match *self {
            Mf::Triangle { b, .. } => b,
            Mf::Trapezoid { b, c, .. } | Mf::Pi { b, c, .. } => 0.5 * (b + c),
            Mf::Gaussian { c, .. } | Mf::Bell { c, .. } => c,
            Mf::Gaussian2 { c1, c2, .. } => 0.5 * (c1 + c2),
            Mf::Sigmoid { c, .. } => c,
            Mf::S { b, .. } => b,
            Mf::Z { a, .. } => a,
            Mf::Points(ref pts) => {
                let m = pts.iter().map(|p| p.1).fold(0.0, f64::max);
                let xs: Vec<f64> = pts.iter().filter(|p| p.1 == m).map(|p| p.0).collect();
                0.5 * (xs[0] + xs[xs.len() - 1])
            }
            Mf::Singleton { v } | Mf::Constant { v } => v,
            Mf::Linear { .. } | Mf::Function(_) => 0.0,
            Mf::Ramp { end, .. } | Mf::Concave { end, .. } => end,
            Mf::Cosine { center, .. } | Mf::Spike { center, .. } => center,
            Mf::Rectangle { start, end } => 0.5 * (start + end),
            Mf::Binary { start, direction } => {
                if direction > start {
                    direction.max(start)
                } else {
                    direction.min(start)
                }
            }
            Mf::SigmoidDifference { left, right, .. } | Mf::SigmoidProduct { left, right, .. } => {
                0.5 * (left + right)
            }
        }
    }

    /// Breakpoints when the function is piecewise linear, else None.
    pub fn linear_pieces(&self) -> Option<Vec<(f64, f64)>> {
        match *self {
            Mf::Triangle { a, b, c } => Some(vec![(a, 0.0), (b, 1.0), (c, 0.0)]),
            Mf::Trapezoid { a, b, c, d } => Some(vec![(a, 0.0), (b, 1.0), (c, 1.0), (d, 0.0)]),
            Mf::Points(ref p) => Some(p.clone()),
            Mf::Ramp { start, end } if start < end => Some(vec![(start, 0.0), (end, 1.0)]),
            Mf::Ramp { start, end } if start > end => Some(vec![(end, 1.0), (start, 0.0)]),
            _ => None,
        }
    }
}

/// The `N` parameters of a `kind` that takes exactly `N`.
fn fixed<const N: usize>(kind: &str, p: &[f64]) -> Result<[f64; N], FuzzyError> {
    <[f64; N]>::try_from(p)
        .map_err(|_| FuzzyError::BadTerm(format!("`{kind}` takes {N} parameters, got {}", p.len())))
}

/// fuzzylite's Discrete: x, μ pairs, sorted by x; a single pair is doubled.
fn discrete(p: &[f64]) -> Result<Mf, FuzzyError> {
    if p.len() < 2 || !p.len().is_multiple_of(2) {
        return Err(FuzzyError::BadTerm("`discrete` takes x, μ pairs".into()));
    }
    let mut pts: Vec<(f64, f64)> = p.chunks(2).map(|c| (c[0], c[1])).collect();
    // fuzzylite sorts the pairs by x (stable: equal x keep their order).
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    if pts.len() == 1 {
        pts.push(pts[0]);
    }
    Ok(Mf::Points(pts))
}

/// trimf: 1 at `b`, 0 outside (a, c), linear between.
fn triangle(x: f64, a: f64, b: f64, c: f64) -> f64 {
    if x == b {
        1.0
    } else if x <= a || x >= c {
        0.0
    } else if x < b {
        (x - a) / (b - a)
    } else {
        (c - x) / (c - b)
    }
}

/// trapmf: the smaller of the rising edge a–b and the falling edge c–d (a vertical edge counts 1).
fn trapezoid(x: f64, a: f64, b: f64, c: f64, d: f64) -> f64 {
    let y1 = if x >= b {
        1.0
    } else if x < a {
        0.0
    } else if a != b {
        (x - a) / (b - a)
    } else {
        1.0
    };
    let y2 = if x <= c {
        1.0
    } else if x > d {
        0.0
    } else if c != d {
        (d - x) / (d - c)
    } else {
        1.0
    };
    y1.min(y2)
}

/// gauss2mf: a Gaussian left of `c1`, another right of `c2`, 1 between.
fn gaussian2(x: f64, s1: f64, c1: f64, s2: f64, c2: f64) -> f64 {
    let l = if x < c1 {
        (-(x - c1).powi(2) / (2.0 * s1 * s1)).exp()
    } else {
        1.0
    };
    let r = if x > c2 {
        (-(x - c2).powi(2) / (2.0 * s2 * s2)).exp()
    } else {
        1.0
    };
    l * r
}

/// fuzzylite Ramp: 0 at `start`, 1 at `end` (either direction); 0 when they coincide.
fn ramp(x: f64, start: f64, end: f64) -> f64 {
    if start == end {
        0.0
    } else if start < end {
        if x <= start {
            0.0
        } else if x >= end {
            1.0
        } else {
            (x - start) / (end - start)
        }
    } else if x >= start {
        0.0
    } else if x <= end {
        1.0
    } else {
        (start - x) / (start - end)
    }
}

/// fuzzylite Cosine: ½(1 + cos(2π(x − c)/w)) within w/2 of the centre, else 0.
fn cosine(x: f64, center: f64, width: f64) -> f64 {
    if x < center - 0.5 * width || x > center + 0.5 * width {
        0.0
    } else {
        0.5 * (1.0 + (2.0 / width * std::f64::consts::PI * (x - center)).cos())
    }
}

/// fuzzylite Concave: (e − i)/(2e − i − x) before `e` (mirrored when i > e), 1 beyond.
fn concave(x: f64, i: f64, e: f64) -> f64 {
    if i <= e {
        if x < e {
            (e - i) / (2.0 * e - i - x)
        } else {
            1.0
        }
    } else if x > e {
        (i - e) / (i - 2.0 * e + x)
    } else {
        1.0
    }
}

/// MATLAB's sigmf: 1 / (1 + e^(−a(x − c))).
fn sig(x: f64, a: f64, c: f64) -> f64 {
    1.0 / (1.0 + (-a * (x - c)).exp())
}

fn smf(x: f64, a: f64, b: f64) -> f64 {
    if a >= b {
        return if x >= 0.5 * (a + b) { 1.0 } else { 0.0 };
    }
    if x <= a {
        0.0
    } else if x <= 0.5 * (a + b) {
        2.0 * ((x - a) / (b - a)).powi(2)
    } else if x <= b {
        1.0 - 2.0 * ((x - b) / (b - a)).powi(2)
    } else {
        1.0
    }
}

fn points_eval(pts: &[(f64, f64)], x: f64) -> f64 {
    let first = pts[0];
    let last = pts[pts.len() - 1];
    if x <= first.0 {
        return first.1;
    }
    if x >= last.0 {
        return last.1;
    }
    for w in pts.windows(2) {
        let ((x0, y0), (x1, y1)) = (w[0], w[1]);
        if x >= x0 && x <= x1 {
            if x1 == x0 {
                return y1;
            }
            return y0 + (y1 - y0) * (x - x0) / (x1 - x0);
        }
    }
    last.1
}

/// Parses the book's `@x,μ` list: "@50,0 @70,1 @100,0" (commas or spaces between pairs).
pub fn parse_points(s: &str) -> Result<Vec<f64>, FuzzyError> {
    let mut out = Vec::new();
    for pair in s.split('@').map(str::trim).filter(|p| !p.is_empty()) {
        let pair = pair.trim_end_matches(',').trim();
        let (x, m) = pair
            .split_once(',')
            .ok_or_else(|| FuzzyError::BadTerm(format!("`@{pair}` is not `@x,μ`")))?;
        let parse = |t: &str| {
            t.trim()
                .parse::<f64>()
                .map_err(|_| FuzzyError::BadTerm(format!("`{}` is not a number", t.trim())))
        };
        out.push(parse(x)?);
        out.push(parse(m)?);
    }
    Ok(out)
}
