//! Kinematics and the gripper: `/v1/fk`, `/v1/ik`, `/v1/gripper`.

use super::super::error::ApiError;
use super::super::extract::JsonBody;
use super::super::state::AppState;
use crate::api;
use axum::extract::State;
use axum::Json;

routes! {
    post "/v1/fk" => fk,
    post "/v1/ik" => ik,
    post "/v1/gripper" => gripper,
}

async fn fk(
    State(st): State<AppState>,
    JsonBody(r): JsonBody<api::FkRequest>,
) -> Result<Json<api::FkAnswer>, ApiError> {
    Ok(Json(api::fk(&st.cell(), &r)?))
}

async fn ik(
    State(st): State<AppState>,
    JsonBody(r): JsonBody<api::IkRequest>,
) -> Result<Json<api::IkAnswer>, ApiError> {
    Ok(Json(st.on_pool(move |cell, _| api::ik(cell, &r)).await?))
}

async fn gripper(
    State(st): State<AppState>,
    JsonBody(r): JsonBody<api::GripRequest>,
) -> Result<Json<api::GripAnswer>, ApiError> {
    Ok(Json(api::grip(&st.cell(), &r)?))
}
