use super::*;
use crate::link::frame::{RxCounters, encode_v2, for_each_raw};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::*;

fn hb_frame(sys: u8, seq: u8) -> Vec<u8> {
    encode_v2(
        MavHeader {
            system_id: sys as u32,
            component_id: 1,
            sequence: seq,
        },
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
    )
}

fn key() -> SigningKey {
    SigningKey::from_passphrase("harbour")
}

fn check(s: &mut Signer, bytes: &[u8]) -> Vec<Result<Passed, Rejection>> {
    let mut out = Vec::new();
    let mut c = RxCounters::default();
    for_each_raw(bytes, &mut c, |raw| out.push(s.check(&raw)));
    assert_eq!(
        c.dropped(),
        0,
        "the signed frame must parse with a good CRC"
    );
    out
}

#[test]
fn passphrase_is_sha256_like_mavproxy() {
    // SHA-256("abc"), FIPS 180-2 test vector
    let k = SigningKey::from_passphrase("abc");
    assert_eq!(
        k,
        SigningKey::from_hex("ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad")
            .unwrap()
    );
    assert_eq!(SigningKey::parse("abc").unwrap(), k);
    assert_eq!(
        SigningKey::parse("BA7816BF8F01CFEA414140DE5DAE2223B00361A396177A9CB410FF61F20015AD\n")
            .unwrap(),
        k
    );
    assert!(SigningKey::parse("  ").is_err());
    assert!(SigningKey::from_hex("abcd").is_err());
    assert_eq!(format!("{k:?}"), "SigningKey(<redacted>)");
}

#[test]
fn signed_frames_pass_and_everything_else_is_refused() {
    let mut tx = Signer::new(SigningConfig::new(key())).unwrap();
    let mut rx = Signer::new(SigningConfig::new(key())).unwrap();
    let mut f = hb_frame(3, 0);
    tx.sign(&mut f);
    assert_eq!(f.len(), hb_frame(3, 0).len() + 13);
    assert_eq!(check(&mut rx, &f), vec![Ok(Passed::Signed)]);
    // the same frame again: replay
    assert_eq!(check(&mut rx, &f), vec![Err(Rejection::Replayed)]);
    // a newer one passes
    let mut g = hb_frame(3, 1);
    tx.sign(&mut g);
    assert_eq!(check(&mut rx, &g), vec![Ok(Passed::Signed)]);
    // unsigned: dropped
    assert_eq!(
        check(&mut rx, &hb_frame(3, 2)),
        vec![Err(Rejection::Unsigned)]
    );
    // another key
    let mut other = Signer::new(SigningConfig::new(SigningKey::from_passphrase("x"))).unwrap();
    let mut h = hb_frame(4, 0);
    other.sign(&mut h);
    assert_eq!(check(&mut rx, &h), vec![Err(Rejection::BadSignature)]);
    // a forged timestamp (signature no longer matches)
    let mut t = hb_frame(3, 3);
    tx.sign(&mut t);
    let n = t.len();
    t[n - 7] ^= 0x10;
    assert_eq!(check(&mut rx, &t), vec![Err(Rejection::BadSignature)]);
    let c = rx.counters();
    assert_eq!(
        (c.accepted, c.replayed, c.unsigned_dropped, c.bad_signature),
        (2, 1, 1, 2)
    );
}

#[test]
fn a_new_stream_more_than_a_minute_old_is_stale_and_radio_status_may_be_unsigned() {
    let mut tx = Signer::new(SigningConfig::new(key())).unwrap();
    let mut rx = Signer::new(SigningConfig::new(key())).unwrap();
    let mut f = hb_frame(5, 0);
    tx.sign(&mut f);
    // sign() never goes below the clock: build an old frame by hand
    let mut old = Signer::new(SigningConfig::new(key())).unwrap();
    old.timestamp = clock_timestamp() - 2 * ONE_MINUTE;
    let mut g = hb_frame(6, 0);
    // emulate a recorded frame from two minutes ago
    let plen = g[1] as usize;
    let end = V2_HEADER + plen;
    g[2] |= INCOMPAT_SIGNED;
    let crc = mavlink::calculate_crc(&g[1..end], MavMessage::extra_crc(0));
    g[end..end + 2].copy_from_slice(&crc.to_le_bytes());
    g.push(0);
    g.extend_from_slice(&old.timestamp.to_le_bytes()[..6]);
    let sig = signature(&key(), &g[..end + 9]);
    g.extend_from_slice(&sig);
    assert_eq!(check(&mut rx, &g), vec![Err(Rejection::Stale)]);
    assert_eq!(check(&mut rx, &f), vec![Ok(Passed::Signed)]);
    let radio = encode_v2(
        MavHeader {
            system_id: 51,
            component_id: 68,
            sequence: 0,
        },
        &MavMessage::RADIO_STATUS(RADIO_STATUS_DATA::default()),
    );
    assert_eq!(check(&mut rx, &radio), vec![Ok(Passed::Radio)]);
    assert_eq!(rx.counters().radio_unsigned, 1);
    // a RADIO_STATUS from a boat's own component is the boat's frame: signed
    // or dropped (issue 32: a stranger's unsigned one held a boat's route)
    let posing = encode_v2(
        MavHeader {
            system_id: 7,
            component_id: 1,
            sequence: 0,
        },
        &MavMessage::RADIO_STATUS(RADIO_STATUS_DATA::default()),
    );
    assert_eq!(check(&mut rx, &posing), vec![Err(Rejection::Unsigned)]);
    let mut lax = SigningConfig::new(key());
    lax.allow_unsigned = true;
    let mut lax = Signer::new(lax).unwrap();
    assert_eq!(check(&mut lax, &hb_frame(1, 0)), vec![Ok(Passed::Unsigned)]);
    assert_eq!(lax.counters().unsigned_accepted, 1);
}

#[test]
fn timestamps_survive_a_restart_and_never_go_back() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = SigningConfig::new(key());
    cfg.state_file = Some(dir.path().join("signing.state"));
    let mut tx = Signer::new(SigningConfig::new(key())).unwrap();
    // a peer far in the future (clock ahead) pushes our timestamp up
    tx.timestamp = clock_timestamp() + 50 * ONE_MINUTE;
    let mut f = hb_frame(9, 0);
    tx.sign(&mut f);
    let mut a = Signer::new(cfg.clone()).unwrap();
    assert_eq!(check(&mut a, &f), vec![Ok(Passed::Signed)]);
    let seen = a.timestamp();
    assert!(seen >= clock_timestamp() + 49 * ONE_MINUTE);
    assert!(a.save_due());
    a.save().unwrap();
    assert!(!a.save_due());
    drop(a);
    // after the restart: our timestamps continue above the saved one,
    // and the recorded frame is a replay
    let mut b = Signer::new(cfg.clone()).unwrap();
    assert!(b.timestamp() > seen);
    assert_eq!(check(&mut b, &f), vec![Err(Rejection::Replayed)]);
    let mut out = hb_frame(1, 0);
    b.sign(&mut out);
    let n = out.len();
    let mut tsb = [0u8; 8];
    tsb[..6].copy_from_slice(&out[n - 12..n - 6]);
    assert!(u64::from_le_bytes(tsb) > seen);
    // a corrupt state file is an error, not a silent reset
    std::fs::write(cfg.state_file.as_ref().unwrap(), "{not json").unwrap();
    assert!(Signer::new(cfg).is_err());
}

/// A HEARTBEAT signed by pymavlink 2.4.50 (sysid 42, link id 0,
/// timestamp 12345678), and the same frame signed by us.
#[test]
fn pymavlink_signature_vector() {
    let hex = "fd090100002a01000000000000000b03010303b55e004e61bc000000a052867449c5";
    let bytes: Vec<u8> = (0..hex.len() / 2)
        .map(|i| u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).unwrap())
        .collect();
    let key =
        SigningKey::from_hex("0f1e2d3c4b5a69788796a5b4c3d2e1f000112233445566778899aabbccddeeff")
            .unwrap();
    let n = bytes.len();
    assert_eq!(signature(&key, &bytes[..n - 6])[..], bytes[n - 6..]);
    let mut rx = Signer::new(SigningConfig::new(key.clone())).unwrap();
    // more than a minute old as a new stream
    assert_eq!(check(&mut rx, &bytes), vec![Err(Rejection::Stale)]);
    let mut ours = bytes[..n - 15].to_vec();
    ours[2] = 0;
    let crc = mavlink::calculate_crc(&ours[1..ours.len()], MavMessage::extra_crc(0));
    ours.extend_from_slice(&crc.to_le_bytes());
    let mut tx = Signer::new(SigningConfig::new(key)).unwrap();
    tx.sign(&mut ours);
    assert_eq!(
        ours[..n - 12],
        bytes[..n - 12],
        "header, payload, CRC, link id"
    );
}

#[test]
fn mavlink1_and_signed_frames_are_left_alone_by_sign() {
    let mut s = Signer::new(SigningConfig::new(key())).unwrap();
    let mut v1 = Vec::new();
    mavlink::write_v1_msg(
        &mut v1,
        MavHeader::default(),
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
    )
    .unwrap();
    let before = v1.clone();
    s.sign(&mut v1);
    assert_eq!(v1, before);
    let mut f = hb_frame(1, 0);
    s.sign(&mut f);
    let once = f.clone();
    s.sign(&mut f);
    assert_eq!(f, once);
    let mut rx = Signer::new(SigningConfig::new(key())).unwrap();
    assert_eq!(check(&mut rx, &before), vec![Err(Rejection::Unsigned)]);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(1000))]
    /// Signed frames cut, bit-flipped or glued to junk never panic the
    /// signer and never pass with a changed byte.
    #[test]
    fn damaged_signed_frames_never_pass(
        junk in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..64),
        flip in 0usize..64,
        bit in 0u8..8,
    ) {
        let mut tx = Signer::new(SigningConfig::new(key())).unwrap();
        let mut rx = Signer::new(SigningConfig::new(key())).unwrap();
        let mut f = hb_frame(2, 0);
        tx.sign(&mut f);
        let i = flip % f.len();
        f[i] ^= 1 << bit;
        let mut buf = junk.clone();
        buf.extend_from_slice(&f);
        buf.extend_from_slice(&junk);
        let mut c = RxCounters::default();
        let mut passed = 0;
        for_each_raw(&buf, &mut c, |raw| {
            if rx.check(&raw).is_ok() && raw.signed && raw.header.system_id == 2 && raw.msgid == 0 {
                passed += 1;
            }
        });
        proptest::prop_assert_eq!(passed, 0);
    }
}
