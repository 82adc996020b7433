//! The REST API (`/api/v1`, JSON) and the live stream, one module per
//! resource, each with its own router: [`system`] (health, the OpenAPI
//! document), [`vessels`] and their commands, [`missions`] and their
//! lifecycle, [`results`] (coverage, tracks, events, reports), [`ws`].
//! The routers are `utoipa-axum` routers: a route and its documentation
//! are one thing, so the OpenAPI document cannot drift from what is served.
//!
//! Errors are `{"error": {"code", "message"}}` with 400 (malformed), 404,
//! 409 (state conflict or a boat's refusal), 413 (body too large), 422
//! (invalid values), 504 (a boat did not answer). Nothing stored changes on
//! an error.

pub mod auth;
pub mod error;
pub mod extract;
pub mod fleet;
pub mod guard;
pub mod heavy;
pub mod history;
mod legend;
pub mod metrics;
pub mod missions;
pub mod plan;
mod raster;
mod render;
pub mod results;
pub mod system;
pub mod tiles;
pub mod vessels;
pub mod ws;

use std::fmt;
use std::net::SocketAddr;
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::connect_info::ConnectInfo;
use axum::extract::{DefaultBodyLimit, FromRequestParts};
use axum::http::request::Parts;
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde_json::Value;
use tower_http::compression::CompressionLayer;
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::{DefaultMakeSpan, TraceLayer};
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

pub use error::{ApiError, ApiResult};

use crate::link::Link;
use crate::mission::Missions;
use crate::store::Store;

/// Largest request body accepted, bytes.
pub const MAX_BODY: usize = 1 << 20;

/// What every handler gets.
#[derive(Clone)]
pub struct AppState {
    /// The map's background, if the server was given one.
    pub tiles: Option<tiles::Tiles>,
    /// The low-battery alarm's level, percent.
    pub battery_low_pct: f64,
    /// The Content-Security-Policy every answer carries.
    pub csp: HeaderValue,
    pub link: Link,
    pub store: Store,
    pub missions: Missions,
    pub started: Instant,
    pub access: auth::Access,
    pub hosts: guard::HostPolicy,
    /// The pool of CPU-heavy request work.
    pub heavy: Arc<heavy::Heavy>,
    /// WebSocket figures for `/metrics`.
    pub ws: Arc<metrics::WsStats>,
    /// Cancelled when the server stops: long-lived connections end.
    pub shutdown: tokio_util::sync::CancellationToken,
}

/// Who sent a request: the peer address and the token's fingerprint (the
/// first 8 hex digits of its SHA-256, never the token), for the log.
#[derive(Clone, Debug, Default)]
pub struct Who {
    pub addr: Option<SocketAddr>,
    pub token: Option<String>,
}

impl fmt::Display for Who {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.addr {
            Some(a) => write!(f, "{a}")?,
            None => f.write_str("local")?,
        }
        match &self.token {
            Some(t) => write!(f, " token:{t}"),
            None => f.write_str(" no token"),
        }
    }
}

impl<S: Send + Sync> FromRequestParts<S> for Who {
    type Rejection = std::convert::Infallible;
    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, Self::Rejection> {
        use sha2::Digest;
        let addr = parts
            .extensions
            .get::<ConnectInfo<SocketAddr>>()
            .map(|c| c.0);
        let token = auth::offered(&parts.headers).map(|t| {
            let d = sha2::Sha256::digest(t.as_bytes());
            d[..4].iter().map(|b| format!("{b:02x}")).collect()
        });
        Ok(Who { addr, token })
    }
}

/// The bearer scheme, required everywhere but where a route says otherwise.
struct Bearer;

impl Modify for Bearer {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        let scheme = HttpBuilder::new()
            .scheme(HttpAuthScheme::Bearer)
            .description(Some(
                "the API token (printed at first start, kept in the api-token file beside the database); a WebSocket offers it as the subprotocol bearer.<token>",
            ))
            .build();
        let components = doc.components.get_or_insert_with(Default::default);
        components.add_security_scheme("bearer", SecurityScheme::Http(scheme));
        doc.security = Some(vec![utoipa::openapi::security::SecurityRequirement::new(
            "bearer",
            Vec::<String>::new(),
        )]);
    }
}

#[derive(OpenApi)]
#[openapi(
    info(title = "usv-gcs", description = "MAVLink ground-control mission service for USV fleets"),
    servers((url = "/api/v1")),
    modifiers(&Bearer),
    components(schemas(
        ws::protocol::ServerMessage,
        ws::protocol::ClientMessage,
        ws::protocol::WsAction,
        // used by query parameters, which do not register their schemas
        crate::mission::spec::GuidanceStyle,
        crate::planner::Method,
    )),
    tags(
        (name = "system", description = "health and this document"),
        (name = "vessels", description = "every boat heard, and commands to one"),
        (name = "missions", description = "drafts and the mission lifecycle"),
        (name = "results", description = "coverage, tracks, events, reports"),
        (name = "live", description = "the WebSocket stream"),
    )
)]
struct ApiDoc;

/// The API's routes and their document, from one source.
fn api() -> (Router<Arc<AppState>>, utoipa::openapi::OpenApi) {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .merge(system::router())
        .merge(metrics::router())
        .merge(vessels::router())
        .merge(fleet::router())
        .merge(tiles::router())
        .merge(missions::router())
        .merge(plan::router())
        .merge(history::router())
        .merge(results::router())
        .routes(routes!(ws::client::ws))
        .split_for_parts()
}

/// The OpenAPI 3.1 document of every route.
pub fn openapi() -> &'static Value {
    static DOC: OnceLock<Value> = OnceLock::new();
    DOC.get_or_init(|| serde_json::to_value(api().1).unwrap_or_default())
}

/// Every route as (METHOD, full path, summary), from the document.
pub fn routes() -> Vec<(String, String, String)> {
    let mut out = Vec::new();
    let Some(paths) = openapi()["paths"].as_object() else {
        return out;
    };
    for (path, item) in paths {
        for method in ["get", "put", "post", "delete", "patch"] {
            if let Some(op) = item.get(method) {
                let summary = op["summary"].as_str().unwrap_or_default().to_string();
                out.push((method.to_uppercase(), format!("/api/v1{path}"), summary));
            }
        }
    }
    out
}

/// The router with its middleware.
pub fn router(state: AppState) -> Router {
    let (api, _) = api();
    let api = api.fallback(no_route);
    let state = Arc::new(state);
    let api = api.layer(axum::middleware::from_fn_with_state(
        state.clone(),
        auth::require,
    ));
    let mut router = Router::new();
    for &(path, content_type, body) in STATIC_FILES {
        router = router.route(
            path,
            get(move || async move { static_file(content_type, body) }),
        );
    }
    router
        .route("/tiles/{z}/{x}/{y}", get(tiles::tile))
        .nest("/api/v1", api)
        .layer(DefaultBodyLimit::max(MAX_BODY))
        .layer(RequestBodyLimitLayer::new(MAX_BODY * 4))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::GATEWAY_TIMEOUT,
            Duration::from_secs(60),
        ))
        .layer(CompressionLayer::new())
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            guard::check,
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            guard::headers,
        ))
        // a handler's panic is a 500 without its text (logged in the span)
        .layer(tower_http::catch_panic::CatchPanicLayer::custom(
            |payload: Box<dyn std::any::Any + Send>| {
                error::ApiError::from_panic(payload.as_ref()).into_response()
            },
        ))
        // a span per request (method, path) at info: the lines a handler
        // logs carry it, and JSON logs name the request
        .layer(
            TraceLayer::new_for_http()
                .make_span_with(DefaultMakeSpan::new().level(tracing::Level::INFO)),
        )
        .with_state(state)
}

/// The dashboard's files (and the map library, vendored with its licence
/// under web-ui/vendor), compiled into the binary: nothing to find, and
/// nothing fetched from the network, at run time.
const STATIC_FILES: &[(&str, &str, &str)] = &[
    (
        "/",
        "text/html; charset=utf-8",
        include_str!("../../web-ui/index.html"),
    ),
    (
        "/app.js",
        "text/javascript; charset=utf-8",
        include_str!("../../web-ui/app.js"),
    ),
    (
        "/map.js",
        "text/javascript; charset=utf-8",
        include_str!("../../web-ui/map.js"),
    ),
    (
        "/plan.js",
        "text/javascript; charset=utf-8",
        include_str!("../../web-ui/plan.js"),
    ),
    (
        "/style.css",
        "text/css; charset=utf-8",
        include_str!("../../web-ui/style.css"),
    ),
    (
        "/favicon.svg",
        "image/svg+xml",
        include_str!("../../web-ui/favicon.svg"),
    ),
    (
        "/vendor/leaflet.js",
        "text/javascript; charset=utf-8",
        include_str!("../../web-ui/vendor/leaflet/leaflet.js"),
    ),
    (
        "/vendor/leaflet.css",
        "text/css; charset=utf-8",
        include_str!("../../web-ui/vendor/leaflet/leaflet.css"),
    ),
];

/// A file of the dashboard.
fn static_file(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, HeaderValue::from_static(content_type)),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-cache")),
        ],
        body,
    )
        .into_response()
}

async fn no_route(method: Method, uri: axum::http::Uri) -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "no_route",
        format!("no route for {method} {uri}"),
    )
}
