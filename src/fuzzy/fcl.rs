//! IEC 61131-7 Fuzzy Control Language (`.fcl`), as PLC tools and fuzzylite write it.
//!
//! ```text
//! FUNCTION_BLOCK name
//! VAR_INPUT x : REAL; END_VAR          VAR_OUTPUT y : REAL; END_VAR
//! FUZZIFY x  RANGE := (0 .. 10);  TERM low := (0, 1) (5, 0);  TERM mid := Triangle 2 5 8;  END_FUZZIFY
//! DEFUZZIFY y  TERM t := 5.0;  METHOD : CoG | CoGS | CoA | LM | RM | MM;  ACCU : MAX | BSUM | NSUM | …;
//!              DEFAULT := 0 [| NC];  RANGE := (0 .. 30);  LOCK : RANGE;  END_DEFUZZIFY
//! RULEBLOCK rb  AND : MIN | PROD | BDIF | …;  OR : MAX | ASUM | BSUM | …;  ACT : MIN | PROD;  ACCU : MAX;
//!               RULE 1 : IF x IS low THEN y IS t WITH 0.5;  END_RULEBLOCK
//! END_FUNCTION_BLOCK
//! ```
//! Terms are the standard's points `(x, μ)` and singletons, or fuzzylite's named shapes; keywords
//! are case-insensitive; `(* … *)` and `//` are comments. A variable without `RANGE` spans its terms'
//! points; `ACCU` in a rule block applies to the outputs its rules conclude on (the standard's place),
//! in `DEFUZZIFY` to that output (fuzzylite's). `NC` (no change) keeps the previous value.
//!
//! Semantics are fuzzylite's (resolution 100 for CoG) unless a pragma says otherwise. The standard
//! has no word for them, so this project writes its settings as line comments FCL tools skip
//! (fuzzylite accepts `//` lines, not `(* *)` inside blocks nor `{ }` pragmas) —
//! `// workcell: semantics = matlab` after `FUNCTION_BLOCK`, `// workcell: resolution = 200` (or
//! `exact`) in a `DEFUZZIFY`, `// workcell: lock = range` in a `FUZZIFY` (fuzzylite's FCL has `LOCK`
//! for outputs only), `// workcell: activation = Highest 2` in a `RULEBLOCK` — and reads them back
//! (also as `(* workcell: … *)` or an IEC 61131-3 pragma `{ workcell: … }`), so an exported
//! controller loads here with the same outputs and still loads in fuzzylite. Other pragmas are ignored.

use super::build::{
    opt_snorm, opt_tnorm, parse_defuzz, Draft, DraftBlock, DraftOutput, DraftTerm, DraftVar, TermSrc,
};
use super::engine::{Defuzz, Semantics};
use super::fll::{number, term_from_words};
use super::mf::Mf;
use super::ops::{Activation, SNorm};
use super::FuzzyError;

/// The block a statement is in.
#[derive(Debug, Clone, Copy)]
enum Block {
    Top,
    /// `VAR_INPUT` or `VAR_OUTPUT`.
    Vars,
    /// `FUZZIFY` of input `i`.
    Fuzzify(usize),
    /// `DEFUZZIFY` of output `o`.
    Defuzzify(usize),
    /// `RULEBLOCK` `b`.
    Rules(usize),
}

/// Removes `(* … *)` and `//` comments; keeps `{ … }` pragmas, and comments that are this
/// project's settings (`// workcell: …`, `(* workcell: … *)`), as statements of their own.
fn strip_comments(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while !rest.is_empty() {
        if let Some(r) = rest.strip_prefix("(*") {
            let end = r.find("*)").unwrap_or(r.len());
            let body = r[..end].trim();
            if body.starts_with("workcell:") {
                out.push_str("\n{");
                out.push_str(&body.replace('\n', " "));
                out.push_str("}\n");
            }
            rest = r.get(end + 2..).unwrap_or("");
        } else if let Some(r) = rest.strip_prefix("//") {
            let end = r.find('\n').unwrap_or(r.len());
            let body = r[..end].trim();
            if body.starts_with("workcell:") {
                out.push_str("\n{");
                out.push_str(body);
                out.push_str("}\n");
            }
            rest = &r[end..];
        } else if let Some(r) = rest.strip_prefix('{') {
            let end = r.find('}').unwrap_or(r.len());
            out.push_str("\n{");
            out.push_str(&r[..end].replace('\n', " "));
            out.push_str("}\n");
            rest = r.get(end + 1..).unwrap_or("");
        } else {
            // cannot fire: `rest` is not empty.
            let c = rest.chars().next().expect("non-empty");
            out.push(c);
            rest = &rest[c.len_utf8()..];
        }
    }
    out
}

fn points(spec: &str) -> Result<Vec<f64>, String> {
    let mut out = Vec::new();
    for group in spec.split('(').map(str::trim).filter(|g| !g.is_empty()) {
        let inner = group
            .strip_suffix(')')
            .ok_or_else(|| format!("`({group}` is not `(x, μ)`"))?;
        let nums: Vec<f64> = inner
            .split([',', ' '])
            .filter(|t| !t.trim().is_empty())
            .map(|t| number(t.trim()))
            .collect::<Result<_, _>>()?;
        if nums.len() != 2 {
            return Err(format!("`({inner})` is not `(x, μ)`"));
        }
        out.extend(nums);
    }
    Ok(out)
}

fn term(name: &str, spec: &str) -> Result<DraftTerm, String> {
    let spec = spec.trim();
    if spec.starts_with('(') {
        let p = points(spec).map_err(|e| format!("term `{name}`: {e}"))?;
        let mf = Mf::from_params("discrete", &p).map_err(|e| format!("term `{name}`: {e}"))?;
        return Ok(DraftTerm {
            name: name.to_string(),
            src: TermSrc::Mf(mf),
            height: 1.0,
        });
    }
    if let Ok(v) = number(spec) {
        if !v.is_finite() {
            return Err(format!("term `{name}`: a singleton must be finite"));
        }
        return Ok(DraftTerm {
            name: name.to_string(),
            src: TermSrc::Mf(Mf::Constant { v }),
            height: 1.0,
        });
    }
    term_from_words(&format!("{name} {spec}"))
}

/// `(a .. b)`.
fn range(v: &str) -> Result<(f64, f64), String> {
    let inner = v.trim().trim_start_matches('(').trim_end_matches(')');
    let (a, b) = inner
        .split_once("..")
        .ok_or_else(|| format!("range `{v}` is not `(min .. max)`"))?;
    Ok((number(a.trim())?, number(b.trim())?))
}

/// `KEY : value` or `KEY := value` → (KEY upper-cased, value).
fn key_value(s: &str) -> Option<(String, &str)> {
    let (k, v) = s.split_once(':')?;
    let v = v.strip_prefix('=').unwrap_or(v);
    Some((k.trim().to_ascii_uppercase(), v.trim()))
}

/// A `{ workcell: key = value }` pragma → (key, value); other pragmas → None (ignored).
fn pragma(s: &str) -> Option<(String, String)> {
    let inner = s.strip_prefix('{')?.strip_suffix('}')?.trim();
    let body = inner.strip_prefix("workcell:")?.trim();
    let (k, v) = body.split_once('=')?;
    Some((k.trim().to_ascii_lowercase(), v.trim().to_string()))
}

/// Parses `.fcl` text; `file` names the source in errors.
pub fn parse_fcl(text: &str, file: &str) -> Result<super::System, FuzzyError> {
    let text = strip_comments(text);
    let mut reader = Reader::new();
    for (ln, raw_line) in text.lines().enumerate() {
        reader.line(raw_line).map_err(|message| FuzzyError::File {
            file: file.into(),
            message: format!("line {}: {message}", ln + 1),
        })?;
    }
    reader.finish().map_err(|message| FuzzyError::File {
        file: file.into(),
        message,
    })
}

/// What [`parse_fcl`] has read so far.
struct Reader {
    name: String,
    semantics: Semantics,
    /// The `VAR_INPUT` / `VAR_OUTPUT` names, each with whether it is an output.
    declared: Vec<(String, bool)>,
    /// In `VAR_OUTPUT` (else `VAR_INPUT`).
    var_output: bool,
    inputs: Vec<DraftVar>,
    outputs: Vec<DraftOutput>,
    /// Per output: its `DEFUZZIFY` gave `ACCU` (a rule block's `ACCU` then leaves it alone).
    accu_set: Vec<bool>,
    /// The rule blocks, each with its `ACCU`.
    blocks: Vec<(DraftBlock, Option<SNorm>)>,
    block: Block,
    /// Per output: its `resolution` pragma (`Some(None)`: exact).
    resolution_pragma: Vec<Option<Option<usize>>>,
}

impl Reader {
    /// Nothing read yet.
    fn new() -> Reader {
        Reader {
            name: String::new(),
            semantics: Semantics::Fuzzylite,
            declared: Vec::new(),
            var_output: false,
            inputs: Vec::new(),
            outputs: Vec::new(),
            accu_set: Vec::new(),
            blocks: Vec::new(),
            block: Block::Top,
            resolution_pragma: Vec::new(),
        }
    }

    /// One line of comment-free text: a pragma, or statements separated by `;`.
    fn line(&mut self, raw_line: &str) -> Result<(), String> {
        let line = raw_line.trim();
        if line.is_empty() {
            return Ok(());
        }
        let statements: Vec<&str> = if line.starts_with('{') {
            vec![line]
        } else {
            line.split(';').map(str::trim).filter(|s| !s.is_empty()).collect()
        };
        for st in statements {
            self.statement(st)?;
        }
        Ok(())
    }

    /// One statement, read in the block it is in.
    fn statement(&mut self, st: &str) -> Result<(), String> {
        let mut words = st.split_whitespace();
        let first = words.next().unwrap_or("").to_ascii_uppercase();
        let rest_name = words.next().unwrap_or("").to_string();
        if st.starts_with('{') {
            return self.pragma_statement(st);
        }
        if self.block_keyword(&first, rest_name)? {
            return Ok(());
        }
        match self.block {
            Block::Top => Err(format!("unexpected `{st}`")),
            Block::Vars => self.declare(st),
            Block::Fuzzify(i) => self.fuzzify_statement(i, &first, st),
            Block::Defuzzify(o) => self.defuzzify_statement(o, &first, st),
            Block::Rules(b) => self.rule_block_statement(b, &first, st),
        }
    }

    /// A `{ workcell: key = value }` pragma, in the block it applies to; other pragmas are ignored.
    fn pragma_statement(&mut self, st: &str) -> Result<(), String> {
        let Some((k, v)) = pragma(st) else {
            return Ok(());
        };
        match (k.as_str(), self.block) {
            ("semantics", _) => self.semantics = super::parse_semantics(&v)?,
            ("resolution", Block::Defuzzify(o)) => {
                self.resolution_pragma[o] = Some(if v.eq_ignore_ascii_case("exact") {
                    None
                } else {
                    Some(
                        v.parse::<usize>()
                            .map_err(|_| format!("resolution `{v}` is not a whole number"))?,
                    )
                });
            }
            ("activation", Block::Rules(b)) => self.blocks[b].0.activation = Activation::parse(&v)?,
            ("lock", Block::Fuzzify(i)) if v.eq_ignore_ascii_case("range") => {
                self.inputs[i].lock_range = true
            }
            (k, _) => return Err(format!("unknown or misplaced workcell pragma `{k}`")),
        }
        Ok(())
    }

    /// A keyword that opens or closes a block (`first`, upper-cased, and the word after it); false
    /// when `first` is none.
    fn block_keyword(&mut self, first: &str, rest_name: String) -> Result<bool, String> {
        match first {
            "FUNCTION_BLOCK" => self.name = rest_name,
            "END_FUNCTION_BLOCK" => {}
            "VAR_INPUT" | "VAR_OUTPUT" => {
                self.var_output = first == "VAR_OUTPUT";
                self.block = Block::Vars;
            }
            "END_VAR" | "END_FUZZIFY" | "END_DEFUZZIFY" | "END_RULEBLOCK" => self.block = Block::Top,
            "FUZZIFY" | "DEFUZZIFY" => self.open_variable(first, rest_name)?,
            "RULEBLOCK" => self.open_rule_block(rest_name),
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// `FUZZIFY name` or `DEFUZZIFY name` (`first`): a declared variable's terms and settings follow.
    fn open_variable(&mut self, first: &str, name: String) -> Result<(), String> {
        let out = first == "DEFUZZIFY";
        if name.is_empty() {
            return Err(format!("{first} needs a variable name"));
        }
        if !self.declared.iter().any(|(n, o)| *n == name && *o == out) {
            return Err(format!(
                "`{name}` is not declared in {}",
                if out { "VAR_OUTPUT" } else { "VAR_INPUT" }
            ));
        }
        let var = DraftVar {
            name,
            min: f64::NAN,
            max: f64::NAN,
            lock_range: false,
            terms: Vec::new(),
        };
        if out {
            self.outputs.push(DraftOutput {
                var,
                default: Some(f64::NAN),
                aggregation: None,
                defuzz: Defuzz::Centroid,
                resolution: None,
                lock_previous: false,
            });
            self.accu_set.push(false);
            self.resolution_pragma.push(None);
            self.block = Block::Defuzzify(self.outputs.len() - 1);
        } else {
            self.inputs.push(var);
            self.block = Block::Fuzzify(self.inputs.len() - 1);
        }
        Ok(())
    }

    /// `RULEBLOCK name`: its operators and rules follow.
    fn open_rule_block(&mut self, name: String) {
        self.blocks.push((
            DraftBlock {
                name,
                conjunction: None,
                disjunction: None,
                implication: None,
                activation: Activation::General,
                rules: Vec::new(),
            },
            None,
        ));
        self.block = Block::Rules(self.blocks.len() - 1);
    }

    /// `name : REAL` in `VAR_INPUT` / `VAR_OUTPUT`.
    fn declare(&mut self, st: &str) -> Result<(), String> {
        let (n, ty) = st
            .split_once(':')
            .ok_or_else(|| format!("expected `name : REAL`, found `{st}`"))?;
        if !ty.trim().eq_ignore_ascii_case("REAL") {
            return Err(format!(
                "variable `{}` has type `{}`, not REAL",
                n.trim(),
                ty.trim()
            ));
        }
        self.declared.push((n.trim().to_string(), self.var_output));
        Ok(())
    }

    /// A statement of input `i`'s `FUZZIFY` (`first`: its first word, upper-cased).
    fn fuzzify_statement(&mut self, i: usize, first: &str, st: &str) -> Result<(), String> {
        let var = &mut self.inputs[i];
        if first == "TERM" {
            var.terms.push(term_statement(st)?);
            return Ok(());
        }
        let (k, v) = key_value(st).ok_or_else(|| format!("unexpected `{st}`"))?;
        match k.as_str() {
            "RANGE" => (var.min, var.max) = range(v)?,
            "LOCK" => {
                let (lock_range, _) = lock_words(v, false)?;
                var.lock_range |= lock_range;
            }
            _ => return Err(format!("unexpected `{st}` in FUZZIFY")),
        }
        Ok(())
    }

    /// A statement of output `o`'s `DEFUZZIFY` (`first`: its first word, upper-cased).
    fn defuzzify_statement(&mut self, o: usize, first: &str, st: &str) -> Result<(), String> {
        let out = &mut self.outputs[o];
        if first == "TERM" {
            out.var.terms.push(term_statement(st)?);
            return Ok(());
        }
        let (k, v) = key_value(st).ok_or_else(|| format!("unexpected `{st}`"))?;
        match k.as_str() {
            "RANGE" => (out.var.min, out.var.max) = range(v)?,
            "LOCK" => {
                let (lock_range, lock_previous) = lock_words(v, true)?;
                out.var.lock_range |= lock_range;
                out.lock_previous |= lock_previous;
            }
            "METHOD" => (out.defuzz, out.resolution) = parse_defuzz(v)?,
            "ACCU" => {
                out.aggregation = opt_snorm(v, "ACCU")?;
                self.accu_set[o] = true;
            }
            "DEFAULT" => {
                for w in v.split('|').map(str::trim) {
                    if w.eq_ignore_ascii_case("NC") {
                        out.lock_previous = true;
                    } else {
                        out.default = Some(number(w)?);
                    }
                }
            }
            _ => return Err(format!("unexpected `{st}` in DEFUZZIFY")),
        }
        Ok(())
    }

    /// A statement of rule block `b` (`first`: its first word, upper-cased).
    fn rule_block_statement(&mut self, b: usize, first: &str, st: &str) -> Result<(), String> {
        let blk = &mut self.blocks[b];
        if first == "RULE" {
            let (_, text) = st
                .split_once(':')
                .ok_or_else(|| format!("expected `RULE n : …`, found `{st}`"))?;
            blk.0.rules.push(text.trim().to_string());
            return Ok(());
        }
        let (k, v) = key_value(st).ok_or_else(|| format!("unexpected `{st}`"))?;
        match k.as_str() {
            "AND" => blk.0.conjunction = opt_tnorm(v, "AND")?,
            "OR" => blk.0.disjunction = opt_snorm(v, "OR")?,
            "ACT" => blk.0.implication = opt_tnorm(v, "ACT")?,
            "ACCU" => blk.1 = opt_snorm(v, "ACCU")?,
            _ => return Err(format!("unexpected `{st}` in RULEBLOCK")),
        }
        Ok(())
    }

    /// The text is read: checks that every declared variable has its block, fills in what the
    /// file left to defaults and pragmas, and builds the system.
    fn finish(mut self) -> Result<super::System, String> {
        self.check_declared()?;
        // A variable without RANGE spans its terms' points.
        for v in self
            .inputs
            .iter_mut()
            .chain(self.outputs.iter_mut().map(|o| &mut o.var))
        {
            if v.min.is_nan() && v.max.is_nan() {
                (v.min, v.max) = terms_span(v);
            }
        }
        self.apply_block_accu();
        for (o, r) in self.outputs.iter_mut().zip(self.resolution_pragma) {
            if let Some(r) = r {
                o.resolution = r;
            }
        }
        let notes = Vec::new();
        super::build::build(Draft {
            name: self.name,
            notes,
            semantics: self.semantics,
            inputs: self.inputs,
            outputs: self.outputs,
            blocks: self.blocks.into_iter().map(|(b, _)| b).collect(),
        })
    }

    /// Every declared variable needs its FUZZIFY / DEFUZZIFY.
    fn check_declared(&self) -> Result<(), String> {
        for (n, out) in &self.declared {
            let found = if *out {
                self.outputs.iter().any(|o| o.var.name == *n)
            } else {
                self.inputs.iter().any(|v| v.name == *n)
            };
            if !found {
                return Err(format!(
                    "`{n}` is declared but has no {}",
                    if *out { "DEFUZZIFY" } else { "FUZZIFY" }
                ));
            }
        }
        Ok(())
    }

    /// The standard's ACCU in a rule block: for the outputs its rules conclude on (unless their
    /// DEFUZZIFY gives one).
    fn apply_block_accu(&mut self) {
        let names: Vec<String> = self.outputs.iter().map(|o| o.var.name.clone()).collect();
        for (b, accu) in &self.blocks {
            let Some(a) = accu else { continue };
            for (o, n) in names.iter().enumerate() {
                let concluded = b.rules.iter().any(|r| {
                    r.to_ascii_lowercase()
                        .split_once("then")
                        .is_some_and(|(_, c)| c.split_whitespace().any(|w| w.eq_ignore_ascii_case(n)))
                });
                if concluded && !self.accu_set[o] {
                    self.outputs[o].aggregation = Some(*a);
                }
            }
        }
    }
}

/// `TERM name := …`.
fn term_statement(st: &str) -> Result<DraftTerm, String> {
    let (tname, spec) = st["TERM".len()..]
        .split_once(":=")
        .ok_or_else(|| format!("expected `TERM name := …`, found `{st}`"))?;
    term(tname.trim(), spec)
}

/// `LOCK : RANGE | PREVIOUS` → (lock the range, keep the previous value); `PREVIOUS` (or `VALID`)
/// only for an output (`out`).
fn lock_words(v: &str, out: bool) -> Result<(bool, bool), String> {
    let (mut lock_range, mut lock_previous) = (false, false);
    for w in v.split('|').map(str::trim) {
        match w.to_ascii_uppercase().as_str() {
            "RANGE" => lock_range = true,
            "PREVIOUS" | "VALID" if out => lock_previous = true,
            o => return Err(format!("LOCK `{o}` is not RANGE or PREVIOUS")),
        }
    }
    Ok((lock_range, lock_previous))
}

/// The smallest and largest x of a variable's terms' points (infinities when it has none).
fn terms_span(v: &DraftVar) -> (f64, f64) {
    let xs: Vec<f64> = v
        .terms
        .iter()
        .flat_map(|t| match &t.src {
            TermSrc::Mf(Mf::Points(p)) => p.iter().map(|q| q.0).collect(),
            TermSrc::Mf(Mf::Constant { v }) => vec![*v],
            TermSrc::Mf(m) => super::fll::class_of(m).1,
            TermSrc::Formula(_) => Vec::new(),
        })
        .collect();
    (
        xs.iter().copied().fold(f64::INFINITY, f64::min),
        xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    )
}
