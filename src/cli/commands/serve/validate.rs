//! `workcell serve`'s flags checked in one place (as ripgrep's `HiArgs` are made from its
//! `LowArgs`): the parsed [`ServeArgs`] → the service's [`Settings`] and the other inputs `serve`
//! starts with. Every check of a flag is here; a bad flag is `BAD_ARGUMENT`, a bad cell file
//! `BAD_CONFIG` (the cell is loaded and validated before the port opens).

use super::ServeArgs;
use crate::api::Error;
use crate::config::Cell;
use crate::error::ErrorCode;
use crate::service::Settings;
use std::net::SocketAddr;
use std::time::Duration;

/// What `serve` starts from, every flag checked.
pub(super) struct ServeInputs {
    /// `--bind`.
    pub addr: SocketAddr,
    /// `--cell`, loaded and validated.
    pub cell: Cell,
    /// The service's settings; `warnings` are printed before it starts.
    pub settings: Settings,
    /// `--watch-s` (0.05–3600 s), None when off.
    pub watch: Option<Duration>,
}

fn bad(m: String) -> Error {
    Error::new(ErrorCode::BadArgument, m)
}

/// `serve`'s flags checked, in this order: `--bind` an address:port; the limits and timeouts
/// positive; `--plc-timeout-ms` 1–9999; `--plc-replay-s` 1–86400; then the cell file loaded and
/// validated; `WORKCELL_TOKEN` read (a bind beyond loopback without it is a warning).
pub(super) fn validate(a: &ServeArgs) -> Result<ServeInputs, Error> {
    let addr: SocketAddr = a
        .bind
        .parse()
        .map_err(|_| bad(format!("--bind `{}` is not an address:port", a.bind)))?;
    check_limits(a)?;
    let cell = Cell::load(&a.cell)?;
    let token = std::env::var("WORKCELL_TOKEN").ok().filter(|t| !t.is_empty());
    let watch = (a.watch_s.is_finite() && a.watch_s > 0.0)
        .then(|| Duration::from_secs_f64(a.watch_s.clamp(0.05, 3600.0)));
    Ok(ServeInputs {
        addr,
        cell,
        settings: settings(a, addr, token),
        watch,
    })
}

/// The sizes, counts and timeouts positive; the PLC's time limit and replay window in range.
fn check_limits(a: &ServeArgs) -> Result<(), Error> {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !(positive(a.timeout_s) && positive(a.header_timeout_s) && positive(a.body_timeout_s))
        || a.workers == Some(0)
        || a.body_limit_mib == 0
        || a.max_connections == 0
        || a.max_inflight_body_mib == 0
    {
        return Err(bad(
            "--workers, --body-limit-mib, --timeout-s, --max-connections, --header-timeout-s, --body-timeout-s and --max-inflight-body-mib must be positive"
                .into(),
        ));
    }
    if !(1..=crate::api::MS_SATURATE).contains(&a.plc_timeout_ms) {
        return Err(bad(format!(
            "--plc-timeout-ms must be 1–{}, got {}",
            crate::api::MS_SATURATE,
            a.plc_timeout_ms
        )));
    }
    if !(a.plc_replay_s.is_finite() && (1.0..=86_400.0).contains(&a.plc_replay_s)) {
        return Err(bad(format!(
            "--plc-replay-s must be 1–86400, got {}",
            a.plc_replay_s
        )));
    }
    Ok(())
}

/// The service's settings from the checked flags (defaults for the flags not given); a warning
/// when bound beyond loopback without a token.
fn settings(a: &ServeArgs, addr: SocketAddr, token: Option<String>) -> Settings {
    let d = Settings::default();
    let mut warnings = Vec::new();
    if token.is_none() && !addr.ip().is_loopback() {
        warnings.push(format!(
            "bound to {addr} beyond loopback without WORKCELL_TOKEN: anyone on the network can post picks and calibrations"
        ));
    }
    let secs = |s: f64| Duration::from_secs_f64(s.min(3600.0));
    Settings {
        token,
        warnings,
        loopback_only: addr.ip().is_loopback(),
        allowed_hosts: a.allow_hosts.clone(),
        workers: a.workers.unwrap_or(d.workers),
        queue: a.queue.unwrap_or(d.queue),
        body_limit_bytes: a.body_limit_mib.saturating_mul(1 << 20),
        timeout: secs(a.timeout_s),
        access_log: true,
        allow_unauthenticated_writes: a.allow_unauthenticated_writes,
        max_connections: a.max_connections,
        max_connections_per_client: a.max_connections_per_client.max(1),
        header_read_timeout: secs(a.header_timeout_s),
        body_idle_timeout: secs(a.body_timeout_s),
        max_inflight_body_bytes: a.max_inflight_body_mib.saturating_mul(1 << 20),
        plc_timeout: Duration::from_millis(a.plc_timeout_ms),
        plc_replay_max_age: Duration::from_secs_f64(a.plc_replay_s),
        record_dir: a.record.clone(),
        record_max_bytes: a.record_max_mib.saturating_mul(1 << 20),
        journal: a
            .journal
            .as_ref()
            .map(|j| crate::journal::beside_cell(j.as_deref(), &a.cell)),
        cell_name: a.cell_name.clone(),
        journal_retention: crate::journal::Retention {
            max_age_days: a.journal_max_age_days.max(0.0),
            max_rows: a.journal_max_rows.max(1),
            max_mib: a.journal_max_mib,
        },
    }
}
