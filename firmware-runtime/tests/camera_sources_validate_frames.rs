//! Camera sources must deliver exactly what the encoder was trained on (320x240 RGB, top row
//! first) or refuse with an error naming the source, never resize or reinterpret silently.

use firmware_runtime::camera::pool::FRAME_BYTES;
use firmware_runtime::camera::replay::PngReplay;
use firmware_runtime::camera::sitl::{parse_header, HEADER_LEN};
use firmware_runtime::camera::{CameraError, FrameSource};

fn header(magic: &[u8; 4], w: u16, h: u16) -> [u8; HEADER_LEN] {
    let mut b = [0u8; HEADER_LEN];
    b[0..4].copy_from_slice(magic);
    b[4..6].copy_from_slice(&1u16.to_le_bytes());
    b[6..8].copy_from_slice(&1u16.to_le_bytes());
    b[8..16].copy_from_slice(&42u64.to_le_bytes());
    b[16..24].copy_from_slice(&1_000_000u64.to_le_bytes());
    b[24..26].copy_from_slice(&w.to_le_bytes());
    b[26..28].copy_from_slice(&h.to_le_bytes());
    b[28..32].copy_from_slice(&(u32::from(w) * u32::from(h) * 3).to_le_bytes());
    b
}

#[test]
fn sitl_header_is_checked() {
    let h = parse_header("cam", &header(b"QCAM", 320, 240)).unwrap();
    assert_eq!((h.frame_id, h.sim_time_us, h.payload_len), (42, 1_000_000, 320 * 240 * 3));
    assert!(matches!(parse_header("cam", &header(b"QCAX", 320, 240)), Err(CameraError::BadHeader { .. })));
    let e = parse_header("cam", &header(b"QCAM", 640, 480)).unwrap_err();
    assert!(e.to_string().contains("640x480") && e.to_string().contains("320x240"), "{e}");
}

fn write_png(path: &std::path::Path, w: u32, h: u32, value: u8) {
    let file = std::fs::File::create(path).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut data = vec![value; (w * h * 3) as usize];
    data[0] = 200; // top-left red
    enc.write_header().unwrap().write_image_data(&data).unwrap();
}

#[test]
fn png_replay_plays_in_name_order_and_refuses_wrong_size() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("replay");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    write_png(&dir.join("b.png"), 320, 240, 20);
    write_png(&dir.join("a.png"), 320, 240, 10);
    let mut replay = PngReplay::open(&dir, 100.0, false).unwrap();
    let mut buf = vec![0u8; FRAME_BYTES];
    let f0 = replay.read_into(&mut buf).unwrap();
    assert_eq!((f0.frame_id, buf[0], buf[1], buf[FRAME_BYTES - 1]), (0, 200, 10, 10));
    let f1 = replay.read_into(&mut buf).unwrap();
    assert_eq!((f1.frame_id, buf[1]), (1, 20));
    assert!(f1.sim_time_us > f0.sim_time_us);
    assert!(matches!(replay.read_into(&mut buf), Err(CameraError::EndOfReplay)));

    write_png(&dir.join("c.png"), 64, 48, 0);
    let mut replay = PngReplay::open(&dir, 100.0, false).unwrap();
    replay.read_into(&mut buf).unwrap();
    replay.read_into(&mut buf).unwrap();
    let e = replay.read_into(&mut buf).unwrap_err();
    assert!(e.to_string().contains("64x48"), "{e}");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert!(matches!(PngReplay::open(&empty, 15.0, true), Err(CameraError::EmptyReplay(_))));
}
