//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>).
//!
//! A signed frame carries 13 more bytes: link id, a 48-bit timestamp in
//! 10 µs units since 2015-01-01 UTC, and the first 6 bytes of
//! SHA-256(key ‖ frame from magic to CRC ‖ link id ‖ timestamp). The
//! incompatibility flag 0x01 marks it, and it is part of the CRC.
//!
//! One [`Signer`] per signed endpoint: it signs what we send and checks what
//! arrives. On a signed link an unsigned frame (MAVLink 1 included) is
//! dropped unless `allow_unsigned`. RADIO_STATUS from a telemetry radio's
//! own component id is excepted, as ArduPilot and MAVProxy except it (a
//! radio cannot sign), but only as radio statistics: it is counted apart
//! ([`Passed::Radio`]) and never creates, refreshes or moves a boat's
//! route, nor reaches the fleet or the tlog. A correctly signed frame is
//! still dropped when its timestamp is not newer than the last one from the
//! same (link id, system, component) stream, or when it opens a new stream
//! more than a minute behind our timestamp. Our timestamp never goes
//! backwards: it is max(clock, last sent + 1, newest accepted), and it is
//! persisted, with the per-stream timestamps, to a state file so a restart
//! (or a clock set back) cannot reuse timestamps or accept a replay.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavMessage;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::frame::{INCOMPAT_SIGNED, MAGIC_V2, RawFrame, SIGNATURE_LEN, V2_HEADER};

/// Bytes of the signature value at the end of a signed frame (after link id
/// and timestamp).
const SIGNATURE_VALUE: usize = 6;
/// Seconds from the Unix epoch to 2015-01-01 00:00:00 UTC.
const EPOCH_2015: u64 = 1_420_070_400;
/// One minute in signing-timestamp units (10 µs).
const ONE_MINUTE: u64 = 6_000_000;
/// How often the state is written while the link runs, in timestamp units.
pub const SAVE_EVERY: u64 = 10 * 100_000;
const RADIO_STATUS_ID: u32 = 109;
/// MAV_COMP_ID_TELEMETRY_RADIO: the component id SiK radios (and mLRS)
/// send their RADIO_STATUS as.
pub const RADIO_COMPONENT_ID: u8 = 68;

/// A 32-byte secret. Never printed.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey(pub [u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(<redacted>)")
    }
}

impl SigningKey {
    /// The key MAVProxy's `signing setup|key PASSPHRASE` uses: SHA-256 of it.
    pub fn from_passphrase(passphrase: &str) -> SigningKey {
        SigningKey(Sha256::digest(passphrase.as_bytes()).into())
    }

    /// 64 hex digits.
    pub fn from_hex(s: &str) -> Result<SigningKey, String> {
        let s = s.trim();
        if s.len() != 64 || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err("a hex signing key must be exactly 64 hex digits (32 bytes)".into());
        }
        let mut k = [0u8; 32];
        for (i, b) in k.iter_mut().enumerate() {
            *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).map_err(|e| e.to_string())?;
        }
        Ok(SigningKey(k))
    }

    /// 64 hex digits are the key itself; anything else is a passphrase.
    pub fn parse(s: &str) -> Result<SigningKey, String> {
        let s = s.trim_end_matches(['\r', '\n']);
        if s.trim().is_empty() {
            return Err("the signing key is empty".into());
        }
        if s.len() == 64 && s.bytes().all(|b| b.is_ascii_hexdigit()) {
            SigningKey::from_hex(s)
        } else {
            Ok(SigningKey::from_passphrase(s))
        }
    }

    /// The first line of a file: 64 hex digits or a passphrase.
    pub fn from_file(path: &Path) -> Result<SigningKey, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("signing key file {}: {e}", path.display()))?;
        #[cfg(unix)]
        if let Ok(m) = std::fs::metadata(path) {
            use std::os::unix::fs::PermissionsExt;
            if m.permissions().mode() & 0o077 != 0 {
                tracing::warn!(file = %path.display(), "the signing key file is readable by others: chmod 600 it");
            }
        }
        let line = text.lines().next().unwrap_or("");
        SigningKey::parse(line).map_err(|e| format!("signing key file {}: {e}", path.display()))
    }
}

/// Signing on one endpoint.
#[derive(Clone, Debug)]
pub struct SigningConfig {
    pub key: SigningKey,
    /// Our link id in the signatures we send.
    pub link_id: u8,
    /// Accept unsigned frames too (they are still counted).
    pub allow_unsigned: bool,
    /// Where the timestamps are kept across restarts (None: memory only).
    pub state_file: Option<PathBuf>,
}

impl SigningConfig {
    pub fn new(key: SigningKey) -> Self {
        SigningConfig {
            key,
            link_id: 0,
            allow_unsigned: false,
            state_file: None,
        }
    }
}

/// What the signer did with incoming frames.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct SigningCounters {
    /// Signed frames that passed.
    pub accepted: u64,
    /// Frames we signed.
    pub signed_out: u64,
    /// Unsigned frames dropped on a signed link.
    pub unsigned_dropped: u64,
    /// Unsigned frames let through (`allow_unsigned`).
    pub unsigned_accepted: u64,
    /// Unsigned RADIO_STATUS from a radio: radio statistics only, never a
    /// boat's frame.
    pub radio_unsigned: u64,
    /// Signature did not match the key.
    pub bad_signature: u64,
    /// Timestamp not newer than its stream's last one.
    pub replayed: u64,
    /// A new stream more than a minute behind our clock.
    pub stale: u64,
}

impl SigningCounters {
    pub fn add(&mut self, o: &SigningCounters) {
        self.accepted += o.accepted;
        self.signed_out += o.signed_out;
        self.unsigned_dropped += o.unsigned_dropped;
        self.unsigned_accepted += o.unsigned_accepted;
        self.radio_unsigned += o.radio_unsigned;
        self.bad_signature += o.bad_signature;
        self.replayed += o.replayed;
        self.stale += o.stale;
    }

    pub fn dropped(&self) -> u64 {
        self.unsigned_dropped + self.bad_signature + self.replayed + self.stale
    }
}

/// What an incoming frame that passed is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Passed {
    /// Well signed.
    Signed,
    /// Unsigned, on a link that allows it (`allow_unsigned`).
    Unsigned,
    /// An unsigned RADIO_STATUS from a radio's own component: radio
    /// statistics, not a frame of the boat whose system id it carries.
    Radio,
}

/// Why an incoming frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Rejection {
    Unsigned,
    BadSignature,
    Replayed,
    Stale,
}

impl Rejection {
    pub fn as_str(self) -> &'static str {
        match self {
            Rejection::Unsigned => "unsigned frame on a signed link",
            Rejection::BadSignature => "signature does not match the key",
            Rejection::Replayed => "timestamp not newer than the stream's last (replay)",
            Rejection::Stale => "new stream more than a minute old",
        }
    }
}

#[derive(Default, Serialize, Deserialize)]
struct Persisted {
    timestamp: u64,
    /// "link:sys:comp" → last timestamp
    streams: HashMap<String, u64>,
}

/// The signing state of one endpoint.
pub struct Signer {
    cfg: SigningConfig,
    timestamp: u64,
    streams: HashMap<(u8, u8, u8), u64>,
    counters: SigningCounters,
    saved_at: u64,
}

/// Now in signing units: 10 µs since 2015-01-01 UTC.
pub fn clock_timestamp() -> u64 {
    let us = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0);
    us.saturating_sub(EPOCH_2015 * 1_000_000) / 10
}

impl Signer {
    /// A signer; with a state file, the timestamps saved there are restored
    /// (a missing file is a first start; an unreadable one is an error, so a
    /// replay window is never opened silently).
    pub fn new(cfg: SigningConfig) -> Result<Signer, String> {
        let mut s = Signer {
            cfg,
            timestamp: 0,
            streams: HashMap::new(),
            counters: SigningCounters::default(),
            saved_at: 0,
        };
        if let Some(path) = s.cfg.state_file.clone() {
            match std::fs::read_to_string(&path) {
                Ok(text) => {
                    let p: Persisted = serde_json::from_str(&text).map_err(|e| {
                        format!(
                            "signing state {}: {e} (remove it to start afresh)",
                            path.display()
                        )
                    })?;
                    // up to SAVE_EVERY may have been sent after the last save
                    s.timestamp = p.timestamp.saturating_add(SAVE_EVERY);
                    for (k, v) in p.streams {
                        let parts: Vec<u8> = k.split(':').filter_map(|x| x.parse().ok()).collect();
                        if let [l, sy, c] = parts[..] {
                            s.streams.insert((l, sy, c), v);
                        }
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(format!("signing state {}: {e}", path.display())),
            }
        }
        s.timestamp = s.timestamp.max(clock_timestamp());
        s.saved_at = 0;
        Ok(s)
    }

    pub fn counters(&self) -> SigningCounters {
        self.counters
    }

    /// Our current timestamp (the next one we send is at least this).
    pub fn timestamp(&self) -> u64 {
        self.timestamp
    }

    /// Signs an unsigned MAVLink 2 frame in place: sets the flag, redoes the
    /// CRC and appends link id, timestamp and signature. Other frames are
    /// left as they are.
    pub fn sign(&mut self, frame: &mut Vec<u8>) {
        if frame.len() < V2_HEADER + 2 || frame[0] != MAGIC_V2 || frame[2] & INCOMPAT_SIGNED != 0 {
            return;
        }
        let plen = frame[1] as usize;
        let end = V2_HEADER + plen;
        if frame.len() != end + 2 {
            return;
        }
        let msgid = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
        frame[2] |= INCOMPAT_SIGNED;
        let crc = mavlink::calculate_crc(&frame[1..end], MavMessage::extra_crc(msgid));
        frame[end..end + 2].copy_from_slice(&crc.to_le_bytes());
        self.timestamp = self.timestamp.max(clock_timestamp());
        let ts = self.timestamp;
        self.timestamp += 1;
        frame.push(self.cfg.link_id);
        frame.extend_from_slice(&ts.to_le_bytes()[..6]);
        let sig = signature(
            &self.cfg.key,
            &frame[..end + 2 + SIGNATURE_LEN - SIGNATURE_VALUE],
        );
        frame.extend_from_slice(&sig);
        self.counters.signed_out += 1;
    }

    /// Checks one incoming frame.
    pub fn check(&mut self, raw: &RawFrame) -> Result<Passed, Rejection> {
        if !raw.signed {
            if self.cfg.allow_unsigned {
                self.counters.unsigned_accepted += 1;
                return Ok(Passed::Unsigned);
            }
            if raw.msgid == RADIO_STATUS_ID && raw.header.component_id == RADIO_COMPONENT_ID {
                self.counters.radio_unsigned += 1;
                return Ok(Passed::Radio);
            }
            self.counters.unsigned_dropped += 1;
            return Err(Rejection::Unsigned);
        }
        let b = raw.bytes;
        let n = b.len();
        // the parser guarantees 13 signature bytes after the CRC
        let (signed_part, sig) = b.split_at(n - SIGNATURE_VALUE);
        if signature(&self.cfg.key, signed_part) != sig {
            self.counters.bad_signature += 1;
            return Err(Rejection::BadSignature);
        }
        let link_id = b[n - SIGNATURE_LEN];
        let mut tsb = [0u8; 8];
        tsb[..6].copy_from_slice(&b[n - SIGNATURE_LEN + 1..n - SIGNATURE_VALUE]);
        let ts = u64::from_le_bytes(tsb);
        let key = (link_id, raw.header.system_id as u8, raw.header.component_id);
        self.timestamp = self.timestamp.max(clock_timestamp());
        match self.streams.get(&key) {
            Some(&last) if ts <= last => {
                self.counters.replayed += 1;
                return Err(Rejection::Replayed);
            }
            None if ts + ONE_MINUTE < self.timestamp => {
                self.counters.stale += 1;
                return Err(Rejection::Stale);
            }
            _ => {}
        }
        self.streams.insert(key, ts);
        self.timestamp = self.timestamp.max(ts);
        self.counters.accepted += 1;
        Ok(Passed::Signed)
    }

    /// Whether the state has moved on enough since the last save to write it.
    pub fn save_due(&self) -> bool {
        self.cfg.state_file.is_some() && self.timestamp >= self.saved_at + SAVE_EVERY
    }

    /// Writes the timestamps to the state file (atomically: a temporary
    /// file, fsynced, renamed over the old one).
    pub fn save(&mut self) -> std::io::Result<()> {
        let Some(path) = self.cfg.state_file.clone() else {
            return Ok(());
        };
        let p = Persisted {
            timestamp: self.timestamp,
            streams: self
                .streams
                .iter()
                .map(|((l, s, c), v)| (format!("{l}:{s}:{c}"), *v))
                .collect(),
        };
        let tmp = path.with_extension("tmp");
        {
            use std::io::Write;
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(serde_json::to_string(&p).unwrap_or_default().as_bytes())?;
            f.sync_all()?;
        }
        std::fs::rename(&tmp, &path)?;
        self.saved_at = self.timestamp;
        Ok(())
    }
}

fn signature(key: &SigningKey, signed_part: &[u8]) -> [u8; SIGNATURE_VALUE] {
    let mut h = Sha256::new();
    h.update(key.0);
    h.update(signed_part);
    let d = h.finalize();
    let mut s = [0u8; SIGNATURE_VALUE];
    s.copy_from_slice(&d[..SIGNATURE_VALUE]);
    s
}

#[cfg(test)]
#[path = "signing_tests.rs"]
mod tests;
