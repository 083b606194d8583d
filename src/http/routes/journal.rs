//! `GET /v1/journal?since=…&until=…&status=…&route=…&cell=…&limit=…`: journaled pick answers,
//! oldest first (every cell's in the journal, or `cell`'s) (token-guarded; `serve --journal`). `since` / `until`: unix milliseconds or an RFC 3339 UTC
//! time (`2026-12-17T14:03:00Z`, fractions allowed). Without a journal: 404 `NOT_FOUND`.
//!
//! A page is read and rendered on a blocking thread, row by row, and stops at [`MAX_PAGE_BYTES`]
//! (`count` says how many rows came; ask again from `last_time_ms`); at most two pages are made at
//! once, so many large pages cannot stall the runtime or grow the process.

use super::super::error::ApiError;
use super::super::state::AppState;
use crate::error::ErrorCode;
use axum::extract::{Query, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde_json::{json, Value};

routes! {
    get "/v1/journal" => journal,
}

/// Rows a request gets when it names no `limit`.
const DEFAULT_LIMIT: usize = 100;

async fn journal(
    State(st): State<AppState>,
    Query(q): Query<Vec<(String, String)>>,
) -> Result<Response, ApiError> {
    let Some(j) = st.journal().cloned() else {
        return Err(ApiError::new(
            ErrorCode::NotFound,
            "this service keeps no journal: start it with --journal PATH",
        ));
    };
    let bad = |k: &str, v: &str| ApiError::new(ErrorCode::BadArgument, format!("`{k}`: `{v}` is not valid"));
    let mut query = crate::journal::Query {
        limit: DEFAULT_LIMIT,
        ..Default::default()
    };
    for (k, v) in q {
        match k.as_str() {
            "since" => query.since_ms = Some(crate::journal::parse_time_ms(&v).ok_or_else(|| bad(&k, &v))?),
            "until" => query.until_ms = Some(crate::journal::parse_time_ms(&v).ok_or_else(|| bad(&k, &v))?),
            "status" => query.status = Some(v),
            "cell" => query.cell = Some(v),
            "route" => {
                if !["pick", "plc", "modbus", "batch"].contains(&v.as_str()) {
                    return Err(bad(&k, &v));
                }
                query.route = Some(v)
            }
            "limit" => {
                query.limit = v
                    .parse::<usize>()
                    .ok()
                    .filter(|n| (1..=crate::journal::MAX_LIMIT).contains(n))
                    .ok_or_else(|| bad(&k, &v))?
            }
            _ => {
                return Err(ApiError::new(
                    ErrorCode::BadArgument,
                    format!("unknown parameter `{k}`"),
                ))
            }
        }
    }
    // At most PAGES_AT_ONCE pages are read and rendered at once (each up to MAX_PAGE_BYTES),
    // off the async runtime; the others wait, within the request time limit.
    let permit = tokio::time::timeout(st.settings().timeout, PAGES.clone().acquire_owned())
        .await
        .map_err(|_| {
            ApiError::new(
                ErrorCode::Overloaded,
                "too many journal pages at once; retry later",
            )
        })?
        .map_err(|e| ApiError::new(ErrorCode::Internal, format!("journal pages: {e}")))?;
    let body = tokio::task::spawn_blocking(move || {
        let rows = j
            .query(&query)
            .map_err(|e| ApiError::new(e.code(), e.to_string()))?;
        Ok::<_, ApiError>(page(&rows, MAX_PAGE_BYTES))
    })
    .await
    .map_err(|e| ApiError::new(ErrorCode::Internal, format!("journal query: {e}")))??;
    drop(permit);
    Ok(([(header::CONTENT_TYPE, "application/json")], body).into_response())
}

/// Journal pages read and rendered at once.
const PAGES_AT_ONCE: usize = 2;
static PAGES: std::sync::LazyLock<std::sync::Arc<tokio::sync::Semaphore>> =
    std::sync::LazyLock::new(|| std::sync::Arc::new(tokio::sync::Semaphore::new(PAGES_AT_ONCE)));

/// A page's JSON stops growing past this: the rows after it come with the next page.
pub const MAX_PAGE_BYTES: usize = 8 << 20;

/// The page's JSON, row by row (never the whole page as a value tree): the rows that fit in
/// `max_bytes` (at least one), `count` of them, and the last one's time.
fn page(rows: &[crate::journal::Row], max_bytes: usize) -> Vec<u8> {
    let parse = |s: &str| serde_json::from_str::<Value>(s).unwrap_or_else(|_| Value::String(s.to_string()));
    let mut out = Vec::from(&b"{\"rows\":["[..]);
    let (mut count, mut last) = (0usize, None);
    for r in rows {
        if count > 0 && out.len() > max_bytes {
            break;
        }
        let mut v = serde_json::to_value(r).unwrap_or(Value::Null);
        if let Some(o) = v.as_object_mut() {
            o.insert("request".into(), parse(&r.record.request));
            o.insert("answer".into(), parse(&r.record.answer));
            o.insert("config_files".into(), parse(&r.record.config_files));
        }
        if count > 0 {
            out.push(b',');
        }
        let _ = serde_json::to_writer(&mut out, &v);
        (count, last) = (count + 1, Some(r.record.time_ms));
    }
    let tail = json!({"count": count, "last_time_ms": last}).to_string();
    out.extend_from_slice(b"],");
    out.extend_from_slice(&tail.as_bytes()[1..]);
    out
}
