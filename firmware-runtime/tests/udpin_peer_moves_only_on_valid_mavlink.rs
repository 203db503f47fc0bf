//! With `udpin`, flightd answers whoever the autopilot is. Only a datagram that carries a
//! valid MAVLink message from an autopilot may make its sender the peer: garbage, bad-CRC
//! frames or a flood of random bytes from another address must not divert the setpoint
//! stream (found by the hil-tests fault matrix, row 4: before this, the stream followed the
//! flood to the flooder and the autopilot saw none).

use firmware_runtime::control::ports::{AutopilotPort, EventBuf};
use firmware_runtime::link::codec::Sender;
use firmware_runtime::link::endpoint::Endpoint;
use firmware_runtime::link::{MavLink, UdpTransport};
use mavlink::dialects::common::{MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA};
use mavlink::MAVLinkV2MessageRaw;
use std::net::UdpSocket;
use std::time::Duration;

fn autopilot_heartbeat() -> Vec<u8> {
    let mut s = Sender { system_id: 1, component_id: 1, sequence: 0 };
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA { custom_mode: 0, mavtype: MavType::MAV_TYPE_QUADROTOR, autopilot: MavAutopilot::MAV_AUTOPILOT_PX4, base_mode: MavModeFlag::empty(), system_status: MavState::MAV_STATE_STANDBY, mavlink_version: 3 });
    let mut raw = MAVLinkV2MessageRaw::new();
    s.encode(&mut raw, &hb, None).to_vec()
}

fn received(sock: &UdpSocket) -> usize {
    let mut buf = [0u8; 512];
    let mut n = 0;
    while sock.recv_from(&mut buf).is_ok() {
        n += 1;
    }
    n
}

#[test]
fn garbage_from_another_address_does_not_move_the_peer() {
    let endpoint: Endpoint = "udpin:127.0.0.1:0".parse().unwrap();
    let transport = UdpTransport::open(&endpoint).unwrap();
    let addr = transport.local_addr().unwrap();
    let mut link = MavLink::new(transport, 1, 191, None);
    let autopilot = UdpSocket::bind("127.0.0.1:0").unwrap();
    let flooder = UdpSocket::bind("127.0.0.1:0").unwrap();
    for s in [&autopilot, &flooder] {
        s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    }
    let mut events = EventBuf::new();

    // Garbage before any autopilot: nobody to answer.
    flooder.send_to(&[0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0, 1, 2, 3], addr).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    link.poll(&mut events);
    assert!(link.send_heartbeat(true).is_err(), "answered a sender of garbage");

    autopilot.send_to(&autopilot_heartbeat(), addr).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    link.poll(&mut events);
    assert_eq!(events.len(), 1);
    link.send_heartbeat(true).unwrap();
    assert_eq!(received(&autopilot), 1);

    let mut hb = autopilot_heartbeat();
    let last = hb.len() - 1;
    hb[last] ^= 0xFF; // bad CRC
    for i in 0..200u32 {
        let junk: Vec<u8> = (0..(i % 97 + 1)).map(|k| (k * 31 + i) as u8).collect();
        flooder.send_to(if i % 3 == 0 { &hb } else { &junk }, addr).unwrap();
    }
    std::thread::sleep(Duration::from_millis(20));
    link.poll(&mut events);
    link.send_heartbeat(true).unwrap();
    assert_eq!(received(&autopilot), 1, "the autopilot lost the stream to the flooder");
    assert_eq!(received(&flooder), 0);
}
