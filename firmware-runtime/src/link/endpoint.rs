//! MAVLink endpoint strings: `udpin:HOST:PORT`, `udpout:HOST:PORT`, `serial:PORT:BAUD`.

use std::net::{SocketAddr, ToSocketAddrs};

/// Where the autopilot is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    /// Bind here and reply to whoever sends (PX4 SITL offboard link: `udpin:0.0.0.0:14540`).
    UdpIn(SocketAddr),
    /// Send to this address from an ephemeral port.
    UdpOut(SocketAddr),
    /// A serial device at a baud rate (bit/s).
    Serial {
        /// Device path, e.g. /dev/ttyACM0.
        port: String,
        /// Baud rate, bit/s.
        baud: u32,
    },
}

/// Why an endpoint string was refused (the message says what is allowed).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("endpoint {text:?}: {detail}; allowed: \"udpin:HOST:PORT\", \"udpout:HOST:PORT\", \"serial:PORT:BAUD\" (e.g. \"udpin:0.0.0.0:14540\", \"serial:/dev/ttyACM0:921600\")")]
pub struct EndpointError {
    /// The string given.
    pub text: String,
    /// What was wrong.
    pub detail: String,
}

impl std::str::FromStr for Endpoint {
    type Err = EndpointError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let err = |detail: &str| EndpointError { text: text.to_string(), detail: detail.to_string() };
        let (scheme, rest) = text.split_once(':').ok_or_else(|| err("no scheme"))?;
        let addr = |rest: &str| -> Result<SocketAddr, EndpointError> {
            rest.to_socket_addrs().ok().and_then(|mut a| a.next()).ok_or_else(|| err("HOST:PORT does not resolve"))
        };
        match scheme {
            "udpin" => Ok(Self::UdpIn(addr(rest)?)),
            "udpout" | "udp" => Ok(Self::UdpOut(addr(rest)?)),
            "serial" => {
                let (port, baud) = rest.rsplit_once(':').ok_or_else(|| err("serial needs PORT:BAUD"))?;
                let baud: u32 = baud.parse().map_err(|_| err("BAUD is not a number"))?;
                if port.is_empty() || baud == 0 {
                    return Err(err("empty port or zero baud"));
                }
                Ok(Self::Serial { port: port.to_string(), baud })
            }
            _ => Err(err("unknown scheme")),
        }
    }
}
