//! The transports: UDP sockets (one serves every boat; `udpout` also has a
//! fixed peer) and a reconnecting TCP client. Each endpoint's task reads
//! bytes and hands them to the link; sending goes through [`super::Tx`].

use std::net::SocketAddr;
use std::sync::{Arc, Weak};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpStream, UdpSocket};
use tokio::sync::mpsc;

use super::{EndpointConfig, EndpointHandle, Inner, Tx};

/// What the endpoint's task reads from.
pub(crate) enum Rx {
    Udp(Arc<UdpSocket>),
    Tcp {
        addr: SocketAddr,
        outgoing: mpsc::UnboundedReceiver<Vec<u8>>,
    },
}

pub(crate) async fn open(cfg: &EndpointConfig) -> std::io::Result<(EndpointHandle, Rx)> {
    match cfg {
        EndpointConfig::UdpIn(addr) => {
            let sock = Arc::new(UdpSocket::bind(addr).await?);
            let local = sock.local_addr()?;
            Ok((
                EndpointHandle {
                    tx: Tx::Udp(sock.clone()),
                    local: Some(local),
                    fixed_peer: None,
                    name: format!("udpin:{local}"),
                },
                Rx::Udp(sock),
            ))
        }
        EndpointConfig::UdpOut(peer) => {
            let bind: SocketAddr = if peer.is_ipv4() {
                "0.0.0.0:0".parse().expect("literal")
            } else {
                "[::]:0".parse().expect("literal")
            };
            let sock = Arc::new(UdpSocket::bind(bind).await?);
            let local = sock.local_addr()?;
            Ok((
                EndpointHandle {
                    tx: Tx::Udp(sock.clone()),
                    local: Some(local),
                    fixed_peer: Some(*peer),
                    name: format!("udpout:{peer}"),
                },
                Rx::Udp(sock),
            ))
        }
        EndpointConfig::TcpClient(addr) => {
            let (tx, rx) = mpsc::unbounded_channel();
            Ok((
                EndpointHandle {
                    tx: Tx::Tcp(tx),
                    local: None,
                    fixed_peer: None,
                    name: format!("tcp:{addr}"),
                },
                Rx::Tcp {
                    addr: *addr,
                    outgoing: rx,
                },
            ))
        }
    }
}

pub(crate) async fn run(inner: Weak<Inner>, idx: usize, rx: Rx) {
    match rx {
        Rx::Udp(sock) => {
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
        Rx::Tcp { addr, mut outgoing } => loop {
            let stream = match TcpStream::connect(addr).await {
                Ok(s) => s,
                Err(e) => {
                    tracing::debug!(%addr, error = %e, "TCP endpoint: connect failed; retrying");
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    if inner.strong_count() == 0 {
                        return;
                    }
                    continue;
                }
            };
            tracing::info!(%addr, "TCP endpoint connected");
            let _ = stream.set_nodelay(true);
            let (mut r, mut w) = stream.into_split();
            let mut buf = vec![0u8; 16_384];
            let mut pending: Vec<u8> = Vec::new();
            loop {
                tokio::select! {
                    read = r.read(&mut buf) => {
                        let n = match read { Ok(0) | Err(_) => break, Ok(n) => n };
                        let Some(i) = inner.upgrade() else { return };
                        pending.extend_from_slice(&buf[..n]);
                        let used = i.handle_bytes(idx, None, &pending, true);
                        pending.drain(..used);
                        if pending.len() > 65_536 {
                            pending.clear();
                        }
                    }
                    out = outgoing.recv() => {
                        let Some(bytes) = out else { return };
                        if w.write_all(&bytes).await.is_err() {
                            break;
                        }
                    }
                }
            }
            tracing::warn!(%addr, "TCP endpoint disconnected; reconnecting");
            tokio::time::sleep(Duration::from_millis(500)).await;
        },
    }
}
