"""How fast lockstep runs when the client is not the bottleneck: a raw-UDP client sends one
pre-encoded setpoint per frame and waits for the SYSTEM_TIME frame marker (optionally also
reading every camera frame). Prints one JSON line.

    python hil-tests/lockstep_speed.py [--frames 600] [--camera] [--sitl PATH] [--physics sim]
"""
import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from conftest import free_tcp_port, free_udp_port  # noqa: E402
from qcam import CameraClient  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--camera", action="store_true")
    ap.add_argument("--sitl", default=str(Path(__file__).resolve().parents[1] / "target/release/sitl"))
    ap.add_argument("--physics", default="sim")
    a = ap.parse_args()
    off, gcs, cam = free_udp_port(), free_udp_port(), free_tcp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", off))
    sock.settimeout(5)
    out = tempfile.mkdtemp(prefix="lockstep-speed-")
    cmd = [a.sitl, "run", "--lockstep", "--lockstep-timeout-ms", "2000", "--family", "forest", "--seed", "1",
           "--offboard-port", str(off), "--gcs-port", str(gcs), "--offboard-local-port", "0",
           "--gcs-local-port", "0", "--camera-port", str(cam), "--physics", a.physics, "--out", out]
    if not a.camera:
        cmd.append("--no-camera")
    p = subprocess.Popen(cmd, stderr=subprocess.DEVNULL)
    try:
        mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        sp = mav.set_position_target_local_ned_encode(0, 1, 1, 1, 1479, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)
        _, sitl_addr = sock.recvfrom(65536)  # first datagram (HEARTBEAT) tells us where it is
        camc = CameraClient(cam) if a.camera else None
        if camc:
            camc.read()  # frame 0
        t0 = time.monotonic()
        for _ in range(a.frames):
            sock.sendto(sp, sitl_addr)
            if camc:
                camc.read()
            while True:
                d, _ = sock.recvfrom(65536)
                if d[0] == 0xFD and d[7:10] == b"\x02\x00\x00":  # SYSTEM_TIME: frame done
                    break
        wall = time.monotonic() - t0
        sim_s = a.frames / 15.0
        print(json.dumps({"frames": a.frames, "camera": a.camera, "physics": a.physics, "wall_s": round(wall, 3),
                          "frames_per_s": round(a.frames / wall, 1), "real_time_factor": round(sim_s / wall, 2)}))
    finally:
        p.terminate()
        p.wait(timeout=10)


if __name__ == "__main__":
    main()
