//! The transports: UDP sockets (one serves every boat; `udpout` also has a
//! fixed peer, by name, re-resolved every 10 s), a reconnecting TCP client
//! (the name resolved again on every connect), a TCP server (each client a
//! link of its own) and a serial port (a SiK/RFD900 radio; reopened when it
//! goes away, as a USB radio that is unplugged). Each endpoint's task reads
//! bytes and hands them to the link; sending goes through [`super::Tx`].

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::mpsc;

use super::{EndpointConfig, EndpointHandle, Inner, Target, Tx};

/// Most TCP clients a `tcpin` endpoint serves at once.
pub const MAX_TCP_CLIENTS: usize = 64;
/// Most of them from one IP address (mavlink-router or a radio bridge
/// opens one or two).
pub const MAX_TCP_CLIENTS_PER_IP: usize = 8;
/// A TCP client that sends no frame the link takes within this long of
/// connecting is dropped (64 silent connections held every slot for good).
pub const TCP_FIRST_FRAME: Duration = Duration::from_secs(5);
/// A full endpoint makes room for a new client by dropping the one longest
/// without a frame the link took, if that is longer than this.
pub const TCP_IDLE: Duration = Duration::from_secs(10);
/// How often a `udpout` peer's name is resolved again.
const RESOLVE_EVERY: Duration = Duration::from_secs(10);
/// The receive buffer asked for a UDP endpoint, bytes: one socket serves
/// every boat, and a fleet's telemetry comes in bursts (250 boats a tick
/// apart overflowed Linux's default 208 KiB: 16 k datagrams dropped in
/// 20 s, boats marked lost). The kernel caps it at `net.core.rmem_max`.
pub const UDP_RECV_BUFFER: usize = 4 << 20;

/// A UDP socket bound to `addr` with [`UDP_RECV_BUFFER`] asked for (what
/// the kernel grants is logged when it is less).
fn udp_bind(addr: SocketAddr) -> std::io::Result<UdpSocket> {
    use socket2::{Domain, Protocol, Socket, Type};
    let s = Socket::new(Domain::for_address(addr), Type::DGRAM, Some(Protocol::UDP))?;
    if let Err(e) = s.set_recv_buffer_size(UDP_RECV_BUFFER) {
        tracing::warn!(error = %e, "UDP endpoint: could not enlarge the receive buffer");
    }
    // Linux reports twice what it grants (the doubling covers its
    // bookkeeping): half of that is the data it holds
    let granted = s.recv_buffer_size().unwrap_or(0) / 2;
    if granted < UDP_RECV_BUFFER / 2 {
        tracing::info!(
            granted_kib = granted / 1024,
            "UDP endpoint: the kernel caps the receive buffer (raise net.core.rmem_max for a large fleet: bursts beyond it are dropped)"
        );
    }
    s.set_nonblocking(true)?;
    s.bind(&addr.into())?;
    UdpSocket::from_std(s.into())
}

/// One client of a TCP server endpoint.
struct Client {
    /// Its own number (an address may come back on a new connection).
    id: u64,
    tx: mpsc::UnboundedSender<Vec<u8>>,
    guard: Arc<Guard>,
}

/// What a TCP client's task and the endpoint share: when it last sent a
/// frame the link took, and the endpoint's word that it must go.
pub(crate) struct Guard {
    heard: Mutex<Option<std::time::Instant>>,
    since: std::time::Instant,
    go: tokio::sync::Notify,
}

impl Guard {
    fn new() -> Guard {
        Guard {
            heard: Mutex::new(None),
            since: std::time::Instant::now(),
            go: tokio::sync::Notify::new(),
        }
    }

    fn heard_now(&self) {
        *self.heard.lock().unwrap_or_else(|p| p.into_inner()) = Some(std::time::Instant::now());
    }

    /// When it last sent a frame the link took, or connected.
    fn last(&self) -> std::time::Instant {
        self.heard
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .unwrap_or(self.since)
    }

    fn heard_any(&self) -> bool {
        self.heard
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .is_some()
    }
}

/// The clients of a TCP server endpoint, by address.
#[derive(Clone, Default)]
pub(crate) struct Clients(Arc<Mutex<HashMap<SocketAddr, Client>>>);

impl Clients {
    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<SocketAddr, Client>> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub(crate) fn send(&self, to: SocketAddr, bytes: &[u8]) -> std::io::Result<()> {
        match self.lock().get(&to) {
            Some(c) => {
                c.tx.send(bytes.to_vec())
                    .map_err(|_| std::io::Error::other("TCP client gone"))
            }
            None => Err(std::io::Error::other("no such TCP client")),
        }
    }

    /// Whether a client from `addr` may be served now, making room if it
    /// must: refused beyond [`MAX_TCP_CLIENTS_PER_IP`] from its address;
    /// on a full endpoint the client longest without a frame the link took
    /// is dropped if that is longer than [`TCP_IDLE`], else the new one is
    /// refused. Why, when refused.
    fn admit(&self, addr: SocketAddr) -> Result<(), &'static str> {
        let mut map = self.lock();
        if map.keys().filter(|a| a.ip() == addr.ip()).count() >= MAX_TCP_CLIENTS_PER_IP {
            return Err("too many clients from this address");
        }
        if map.len() < MAX_TCP_CLIENTS {
            return Ok(());
        }
        let idlest = map
            .iter()
            .map(|(a, c)| (c.guard.last(), *a))
            .min()
            .filter(|(last, _)| last.elapsed() >= TCP_IDLE);
        match idlest {
            Some((_, a)) => {
                if let Some(c) = map.remove(&a) {
                    tracing::warn!(address = %a, "TCP endpoint full: dropped the client longest without a frame");
                    c.guard.go.notify_one();
                }
                Ok(())
            }
            None => Err("too many clients"),
        }
    }

    /// Takes a client in; its number.
    fn insert(
        &self,
        addr: SocketAddr,
        tx: mpsc::UnboundedSender<Vec<u8>>,
        guard: Arc<Guard>,
    ) -> u64 {
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
        let id = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.lock().insert(addr, Client { id, tx, guard });
        id
    }

    /// Lets client `id` go (not a later one at the same address).
    fn remove(&self, addr: SocketAddr, id: u64) {
        let mut map = self.lock();
        if map.get(&addr).is_some_and(|c| c.id == id) {
            map.remove(&addr);
        }
    }
}

/// What the endpoint's task reads from.
pub(crate) enum Rx {
    Udp {
        sock: Arc<UdpSocket>,
        /// udpout: the peer to resolve, and where the result goes
        peer: Option<(Target, Arc<Mutex<Option<SocketAddr>>>)>,
    },
    Tcp {
        target: Target,
        outgoing: mpsc::UnboundedReceiver<Vec<u8>>,
    },
    TcpIn {
        listener: TcpListener,
        clients: Clients,
    },
    Serial {
        path: String,
        baud: u32,
        outgoing: mpsc::UnboundedReceiver<Vec<u8>>,
    },
}

fn handle(tx: Tx, local: Option<SocketAddr>, name: String) -> EndpointHandle {
    EndpointHandle {
        tx,
        local,
        fixed_peer: Arc::new(Mutex::new(None)),
        name,
    }
}

pub(crate) async fn open(cfg: &EndpointConfig) -> std::io::Result<(EndpointHandle, Rx)> {
    match cfg {
        EndpointConfig::UdpIn(addr) => {
            let sock = Arc::new(udp_bind(*addr)?);
            let local = sock.local_addr()?;
            Ok((
                handle(Tx::Udp(sock.clone()), Some(local), format!("udpin:{local}")),
                Rx::Udp { sock, peer: None },
            ))
        }
        EndpointConfig::UdpOut(target) => {
            // a name that does not resolve yet (the boat is not up) is
            // retried by the task; a numeric peer is known at once
            let first = target.resolve().await.ok();
            let v6 = first
                .map(|a| a.is_ipv6())
                .unwrap_or(target.host.contains(':'));
            let bind: SocketAddr = if v6 {
                "[::]:0".parse().expect("literal")
            } else {
                "0.0.0.0:0".parse().expect("literal")
            };
            let sock = Arc::new(udp_bind(bind)?);
            let local = sock.local_addr()?;
            let h = handle(
                Tx::Udp(sock.clone()),
                Some(local),
                format!("udpout:{target}"),
            );
            *h.fixed_peer.lock().unwrap_or_else(|p| p.into_inner()) = first;
            let peer = Some((target.clone(), h.fixed_peer.clone()));
            Ok((h, Rx::Udp { sock, peer }))
        }
        EndpointConfig::TcpClient(target) => {
            let (tx, rx) = mpsc::unbounded_channel();
            Ok((
                handle(Tx::Stream(tx), None, format!("tcp:{target}")),
                Rx::Tcp {
                    target: target.clone(),
                    outgoing: rx,
                },
            ))
        }
        EndpointConfig::TcpIn(addr) => {
            let listener = TcpListener::bind(addr).await?;
            let local = listener.local_addr()?;
            let clients = Clients::default();
            Ok((
                handle(
                    Tx::Clients(clients.clone()),
                    Some(local),
                    format!("tcpin:{local}"),
                ),
                Rx::TcpIn { listener, clients },
            ))
        }
        EndpointConfig::Serial { path, baud } => {
            let (tx, rx) = mpsc::unbounded_channel();
            Ok((
                handle(Tx::Stream(tx), None, format!("serial:{path}:{baud}")),
                Rx::Serial {
                    path: path.clone(),
                    baud: *baud,
                    outgoing: rx,
                },
            ))
        }
    }
}

/// Serves one byte stream (a TCP connection or a serial port) until it
/// ends or fails: frames in to the link, our frames out. Returns false when
/// the link is gone (the task should stop).
async fn serve_stream<S: AsyncRead + AsyncWrite + Unpin>(
    inner: &Weak<Inner>,
    idx: usize,
    from: Option<SocketAddr>,
    stream: S,
    outgoing: &mut mpsc::UnboundedReceiver<Vec<u8>>,
    guard: Option<&Guard>,
) -> bool {
    let (mut r, mut w) = tokio::io::split(stream);
    let mut buf = vec![0u8; 16_384];
    let mut pending: Vec<u8> = Vec::new();
    // a TCP server's client: its first frame by a deadline, and gone when
    // the endpoint makes room
    let first_by = tokio::time::sleep(TCP_FIRST_FRAME);
    tokio::pin!(first_by);
    let go = async {
        match guard {
            Some(g) => g.go.notified().await,
            None => std::future::pending().await,
        }
    };
    tokio::pin!(go);
    loop {
        tokio::select! {
            read = r.read(&mut buf) => {
                let n = match read { Ok(0) | Err(_) => return true, Ok(n) => n };
                let Some(i) = inner.upgrade() else { return false };
                pending.extend_from_slice(&buf[..n]);
                let (used, accepted) = i.handle_bytes(idx, from, &pending, true);
                pending.drain(..used);
                if pending.len() > 65_536 {
                    pending.clear();
                }
                if let (Some(g), true) = (guard, accepted > 0) {
                    g.heard_now();
                }
            }
            () = &mut first_by, if guard.is_some_and(|g| !g.heard_any()) => {
                tracing::warn!(address = ?from, "TCP client sent no MAVLink frame the link takes in {} s: dropped", TCP_FIRST_FRAME.as_secs());
                return true;
            }
            () = &mut go => return true,
            out = outgoing.recv() => {
                let Some(bytes) = out else { return false };
                if w.write_all(&bytes).await.is_err() {
                    return true;
                }
            }
        }
    }
}

// Long on purpose: one arm per transport (UDP, TCP client, TCP server, serial), each its receive loop.
pub(crate) async fn run(inner: Weak<Inner>, idx: usize, rx: Rx) {
    match rx {
        Rx::Udp { sock, peer } => {
            if let Some((target, slot)) = peer {
                let weak = inner.clone();
                tokio::spawn(async move {
                    loop {
                        if weak.strong_count() == 0 {
                            return;
                        }
                        match target.resolve().await {
                            Ok(a) => {
                                let mut s = slot.lock().unwrap_or_else(|p| p.into_inner());
                                if *s != Some(a) {
                                    tracing::info!(peer = %target, address = %a, "udpout peer resolved");
                                    *s = Some(a);
                                }
                            }
                            Err(e) => {
                                tracing::debug!(peer = %target, error = %e, "udpout peer does not resolve")
                            }
                        }
                        tokio::time::sleep(RESOLVE_EVERY).await;
                    }
                });
            }
            let mut buf = vec![0u8; 65_536];
            loop {
                let Ok((n, from)) = sock.recv_from(&mut buf).await else {
                    // e.g. ICMP port unreachable reported on Linux: keep serving
                    tokio::time::sleep(Duration::from_millis(1)).await;
                    continue;
                };
                let Some(i) = inner.upgrade() else { return };
                i.handle_bytes(idx, Some(from), &buf[..n], false);
            }
        }
        Rx::Tcp {
            target,
            mut outgoing,
        } => loop {
            // the name is resolved again on every connect
            let connected = match target.resolve().await {
                Ok(addr) => TcpStream::connect(addr).await,
                Err(e) => Err(e),
            };
            let stream = match connected {
                Ok(s) => s,
                Err(e) => {
                    tracing::debug!(%target, error = %e, "TCP endpoint: connect failed; retrying");
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    if inner.strong_count() == 0 {
                        return;
                    }
                    continue;
                }
            };
            tracing::info!(%target, "TCP endpoint connected");
            let _ = stream.set_nodelay(true);
            if !serve_stream(&inner, idx, None, stream, &mut outgoing, None).await {
                return;
            }
            tracing::warn!(%target, "TCP endpoint disconnected; reconnecting");
            tokio::time::sleep(Duration::from_millis(500)).await;
        },
        Rx::TcpIn { listener, clients } => {
            // refusals are told at most once every 10 s (a client may
            // reconnect in a loop), with how many there were
            let mut refused: (Option<std::time::Instant>, u64) = (None, 0);
            loop {
                let Ok((stream, addr)) = listener.accept().await else {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                };
                if inner.strong_count() == 0 {
                    return;
                }
                if let Err(why) = clients.admit(addr) {
                    refused.1 += 1;
                    if refused
                        .0
                        .is_none_or(|t| t.elapsed() >= Duration::from_secs(10))
                    {
                        tracing::warn!(%addr, refused = refused.1, "TCP endpoint: {why}; refused");
                        refused = (Some(std::time::Instant::now()), 0);
                    }
                    continue;
                }
                let (tx, mut rx) = mpsc::unbounded_channel();
                let guard = Arc::new(Guard::new());
                let id = clients.insert(addr, tx, guard.clone());
                let (inner, clients) = (inner.clone(), clients.clone());
                tokio::spawn(async move {
                    tracing::info!(%addr, "TCP client connected");
                    let _ = stream.set_nodelay(true);
                    serve_stream(&inner, idx, Some(addr), stream, &mut rx, Some(&guard)).await;
                    clients.remove(addr, id);
                    tracing::info!(%addr, "TCP client left");
                });
            }
        }
        Rx::Serial {
            path,
            baud,
            mut outgoing,
        } => loop {
            use tokio_serial::SerialPortBuilderExt;
            match tokio_serial::new(&path, baud).open_native_async() {
                Ok(port) => {
                    tracing::info!(%path, baud, "serial endpoint open");
                    if !serve_stream(&inner, idx, None, port, &mut outgoing, None).await {
                        return;
                    }
                    tracing::warn!(%path, "serial endpoint closed; reopening");
                }
                Err(e) => {
                    tracing::debug!(%path, error = %e, "serial endpoint: cannot open; retrying");
                }
            }
            // frames sent while the radio is away are dropped, not queued
            while outgoing.try_recv().is_ok() {}
            tokio::time::sleep(Duration::from_secs(1)).await;
            if inner.strong_count() == 0 {
                return;
            }
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The UDP endpoint's receive buffer is as large as the kernel allows
    /// up to [`UDP_RECV_BUFFER`] (the default 208 KiB dropped a large
    /// fleet's bursts).
    #[tokio::test]
    async fn a_udp_endpoint_holds_a_fleets_burst() {
        let cfg = EndpointConfig::UdpIn("127.0.0.1:0".parse().unwrap());
        let (_h, rx) = open(&cfg).await.unwrap();
        let Rx::Udp { sock, .. } = rx else {
            panic!("not a UDP endpoint")
        };
        let got = socket2::SockRef::from(&*sock).recv_buffer_size().unwrap() / 2;
        let cap = std::fs::read_to_string("/proc/sys/net/core/rmem_max")
            .ok()
            .and_then(|s| s.trim().parse::<usize>().ok())
            .unwrap_or(UDP_RECV_BUFFER);
        assert!(
            got >= UDP_RECV_BUFFER.min(cap),
            "receive buffer {got} bytes, the kernel allows {cap}"
        );
    }
}
