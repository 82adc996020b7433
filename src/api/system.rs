//! The service itself: health and this API's OpenAPI document.

use std::sync::Arc;

use axum::Json;
use axum::extract::State;
use serde::Serialize;
use serde_json::Value;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::AppState;
use crate::store::StoreHealth;

type S = State<Arc<AppState>>;

pub fn router() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new()
        .routes(routes!(health))
        .routes(routes!(openapi_json))
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    /// `ok`, or `degraded` while the store cannot be written.
    pub status: String,
    pub version: String,
    pub uptime_s: f64,
    /// Reads are open without the token (`--public-reads`); commands need it.
    pub public_reads: bool,
    /// Vehicles heard.
    pub vehicles: usize,
    pub store: StoreHealth,
    /// The link's counters (frames, loss, signing, conflicts).
    #[schema(value_type = Object)]
    pub link: Value,
}

/// Service health: link, store, uptime (no token needed).
#[utoipa::path(get, path = "/health", tag = "system", security(()),
    responses((status = 200, body = Health)))]
async fn health(State(s): S) -> Json<Health> {
    let h = s.store.health();
    Json(Health {
        status: if h.ok { "ok" } else { "degraded" }.into(),
        version: env!("CARGO_PKG_VERSION").into(),
        uptime_s: s.started.elapsed().as_secs_f64(),
        public_reads: s.access.public_reads,
        vehicles: s.link.vehicles().len(),
        store: h,
        link: serde_json::to_value(s.link.stats()).unwrap_or_default(),
    })
}

/// This document (OpenAPI 3.1).
#[utoipa::path(get, path = "/openapi.json", tag = "system",
    responses((status = 200, description = "the OpenAPI document", body = Object)))]
async fn openapi_json() -> Json<Value> {
    Json(super::openapi().clone())
}
