//! Rule text: `if size is small and (mass is very heavy or not fragility is low) then force is high,
//! speed is slow [weight 0.5]` — ours, and fuzzylite's / FCL's (`… then force is high with 0.5`).
//!
//! Grammar (keywords case-insensitive; `and` binds tighter than `or`):
//! ```text
//! rule        := "if" expr "then" consequent (("," | "and") consequent)* weight?
//! expr        := conj ("or" conj)*
//! conj        := factor ("and" factor)*
//! factor      := "not" factor | "(" expr ")" | NAME "is" HEDGE* NAME | NAME "is" HEDGE* "any"
//! consequent  := NAME "is" HEDGE* NAME
//! weight      := "[" "weight" NUMBER "]" | "weight" NUMBER | "with" NUMBER
//! HEDGE       := "not" | "very" | "somewhat" | "extremely" | "seldom" | "any"
//! ```
//! `not` and `(` nest at most [`MAX_DEPTH`] deep (the formulas' limit): a deeper rule is refused
//! with its position, never parsed by unbounded recursion.
//!
//! An antecedent may name an output (fuzzylite's chained controllers: how strongly that output's
//! term has fired so far).

use super::expr::MAX_DEPTH;
use super::ops::Hedge;
use super::FuzzyError;

/// The variable a proposition reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VarRef {
    Input(usize),
    Output(usize),
}

/// An antecedent expression over propositions.
#[derive(Debug, Clone, PartialEq)]
pub enum Expr {
    /// `var is hedges… term`; `term` is None only after the hedge `any`.
    Is {
        var: VarRef,
        term: Option<usize>,
        hedges: Vec<Hedge>,
    },
    Not(Box<Expr>),
    And(Vec<Expr>),
    Or(Vec<Expr>),
}

impl Expr {
    /// Does the expression use `and` (resp. `or`) anywhere?
    pub fn uses(&self, and: bool) -> bool {
        match self {
            Expr::Is { .. } => false,
            Expr::Not(e) => e.uses(and),
            Expr::And(p) => and || p.iter().any(|e| e.uses(and)),
            Expr::Or(p) => !and || p.iter().any(|e| e.uses(and)),
        }
    }
}

/// `output is hedges… term`.
#[derive(Debug, Clone, PartialEq)]
pub struct Consequent {
    pub output: usize,
    pub term: usize,
    pub hedges: Vec<Hedge>,
}

/// One parsed rule.
#[derive(Debug, Clone, PartialEq)]
pub struct Rule {
    pub text: String,
    pub antecedent: Expr,
    pub consequents: Vec<Consequent>,
    pub weight: f64,
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Word(String),
    Num(f64),
    LParen,
    RParen,
    LBracket,
    RBracket,
    Comma,
}

fn tokenize(s: &str) -> Result<Vec<(usize, Tok)>, (usize, String)> {
    let mut out = Vec::new();
    let b: Vec<char> = s.chars().collect();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        match c {
            c if c.is_whitespace() => i += 1,
            '(' => {
                out.push((i, Tok::LParen));
                i += 1
            }
            ')' => {
                out.push((i, Tok::RParen));
                i += 1
            }
            '[' => {
                out.push((i, Tok::LBracket));
                i += 1
            }
            ']' => {
                out.push((i, Tok::RBracket));
                i += 1
            }
            ',' => {
                out.push((i, Tok::Comma));
                i += 1
            }
            c if c.is_ascii_digit() || c == '.' || c == '-' || c == '+' => {
                let start = i;
                while i < b.len() && (b[i].is_ascii_alphanumeric() || ".+-".contains(b[i])) {
                    i += 1;
                }
                let t: String = b[start..i].iter().collect();
                let v = t
                    .parse::<f64>()
                    .map_err(|_| (start, format!("`{t}` is not a number")))?;
                out.push((start, Tok::Num(v)));
            }
            c if c.is_alphanumeric() || c == '_' => {
                let start = i;
                while i < b.len() && (b[i].is_alphanumeric() || b[i] == '_' || b[i] == '-' || b[i] == '.') {
                    i += 1;
                }
                out.push((start, Tok::Word(b[start..i].iter().collect())));
            }
            other => return Err((i, format!("unexpected character `{other}`"))),
        }
    }
    Ok(out)
}

/// Name lookup for parsing.
pub struct Names<'a> {
    /// (variable name, its term names), inputs.
    pub inputs: Vec<(&'a str, Vec<&'a str>)>,
    pub outputs: Vec<(&'a str, Vec<&'a str>)>,
}

struct Parser<'a, 'n> {
    toks: Vec<(usize, Tok)>,
    pos: usize,
    len: usize,
    names: &'a Names<'n>,
    /// `(` and `not` open now: bounded by [`MAX_DEPTH`] so a hostile rule cannot overflow the stack.
    depth: usize,
}

type PResult<T> = Result<T, (usize, String)>;

fn is_keyword(w: &str) -> bool {
    ["and", "or", "then", "with", "weight", "if"]
        .iter()
        .any(|k| k.eq_ignore_ascii_case(w))
}

impl Parser<'_, '_> {
    fn at(&self) -> usize {
        self.toks.get(self.pos).map(|t| t.0).unwrap_or(self.len)
    }
    fn peek(&self) -> Option<&Tok> {
        self.toks.get(self.pos).map(|t| &t.1)
    }
    fn kw(&self, k: &str) -> bool {
        matches!(self.peek(), Some(Tok::Word(w)) if w.eq_ignore_ascii_case(k))
    }
    fn expect_kw(&mut self, k: &str) -> PResult<()> {
        if self.kw(k) {
            self.pos += 1;
            Ok(())
        } else {
            Err((self.at(), format!("expected `{k}`")))
        }
    }
    fn word(&mut self, what: &str) -> PResult<(usize, String)> {
        match self.toks.get(self.pos) {
            Some((p, Tok::Word(w))) => {
                let r = (*p, w.clone());
                self.pos += 1;
                Ok(r)
            }
            _ => Err((self.at(), format!("expected {what}"))),
        }
    }
    fn lookup(
        vars: &[(&str, Vec<&str>)],
        var: &(usize, String),
        term: &(usize, String),
        kind: &str,
    ) -> PResult<(usize, usize)> {
        let vi = vars
            .iter()
            .position(|(n, _)| *n == var.1)
            .ok_or_else(|| (var.0, format!("unknown {kind} variable `{}`", var.1)))?;
        let ti = vars[vi].1.iter().position(|t| *t == term.1).ok_or_else(|| {
            (
                term.0,
                format!(
                    "`{}` is not a term of `{}` (terms: {:?})",
                    term.1, var.1, vars[vi].1
                ),
            )
        })?;
        Ok((vi, ti))
    }
    fn expr(&mut self) -> PResult<Expr> {
        let mut parts = vec![self.conj()?];
        while self.kw("or") {
            self.pos += 1;
            parts.push(self.conj()?);
        }
        Ok(if parts.len() == 1 {
            // cannot fire: `parts` has exactly one element in this branch.
            parts.pop().expect("one")
        } else {
            Expr::Or(parts)
        })
    }
    fn conj(&mut self) -> PResult<Expr> {
        let mut parts = vec![self.factor()?];
        while self.kw("and") {
            self.pos += 1;
            parts.push(self.factor()?);
        }
        Ok(if parts.len() == 1 {
            // cannot fire: `parts` has exactly one element in this branch.
            parts.pop().expect("one")
        } else {
            Expr::And(parts)
        })
    }
    /// Runs `inner` one nesting level down (a `not` or a `(`), refused beyond [`MAX_DEPTH`].
    fn nested<T>(&mut self, inner: impl FnOnce(&mut Self) -> PResult<T>) -> PResult<T> {
        if self.depth >= MAX_DEPTH {
            return Err((
                self.at(),
                format!("nested deeper than {MAX_DEPTH} (`not` and `(`)"),
            ));
        }
        self.depth += 1;
        let r = inner(self);
        self.depth -= 1;
        r
    }
    fn factor(&mut self) -> PResult<Expr> {
        if self.kw("not") {
            self.pos += 1;
            return self.nested(|p| Ok(Expr::Not(Box::new(p.factor()?))));
        }
        if self.peek() == Some(&Tok::LParen) {
            self.pos += 1;
            let e = self.nested(|p| p.expr())?;
            if self.peek() != Some(&Tok::RParen) {
                return Err((self.at(), "expected `)`".into()));
            }
            self.pos += 1;
            return Ok(e);
        }
        let var = self.word("a variable")?;
        self.expect_kw("is")?;
        let hedges = self.hedges();
        let vref = if let Some(i) = self.names.inputs.iter().position(|(n, _)| *n == var.1) {
            VarRef::Input(i)
        } else if let Some(o) = self.names.outputs.iter().position(|(n, _)| *n == var.1) {
            VarRef::Output(o)
        } else {
            return Err((var.0, format!("unknown variable `{}`", var.1)));
        };
        if hedges.last() == Some(&Hedge::Any) && !matches!(self.peek(), Some(Tok::Word(w)) if !is_keyword(w))
        {
            return Ok(Expr::Is {
                var: vref,
                term: None,
                hedges,
            });
        }
        let term = self.word("a term")?;
        let t = match vref {
            VarRef::Input(_) => Self::lookup(&self.names.inputs, &var, &term, "input")?.1,
            VarRef::Output(_) => Self::lookup(&self.names.outputs, &var, &term, "output")?.1,
        };
        Ok(Expr::Is {
            var: vref,
            term: Some(t),
            hedges,
        })
    }
    /// Hedge words before a term (a term that is itself named like a hedge is taken as the term
    /// when nothing follows it).
    fn hedges(&mut self) -> Vec<Hedge> {
        let mut out = Vec::new();
        while let Some(Tok::Word(w)) = self.peek() {
            let Some(h) = Hedge::parse(w) else { break };
            let next_is_word =
                matches!(self.toks.get(self.pos + 1), Some((_, Tok::Word(n))) if !is_keyword(n));
            if !next_is_word && h != Hedge::Any {
                break;
            }
            out.push(h);
            self.pos += 1;
        }
        out
    }
    fn consequent(&mut self) -> PResult<Consequent> {
        let var = self.word("an output variable")?;
        self.expect_kw("is")?;
        let hedges = self.hedges();
        let term = self.word("a term")?;
        let (output, term) = Self::lookup(&self.names.outputs, &var, &term, "output")?;
        Ok(Consequent { output, term, hedges })
    }
    fn number(&mut self) -> PResult<f64> {
        match self.peek() {
            Some(Tok::Num(v)) => {
                let v = *v;
                self.pos += 1;
                Ok(v)
            }
            _ => Err((self.at(), "expected a number".into())),
        }
    }
}

/// Parses rule `index` (0-based, for messages).
pub fn parse_rule(text: &str, index: usize, names: &Names) -> Result<Rule, FuzzyError> {
    let err = |(pos, message): (usize, String)| FuzzyError::Rule {
        index: index + 1,
        text: text.to_string(),
        pos,
        message,
    };
    let toks = tokenize(text).map_err(err)?;
    let mut p = Parser {
        toks,
        pos: 0,
        len: text.chars().count(),
        names,
        depth: 0,
    };
    let run = |p: &mut Parser| -> PResult<Rule> {
        p.expect_kw("if")?;
        let antecedent = p.expr()?;
        p.expect_kw("then")?;
        let mut consequents = vec![p.consequent()?];
        while p.peek() == Some(&Tok::Comma) || p.kw("and") {
            p.pos += 1;
            consequents.push(p.consequent()?);
        }
        let mut weight = 1.0;
        if p.peek() == Some(&Tok::LBracket) {
            p.pos += 1;
            p.expect_kw("weight")?;
            weight = p.number()?;
            if p.peek() != Some(&Tok::RBracket) {
                return Err((p.at(), "expected `]`".into()));
            }
            p.pos += 1;
        } else if p.kw("weight") || p.kw("with") {
            p.pos += 1;
            weight = p.number()?;
        }
        if !(0.0..=1.0).contains(&weight) {
            return Err((p.at(), format!("weight {weight} is outside [0, 1]")));
        }
        if p.pos != p.toks.len() {
            return Err((p.at(), "unexpected text after the rule".into()));
        }
        Ok(Rule {
            text: text.to_string(),
            antecedent,
            consequents,
            weight,
        })
    };
    run(&mut p).map_err(err)
}
