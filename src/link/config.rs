//! The link's settings and endpoint specs as typed and parsed: pure, no
//! sockets (the endpoints' I/O is in `endpoint`).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::str::FromStr;
use std::time::Duration;

use thiserror::Error;

use super::signing::{SigningConfig, SigningKey};

/// A peer by name or address: `HOST:PORT` (`[v6]:PORT`), resolved when the
/// link connects and again on every reconnect (a boat's DHCP lease, a
/// BlueOS `*.local` name).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Target {
    pub host: String,
    pub port: u16,
}

impl From<SocketAddr> for Target {
    fn from(a: SocketAddr) -> Self {
        Target {
            host: a.ip().to_string(),
            port: a.port(),
        }
    }
}

impl FromStr for Target {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (host, port) = s
            .rsplit_once(':')
            .ok_or_else(|| format!("{s:?}: expected HOST:PORT"))?;
        let host = host.trim_start_matches('[').trim_end_matches(']');
        let port: u16 = port
            .parse()
            .map_err(|_| format!("{s:?}: {port:?} is not a port"))?;
        let ok = !host.is_empty()
            && host.len() <= 253
            && host
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || ".-:_".contains(c));
        if !ok {
            return Err(format!("{s:?}: {host:?} is not a host name or address"));
        }
        Ok(Target {
            host: host.to_string(),
            port,
        })
    }
}

impl std::fmt::Display for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.host.contains(':') {
            write!(f, "[{}]:{}", self.host, self.port)
        } else {
            write!(f, "{}:{}", self.host, self.port)
        }
    }
}

impl Target {
    /// The first address the name resolves to now.
    pub async fn resolve(&self) -> std::io::Result<SocketAddr> {
        if let Ok(ip) = self.host.parse::<std::net::IpAddr>() {
            return Ok(SocketAddr::new(ip, self.port));
        }
        tokio::net::lookup_host((self.host.as_str(), self.port))
            .await?
            .next()
            .ok_or_else(|| std::io::Error::other(format!("{self}: no address")))
    }

    /// Whether it names this machine (loopback address or `localhost`).
    pub fn is_loopback(&self) -> bool {
        self.host == "localhost"
            || self
                .host
                .parse::<std::net::IpAddr>()
                .is_ok_and(|ip| ip.is_loopback())
    }
}

/// Where the link listens or connects.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum EndpointConfig {
    /// A UDP socket bound here that serves every boat that sends to it.
    UdpIn(SocketAddr),
    /// A UDP socket that sends to a fixed peer (and hears its replies).
    UdpOut(Target),
    /// A TCP connection to a SITL, router or BlueOS (reconnects when
    /// dropped, resolving the name again).
    TcpClient(Target),
    /// A TCP server: each client (a radio bridge, mavlink-router, a SITL
    /// started with `--serialN tcpclient:…`) is a link of its own.
    TcpIn(SocketAddr),
    /// A serial port (a SiK/RFD900 telemetry radio): device and baud rate.
    Serial { path: String, baud: u32 },
}

impl FromStr for EndpointConfig {
    type Err = String;
    /// `udpin:ADDR:PORT` (or plain `ADDR:PORT`), `udpout:HOST:PORT`,
    /// `tcp:HOST:PORT`, `tcpin:ADDR:PORT`, `serial:DEVICE:BAUD`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (kind, rest) = match s.split_once(':') {
            Some((k @ ("udpin" | "udpout" | "tcp" | "tcpin" | "serial"), rest)) => (k, rest),
            _ => ("udpin", s),
        };
        let numeric = |r: &str| -> Result<SocketAddr, String> {
            r.parse().map_err(|_| {
                format!("{s:?}: expected {kind}:ADDR:PORT with a numeric address to listen on")
            })
        };
        Ok(match kind {
            "udpout" => EndpointConfig::UdpOut(rest.parse()?),
            "tcp" => EndpointConfig::TcpClient(rest.parse()?),
            "tcpin" => EndpointConfig::TcpIn(numeric(rest)?),
            "serial" => {
                let (path, baud) = rest.rsplit_once(':').ok_or_else(|| {
                    format!("{s:?}: expected serial:DEVICE:BAUD, e.g. serial:/dev/ttyUSB0:57600")
                })?;
                let baud: u32 = baud
                    .parse()
                    .ok()
                    .filter(|b| (1200..=4_000_000).contains(b))
                    .ok_or_else(|| {
                        format!("{s:?}: {baud:?} is not a baud rate (1200..=4000000)")
                    })?;
                if path.is_empty() || path.len() > 255 {
                    return Err(format!("{s:?}: no device"));
                }
                EndpointConfig::Serial {
                    path: path.to_string(),
                    baud,
                }
            }
            _ => EndpointConfig::UdpIn(numeric(rest)?),
        })
    }
}

impl std::fmt::Display for EndpointConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EndpointConfig::UdpIn(a) => write!(f, "udpin:{a}"),
            EndpointConfig::UdpOut(a) => write!(f, "udpout:{a}"),
            EndpointConfig::TcpClient(a) => write!(f, "tcp:{a}"),
            EndpointConfig::TcpIn(a) => write!(f, "tcpin:{a}"),
            EndpointConfig::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
        }
    }
}

impl EndpointConfig {
    /// Whether others than this machine can reach it (a serial radio can).
    pub fn beyond_loopback(&self) -> bool {
        match self {
            EndpointConfig::UdpIn(a) | EndpointConfig::TcpIn(a) => !a.ip().is_loopback(),
            EndpointConfig::UdpOut(t) | EndpointConfig::TcpClient(t) => !t.is_loopback(),
            EndpointConfig::Serial { .. } => true,
        }
    }
}

/// An endpoint as an operator writes it:
/// `ADDR[,key=FILE][,link-id=N][,allow-unsigned][,state=FILE]`, e.g.
/// `udpin:0.0.0.0:14550,key=/etc/usv-gcs/fleet.key`. The key file's first
/// line is 64 hex digits (the key) or a passphrase (SHA-256 of it is the
/// key, as MAVProxy's `signing key`). The timestamps are kept in
/// `state=FILE`, by default beside the key file as `FILE.state`.
#[derive(Clone, Debug)]
pub struct EndpointSpec {
    pub endpoint: EndpointConfig,
    pub signing: Option<SigningConfig>,
}

impl EndpointSpec {
    pub fn unsigned(endpoint: EndpointConfig) -> Self {
        EndpointSpec {
            endpoint,
            signing: None,
        }
    }

    /// Splits a list into the link's endpoints and their signing.
    pub fn split(list: &[EndpointSpec]) -> (Vec<EndpointConfig>, Vec<Option<SigningConfig>>) {
        list.iter()
            .map(|e| (e.endpoint.clone(), e.signing.clone()))
            .unzip()
    }
}

impl FromStr for EndpointSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let mut parts = s.split(',');
        let endpoint: EndpointConfig = parts.next().unwrap_or("").parse()?;
        let (mut key, mut link_id, mut allow, mut state) = (None, None, false, None);
        for opt in parts {
            match opt.split_once('=') {
                Some(("key", f)) if !f.is_empty() => key = Some(PathBuf::from(f)),
                Some(("state", f)) if !f.is_empty() => state = Some(PathBuf::from(f)),
                Some(("link-id", n)) => {
                    link_id = Some(
                        n.parse::<u8>()
                            .map_err(|_| format!("{s:?}: link-id={n}: must be a number 0..=255"))?,
                    )
                }
                None if opt == "allow-unsigned" => allow = true,
                _ => {
                    return Err(format!(
                        "{s:?}: unknown option {opt:?} (expected key=FILE, link-id=N, allow-unsigned, state=FILE)"
                    ));
                }
            }
        }
        let signing = match key {
            Some(path) => {
                let mut sc = SigningConfig::new(SigningKey::from_file(&path)?);
                sc.link_id = link_id.unwrap_or(0);
                sc.allow_unsigned = allow;
                let mut default_state = path.into_os_string();
                default_state.push(".state");
                sc.state_file = Some(state.unwrap_or_else(|| PathBuf::from(default_state)));
                Some(sc)
            }
            None if link_id.is_some() || allow || state.is_some() => {
                return Err(format!("{s:?}: signing options need key=FILE"));
            }
            None => None,
        };
        Ok(EndpointSpec { endpoint, signing })
    }
}

/// Settings of the link (MAVLINK.md's conventions as defaults).
#[derive(Clone, Debug)]
pub struct LinkConfig {
    pub endpoints: Vec<EndpointConfig>,
    /// Our system id (255: ArduPilot's default MAV_GCS_SYSID).
    pub system_id: u8,
    /// Our component id (190: MAV_COMP_ID_MISSIONPLANNER).
    pub component_id: u8,
    pub heartbeat_interval: Duration,
    /// A vehicle without HEARTBEAT for this long is lost (QGC: 3.5 s).
    pub link_timeout: Duration,
    /// Wait this long for each COMMAND_ACK …
    pub ack_timeout: Duration,
    /// … and send a command at most this many times.
    pub command_tries: u32,
    /// How long a mode or arming change may take to show in the HEARTBEAT.
    pub confirm_timeout: Duration,
    /// Ask every new vehicle for its telemetry streams.
    pub request_streams: bool,
    /// Rate of GLOBAL_POSITION_INT and ATTITUDE asked for, Hz.
    pub position_rate_hz: f64,
    /// Record every frame in and out here.
    pub tlog: Option<PathBuf>,
    /// MAVLink 2 signing per endpoint (by index into `endpoints`; missing
    /// or `None`: unsigned).
    pub signing: Vec<Option<SigningConfig>>,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            endpoints: vec![EndpointConfig::UdpIn(
                "0.0.0.0:14550".parse().expect("literal address"),
            )],
            system_id: 255,
            component_id: 190,
            heartbeat_interval: Duration::from_secs(1),
            link_timeout: Duration::from_millis(3500),
            ack_timeout: Duration::from_secs(1),
            command_tries: 3,
            confirm_timeout: Duration::from_secs(3),
            request_streams: true,
            position_rate_hz: 10.0,
            tlog: None,
            signing: Vec::new(),
        }
    }
}

#[derive(Debug, Error)]
pub enum LinkError {
    #[error("endpoint {endpoint}: {source}")]
    Bind {
        endpoint: String,
        source: std::io::Error,
    },
    #[error("telemetry log {path}: {source}")]
    Tlog {
        path: String,
        source: std::io::Error,
    },
    #[error("endpoint {endpoint}: {message}")]
    Signing { endpoint: String, message: String },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoint_strings() {
        assert_eq!(
            "udpin:0.0.0.0:14550".parse::<EndpointConfig>().unwrap(),
            EndpointConfig::UdpIn("0.0.0.0:14550".parse().unwrap())
        );
        assert_eq!(
            "127.0.0.1:14551".parse::<EndpointConfig>().unwrap(),
            EndpointConfig::UdpIn("127.0.0.1:14551".parse().unwrap())
        );
        assert_eq!(
            "udpout:10.0.0.2:14550".parse::<EndpointConfig>().unwrap(),
            EndpointConfig::UdpOut("10.0.0.2:14550".parse().unwrap())
        );
        assert_eq!(
            "tcp:127.0.0.1:5760".parse::<EndpointConfig>().unwrap(),
            EndpointConfig::TcpClient("127.0.0.1:5760".parse().unwrap())
        );
        // host names, re-resolved on reconnect; a TCP server; a serial radio
        assert_eq!(
            "tcp:blueos.local:5777".parse::<EndpointConfig>().unwrap(),
            EndpointConfig::TcpClient(Target {
                host: "blueos.local".into(),
                port: 5777
            })
        );
        assert_eq!(
            "udpout:boat3.lan:14550"
                .parse::<EndpointConfig>()
                .unwrap()
                .to_string(),
            "udpout:boat3.lan:14550"
        );
        assert_eq!(
            "tcpin:0.0.0.0:5760".parse::<EndpointConfig>().unwrap(),
            EndpointConfig::TcpIn("0.0.0.0:5760".parse().unwrap())
        );
        assert_eq!(
            "serial:/dev/ttyUSB0:57600"
                .parse::<EndpointConfig>()
                .unwrap(),
            EndpointConfig::Serial {
                path: "/dev/ttyUSB0".into(),
                baud: 57600
            }
        );
        for bad in [
            "serial:/dev/ttyUSB0",
            "serial:/dev/ttyUSB0:fast",
            "serial:/dev/ttyUSB0:9",
            "tcp:bad host:1",
            "tcpin:somewhere:5760",
            "udpout:host:99999",
        ] {
            assert!(bad.parse::<EndpointConfig>().is_err(), "{bad}");
        }
        assert!("udpin:nowhere".parse::<EndpointConfig>().is_err());
        assert!("bogus".parse::<EndpointConfig>().is_err());
    }

    #[test]
    fn endpoint_specs_with_signing() {
        let dir = tempfile::tempdir().unwrap();
        let key = dir.path().join("fleet.key");
        std::fs::write(&key, "correct horse battery staple\n").unwrap();
        let e: EndpointSpec = format!("udpin:127.0.0.1:0,key={},link-id=7", key.display())
            .parse()
            .unwrap();
        let sc = e.signing.unwrap();
        assert_eq!(
            sc.key,
            SigningKey::from_passphrase("correct horse battery staple")
        );
        assert_eq!(sc.link_id, 7);
        assert!(!sc.allow_unsigned);
        assert_eq!(sc.state_file.unwrap(), dir.path().join("fleet.key.state"));
        let plain: EndpointSpec = "udpout:10.0.0.2:14550".parse().unwrap();
        assert!(plain.signing.is_none());
        for bad in [
            "udpin:127.0.0.1:0,allow-unsigned".to_string(),
            "udpin:127.0.0.1:0,colour=blue".to_string(),
            format!(
                "udpin:127.0.0.1:0,key={}",
                dir.path().join("missing").display()
            ),
            format!("udpin:127.0.0.1:0,key={},link-id=300", key.display()),
        ] {
            let err = bad.parse::<EndpointSpec>().unwrap_err();
            assert!(
                !err.contains("horse"),
                "the key must not appear in errors: {err}"
            );
        }
    }
}
