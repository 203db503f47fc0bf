//! The camera stream's frame header (QCAM v1), shared by the SITL that writes it and the
//! runtime that reads it, so the two cannot disagree on the wire format.
//!
//! Each frame is this 32-byte little-endian header followed by `payload_len` bytes of pixels:
//!
//! | offset | size | field        | value                                   |
//! |--------|------|--------------|-----------------------------------------|
//! | 0      | 4    | magic        | `b"QCAM"`                               |
//! | 4      | 2    | version      | 1                                       |
//! | 6      | 2    | pixel_format | 1 = RGB8                                |
//! | 8      | 8    | frame_id     | frame counter, 0-based, +1 per frame    |
//! | 16     | 8    | sim_time_us  | simulation time of the frame, µs        |
//! | 24     | 2    | width        | px                                      |
//! | 26     | 2    | height       | px                                      |
//! | 28     | 4    | payload_len  | width * height * 3 for RGB8             |
//!
//! RGB8 pixels are row-major, top row first.

/// First four bytes of every header.
pub const MAGIC: [u8; 4] = *b"QCAM";
/// Header version this code reads and writes.
pub const VERSION: u16 = 1;
/// `pixel_format` of 8-bit RGB.
pub const PIXEL_FORMAT_RGB8: u16 = 1;
/// Header length, bytes.
pub const HEADER_LEN: usize = 32;

/// One frame's header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameHeader {
    /// Frame counter, 0-based.
    pub frame_id: u64,
    /// Simulation time of the frame, µs.
    pub sim_time_us: u64,
    /// Image width, px.
    pub width: u16,
    /// Image height, px.
    pub height: u16,
    /// Pixel format (1 = RGB8).
    pub pixel_format: u16,
    /// Bytes of pixels that follow the header.
    pub payload_len: u32,
}

/// Why a header was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HeaderError {
    /// Not a QCAM header (stream out of sync, or not a camera stream).
    #[error("bad magic {0:?} (want b\"QCAM\")")]
    Magic([u8; 4]),
    /// A version this code does not know.
    #[error("camera stream version {0}, this reader knows 1")]
    Version(u16),
}

impl FrameHeader {
    /// Header of an RGB8 frame of `width` x `height` px.
    pub fn rgb8(frame_id: u64, sim_time_us: u64, width: u16, height: u16) -> Self {
        FrameHeader { frame_id, sim_time_us, width, height, pixel_format: PIXEL_FORMAT_RGB8, payload_len: u32::from(width) * u32::from(height) * 3 }
    }

    /// The 32 header bytes.
    pub fn encode(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[0..4].copy_from_slice(&MAGIC);
        b[4..6].copy_from_slice(&VERSION.to_le_bytes());
        b[6..8].copy_from_slice(&self.pixel_format.to_le_bytes());
        b[8..16].copy_from_slice(&self.frame_id.to_le_bytes());
        b[16..24].copy_from_slice(&self.sim_time_us.to_le_bytes());
        b[24..26].copy_from_slice(&self.width.to_le_bytes());
        b[26..28].copy_from_slice(&self.height.to_le_bytes());
        b[28..32].copy_from_slice(&self.payload_len.to_le_bytes());
        b
    }

    /// Parses 32 header bytes; checks magic and version only (sizes are the reader's policy).
    pub fn decode(b: &[u8; HEADER_LEN]) -> Result<Self, HeaderError> {
        let magic = [b[0], b[1], b[2], b[3]];
        if magic != MAGIC {
            return Err(HeaderError::Magic(magic));
        }
        let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        let u64_at = |i: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&b[i..i + 8]);
            u64::from_le_bytes(w)
        };
        let version = u16_at(4);
        if version != VERSION {
            return Err(HeaderError::Version(version));
        }
        Ok(FrameHeader {
            pixel_format: u16_at(6),
            frame_id: u64_at(8),
            sim_time_us: u64_at(16),
            width: u16_at(24),
            height: u16_at(26),
            payload_len: u32::from_le_bytes([b[28], b[29], b[30], b[31]]),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_32_bytes_little_endian_and_round_trips() {
        let h = FrameHeader::rgb8(0x0102, 66_666, 320, 240);
        let b = h.encode();
        assert_eq!(&b[0..4], b"QCAM");
        assert_eq!(&b[4..8], &[1, 0, 1, 0]);
        assert_eq!(&b[8..10], &[2, 1]);
        assert_eq!(u32::from_le_bytes([b[28], b[29], b[30], b[31]]), 320 * 240 * 3);
        assert_eq!(FrameHeader::decode(&b), Ok(h));
        let mut bad = b;
        bad[0] = b'X';
        assert_eq!(FrameHeader::decode(&bad), Err(HeaderError::Magic(*b"XCAM")));
        let mut v2 = b;
        v2[4] = 2;
        assert_eq!(FrameHeader::decode(&v2), Err(HeaderError::Version(2)));
    }
}
