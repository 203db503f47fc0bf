"""The camera stream the companion reads: documented header, 320x240 RGB8, 15 Hz of sim
time, frame ids counting up; in lockstep one frame per setpoint, frame 0 before the start."""
from conftest import FRAME_LOCAL_NED, Client
from qcam import CameraClient


def test_realtime_frames_at_15_hz(start_sitl, open_field):
    s = start_sitl("--scenario", str(open_field))
    Client.connect(s.offboard_port)
    cam = CameraClient(s.camera_port)
    frames = [cam.read() for _ in range(6)]
    cam.close()
    f = frames[-1]
    assert (f.width, f.height, f.pixel_format, len(f.rgb)) == (320, 240, 1, 320 * 240 * 3)
    ids = [x.frame_id for x in frames]
    assert ids == list(range(ids[0], ids[0] + 6)), ids
    dts = [b.sim_time_us - a.sim_time_us for a, b in zip(frames, frames[1:])]
    assert all(60_000 <= d <= 72_000 for d in dts), dts
    assert len(set(f.rgb)) > 4, "image is not blank"


def test_lockstep_one_frame_per_setpoint(start_sitl, open_field):
    s = start_sitl("--scenario", str(open_field), "--lockstep", "--lockstep-timeout-ms", "5000")
    c = Client.connect(s.offboard_port)
    cam = CameraClient(s.camera_port)
    f0 = cam.read()
    assert f0.frame_id == 0 and f0.sim_time_us == 0
    for i in range(1, 6):
        c.send_setpoint(FRAME_LOCAL_NED, 0, 0, 0)
        f = cam.read()
        assert f.frame_id == i, (f.frame_id, i)
        assert abs(f.sim_time_us - i * 66_667) <= 4_000, f.sim_time_us
    cam.close()
