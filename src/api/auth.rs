//! Bearer-token access to the API. The token comes from configuration or is
//! generated on first start and kept beside the database (mode 0600). Every
//! `/api/v1` route needs it — state-changing ones always, read-only ones
//! unless `public_reads` — except `health`. The dashboard's own files are
//! public (it asks for the token). A WebSocket, which a browser cannot give
//! headers, offers it as the subprotocol `bearer.<token>` beside `usv-gcs`.
//! The token is never logged nor returned by the API.

use std::io::{Read, Write};
use std::path::Path;
use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::{ApiError, AppState};

/// The WebSocket subprotocol the server selects.
pub const WS_PROTOCOL: &str = "usv-gcs";

/// Who may do what.
#[derive(Clone)]
pub struct Access {
    token: Arc<str>,
    /// GET requests without a token are allowed.
    pub public_reads: bool,
}

impl std::fmt::Debug for Access {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Access")
            .field("token", &"<redacted>")
            .field("public_reads", &self.public_reads)
            .finish()
    }
}

impl Access {
    pub fn new(token: &str, public_reads: bool) -> Self {
        Access {
            token: Arc::from(token),
            public_reads,
        }
    }

    /// Constant-time comparison with the token.
    pub fn accepts(&self, given: &str) -> bool {
        let (a, b) = (self.token.as_bytes(), given.as_bytes());
        a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
    }
}

/// The token file beside the database: read it, or create it with a new
/// random token (returned with `true` so the caller prints it once).
pub fn load_or_create_token(path: &Path) -> std::io::Result<(String, bool)> {
    load_or_create_secret(path, 32)
}

/// A private file holding a secret of `bytes` random bytes in hex: read
/// it, or create it (0600) and say so with `true`.
pub fn load_or_create_secret(path: &Path, bytes: usize) -> std::io::Result<(String, bool)> {
    if let Ok(t) = std::fs::read_to_string(path) {
        let t = t.trim().to_string();
        if t.len() >= 16 {
            return Ok((t, false));
        }
    }
    let mut raw = vec![0u8; bytes];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut raw)?;
    let token: String = raw.iter().map(|b| format!("{b:02x}")).collect();
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir)?;
    }
    let mut opts = std::fs::OpenOptions::new();
    opts.write(true).create(true).truncate(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.mode(0o600);
    }
    let mut f = opts.open(path)?;
    // an existing (short) file keeps its old mode on open: make it private
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        f.set_permissions(std::fs::Permissions::from_mode(0o600))?;
    }
    f.set_len(0)?;
    f.write_all(token.as_bytes())?;
    f.sync_all()?;
    Ok((token, true))
}

/// The token of an `Authorization: Bearer <token>` header (the scheme is
/// case-insensitive, RFC 7235).
pub fn header_token(headers: &axum::http::HeaderMap) -> Option<&str> {
    let v = headers.get(header::AUTHORIZATION)?.to_str().ok()?.trim();
    let (scheme, rest) = v.split_once(' ')?;
    scheme
        .eq_ignore_ascii_case("bearer")
        .then(|| rest.trim())
        .filter(|t| !t.is_empty())
}

/// The token a request offers, in its header or (WebSocket) subprotocol.
pub fn offered(headers: &axum::http::HeaderMap) -> Option<&str> {
    header_token(headers).or_else(|| ws_token(headers))
}

fn bearer(req: &Request) -> Option<&str> {
    offered(req.headers())
}

/// The token a WebSocket client offers: `Sec-WebSocket-Protocol: usv-gcs, bearer.<token>`.
pub fn ws_token(headers: &axum::http::HeaderMap) -> Option<&str> {
    headers
        .get(header::SEC_WEBSOCKET_PROTOCOL)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| {
            v.split(',')
                .map(str::trim)
                .find_map(|p| p.strip_prefix("bearer."))
        })
}

/// The middleware in front of `/api/v1`.
pub async fn require(State(s): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    // inside the nested router the path has lost its /api/v1 prefix
    let path = req.uri().path();
    let open = path == "/health"
        || path == "/api/v1/health"
        || (s.access.public_reads && req.method() == Method::GET);
    if open || bearer(&req).is_some_and(|t| s.access.accepts(t)) {
        return next.run(req).await;
    }
    let mut r = ApiError::new(
        StatusCode::UNAUTHORIZED,
        "unauthorized",
        "a bearer token is required: Authorization: Bearer <token> (printed at first start, kept in the api-token file beside the database)",
    )
    .into_response();
    r.headers_mut()
        .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_file_is_private_and_stable() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("api-token");
        let (t, new) = load_or_create_token(&p).unwrap();
        assert!(new && t.len() == 64);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            assert_eq!(
                std::fs::metadata(&p).unwrap().permissions().mode() & 0o777,
                0o600
            );
        }
        let (t2, new2) = load_or_create_token(&p).unwrap();
        assert_eq!((t2, new2), (t.clone(), false));
        // a short token in a world-readable file is replaced, and the file made private
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let q = dir.path().join("short-token");
            std::fs::write(&q, "short").unwrap();
            std::fs::set_permissions(&q, std::fs::Permissions::from_mode(0o644)).unwrap();
            let (t3, new3) = load_or_create_token(&q).unwrap();
            assert!(new3 && t3.len() == 64);
            assert_eq!(
                std::fs::metadata(&q).unwrap().permissions().mode() & 0o777,
                0o600
            );
        }
        let a = Access::new(&t, false);
        assert!(a.accepts(&t));
        assert!(!a.accepts("nope"));
        assert!(!format!("{a:?}").contains(&t));
    }

    #[test]
    fn bearer_scheme_is_case_insensitive() {
        let mut h = axum::http::HeaderMap::new();
        for v in ["Bearer abc", "bearer abc", "BEARER  abc ", "bEaReR abc"] {
            h.insert(header::AUTHORIZATION, HeaderValue::from_str(v).unwrap());
            assert_eq!(header_token(&h), Some("abc"), "{v}");
        }
        for v in ["Basic abc", "Bearer", "Bearerabc"] {
            h.insert(header::AUTHORIZATION, HeaderValue::from_str(v).unwrap());
            assert_eq!(header_token(&h), None, "{v}");
        }
    }
}
