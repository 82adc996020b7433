//! The receive path, as stages over one frame: verify (signing) → route
//! (the system id policy) → record (tlogs) → decode → apply (the vehicle
//! table) → match (command acknowledgements). The stages run under the
//! link's lock and only push events; the events are published after it.

use std::net::SocketAddr;
use std::sync::{Arc, MutexGuard};
use std::time::Instant;

use mavlink::dialects::ardupilotmega::MavMessage;

use super::fence;
use super::frame::{self, RawFrame, RxCounters, decode};
use super::routes::{Heard, hear};
use super::signing::{Passed, Signer};
use super::tlog::TlogWriter;
use super::{Inner, Link, LinkEvent, State, lock, reports};

/// One batch of bytes from one source, being taken apart.
struct Rx<'a> {
    inner: &'a Inner,
    st: &'a mut State,
    signer: Option<MutexGuard<'a, Signer>>,
    endpoint: usize,
    from: Option<SocketAddr>,
    /// The source for people (address or endpoint name).
    address: String,
    now: Instant,
    events: Vec<LinkEvent>,
    /// Boats heard for the first time.
    appeared: Vec<u8>,
    /// Frames the link took (verified and routed).
    accepted: usize,
}

impl Rx<'_> {
    fn frame(&mut self, raw: RawFrame) {
        let sys = raw.header.system_id as u8;
        // (an unsigned radio's RADIO_STATUS on a signed link is counted by
        // the signer and goes no further: its system id is anyone's claim)
        if !matches!(
            self.verify(&raw, sys),
            Some(Passed::Signed | Passed::Unsigned)
        ) || sys == self.inner.cfg.system_id
            || !self.route(sys)
        {
            return;
        }
        self.accepted += 1;
        self.record(sys, raw.bytes);
        let mut dec = RxCounters::default();
        let Some(f) = decode(&raw, &mut dec) else {
            self.st.stats.rx.undecodable += dec.undecodable;
            return;
        };
        let compid = raw.header.component_id;
        self.st
            .fleet
            .count_sequence(sys, compid, raw.header.sequence);
        self.apply(sys, compid, &f.message);
        self.match_ack(sys, &f.message);
    }

    /// A signed endpoint takes only well-signed frames (rate-limited
    /// reports); what passed, or `None`. An unsigned endpoint passes all.
    fn verify(&mut self, raw: &RawFrame, sys: u8) -> Option<Passed> {
        let why = match self.signer.as_mut().map(|s| s.check(raw)) {
            None => return Some(Passed::Unsigned),
            Some(Ok(p)) => return Some(p),
            Some(Err(why)) => why,
        };
        let address = self.address.clone();
        if self.reports().admit(why.as_str(), sys, &address) {
            tracing::warn!(sysid = sys, from = %address, reason = why.as_str(), "MAVLink frame refused on a signed link");
            self.events.push(LinkEvent::Rejected {
                system_id: sys,
                address,
                reason: why,
            });
        }
        None
    }

    fn reports(&mut self) -> &mut reports::Reports {
        let now = self.now;
        self.st
            .reports
            .get_or_insert_with(|| reports::Reports::new(now))
    }

    /// The system id policy ([`super::routes`]); whether the frame is the boat's.
    fn route(&mut self, sys: u8) -> bool {
        let timeout = self.inner.cfg.link_timeout;
        let heard = hear(
            &mut self.st.routes,
            sys,
            self.endpoint,
            self.from,
            self.now,
            timeout,
        );
        let address = self.address.clone();
        match heard {
            Heard::Known | Heard::New => {}
            Heard::Conflict { known } => {
                self.st.stats.sysid_conflicts += 1;
                if self.reports().admit("sysid_conflict", sys, &address) {
                    let known = self.inner.route_name(&known);
                    tracing::warn!(sysid = sys, %known, claimed_by = %address, "second source for a known system id: ignored");
                    self.events.push(LinkEvent::SysidConflict {
                        system_id: sys,
                        known,
                        claimed_by: address,
                    });
                }
            }
            Heard::Moved { from } => {
                // a silent route gives way, and the operator hears of it
                self.st.stats.route_moves += 1;
                if self.reports().admit("route_moved", sys, &address) {
                    let from_name = self.inner.route_name(&from);
                    tracing::warn!(sysid = sys, from = %from_name, to = %address, "a system id is now heard from another address");
                    self.events.push(LinkEvent::RouteMoved {
                        system_id: sys,
                        from: from_name,
                        to: address,
                    });
                }
            }
        }
        heard.accepted()
    }

    /// Only what was accepted is recorded: the server's tlog, the runs'.
    fn record(&mut self, sys: u8, bytes: &[u8]) {
        if let Some(t) = &self.inner.tlog {
            let _ = lock(t).write(TlogWriter::now_us(), bytes);
        }
        self.inner.log_run(sys, bytes);
    }

    fn apply(&mut self, sys: u8, compid: u8, msg: &MavMessage) {
        let before = self.events.len();
        let (now, address) = (self.now, &self.address);
        self.st
            .fleet
            .apply(sys, compid, msg, address, now, &mut self.events);
        // a boat's STATUSTEXTs as events: each text once a window, a few
        // (the vehicle's last text and count are kept for every one)
        if let (
            MavMessage::STATUSTEXT(_),
            Some(LinkEvent::StatusText {
                system_id, text, ..
            }),
        ) = (msg, self.events.last())
            && self.events.len() > before
            && !self.st.texts.admit(*system_id, text, now)
        {
            self.events.pop();
        }
        for e in &self.events[before..] {
            if let LinkEvent::Appeared { system_id, .. } = e {
                self.appeared.push(*system_id);
            }
        }
    }

    /// A COMMAND_ACK for us goes to whoever waits for it.
    fn match_ack(&mut self, sys: u8, msg: &MavMessage) {
        let own = self.inner.cfg.system_id;
        if let MavMessage::COMMAND_ACK(ack) = msg
            && (ack.target_system == 0 || ack.target_system == own)
        {
            self.st.pending.retain(|p| !p.tx.is_closed());
            for p in &self.st.pending {
                if p.sysid == sys && p.command == ack.command as u32 {
                    let _ = p.tx.send(ack.result);
                }
            }
        }
        fence::route_reply(&mut self.st.transfers, own, sys, msg);
    }
}

impl Inner {
    /// Everything that arrives on any endpoint comes through here; returns
    /// the bytes used (a stream keeps the rest for the next read) and how
    /// many frames the link took (a client that sends none is nobody's).
    pub(crate) fn handle_bytes(
        self: &Arc<Self>,
        endpoint: usize,
        from: Option<SocketAddr>,
        buf: &[u8],
        stream: bool,
    ) -> (usize, usize) {
        if self.stopped.load(std::sync::atomic::Ordering::SeqCst) {
            return (buf.len(), 0);
        }
        let address = match from {
            Some(a) => a.to_string(),
            None => self.endpoints[endpoint].name.clone(),
        };
        let (used, accepted, events, appeared) = {
            let mut guard = lock(&self.state);
            let mut rx = Rx {
                inner: self,
                st: &mut guard,
                signer: self
                    .signers
                    .get(endpoint)
                    .and_then(|s| s.as_ref())
                    .map(lock),
                endpoint,
                from,
                address,
                now: Instant::now(),
                events: Vec::new(),
                appeared: Vec::new(),
                accepted: 0,
            };
            let mut counts = RxCounters::default();
            let used = if stream {
                frame::for_each_raw_stream(buf, &mut counts, |raw| rx.frame(raw))
            } else {
                frame::for_each_raw(buf, &mut counts, |raw| rx.frame(raw));
                buf.len()
            };
            rx.st.stats.rx.add(&counts);
            (used, rx.accepted, rx.events, rx.appeared)
        };
        for e in events {
            let _ = self.events.send(e);
        }
        if self.cfg.request_streams {
            for sysid in appeared {
                let link = Link {
                    inner: self.clone(),
                };
                tokio::spawn(async move {
                    let _ = link.request_streams(sysid).await;
                });
            }
        }
        (used, accepted)
    }
}
