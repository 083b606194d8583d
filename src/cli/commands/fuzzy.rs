//! `workcell fuzzy`: evaluate a fuzzy controller, or convert it (`--export`).

use crate::api::{self, Error};
use crate::cli::Output;
use crate::error::ErrorCode;
use std::path::PathBuf;

/// `workcell fuzzy`'s flags.
#[derive(clap::Args)]
pub(crate) struct FuzzyArgs {
    #[arg(long)]
    rules: PathBuf,
    /// name=value, once per input.
    #[arg(long = "input", allow_hyphen_values = true)]
    inputs: Vec<String>,
    /// Add memberships, rule strengths and the aggregated output shapes.
    #[arg(long)]
    explain: bool,
    /// Write the controller to stdout as fcl, fis, fll or toml instead of evaluating it.
    #[arg(long, conflicts_with_all = ["inputs", "explain"])]
    export: Option<String>,
    /// Read a .fis file as `matlab` (evalfis: 101 points) or `fuzzylite` (fuzzylite 6) instead
    /// of what the file says or was written by.
    #[arg(long)]
    semantics: Option<String>,
}

pub(crate) fn exec(a: FuzzyArgs) -> Result<Output, Error> {
    let semantics = a
        .semantics
        .as_deref()
        .map(|s| match s {
            "matlab" => Ok(crate::fuzzy::Semantics::Matlab),
            "fuzzylite" => Ok(crate::fuzzy::Semantics::Fuzzylite),
            o => Err(Error::new(
                ErrorCode::BadArgument,
                format!("--semantics `{o}` is not matlab or fuzzylite"),
            )),
        })
        .transpose()?;
    let sys = crate::fuzzy::load_as(&a.rules, semantics)?;
    if let Some(f) = a.export.as_deref() {
        let format = crate::fuzzy::Format::parse(f).ok_or_else(|| {
            Error::new(
                ErrorCode::BadArgument,
                format!("--export `{f}` is not fcl, fis, fll or toml"),
            )
        })?;
        return Output::text(crate::fuzzy::export(&sys, format)?);
    }
    Output::answered(&api::evaluate_fuzzy(&sys, &a.inputs, a.explain)?)
}
