//! The master link's UDP socket: a large receive buffer (SO_RCVBUF) so a burst of junk does
//! not push a master datagram out of the kernel queue, and draining the socket to empty on
//! every wake-up (bounded per wake-up so the control tick is never starved).

use std::io;
use std::net::{SocketAddr, UdpSocket};

/// Most datagrams handled per wake-up before the loop goes back to its other work.
pub const MAX_DRAIN: usize = 4096;

/// Bind a non-blocking UDP socket at `addr` asking for `receive_buffer` bytes of SO_RCVBUF;
/// returns the socket and the buffer the kernel granted (Linux reports twice the request,
/// capped by net.core.rmem_max).
pub fn bind(addr: SocketAddr, receive_buffer: usize) -> io::Result<(UdpSocket, usize)> {
    let domain = socket2::Domain::for_address(addr);
    let s = socket2::Socket::new(domain, socket2::Type::DGRAM, Some(socket2::Protocol::UDP))?;
    // A request above rmem_max is silently capped by the kernel; the granted size is logged.
    let _ = s.set_recv_buffer_size(receive_buffer);
    s.set_nonblocking(true)?;
    s.bind(&addr.into())?;
    let granted = s.recv_buffer_size().unwrap_or(0);
    Ok((s.into(), granted))
}

/// Take up to [`MAX_DRAIN`] datagrams waiting on a non-blocking socket (`recv` is its
/// `recv_from` / tokio's `try_recv_from`), handing each to `each`; returns how many. Any
/// error ends the drain ("would block" is the normal end; an ICMP port-unreachable from a
/// vanished peer must not stop the gateway).
pub fn drain(
    buf: &mut [u8],
    mut recv: impl FnMut(&mut [u8]) -> io::Result<(usize, SocketAddr)>,
    mut each: impl FnMut(&[u8], SocketAddr),
) -> usize {
    let mut n = 0;
    while n < MAX_DRAIN {
        match recv(buf) {
            Ok((len, from)) => {
                n += 1;
                each(&buf[..len.min(buf.len())], from);
            }
            Err(_) => break,
        }
    }
    n
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn a_large_buffer_is_granted_and_a_burst_is_drained() {
        let (rx, granted) = bind("127.0.0.1:0".parse().unwrap(), 1 << 20).unwrap();
        // Linux doubles the request (bookkeeping), capped by rmem_max: at least the default.
        assert!(granted >= 200_000, "{granted}");
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let to = rx.local_addr().unwrap();
        for k in 0..500u32 {
            tx.send_to(&k.to_be_bytes(), to).unwrap();
        }
        let mut buf = [0u8; 2048];
        let mut seen = Vec::new();
        // Loopback delivery is synchronous: all 500 are queued once send_to returned.
        let n = drain(&mut buf, |b| rx.recv_from(b), |d, _| seen.push(d.to_vec()));
        assert_eq!(n, 500);
        assert_eq!(seen[499], 499u32.to_be_bytes().to_vec());
        assert_eq!(drain(&mut buf, |b| rx.recv_from(b), |_, _| {}), 0);
    }
}
