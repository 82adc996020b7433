//! Request extractors with our rejections: path ids that are 404 when they
//! are not numbers, query strings and JSON bodies that are 422/400 with a
//! message, and a body size that is 413.

use std::collections::HashMap;

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Path, Query, Request};
use axum::http::StatusCode;
use axum::http::request::Parts;
use serde::de::DeserializeOwned;

use super::MAX_BODY;
use super::error::ApiError;

/// The named path parameter, or a 404 that names it.
async fn param(parts: &mut Parts, name: &str) -> Result<String, ApiError> {
    let Path(map) = Path::<HashMap<String, String>>::from_request_parts(parts, &())
        .await
        .map_err(|e| ApiError::not_found(e.body_text()))?;
    map.get(name)
        .cloned()
        .ok_or_else(|| ApiError::internal(format!("route has no {{{name}}}")))
}

/// `{id}` of a mission route.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MissionId(pub i64);

impl<S: Send + Sync> FromRequestParts<S> for MissionId {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, ApiError> {
        let raw = param(parts, "id").await?;
        raw.parse()
            .map(MissionId)
            .map_err(|_| ApiError::not_found(format!("mission {raw:?} is not an id")))
    }
}

/// `{id}` of an obligation route.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ObligationId(pub i64);

impl<S: Send + Sync> FromRequestParts<S> for ObligationId {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, ApiError> {
        let raw = param(parts, "id").await?;
        raw.parse()
            .map(ObligationId)
            .map_err(|_| ApiError::not_found(format!("obligation {raw:?} is not an id")))
    }
}

/// `{sysid}` of a vessel route.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SysId(pub u8);

impl SysId {
    pub fn parse(raw: &str) -> Result<SysId, ApiError> {
        raw.parse()
            .map(SysId)
            .map_err(|_| ApiError::not_found(format!("vessel {raw:?} is not a system id")))
    }
}

impl<S: Send + Sync> FromRequestParts<S> for SysId {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, ApiError> {
        SysId::parse(&param(parts, "sysid").await?)
    }
}

/// A query string, or a 422 that says what was wrong with it.
pub struct Q<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for Q<T> {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, s: &S) -> Result<Self, ApiError> {
        Query::<T>::from_request_parts(parts, s)
            .await
            .map(|Query(q)| Q(q))
            .map_err(|e| ApiError::invalid(e.body_text()))
    }
}

/// The raw body, or a 413 (over [`MAX_BODY`]) / 400.
pub struct RawBody(pub Bytes);

impl<S: Send + Sync> FromRequest<S> for RawBody {
    type Rejection = ApiError;
    async fn from_request(req: Request, s: &S) -> Result<Self, ApiError> {
        Bytes::from_request(req, s).await.map(RawBody).map_err(|e| {
            if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                ApiError::new(
                    StatusCode::PAYLOAD_TOO_LARGE,
                    "too_large",
                    format!("request body over {MAX_BODY} bytes"),
                )
            } else {
                ApiError::malformed(e.body_text())
            }
        })
    }
}

/// A JSON body: 400 when it is not JSON, 422 when it is the wrong shape.
pub struct JsonBody<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for JsonBody<T> {
    type Rejection = ApiError;
    async fn from_request(req: Request, s: &S) -> Result<Self, ApiError> {
        let RawBody(bytes) = RawBody::from_request(req, s).await?;
        parse_json(&bytes).map(JsonBody)
    }
}

/// A JSON body already read: 400 when it is not JSON, 422 when it is the
/// wrong shape (for handlers that check other things first).
pub fn parse_json<T: DeserializeOwned>(bytes: &Bytes) -> Result<T, ApiError> {
    let v: serde_json::Value =
        serde_json::from_slice(bytes).map_err(|e| ApiError::malformed(format!("not JSON: {e}")))?;
    serde_json::from_value(v).map_err(|e| ApiError::invalid(e.to_string()))
}
