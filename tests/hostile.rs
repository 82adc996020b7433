//! Hostile input, second round (issue 32): attacks the first round did not
//! try, each a reproduction that failed before its fix.

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use common::*;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{MavMessage, RADIO_STATUS_DATA};
use usv_gcs::app::App;
use usv_gcs::link::frame::encode_v2;
use usv_gcs::link::{LinkEvent, SigningKey};

const K: f64 = 10.0;

fn radio_status(sysid: u8, compid: u8, seq: u8) -> Vec<u8> {
    encode_v2(
        MavHeader {
            system_id: sysid as u32,
            component_id: compid,
            sequence: seq,
        },
        &MavMessage::RADIO_STATUS(RADIO_STATUS_DATA {
            rssi: 200,
            remrssi: 190,
            ..Default::default()
        }),
    )
}

/// §1: on a signed link a stranger's unsigned RADIO_STATUS (4 Hz, as
/// systems 7 and 8, from the radio's component id 68 and from the
/// autopilot's 1) went through the route like a signed frame. It held boat
/// 7 out for as long as it was sent ("second source for a known system id:
/// ignored", the boat never appeared), and took the route of boat 8 once
/// that was silent. Now it is radio statistics at most, counted apart.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unsigned_radio_status_never_takes_or_holds_a_route() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path().join("t.db"), "127.0.0.1:0".parse().unwrap(), K);
    cfg.sign_all = true;
    let app = App::start(cfg).await.unwrap();
    let mav = app.mavlink_addr.unwrap();
    let link = app.link.clone();
    let mut events = link.subscribe();
    let key = SigningKey::from_file(&dir.path().join("mavlink-signing.key")).unwrap();
    // the stranger starts first, so that it holds the route before the boats
    let stop = Arc::new(AtomicBool::new(false));
    let stranger = {
        let stop = stop.clone();
        tokio::spawn(async move {
            let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
            let mut seq = 0u8;
            while !stop.load(Ordering::SeqCst) {
                for sysid in [7, 8] {
                    for compid in [68, 1] {
                        let _ = sock.send_to(&radio_status(sysid, compid, seq), mav).await;
                    }
                }
                seq = seq.wrapping_add(1);
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
        })
    };
    wait_for("the stranger heard", 10.0, || {
        let s = link.stats().signing;
        s.radio_unsigned >= 2 && s.unsigned_dropped >= 2
    })
    .await;
    let mut c = usv_gcs::sim::SimConfig::new(2, mav);
    c.first_sysid = 7;
    c.speedup = K;
    c.signing = Some(key);
    let boats = usv_gcs::sim::SimFleet::spawn(c).await.unwrap();
    ready(&app, 2).await;
    assert!(link.vehicle(7).is_some() && link.vehicle(8).is_some());
    // boat 8 falls silent for longer than the link timeout: its route stays
    boats.kill(8);
    let quiet = Instant::now() + Duration::from_secs(6);
    while Instant::now() < quiet {
        if let Ok(Ok(e)) = tokio::time::timeout(Duration::from_millis(100), events.recv()).await {
            assert!(
                !matches!(
                    e,
                    LinkEvent::RouteMoved { .. } | LinkEvent::SysidConflict { .. }
                ),
                "{e:?}"
            );
        }
    }
    let stats = link.stats();
    assert_eq!(
        (stats.route_moves, stats.sysid_conflicts),
        (0, 0),
        "{stats:?}"
    );
    assert!(stats.signing.radio_unsigned > 8, "{:?}", stats.signing);
    stop.store(true, Ordering::SeqCst);
    let _ = stranger.await;
    app.stop().await;
}
