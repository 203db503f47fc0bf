"""Reader for the SITL camera stream (TCP, default 127.0.0.1:5600).

Per frame: a 32-byte little-endian header -- magic b"QCAM", version u16 (1), pixel_format u16
(1 = RGB8), frame_id u64, sim_time_us u64, width u16, height u16, payload_len u32 -- then
payload_len bytes of RGB8, row-major, top row first.
"""
from __future__ import annotations

import socket
import struct
import time
from dataclasses import dataclass

HEADER = struct.Struct("<4sHHQQHHI")
assert HEADER.size == 32


@dataclass
class Frame:
    frame_id: int
    sim_time_us: int
    width: int
    height: int
    pixel_format: int
    rgb: bytes


class CameraClient:
    def __init__(self, port: int, host: str = "127.0.0.1", timeout: float = 10.0):
        end = time.monotonic() + timeout
        while True:
            try:
                self.sock = socket.create_connection((host, port), timeout=timeout)
                break
            except OSError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.1)

    def _exact(self, n: int) -> bytes:
        buf = bytearray()
        while len(buf) < n:
            chunk = self.sock.recv(n - len(buf))
            if not chunk:
                raise ConnectionError("camera stream closed")
            buf += chunk
        return bytes(buf)

    def read(self) -> Frame:
        magic, version, fmt, fid, t_us, w, h, n = HEADER.unpack(self._exact(HEADER.size))
        if magic != b"QCAM" or version != 1:
            raise ValueError(f"not a QCAM v1 stream: {magic!r} v{version}")
        return Frame(fid, t_us, w, h, fmt, self._exact(n))

    def close(self) -> None:
        self.sock.close()
