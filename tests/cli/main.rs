//! The `workcell` binary as a user runs it: the commands' JSON on stdout and exit codes, batch runs
//! and reports, `serve` on a real listener (`commands`); and the browser console in Debian's headless
//! Chromium against `workcell serve` (`console`).

mod commands;
/// The browser console, in headless Chromium.
mod console;
