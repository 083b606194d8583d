//! `.fis` import: MATLAB Fuzzy Logic Toolbox (format version 2.0, Mamdani and Sugeno) and the files
//! fuzzylite writes (its extra terms `rampmf`, `cosinemf`, `concavemf`, `spikemf`, `rectmf`,
//! `binarymf`, `discretemf`, `function`, and types `tsukamoto` / `hybrid`).
//!
//! Rules `i1 i2 ..., o1 o2 ... (w) : c` become rule text: a negative index is `is not`, 0 is "don't
//! care", c = 1 joins with AND, 2 with OR; fuzzylite's hedge codes are the fraction (.01 seldom, .05
//! somewhat, .2 very, .3 extremely, .4 very very, .99 any).
//!
//! Semantics: MATLAB's (`evalfis`: 101 points including both ends) unless the file says otherwise —
//! `Semantics='fuzzylite'` in `[System]` (the per-file setting; `'matlab'` forces MATLAB's), a header
//! comment naming fuzzylite (how fuzzylite marks the files it writes), or a type MATLAB lacks
//! (tsukamoto, hybrid).

use super::build::{
    opt_snorm, opt_tnorm, parse_defuzz, Draft, DraftBlock, DraftOutput, DraftTerm, DraftVar, TermSrc,
};
use super::engine::{Defuzz, Semantics};
use super::mf::Mf;
use super::ops::{Activation, Hedge, SNorm, TNorm};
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

/// The fuzzylite hedge code of a rule index's fraction.
fn hedges_of(code: f64) -> Result<Vec<Hedge>, String> {
    let frac = code.abs() % 1.0;
    let near = |v: f64| (frac - v).abs() < 1e-6;
    let mut out = Vec::new();
    if code < 0.0 {
        out.push(Hedge::Not);
    }
    if near(0.01) {
        out.push(Hedge::Seldom);
    } else if near(0.05) {
        out.push(Hedge::Somewhat);
    } else if near(0.2) {
        out.push(Hedge::Very);
    } else if near(0.3) {
        out.push(Hedge::Extremely);
    } else if near(0.4) {
        out.extend([Hedge::Very, Hedge::Very]);
    } else if near(0.99) {
        out.push(Hedge::Any);
    } else if !(near(0.0) || near(1.0)) {
        return Err(format!("no hedge has the code {frac:.3}"));
    }
    Ok(out)
}

/// The hedge code (fraction) fuzzylite writes for a hedge list after an optional leading `not`.
pub fn hedge_code(hedges: &[Hedge]) -> Option<f64> {
    match hedges {
        [] => Some(0.0),
        [Hedge::Seldom] => Some(0.01),
        [Hedge::Somewhat] => Some(0.05),
        [Hedge::Very] => Some(0.2),
        [Hedge::Extremely] => Some(0.3),
        [Hedge::Very, Hedge::Very] => Some(0.4),
        [Hedge::Any] => Some(0.99),
        _ => None,
    }
}

/// Parses `.fis` text; `file` names the source in errors.
pub fn parse_fis(text: &str, file: &str) -> Result<super::System, FuzzyError> {
    parse_fis_as(text, file, None)
}

/// Parses `.fis` text under the given semantics (None: the file's own, see the module doc) — for a
/// MATLAB-written file whose numbers must match fuzzylite's, without editing it.
pub fn parse_fis_as(
    text: &str,
    file: &str,
    semantics: Option<Semantics>,
) -> Result<super::System, FuzzyError> {
    let err = |message: String| FuzzyError::File {
        file: file.into(),
        message,
    };
    let (sections, by_fuzzylite) = read_sections(text).map_err(err)?;
    let sys = &sections
        .iter()
        .find(|s| s.name == "System")
        .ok_or_else(|| err("no [System] section".into()))?
        .keys;
    let settings = system_settings(sys, by_fuzzylite, semantics).map_err(err)?;
    let (inputs, outputs) = variables(&sections, &settings).map_err(err)?;
    let (texts, notes) = rule_texts(&sections, &inputs, &outputs, settings.semantics, &err)?;
    let name = unquote(&get(sys, "System", "Name").map_err(err)?);
    super::build::build(Draft {
        name,
        notes,
        semantics: settings.semantics,
        inputs,
        outputs,
        blocks: vec![DraftBlock {
            name: String::new(),
            conjunction: settings.conjunction,
            disjunction: settings.disjunction,
            implication: settings.implication,
            activation: Activation::General,
            rules: texts,
        }],
    })
    .map_err(err)
}

/// A `[Name]` section: its `key=value` lines, or (`[Rules]`) its lines as they are.
struct Section {
    name: String,
    keys: BTreeMap<String, String>,
    lines: Vec<String>,
}

/// The sections of `.fis` text, and whether a comment before the first names fuzzylite.
fn read_sections(text: &str) -> Result<(Vec<Section>, bool), String> {
    let mut sections: Vec<Section> = Vec::new();
    let mut by_fuzzylite = false;
    for (ln, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.starts_with('%') || line.starts_with('#') {
            by_fuzzylite |= sections.is_empty() && line.to_ascii_lowercase().contains("fuzzylite");
            continue;
        }
        if line.is_empty() {
            continue;
        }
        if line.starts_with('[') && line.ends_with(']') {
            sections.push(Section {
                name: line[1..line.len() - 1].to_string(),
                keys: BTreeMap::new(),
                lines: Vec::new(),
            });
            continue;
        }
        let Some(sec) = sections.last_mut() else {
            return Err(format!("line {}: text before the first [section]", ln + 1));
        };
        if sec.name == "Rules" {
            sec.lines.push(line.to_string());
        } else if let Some((k, v)) = line.split_once('=') {
            sec.keys.insert(k.trim().to_string(), v.trim().to_string());
        } else {
            return Err(format!("line {}: expected `key=value`", ln + 1));
        }
    }
    Ok((sections, by_fuzzylite))
}

/// The value of `key` in section `sname`.
fn get(sec: &BTreeMap<String, String>, sname: &str, key: &str) -> Result<String, String> {
    sec.get(key)
        .cloned()
        .ok_or_else(|| format!("[{sname}] lacks `{key}`"))
}

/// What `[System]` sets for every output and the rule block, and the semantics the file loads under.
struct Settings {
    semantics: Semantics,
    conjunction: Option<TNorm>,
    disjunction: Option<SNorm>,
    implication: Option<TNorm>,
    aggregation: Option<SNorm>,
    defuzz: Defuzz,
    resolution: Option<usize>,
}

/// Reads `[System]` (`sys`) under the `forced` semantics, else the file's (see the module doc).
fn system_settings(
    sys: &BTreeMap<String, String>,
    by_fuzzylite: bool,
    forced: Option<Semantics>,
) -> Result<Settings, String> {
    let kind_text = unquote(&get(sys, "System", "Type")?);
    let kind = super::parse_kind(&kind_text)?;
    let semantics = match (forced, sys.get("Semantics")) {
        (Some(s), _) => s,
        (None, Some(s)) => super::parse_semantics(&unquote(s))?,
        (None, None) if by_fuzzylite || matches!(kind, super::Kind::Tsukamoto | super::Kind::Hybrid) => {
            Semantics::Fuzzylite
        }
        (None, None) => Semantics::Matlab,
    };
    let sugeno = kind == super::Kind::Sugeno;
    let method = |key: &str, matlab_sugeno_default: &str| -> Result<String, String> {
        match sys.get(key) {
            Some(v) => Ok(unquote(v)),
            None if sugeno && semantics == Semantics::Matlab => Ok(matlab_sugeno_default.into()),
            None if semantics == Semantics::Fuzzylite => Ok(String::new()),
            None => get(sys, "System", key),
        }
    };
    let conjunction = opt_tnorm(&method("AndMethod", "prod")?, "AndMethod")?;
    let disjunction = opt_snorm(&method("OrMethod", "probor")?, "OrMethod")?;
    let mut implication = opt_tnorm(&method("ImpMethod", "prod")?, "ImpMethod")?;
    let mut aggregation = opt_snorm(&method("AggMethod", "sum")?, "AggMethod")?;
    let (defuzz, _) = parse_defuzz(&unquote(&get(sys, "System", "DefuzzMethod")?))?;
    if sugeno && !defuzz.is_weighted() {
        return Err("a sugeno system defuzzifies with wtaver or wtsum".into());
    }
    if semantics == Semantics::Matlab && sugeno {
        // MATLAB ignores implication and aggregation for Sugeno systems.
        implication = implication.or(Some(TNorm::AlgebraicProduct));
        aggregation = aggregation.or(Some(SNorm::UnboundedSum));
    }
    let resolution = match sys.get("Resolution").map(|r| unquote(r)) {
        None => match semantics {
            Semantics::Matlab => Some(MATLAB_SAMPLES),
            Semantics::Fuzzylite => None,
        },
        Some(r) if r.eq_ignore_ascii_case("exact") => None,
        Some(r) => Some(
            r.parse::<usize>()
                .map_err(|_| format!("[System] Resolution `{r}` is not a whole number or 'exact'"))?,
        ),
    };
    Ok(Settings {
        semantics,
        conjunction,
        disjunction,
        implication,
        aggregation,
        defuzz,
        resolution,
    })
}

/// The `[InputN]` and `[OutputN]` sections, in file order.
fn variables(sections: &[Section], settings: &Settings) -> Result<(Vec<DraftVar>, Vec<DraftOutput>), String> {
    let mut inputs = Vec::new();
    let mut outputs = Vec::new();
    for Section {
        name: sname,
        keys: sec,
        ..
    } in sections
    {
        if sname.starts_with("Input") {
            inputs.push(read_var(sname, sec, settings.semantics)?);
        } else if sname.starts_with("Output") {
            let var = read_var(sname, sec, settings.semantics)?;
            let default = match sec.get("Default") {
                Some(d) => Some(super::fll::number(d.trim()).map_err(|m| format!("[{sname}] Default: {m}"))?),
                None => None,
            };
            outputs.push(DraftOutput {
                var,
                default,
                aggregation: settings.aggregation,
                defuzz: settings.defuzz,
                resolution: settings.resolution,
                lock_previous: sec.get("LockPrevious").is_some_and(|v| v.trim() == "1"),
            });
        }
    }
    Ok((inputs, outputs))
}

/// One `[InputN]` / `[OutputN]` section (`sname`) as a variable.
fn read_var(sname: &str, sec: &BTreeMap<String, String>, semantics: Semantics) -> Result<DraftVar, String> {
    let name = unquote(&get(sec, sname, "Name")?);
    let range = parse_vec(&get(sec, sname, "Range")?).map_err(|m| format!("[{sname}] Range: {m}"))?;
    if range.len() != 2 {
        return Err(format!("[{sname}] Range needs two numbers"));
    }
    let mut n: usize = get(sec, sname, "NumMFs")?
        .parse()
        .map_err(|_| format!("[{sname}] NumMFs is not an integer"))?;
    if semantics == Semantics::Fuzzylite {
        // fuzzylite reads every MFk line, whatever NumMFs says.
        n = (1..).take_while(|k| sec.contains_key(&format!("MF{k}"))).count();
    }
    if n > 10_000 {
        return Err(format!("[{sname}] NumMFs {n} is implausibly large"));
    }
    let mut terms = Vec::with_capacity(n);
    for i in 1..=n {
        let key = format!("MF{i}");
        let spec = get(sec, sname, &key)?;
        terms.push(read_term(sname, &key, &spec)?);
    }
    let flag = |key: &str| sec.get(key).map(|v| v.trim() == "1").unwrap_or(false);
    Ok(DraftVar {
        name,
        min: range[0],
        max: range[1],
        lock_range: flag("LockRange"),
        terms,
    })
}

/// The term of line `key` (`MFk`) of section `sname`: `'name':'type',[params]`.
fn read_term(sname: &str, key: &str, spec: &str) -> Result<DraftTerm, String> {
    let mut parts = spec.splitn(2, ':');
    let tname = unquote(parts.next().unwrap_or(""));
    let rest = parts
        .next()
        .ok_or_else(|| format!("[{sname}] {key}: expected 'name':'type',[params]"))?;
    let (ty, params) = rest
        .split_once(',')
        .ok_or_else(|| format!("[{sname}] {key}: missing parameters"))?;
    let ty = unquote(ty);
    let src = if ty == "function" {
        TermSrc::Formula(
            params
                .trim()
                .trim_start_matches('[')
                .trim_end_matches(']')
                .to_string(),
        )
    } else {
        let params = parse_vec(params).map_err(|m| format!("[{sname}] {key}: {m}"))?;
        TermSrc::Mf(Mf::from_params(&ty, &params).map_err(|e| format!("[{sname}] {key}: {e}"))?)
    };
    Ok(DraftTerm {
        name: tname,
        src,
        height: 1.0,
    })
}

/// The `[Rules]` lines as rule text, and the notes of those left out (under fuzzylite semantics a
/// rule that does not read is left out, as fuzzylite does; under MATLAB's it is an error).
fn rule_texts(
    sections: &[Section],
    inputs: &[DraftVar],
    outputs: &[DraftOutput],
    semantics: Semantics,
    err: &dyn Fn(String) -> FuzzyError,
) -> Result<(Vec<String>, Vec<String>), FuzzyError> {
    let rules_sec = sections
        .iter()
        .find(|s| s.name == "Rules")
        .map(|s| s.lines.clone())
        .unwrap_or_default();
    let mut texts = Vec::with_capacity(rules_sec.len());
    let mut notes = Vec::new();
    for (ri, line) in rules_sec.iter().enumerate() {
        match rule_text(line, inputs, outputs, semantics)
            .map_err(|m| err(format!("rule {}: `{line}`: {m}", ri + 1)))
        {
            Ok(t) => texts.push(t),
            // fuzzylite loads such a file and leaves the rule out; say so rather than refuse.
            Err(e) if semantics == Semantics::Fuzzylite => {
                notes.push(format!("{e}; left out, as fuzzylite does"));
            }
            Err(e) => return Err(e),
        }
    }
    Ok((texts, notes))
}

/// One rule line `i1 i2 ..., o1 o2 ... (w) : c` as rule text.
fn rule_text(
    line: &str,
    inputs: &[DraftVar],
    outputs: &[DraftOutput],
    semantics: Semantics,
) -> Result<String, String> {
    let (lhs, conn) = line.rsplit_once(':').ok_or("missing `: connection`")?;
    let (lhs, weight) = lhs.rsplit_once('(').ok_or("missing `(weight)`")?;
    let weight: f64 = weight
        .trim()
        .trim_end_matches(')')
        .trim()
        .parse()
        .map_err(|_| "weight is not a number")?;
    let (ins, outs) = lhs
        .split_once(',')
        .ok_or("missing `,` between inputs and outputs")?;
    let ins = parse_vec(ins)?;
    let outs = parse_vec(outs)?;
    if ins.len() != inputs.len() || outs.len() != outputs.len() {
        return Err("wrong number of input or output indices".into());
    }
    let mut atoms = Vec::new();
    for (v, &idx) in inputs.iter().zip(&ins) {
        if idx != 0.0 {
            atoms.push(proposition(v, idx)?);
        }
    }
    let joiner = match conn.trim() {
        "1" => " and ",
        "2" => " or ",
        c => return Err(format!("connection `{c}` is not 1 (and) or 2 (or)")),
    };
    let mut cons = Vec::new();
    for (o, &idx) in outputs.iter().zip(&outs) {
        if idx < 0.0 && semantics == Semantics::Matlab {
            return Err("negated consequents are not supported".into());
        }
        if idx != 0.0 {
            cons.push(proposition(&o.var, idx)?);
        }
    }
    if atoms.is_empty() || cons.is_empty() {
        return Err("a rule needs at least one antecedent and one consequent".into());
    }
    Ok(format!(
        "if {} then {} with {weight}",
        atoms.join(joiner),
        cons.join(" and ")
    ))
}

/// `v is [hedges] term` for a rule index `code` (its sign `not`, its fraction the hedges).
fn proposition(v: &DraftVar, code: f64) -> Result<String, String> {
    let hedges = hedges_of(code)?;
    let k = code.abs().floor() as usize;
    let mut words: Vec<String> = hedges.iter().map(|h| h.name().to_string()).collect();
    if k > 0 {
        words.push(
            v.terms
                .get(k - 1)
                .map(|t| t.name.clone())
                .ok_or("term index out of range")?,
        );
    } else if hedges.last() != Some(&Hedge::Any) {
        return Err("term index out of range".into());
    }
    Ok(format!("{} is {}", v.name, words.join(" ")))
}
