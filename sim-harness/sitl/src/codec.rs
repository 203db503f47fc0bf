//! MAVLink framing for UDP datagrams: split a datagram into CRC-checked messages, counting
//! everything that is dropped, and serialise outgoing messages as MAVLink 2.
//!
//! Accepts MAVLink 1 and 2 frames (signed MAVLink 2 frames are accepted without checking
//! the signature: this SITL does not do signing). Garbage bytes between frames, truncated
//! frames, bad CRCs, unknown message ids and payloads that do not decode are skipped and
//! counted in [`RxStats`]; nothing here can panic on input.

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const IFLAG_SIGNED: u8 = 0x01;

/// Counters of what arrived, per link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RxStats {
    pub datagrams: u64,
    pub messages: u64,
    /// Bytes outside any valid frame.
    pub garbage_bytes: u64,
    pub bad_crc: u64,
    pub unknown_id: u64,
    /// CRC fine, payload not decodable (e.g. an enum value the dialect lacks).
    pub undecodable: u64,
    /// Frames with incompatibility flags this SITL does not know.
    pub bad_flags: u64,
}

/// A received message with its sender.
#[derive(Debug, Clone)]
pub struct Received {
    pub header: MavHeader,
    pub version: MavlinkVersion,
    pub msg: MavMessage,
}

/// Splits one datagram into messages.
pub fn parse_datagram(buf: &[u8], stats: &mut RxStats) -> Vec<Received> {
    stats.datagrams += 1;
    let mut out = Vec::new();
    let mut i = 0;
    while i < buf.len() {
        match try_frame(&buf[i..], stats) {
            Some((len, rx)) => {
                if let Some(rx) = rx {
                    stats.messages += 1;
                    out.push(rx);
                }
                i += len;
            }
            None => {
                stats.garbage_bytes += 1;
                i += 1;
            }
        }
    }
    out
}

/// Tries a frame at the start of `b`: None if there is none (skip one byte); Some((len, msg))
/// if a CRC-valid frame of `len` bytes is there (msg None if it did not decode).
fn try_frame(b: &[u8], stats: &mut RxStats) -> Option<(usize, Option<Received>)> {
    let (version, hdr_len, payload_len, seq, sysid, compid, msgid, sig_len) = match *b.first()? {
        STX_V2 => {
            if b.len() < 10 {
                return None;
            }
            let incompat = b[2];
            let sig = if incompat & IFLAG_SIGNED != 0 { 13 } else { 0 };
            if incompat & !IFLAG_SIGNED != 0 {
                stats.bad_flags += 1;
                return None;
            }
            let msgid = u32::from_le_bytes([b[7], b[8], b[9], 0]);
            (MavlinkVersion::V2, 10usize, b[1] as usize, b[4], b[5], b[6], msgid, sig)
        }
        STX_V1 => {
            if b.len() < 6 {
                return None;
            }
            (MavlinkVersion::V1, 6usize, b[1] as usize, b[2], b[3], b[4], u32::from(b[5]), 0)
        }
        _ => return None,
    };
    let crc_at = hdr_len + payload_len;
    let total = crc_at + 2 + sig_len;
    if b.len() < total {
        return None;
    }
    if MavMessage::default_message_from_id(msgid).is_none() {
        // Can't check the CRC without CRC_EXTRA: count once and resync on the next byte.
        stats.unknown_id += 1;
        return None;
    }
    let crc = u16::from_le_bytes([b[crc_at], b[crc_at + 1]]);
    if mavlink::calculate_crc(&b[1..crc_at], MavMessage::extra_crc(msgid)) != crc {
        stats.bad_crc += 1;
        return None;
    }
    let header = MavHeader { system_id: sysid.into(), component_id: compid, sequence: seq };
    match MavMessage::parse(version, msgid, &b[hdr_len..crc_at]) {
        Ok(msg) => Some((total, Some(Received { header, version, msg }))),
        Err(_) => {
            stats.undecodable += 1;
            Some((total, None))
        }
    }
}

/// Serialises `msg` as one MAVLink 2 frame.
pub fn encode_v2(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(header, msg);
    raw.raw_bytes().to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavAutopilot, MavModeFlag, MavState, MavType, HEARTBEAT_DATA};

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0x0006_0000,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn header() -> MavHeader {
        MavHeader { system_id: 255, component_id: 190, sequence: 7 }
    }

    #[test]
    fn round_trip_and_two_frames_in_one_datagram() {
        let mut d = encode_v2(header(), &hb());
        d.extend(encode_v2(header(), &hb()));
        let mut st = RxStats::default();
        let msgs = parse_datagram(&d, &mut st);
        assert_eq!(msgs.len(), 2);
        assert_eq!(msgs[0].header.system_id, 255);
        assert!(matches!(msgs[0].msg, MavMessage::HEARTBEAT(ref h) if h.custom_mode == 0x0006_0000));
        assert_eq!(st.messages, 2);
        assert_eq!(st.garbage_bytes, 0);
    }

    #[test]
    fn garbage_and_bad_crc_are_counted_and_skipped() {
        let good = encode_v2(header(), &hb());
        let mut bad = good.clone();
        let n = bad.len();
        bad[n - 1] ^= 0xff;
        let mut d = vec![0u8, 1, 2, 0xFD, 0xFD, 0xFE];
        d.extend(&bad);
        d.extend(&good);
        let mut st = RxStats::default();
        let msgs = parse_datagram(&d, &mut st);
        assert_eq!(msgs.len(), 1);
        assert_eq!(st.bad_crc, 1);
        assert!(st.garbage_bytes > 0);
    }

    #[test]
    fn random_bytes_never_panic() {
        let mut x: u64 = 0x1234_5678_9abc_def0;
        let mut st = RxStats::default();
        for len in 0..600 {
            let mut d = Vec::with_capacity(len);
            for _ in 0..len {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                d.push(if x.is_multiple_of(7) { 0xFD } else { x as u8 });
            }
            let _ = parse_datagram(&d, &mut st);
        }
        assert_eq!(st.datagrams, 600);
    }

    #[test]
    fn v1_frames_are_accepted() {
        let mut raw = mavlink::MAVLinkV1MessageRaw::new();
        raw.serialize_message(header(), &hb());
        let mut st = RxStats::default();
        let msgs = parse_datagram(raw.raw_bytes(), &mut st);
        assert_eq!(msgs.len(), 1);
        assert_eq!(msgs[0].version, MavlinkVersion::V1);
    }
}
