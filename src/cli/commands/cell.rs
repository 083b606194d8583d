//! `workcell cell check`: a cell file validated and printed resolved.

use crate::api::Error;
use crate::cli::Output;
use clap::Subcommand;
use std::path::PathBuf;

#[derive(Subcommand)]
pub(crate) enum CellCmd {
    /// Load and validate a cell file; print every setting as it takes effect (exit 2 with the file
    /// and key when it is invalid).
    Check { file: PathBuf },
}

pub(crate) fn exec(what: CellCmd) -> Result<Output, Error> {
    match what {
        CellCmd::Check { file } => {
            Output::answered(&crate::api::resolved_cell(&crate::config::Cell::load(&file)?))
        }
    }
}
