//! Defuzzification: the defuzzifiers a system's outputs name, and the two ways they are computed —
//! exactly over piecewise-linear aggregated sets (MATLAB semantics, when every consequent set is
//! piecewise linear: clipped, combined by max or sum, then centroid, bisector or the maxima in closed
//! form) and on samples (MATLAB's evenly spaced points including both ends; fuzzylite's cell
//! midpoints, with its tolerant comparisons). [`super::engine`] decides which applies.

use super::ops::{fl_eq, fl_gt, fl_lt};

/// How a weighted defuzzifier reads a fired term.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightedKind {
    /// Takagi-Sugeno for value terms (constant, linear, function), else Tsukamoto (fuzzylite).
    Automatic,
    TakagiSugeno,
    Tsukamoto,
}

impl WeightedKind {
    pub fn name(self) -> &'static str {
        match self {
            WeightedKind::Automatic => "Automatic",
            WeightedKind::TakagiSugeno => "TakagiSugeno",
            WeightedKind::Tsukamoto => "Tsukamoto",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Defuzz {
    Centroid,
    Bisector,
    MeanOfMax,
    SmallestOfMax,
    LargestOfMax,
    /// Σ w·z / Σ w over the fired rules. MATLAB semantics: z = a value term's value or a shaped
    /// term's peak (the book's "COG"); fuzzylite: see [`WeightedKind`].
    WeightedAverage(WeightedKind),
    /// Σ w·z.
    WeightedSum(WeightedKind),
}

impl Defuzz {
    pub fn is_weighted(self) -> bool {
        matches!(self, Defuzz::WeightedAverage(_) | Defuzz::WeightedSum(_))
    }
}

/// fuzzylite's integral defuzzifiers: `resolution` cells, each sampled at its midpoint.
pub(super) fn fl_integral(lo: f64, hi: f64, resolution: usize, mu: impl Fn(f64) -> f64, d: Defuzz) -> f64 {
    if !(lo + hi).is_finite() {
        return f64::NAN;
    }
    let n = resolution.max(1);
    let dx = (hi - lo) / n as f64;
    match d {
        Defuzz::Bisector => {
            let (mut left, mut right) = (0usize, 0usize);
            let (mut la, mut ra) = (0.0, 0.0);
            let (mut xl, mut xr) = (lo, hi);
            for _ in 0..n {
                if !fl_gt(la, ra) {
                    xl = lo + (left as f64 + 0.5) * dx;
                    la += mu(xl);
                    left += 1;
                } else {
                    xr = hi - (right as f64 + 0.5) * dx;
                    ra += mu(xr);
                    right += 1;
                }
            }
            (la * xr + ra * xl) / (la + ra)
        }
        Defuzz::SmallestOfMax | Defuzz::LargestOfMax | Defuzz::MeanOfMax => {
            let mut ymax = -1.0;
            let (mut xs, mut xl) = (lo, hi);
            let mut plateau = false;
            for i in 0..n {
                let x = lo + (i as f64 + 0.5) * dx;
                let y = mu(x);
                match d {
                    Defuzz::SmallestOfMax => {
                        if fl_gt(y, ymax) {
                            ymax = y;
                            xs = x;
                        }
                    }
                    Defuzz::LargestOfMax => {
                        if !fl_lt(y, ymax) {
                            ymax = y;
                            xl = x;
                        }
                    }
                    _ => {
                        if fl_gt(y, ymax) {
                            ymax = y;
                            xs = x;
                            xl = x;
                            plateau = true;
                        } else if fl_eq(y, ymax) && plateau {
                            xl = x;
                        } else if fl_lt(y, ymax) {
                            plateau = false;
                        }
                    }
                }
            }
            match d {
                Defuzz::SmallestOfMax => xs,
                Defuzz::LargestOfMax => xl,
                _ => 0.5 * (xs + xl),
            }
        }
        _ => {
            let (mut area, mut moment) = (0.0, 0.0);
            for i in 0..n {
                let x = lo + (i as f64 + 0.5) * dx;
                let y = mu(x);
                moment += y * x;
                area += y;
            }
            moment / area
        }
    }
}

/// A piecewise-linear function as increasing (x, y) points.
pub(super) type Pl = Vec<(f64, f64)>;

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
pub(super) fn pl_on_range(pts: &[(f64, f64)], lo: f64, hi: f64) -> Pl {
    let base: Pl = pts.to_vec();
    let mut out: Pl = vec![(lo, pl_eval(&base, lo))];
    out.extend(base.iter().copied().filter(|p| p.0 > lo && p.0 < hi));
    out.push((hi, pl_eval(&base, hi)));
    out
}

pub(super) fn pl_clip(f: &Pl, level: f64) -> Pl {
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
pub(super) fn pl_combine(fs: &[Pl], max: bool) -> Pl {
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
pub(super) fn pl_defuzz(f: &Pl, d: Defuzz) -> Option<f64> {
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
        Defuzz::WeightedAverage(_) | Defuzz::WeightedSum(_) => None,
    }
}

/// MATLAB-style sampled defuzzification on `n` points over [lo, hi].
pub(super) fn sampled_defuzz(lo: f64, hi: f64, n: usize, mu: impl Fn(f64) -> f64, d: Defuzz) -> Option<f64> {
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
        Defuzz::WeightedAverage(_) | Defuzz::WeightedSum(_) => None,
    }
}
