//! How many connections the web process holds open, in all and per peer address; sans-IO.
//!
//! Issue 25 found that half-sent requests (`GET / HTTP/1.1\r\nHost: x\r\n`, never finished)
//! stayed open without limit, so 1100 of them used up the process's file descriptors and no
//! page loaded. Three things bound that now, for the page server and for the Foxglove port:
//!
//! - a [`ConnTable`] admits a connection only while fewer than `max_total` are open and fewer
//!   than `max_per_peer` from its address; a refused one is closed at once (counted), so the
//!   descriptors in use never exceed the caps plus the one being refused;
//! - the request head (or the WebSocket handshake) must arrive within a time limit, so a
//!   connection that holds a slot without finishing its request gives it back;
//! - a page's WebSocket that answers nothing, not even a ping, is closed.
//!
//! With the per-peer cap one host cannot take all the slots; a crowd of hosts can, for at
//! most the header timeout: the test `tests/limits.rs` shows a page loading beside more
//! half-sent connections than the cap.
//!
//! ```text
//!  accept ──► ConnTable::admit(peer) ──refused──► close, count
//!                    │ admitted (a Slot, released when the connection ends)
//!                    ▼
//!            header timeout ──► router / Foxglove SDK ──► WebSocket idle timeout
//! ```

use std::collections::HashMap;
use std::fmt;
use std::net::IpAddr;

/// Why a connection was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Refusal {
    /// `max_total` connections are open.
    Total {
        /// The cap.
        max: u32,
    },
    /// `max_per_peer` connections from this address are open.
    Peer {
        /// The address.
        peer: IpAddr,
        /// The cap.
        max: u32,
    },
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Refusal::Total { max } => write!(f, "{max} connections open (the limit)"),
            Refusal::Peer { peer, max } => {
                write!(f, "{max} connections from {peer} open (the per-peer limit)")
            }
        }
    }
}

/// Open connections, in all and by peer address.
#[derive(Debug, Clone)]
pub struct ConnTable {
    max_total: u32,
    max_per_peer: u32,
    total: u32,
    by_peer: HashMap<IpAddr, u32>,
}

impl ConnTable {
    /// A table admitting at most `max_total` connections, `max_per_peer` from one address
    /// (both at least 1).
    pub fn new(max_total: u32, max_per_peer: u32) -> Self {
        ConnTable {
            max_total: max_total.max(1),
            max_per_peer: max_per_peer.max(1),
            total: 0,
            by_peer: HashMap::new(),
        }
    }

    /// Admits a connection from `peer`, or says why not. An admitted one must be
    /// [`ConnTable::release`]d when it ends.
    ///
    /// # Errors
    /// [`Refusal`] when a cap is reached.
    pub fn admit(&mut self, peer: IpAddr) -> Result<(), Refusal> {
        if self.total >= self.max_total {
            return Err(Refusal::Total {
                max: self.max_total,
            });
        }
        let n = self.by_peer.entry(peer).or_insert(0);
        if *n >= self.max_per_peer {
            return Err(Refusal::Peer {
                peer,
                max: self.max_per_peer,
            });
        }
        *n += 1;
        self.total += 1;
        Ok(())
    }

    /// A connection from `peer` admitted earlier ended.
    pub fn release(&mut self, peer: IpAddr) {
        if let Some(n) = self.by_peer.get_mut(&peer) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                self.by_peer.remove(&peer);
            }
            self.total = self.total.saturating_sub(1);
        }
    }

    /// Connections open.
    pub fn open(&self) -> u32 {
        self.total
    }

    /// Connections open from `peer`.
    pub fn open_from(&self, peer: IpAddr) -> u32 {
        self.by_peer.get(&peer).copied().unwrap_or(0)
    }
}

/// Whether `key` is a valid `Sec-WebSocket-Key` (RFC 6455 4.1: the base64 of 16 bytes, so 24
/// characters ending in `==`, whose last data character carries no bits beyond the 128).
pub fn valid_websocket_key(key: &[u8]) -> bool {
    fn value(c: u8) -> Option<u8> {
        match c {
            b'A'..=b'Z' => Some(c - b'A'),
            b'a'..=b'z' => Some(c - b'a' + 26),
            b'0'..=b'9' => Some(c - b'0' + 52),
            b'+' => Some(62),
            b'/' => Some(63),
            _ => None,
        }
    }
    if key.len() != 24 || &key[22..] != b"==" {
        return false;
    }
    let mut last = 0;
    for &c in &key[..22] {
        match value(c) {
            Some(v) => last = v,
            None => return false,
        }
    }
    // 22 characters carry 132 bits; the 4 beyond the 16th byte must be zero.
    last & 0x0f == 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::Ipv4Addr;

    fn ip(n: u8) -> IpAddr {
        IpAddr::V4(Ipv4Addr::new(10, 0, 0, n))
    }

    #[test]
    fn the_per_peer_cap_leaves_room_for_others() {
        let mut t = ConnTable::new(4, 2);
        assert_eq!(t.admit(ip(1)), Ok(()));
        assert_eq!(t.admit(ip(1)), Ok(()));
        assert_eq!(
            t.admit(ip(1)),
            Err(Refusal::Peer {
                peer: ip(1),
                max: 2
            })
        );
        assert_eq!(t.admit(ip(2)), Ok(()));
        assert_eq!(t.admit(ip(3)), Ok(()));
        assert_eq!(t.admit(ip(4)), Err(Refusal::Total { max: 4 }));
        t.release(ip(1));
        assert_eq!(t.open(), 3);
        assert_eq!(t.open_from(ip(1)), 1);
        assert_eq!(t.admit(ip(4)), Ok(()));
    }

    #[test]
    fn releasing_a_stranger_changes_nothing() {
        let mut t = ConnTable::new(2, 2);
        t.admit(ip(1)).unwrap();
        t.release(ip(9));
        assert_eq!(t.open(), 1);
        t.release(ip(1));
        t.release(ip(1));
        assert_eq!(t.open(), 0);
        assert_eq!(t.open_from(ip(1)), 0);
    }

    #[test]
    fn websocket_keys_must_be_base64_of_16_bytes() {
        // RFC 6455's example.
        assert!(valid_websocket_key(b"dGhlIHNhbXBsZSBub25jZQ=="));
        assert!(valid_websocket_key(b"AAAAAAAAAAAAAAAAAAAAAA=="));
        assert!(!valid_websocket_key(b"not base64 at all!!!!!=="));
        assert!(!valid_websocket_key(b"dGhlIHNhbXBsZSBub25jZQ"));
        assert!(!valid_websocket_key(b"dGhlIHNhbXBsZSBub25jZR=="));
        assert!(!valid_websocket_key(b"dGhlIHNhbXBsZSBub25jZQ=!"));
        assert!(!valid_websocket_key(b""));
        assert!(!valid_websocket_key(b"x"));
    }
}
