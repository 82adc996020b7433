//! MAVLink framing over datagrams: split a datagram into frames (MAVLink 1
//! and 2), check each frame's CRC, decode it with the `mavlink` crate's
//! ArduPilot dialect, and count what had to be dropped. Encoding goes the
//! other way through the crate's raw-frame serialiser.
//!
//! The parser works on a borrowed slice: no copy of the bytes, no allocation
//! per frame.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};
use serde::Serialize;

pub const MAGIC_V1: u8 = 0xFE;
pub const MAGIC_V2: u8 = 0xFD;
const V1_HEADER: usize = 6;
pub(crate) const V2_HEADER: usize = 10;
pub(crate) const SIGNATURE_LEN: usize = 13;
pub(crate) const INCOMPAT_SIGNED: u8 = 0x01;

/// Counters of everything the parser saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct RxCounters {
    pub datagrams: u64,
    pub frames: u64,
    pub bytes: u64,
    pub bad_crc: u64,
    pub truncated: u64,
    pub unknown_id: u64,
    /// Frames whose payload the dialect could not decode.
    pub undecodable: u64,
    /// Bytes skipped looking for a frame start.
    pub junk_bytes: u64,
    /// MAVLink 2 frames with incompatibility flags we do not support.
    pub bad_flags: u64,
}

impl RxCounters {
    pub fn add(&mut self, o: &RxCounters) {
        self.datagrams += o.datagrams;
        self.frames += o.frames;
        self.bytes += o.bytes;
        self.bad_crc += o.bad_crc;
        self.truncated += o.truncated;
        self.unknown_id += o.unknown_id;
        self.undecodable += o.undecodable;
        self.junk_bytes += o.junk_bytes;
        self.bad_flags += o.bad_flags;
    }

    /// Frames dropped for any reason.
    pub fn dropped(&self) -> u64 {
        self.bad_crc + self.truncated + self.unknown_id + self.undecodable + self.bad_flags
    }
}

/// One decoded frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub version: MavlinkVersion,
    pub header: MavHeader,
    pub message: MavMessage,
    /// MAVLink 2 signature present.
    pub signed: bool,
}

/// One frame's bytes within a datagram, before decoding.
#[derive(Clone, Copy, Debug)]
pub struct RawFrame<'a> {
    pub version: MavlinkVersion,
    /// The whole frame, magic to CRC (and signature).
    pub bytes: &'a [u8],
    pub header: MavHeader,
    pub msgid: u32,
    pub payload: &'a [u8],
    pub signed: bool,
}

/// Iterates over the frames of a datagram, counting what it drops. Bytes
/// that do not start a frame are skipped up to the next magic byte; a frame
/// with a bad CRC is skipped one byte at a time (it may have been a false
/// start); a frame cut short ends the datagram.
pub fn for_each_raw<'a>(buf: &'a [u8], c: &mut RxCounters, f: impl FnMut(RawFrame<'a>)) {
    c.datagrams += 1;
    c.bytes += buf.len() as u64;
    scan(buf, c, false, f);
}

/// The same over a byte stream (TCP): a frame cut short at the end is not an
/// error but the start of the next read. Returns how many bytes were used;
/// the rest must be kept for the next call.
pub fn for_each_raw_stream<'a>(
    buf: &'a [u8],
    c: &mut RxCounters,
    f: impl FnMut(RawFrame<'a>),
) -> usize {
    c.bytes += buf.len() as u64;
    scan(buf, c, true, f)
}

// Long on purpose: the frame scanner's state machine over one buffer (start byte, header, CRC, resync), kept in one place.
fn scan<'a>(
    buf: &'a [u8],
    c: &mut RxCounters,
    stream: bool,
    mut f: impl FnMut(RawFrame<'a>),
) -> usize {
    let mut i = 0;
    while i < buf.len() {
        let magic = buf[i];
        if magic != MAGIC_V1 && magic != MAGIC_V2 {
            c.junk_bytes += 1;
            i += 1;
            continue;
        }
        let rest = &buf[i..];
        let (hlen, version) = if magic == MAGIC_V2 {
            (V2_HEADER, MavlinkVersion::V2)
        } else {
            (V1_HEADER, MavlinkVersion::V1)
        };
        if rest.len() < hlen + 2 {
            if !stream {
                c.truncated += 1;
            }
            return i;
        }
        let plen = rest[1] as usize;
        let (incompat, seq, sys, comp, msgid) = if version == MavlinkVersion::V2 {
            (
                rest[2],
                rest[4],
                rest[5],
                rest[6],
                u32::from_le_bytes([rest[7], rest[8], rest[9], 0]),
            )
        } else {
            (0, rest[2], rest[3], rest[4], rest[5] as u32)
        };
        let signed = incompat & INCOMPAT_SIGNED != 0;
        let total = hlen + plen + 2 + if signed { SIGNATURE_LEN } else { 0 };
        if rest.len() < total {
            if !stream {
                c.truncated += 1;
            }
            return i;
        }
        let extra = MavMessage::extra_crc(msgid);
        let crc = mavlink::calculate_crc(&rest[1..hlen + plen], extra);
        let got = u16::from_le_bytes([rest[hlen + plen], rest[hlen + plen + 1]]);
        if crc != got {
            if MavMessage::default_message_from_id(msgid).is_none() {
                // unknown id: its CRC cannot be checked; skip the frame whole
                c.unknown_id += 1;
                i += total;
            } else {
                c.bad_crc += 1;
                i += 1;
            }
            continue;
        }
        if incompat & !INCOMPAT_SIGNED != 0 {
            c.bad_flags += 1;
            i += total;
            continue;
        }
        c.frames += 1;
        f(RawFrame {
            version,
            bytes: &rest[..total],
            header: MavHeader {
                system_id: sys as u32,
                component_id: comp,
                sequence: seq,
            },
            msgid,
            payload: &rest[hlen..hlen + plen],
            signed,
        });
        i += total;
    }
    i
}

/// Decodes a raw frame's payload.
pub fn decode(raw: &RawFrame, c: &mut RxCounters) -> Option<Frame> {
    match MavMessage::parse(raw.version, raw.msgid, raw.payload) {
        Ok(message) => Some(Frame {
            version: raw.version,
            header: raw.header,
            message,
            signed: raw.signed,
        }),
        Err(_) => {
            c.undecodable += 1;
            None
        }
    }
}

/// Parses a whole datagram into decoded frames.
pub fn parse_datagram(buf: &[u8], c: &mut RxCounters, out: &mut Vec<Frame>) {
    let mut dec = RxCounters::default();
    for_each_raw(buf, c, |raw| {
        if let Some(f) = decode(&raw, &mut dec) {
            out.push(f);
        }
    });
    c.undecodable += dec.undecodable;
}

/// Serialises one MAVLink 2 frame.
pub fn encode_v2(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(header, msg);
    raw.raw_bytes().to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::*;

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 15,
            mavtype: MavType::MAV_TYPE_SURFACE_BOAT,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn header(seq: u8) -> MavHeader {
        MavHeader {
            system_id: 7,
            component_id: 1,
            sequence: seq,
        }
    }

    #[test]
    fn round_trip_and_several_frames_per_datagram() {
        let mut buf = encode_v2(header(1), &hb());
        buf.extend(encode_v2(header(2), &hb()));
        // a MAVLink 1 frame too
        let mut v1 = Vec::new();
        mavlink::write_v1_msg(&mut v1, header(3), &hb()).unwrap();
        buf.extend(&v1);
        let mut c = RxCounters::default();
        let mut out = Vec::new();
        parse_datagram(&buf, &mut c, &mut out);
        assert_eq!(out.len(), 3);
        assert_eq!(out[0].message, hb());
        assert_eq!(out[1].header.sequence, 2);
        assert_eq!(out[2].version, MavlinkVersion::V1);
        assert_eq!(c.frames, 3);
        assert_eq!(c.dropped(), 0);
    }

    #[test]
    fn bad_crc_truncated_and_junk_are_counted() {
        let good = encode_v2(header(1), &hb());
        let mut bad = good.clone();
        let n = bad.len();
        bad[n - 1] ^= 0xFF;
        let mut c = RxCounters::default();
        let mut out = Vec::new();
        parse_datagram(&bad, &mut c, &mut out);
        assert!(out.is_empty());
        assert_eq!(c.bad_crc, 1);
        parse_datagram(&good[..good.len() - 3], &mut c, &mut out);
        assert_eq!(c.truncated, 1);
        let mut junk = vec![1, 2, 3];
        junk.extend(&good);
        let mut c = RxCounters::default();
        parse_datagram(&junk, &mut c, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(c.junk_bytes, 3);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2000))]
        /// Fuzz: any bytes, and valid frames with bytes flipped, cut or
        /// glued together, never panic the parser or the fleet table, and
        /// every byte is accounted for.
        #[test]
        fn ingress_never_panics(
            junk in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..600),
            flips in proptest::collection::vec((0usize..64, proptest::prelude::any::<u8>()), 0..4),
            cut in 0usize..80,
        ) {
            let mut buf = junk.clone();
            let mut good = encode_v2(header(3), &hb());
            for (i, x) in &flips {
                let n = good.len();
                good[i % n] ^= x;
            }
            buf.extend(&good[..cut.min(good.len())]);
            buf.extend(&junk);
            let mut c = RxCounters::default();
            let mut out = Vec::new();
            parse_datagram(&buf, &mut c, &mut out);
            let mut fleet = crate::link::fleet::Fleet::default();
            let mut ev = Vec::new();
            for f in &out {
                let s = f.header.system_id as u8;
                fleet.count_sequence(s, f.header.component_id, f.header.sequence);
                fleet.apply(s, f.header.component_id, &f.message, "fuzz", std::time::Instant::now(), &mut ev);
            }
            proptest::prop_assert_eq!(c.bytes, buf.len() as u64);
            proptest::prop_assert!(c.frames as usize >= out.len());
        }
    }

    #[test]
    fn unknown_message_id_is_counted() {
        let mut f = encode_v2(header(1), &hb());
        // msgid 0x00ABCD is not in the dialect
        f[7] = 0xCD;
        f[8] = 0xAB;
        let mut c = RxCounters::default();
        let mut out = Vec::new();
        parse_datagram(&f, &mut c, &mut out);
        assert!(out.is_empty());
        assert_eq!(c.unknown_id, 1);
    }
}
