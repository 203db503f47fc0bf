//! Direct convolution for the encoder: f32, batch 1, group 1, any kernel and stride, zero
//! padding, bias and ReLU fused, as a tract op that replaces chains of `Conv` (+ `Max(x, 0)`)
//! in the typed graph before tract optimises it.
//!
//! Why: tract lowers each convolution to lazy im2col + its 16x6 matrix kernel, and packing
//! the im2col panels costs ~16% of the encoder on its own; onnxruntime's default (its NCHWc
//! direct convolution) is ~25% faster than its own im2col path on this model. This op packs
//! nothing per output point. Between two of these ops activations stay channel-blocked,
//! `[1, C/8, H, W, 8]` (NCHW8c); the first op of a chain reads NCHW and the last one writes
//! NCHW, so the rest of the graph sees tract's usual layout. Each op copies its input once
//! into a zero-padded buffer, then each step of the inner loop loads the weights of 16 output
//! channels (two AVX2 vectors), broadcasts one input value for each of 6 consecutive output
//! points and does 12 FMAs. Output-channel tiles are split across tract's executor
//! (`multithread-mm`), one contiguous range per thread. On aarch64 the same tiles run on NEON
//! (16 output channels as four 128-bit vectors, 24 FMLAs by element per step), selected at run
//! time by [`cpu_supported`].
//!
//! Sums are accumulated in a different order than tract's matrix kernel (input-channel block,
//! kernel row, kernel column, channel in block), so outputs differ from tract's by rounding
//! only (`verify-model` holds them to 1e-4 of the exporter's reference).

use std::cell::RefCell;
use std::sync::{Arc, Mutex};

use tract_onnx::prelude::{tvec, DatumType, OutletId, Tensor, TractError, TractResult, TVec, TValue, TypedFact, TypedModel, TypedModelPatch};
use tract_onnx::tract_core::internal::{Cost, EvalContext, EvalOp, Op, StaticName, TDim, TypedOp, Validation};
use tract_onnx::tract_core::ops::binary::TypedBinOp;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat};
use tract_onnx::tract_core::ops::math::Max;
use tract_onnx::tract_core::ops::nn::DataFormat;
use tract_onnx::tract_core::tract_linalg::multithread::{current_threading_element_threshold, par_chunks_mut};

use super::winograd::WinogradConv;

/// Channels per block of the blocked layout (one AVX2 vector).
pub const BLOCK: usize = 8;
/// Output channels per tile (two vectors of weights per step).
const OC_TILE: usize = 16;
/// Output points per tile (one broadcast each per step).
const PX_TILE: usize = 6;

/// Memory layout of an activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Layout {
    /// `[1, C, H, W]`.
    Nchw,
    /// `[1, C/8, H, W, 8]`.
    Blocked,
}

/// Shape of one convolution, as the kernel needs it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ConvGeometry {
    /// Input channels.
    pub in_channels: usize,
    /// Output channels (a multiple of 16).
    pub out_channels: usize,
    /// Kernel height and width.
    pub kernel: [usize; 2],
    /// Stride along H and W.
    pub stride: [usize; 2],
    /// Zero padding before the first row and column.
    pub pad_before: [usize; 2],
    /// Input height and width.
    pub input_hw: [usize; 2],
    /// Output height and width.
    pub output_hw: [usize; 2],
}

impl ConvGeometry {
    /// Output row length rounded up to whole tiles (the kernel computes, and discards, the
    /// points past the row's end).
    fn wo_padded(&self) -> usize {
        self.output_hw[1].div_ceil(PX_TILE) * PX_TILE
    }
    /// Padded input columns the output reads.
    fn padded_cols(&self) -> usize {
        (self.wo_padded() - 1) * self.stride[1] + self.kernel[1]
    }
    /// Padded input rows the output reads.
    fn padded_rows(&self) -> usize {
        (self.output_hw[0] - 1) * self.stride[0] + self.kernel[0]
    }
    /// Multiply-accumulates per run.
    pub fn macs(&self) -> usize {
        self.out_channels * self.output_hw[0] * self.output_hw[1] * self.in_channels * self.kernel[0] * self.kernel[1]
    }
    fn input_len(&self) -> usize {
        self.in_channels * self.input_hw[0] * self.input_hw[1]
    }
    fn output_len(&self) -> usize {
        self.out_channels * self.output_hw[0] * self.output_hw[1]
    }
}

/// Why a convolution cannot run as [`DirectConv`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Unsupported {
    /// This CPU has no kernel: neither x86_64 with AVX2 + FMA nor aarch64 with NEON.
    #[error("the direct convolution needs x86_64 with AVX2 and FMA, or aarch64 with NEON")]
    Cpu,
    /// The geometry or layout is outside what the kernel handles.
    #[error("unsupported convolution: {0}")]
    Shape(&'static str),
}

/// Whether this machine can run the kernel (and [`WinogradConv`]'s): x86_64 with AVX2 + FMA,
/// or aarch64 with NEON (the same tiles, each 8-lane vector as two 128-bit ones).
pub fn cpu_supported() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(target_arch = "aarch64")]
    {
        std::arch::is_aarch64_feature_detected!("neon")
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        false
    }
}

/// Input channels per block of the padded input: 8 for a blocked input; for an NCHW input
/// with 3 channels (an RGB image) all three, interleaved (HWC); else 1 (NCHW as it is).
fn in_block(input: Layout, in_channels: usize) -> usize {
    match input {
        Layout::Blocked => BLOCK,
        Layout::Nchw if in_channels == 3 => 3,
        Layout::Nchw => 1,
    }
}

/// One convolution with its weights packed for the kernel:
/// `[oc / 16][ic / b][kh][kw][b][16]`, `b` = [`in_block`].
#[derive(Debug, Clone)]
pub struct DirectConv {
    geo: ConvGeometry,
    input: Layout,
    output: Layout,
    weights: Vec<f32>,
    bias: Vec<f32>,
    relu: bool,
}

impl DirectConv {
    /// Pack `kernel` (OIHW, `[oc, ic, kh, kw]`, C order) and `bias` (`[oc]`).
    pub fn new(geo: ConvGeometry, kernel: &[f32], bias: &[f32], relu: bool, input: Layout, output: Layout) -> Result<Self, Unsupported> {
        if !cpu_supported() {
            return Err(Unsupported::Cpu);
        }
        let ConvGeometry { in_channels: ic, out_channels: oc, kernel: [kh, kw], stride: [sy, sx], .. } = geo;
        if oc == 0 || oc % OC_TILE != 0 {
            return Err(Unsupported::Shape("output channels not a multiple of 16"));
        }
        if ic == 0 || kh == 0 || kw == 0 || sy == 0 || sx == 0 || geo.output_hw[0] == 0 || geo.output_hw[1] == 0 {
            return Err(Unsupported::Shape("empty kernel, stride or output"));
        }
        if input == Layout::Blocked && ic % BLOCK != 0 {
            return Err(Unsupported::Shape("blocked input needs input channels in multiples of 8"));
        }
        if kernel.len() != oc * ic * kh * kw || bias.len() != oc {
            return Err(Unsupported::Shape("kernel or bias size disagrees with the geometry"));
        }
        let b = in_block(input, ic);
        let mut weights = vec![0f32; oc * ic * kh * kw];
        let mut at = 0;
        for ot in 0..oc / OC_TILE {
            for cb in 0..ic / b {
                for i in 0..kh {
                    for j in 0..kw {
                        for ci in 0..b {
                            let c = cb * b + ci;
                            for lane in 0..OC_TILE {
                                let o = ot * OC_TILE + lane;
                                weights[at] = kernel[((o * ic + c) * kh + i) * kw + j];
                                at += 1;
                            }
                        }
                    }
                }
            }
        }
        Ok(Self { geo, input, output, weights, bias: bias.to_vec(), relu })
    }

    /// The geometry.
    pub fn geometry(&self) -> &ConvGeometry {
        &self.geo
    }

    fn in_block(&self) -> usize {
        in_block(self.input, self.geo.in_channels)
    }

    /// Convolve `input` into `output` (layouts as built), splitting output-channel tiles over
    /// the current tract executor. `padded` is scratch (grown here, reused across calls).
    pub fn run(&self, input: &[f32], output: &mut [f32], padded: &mut Vec<f32>) {
        let g = &self.geo;
        assert_eq!(input.len(), g.input_len(), "DirectConv input size");
        assert_eq!(output.len(), g.output_len(), "DirectConv output size");
        self.pad_input(input, padded);
        let padded: &[f32] = padded;
        let unit = OC_TILE * g.output_hw[0] * g.output_hw[1];
        // Two thresholds of work makes `par_chunks_mut` give each executor thread one chunk
        // (one contiguous range of output-channel tiles: its weights stay in that core's cache).
        let work = 2 * current_threading_element_threshold().max(1);
        let result = par_chunks_mut(output, unit, work, |first, chunk| {
            // SAFETY: cpu_supported() was checked in new(); `padded` holds the layout
            // pad_input() wrote for this geometry; `chunk` is exactly the output of tiles
            // `first..first + chunk.len() / unit`.
            unsafe { self.run_tiles(padded, chunk, first..first + chunk.len() / unit) };
            Ok(())
        });
        debug_assert!(result.is_ok());
    }

    /// Copy `input` into the zero-padded `[ic / b][padded_rows][padded_cols][b]`.
    fn pad_input(&self, input: &[f32], padded: &mut Vec<f32>) {
        let g = &self.geo;
        let b = self.in_block();
        let ([h, w], [pt, pl]) = (g.input_hw, g.pad_before);
        let (rows, cols) = (g.padded_rows(), g.padded_cols());
        let need = g.in_channels * rows * cols;
        if padded.len() < need {
            padded.resize(need, 0.0);
        }
        let row_len = cols * b;
        // A block read from an NCHW input gathers its channels from separate planes.
        let interleave = self.input == Layout::Nchw && b > 1;
        for cb in 0..g.in_channels / b {
            for r in 0..rows {
                let dst = &mut padded[(cb * rows + r) * row_len..][..row_len];
                match r.checked_sub(pt).filter(|&ih| ih < h) {
                    None => dst.fill(0.0),
                    Some(ih) => {
                        let start = (pl * b).min(row_len);
                        let end = ((pl + w) * b).min(row_len);
                        dst[..start].fill(0.0);
                        dst[end..].fill(0.0);
                        if interleave {
                            for (px, d) in dst[start..end].chunks_exact_mut(b).enumerate() {
                                for (ci, d) in d.iter_mut().enumerate() {
                                    *d = input[((cb * b + ci) * h + ih) * w + px];
                                }
                            }
                        } else {
                            let src = &input[(cb * h + ih) * w * b..][..w * b];
                            dst[start..end].copy_from_slice(&src[..end - start]);
                        }
                    }
                }
            }
        }
    }

    /// # Safety
    /// AVX2 + FMA (x86_64) or NEON (aarch64) present; `padded` as `pad_input` left it; `out`
    /// holds exactly `tiles`.
    #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
    #[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2,fma"))]
    #[cfg_attr(target_arch = "aarch64", target_feature(enable = "neon"))]
    unsafe fn run_tiles(&self, padded: &[f32], out: &mut [f32], tiles: std::ops::Range<usize>) {
        let g = &self.geo;
        let b = self.in_block();
        let wo = g.output_hw[1];
        let tile_px = tile_width(wo);
        ROW_ACC.with_borrow_mut(|acc| {
            if acc.len() < OC_TILE * g.wo_padded() {
                acc.resize(OC_TILE * g.wo_padded(), 0.0);
            }
            let ctx = TileCtx {
                padded: padded.as_ptr(),
                weights: self.weights.as_ptr(),
                acc: acc.as_mut_ptr(),
                geo: *g,
                block: b,
                cols: g.padded_cols(),
                rows: g.padded_rows(),
            };
            let finish = RowOut { bias: &self.bias, relu: self.relu, blocked: self.output == Layout::Blocked, first_tile: tiles.start, out: out.as_mut_ptr(), geo: *g };
            // One output row of one tile: every input-channel block in turn over the whole row
            // (its weights stay in L1 across the row), sums kept in the row buffer. Kernel rows
            // that fall wholly in the top or bottom padding are skipped.
            let row = |y: usize, ot: usize| {
                let top = y * g.stride[0];
                let i0 = g.pad_before[0].saturating_sub(top).min(g.kernel[0]);
                let i1 = (g.input_hw[0] + g.pad_before[0]).saturating_sub(top).clamp(i0, g.kernel[0]);
                for cb in 0..g.in_channels / b {
                    let mut x = 0;
                    while x < wo {
                        let n = tile_px.min(wo - x);
                        // SAFETY: x + n <= wo; the row buffer holds wo_padded points.
                        unsafe { ctx.tile(n, ot, cb, y, x, i0..i1) };
                        x += n;
                    }
                }
                // SAFETY: the row buffer holds this row's sums; `ot` is one of this thread's.
                unsafe { finish.row(ctx.acc, ot, y) };
            };
            // Output rows outermost when the padded input is the larger (early layers: a few
            // input rows stay in cache while the tiles' weights are re-read from L2), tiles
            // outermost when the weights are (late layers: one tile's weights stay in L2).
            let weight_len = tiles.len() * OC_TILE * g.in_channels * g.kernel[0] * g.kernel[1];
            if g.in_channels * g.padded_rows() * g.padded_cols() >= weight_len {
                for y in 0..g.output_hw[0] {
                    for ot in tiles.clone() {
                        row(y, ot);
                    }
                }
            } else {
                for ot in tiles.clone() {
                    for y in 0..g.output_hw[0] {
                        row(y, ot);
                    }
                }
            }
        });
    }

    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    unsafe fn run_tiles(&self, _: &[f32], _: &mut [f32], _: std::ops::Range<usize>) {
        unreachable!("DirectConv::new refuses targets other than x86_64 and aarch64")
    }

    /// Plain reference convolution (for tests), NCHW in and out: `[ic, h, w]` -> `[oc, ho, wo]`.
    pub fn reference(geo: &ConvGeometry, kernel: &[f32], bias: &[f32], relu: bool, input: &[f32]) -> Vec<f32> {
        let ConvGeometry { in_channels: ic, out_channels: oc, kernel: [kh, kw], stride: [sy, sx], pad_before: [pt, pl], input_hw: [h, w], output_hw: [ho, wo] } = *geo;
        let mut out = vec![0f32; oc * ho * wo];
        for o in 0..oc {
            for y in 0..ho {
                for x in 0..wo {
                    let mut sum = f64::from(bias[o]);
                    for c in 0..ic {
                        for i in 0..kh {
                            for j in 0..kw {
                                let (iy, ix) = ((y * sy + i) as isize - pt as isize, (x * sx + j) as isize - pl as isize);
                                if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                                    sum += f64::from(kernel[((o * ic + c) * kh + i) * kw + j]) * f64::from(input[(c * h + iy as usize) * w + ix as usize]);
                                }
                            }
                        }
                    }
                    let v = sum as f32;
                    out[(o * ho + y) * wo + x] = if relu { v.max(0.0) } else { v };
                }
            }
        }
        out
    }
}

/// NCHW `[c, h, w]` -> blocked `[c / 8, h, w, 8]`.
pub fn to_blocked(nchw: &[f32], c: usize, hw: usize) -> Vec<f32> {
    let mut out = vec![0f32; nchw.len()];
    for ch in 0..c {
        for p in 0..hw {
            out[((ch / BLOCK) * hw + p) * BLOCK + ch % BLOCK] = nchw[ch * hw + p];
        }
    }
    out
}

/// Points per tile for an output row of `wo`: 6 (12 accumulators), or 5 where that divides a
/// short row that 6 does not (no partial tile); a longer row ends with one shorter tile.
fn tile_width(wo: usize) -> usize {
    if !wo.is_multiple_of(PX_TILE) && wo <= 64 && wo.is_multiple_of(5) {
        5
    } else {
        PX_TILE
    }
}

/// What a tile needs, as raw pointers.
struct TileCtx {
    padded: *const f32,
    weights: *const f32,
    /// Row sums, `[wo_padded][16]`.
    acc: *mut f32,
    geo: ConvGeometry,
    block: usize,
    cols: usize,
    rows: usize,
}

/// One tile: `$n` output points (accumulators `$a` for output channels 0..8 and `$c` for
/// 8..16 of the tile, point `$k`), over one input-channel block, all kernel taps.
#[cfg(target_arch = "x86_64")]
macro_rules! tile_n {
    ($name:ident, $(($a:ident, $c:ident, $k:literal)),+) => {
        /// # Safety
        /// AVX2 + FMA; points `x ..` of the tile within the row; `ot`, `cb` within the geometry.
        #[target_feature(enable = "avx2,fma")]
        unsafe fn $name<const B: usize>(&self, ot: usize, cb: usize, y: usize, x: usize, kernel_rows: std::ops::Range<usize>) {
            use std::arch::x86_64::{_mm256_broadcast_ss, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_setzero_ps, _mm256_storeu_ps};
            unsafe {
                let g = &self.geo;
                let [kh, kw] = g.kernel;
                let [sy, sx] = g.stride;
                let px = sx * B;
                let acc = self.acc.add(x * OC_TILE);
                $(
                    let (mut $a, mut $c) = if cb == 0 {
                        (_mm256_setzero_ps(), _mm256_setzero_ps())
                    } else {
                        (_mm256_loadu_ps(acc.add($k * OC_TILE)), _mm256_loadu_ps(acc.add($k * OC_TILE + 8)))
                    };
                )+
                let taps = kh * kw * B;
                let mut w = self.weights.add(((ot * g.in_channels / B + cb) * taps + kernel_rows.start * kw * B) * OC_TILE);
                for i in kernel_rows {
                    let row = self.padded.add(((cb * self.rows + y * sy + i) * self.cols + x * sx) * B);
                    for j in 0..kw {
                        let p = row.add(j * B);
                        for ci in 0..B {
                            let w0 = _mm256_loadu_ps(w);
                            let w1 = _mm256_loadu_ps(w.add(8));
                            $(
                                let v = _mm256_broadcast_ss(&*p.add($k * px + ci));
                                $a = _mm256_fmadd_ps(w0, v, $a);
                                $c = _mm256_fmadd_ps(w1, v, $c);
                            )+
                            w = w.add(OC_TILE);
                        }
                    }
                }
                $(
                    _mm256_storeu_ps(acc.add($k * OC_TILE), $a);
                    _mm256_storeu_ps(acc.add($k * OC_TILE + 8), $c);
                )+
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
impl TileCtx {
    tile_n!(tile6, (a0, c0, 0), (a1, c1, 1), (a2, c2, 2), (a3, c3, 3), (a4, c4, 4), (a5, c5, 5));
    tile_n!(tile5, (a0, c0, 0), (a1, c1, 1), (a2, c2, 2), (a3, c3, 3), (a4, c4, 4));
    tile_n!(tile4, (a0, c0, 0), (a1, c1, 1), (a2, c2, 2), (a3, c3, 3));
    tile_n!(tile3, (a0, c0, 0), (a1, c1, 1), (a2, c2, 2));
    tile_n!(tile2, (a0, c0, 0), (a1, c1, 1));
    tile_n!(tile1, (a0, c0, 0));

    /// `n` (1..=6) points from `x` of row `y`, output-channel tile `ot`, input block `cb`,
    /// kernel rows `rows`.
    ///
    /// # Safety
    /// As the `tileN` functions.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn tile(&self, n: usize, ot: usize, cb: usize, y: usize, x: usize, rows: std::ops::Range<usize>) {
        macro_rules! by_width {
            ($b:literal) => {
                match n {
                    6 => self.tile6::<$b>(ot, cb, y, x, rows),
                    5 => self.tile5::<$b>(ot, cb, y, x, rows),
                    4 => self.tile4::<$b>(ot, cb, y, x, rows),
                    3 => self.tile3::<$b>(ot, cb, y, x, rows),
                    2 => self.tile2::<$b>(ot, cb, y, x, rows),
                    _ => self.tile1::<$b>(ot, cb, y, x, rows),
                }
            };
        }
        unsafe {
            match self.block {
                8 => by_width!(8),
                3 => by_width!(3),
                _ => by_width!(1),
            }
        }
    }
}

/// aarch64: one tile of `N` output points over one input-channel block, all kernel taps; the
/// x86 tile's arithmetic with the 16 output channels of a point in four 128-bit accumulators
/// (N = 6: 24 accumulators, 4 weight loads and 6 scalar loads per 24 FMLAs by element).
#[cfg(target_arch = "aarch64")]
impl TileCtx {
    /// # Safety
    /// NEON; points `x ..` of the tile within the row; `ot`, `cb` within the geometry.
    #[inline]
    #[target_feature(enable = "neon")]
    unsafe fn tile_neon<const B: usize, const N: usize>(&self, ot: usize, cb: usize, y: usize, x: usize, kernel_rows: std::ops::Range<usize>) {
        use std::arch::aarch64::{float32x4_t, vdupq_n_f32, vfmaq_n_f32, vld1q_f32, vst1q_f32};
        unsafe {
            let g = &self.geo;
            let [kh, kw] = g.kernel;
            let [sy, sx] = g.stride;
            let px = sx * B;
            let acc = self.acc.add(x * OC_TILE);
            let mut s: [[float32x4_t; 4]; N] = [[vdupq_n_f32(0.0); 4]; N];
            if cb != 0 {
                for (k, s) in s.iter_mut().enumerate() {
                    for (l, s) in s.iter_mut().enumerate() {
                        *s = vld1q_f32(acc.add(k * OC_TILE + 4 * l));
                    }
                }
            }
            let taps = kh * kw * B;
            let mut w = self.weights.add(((ot * g.in_channels / B + cb) * taps + kernel_rows.start * kw * B) * OC_TILE);
            for i in kernel_rows {
                let row = self.padded.add(((cb * self.rows + y * sy + i) * self.cols + x * sx) * B);
                for j in 0..kw {
                    let p = row.add(j * B);
                    for ci in 0..B {
                        let wv = [vld1q_f32(w), vld1q_f32(w.add(4)), vld1q_f32(w.add(8)), vld1q_f32(w.add(12))];
                        for (k, s) in s.iter_mut().enumerate() {
                            let v = *p.add(k * px + ci);
                            for (s, wv) in s.iter_mut().zip(wv) {
                                *s = vfmaq_n_f32(*s, wv, v);
                            }
                        }
                        w = w.add(OC_TILE);
                    }
                }
            }
            for (k, s) in s.iter().enumerate() {
                for (l, s) in s.iter().enumerate() {
                    vst1q_f32(acc.add(k * OC_TILE + 4 * l), *s);
                }
            }
        }
    }

    /// `n` (1..=6) points from `x` of row `y`, output-channel tile `ot`, input block `cb`,
    /// kernel rows `rows`.
    ///
    /// # Safety
    /// As [`TileCtx::tile_neon`].
    #[target_feature(enable = "neon")]
    unsafe fn tile(&self, n: usize, ot: usize, cb: usize, y: usize, x: usize, rows: std::ops::Range<usize>) {
        macro_rules! by_width {
            ($b:literal) => {
                match n {
                    6 => self.tile_neon::<$b, 6>(ot, cb, y, x, rows),
                    5 => self.tile_neon::<$b, 5>(ot, cb, y, x, rows),
                    4 => self.tile_neon::<$b, 4>(ot, cb, y, x, rows),
                    3 => self.tile_neon::<$b, 3>(ot, cb, y, x, rows),
                    2 => self.tile_neon::<$b, 2>(ot, cb, y, x, rows),
                    _ => self.tile_neon::<$b, 1>(ot, cb, y, x, rows),
                }
            };
        }
        unsafe {
            match self.block {
                8 => by_width!(8),
                3 => by_width!(3),
                _ => by_width!(1),
            }
        }
    }
}

/// Writes a finished row of sums: bias, ReLU, output layout.
struct RowOut<'a> {
    bias: &'a [f32],
    relu: bool,
    blocked: bool,
    first_tile: usize,
    /// Output of tiles `first_tile..`.
    out: *mut f32,
    geo: ConvGeometry,
}

impl RowOut<'_> {
    /// # Safety
    /// AVX2; `acc` holds the sums of row `y` of tile `ot` (`[wo][16]`), one of the tiles `out`
    /// starts at.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn row(&self, acc: *const f32, ot: usize, y: usize) {
        use std::arch::x86_64::{_mm256_add_ps, _mm256_loadu_ps, _mm256_max_ps, _mm256_setzero_ps, _mm256_storeu_ps};
        let [ho, wo] = self.geo.output_hw;
        let local = ot - self.first_tile;
        unsafe {
            let zero = _mm256_setzero_ps();
            for half in 0..2 {
                let bias = _mm256_loadu_ps(self.bias.as_ptr().add(ot * OC_TILE + half * BLOCK));
                for x in 0..wo {
                    let mut v = _mm256_add_ps(_mm256_loadu_ps(acc.add(x * OC_TILE + half * BLOCK)), bias);
                    if self.relu {
                        v = _mm256_max_ps(v, zero);
                    }
                    if self.blocked {
                        // [oc / 8][ho][wo][8], from this thread's first tile.
                        _mm256_storeu_ps(self.out.add((((local * 2 + half) * ho + y) * wo + x) * BLOCK), v);
                    } else {
                        let mut lanes = [0f32; BLOCK];
                        _mm256_storeu_ps(lanes.as_mut_ptr(), v);
                        for (l, v) in lanes.iter().enumerate() {
                            *self.out.add((local * OC_TILE + half * BLOCK + l) * ho * wo + y * wo + x) = *v;
                        }
                    }
                }
            }
        }
    }
    /// # Safety
    /// NEON; as the x86_64 `row`. ReLU is `FMAXNM` with 0 (0 for a NaN sum, as `_mm256_max_ps`
    /// with the zero second).
    #[cfg(target_arch = "aarch64")]
    #[target_feature(enable = "neon")]
    unsafe fn row(&self, acc: *const f32, ot: usize, y: usize) {
        use std::arch::aarch64::{vaddq_f32, vdupq_n_f32, vld1q_f32, vmaxnmq_f32, vst1q_f32};
        let [ho, wo] = self.geo.output_hw;
        let local = ot - self.first_tile;
        unsafe {
            let zero = vdupq_n_f32(0.0);
            for half in 0..2 {
                let b = self.bias.as_ptr().add(ot * OC_TILE + half * BLOCK);
                let bias = [vld1q_f32(b), vld1q_f32(b.add(4))];
                for x in 0..wo {
                    let a = acc.add(x * OC_TILE + half * BLOCK);
                    let mut v = [vaddq_f32(vld1q_f32(a), bias[0]), vaddq_f32(vld1q_f32(a.add(4)), bias[1])];
                    if self.relu {
                        v = [vmaxnmq_f32(v[0], zero), vmaxnmq_f32(v[1], zero)];
                    }
                    if self.blocked {
                        // [oc / 8][ho][wo][8], from this thread's first tile.
                        let d = self.out.add((((local * 2 + half) * ho + y) * wo + x) * BLOCK);
                        vst1q_f32(d, v[0]);
                        vst1q_f32(d.add(4), v[1]);
                    } else {
                        let mut lanes = [0f32; BLOCK];
                        vst1q_f32(lanes.as_mut_ptr(), v[0]);
                        vst1q_f32(lanes.as_mut_ptr().add(4), v[1]);
                        for (l, v) in lanes.iter().enumerate() {
                            *self.out.add((local * OC_TILE + half * BLOCK + l) * ho * wo + y * wo + x) = *v;
                        }
                    }
                }
            }
        }
    }
}

thread_local! {
    /// Padded-input scratch of the thread that evaluates the graph (grown to the largest layer
    /// on the first run, then reused: no allocation per run after that).
    static PADDED: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    /// Row sums of the tile being computed, per computing thread (grown once, then reused).
    static ROW_ACC: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// One replaced convolution: direct, or Winograd for stride-1 layers.
#[derive(Debug, Clone)]
pub enum ConvKernel {
    /// [`DirectConv`].
    Direct(DirectConv),
    /// [`WinogradConv`].
    Winograd(WinogradConv),
}

impl ConvKernel {
    /// The geometry.
    pub fn geometry(&self) -> &ConvGeometry {
        match self {
            ConvKernel::Direct(c) => &c.geo,
            ConvKernel::Winograd(c) => c.geometry(),
        }
    }

    fn output_layout(&self) -> Layout {
        match self {
            ConvKernel::Direct(c) => c.output,
            ConvKernel::Winograd(c) => c.output_layout(),
        }
    }

    /// Shape of the output tensor.
    fn output_shape(&self) -> TVec<usize> {
        let g = self.geometry();
        match self.output_layout() {
            Layout::Nchw => tvec![1, g.out_channels, g.output_hw[0], g.output_hw[1]],
            Layout::Blocked => tvec![1, g.out_channels / BLOCK, g.output_hw[0], g.output_hw[1], BLOCK],
        }
    }

    /// Run on `input` into `output` (layouts as built); `padded` is scratch.
    pub fn run(&self, input: &[f32], output: &mut [f32], padded: &mut Vec<f32>) {
        match self {
            ConvKernel::Direct(c) => c.run(input, output, padded),
            ConvKernel::Winograd(c) => c.run(input, output, padded),
        }
    }
}

/// [`ConvKernel`] as a tract op: one input, one output, layouts as built.
///
/// The output tensor of the previous run is kept and written again when nothing else holds it
/// any more (the plan drops its values at the end of each run), so a run allocates no output
/// buffer after the first: no malloc of up to 2.4 MB per layer and no fresh pages to fault in.
/// While another reference lives (a caller keeping an output, two states of one plan), the op
/// allocates a new tensor as tract would.
#[derive(Debug, Clone)]
pub struct DirectConvOp(pub Arc<ConvKernel>, Arc<Mutex<Option<Arc<Tensor>>>>);

impl DirectConvOp {
    /// The op for `kernel`.
    pub fn new(kernel: ConvKernel) -> Self {
        Self(Arc::new(kernel), Arc::default())
    }
}

impl PartialEq for DirectConvOp {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}
impl Eq for DirectConvOp {}

impl Op for DirectConvOp {
    fn name(&self) -> StaticName {
        match *self.0 {
            ConvKernel::Direct(_) => "DirectConv".into(),
            ConvKernel::Winograd(_) => "WinogradConv".into(),
        }
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!("{:?} -> {:?}", self.0.geometry(), self.0.output_layout())])
    }

    fn validation(&self) -> Validation {
        Validation::Rounding
    }

    fn as_typed(&self) -> Option<&dyn TypedOp> {
        Some(self)
    }
}

impl EvalOp for DirectConvOp {
    fn eval_out_of_plan(&self, inputs: TVec<TValue>) -> TractResult<Option<TVec<TValue>>> {
        Ok(Some(self.eval(&EvalContext::out_of_plan(), inputs)?))
    }

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let input = inputs.first().ok_or_else(|| TractError::msg("DirectConv: no input"))?;
        let input = input.try_as_plain_ram()?;
        let input = input.as_slice::<f32>()?;
        let mut cache = self.1.lock().unwrap_or_else(|p| p.into_inner());
        let mut output = match cache.take() {
            Some(t) if Arc::strong_count(&t) == 1 && Arc::weak_count(&t) == 0 => t,
            // SAFETY: run() writes every element (all channels, rows and points).
            _ => Arc::new(unsafe { Tensor::uninitialized::<f32>(&self.0.output_shape())? }),
        };
        {
            let tensor = Arc::get_mut(&mut output).ok_or_else(|| TractError::msg("DirectConv: output shared"))?;
            let mut view = tensor.try_as_plain_ram_mut()?;
            let out = view.as_slice_mut::<f32>()?;
            PADDED.with_borrow_mut(|padded| self.0.run(input, out, padded));
        }
        *cache = Some(output.clone());
        Ok(tvec!(TValue::from_const(output)))
    }
}

impl TypedOp for DirectConvOp {
    fn as_op(&self) -> &dyn Op {
        self
    }

    fn as_op_mut(&mut self) -> &mut dyn Op {
        self
    }

    fn output_facts(&self, _inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        Ok(tvec!(TypedFact::dt_shape(DatumType::F32, self.0.output_shape())))
    }

    fn cost(&self, _inputs: &[&TypedFact]) -> TractResult<TVec<(Cost, TDim)>> {
        Ok(tvec!((Cost::FMA(DatumType::F32), TDim::from(self.0.geometry().macs()))))
    }
}

/// The geometry of `conv` on `input_shape` if the direct kernel handles it.
fn geometry_of(conv: &Conv, input_shape: &[usize]) -> Option<ConvGeometry> {
    let spec = &conv.pool_spec;
    if conv.q_params.is_some() || conv.group != 1 || conv.kernel_fmt != KernelFormat::OIHW || spec.data_format != DataFormat::NCHW || spec.rank() != 2 {
        return None;
    }
    if spec.dilations().iter().any(|&d| d != 1) || !spec.output_channels.is_multiple_of(OC_TILE) {
        return None;
    }
    let [n, ic, h, w] = *input_shape else { return None };
    if n != 1 || ic != spec.input_channels {
        return None;
    }
    let pads = spec.computed_padding(&[h, w]);
    Some(ConvGeometry {
        in_channels: ic,
        out_channels: spec.output_channels,
        kernel: [spec.kernel_shape[0], spec.kernel_shape[1]],
        stride: [spec.stride(0), spec.stride(1)],
        pad_before: [pads[0].pad_before, pads[1].pad_before],
        input_hw: [h, w],
        output_hw: [pads[0].convoluted, pads[1].convoluted],
    })
}

/// A convolution the kernel takes: its geometry, constant kernel and bias, and the ReLU after
/// it (if any).
struct Candidate {
    conv: usize,
    relu: Option<usize>,
    geo: ConvGeometry,
    kernel: Vec<f32>,
    bias: Vec<f32>,
}

impl Candidate {
    /// The node whose output the rest of the graph reads.
    fn last(&self) -> usize {
        self.relu.unwrap_or(self.conv)
    }
}

fn candidate(model: &TypedModel, id: usize) -> TractResult<Option<Candidate>> {
    let node = model.node(id);
    let Some(conv) = node.op_as::<Conv>() else { return Ok(None) };
    if node.inputs.len() != 3 {
        return Ok(None);
    }
    let input = model.outlet_fact(node.inputs[0])?;
    let Some(shape) = input.shape.as_concrete() else { return Ok(None) };
    if input.datum_type != DatumType::F32 {
        return Ok(None);
    }
    let Some(geo) = geometry_of(conv, shape) else { return Ok(None) };
    let (Some(kernel), Some(bias)) = (model.outlet_fact(node.inputs[1])?.konst.clone(), model.outlet_fact(node.inputs[2])?.konst.clone()) else {
        return Ok(None);
    };
    if kernel.datum_type() != DatumType::F32 || bias.datum_type() != DatumType::F32 {
        return Ok(None);
    }
    let kernel = kernel.try_as_plain_ram()?.as_slice::<f32>()?.to_vec();
    let bias = bias.try_as_plain_ram()?.as_slice::<f32>()?.to_vec();
    let bias = if bias.len() == 1 { vec![bias[0]; geo.out_channels] } else { bias };
    Ok(Some(Candidate { conv: id, relu: relu_successor(model, id)?, geo, kernel, bias }))
}

/// The single consumer of `node`'s only output, if it has exactly one and is not a model output.
fn sole_successor(model: &TypedModel, node: usize) -> TractResult<Option<usize>> {
    let [only] = model.node(node).outputs.as_slice() else { return Ok(None) };
    let [succ] = only.successors.as_slice() else { return Ok(None) };
    if model.output_outlets()?.iter().any(|o| o.node == node) {
        return Ok(None);
    }
    Ok(Some(succ.node))
}

/// Whether `node`'s output feeds only a `Max(x, 0)` (an ONNX Relu after tract's declutter);
/// returns that node's id.
fn relu_successor(model: &TypedModel, node: usize) -> TractResult<Option<usize>> {
    let Some(succ) = sole_successor(model, node)? else { return Ok(None) };
    let succ = model.node(succ);
    let Some(bin) = succ.op_as::<TypedBinOp>() else { return Ok(None) };
    if !bin.0.is::<Max>() || succ.inputs.len() != 2 {
        return Ok(None);
    }
    let Some(other) = succ.inputs.iter().find(|i| i.node != node) else { return Ok(None) };
    let Some(konst) = model.outlet_fact(*other)?.konst.clone() else { return Ok(None) };
    let zero = konst.datum_type() == DatumType::F32 && konst.len() == 1 && konst.try_as_plain_ram()?.as_slice::<f32>()?[0] == 0.0;
    Ok(zero.then_some(succ.id))
}

/// Replace every chain of f32 `Conv`s (+ ReLU) of `model` that the direct kernel handles
/// (constant kernel and bias, 16n output channels, batch 1) by [`DirectConvOp`]s, blocked in
/// between; with `winograd`, stride-1 3x3, 5x5 and 7x7 layers with a blocked input run as
/// [`WinogradConv`]. Returns how many convolutions were replaced. Run it on a decluttered model,
/// before `into_optimized()`.
pub fn rewrite_convs(model: &mut TypedModel, winograd: bool) -> TractResult<usize> {
    if !cpu_supported() {
        return Ok(0);
    }
    let mut replaced = 0;
    loop {
        // One chain per pass: the first candidate in evaluation order that does not read from
        // another candidate, and the candidates that follow it one to one.
        let mut chain: Vec<Candidate> = Vec::new();
        for id in model.eval_order()? {
            let Some(first) = candidate(model, id)? else { continue };
            chain.push(first);
            while let Some(next) = sole_successor(model, chain[chain.len() - 1].last())? {
                let Some(next) = candidate(model, next)? else { break };
                if model.node(next.conv).inputs[0] != OutletId::new(chain[chain.len() - 1].last(), 0) || next.geo.in_channels % BLOCK != 0 {
                    break;
                }
                chain.push(next);
            }
            break;
        }
        if chain.is_empty() {
            return Ok(replaced);
        }
        let mut patch = TypedModelPatch::default();
        let mut wire = patch.tap_model(model, model.node(chain[0].conv).inputs[0])?;
        for (ix, c) in chain.iter().enumerate() {
            let input = if ix == 0 { Layout::Nchw } else { Layout::Blocked };
            let output = if ix + 1 == chain.len() { Layout::Nchw } else { Layout::Blocked };
            let relu = c.relu.is_some();
            let wino = if winograd && input == Layout::Blocked { WinogradConv::new(c.geo, &c.kernel, &c.bias, relu, output).ok() } else { None };
            let (kernel, suffix) = match wino {
                Some(w) => (ConvKernel::Winograd(w), "winograd"),
                None => (ConvKernel::Direct(DirectConv::new(c.geo, &c.kernel, &c.bias, relu, input, output).map_err(TractError::new)?), "direct"),
            };
            wire = patch.wire_node(format!("{}.{suffix}", model.node(c.conv).name), DirectConvOp::new(kernel), &[wire])?[0];
        }
        let last = chain[chain.len() - 1].last();
        patch.shunt_outside(model, last.into(), wire)?;
        patch.apply(model)?;
        replaced += chain.len();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seeded(n: usize, seed: u64) -> Vec<f32> {
        let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5
            })
            .collect()
    }

    fn geometry(ic: usize, oc: usize, k: usize, s: usize, h: usize, w: usize) -> ConvGeometry {
        let pad = k / 2;
        let out = |n: usize| (n + 2 * pad - k) / s + 1;
        ConvGeometry { in_channels: ic, out_channels: oc, kernel: [k, k], stride: [s, s], pad_before: [pad, pad], input_hw: [h, w], output_hw: [out(h), out(w)] }
    }

    fn worst(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter().zip(b).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max)
    }

    /// Every layout combination against the plain reference.
    fn check(geo: ConvGeometry) {
        if !cpu_supported() {
            return;
        }
        let kernel = seeded(geo.out_channels * geo.in_channels * geo.kernel[0] * geo.kernel[1], 1);
        let bias = seeded(geo.out_channels, 2);
        let input = seeded(geo.input_len(), 3);
        let hw_in = geo.input_hw[0] * geo.input_hw[1];
        let hw_out = geo.output_hw[0] * geo.output_hw[1];
        for relu in [false, true] {
            let want = DirectConv::reference(&geo, &kernel, &bias, relu, &input);
            for (lin, lout) in [(Layout::Nchw, Layout::Nchw), (Layout::Nchw, Layout::Blocked), (Layout::Blocked, Layout::Nchw), (Layout::Blocked, Layout::Blocked)] {
                if lin == Layout::Blocked && !geo.in_channels.is_multiple_of(BLOCK) {
                    continue;
                }
                let conv = DirectConv::new(geo, &kernel, &bias, relu, lin, lout).unwrap();
                let x = if lin == Layout::Blocked { to_blocked(&input, geo.in_channels, hw_in) } else { input.clone() };
                let mut got = vec![f32::NAN; want.len()];
                conv.run(&x, &mut got, &mut Vec::new());
                let want = if lout == Layout::Blocked { to_blocked(&want, geo.out_channels, hw_out) } else { want.clone() };
                let d = worst(&want, &got);
                assert!(d < 1e-4, "{geo:?} {lin:?}->{lout:?} relu={relu}: max |diff| {d}");
            }
        }
    }

    /// Table 2's ten convolutions (+ ReLU), He-initialised so activations keep their scale, on
    /// a 48x64 image: tract's own path against the rewritten graph, direct only and with
    /// Winograd. Guards the chain rewrite (layouts between ops) and the kernels' rounding on
    /// the real layer sequence (the test encoder's sigmoid output is too flat to show either).
    #[test]
    fn rewritten_encoder_chain_matches_tract() {
        use tract_onnx::prelude::{IntoRunnable, SpecialOps};
        use tract_onnx::tract_core::ops::cnn::{PaddingSpec, PoolSpec};
        if !cpu_supported() {
            return;
        }
        let layers = [(3, 32, 7, 2), (32, 32, 7, 1), (32, 64, 5, 2), (64, 64, 5, 1), (64, 128, 3, 2), (128, 128, 3, 1), (128, 256, 3, 2), (256, 256, 3, 1), (256, 128, 3, 2), (128, 128, 3, 1)];
        let (h, w) = (48, 64);
        let mut model = TypedModel::default();
        let mut x = model.add_source("image", TypedFact::dt_shape(DatumType::F32, [1, 3, h, w])).unwrap();
        let zero = model.add_const("zero", Tensor::from_shape(&[1, 1, 1, 1], &[0f32]).unwrap()).unwrap();
        for (ix, &(ic, oc, k, st)) in layers.iter().enumerate() {
            let a = (6.0 / (ic * k * k) as f32).sqrt() * 2.0;
            let kernel: Vec<f32> = seeded(oc * ic * k * k, ix as u64 + 10).iter().map(|v| v * a).collect();
            let kernel = model.add_const(format!("k{ix}"), Tensor::from_shape(&[oc, ic, k, k], &kernel).unwrap()).unwrap();
            let bias = model.add_const(format!("b{ix}"), Tensor::from_shape(&[oc], &seeded(oc, ix as u64 + 50).iter().map(|v| v * 0.1).collect::<Vec<_>>()).unwrap()).unwrap();
            let pad = k / 2;
            let conv = Conv {
                pool_spec: PoolSpec {
                    data_format: DataFormat::NCHW,
                    kernel_shape: tvec![k, k],
                    padding: PaddingSpec::Explicit(tvec![pad, pad], tvec![pad, pad]),
                    dilations: None,
                    strides: Some(tvec![st, st]),
                    input_channels: ic,
                    output_channels: oc,
                },
                kernel_fmt: KernelFormat::OIHW,
                group: 1,
                q_params: None,
            };
            x = model.wire_node(format!("conv{ix}"), conv, &[x, kernel, bias]).unwrap()[0];
            x = model.wire_node(format!("relu{ix}"), tract_onnx::tract_core::ops::math::max(), &[x, zero]).unwrap()[0];
        }
        model.select_output_outlets(&[x]).unwrap();
        let image = Tensor::from_shape(&[1, 3, h, w], &seeded(3 * h * w, 99).iter().map(|v| v + 0.5).collect::<Vec<_>>()).unwrap();
        let run = |m: TypedModel| -> Vec<f32> {
            let out = m.into_optimized().unwrap().into_runnable().unwrap().run(tvec![image.clone().into()]).unwrap();
            out[0].try_as_plain_ram().unwrap().as_slice::<f32>().unwrap().to_vec()
        };
        let want = run(model.clone());
        let peak = want.iter().fold(0f32, |m, v| m.max(v.abs()));
        assert!(peak > 0.1, "activations vanished (peak {peak}): the test would not test anything");
        for winograd in [false, true] {
            let mut m = model.clone().into_decluttered().unwrap();
            assert_eq!(rewrite_convs(&mut m, winograd).unwrap(), layers.len());
            let got = run(m);
            let d = worst(&want, &got);
            eprintln!("winograd={winograd}: max |diff| {d:e}, peak {peak}, relative {:e}", d / peak);
            assert!(d <= 1e-4 * peak, "winograd={winograd}: max |diff| {d} vs peak {peak}");
        }
    }

    #[test]
    fn matches_reference_on_encoder_like_shapes() {
        check(geometry(3, 32, 7, 2, 24, 40));
        check(geometry(8, 16, 7, 1, 12, 33));
        check(geometry(16, 32, 5, 2, 13, 29));
        check(geometry(16, 16, 3, 1, 8, 10));
        check(geometry(24, 16, 3, 2, 15, 20));
        check(geometry(8, 16, 1, 1, 5, 9));
        check(geometry(3, 16, 3, 1, 1, 1));
    }
}
