//! The map's background: a tile URL template the browser loads itself, or
//! an MBTiles file (SQLite, the format of the MBTiles 1.3 specification)
//! served here at `/tiles/{z}/{x}/{y}` for a lake without internet. The
//! tile route is open like the dashboard's own files (an `<img>` cannot
//! carry the token); `/api/v1/console` tells the dashboard what there is.

use std::path::PathBuf;
use std::sync::Arc;

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use sqlx::Row;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePool, SqlitePoolOptions};
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::AppState;

type S = State<Arc<AppState>>;

/// The deepest zoom a request may name (a tile index fits in u32 below it).
pub const MAX_ZOOM: u32 = 24;

/// Where tiles come from, as configured.
#[derive(Clone, Debug, PartialEq)]
pub enum TileSource {
    /// A URL template with {z}, {x} and {y} that the browser loads.
    Url {
        template: String,
        attribution: String,
    },
    /// An MBTiles file this server reads.
    MbTiles { path: PathBuf, attribution: String },
}

impl TileSource {
    /// `https://…/{z}/{x}/{y}.png` or a path ending `.mbtiles`.
    pub fn parse(s: &str, attribution: String) -> Result<TileSource, String> {
        let s = s.trim();
        if s.to_ascii_lowercase().ends_with(".mbtiles") {
            return Ok(TileSource::MbTiles {
                path: PathBuf::from(s),
                attribution,
            });
        }
        let web = s.starts_with("https://") || s.starts_with("http://");
        if web && ["{z}", "{x}", "{y}"].iter().all(|k| s.contains(k)) && img_origin(s).is_some() {
            return Ok(TileSource::Url {
                template: s.to_string(),
                attribution,
            });
        }
        Err(format!(
            "tiles {s:?}: expected an http(s) URL template with {{z}}, {{x}} and {{y}}, or an .mbtiles file"
        ))
    }
}

impl TileSource {
    /// The origin the page must allow images from (a URL source only).
    pub fn img_origin(&self) -> Option<String> {
        match self {
            TileSource::Url { template, .. } => img_origin(template),
            TileSource::MbTiles { .. } => None,
        }
    }
}

/// The origin a tile URL template loads from, as a Content-Security-Policy
/// source (`{s}` subdomains as `*.`); None for a host that is not plainly
/// a host name (nothing else may reach the header).
pub fn img_origin(template: &str) -> Option<String> {
    let (scheme, rest) = template.split_once("://")?;
    let host = rest.split('/').next()?;
    let host = host.replace("{s}.", "*.").replace("{s}", "*");
    let plain = |c: char| c.is_ascii_alphanumeric() || ".-:*".contains(c);
    (!host.is_empty() && host.chars().all(plain) && !host.starts_with(':'))
        .then(|| format!("{scheme}://{host}"))
}

/// The background as the dashboard needs it.
#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct MapInfo {
    /// A tile URL template for the map library, absent with no tiles.
    pub tiles: Option<String>,
    pub attribution: String,
    pub min_zoom: u32,
    pub max_zoom: u32,
    /// West, south, east, north, degrees (MBTiles `bounds`), if known and
    /// a box on the Earth.
    pub bounds: Option<[f64; 4]>,
}

/// An opened tile source (cheap to clone: the pool is shared).
#[derive(Clone)]
pub struct Tiles {
    pub info: MapInfo,
    mbtiles: Option<(SqlitePool, &'static str)>,
}

impl Tiles {
    /// Opens the source; an MBTiles file must exist, be readable and hold
    /// a `tiles` table (its metadata gives zooms, bounds and format).
    pub async fn open(src: &TileSource) -> Result<Tiles, String> {
        let (path, attribution) = match src {
            TileSource::Url {
                template,
                attribution,
            } => {
                let info = MapInfo {
                    tiles: Some(template.clone()),
                    attribution: attribution.clone(),
                    min_zoom: 0,
                    max_zoom: 19,
                    bounds: None,
                };
                return Ok(Tiles {
                    info,
                    mbtiles: None,
                });
            }
            TileSource::MbTiles { path, attribution } => (path, attribution),
        };
        let err = |e: sqlx::Error| format!("tiles {}: {e}", path.display());
        if !path.is_file() {
            return Err(format!("tiles {}: no such file", path.display()));
        }
        let opts = SqliteConnectOptions::new()
            .filename(path)
            .read_only(true)
            .immutable(true);
        let pool = SqlitePoolOptions::new()
            .max_connections(2)
            .connect_with(opts)
            .await
            .map_err(err)?;
        sqlx::query("SELECT 1 FROM tiles LIMIT 1")
            .fetch_optional(&pool)
            .await
            .map_err(err)?;
        let rows = sqlx::query("SELECT name, value FROM metadata")
            .fetch_all(&pool)
            .await
            .unwrap_or_default();
        let meta = |k: &str| {
            rows.iter()
                .find(|r| r.get::<String, _>(0) == k)
                .map(|r| r.get::<String, _>(1))
        };
        let format = match meta("format").as_deref() {
            Some("jpg") | Some("jpeg") => "image/jpeg",
            Some("webp") => "image/webp",
            _ => "image/png",
        };
        let zoom = |k: &str, d: u32| {
            meta(k)
                .and_then(|z| z.trim().parse().ok())
                .map_or(d, |z: u32| z.min(MAX_ZOOM))
        };
        let bounds = meta("bounds").and_then(|b| parse_bounds(&b));
        let attribution = if attribution.is_empty() {
            meta("attribution").unwrap_or_default()
        } else {
            attribution.clone()
        };
        let info = MapInfo {
            tiles: Some("/tiles/{z}/{x}/{y}".into()),
            attribution,
            min_zoom: zoom("minzoom", 0),
            max_zoom: zoom("maxzoom", 19),
            bounds,
        };
        Ok(Tiles {
            info,
            mbtiles: Some((pool, format)),
        })
    }
}

pub fn router() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new().routes(routes!(map_info))
}

/// What the console needs to know of the server's settings.
#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct ConsoleInfo {
    pub map: MapInfo,
    /// The low-battery alarm's level, percent (0: no alarm).
    pub battery_low_pct: f64,
}

/// The console's settings: the map background the server was given (no
/// tiles: the mission's own water outline is the map) and the battery
/// alarm's level.
#[utoipa::path(get, path = "/console", tag = "system",
    responses((status = 200, body = ConsoleInfo)))]
async fn map_info(State(s): S) -> Json<ConsoleInfo> {
    let map = s.tiles.as_ref().map(|t| t.info.clone()).unwrap_or(MapInfo {
        tiles: None,
        attribution: String::new(),
        min_zoom: 0,
        max_zoom: 22,
        bounds: None,
    });
    Json(ConsoleInfo {
        map,
        battery_low_pct: s.battery_low_pct,
    })
}

/// `GET /tiles/{z}/{x}/{y}` (a `.png` or other suffix on y is allowed): a
/// tile of the MBTiles file; 204 (an empty tile, as tile servers answer)
/// where a file made for one lake has none; 404 for what is no tile.
/// Indices are checked against the zoom before the file is asked.
pub async fn tile(State(s): S, Path((z, x, y)): Path<(String, String, String)>) -> Response {
    let none = || StatusCode::NOT_FOUND.into_response();
    let Some((pool, format)) = s.tiles.as_ref().and_then(|t| t.mbtiles.as_ref()) else {
        return none();
    };
    let y = y.split('.').next().unwrap_or_default();
    let (Ok(z), Ok(x), Ok(y)) = (z.parse::<u32>(), x.parse::<u32>(), y.parse::<u32>()) else {
        return none();
    };
    if z > MAX_ZOOM || x >= 1 << z || y >= 1 << z {
        return none();
    }
    // MBTiles rows count from the south (TMS); the map's from the north
    let row = (1u32 << z) - 1 - y;
    let found = sqlx::query(
        "SELECT tile_data FROM tiles WHERE zoom_level = ? AND tile_column = ? AND tile_row = ?",
    )
    .bind(z)
    .bind(x)
    .bind(row)
    .fetch_optional(pool)
    .await;
    match found {
        Ok(Some(r)) => {
            let data: Vec<u8> = r.get(0);
            (
                [
                    (header::CONTENT_TYPE, HeaderValue::from_static(format)),
                    (
                        header::CACHE_CONTROL,
                        HeaderValue::from_static("max-age=86400"),
                    ),
                ],
                data,
            )
                .into_response()
        }
        Ok(None) => StatusCode::NO_CONTENT.into_response(),
        Err(e) => {
            tracing::warn!(error = %e, "tile read failed");
            StatusCode::INTERNAL_SERVER_ERROR.into_response()
        }
    }
}

/// MBTiles `bounds` ("W,S,E,N" in degrees) if it is a box on the Earth:
/// four finite numbers, longitudes within ±180, latitudes within ±90, west
/// of east and south of north. Anything else is no bounds (`nan,inf,…`
/// reached the console as `[null,null,-1e+308,null]` and its fitBounds).
pub fn parse_bounds(b: &str) -> Option<[f64; 4]> {
    let v: Vec<f64> = b
        .split(',')
        .map(|x| x.trim().parse::<f64>().ok())
        .collect::<Option<_>>()?;
    let [w, s, e, n] = <[f64; 4]>::try_from(v).ok()?;
    let lon = |x: f64| x.is_finite() && (-180.0..=180.0).contains(&x);
    let lat = |x: f64| x.is_finite() && (-90.0..=90.0).contains(&x);
    (lon(w) && lon(e) && lat(s) && lat(n) && w < e && s < n).then_some([w, s, e, n])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_source_is_a_template_or_a_file() {
        let u = TileSource::parse("https://t.example/{z}/{x}/{y}.png", "© x".into()).unwrap();
        assert!(matches!(u, TileSource::Url { .. }));
        let f = TileSource::parse("lake.MBTiles", String::new()).unwrap();
        assert!(matches!(f, TileSource::MbTiles { .. }));
        assert!(TileSource::parse("https://t.example/tiles.png", String::new()).is_err());
        assert!(TileSource::parse("javascript:{z}{x}{y}", String::new()).is_err());
        // nothing but a host name reaches the policy header
        assert!(TileSource::parse("https://a.b;script-src *;/{z}/{x}/{y}", String::new()).is_err());
        assert_eq!(
            img_origin("https://{s}.tile.example.org/{z}/{x}/{y}.png").as_deref(),
            Some("https://*.tile.example.org")
        );
    }

    /// Issue 32: MBTiles `bounds = nan,inf,…` reached the console as
    /// `[null,null,-1e+308,null]`; only a box on the Earth is bounds.
    #[test]
    fn bounds_are_a_box_on_the_earth_or_none() {
        assert_eq!(
            parse_bounds("6.1, 45.8,6.3,45.95"),
            Some([6.1, 45.8, 6.3, 45.95])
        );
        for bad in [
            "nan,inf,-1e308,NaN",
            "6.1,45.8,inf,45.9",
            "6.1,45.8,6.3",
            "6.1,45.8,6.3,45.9,1",
            "200,45.8,210,45.9",
            "6.3,45.8,6.1,45.9",
            "6.1,x,6.3,45.9",
            "",
        ] {
            assert_eq!(parse_bounds(bad), None, "{bad}");
        }
    }
}
