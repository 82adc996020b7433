//! The settings of `usv-gcs serve`, one type for the command line, the
//! environment and the TOML file: defaults < `--config FILE.toml` <
//! `USV_GCS_*` variables < flags. Each flag has its variable (shown by
//! `serve --help`); the file takes the same names with underscores.
//! [`ServeSettings::resolve`] checks them and gives the app its
//! [`ServeConfig`].

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::Args;
use serde::{Deserialize, Deserializer};

use crate::app::ServeConfig;
use crate::geo::LatLon;
use crate::link::EndpointSpec;

/// `usv-gcs serve` settings; every field optional so that the layers merge.
#[derive(Args, Clone, Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServeSettings {
    /// Built-in simulated boats, talking to the server over UDP on loopback.
    #[arg(long, env = "USV_GCS_SIM")]
    pub sim: Option<usize>,
    /// Simulated seconds per wall second (mission clock and built-in boats).
    #[arg(long, env = "USV_GCS_SPEEDUP")]
    pub speedup: Option<f64>,
    /// SQLite database file (created if missing; default data/usv-gcs.db).
    #[arg(long, env = "USV_GCS_DB")]
    pub db: Option<PathBuf>,
    /// MAVLink endpoints (repeatable; in the variable, space-separated):
    /// udpin:ADDR:PORT, udpout:HOST:PORT, tcp:HOST:PORT (a SITL, router or
    /// BlueOS; names resolved on every reconnect), tcpin:ADDR:PORT (a TCP
    /// server), serial:DEVICE:BAUD (a SiK/RFD900 radio), each optionally
    /// signed: ADDR,key=FILE[,link-id=N][,allow-unsigned][,state=FILE]
    /// (FILE: 64 hex digits or a passphrase, as MAVProxy's `signing key`).
    #[arg(long, env = "USV_GCS_MAVLINK", value_delimiter = ' ')]
    #[serde(deserialize_with = "endpoints")]
    pub mavlink: Vec<EndpointSpec>,
    /// HTTP address of the API and dashboard (default 127.0.0.1:8080).
    #[arg(long, env = "USV_GCS_HTTP")]
    pub http: Option<SocketAddr>,
    /// A TOML file with any of these settings (names with underscores;
    /// origin = [lat, lon], mavlink = ["…", …]).
    #[arg(long, env = "USV_GCS_CONFIG")]
    #[serde(skip)]
    pub config: Option<PathBuf>,
    /// Where built-in boats start and the default mission is centred, LAT,LON.
    #[arg(long, env = "USV_GCS_ORIGIN", value_parser = parse_latlon, allow_hyphen_values = true)]
    #[serde(deserialize_with = "origin")]
    pub origin: Option<LatLon>,
    /// Directory for .tlog files: one per mission run (mission-ID-run-RUN-MS.tlog,
    /// the frames from and to its boats) and a rotating log of the whole link
    /// (default: tlogs/ beside the database).
    #[arg(long, env = "USV_GCS_TLOG_DIR")]
    pub tlog_dir: Option<PathBuf>,
    /// Do not create the default mission on an empty database.
    #[arg(long, env = "USV_GCS_NO_DEFAULT_MISSION")]
    pub no_default_mission: bool,
    /// The API bearer token. Prefer the api-token file beside the database
    /// (made on first start, mode 0600) or the variable: a token given as
    /// this flag is visible to every user in `ps`.
    #[arg(long, env = "USV_GCS_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Allow read-only API requests without the token.
    #[arg(long, env = "USV_GCS_PUBLIC_READS")]
    pub public_reads: bool,
    /// Sign MAVLink 2 on every endpoint (and the built-in boats) with the key
    /// in mavlink-signing.key beside the database, generated (0600) on first
    /// use; endpoints with their own key=FILE keep it.
    #[arg(long, env = "USV_GCS_SIGNING")]
    pub signing: bool,
    /// A host name the API is reached by (repeatable; comma-separated in the
    /// variable); IP addresses and localhost always are. Other Host headers
    /// are refused (DNS rebinding).
    #[arg(long = "allow-host", env = "USV_GCS_ALLOW_HOST", value_delimiter = ',')]
    pub allow_host: Vec<String>,
    /// An origin (scheme://host[:port]) the dashboard's WebSocket may be
    /// opened from besides the server's own (repeatable; comma-separated).
    #[arg(
        long = "allow-origin",
        env = "USV_GCS_ALLOW_ORIGIN",
        value_delimiter = ','
    )]
    pub allow_origin: Vec<String>,
    /// Delete track points and events of finished missions after this many
    /// days (default: keep them; link events are capped at 100 000 rows).
    #[arg(long, env = "USV_GCS_RETENTION_DAYS", value_parser = parse_days)]
    pub retention_days: Option<f64>,
    /// Built-in boats: simulated seconds after boot with failing pre-arm
    /// checks, as ArduPilot SITL (default 40; 0: armable at once).
    #[arg(long, env = "USV_GCS_SIM_PREARM")]
    pub sim_prearm: Option<f64>,
    /// Built-in boats: a water current, m/s, flowing east.
    #[arg(long, env = "USV_GCS_SIM_CURRENT")]
    pub sim_current: Option<f64>,
    /// Built-in boats: wind gusts, standard deviation m/s.
    #[arg(long, env = "USV_GCS_SIM_GUSTS")]
    pub sim_gusts: Option<f64>,
    /// Built-in boats: how their receivers err — `none`, `rtk`, `standard`
    /// (1 m), `degraded` (3 m), or σ in metres with an optional correlation
    /// time (`0.5`, `2:30`); they report it as their accuracy.
    #[arg(long, env = "USV_GCS_SIM_GNSS")]
    pub sim_gnss: Option<String>,
    /// Built-in boats: battery capacity, mAh (default 10 000, as
    /// BATT_CAPACITY); a small one rehearses a low battery.
    #[arg(long, env = "USV_GCS_SIM_BATTERY_MAH")]
    pub sim_battery_mah: Option<f64>,
    /// Battery alarm: a boat at or under this remaining charge, percent, is
    /// an event and a banner (default 25; 0: no alarm).
    #[arg(long, env = "USV_GCS_BATTERY_LOW")]
    pub battery_low: Option<f64>,
    /// On the battery alarm, also take the boat out of its mission and send
    /// it home (RTL).
    #[arg(long, env = "USV_GCS_BATTERY_RTL")]
    pub battery_rtl: bool,
    /// Map background: a tile URL template (https://…/{z}/{x}/{y}.png) the
    /// browser loads, or an MBTiles file (path ending .mbtiles) the server
    /// serves at /tiles/{z}/{x}/{y} for lakes without internet. Default: no
    /// tiles, the mission's own water outline is the map.
    #[arg(long, env = "USV_GCS_TILES")]
    pub tiles: Option<String>,
    /// Attribution shown under the tiles (their licence usually requires one).
    #[arg(long, env = "USV_GCS_TILES_ATTRIBUTION")]
    pub tiles_attribution: Option<String>,
}

fn endpoints<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<EndpointSpec>, D::Error> {
    Vec::<String>::deserialize(d)?
        .iter()
        .map(|s| s.parse().map_err(serde::de::Error::custom))
        .collect()
}

fn origin<'de, D: Deserializer<'de>>(d: D) -> Result<Option<LatLon>, D::Error> {
    let [lat, lon] = <[f64; 2]>::deserialize(d)?;
    let p = LatLon::new(lat, lon);
    if !p.is_valid() {
        return Err(serde::de::Error::custom(format!(
            "[{lat}, {lon}] is not a position"
        )));
    }
    Ok(Some(p))
}

/// `LAT,LON` in degrees.
pub fn parse_latlon(s: &str) -> Result<LatLon, String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("{s:?}: expected LAT,LON"))?;
    let p = LatLon::new(
        a.trim()
            .parse()
            .map_err(|_| format!("{a:?} is not a latitude"))?,
        b.trim()
            .parse()
            .map_err(|_| format!("{b:?} is not a longitude"))?,
    );
    if !p.is_valid() {
        return Err(format!("{s:?} is not a position"));
    }
    Ok(p)
}

/// A number of days in (0, 36500].
pub fn parse_days(s: &str) -> Result<f64, String> {
    let d: f64 = s
        .parse()
        .map_err(|_| format!("{s:?} is not a number of days"))?;
    if !(d.is_finite() && d > 0.0 && d <= 36_500.0) {
        return Err(format!("{d}: must be in (0, 36500] days"));
    }
    Ok(d)
}

impl ServeSettings {
    /// These settings over `lower` (a field set here wins; lists replace).
    pub fn over(self, lower: ServeSettings) -> ServeSettings {
        let list = |a: Vec<String>, b: Vec<String>| if a.is_empty() { b } else { a };
        ServeSettings {
            sim: self.sim.or(lower.sim),
            speedup: self.speedup.or(lower.speedup),
            db: self.db.or(lower.db),
            mavlink: if self.mavlink.is_empty() {
                lower.mavlink
            } else {
                self.mavlink
            },
            http: self.http.or(lower.http),
            config: self.config.or(lower.config),
            origin: self.origin.or(lower.origin),
            tlog_dir: self.tlog_dir.or(lower.tlog_dir),
            no_default_mission: self.no_default_mission || lower.no_default_mission,
            token: self.token.or(lower.token),
            public_reads: self.public_reads || lower.public_reads,
            signing: self.signing || lower.signing,
            allow_host: list(self.allow_host, lower.allow_host),
            allow_origin: list(self.allow_origin, lower.allow_origin),
            retention_days: self.retention_days.or(lower.retention_days),
            sim_prearm: self.sim_prearm.or(lower.sim_prearm),
            sim_current: self.sim_current.or(lower.sim_current),
            sim_gusts: self.sim_gusts.or(lower.sim_gusts),
            sim_gnss: self.sim_gnss.or(lower.sim_gnss),
            sim_battery_mah: self.sim_battery_mah.or(lower.sim_battery_mah),
            battery_low: self.battery_low.or(lower.battery_low),
            battery_rtl: self.battery_rtl || lower.battery_rtl,
            tiles: self.tiles.or(lower.tiles),
            tiles_attribution: self.tiles_attribution.or(lower.tiles_attribution),
        }
    }

    /// Reads the TOML file these settings name, if any, and lays these over it.
    pub fn with_file(self) -> Result<ServeSettings, String> {
        let Some(path) = self.config.clone() else {
            return Ok(self);
        };
        let text = std::fs::read_to_string(&path)
            .map_err(|e| format!("--config {}: {e}", path.display()))?;
        let file: ServeSettings =
            toml::from_str(&text).map_err(|e| format!("--config {}: {e}", path.display()))?;
        Ok(self.over(file))
    }

    /// The app's configuration: defaults filled in, values checked.
    pub fn resolve(self) -> Result<ServeConfig, String> {
        let db = self.db.unwrap_or_else(|| PathBuf::from("data/usv-gcs.db"));
        let mut cfg = ServeConfig::new(db.clone());
        if let Some(h) = self.http {
            cfg.http = h;
        }
        if !self.mavlink.is_empty() {
            cfg.mavlink = self.mavlink;
        }
        cfg.sim = self.sim.unwrap_or(0);
        cfg.speedup = self.speedup.unwrap_or(1.0);
        if let Some(o) = self.origin {
            cfg.origin = o;
        }
        cfg.tlog_dir = Some(self.tlog_dir.unwrap_or_else(|| {
            db.parent()
                .map(|p| p.join("tlogs"))
                .unwrap_or_else(|| PathBuf::from("tlogs"))
        }));
        cfg.default_mission = !self.no_default_mission;
        cfg.token = self.token;
        cfg.public_reads = self.public_reads;
        cfg.sign_all = self.signing;
        cfg.sim_prearm_s = self.sim_prearm.unwrap_or(40.0);
        cfg.sim_current_mps = self.sim_current.unwrap_or(0.0);
        cfg.sim_gust_mps = self.sim_gusts.unwrap_or(0.0);
        if let Some(g) = &self.sim_gnss {
            cfg.sim_gnss = crate::gnss::Gnss::parse(g).map_err(|e| format!("sim_gnss: {e}"))?;
        }
        if let Some(d) = self.retention_days {
            parse_days(&d.to_string()).map_err(|e| format!("retention_days: {e}"))?;
            cfg.retention = Some(std::time::Duration::from_secs_f64(d * 86_400.0));
        }
        if let Some(mah) = self.sim_battery_mah {
            if !(mah.is_finite() && (1.0..=1_000_000.0).contains(&mah)) {
                return Err(format!("sim_battery_mah {mah}: must be in [1, 1000000]"));
            }
            cfg.sim_battery_mah = Some(mah);
        }
        let low = self.battery_low.unwrap_or(25.0);
        if !(low.is_finite() && (0.0..=100.0).contains(&low)) {
            return Err(format!("battery_low {low}: must be a percentage"));
        }
        cfg.battery = crate::mission::battery::BatteryPolicy {
            low_pct: low,
            rtl: self.battery_rtl,
        };
        if let Some(t) = self.tiles {
            cfg.tiles = Some(crate::api::tiles::TileSource::parse(
                &t,
                self.tiles_attribution.unwrap_or_default(),
            )?);
        }
        cfg.hosts.hosts = self.allow_host;
        cfg.hosts.origins = self.allow_origin;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        s: ServeSettings,
    }

    /// defaults < file < variables < flags, field by field.
    #[test]
    fn layers_merge_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("serve.toml");
        std::fs::write(
            &file,
            "db = \"from-file.db\"\nsim = 3\nspeedup = 4.0\norigin = [-35.36, 149.16]\nmavlink = [\"udpin:127.0.0.1:14600\"]\nretention_days = 7\n",
        )
        .unwrap();
        let flags =
            Cli::try_parse_from(["t", "--config", file.to_str().unwrap(), "--speedup", "2"])
                .unwrap()
                .s;
        let cfg = flags.with_file().unwrap().resolve().unwrap();
        assert_eq!(cfg.db, PathBuf::from("from-file.db"));
        assert_eq!(cfg.sim, 3, "from the file");
        assert_eq!(cfg.speedup, 2.0, "the flag wins");
        assert_eq!((cfg.origin.lat, cfg.origin.lon), (-35.36, 149.16));
        assert_eq!(cfg.mavlink.len(), 1);
        assert_eq!(cfg.retention.unwrap().as_secs(), 7 * 86_400);
        assert_eq!(cfg.http.port(), 8080, "the default");
        // a file with an unknown key or a bad value is refused, naming it
        std::fs::write(&file, "sim = 3\nspeed_up = 2\n").unwrap();
        let e = flags_for(&file).with_file().unwrap_err();
        assert!(e.contains("speed_up"), "{e}");
        std::fs::write(&file, "origin = [95.0, 0.0]\n").unwrap();
        assert!(flags_for(&file).with_file().is_err());
        std::fs::write(&file, "retention_days = -1\n").unwrap();
        assert!(flags_for(&file).with_file().unwrap().resolve().is_err());
    }

    fn flags_for(file: &std::path::Path) -> ServeSettings {
        Cli::try_parse_from(["t", "--config", file.to_str().unwrap()])
            .unwrap()
            .s
    }
}
