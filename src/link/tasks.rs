//! The link's own periodic work: our HEARTBEAT to every boat and fixed
//! peer (1 Hz), link-loss detection, the rate-limited report windows and
//! the signing timestamps' saves.

use std::collections::HashSet;
use std::net::SocketAddr;
use std::sync::Weak;
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavState, MavType,
};

use super::{Inner, Tx, lock};

impl Inner {
    fn our_heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn send_heartbeats(&self) {
        let hb = Self::our_heartbeat();
        let mut out: Vec<(usize, Option<SocketAddr>, Vec<u8>)> = Vec::new();
        {
            let mut st = lock(&self.state);
            let mut dests: Vec<(u8, usize, Option<SocketAddr>)> = st
                .routes
                .iter()
                .filter(|(s, _)| st.fleet.contains(**s))
                .map(|(s, r)| (*s, r.endpoint, r.addr))
                .collect();
            dests.sort_by_key(|d| d.0);
            let mut seen: HashSet<(usize, Option<SocketAddr>)> = HashSet::new();
            for (sysid, ep, addr) in dests {
                if seen.insert((ep, addr)) {
                    let h = self.header_for(&mut st, sysid);
                    out.push((ep, addr, self.encode(ep, h, &hb)));
                }
            }
            // fixed peers (udpout, tcp) hear us even before they speak
            for (idx, ep) in self.endpoints.iter().enumerate() {
                let peer = *lock(&ep.fixed_peer);
                let fixed = matches!(ep.tx, Tx::Stream(_)) || peer.is_some();
                if fixed && seen.insert((idx, peer)) {
                    let h = self.header_for(&mut st, 0);
                    out.push((idx, peer, self.encode(idx, h, &hb)));
                }
            }
        }
        for (ep, addr, bytes) in out {
            let _ = self.transmit(ep, addr, &bytes);
        }
    }
}

pub(super) async fn heartbeat_task(inner: Weak<Inner>) {
    let period = match inner.upgrade() {
        Some(i) => i.cfg.heartbeat_interval,
        None => return,
    };
    let mut tick = tokio::time::interval(period);
    loop {
        tick.tick().await;
        let Some(i) = inner.upgrade() else { return };
        i.send_heartbeats();
    }
}

pub(super) async fn timeout_task(inner: Weak<Inner>) {
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    loop {
        tick.tick().await;
        let Some(i) = inner.upgrade() else { return };
        if i.signers.iter().flatten().any(|s| lock(s).save_due()) {
            let i = i.clone();
            let _ = tokio::task::spawn_blocking(move || i.save_signing(false)).await;
        }
        let mut events = Vec::new();
        let now = Instant::now();
        {
            let mut st = lock(&i.state);
            st.fleet
                .check_timeouts(now, i.cfg.link_timeout, &mut events);
            if let Some(r) = st.reports.as_mut() {
                for e in r.roll(now) {
                    tracing::warn!(?e, "link reports held back in the last window");
                    events.push(e);
                }
            }
            if let Some(e) = st.texts.roll(now) {
                tracing::warn!(?e, "boats' STATUSTEXTs held back in the last window");
                events.push(e);
            }
        }
        for e in events {
            tracing::info!(?e, "link");
            let _ = i.events.send(e);
        }
    }
}
