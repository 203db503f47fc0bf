//! Camera RGB8 -> encoder input: NCHW float32, `(pixel * scale - mean[c]) / std[c]`, values
//! from the encoder's model card (`normalisation`).

use nav_core::avoid::{IMAGE_HEIGHT, IMAGE_WIDTH};

/// The card's normalisation: RGB order, NCHW layout (checked when the card is loaded).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalisation {
    /// Factor applied to the u8 value first (1/255 maps to [0, 1]).
    pub scale: f32,
    /// Per-channel mean subtracted after scaling (R, G, B).
    pub mean: [f32; 3],
    /// Per-channel divisor after the mean (R, G, B), > 0.
    pub std: [f32; 3],
}

impl Default for Normalisation {
    fn default() -> Self {
        Self { scale: 1.0 / 255.0, mean: [0.0; 3], std: [1.0; 3] }
    }
}

/// Convert a 320x240 RGB8 frame (row-major, top row first) into `out` ([1, 3, 240, 320] NCHW).
/// Short input leaves the rest of `out` untouched (the pool guarantees full frames).
pub fn rgb8_to_nchw(rgb: &[u8], norm: &Normalisation, out: &mut [f32]) {
    let plane = IMAGE_WIDTH * IMAGE_HEIGHT;
    let (r, rest) = out.split_at_mut(plane.min(out.len()));
    let (g, b) = rest.split_at_mut(plane.min(rest.len()));
    let k: [f32; 3] = std::array::from_fn(|c| norm.scale / norm.std[c]);
    let o: [f32; 3] = std::array::from_fn(|c| norm.mean[c] / norm.std[c]);
    for (i, px) in rgb.chunks_exact(3).take(plane).enumerate() {
        if let (Some(r), Some(g), Some(b)) = (r.get_mut(i), g.get_mut(i), b.get_mut(i)) {
            *r = f32::from(px[0]) * k[0] - o[0];
            *g = f32::from(px[1]) * k[1] - o[1];
            *b = f32::from(px[2]) * k[2] - o[2];
        }
    }
}
