//! The live view's address: where `geometry-node --ws` listens, and what a launch file's
//! `[view] ws` says. Parsed in one place so the launcher refuses a bad address, with the file and
//! line, before any node starts.

use std::net::{IpAddr, Ipv4Addr};
use std::str::FromStr;

/// Where to listen: `PORT` (loopback), `ADDR:PORT` or `[IPv6]:PORT`. Port 0 picks a free port.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WsAddress {
    /// The interface.
    pub ip: IpAddr,
    /// The port (0: any free one).
    pub port: u16,
}

impl WsAddress {
    /// Whether only this machine can connect.
    pub fn is_loopback(&self) -> bool {
        self.ip.is_loopback()
    }
}

impl FromStr for WsAddress {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let expected = "expected PORT, ADDR:PORT or [IPv6]:PORT (e.g. 8765 or 127.0.0.1:8765)";
        if let Ok(port) = s.parse::<u16>() {
            return Ok(Self {
                ip: IpAddr::V4(Ipv4Addr::LOCALHOST),
                port,
            });
        }
        match s.parse::<std::net::SocketAddr>() {
            Ok(a) => Ok(Self {
                ip: a.ip(),
                port: a.port(),
            }),
            Err(_) => Err(format!("{s:?}: {expected}")),
        }
    }
}

impl std::fmt::Display for WsAddress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Display::fmt(&std::net::SocketAddr::new(self.ip, self.port), f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse_with_loopback_as_the_default() {
        let a: WsAddress = "8765".parse().unwrap();
        assert_eq!(a.to_string(), "127.0.0.1:8765");
        assert!(a.is_loopback());
        let a: WsAddress = "0.0.0.0:0".parse().unwrap();
        assert!(!a.is_loopback());
        assert_eq!(a.port, 0);
        let a: WsAddress = "[::1]:9000".parse().unwrap();
        assert!(a.is_loopback());
        assert_eq!(a.to_string(), "[::1]:9000");
        for bad in ["", "localhost:8765", "127.0.0.1", "70000", "1.2.3.4:x"] {
            let e = bad.parse::<WsAddress>().unwrap_err();
            assert!(e.contains("expected PORT"), "{bad}: {e}");
        }
    }
}
