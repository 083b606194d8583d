//! Fuzzy operators: t-norms (AND, implication), s-norms (OR, aggregation), hedges and rule
//! activation methods, under the names fuzzylite, MATLAB and IEC 61131-7 (FCL) use for them.

/// A t-norm: conjunction and implication.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TNorm {
    Minimum,
    AlgebraicProduct,
    BoundedDifference,
    DrasticProduct,
    EinsteinProduct,
    HamacherProduct,
    NilpotentMinimum,
}

/// An s-norm: disjunction and aggregation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SNorm {
    Maximum,
    AlgebraicSum,
    BoundedSum,
    DrasticSum,
    EinsteinSum,
    HamacherSum,
    NilpotentMaximum,
    NormalizedSum,
    /// a + b (MATLAB's `sum` aggregation).
    UnboundedSum,
}

/// fuzzylite's tolerance for comparing membership degrees (`fl::fuzzylite::macheps`).
pub const FL_EPS: f64 = 1e-6;

/// a == b within [`FL_EPS`] (fuzzylite `Op::isEq`).
pub fn fl_eq(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() < FL_EPS || (a.is_nan() && b.is_nan())
}
/// a > b beyond [`FL_EPS`] (fuzzylite `Op::isGt`).
pub fn fl_gt(a: f64, b: f64) -> bool {
    !fl_eq(a, b) && a > b
}
/// a < b beyond [`FL_EPS`] (fuzzylite `Op::isLt`).
pub fn fl_lt(a: f64, b: f64) -> bool {
    !fl_eq(a, b) && a < b
}

/// The operator any of whose names is `name` (case-insensitive).
fn by_name<T: Copy>(all: &[T], name: &str, names: impl Fn(T) -> [&'static str; 4]) -> Option<T> {
    let n = name.trim();
    all.iter()
        .copied()
        .find(|&t| names(t).iter().any(|s| s.eq_ignore_ascii_case(n)))
}

impl TNorm {
    pub const ALL: [TNorm; 7] = [
        TNorm::Minimum,
        TNorm::AlgebraicProduct,
        TNorm::BoundedDifference,
        TNorm::DrasticProduct,
        TNorm::EinsteinProduct,
        TNorm::HamacherProduct,
        TNorm::NilpotentMinimum,
    ];

    pub fn compute(self, a: f64, b: f64) -> f64 {
        match self {
            TNorm::Minimum => a.min(b),
            TNorm::AlgebraicProduct => a * b,
            TNorm::BoundedDifference => (a + b - 1.0).max(0.0),
            TNorm::DrasticProduct => {
                if fl_eq(a.max(b), 1.0) {
                    a.min(b)
                } else {
                    0.0
                }
            }
            TNorm::EinsteinProduct => (a * b) / (2.0 - (a + b - a * b)),
            TNorm::HamacherProduct => {
                if a + b != 0.0 {
                    (a * b) / (a + b - a * b)
                } else {
                    0.0
                }
            }
            TNorm::NilpotentMinimum => {
                if fl_gt(a + b, 1.0) {
                    a.min(b)
                } else {
                    0.0
                }
            }
        }
    }

    /// fuzzylite's class name (FLL).
    pub fn fll_name(self) -> &'static str {
        match self {
            TNorm::Minimum => "Minimum",
            TNorm::AlgebraicProduct => "AlgebraicProduct",
            TNorm::BoundedDifference => "BoundedDifference",
            TNorm::DrasticProduct => "DrasticProduct",
            TNorm::EinsteinProduct => "EinsteinProduct",
            TNorm::HamacherProduct => "HamacherProduct",
            TNorm::NilpotentMinimum => "NilpotentMinimum",
        }
    }

    /// MATLAB / fuzzylite `.fis` name.
    pub fn fis_name(self) -> &'static str {
        match self {
            TNorm::Minimum => "min",
            TNorm::AlgebraicProduct => "prod",
            TNorm::BoundedDifference => "bounded_difference",
            TNorm::DrasticProduct => "drastic_product",
            TNorm::EinsteinProduct => "einstein_product",
            TNorm::HamacherProduct => "hamacher_product",
            TNorm::NilpotentMinimum => "nilpotent_minimum",
        }
    }

    /// IEC 61131-7 name (fuzzylite's extensions beyond MIN / PROD / BDIF).
    pub fn fcl_name(self) -> &'static str {
        match self {
            TNorm::Minimum => "MIN",
            TNorm::AlgebraicProduct => "PROD",
            TNorm::BoundedDifference => "BDIF",
            TNorm::DrasticProduct => "DPROD",
            TNorm::EinsteinProduct => "EPROD",
            TNorm::HamacherProduct => "HPROD",
            TNorm::NilpotentMinimum => "NMIN",
        }
    }

    /// Our TOML name.
    pub fn toml_name(self) -> &'static str {
        match self {
            TNorm::Minimum => "min",
            TNorm::AlgebraicProduct => "product",
            TNorm::BoundedDifference => "bounded_difference",
            TNorm::DrasticProduct => "drastic_product",
            TNorm::EinsteinProduct => "einstein_product",
            TNorm::HamacherProduct => "hamacher_product",
            TNorm::NilpotentMinimum => "nilpotent_minimum",
        }
    }

    /// Any of the names above (case-insensitive), plus `prod`/`product`.
    pub fn parse(name: &str) -> Option<TNorm> {
        if name.trim().eq_ignore_ascii_case("product") {
            return Some(TNorm::AlgebraicProduct);
        }
        by_name(&TNorm::ALL, name, |t| {
            [t.fll_name(), t.fis_name(), t.fcl_name(), t.toml_name()]
        })
    }
}

impl SNorm {
    pub const ALL: [SNorm; 9] = [
        SNorm::Maximum,
        SNorm::AlgebraicSum,
        SNorm::BoundedSum,
        SNorm::DrasticSum,
        SNorm::EinsteinSum,
        SNorm::HamacherSum,
        SNorm::NilpotentMaximum,
        SNorm::NormalizedSum,
        SNorm::UnboundedSum,
    ];

    pub fn compute(self, a: f64, b: f64) -> f64 {
        match self {
            SNorm::Maximum => a.max(b),
            SNorm::AlgebraicSum => a + b - a * b,
            SNorm::BoundedSum => (a + b).min(1.0),
            SNorm::DrasticSum => {
                if fl_eq(a.min(b), 0.0) {
                    a.max(b)
                } else {
                    1.0
                }
            }
            SNorm::EinsteinSum => (a + b) / (1.0 + a * b),
            SNorm::HamacherSum => {
                if a * b != 1.0 {
                    (a + b - 2.0 * a * b) / (1.0 - a * b)
                } else {
                    1.0
                }
            }
            SNorm::NilpotentMaximum => {
                if fl_lt(a + b, 1.0) {
                    a.max(b)
                } else {
                    1.0
                }
            }
            SNorm::NormalizedSum => (a + b) / (a + b).max(1.0),
            SNorm::UnboundedSum => a + b,
        }
    }

    pub fn fll_name(self) -> &'static str {
        match self {
            SNorm::Maximum => "Maximum",
            SNorm::AlgebraicSum => "AlgebraicSum",
            SNorm::BoundedSum => "BoundedSum",
            SNorm::DrasticSum => "DrasticSum",
            SNorm::EinsteinSum => "EinsteinSum",
            SNorm::HamacherSum => "HamacherSum",
            SNorm::NilpotentMaximum => "NilpotentMaximum",
            SNorm::NormalizedSum => "NormalizedSum",
            SNorm::UnboundedSum => "UnboundedSum",
        }
    }

    /// `.fis` name: MATLAB's `max`, `probor`, `sum`; fuzzylite's for the rest.
    pub fn fis_name(self) -> &'static str {
        match self {
            SNorm::Maximum => "max",
            SNorm::AlgebraicSum => "probor",
            SNorm::BoundedSum => "bounded_sum",
            SNorm::DrasticSum => "drastic_sum",
            SNorm::EinsteinSum => "einstein_sum",
            SNorm::HamacherSum => "hamacher_sum",
            SNorm::NilpotentMaximum => "nilpotent_maximum",
            SNorm::NormalizedSum => "normalized_sum",
            SNorm::UnboundedSum => "sum",
        }
    }

    pub fn fcl_name(self) -> &'static str {
        match self {
            SNorm::Maximum => "MAX",
            SNorm::AlgebraicSum => "ASUM",
            SNorm::BoundedSum => "BSUM",
            SNorm::DrasticSum => "DSUM",
            SNorm::EinsteinSum => "ESUM",
            SNorm::HamacherSum => "HSUM",
            SNorm::NilpotentMaximum => "NMAX",
            SNorm::NormalizedSum => "NSUM",
            // fuzzylite 6's FCL has no short name for it; it reads the class name.
            SNorm::UnboundedSum => "UnboundedSum",
        }
    }

    pub fn toml_name(self) -> &'static str {
        match self {
            SNorm::Maximum => "max",
            SNorm::AlgebraicSum => "probor",
            SNorm::BoundedSum => "bounded_sum",
            SNorm::DrasticSum => "drastic_sum",
            SNorm::EinsteinSum => "einstein_sum",
            SNorm::HamacherSum => "hamacher_sum",
            SNorm::NilpotentMaximum => "nilpotent_maximum",
            SNorm::NormalizedSum => "normalized_sum",
            SNorm::UnboundedSum => "sum",
        }
    }

    pub fn parse(name: &str) -> Option<SNorm> {
        if name.trim().eq_ignore_ascii_case("algebraic_sum") {
            return Some(SNorm::AlgebraicSum);
        }
        by_name(&SNorm::ALL, name, |t| {
            [t.fll_name(), t.fis_name(), t.fcl_name(), t.toml_name()]
        })
    }
}

/// A linguistic hedge (`very`, `somewhat`, …, `not` and `any`), as fuzzylite defines them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hedge {
    Not,
    Very,
    Somewhat,
    Extremely,
    Seldom,
    Any,
}

impl Hedge {
    pub fn apply(self, x: f64) -> f64 {
        match self {
            Hedge::Not => 1.0 - x,
            Hedge::Very => x * x,
            Hedge::Somewhat => x.sqrt(),
            Hedge::Extremely => {
                if x <= 0.5 {
                    2.0 * x * x
                } else {
                    1.0 - 2.0 * (1.0 - x) * (1.0 - x)
                }
            }
            Hedge::Seldom => {
                if x <= 0.5 {
                    (0.5 * x).sqrt()
                } else {
                    1.0 - (0.5 * (1.0 - x)).sqrt()
                }
            }
            Hedge::Any => 1.0,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Hedge::Not => "not",
            Hedge::Very => "very",
            Hedge::Somewhat => "somewhat",
            Hedge::Extremely => "extremely",
            Hedge::Seldom => "seldom",
            Hedge::Any => "any",
        }
    }

    pub fn parse(word: &str) -> Option<Hedge> {
        [
            Hedge::Not,
            Hedge::Very,
            Hedge::Somewhat,
            Hedge::Extremely,
            Hedge::Seldom,
            Hedge::Any,
        ]
        .into_iter()
        .find(|h| h.name().eq_ignore_ascii_case(word))
    }
}

/// The comparison of a `Threshold` activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Comparison {
    Lt,
    Le,
    Eq,
    Ne,
    Ge,
    Gt,
}

impl Comparison {
    pub fn symbol(self) -> &'static str {
        match self {
            Comparison::Lt => "<",
            Comparison::Le => "<=",
            Comparison::Eq => "==",
            Comparison::Ne => "!=",
            Comparison::Ge => ">=",
            Comparison::Gt => ">",
        }
    }
    pub fn parse(s: &str) -> Option<Comparison> {
        [
            Comparison::Lt,
            Comparison::Le,
            Comparison::Eq,
            Comparison::Ne,
            Comparison::Ge,
            Comparison::Gt,
        ]
        .into_iter()
        .find(|c| c.symbol() == s)
    }
    pub fn holds(self, a: f64, b: f64) -> bool {
        match self {
            Comparison::Lt => fl_lt(a, b),
            Comparison::Le => !fl_gt(a, b),
            Comparison::Eq => fl_eq(a, b),
            Comparison::Ne => !fl_eq(a, b),
            Comparison::Ge => !fl_lt(a, b),
            Comparison::Gt => fl_gt(a, b),
        }
    }
}

/// Which rules of a block are triggered (fuzzylite's activation methods).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Activation {
    /// Every rule with a degree above zero, in order.
    General,
    /// The first `rules` rules (in order) whose degree is above zero and at least `threshold`.
    First { rules: usize, threshold: f64 },
    /// The last `rules` rules likewise.
    Last { rules: usize, threshold: f64 },
    /// The `rules` rules of highest degree (above zero); ties keep rule order.
    Highest { rules: usize },
    /// The `rules` rules of lowest degree above zero; ties keep rule order.
    Lowest { rules: usize },
    /// Every rule, its degree divided by the block's sum of degrees.
    Proportional,
    /// The rules whose degree compares true against `value`.
    Threshold { comparison: Comparison, value: f64 },
}

impl Activation {
    /// FLL text: `General`, `First 1 0.000`, `Threshold >= 0.500`, ….
    pub fn fll_text(&self) -> String {
        match *self {
            Activation::General => "General".into(),
            Activation::First { rules, threshold } => format!("First {rules} {threshold}"),
            Activation::Last { rules, threshold } => format!("Last {rules} {threshold}"),
            Activation::Highest { rules } => format!("Highest {rules}"),
            Activation::Lowest { rules } => format!("Lowest {rules}"),
            Activation::Proportional => "Proportional".into(),
            Activation::Threshold { comparison, value } => {
                format!("Threshold {} {value}", comparison.symbol())
            }
        }
    }

    /// Parses the FLL form (name, then optional parameters).
    pub fn parse(text: &str) -> Result<Activation, String> {
        let mut it = text.split_whitespace();
        let name = it.next().unwrap_or("General");
        let rest: Vec<&str> = it.collect();
        let num = |i: usize, default: f64| -> Result<f64, String> {
            match rest.get(i) {
                None => Ok(default),
                Some(t) => t
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| format!("activation `{text}`: `{t}` is not a number")),
            }
        };
        let count = |i: usize| -> Result<usize, String> {
            let v = num(i, 1.0)?;
            if v >= 0.0 && v.fract() == 0.0 && v <= 1e6 {
                Ok(v as usize)
            } else {
                Err(format!(
                    "activation `{text}`: the rule count must be a whole number ≥ 0"
                ))
            }
        };
        Ok(match name.to_ascii_lowercase().as_str() {
            "general" | "none" => Activation::General,
            "first" => Activation::First {
                rules: count(0)?,
                threshold: num(1, 0.0)?,
            },
            "last" => Activation::Last {
                rules: count(0)?,
                threshold: num(1, 0.0)?,
            },
            "highest" => Activation::Highest { rules: count(0)? },
            "lowest" => Activation::Lowest { rules: count(0)? },
            "proportional" => Activation::Proportional,
            "threshold" => {
                let (comparison, value) = match rest.first().and_then(|c| Comparison::parse(c)) {
                    Some(c) => (c, num(1, 0.0)?),
                    None => (Comparison::Ge, num(0, 0.0)?),
                };
                Activation::Threshold { comparison, value }
            }
            other => {
                return Err(format!(
                    "activation `{other}` is not General, First, Last, Highest, Lowest, Proportional or Threshold"
                ))
            }
        })
    }
}
