//! A small, safe arithmetic evaluator for fuzzylite's `Function` terms (`sin(inputX)/inputX`).
//!
//! Numbers, variables, `+ - * / % ^`, unary minus, comparisons (`< <= > >= == !=`, 1 or 0),
//! parentheses, the constants `pi` and `e`, and a fixed list of functions (below). Parsed once at
//! load into a tree over variable *slots*; evaluation touches no names, runs no code, allocates
//! nothing, and is bounded by the text's length (at most [`MAX_LEN`] characters, nesting at most
//! [`MAX_DEPTH`]).

/// Longest formula accepted.
pub const MAX_LEN: usize = 4096;
/// Deepest nesting accepted.
pub const MAX_DEPTH: usize = 64;

/// Functions a formula may call, with their arity.
pub const FUNCTIONS: [(&str, usize); 27] = [
    ("abs", 1),
    ("fabs", 1),
    ("acos", 1),
    ("asin", 1),
    ("atan", 1),
    ("ceil", 1),
    ("cos", 1),
    ("cosh", 1),
    ("exp", 1),
    ("floor", 1),
    ("log", 1),
    ("log10", 1),
    ("log1p", 1),
    ("round", 1),
    ("sin", 1),
    ("sinh", 1),
    ("sqrt", 1),
    ("tan", 1),
    ("tanh", 1),
    ("acosh", 1),
    ("asinh", 1),
    ("atanh", 1),
    ("pow", 2),
    ("atan2", 2),
    ("fmod", 2),
    ("min", 2),
    ("max", 2),
];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Bin {
    Add,
    Sub,
    Mul,
    Div,
    Mod,
    Pow,
    Lt,
    Le,
    Gt,
    Ge,
    Eq,
    Ne,
}

#[derive(Debug, Clone, PartialEq)]
enum Node {
    Num(f64),
    Var(usize),
    Neg(Box<Node>),
    Bin(Bin, Box<Node>, Box<Node>),
    Call(usize, Vec<Node>),
}

/// A parsed formula: its text and its tree over variable slots.
#[derive(Debug, Clone, PartialEq)]
pub struct Formula {
    pub text: String,
    root: Node,
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Num(f64),
    Id(String),
    Op(&'static str),
    LParen,
    RParen,
    Comma,
}

fn tokenize(s: &str) -> Result<Vec<Tok>, String> {
    let c: Vec<char> = s.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < c.len() {
        let ch = c[i];
        if ch.is_whitespace() {
            i += 1;
        } else if ch.is_ascii_digit() || (ch == '.' && c.get(i + 1).is_some_and(|d| d.is_ascii_digit())) {
            let start = i;
            while i < c.len() && (c[i].is_ascii_digit() || c[i] == '.') {
                i += 1;
            }
            if i < c.len() && (c[i] == 'e' || c[i] == 'E') {
                let mut j = i + 1;
                if j < c.len() && (c[j] == '+' || c[j] == '-') {
                    j += 1;
                }
                if j < c.len() && c[j].is_ascii_digit() {
                    i = j;
                    while i < c.len() && c[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let t: String = c[start..i].iter().collect();
            out.push(Tok::Num(t.parse().map_err(|_| format!("`{t}` is not a number"))?));
        } else if ch.is_alphabetic() || ch == '_' {
            let start = i;
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_' || c[i] == '.') {
                i += 1;
            }
            out.push(Tok::Id(c[start..i].iter().collect()));
        } else {
            let two: String = c[i..(i + 2).min(c.len())].iter().collect();
            let op2 = ["<=", ">=", "==", "!="].into_iter().find(|o| *o == two);
            if let Some(o) = op2 {
                out.push(Tok::Op(o));
                i += 2;
                continue;
            }
            out.push(match ch {
                '(' => Tok::LParen,
                ')' => Tok::RParen,
                ',' => Tok::Comma,
                '+' => Tok::Op("+"),
                '-' => Tok::Op("-"),
                '*' => Tok::Op("*"),
                '/' => Tok::Op("/"),
                '%' => Tok::Op("%"),
                '^' => Tok::Op("^"),
                '<' => Tok::Op("<"),
                '>' => Tok::Op(">"),
                other => return Err(format!("unexpected character `{other}`")),
            });
            i += 1;
        }
    }
    Ok(out)
}

struct Parser<'a> {
    toks: Vec<Tok>,
    pos: usize,
    depth: usize,
    slot: &'a dyn Fn(&str) -> Option<usize>,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Tok> {
        self.toks.get(self.pos)
    }
    fn op(&self, o: &str) -> bool {
        matches!(self.peek(), Some(Tok::Op(p)) if *p == o)
    }
    fn enter(&mut self) -> Result<(), String> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            Err(format!("nested deeper than {MAX_DEPTH}"))
        } else {
            Ok(())
        }
    }
    fn comparison(&mut self) -> Result<Node, String> {
        self.enter()?;
        let mut l = self.sum()?;
        loop {
            let b = match self.peek() {
                Some(Tok::Op("<")) => Bin::Lt,
                Some(Tok::Op("<=")) => Bin::Le,
                Some(Tok::Op(">")) => Bin::Gt,
                Some(Tok::Op(">=")) => Bin::Ge,
                Some(Tok::Op("==")) => Bin::Eq,
                Some(Tok::Op("!=")) => Bin::Ne,
                _ => break,
            };
            self.pos += 1;
            let r = self.sum()?;
            l = Node::Bin(b, Box::new(l), Box::new(r));
        }
        self.depth -= 1;
        Ok(l)
    }
    fn sum(&mut self) -> Result<Node, String> {
        let mut l = self.product()?;
        while self.op("+") || self.op("-") {
            let b = if self.op("+") { Bin::Add } else { Bin::Sub };
            self.pos += 1;
            let r = self.product()?;
            l = Node::Bin(b, Box::new(l), Box::new(r));
        }
        Ok(l)
    }
    fn product(&mut self) -> Result<Node, String> {
        let mut l = self.unary()?;
        while self.op("*") || self.op("/") || self.op("%") {
            let b = match self.peek() {
                Some(Tok::Op("*")) => Bin::Mul,
                Some(Tok::Op("/")) => Bin::Div,
                _ => Bin::Mod,
            };
            self.pos += 1;
            let r = self.unary()?;
            l = Node::Bin(b, Box::new(l), Box::new(r));
        }
        Ok(l)
    }
    fn unary(&mut self) -> Result<Node, String> {
        if self.op("-") || self.op("+") {
            let neg = self.op("-");
            self.pos += 1;
            self.enter()?;
            let inner = self.unary()?;
            self.depth -= 1;
            return Ok(if neg { Node::Neg(Box::new(inner)) } else { inner });
        }
        self.power()
    }
    fn power(&mut self) -> Result<Node, String> {
        let base = self.atom()?;
        if self.op("^") {
            self.pos += 1;
            self.enter()?;
            let exp = self.unary()?;
            self.depth -= 1;
            return Ok(Node::Bin(Bin::Pow, Box::new(base), Box::new(exp)));
        }
        Ok(base)
    }
    fn atom(&mut self) -> Result<Node, String> {
        match self.toks.get(self.pos).cloned() {
            Some(Tok::Num(v)) => {
                self.pos += 1;
                Ok(Node::Num(v))
            }
            Some(Tok::LParen) => {
                self.pos += 1;
                let e = self.comparison()?;
                if self.peek() != Some(&Tok::RParen) {
                    return Err("expected `)`".into());
                }
                self.pos += 1;
                Ok(e)
            }
            Some(Tok::Id(name)) => {
                self.pos += 1;
                if self.peek() == Some(&Tok::LParen) {
                    let fi = FUNCTIONS
                        .iter()
                        .position(|(f, _)| *f == name)
                        .ok_or_else(|| format!("unknown function `{name}`"))?;
                    self.pos += 1;
                    let mut args = Vec::new();
                    if self.peek() != Some(&Tok::RParen) {
                        loop {
                            args.push(self.comparison()?);
                            if self.peek() == Some(&Tok::Comma) {
                                self.pos += 1;
                                continue;
                            }
                            break;
                        }
                    }
                    if self.peek() != Some(&Tok::RParen) {
                        return Err(format!("expected `)` after the arguments of `{name}`"));
                    }
                    self.pos += 1;
                    if args.len() != FUNCTIONS[fi].1 {
                        return Err(format!(
                            "`{name}` takes {} argument(s), got {}",
                            FUNCTIONS[fi].1,
                            args.len()
                        ));
                    }
                    return Ok(Node::Call(fi, args));
                }
                if let Some(s) = (self.slot)(&name) {
                    return Ok(Node::Var(s));
                }
                match name.as_str() {
                    "pi" => Ok(Node::Num(std::f64::consts::PI)),
                    "e" => Ok(Node::Num(std::f64::consts::E)),
                    _ => Err(format!("unknown variable `{name}`")),
                }
            }
            Some(t) => Err(format!("unexpected `{t:?}`")),
            None => Err("unexpected end of formula".into()),
        }
    }
}

impl Formula {
    /// Parses `text`; `slot` maps a variable name to its index in the values passed to [`eval`](Self::eval).
    pub fn parse(text: &str, slot: &dyn Fn(&str) -> Option<usize>) -> Result<Formula, String> {
        if text.len() > MAX_LEN {
            return Err(format!("formula longer than {MAX_LEN} characters"));
        }
        let toks = tokenize(text).map_err(|e| format!("formula `{text}`: {e}"))?;
        let mut p = Parser {
            toks,
            pos: 0,
            depth: 0,
            slot,
        };
        let root = p.comparison().map_err(|e| format!("formula `{text}`: {e}"))?;
        if p.pos != p.toks.len() {
            return Err(format!("formula `{text}`: unexpected text after the expression"));
        }
        Ok(Formula {
            text: text.trim().to_string(),
            root,
        })
    }

    /// Evaluates with `values[slot]` for each variable (a missing slot reads NaN).
    pub fn eval(&self, values: &[f64]) -> f64 {
        eval(&self.root, values)
    }
}

fn eval(n: &Node, v: &[f64]) -> f64 {
    match n {
        Node::Num(x) => *x,
        Node::Var(i) => v.get(*i).copied().unwrap_or(f64::NAN),
        Node::Neg(a) => -eval(a, v),
        Node::Bin(b, l, r) => {
            let (x, y) = (eval(l, v), eval(r, v));
            let t = |c: bool| if c { 1.0 } else { 0.0 };
            match b {
                Bin::Add => x + y,
                Bin::Sub => x - y,
                Bin::Mul => x * y,
                Bin::Div => x / y,
                Bin::Mod => x % y,
                Bin::Pow => x.powf(y),
                Bin::Lt => t(x < y),
                Bin::Le => t(x <= y),
                Bin::Gt => t(x > y),
                Bin::Ge => t(x >= y),
                Bin::Eq => t(x == y),
                Bin::Ne => t(x != y),
            }
        }
        Node::Call(f, args) => {
            let a = eval(&args[0], v);
            let b = args.get(1).map(|n| eval(n, v)).unwrap_or(f64::NAN);
            match FUNCTIONS[*f].0 {
                "abs" | "fabs" => a.abs(),
                "acos" => a.acos(),
                "asin" => a.asin(),
                "atan" => a.atan(),
                "ceil" => a.ceil(),
                "cos" => a.cos(),
                "cosh" => a.cosh(),
                "exp" => a.exp(),
                "floor" => a.floor(),
                "log" => a.ln(),
                "log10" => a.log10(),
                "log1p" => a.ln_1p(),
                "round" => a.round(),
                "sin" => a.sin(),
                "sinh" => a.sinh(),
                "sqrt" => a.sqrt(),
                "tan" => a.tan(),
                "tanh" => a.tanh(),
                "acosh" => a.acosh(),
                "asinh" => a.asinh(),
                "atanh" => a.atanh(),
                "pow" => a.powf(b),
                "atan2" => a.atan2(b),
                "fmod" => a % b,
                "min" => a.min(b),
                _ => a.max(b),
            }
        }
    }
}
