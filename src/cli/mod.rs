//! The `workcell` command line: parses arguments, runs one command (each calls one library
//! function), prints JSON on stdout with sorted keys.
//! Exit codes: 0 ok, 1 no answer for valid input (e.g. unreachable), 2 bad input or configuration
//! (one line `error: CODE: message` on stderr).

mod args;
mod batch;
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

fn run(cli: args::Cli) -> Result<Output, Error> {
    use args::{CalibrateCmd as C, Cmd};
    match cli.cmd {
        Cmd::Fk {
            robot,
            joints_deg,
            joints_rad,
            robots_dir,
        } => commands::fk(&robot, joints_deg.as_deref(), joints_rad.as_deref(), &robots_dir),
        Cmd::Ik {
            robot,
            matrix,
            current_deg,
            numeric,
            robots_dir,
        } => commands::ik(&robot, &matrix, current_deg.as_deref(), numeric, &robots_dir),
        Cmd::Fuzzy {
            rules,
            inputs,
            explain,
            export,
            semantics,
        } => commands::fuzzy(&rules, &inputs, explain, export.as_deref(), semantics.as_deref()),
        Cmd::Grip {
            width_m,
            mass_kg,
            fragility,
            confidence,
            gripper,
        } => commands::grip(&gripper, width_m, mass_kg, fragility, confidence),
        Cmd::Analyze {
            image,
            cell,
            overlay,
            current_deg,
        } => commands::analyze(&image, &cell, overlay.as_deref(), current_deg),
        Cmd::Locate {
            image,
            cell,
            camera,
            family,
            tag_size_m,
            current_deg,
        } => {
            let overrides = commands::LocateOverrides {
                camera,
                family,
                tag_size_m,
            };
            commands::locate(&image, &cell, &overrides, current_deg)
        }
        Cmd::Render {
            scene,
            out,
            count,
            seed,
        } => commands::render(&scene, &out, count, seed),
        Cmd::Batch {
            set,
            cell,
            out,
            report,
            jobs,
            no_timings,
            shard,
            merge,
            compare,
            journal,
        } => {
            if !merge.is_empty() {
                batch::merge(&merge, out.as_deref())
            } else if compare.len() == 2 {
                batch::compare(&compare[0], &compare[1])
            } else {
                let set = set.ok_or_else(|| {
                    Error::new(
                        crate::error::ErrorCode::BadArgument,
                        "give a set folder, --merge or --compare",
                    )
                })?;
                let outputs = batch::Outputs {
                    lines: out.as_deref(),
                    report: report.as_deref(),
                    journal: journal.as_deref(),
                };
                batch::run(
                    &set,
                    cell.as_deref(),
                    outputs,
                    jobs,
                    !no_timings,
                    shard.as_deref(),
                )
            }
        }
        Cmd::Pick {
            image,
            cell,
            current_deg,
            target,
        } => commands::pick(&image, &cell, current_deg, target),
        Cmd::Cell {
            what: args::CellCmd::Check { file },
        } => Output::answered(&crate::api::resolved_cell(&crate::config::Cell::load(&file)?)),
        Cmd::Calibrate {
            what:
                C::Camera {
                    images,
                    board,
                    fix_aspect_ratio,
                    zero_tangent,
                    fix_k3,
                    rational,
                    out,
                    force,
                },
        } => {
            let opts = crate::calibrate::camera::Options {
                fix_aspect_ratio,
                zero_tangent,
                fix_k3,
                rational,
                outlier_factor: None,
            };
            commands::calibrate_camera(&images, &board, &opts, out.as_deref(), force)
        }
        Cmd::Calibrate {
            what:
                C::HandEye {
                    samples,
                    mode,
                    out,
                    robots_dir,
                    camera,
                },
        } => commands::calibrate_hand_eye(&samples, &mode, out.as_deref(), &robots_dir, camera.as_deref()),
        Cmd::Calibrate {
            what:
                C::Plane {
                    image,
                    cell,
                    current_deg,
                    board,
                },
        } => commands::calibrate_plane(&image, &cell, &board, current_deg),
        Cmd::Calibrate {
            what: C::Background { images, out },
        } => commands::calibrate_background(&images, out.as_deref()),
        Cmd::Tune {
            images,
            cell,
            corner_tolerance_px,
        } => commands::tune(&images, &cell, corner_tolerance_px),
        Cmd::Serve(a) => commands::serve(&a),
        Cmd::Journal {
            what:
                args::JournalCmd::Export {
                    journal,
                    out,
                    since,
                    until,
                    status,
                    route,
                    cell,
                    cell_name,
                },
        } => {
            let time = |k: &str, v: &Option<String>| -> Result<Option<i64>, crate::api::Error> {
                v.as_deref()
                    .map(|s| {
                        crate::journal::parse_time_ms(s).ok_or_else(|| {
                            crate::api::Error::new(
                                crate::error::ErrorCode::BadArgument,
                                format!("--{k} `{s}`: not unix ms or an RFC 3339 UTC time"),
                            )
                        })
                    })
                    .transpose()
            };
            let q = crate::journal::Query {
                since_ms: time("since", &since)?,
                until_ms: time("until", &until)?,
                status,
                route,
                cell: cell_name,
                after_id: None,
                limit: 0,
            };
            Output::answered(&crate::api::export_journal(&journal, &q, &out, &cell)?)
        }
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
