//! The API's one error type: a status, a stable code and a message for
//! people, answered as `{"error": {"code", "message"}}`; and the mapping of
//! every lower error to it, in one place.

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::link::CommandError;
use crate::mission::MissionError;
use crate::mission::spec::SpecError;
use crate::store::StoreError;

/// An API error: status, a stable code and a message for people.
#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
}

/// What an error answers.
#[derive(Debug, Serialize, ToSchema)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct ErrorDetail {
    /// Stable: malformed, invalid, not_found, no_route, conflict,
    /// vessel_refused, vessel_lost, vessel_timeout, send_failed, too_large,
    /// unauthorized, forbidden, store_unavailable, internal.
    pub code: String,
    pub message: String,
}

pub type ApiResult<T> = Result<T, ApiError>;

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        ApiError {
            status,
            code,
            message: message.into(),
        }
    }

    pub fn not_found(message: impl Into<String>) -> Self {
        ApiError::new(StatusCode::NOT_FOUND, "not_found", message)
    }

    pub fn conflict(message: impl Into<String>) -> Self {
        ApiError::new(StatusCode::CONFLICT, "conflict", message)
    }

    pub fn invalid(message: impl Into<String>) -> Self {
        ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid", message)
    }

    pub fn malformed(message: impl Into<String>) -> Self {
        ApiError::new(StatusCode::BAD_REQUEST, "malformed", message)
    }

    pub fn internal(message: impl Into<String>) -> Self {
        ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", message)
    }

    pub fn body(&self) -> ErrorBody {
        ErrorBody {
            error: ErrorDetail {
                code: self.code.to_string(),
                message: self.message.clone(),
            },
        }
    }
}

impl ApiError {
    /// A request the server failed on its own account (a panic in its
    /// handler or its heavy work): a 500 that says so and nothing of why —
    /// `what`, the panic's text, is logged with the request's span, never
    /// sent (it names our code, and may quote the upload).
    pub fn failed_inside(what: &str) -> Self {
        tracing::error!(panic = %what, "a request failed inside the server");
        ApiError::internal("the server failed on this request; the reason is in its log")
    }

    /// [`Self::failed_inside`] for a caught panic's payload.
    pub fn from_panic(payload: &(dyn std::any::Any + Send)) -> Self {
        let what = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("(no message)");
        ApiError::failed_inside(what)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.status, Json(self.body())).into_response()
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        tracing::error!(error = %e, "store");
        ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "store_unavailable",
            e.to_string(),
        )
    }
}

impl From<SpecError> for ApiError {
    fn from(e: SpecError) -> Self {
        if e.syntax {
            ApiError::malformed(e.to_string())
        } else {
            ApiError::invalid(e.to_string())
        }
    }
}

impl From<MissionError> for ApiError {
    fn from(e: MissionError) -> Self {
        match e {
            MissionError::NotFound(_) => ApiError::not_found(e.to_string()),
            MissionError::Conflict(m) => ApiError::conflict(m),
            MissionError::Vessel(m) => ApiError::new(StatusCode::CONFLICT, "vessel_refused", m),
            MissionError::Invalid(s) => s.into(),
            MissionError::Store(s) => s.into(),
            MissionError::Internal(m) => ApiError::internal(m),
        }
    }
}

impl From<CommandError> for ApiError {
    fn from(e: CommandError) -> Self {
        let (status, code) = match &e {
            CommandError::UnknownVehicle(_) => (StatusCode::NOT_FOUND, "not_found"),
            CommandError::Lost(_) => (StatusCode::CONFLICT, "vessel_lost"),
            CommandError::Denied { .. } | CommandError::NotConfirmed { .. } => {
                (StatusCode::CONFLICT, "vessel_refused")
            }
            CommandError::TimedOut { .. } => (StatusCode::GATEWAY_TIMEOUT, "vessel_timeout"),
            CommandError::Send(_) => (StatusCode::BAD_GATEWAY, "send_failed"),
            CommandError::Fence { .. } => (StatusCode::CONFLICT, "vessel_refused"),
        };
        ApiError::new(status, code, e.to_string())
    }
}
