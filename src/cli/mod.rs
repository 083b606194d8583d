//! The `workcell` command line: parses arguments, runs one command (each calls one library
//! function), prints JSON on stdout with sorted keys.
//! Exit codes: 0 ok, 1 no answer for valid input (e.g. unreachable), 2 bad input or configuration
//! (one line `error: CODE: message` on stderr).

mod args;
mod commands;

use crate::api::Error;
use clap::Parser;
use serde::Serialize;
use serde_json::Value;
use std::io::Write;
use std::process::ExitCode;

/// What a command printed, and whether it answered (exit 0) or not (exit 1).
pub(crate) struct Output {
    json: Value,
    answered: bool,
    /// Printed as is instead of the JSON (`fuzzy --export` writes a controller file to stdout).
    text: Option<String>,
}

impl Output {
    pub(crate) fn text(text: String) -> Result<Output, Error> {
        Ok(Output {
            json: Value::Null,
            answered: true,
            text: Some(text),
        })
    }

    pub(crate) fn answered(v: &impl Serialize) -> Result<Output, Error> {
        Ok(Output {
            json: serde_json::to_value(v)?,
            answered: true,
            text: None,
        })
    }

    pub(crate) fn unanswered(v: &impl Serialize) -> Result<Output, Error> {
        Ok(Output {
            json: serde_json::to_value(v)?,
            answered: false,
            text: None,
        })
    }
}

/// The command: one line each, its file's `exec`.
fn run(cli: args::Cli) -> Result<Output, Error> {
    use args::Cmd;
    match cli.cmd {
        Cmd::Fk(a) => commands::fk::exec(a),
        Cmd::Ik(a) => commands::ik::exec(a),
        Cmd::Fuzzy(a) => commands::fuzzy::exec(a),
        Cmd::Grip(a) => commands::grip::exec(a),
        Cmd::Analyze(a) => commands::analyze::exec(a),
        Cmd::Locate(a) => commands::locate::exec(a),
        Cmd::Render(a) => commands::render::exec(a),
        Cmd::Batch(a) => commands::batch::exec(a),
        Cmd::Tune(a) => commands::tune::exec(a),
        Cmd::Pick(a) => commands::pick::exec(a),
        Cmd::Cell { what } => commands::cell::exec(what),
        Cmd::Calibrate { what } => commands::calibrate::exec(what),
        Cmd::Journal { what } => commands::journal::exec(what),
        Cmd::Serve(a) => commands::serve::exec(a),
    }
}

/// Runs the command line; the process's exit code.
pub fn main() -> ExitCode {
    match run(args::Cli::parse()) {
        Ok(out) => {
            // A closed pipe (`| head`) is not an error worth a panic.
            match &out.text {
                Some(t) => {
                    let _ = write!(std::io::stdout(), "{t}");
                }
                None => {
                    let text = serde_json::to_string_pretty(&out.json).unwrap_or_default();
                    let _ = writeln!(std::io::stdout(), "{text}");
                }
            }
            if out.answered {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(e) => {
            eprintln!("error: {}: {}", e.code, e.message.replace('\n', " "));
            ExitCode::from(2)
        }
    }
}
