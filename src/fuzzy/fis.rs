//! MATLAB Fuzzy Logic Toolbox `.fis` import (format version 2.0, Mamdani and Sugeno).
//!
//! Rules `i1 i2 ..., o1 o2 ... (w) : c` become rule text: a negative index is `is not`, 0 is "don't
//! care", c = 1 joins with AND, 2 with OR. Defuzzification samples 101 points, as `evalfis` does.

use super::engine::{Output, Term, Variable};
use super::mf::Mf;
use super::FuzzyError;
use std::collections::BTreeMap;

/// MATLAB's `evalfis` default number of sample points.
pub const MATLAB_SAMPLES: usize = 101;

fn unquote(s: &str) -> String {
    s.trim().trim_matches('\'').to_string()
}

fn parse_vec(s: &str) -> Result<Vec<f64>, String> {
    let inner = s.trim().trim_start_matches('[').trim_end_matches(']');
    inner
        .split(|c: char| c.is_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<f64>().map_err(|_| format!("`{t}` is not a number")))
        .collect()
}

/// Parses `.fis` text; `file` names the source in errors.
pub fn parse_fis(text: &str, file: &str) -> Result<super::System, FuzzyError> {
    let err = |message: String| FuzzyError::File {
        file: file.into(),
        message,
    };
    let mut sections: Vec<(String, BTreeMap<String, String>, Vec<String>)> = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('%') || line.starts_with('#') {
            continue;
        }
        if line.starts_with('[') && line.ends_with(']') {
            sections.push((line[1..line.len() - 1].to_string(), BTreeMap::new(), Vec::new()));
            continue;
        }
        let Some(sec) = sections.last_mut() else {
            return Err(err(format!("line {}: text before the first [section]", ln + 1)));
        };
        if sec.0 == "Rules" {
            sec.2.push(line.to_string());
        } else if let Some((k, v)) = line.split_once('=') {
            sec.1.insert(k.trim().to_string(), v.trim().to_string());
        } else {
            return Err(err(format!("line {}: expected `key=value`", ln + 1)));
        }
    }
    let get = |sec: &BTreeMap<String, String>, sname: &str, key: &str| -> Result<String, FuzzyError> {
        sec.get(key)
            .cloned()
            .ok_or_else(|| err(format!("[{sname}] lacks `{key}`")))
    };
    let system = sections
        .iter()
        .find(|s| s.0 == "System")
        .ok_or_else(|| err("no [System] section".into()))?;
    let sys = &system.1;
    let kind = unquote(&get(sys, "System", "Type")?);
    let defuzz = unquote(&get(sys, "System", "DefuzzMethod")?);
    let (and, or, imp, agg) = if kind.eq_ignore_ascii_case("sugeno") {
        (
            unquote(&get(sys, "System", "AndMethod")?),
            unquote(&get(sys, "System", "OrMethod")?),
            sys.get("ImpMethod")
                .map(|s| unquote(s))
                .unwrap_or_else(|| "prod".into()),
            sys.get("AggMethod")
                .map(|s| unquote(s))
                .unwrap_or_else(|| "sum".into()),
        )
    } else {
        (
            unquote(&get(sys, "System", "AndMethod")?),
            unquote(&get(sys, "System", "OrMethod")?),
            unquote(&get(sys, "System", "ImpMethod")?),
            unquote(&get(sys, "System", "AggMethod")?),
        )
    };
    let ops = super::parse_ops(&kind, &and, &or, &imp, &agg, &defuzz).map_err(err)?;
    let read_var = |sname: &str, sec: &BTreeMap<String, String>| -> Result<Variable, FuzzyError> {
        let name = unquote(&get(sec, sname, "Name")?);
        let range =
            parse_vec(&get(sec, sname, "Range")?).map_err(|m| err(format!("[{sname}] Range: {m}")))?;
        if range.len() != 2 {
            return Err(err(format!("[{sname}] Range needs two numbers")));
        }
        let n: usize = get(sec, sname, "NumMFs")?
            .parse()
            .map_err(|_| err(format!("[{sname}] NumMFs is not an integer")))?;
        let mut terms = Vec::with_capacity(n);
        for i in 1..=n {
            let key = format!("MF{i}");
            let spec = get(sec, sname, &key)?;
            // 'name':'type',[params]
            let mut parts = spec.splitn(2, ':');
            let tname = unquote(parts.next().unwrap_or(""));
            let rest = parts
                .next()
                .ok_or_else(|| err(format!("[{sname}] {key}: expected 'name':'type',[params]")))?;
            let (ty, params) = rest
                .split_once(',')
                .ok_or_else(|| err(format!("[{sname}] {key}: missing parameters")))?;
            let params = parse_vec(params).map_err(|m| err(format!("[{sname}] {key}: {m}")))?;
            let ty = unquote(ty);
            let mf = Mf::from_params(&ty, &params).map_err(|e| err(format!("[{sname}] {key}: {e}")))?;
            terms.push(Term { name: tname, mf });
        }
        Ok(Variable {
            name,
            min: range[0],
            max: range[1],
            terms,
        })
    };
    let mut inputs = Vec::new();
    let mut outputs = Vec::new();
    for (sname, sec, _) in &sections {
        if sname.starts_with("Input") {
            inputs.push(read_var(sname, sec)?);
        } else if sname.starts_with("Output") {
            let var = read_var(sname, sec)?;
            outputs.push(Output {
                default: 0.5 * (var.min + var.max),
                var,
            });
        }
    }
    let rules_sec = sections
        .iter()
        .find(|s| s.0 == "Rules")
        .map(|s| s.2.clone())
        .unwrap_or_default();
    let mut texts = Vec::with_capacity(rules_sec.len());
    for (ri, line) in rules_sec.iter().enumerate() {
        let bad = |m: &str| err(format!("rule {}: `{line}`: {m}", ri + 1));
        let (lhs, conn) = line
            .rsplit_once(':')
            .ok_or_else(|| bad("missing `: connection`"))?;
        let (lhs, weight) = lhs.rsplit_once('(').ok_or_else(|| bad("missing `(weight)`"))?;
        let weight: f64 = weight
            .trim()
            .trim_end_matches(')')
            .trim()
            .parse()
            .map_err(|_| bad("weight is not a number"))?;
        let (ins, outs) = lhs
            .split_once(',')
            .ok_or_else(|| bad("missing `,` between inputs and outputs"))?;
        let ins = parse_vec(ins).map_err(|m| bad(&m))?;
        let outs = parse_vec(outs).map_err(|m| bad(&m))?;
        if ins.len() != inputs.len() || outs.len() != outputs.len() {
            return Err(bad("wrong number of input or output indices"));
        }
        let term_of = |v: &Variable, idx: f64| -> Result<String, FuzzyError> {
            let k = idx.abs() as usize;
            v.terms
                .get(k - 1)
                .map(|t| t.name.clone())
                .ok_or_else(|| bad("term index out of range"))
        };
        let mut atoms = Vec::new();
        for (v, &idx) in inputs.iter().zip(&ins) {
            if idx != 0.0 {
                let neg = if idx < 0.0 { "not " } else { "" };
                atoms.push(format!("{} is {neg}{}", v.name, term_of(v, idx)?));
            }
        }
        let joiner = match conn.trim() {
            "1" => " and ",
            "2" => " or ",
            c => return Err(bad(&format!("connection `{c}` is not 1 (and) or 2 (or)"))),
        };
        let mut cons = Vec::new();
        for (o, &idx) in outputs.iter().zip(&outs) {
            if idx < 0.0 {
                return Err(bad("negated consequents are not supported"));
            }
            if idx != 0.0 {
                cons.push(format!("{} is {}", o.var.name, term_of(&o.var, idx)?));
            }
        }
        if atoms.is_empty() || cons.is_empty() {
            return Err(bad("a rule needs at least one antecedent and one consequent"));
        }
        texts.push(format!(
            "if {} then {} with {weight}",
            atoms.join(joiner),
            cons.join(", ")
        ));
    }
    let name = unquote(&get(sys, "System", "Name")?);
    super::build_system(name, ops, Some(MATLAB_SAMPLES), inputs, outputs, &texts).map_err(err)
}
