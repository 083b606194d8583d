//! A fuzzy controller evaluated on named inputs (`workcell fuzzy`), with its explanation.

use super::error::Error;
use crate::error::ErrorCode;
use crate::fuzzy::engine::System;
use serde::Serialize;
use std::collections::BTreeMap;

/// A rule and how strongly it fired.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RuleStrength {
    pub rule: String,
    pub strength: f64,
}

/// Everything that produced the outputs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Explanation {
    /// Output → the aggregated shape sampled at 101 points, [[x, μ], …] (Mamdani only).
    pub aggregated: BTreeMap<String, Vec<(f64, f64)>>,
    /// Input → [[term, μ], …].
    pub memberships: BTreeMap<String, Vec<(String, f64)>>,
    pub rules: Vec<RuleStrength>,
}

/// Outputs by name, warnings, and the explanation when asked for.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FuzzyAnswer {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub explanation: Option<Explanation>,
    pub outputs: BTreeMap<String, f64>,
    pub warnings: Vec<String>,
}

/// Evaluates `sys` on `name=value` pairs (every input exactly once).
pub fn evaluate(sys: &System, pairs: &[String], explain: bool) -> Result<FuzzyAnswer, Error> {
    let mut x: Vec<Option<f64>> = vec![None; sys.inputs.len()];
    for kv in pairs {
        let (k, v) = kv.split_once('=').ok_or_else(|| {
            Error::new(
                ErrorCode::BadArgument,
                format!("--input `{kv}` is not name=value"),
            )
        })?;
        let i = sys.input_index(k.trim()).ok_or_else(|| {
            let names: Vec<&str> = sys.inputs.iter().map(|v| v.name.as_str()).collect();
            Error::new(
                ErrorCode::BadArgument,
                format!("unknown input `{k}` (inputs: {names:?})"),
            )
        })?;
        x[i] = Some(super::request::number_list(v, "--input")?[0]);
    }
    let missing: Vec<&str> = sys
        .inputs
        .iter()
        .zip(&x)
        .filter(|(_, v)| v.is_none())
        .map(|(v, _)| v.name.as_str())
        .collect();
    if !missing.is_empty() {
        return Err(Error::new(
            ErrorCode::BadArgument,
            format!("missing --input for {missing:?}"),
        ));
    }
    // Every entry is Some: `missing` is empty.
    let x: Vec<f64> = x.into_iter().flatten().collect();
    let ev = sys.evaluate(&x)?;
    let outputs = sys
        .outputs
        .iter()
        .zip(&ev.outputs)
        .map(|(o, v)| (o.var.name.clone(), *v))
        .collect();
    let explanation = if explain {
        let ex = sys.explain(&x)?;
        Some(Explanation {
            memberships: sys
                .inputs
                .iter()
                .zip(&ex.memberships)
                .map(|(v, m)| (v.name.clone(), m.clone()))
                .collect(),
            rules: sys
                .rules()
                .zip(&ex.firing)
                .map(|(r, f)| RuleStrength {
                    rule: r.text.clone(),
                    strength: *f,
                })
                .collect(),
            aggregated: sys
                .outputs
                .iter()
                .zip(&ex.aggregated)
                .map(|(o, a)| (o.var.name.clone(), a.clone()))
                .collect(),
        })
    } else {
        None
    };
    Ok(FuzzyAnswer {
        explanation,
        outputs,
        warnings: ev.warnings,
    })
}
