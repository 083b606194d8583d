//! `GET /v1/journal?since=…&until=…&status=…&route=…&cell=…&limit=…`: journaled pick answers,
//! oldest first (every cell's in the journal, or `cell`'s) (token-guarded; `serve --journal`). `since` / `until`: unix milliseconds or an RFC 3339 UTC
//! time (`2026-12-17T14:03:00Z`, fractions allowed). Without a journal: 404 `NOT_FOUND`.

use super::super::error::ApiError;
use super::super::state::AppState;
use crate::error::ErrorCode;
use axum::extract::{Query, State};
use axum::Json;
use serde_json::{json, Value};

routes! {
    get "/v1/journal" => journal,
}

/// Rows a request gets when it names no `limit`.
const DEFAULT_LIMIT: usize = 100;

async fn journal(
    State(st): State<AppState>,
    Query(q): Query<Vec<(String, String)>>,
) -> Result<Json<Value>, ApiError> {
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
    let rows = tokio::task::spawn_blocking(move || j.query(&query))
        .await
        .map_err(|e| ApiError::new(ErrorCode::Internal, format!("journal query: {e}")))?
        .map_err(|e| ApiError::new(e.code(), e.to_string()))?;
    let parse = |s: &str| serde_json::from_str::<Value>(s).unwrap_or_else(|_| Value::String(s.to_string()));
    let out: Vec<Value> = rows
        .iter()
        .map(|r| {
            let mut v = serde_json::to_value(r).unwrap_or(Value::Null);
            if let Some(o) = v.as_object_mut() {
                o.insert("request".into(), parse(&r.record.request));
                o.insert("answer".into(), parse(&r.record.answer));
                o.insert("config_files".into(), parse(&r.record.config_files));
            }
            v
        })
        .collect();
    let next = rows.last().map(|r| r.record.time_ms);
    Ok(Json(
        json!({"count": out.len(), "rows": out, "last_time_ms": next}),
    ))
}
