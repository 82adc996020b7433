//! What every response carries and every request must show before a
//! handler sees it: the browser security headers (a strict
//! Content-Security-Policy with no inline script), a `Host` this server
//! answers to (against DNS rebinding: a hostile page whose name resolves to
//! 127.0.0.1 sends its own name), and for the WebSocket an `Origin` of this
//! server or of the allow-list (a browser sends cookies and no CORS check
//! applies to WebSockets, so the origin is the only thing that tells a
//! hostile page from the dashboard).

use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::{ApiError, AppState};

/// The dashboard loads only its own files and talks only to its own origin.
pub const CSP: &str = "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'";

/// Names and origins a request may come with besides this machine's.
#[derive(Clone, Debug, Default)]
pub struct HostPolicy {
    /// Host names (without port) the server is reached by, e.g. `gcs.lan`.
    pub hosts: Vec<String>,
    /// Origins (`scheme://host[:port]`) a WebSocket may be opened from.
    pub origins: Vec<String>,
}

impl HostPolicy {
    /// `Host` is an IP literal, `localhost` (or a `.localhost` name, which
    /// resolves only to loopback) or a configured name.
    pub fn host_ok(&self, host: &str) -> bool {
        let name = host_name(host);
        if name.is_empty() {
            return false;
        }
        name.parse::<std::net::IpAddr>().is_ok()
            || name.eq_ignore_ascii_case("localhost")
            || name.to_ascii_lowercase().ends_with(".localhost")
            || self.hosts.iter().any(|h| h.eq_ignore_ascii_case(name))
    }

    /// A WebSocket's `Origin`: none (not a browser), the same host and port
    /// as the request's `Host`, or one of the allow-list.
    pub fn origin_ok(&self, origin: Option<&str>, host: Option<&str>) -> bool {
        let Some(origin) = origin else { return true };
        if self
            .origins
            .iter()
            .any(|o| o.trim_end_matches('/').eq_ignore_ascii_case(origin))
        {
            return true;
        }
        let authority = origin
            .strip_prefix("http://")
            .or_else(|| origin.strip_prefix("https://"));
        matches!((authority, host), (Some(a), Some(h)) if a.eq_ignore_ascii_case(h))
    }
}

/// The host name of a `Host` value: without the port, IPv6 without brackets.
fn host_name(host: &str) -> &str {
    let host = host.trim();
    if let Some(rest) = host.strip_prefix('[') {
        return rest.split(']').next().unwrap_or("");
    }
    match host.rsplit_once(':') {
        Some((name, port)) if port.chars().all(|c| c.is_ascii_digit()) => name,
        _ => host,
    }
}

fn header_str(h: &HeaderMap, name: header::HeaderName) -> Option<&str> {
    h.get(name).and_then(|v| v.to_str().ok())
}

/// Refuses a request for a host this server is not, and a WebSocket from a
/// foreign origin, before anything else runs.
pub async fn check(State(s): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    let host = header_str(req.headers(), header::HOST);
    if let Some(h) = host
        && !s.hosts.host_ok(h)
    {
        return ApiError::new(
            StatusCode::MISDIRECTED_REQUEST,
            "host_not_allowed",
            "this server does not answer to that host name (start it with --allow-host NAME to add one)",
        )
        .into_response();
    }
    let upgrade = req.headers().contains_key(header::UPGRADE);
    if upgrade
        && !s
            .hosts
            .origin_ok(header_str(req.headers(), header::ORIGIN), host)
    {
        return ApiError::new(
            StatusCode::FORBIDDEN,
            "origin_not_allowed",
            "a WebSocket from another origin (start the server with --allow-origin ORIGIN to allow one)",
        )
        .into_response();
    }
    next.run(req).await
}

/// Adds the security headers to every response.
/// The policy, with a tile server's origin allowed for images when the
/// map's background comes from one.
pub fn csp(tiles_from: Option<&str>) -> HeaderValue {
    match tiles_from {
        Some(o) => {
            HeaderValue::from_str(&CSP.replace("img-src 'self'", &format!("img-src 'self' {o}")))
                .unwrap_or(HeaderValue::from_static(CSP))
        }
        None => HeaderValue::from_static(CSP),
    }
}

pub async fn headers(State(s): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    let mut r = next.run(req).await;
    let h = r.headers_mut();
    h.insert(header::CONTENT_SECURITY_POLICY, s.csp.clone());
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hosts_and_origins() {
        let p = HostPolicy {
            hosts: vec!["gcs.lan".into()],
            origins: vec!["https://ops.example".into()],
        };
        for ok in [
            "127.0.0.1:8080",
            "localhost:8080",
            "LOCALHOST",
            "[::1]:8080",
            "10.1.2.3",
            "gcs.lan:8080",
            "app.localhost:80",
        ] {
            assert!(p.host_ok(ok), "{ok}");
        }
        for bad in [
            "evil.example",
            "evil.example:8080",
            "localhost.evil.example",
            "",
            "gcs.lan.evil",
        ] {
            assert!(!p.host_ok(bad), "{bad}");
        }
        assert!(p.origin_ok(None, Some("127.0.0.1:8080")));
        assert!(p.origin_ok(Some("http://127.0.0.1:8080"), Some("127.0.0.1:8080")));
        assert!(p.origin_ok(Some("https://ops.example"), Some("127.0.0.1:8080")));
        assert!(!p.origin_ok(Some("http://evil.example"), Some("127.0.0.1:8080")));
        assert!(!p.origin_ok(Some("http://127.0.0.1:9999"), Some("127.0.0.1:8080")));
        assert!(!p.origin_ok(Some("null"), Some("127.0.0.1:8080")));
    }
}
