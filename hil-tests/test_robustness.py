"""Bad input must be dropped and counted, never crash the autopilot: random datagrams,
broken CRCs, unknown message ids, truncated frames, NaN/absurd and unsupported setpoints."""
import random
import socket
import time

from conftest import FRAME_LOCAL_NED, Client, mav


def test_garbage_datagrams_do_not_crash(start_sitl, open_field):
    s = start_sitl("--scenario", str(open_field))
    c = Client.connect(s.offboard_port)
    # Where the SITL's offboard link lives: the source of its datagrams.
    sitl_addr = next(iter(c.conn.clients))
    rng = random.Random(1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    good = c.conn.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(c.conn.mav)
    for i in range(2000):
        kind = i % 5
        if kind == 0:
            d = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 300)))
        elif kind == 1:
            d = bytearray(good)
            d[-1] ^= 0xFF  # bad CRC
            d = bytes(d)
        elif kind == 2:
            d = b"\xfd" + bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 280)))
        elif kind == 3:
            d = good[: rng.randint(1, len(good) - 1)]  # truncated
        else:
            d = b"\xfd\x09\x00\x00\x00\xff\xbe" + bytes([rng.getrandbits(8) for _ in range(3)]) + b"\x00" * 11
        sock.sendto(d, sitl_addr)
        if i % 100 == 99:
            # Loopback UDP drops what the receive buffer (~270 small datagrams) cannot hold: in
            # one unpaced burst under load only 1601 of 2000 arrived. Let the SITL drain it.
            time.sleep(0.02)
    # NaN, absurd and unsupported setpoints.
    for _ in range(20):
        c.send_setpoint(FRAME_LOCAL_NED, float("nan"), 0, 0)
        c.send_setpoint(FRAME_LOCAL_NED, 1e9, 0, 0)
        c.send_setpoint(FRAME_LOCAL_NED, 1, 0, 0, mask=0)
        c.send_setpoint(3, 1, 0, 0)  # MAV_FRAME_GLOBAL_RELATIVE_ALT: valid enum, unsupported
    c.pump_until(lambda: any("Setpoint ignored" in t for t in c.texts), 3, "STATUSTEXT for ignored setpoints")
    n = c.hb
    c.pump(1.5)
    assert s.proc.poll() is None, "sitl died: " + s.stderr()[-2000:]
    assert c.hb is not n, "still sending HEARTBEAT"
    assert c.set_mode(6) in (mav.MAV_RESULT_DENIED, mav.MAV_RESULT_TEMPORARILY_REJECTED)
    assert s.stop() == 0, s.stderr()[-2000:]
    extra = s.summary()["extra"]
    rx, inp = extra["rx_offboard"], extra["input"]
    print(rx, inp)
    # 400 bad-CRC frames were sent; allow 10 % lost in the kernel on a loaded machine.
    assert rx["bad_crc"] >= 360 and rx["garbage_bytes"] > 1000, f"{rx['datagrams']} datagrams arrived"
    assert inp["setpoints_not_finite"] == 20 and inp["setpoints_absurd"] == 20
    assert inp["setpoints_bad_mask"] == 20 and inp["setpoints_bad_frame"] == 20
