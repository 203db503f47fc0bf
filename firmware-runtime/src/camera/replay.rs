//! Replay a folder of 320x240 PNGs (sorted by file name) at a fixed rate, as a camera.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::{CameraError, FrameSource, SourceFrame};
use nav_core::avoid::{IMAGE_HEIGHT, IMAGE_WIDTH};

/// A folder of PNGs played back as frames; sim time = frame index / rate.
pub struct PngReplay {
    files: Vec<PathBuf>,
    next: usize,
    frame_id: u64,
    period: Duration,
    next_due: Option<Instant>,
    looping: bool,
    decoded: Vec<u8>,
}

impl PngReplay {
    /// List `dir`'s `.png` files; play them at `rate_hz`, from the start again if `looping`.
    pub fn open(dir: &Path, rate_hz: f64, looping: bool) -> Result<Self, CameraError> {
        let entries = std::fs::read_dir(dir).map_err(|source| CameraError::Io { what: dir.display().to_string(), source })?;
        let mut files: Vec<PathBuf> = entries
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(CameraError::EmptyReplay(dir.to_path_buf()));
        }
        Ok(Self {
            files,
            next: 0,
            frame_id: 0,
            period: Duration::from_secs_f64(1.0 / rate_hz.max(0.1)),
            next_due: None,
            looping,
            decoded: Vec::new(),
        })
    }

    /// Number of files in the replay.
    pub fn len(&self) -> usize {
        self.files.len()
    }

    /// True if there are no files (never: `open` refuses an empty folder).
    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }
}

/// Decode `path` into `rgb` (320x240 RGB8; RGBA and grey are converted), using `scratch`.
pub fn decode_png(path: &Path, rgb: &mut [u8], scratch: &mut Vec<u8>) -> Result<(), CameraError> {
    let png_err = |detail: String| CameraError::Png { path: path.to_path_buf(), detail };
    let file = std::fs::File::open(path).map_err(|source| CameraError::Io { what: path.display().to_string(), source })?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = decoder.read_info().map_err(|e| png_err(e.to_string()))?;
    let size = reader.output_buffer_size().ok_or_else(|| png_err("image too large".into()))?;
    scratch.resize(size, 0);
    let info = reader.next_frame(scratch).map_err(|e| png_err(e.to_string()))?;
    if info.width as usize != IMAGE_WIDTH || info.height as usize != IMAGE_HEIGHT {
        return Err(CameraError::Size { what: path.display().to_string(), width: info.width, height: info.height });
    }
    let channels = info.color_type.samples();
    let src = &scratch[..info.buffer_size()];
    for (dst, px) in rgb.chunks_exact_mut(3).zip(src.chunks_exact(channels)) {
        match channels {
            1 | 2 => dst.fill(px[0]),
            _ => dst.copy_from_slice(&px[..3]),
        }
    }
    Ok(())
}

impl FrameSource for PngReplay {
    fn read_into(&mut self, rgb: &mut [u8]) -> Result<SourceFrame, CameraError> {
        if self.next >= self.files.len() {
            if !self.looping {
                return Err(CameraError::EndOfReplay);
            }
            self.next = 0;
        }
        let due = *self.next_due.get_or_insert_with(Instant::now);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
        self.next_due = Some(due + self.period);
        decode_png(&self.files[self.next], rgb, &mut self.decoded)?;
        self.next += 1;
        let frame = SourceFrame {
            frame_id: self.frame_id,
            sim_time_us: (self.frame_id as f64 * self.period.as_secs_f64() * 1e6) as u64,
        };
        self.frame_id += 1;
        Ok(frame)
    }

    fn retry_on_error(&self) -> bool {
        false
    }
}
