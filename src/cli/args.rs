//! The command line as clap parses it: the commands, each with the flags its file in `commands/`
//! defines (raw strings and paths; validated by the commands).

use super::commands::{
    analyze, batch, calibrate, cell, fk, fuzzy, grip, ik, journal, locate, pick, render, serve, tune,
};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "workcell", version, about = "Vision-guided robot workcell")]
pub struct Cli {
    #[command(subcommand)]
    pub cmd: Cmd,
}

#[derive(Subcommand)]
pub enum Cmd {
    /// Forward kinematics: joint values → ^base T_flange.
    Fk(fk::FkArgs),
    /// Inverse kinematics: ^base T_flange → every joint solution, ranked.
    Ik(ik::IkArgs),
    /// Evaluate a fuzzy controller (TOML, .fis, .fll or .fcl; a gripper file's controller), or
    /// convert it with --export.
    Fuzzy(fuzzy::FuzzyArgs),
    /// The fuzzy gripper command for a part.
    Grip(grip::GripArgs),
    /// Analyse an image: blobs, recognised parts with camera_from_object, warnings.
    Analyze(analyze::AnalyzeArgs),
    /// Locate tags (poses, ambiguity, σ), tag bundles and parts in an image. The overrides change
    /// those settings of the one cell given (its other settings stay); a cell without parts runs
    /// no part analysis (calibration/cells/tags_only.toml).
    Locate(locate::LocateArgs),
    /// Render ground-truth scenes: images plus one JSON sidecar each.
    Render(render::RenderArgs),
    /// Run an image set: every image planned and compared with its truth; one JSON line per image
    /// (--out), a summary on stdout. Exit 0 when every image meets its tolerances, 1 when some do not,
    /// 2 on a bad set or cell. With --merge: join shard outputs; with --compare: what changed.
    Batch(batch::BatchArgs),
    /// The fastest tag-detector settings that still find every tag at the same corners on these
    /// images of the cell (against decimate 1, min_white_black_diff 5, the whole image).
    Tune(tune::TuneArgs),
    /// Plan a pick: target, hand pose, joint targets (rad and deg, all ranked solutions), gripper command.
    Pick(pick::PickArgs),
    /// Cell files: `cell check FILE` validates one and prints it resolved, defaults included.
    Cell {
        #[command(subcommand)]
        what: cell::CellCmd,
    },
    /// Calibrations: camera intrinsics, hand-eye, work plane.
    Calibrate {
        #[command(subcommand)]
        what: calibrate::CalibrateCmd,
    },
    /// The pick journal (`serve --journal`): `journal export` writes its rows as a batch set.
    Journal {
        #[command(subcommand)]
        what: journal::JournalCmd,
    },
    /// Serve HTTP.
    Serve(serve::ServeArgs),
}
