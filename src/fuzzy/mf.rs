//! Membership functions with MATLAB Fuzzy Logic Toolbox semantics (trimf, trapmf, gaussmf, gauss2mf,
//! gbellmf, sigmf, smf, zmf, pimf), the book's piecewise-linear `@x,μ` points, and singletons.

use super::FuzzyError;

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
}

impl Mf {
    /// Builds from a kind name (ours or MATLAB's) and parameters.
    pub fn from_params(kind: &str, p: &[f64]) -> Result<Mf, FuzzyError> {
        let need = |n: usize| -> Result<(), FuzzyError> {
            if p.len() == n {
                Ok(())
            } else {
                Err(FuzzyError::BadTerm(format!(
                    "`{kind}` takes {n} parameters, got {}",
                    p.len()
                )))
            }
        };
        if p.iter().any(|v| !v.is_finite()) {
            return Err(FuzzyError::BadTerm(format!("`{kind}` parameters must be finite")));
        }
        let mf = match kind {
            "triangle" | "trimf" => {
                need(3)?;
                Mf::Triangle {
                    a: p[0],
                    b: p[1],
                    c: p[2],
                }
            }
            "trapezoid" | "trapmf" => {
                need(4)?;
                Mf::Trapezoid {
                    a: p[0],
                    b: p[1],
                    c: p[2],
                    d: p[3],
                }
            }
            "gaussian" | "gaussmf" => {
                need(2)?;
                Mf::Gaussian { sigma: p[0], c: p[1] }
            }
            "gaussian2" | "gauss2mf" => {
                need(4)?;
                Mf::Gaussian2 {
                    s1: p[0],
                    c1: p[1],
                    s2: p[2],
                    c2: p[3],
                }
            }
            "bell" | "gbellmf" => {
                need(3)?;
                Mf::Bell {
                    a: p[0],
                    b: p[1],
                    c: p[2],
                }
            }
            "sigmoid" | "sigmf" => {
                need(2)?;
                Mf::Sigmoid { a: p[0], c: p[1] }
            }
            "s" | "smf" => {
                need(2)?;
                Mf::S { a: p[0], b: p[1] }
            }
            "z" | "zmf" => {
                need(2)?;
                Mf::Z { a: p[0], b: p[1] }
            }
            "pi" | "pimf" => {
                need(4)?;
                Mf::Pi {
                    a: p[0],
                    b: p[1],
                    c: p[2],
                    d: p[3],
                }
            }
            "points" => {
                if p.len() < 4 || !p.len().is_multiple_of(2) {
                    return Err(FuzzyError::BadTerm(
                        "`points` takes x,μ pairs (at least two)".into(),
                    ));
                }
                Mf::Points(p.chunks(2).map(|c| (c[0], c[1])).collect())
            }
            "singleton" => {
                need(1)?;
                Mf::Singleton { v: p[0] }
            }
            "constant" => {
                need(1)?;
                Mf::Constant { v: p[0] }
            }
            "linear" => Mf::Linear { coefs: p.to_vec() },
            other => {
                return Err(FuzzyError::BadTerm(format!(
                    "unknown membership function `{other}`"
                )))
            }
        };
        mf.validate()?;
        Ok(mf)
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
            Mf::Triangle { a, b, c } => {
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
            Mf::Trapezoid { a, b, c, d } => {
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
            Mf::Gaussian { sigma, c } => (-(x - c).powi(2) / (2.0 * sigma * sigma)).exp(),
            Mf::Gaussian2 { s1, c1, s2, c2 } => {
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
            Mf::Bell { a, b, c } => 1.0 / (1.0 + ((x - c) / a).abs().powf(2.0 * b)),
            Mf::Sigmoid { a, c } => 1.0 / (1.0 + (-a * (x - c)).exp()),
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
            Mf::Constant { .. } | Mf::Linear { .. } => 0.0,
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
            Mf::Linear { .. } => 0.0,
        }
    }

    /// Breakpoints when the function is piecewise linear, else None.
    pub fn linear_pieces(&self) -> Option<Vec<(f64, f64)>> {
        match *self {
            Mf::Triangle { a, b, c } => Some(vec![(a, 0.0), (b, 1.0), (c, 0.0)]),
            Mf::Trapezoid { a, b, c, d } => Some(vec![(a, 0.0), (b, 1.0), (c, 1.0), (d, 0.0)]),
            Mf::Points(ref p) => Some(p.clone()),
            _ => None,
        }
    }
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
