//! Winograd F(2x2, r x r) convolution for the encoder's stride-1 layers (r = 3, 5, 7), on the
//! channel-blocked activations of [`super::direct_conv`].
//!
//! Each 2x2 block of outputs is computed from an n x n input tile (n = r + 1) as
//! `Y = Aᵀ [ (G g Gᵀ) ⊙ (Bᵀ d B) ] A`: n² element-wise products per input/output channel pair
//! instead of 4 r² (r = 7: 64 instead of 196, 3.1x fewer; r = 5: 2.8x; r = 3: 2.25x). The
//! element-wise products over channels are n² independent matrix products
//! `M[ξ] = U[ξ] · V[ξ]` (output x input channels times input channels x tiles), run by the
//! same 16-channel x 6-point FMA kernel shape as the direct convolution (AVX2 + FMA on x86_64;
//! on aarch64 NEON, each 8-channel vector as two 128-bit ones, selected at run time by
//! [`super::direct_conv::cpu_supported`]). Tiles are processed in
//! chunks whose transformed inputs and products fit in L2/L3; chunks are split across tract's
//! executor.
//!
//! The transforms are the Toom-Cook ones on the points 0, ±1, ±2, ±1/2 and ∞, built in f64
//! when the layer is loaded and checked exact there; `Bᵀ` is solved from `Aᵀ` and `G` so that
//! the bilinear identity holds. In f32 the rounding error grows with the transform's entries
//! (r = 7: `Bᵀ` up to 5.25); `verify-model` holds the encoder's output to 1e-4 of the exporter's
//! reference, and the unit tests below bound each layer against an f64 reference.

use std::cell::RefCell;

use super::direct_conv::{ConvGeometry, Layout, Unsupported, BLOCK};
use tract_onnx::tract_core::tract_linalg::multithread::{current_executor_threads, current_threading_element_threshold, par_chunks_mut};

/// Output channels per GEMM tile.
const OC_TILE: usize = 16;
/// Tiles per GEMM tile.
const T_TILE: usize = 6;
/// Output block per tile (F(2x2, r x r)).
const M: usize = 2;
/// Transformed input + products per chunk, bytes (L2 plus a share of L3).
const CHUNK_BYTES: usize = 256 << 10;
/// Most chunks per run (the work list lives on the stack).
const MAX_CHUNKS: usize = 1024;

/// Toom-Cook F(2, r) transforms, row-major: `at` 2 x n, `g` n x r, `bt` n x n.
#[derive(Debug, Clone, PartialEq)]
pub struct Transforms {
    /// Tile size, r + 1.
    pub n: usize,
    /// Kernel size.
    pub r: usize,
    /// Output transform, 2 x n.
    pub at: Vec<f64>,
    /// Kernel transform, n x r.
    pub g: Vec<f64>,
    /// Input transform, n x n.
    pub bt: Vec<f64>,
}

/// Solve `a x = b` (square, row-major) by Gaussian elimination with partial pivoting.
fn solve(mut a: Vec<f64>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for col in 0..n {
        let pivot = (col..n).max_by(|&i, &j| a[i * n + col].abs().total_cmp(&a[j * n + col].abs()))?;
        if a[pivot * n + col].abs() < 1e-12 {
            return None;
        }
        for k in 0..n {
            a.swap(col * n + k, pivot * n + k);
        }
        b.swap(col, pivot);
        for row in 0..n {
            if row != col {
                let f = a[row * n + col] / a[col * n + col];
                for k in 0..n {
                    a[row * n + k] -= f * a[col * n + k];
                }
                b[row] -= f * b[col];
            }
        }
    }
    Some((0..n).map(|i| b[i] / a[i * n + i]).collect())
}

impl Transforms {
    /// F(2, r) for r in 3..=7 (odd), or None.
    pub fn new(r: usize) -> Option<Self> {
        if !(3..=7).contains(&r) || r.is_multiple_of(2) {
            return None;
        }
        let n = M + r - 1;
        let points: [f64; 7] = [0.0, 1.0, -1.0, 2.0, -2.0, 0.5, -0.5];
        let pts = &points[..n - 1];
        let mut at = vec![0.0; M * n];
        for i in 0..M {
            for (j, p) in pts.iter().enumerate() {
                at[i * n + j] = p.powi(i as i32);
            }
        }
        at[(M - 1) * n + n - 1] = 1.0;
        let mut g = vec![0.0; n * r];
        for (j, p) in pts.iter().enumerate() {
            let f: f64 = pts.iter().enumerate().filter(|&(l, _)| l != j).map(|(_, q)| p - q).product();
            for k in 0..r {
                g[j * r + k] = p.powi(k as i32) / f;
            }
        }
        g[(n - 1) * r + r - 1] = 1.0;
        // Bᵀ column by column: for every (i, k), sum_j Aᵀ[i][j] G[j][k] Bᵀ[j][l] = [l == i + k]
        // (least squares through the normal equations; exact when the points are distinct).
        let rows: Vec<Vec<f64>> = (0..M).flat_map(|i| (0..r).map(move |k| (i, k))).map(|(i, k)| (0..n).map(|j| at[i * n + j] * g[j * r + k]).collect()).collect();
        let mut bt = vec![0.0; n * n];
        for l in 0..n {
            let rhs: Vec<f64> = (0..M).flat_map(|i| (0..r).map(move |k| if l == i + k { 1.0 } else { 0.0 })).collect();
            let mut ata = vec![0.0; n * n];
            let mut atb = vec![0.0; n];
            for (row, y) in rows.iter().zip(&rhs) {
                for p in 0..n {
                    atb[p] += row[p] * y;
                    for q in 0..n {
                        ata[p * n + q] += row[p] * row[q];
                    }
                }
            }
            let x = solve(ata, atb)?;
            for j in 0..n {
                bt[j * n + l] = x[j];
            }
        }
        let t = Self { n, r, at, g, bt };
        (t.max_identity_error() < 1e-9).then_some(t)
    }

    /// Largest error of the 1-D identity `Aᵀ[(G g) ⊙ (Bᵀ d)] = correlate(d, g)` over unit
    /// vectors g and d (the identity is bilinear, so this is exactness).
    pub fn max_identity_error(&self) -> f64 {
        let (n, r) = (self.n, self.r);
        let mut worst: f64 = 0.0;
        for gk in 0..r {
            for dl in 0..n {
                for i in 0..M {
                    let y: f64 = (0..n).map(|j| self.at[i * n + j] * self.g[j * r + gk] * self.bt[j * n + dl]).sum();
                    let want = if dl == i + gk { 1.0 } else { 0.0 };
                    worst = worst.max((y - want).abs());
                }
            }
        }
        worst
    }
}

/// A stride-1 convolution on blocked input as F(2x2, r x r).
#[derive(Debug, Clone)]
pub struct WinogradConv {
    geo: ConvGeometry,
    output: Layout,
    n: usize,
    /// U = G g Gᵀ, `[n²][oc / 16][ic][16]`.
    u: Vec<f32>,
    bias: Vec<f32>,
    relu: bool,
}

impl WinogradConv {
    /// Transform `kernel` (OIHW) for `geo`: stride 1, square kernel of 3, 5 or 7, blocked input.
    pub fn new(geo: ConvGeometry, kernel: &[f32], bias: &[f32], relu: bool, output: Layout) -> Result<Self, Unsupported> {
        if !super::direct_conv::cpu_supported() {
            return Err(Unsupported::Cpu);
        }
        let ConvGeometry { in_channels: ic, out_channels: oc, kernel: [kh, kw], stride, .. } = geo;
        if stride != [1, 1] || kh != kw || ic % BLOCK != 0 || oc % OC_TILE != 0 || oc == 0 || ic == 0 {
            return Err(Unsupported::Shape("Winograd needs stride 1, a square kernel and channels in multiples of 8 (in) and 16 (out)"));
        }
        if kernel.len() != oc * ic * kh * kw || bias.len() != oc {
            return Err(Unsupported::Shape("kernel or bias size disagrees with the geometry"));
        }
        let t = Transforms::new(kh).ok_or(Unsupported::Shape("no Winograd transform for this kernel size"))?;
        let (n, r) = (t.n, t.r);
        let mut u = vec![0f32; n * n * oc * ic];
        let mut tmp = vec![0f64; n * r];
        for o in 0..oc {
            for c in 0..ic {
                let g = &kernel[(o * ic + c) * r * r..][..r * r];
                // tmp = G g (n x r), then U = tmp Gᵀ (n x n).
                for a in 0..n {
                    for l in 0..r {
                        tmp[a * r + l] = (0..r).map(|k| t.g[a * r + k] * f64::from(g[k * r + l])).sum();
                    }
                }
                for a in 0..n {
                    for b in 0..n {
                        let v: f64 = (0..r).map(|l| tmp[a * r + l] * t.g[b * r + l]).sum();
                        let xi = a * n + b;
                        u[((xi * (oc / OC_TILE) + o / OC_TILE) * ic + c) * OC_TILE + o % OC_TILE] = v as f32;
                    }
                }
            }
        }
        Ok(Self {
            geo,
            output,
            n,
            u,
            bias: bias.to_vec(),
            relu,
        })
    }

    /// The geometry.
    pub fn geometry(&self) -> &ConvGeometry {
        &self.geo
    }

    /// Output layout.
    pub fn output_layout(&self) -> Layout {
        self.output
    }

    fn tiles_hw(&self) -> [usize; 2] {
        [self.geo.output_hw[0].div_ceil(M), self.geo.output_hw[1].div_ceil(M)]
    }

    /// Padded input rows and columns the tiles read.
    fn padded_hw(&self) -> [usize; 2] {
        let [th, tw] = self.tiles_hw();
        [M * th + self.n - M, M * tw + self.n - M]
    }

    /// Convolve blocked `input` (`[ic/8][h][w][8]`) into `output` (layout as built).
    pub fn run(&self, input: &[f32], output: &mut [f32], padded: &mut Vec<f32>) {
        let g = &self.geo;
        assert_eq!(input.len(), g.in_channels * g.input_hw[0] * g.input_hw[1], "Winograd input size");
        assert_eq!(output.len(), g.out_channels * g.output_hw[0] * g.output_hw[1], "Winograd output size");
        self.pad_input(input, padded);
        let padded: &[f32] = padded;
        let [th, tw] = self.tiles_hw();
        let tiles = th * tw;
        let per_tile = self.n * self.n * (g.in_channels + g.out_channels) * 4;
        let threads = current_executor_threads().max(1);
        let mut chunk = (CHUNK_BYTES / per_tile).max(T_TILE) / T_TILE * T_TILE;
        // At least one chunk per thread, and at most MAX_CHUNKS chunks.
        chunk = chunk.min(tiles.div_ceil(threads).div_ceil(T_TILE) * T_TILE).max(tiles.div_ceil(MAX_CHUNKS)).max(1);
        let n_chunks = tiles.div_ceil(chunk);
        let out = SharedOut(output.as_mut_ptr());
        let mut work = [0u8; MAX_CHUNKS];
        let split = 2 * current_threading_element_threshold().max(1);
        let result = par_chunks_mut(&mut work[..n_chunks], 1, split, |first, ours| {
            SCRATCH.with_borrow_mut(|scratch| {
                for c in first..first + ours.len() {
                    let t0 = c * chunk;
                    // SAFETY: CPU checked in new(); chunks write disjoint output points.
                    unsafe { self.run_chunk(padded, &out, t0..(t0 + chunk).min(tiles), scratch) };
                }
            });
            Ok(())
        });
        debug_assert!(result.is_ok());
    }

    /// Zero-padded blocked input, `[ic/8][rows][cols][8]`.
    fn pad_input(&self, input: &[f32], padded: &mut Vec<f32>) {
        let g = &self.geo;
        let ([h, w], [pt, pl]) = (g.input_hw, g.pad_before);
        let [rows, cols] = self.padded_hw();
        let need = g.in_channels * rows * cols;
        if padded.len() < need {
            padded.resize(need, 0.0);
        }
        let row_len = cols * BLOCK;
        for cb in 0..g.in_channels / BLOCK {
            for r in 0..rows {
                let dst = &mut padded[(cb * rows + r) * row_len..][..row_len];
                match r.checked_sub(pt).filter(|&ih| ih < h) {
                    None => dst.fill(0.0),
                    Some(ih) => {
                        let src = &input[(cb * h + ih) * w * BLOCK..][..w * BLOCK];
                        let start = (pl * BLOCK).min(row_len);
                        let end = ((pl + w) * BLOCK).min(row_len);
                        dst[..start].fill(0.0);
                        dst[start..end].copy_from_slice(&src[..end - start]);
                        dst[end..].fill(0.0);
                    }
                }
            }
        }
    }

    /// Transform, multiply and transform back the tiles `tiles`.
    ///
    /// # Safety
    /// AVX2 + FMA (x86_64) or NEON (aarch64); `padded` as `pad_input` left it; no other thread
    /// writes these tiles' outputs.
    #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
    #[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2,fma"))]
    #[cfg_attr(target_arch = "aarch64", target_feature(enable = "neon"))]
    unsafe fn run_chunk(&self, padded: &[f32], out: &SharedOut, tiles: std::ops::Range<usize>, scratch: &mut Scratch) {
        let g = &self.geo;
        let n = self.n;
        let nn = n * n;
        let (cbs, ots) = (g.in_channels / BLOCK, g.out_channels / OC_TILE);
        let tc = tiles.len();
        let v_len = nn * cbs * tc * BLOCK;
        let m_len = nn * ots * tc * OC_TILE;
        if scratch.v.len() < v_len {
            scratch.v.resize(v_len, 0.0);
        }
        if scratch.m.len() < m_len {
            scratch.m.resize(m_len, 0.0);
        }
        let [rows, cols] = self.padded_hw();
        let [_, tw] = self.tiles_hw();
        unsafe {
            // V[ξ][cb][t][8] = Bᵀ d B.
            let v = scratch.v.as_mut_ptr();
            let xi_stride_v = cbs * tc * BLOCK;
            for (local, t) in tiles.clone().enumerate() {
                let (ty, tx) = (t / tw, t % tw);
                for cb in 0..cbs {
                    let src = padded.as_ptr().add(((cb * rows + M * ty) * cols + M * tx) * BLOCK);
                    let dst = v.add((cb * tc + local) * BLOCK);
                    match n {
                        4 => input_tile4(src, cols * BLOCK, dst, xi_stride_v),
                        6 => input_tile6(src, cols * BLOCK, dst, xi_stride_v),
                        _ => input_tile8(src, cols * BLOCK, dst, xi_stride_v),
                    }
                }
            }
            // M[ξ][ot][t][16] = U[ξ][ot] · V[ξ].
            let m = scratch.m.as_mut_ptr();
            for xi in 0..nn {
                for ot in 0..ots {
                    let u = self.u.as_ptr().add((xi * ots + ot) * g.in_channels * OC_TILE);
                    let mut t = 0;
                    while t < tc {
                        let k = T_TILE.min(tc - t);
                        let vp = v.add(xi * xi_stride_v + t * BLOCK);
                        let mp = m.add(((xi * ots + ot) * tc + t) * OC_TILE);
                        gemm(k, u, vp, tc * BLOCK, mp, cbs);
                        t += k;
                    }
                }
            }
            // Y = Aᵀ M A, bias, ReLU, store.
            let [ho, wo] = g.output_hw;
            let xi_stride_m = ots * tc * OC_TILE;
            for (local, t) in tiles.enumerate() {
                let (ty, tx) = (t / tw, t % tw);
                for ob in 0..g.out_channels / BLOCK {
                    let src = m.add(((ob / 2) * tc + local) * OC_TILE + (ob % 2) * BLOCK);
                    let y = match n {
                        4 => output_tile4(src, xi_stride_m),
                        6 => output_tile6(src, xi_stride_m),
                        _ => output_tile8(src, xi_stride_m),
                    };
                    self.store(out, &y, ob, [M * ty, M * tx], [ho, wo]);
                }
            }
        }
    }

    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    unsafe fn run_chunk(&self, _: &[f32], _: &SharedOut, _: std::ops::Range<usize>, _: &mut Scratch) {
        unreachable!("WinogradConv::new refuses targets other than x86_64 and aarch64")
    }

    /// Bias, ReLU (`FMAXNM` with 0: 0 for a NaN sum, as x86's `_mm256_max_ps` with the zero
    /// second) and the outputs of one 2x2 block that exist.
    ///
    /// # Safety
    /// NEON; the block's outputs belong to the calling chunk.
    #[cfg(target_arch = "aarch64")]
    #[target_feature(enable = "neon")]
    unsafe fn store(&self, out: &SharedOut, y: &[[V8; M]; M], ob: usize, at: [usize; 2], [ho, wo]: [usize; 2]) {
        use std::arch::aarch64::{vaddq_f32, vdupq_n_f32, vld1q_f32, vmaxnmq_f32, vst1q_f32};
        unsafe {
            let bp = self.bias.as_ptr().add(ob * BLOCK);
            let bias = [vld1q_f32(bp), vld1q_f32(bp.add(4))];
            let zero = vdupq_n_f32(0.0);
            for (a, row) in y.iter().enumerate() {
                let oy = at[0] + a;
                if oy >= ho {
                    continue;
                }
                for (b, v) in row.iter().enumerate() {
                    let ox = at[1] + b;
                    if ox >= wo {
                        continue;
                    }
                    let mut s = [vaddq_f32(v[0], bias[0]), vaddq_f32(v[1], bias[1])];
                    if self.relu {
                        s = [vmaxnmq_f32(s[0], zero), vmaxnmq_f32(s[1], zero)];
                    }
                    match self.output {
                        Layout::Blocked => {
                            let d = out.0.add(((ob * ho + oy) * wo + ox) * BLOCK);
                            vst1q_f32(d, s[0]);
                            vst1q_f32(d.add(4), s[1]);
                        }
                        Layout::Nchw => {
                            let mut lanes = [0f32; BLOCK];
                            vst1q_f32(lanes.as_mut_ptr(), s[0]);
                            vst1q_f32(lanes.as_mut_ptr().add(4), s[1]);
                            for (l, v) in lanes.iter().enumerate() {
                                *out.0.add((ob * BLOCK + l) * ho * wo + oy * wo + ox) = *v;
                            }
                        }
                    }
                }
            }
        }
    }

    /// Bias, ReLU and the outputs of one 2x2 block that exist.
    ///
    /// # Safety
    /// AVX2; the block's outputs belong to the calling chunk.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn store(&self, out: &SharedOut, y: &[[std::arch::x86_64::__m256; M]; M], ob: usize, at: [usize; 2], [ho, wo]: [usize; 2]) {
        use std::arch::x86_64::{_mm256_add_ps, _mm256_loadu_ps, _mm256_max_ps, _mm256_setzero_ps, _mm256_storeu_ps};
        unsafe {
            let bias = _mm256_loadu_ps(self.bias.as_ptr().add(ob * BLOCK));
            for (a, row) in y.iter().enumerate() {
                let oy = at[0] + a;
                if oy >= ho {
                    continue;
                }
                for (b, v) in row.iter().enumerate() {
                    let ox = at[1] + b;
                    if ox >= wo {
                        continue;
                    }
                    let mut s = _mm256_add_ps(*v, bias);
                    if self.relu {
                        s = _mm256_max_ps(s, _mm256_setzero_ps());
                    }
                    match self.output {
                        Layout::Blocked => _mm256_storeu_ps(out.0.add(((ob * ho + oy) * wo + ox) * BLOCK), s),
                        Layout::Nchw => {
                            let mut lanes = [0f32; BLOCK];
                            _mm256_storeu_ps(lanes.as_mut_ptr(), s);
                            for (l, v) in lanes.iter().enumerate() {
                                *out.0.add((ob * BLOCK + l) * ho * wo + oy * wo + ox) = *v;
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The output pointer, shared by the chunks (each writes its own points).
struct SharedOut(*mut f32);
// SAFETY: chunks write disjoint output points (see run_chunk).
unsafe impl Sync for SharedOut {}
unsafe impl Send for SharedOut {}

/// Per-thread transformed inputs and products.
#[derive(Default)]
struct Scratch {
    v: Vec<f32>,
    m: Vec<f32>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

// The transforms as constants, so that the unrolled code below multiplies by the non-zero
// entries only (the unit tests check them against `Transforms::new`).
const BT4: [[f32; 4]; 4] = [[-1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 1.0, 0.0], [0.0, -1.0, 1.0, 0.0], [0.0, -1.0, 0.0, 1.0]];
const AT4: [[f32; 4]; 2] = [[1.0, 1.0, 1.0, 0.0], [0.0, 1.0, -1.0, 1.0]];
const BT6: [[f32; 6]; 6] = [
    [4.0, 0.0, -5.0, 0.0, 1.0, 0.0],
    [0.0, -4.0, -4.0, 1.0, 1.0, 0.0],
    [0.0, 4.0, -4.0, -1.0, 1.0, 0.0],
    [0.0, -2.0, -1.0, 2.0, 1.0, 0.0],
    [0.0, 2.0, -1.0, -2.0, 1.0, 0.0],
    [0.0, 4.0, 0.0, -5.0, 0.0, 1.0],
];
const AT6: [[f32; 6]; 2] = [[1.0, 1.0, 1.0, 1.0, 1.0, 0.0], [0.0, 1.0, -1.0, 2.0, -2.0, 1.0]];
const BT8: [[f32; 8]; 8] = [
    [-1.0, 0.0, 5.25, 0.0, -5.25, 0.0, 1.0, 0.0],
    [0.0, 1.0, 1.0, -4.25, -4.25, 1.0, 1.0, 0.0],
    [0.0, -1.0, 1.0, 4.25, -4.25, -1.0, 1.0, 0.0],
    [0.0, 0.5, 0.25, -2.5, -1.25, 2.0, 1.0, 0.0],
    [0.0, -0.5, 0.25, 2.5, -1.25, -2.0, 1.0, 0.0],
    [0.0, 2.0, 4.0, -2.5, -5.0, 0.5, 1.0, 0.0],
    [0.0, -2.0, 4.0, 2.5, -5.0, -0.5, 1.0, 0.0],
    [0.0, -1.0, 0.0, 5.25, 0.0, -5.25, 0.0, 1.0],
];
const AT8: [[f32; 8]; 2] = [[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0], [0.0, 1.0, -1.0, 2.0, -2.0, 0.5, -0.5, 1.0]];

/// `out[i] = sum_k c[i][k] x[k]` over vectors, skipping zero entries of the constant `c`
/// (1 and -1 as adds and subtracts).
#[cfg(target_arch = "x86_64")]
macro_rules! combine {
    ($c:expr, $x:expr, $rows:expr, $cols:expr) => {{
        use std::arch::x86_64::{_mm256_add_ps, _mm256_fmadd_ps, _mm256_set1_ps, _mm256_setzero_ps, _mm256_sub_ps};
        let x = $x;
        let mut out = [_mm256_setzero_ps(); $rows];
        for i in 0..$rows {
            let mut acc = _mm256_setzero_ps();
            for k in 0..$cols {
                let c: f32 = $c[i][k];
                if c == 1.0 {
                    acc = _mm256_add_ps(acc, x[k]);
                } else if c == -1.0 {
                    acc = _mm256_sub_ps(acc, x[k]);
                } else if c != 0.0 {
                    acc = _mm256_fmadd_ps(_mm256_set1_ps(c), x[k], acc);
                }
            }
            out[i] = acc;
        }
        out
    }};
}

/// The input and output transforms for one tile size.
#[cfg(target_arch = "x86_64")]
macro_rules! tile_transforms {
    ($input:ident, $output:ident, $n:literal, $bt:ident, $at:ident) => {
        /// `V[ξ] = Bᵀ d B` for one tile, 8 channels per vector. `src` is the tile's top-left
        /// in the padded input (`row` floats per row, 8 per point), `dst` the tile's slot of
        /// V[0] (`xi_stride` floats between consecutive ξ).
        ///
        /// # Safety
        /// AVX2 + FMA; `src` has N rows of N points, `dst` N² slots.
        #[target_feature(enable = "avx2,fma")]
        unsafe fn $input(src: *const f32, row: usize, dst: *mut f32, xi_stride: usize) {
            use std::arch::x86_64::{__m256, _mm256_loadu_ps, _mm256_setzero_ps, _mm256_storeu_ps};
            unsafe {
                // e[k] = row k of d times B: e[k][l] = sum_j Bᵀ[l][j] d[k][j].
                let mut e = [[_mm256_setzero_ps(); $n]; $n];
                for (k, ek) in e.iter_mut().enumerate() {
                    let d: [__m256; $n] = std::array::from_fn(|j| _mm256_loadu_ps(src.add(k * row + j * BLOCK)));
                    *ek = combine!($bt, d, $n, $n);
                }
                // V[i][l] = sum_k Bᵀ[i][k] e[k][l].
                for l in 0..$n {
                    let col: [__m256; $n] = std::array::from_fn(|k| e[k][l]);
                    let v = combine!($bt, col, $n, $n);
                    for (i, v) in v.iter().enumerate() {
                        _mm256_storeu_ps(dst.add((i * $n + l) * xi_stride), *v);
                    }
                }
            }
        }

        /// `Y = Aᵀ M A` for one tile and 8 output channels: `src` points at M[0] of the tile
        /// (`xi_stride` floats between consecutive ξ).
        ///
        /// # Safety
        /// AVX2 + FMA; `src` has N² slots.
        #[target_feature(enable = "avx2,fma")]
        unsafe fn $output(src: *const f32, xi_stride: usize) -> [[std::arch::x86_64::__m256; M]; M] {
            use std::arch::x86_64::{__m256, _mm256_loadu_ps, _mm256_setzero_ps};
            unsafe {
                // r[i] = row i of M times A: r[i][b] = sum_j Aᵀ[b][j] M[i][j].
                let mut r = [[_mm256_setzero_ps(); M]; $n];
                for (i, ri) in r.iter_mut().enumerate() {
                    let m: [__m256; $n] = std::array::from_fn(|j| _mm256_loadu_ps(src.add((i * $n + j) * xi_stride)));
                    *ri = combine!($at, m, M, $n);
                }
                // Y[a][b] = sum_i Aᵀ[a][i] r[i][b].
                let mut y = [[_mm256_setzero_ps(); M]; M];
                for b in 0..M {
                    let col: [__m256; $n] = std::array::from_fn(|i| r[i][b]);
                    let v = combine!($at, col, M, $n);
                    for a in 0..M {
                        y[a][b] = v[a];
                    }
                }
                y
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
tile_transforms!(input_tile4, output_tile4, 4, BT4, AT4);
#[cfg(target_arch = "x86_64")]
tile_transforms!(input_tile6, output_tile6, 6, BT6, AT6);
#[cfg(target_arch = "x86_64")]
tile_transforms!(input_tile8, output_tile8, 8, BT8, AT8);

/// One GEMM tile: 16 output channels x `$k` tiles, over all input channels.
#[cfg(target_arch = "x86_64")]
macro_rules! gemm_n {
    ($name:ident, $(($a:ident, $c:ident, $k:literal)),+) => {
        /// # Safety
        /// AVX2 + FMA; `u` is `[ic][16]`, `v` `[ic/8][..][8]` with `v_cb` floats per block,
        /// `m` has room for the tile's `[k][16]` sums.
        #[target_feature(enable = "avx2,fma")]
        unsafe fn $name(mut u: *const f32, v: *const f32, v_cb: usize, m: *mut f32, cbs: usize) {
            use std::arch::x86_64::{_mm256_broadcast_ss, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_setzero_ps, _mm256_storeu_ps};
            unsafe {
                $(let (mut $a, mut $c) = (_mm256_setzero_ps(), _mm256_setzero_ps());)+
                for cb in 0..cbs {
                    let p = v.add(cb * v_cb);
                    for ci in 0..BLOCK {
                        let w0 = _mm256_loadu_ps(u);
                        let w1 = _mm256_loadu_ps(u.add(8));
                        $(
                            let x = _mm256_broadcast_ss(&*p.add($k * BLOCK + ci));
                            $a = _mm256_fmadd_ps(w0, x, $a);
                            $c = _mm256_fmadd_ps(w1, x, $c);
                        )+
                        u = u.add(OC_TILE);
                    }
                }
                $(
                    _mm256_storeu_ps(m.add($k * OC_TILE), $a);
                    _mm256_storeu_ps(m.add($k * OC_TILE + 8), $c);
                )+
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
gemm_n!(gemm6, (a0, c0, 0), (a1, c1, 1), (a2, c2, 2), (a3, c3, 3), (a4, c4, 4), (a5, c5, 5));
#[cfg(target_arch = "x86_64")]
gemm_n!(gemm5, (a0, c0, 0), (a1, c1, 1), (a2, c2, 2), (a3, c3, 3), (a4, c4, 4));
#[cfg(target_arch = "x86_64")]
gemm_n!(gemm4, (a0, c0, 0), (a1, c1, 1), (a2, c2, 2), (a3, c3, 3));
#[cfg(target_arch = "x86_64")]
gemm_n!(gemm3, (a0, c0, 0), (a1, c1, 1), (a2, c2, 2));
#[cfg(target_arch = "x86_64")]
gemm_n!(gemm2, (a0, c0, 0), (a1, c1, 1));
#[cfg(target_arch = "x86_64")]
gemm_n!(gemm1, (a0, c0, 0));

/// `k` (1..=6) tiles of one GEMM.
///
/// # Safety
/// As the `gemmN` functions.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn gemm(k: usize, u: *const f32, v: *const f32, v_cb: usize, m: *mut f32, cbs: usize) {
    unsafe {
        match k {
            6 => gemm6(u, v, v_cb, m, cbs),
            5 => gemm5(u, v, v_cb, m, cbs),
            4 => gemm4(u, v, v_cb, m, cbs),
            3 => gemm3(u, v, v_cb, m, cbs),
            2 => gemm2(u, v, v_cb, m, cbs),
            _ => gemm1(u, v, v_cb, m, cbs),
        }
    }
}

/// aarch64: eight channels (one x86 AVX2 vector of the blocked layout) as two NEON vectors.
#[cfg(target_arch = "aarch64")]
type V8 = [std::arch::aarch64::float32x4_t; 2];

/// aarch64: `out[i] = sum_k c[i][k] x[k]` over [`V8`]s, skipping zero entries of the constant
/// `c` (1 and -1 as adds and subtracts; the others as fused multiply-adds, as on x86).
#[cfg(target_arch = "aarch64")]
macro_rules! combine {
    ($c:expr, $x:expr, $rows:expr, $cols:expr) => {{
        use std::arch::aarch64::{vaddq_f32, vdupq_n_f32, vfmaq_n_f32, vsubq_f32};
        let x = $x;
        let mut out = [[vdupq_n_f32(0.0); 2]; $rows];
        for i in 0..$rows {
            let mut acc = [vdupq_n_f32(0.0); 2];
            for k in 0..$cols {
                let c: f32 = $c[i][k];
                for h in 0..2 {
                    if c == 1.0 {
                        acc[h] = vaddq_f32(acc[h], x[k][h]);
                    } else if c == -1.0 {
                        acc[h] = vsubq_f32(acc[h], x[k][h]);
                    } else if c != 0.0 {
                        acc[h] = vfmaq_n_f32(acc[h], x[k][h], c);
                    }
                }
            }
            out[i] = acc;
        }
        out
    }};
}

/// aarch64: the input and output transforms for one tile size (as the x86 ones).
#[cfg(target_arch = "aarch64")]
macro_rules! tile_transforms {
    ($input:ident, $output:ident, $n:literal, $bt:ident, $at:ident) => {
        /// `V[ξ] = Bᵀ d B` for one tile, 8 channels per [`V8`]. `src` is the tile's top-left
        /// in the padded input (`row` floats per row, 8 per point), `dst` the tile's slot of
        /// V[0] (`xi_stride` floats between consecutive ξ).
        ///
        /// # Safety
        /// NEON; `src` has N rows of N points, `dst` N² slots.
        #[target_feature(enable = "neon")]
        unsafe fn $input(src: *const f32, row: usize, dst: *mut f32, xi_stride: usize) {
            use std::arch::aarch64::{vdupq_n_f32, vld1q_f32, vst1q_f32};
            unsafe {
                // e[k] = row k of d times B: e[k][l] = sum_j Bᵀ[l][j] d[k][j].
                let mut e = [[[vdupq_n_f32(0.0); 2]; $n]; $n];
                for (k, ek) in e.iter_mut().enumerate() {
                    let d: [V8; $n] = std::array::from_fn(|j| {
                        let p = src.add(k * row + j * BLOCK);
                        [vld1q_f32(p), vld1q_f32(p.add(4))]
                    });
                    *ek = combine!($bt, d, $n, $n);
                }
                // V[i][l] = sum_k Bᵀ[i][k] e[k][l].
                for l in 0..$n {
                    let col: [V8; $n] = std::array::from_fn(|k| e[k][l]);
                    let v = combine!($bt, col, $n, $n);
                    for (i, v) in v.iter().enumerate() {
                        let p = dst.add((i * $n + l) * xi_stride);
                        vst1q_f32(p, v[0]);
                        vst1q_f32(p.add(4), v[1]);
                    }
                }
            }
        }

        /// `Y = Aᵀ M A` for one tile and 8 output channels: `src` points at M[0] of the tile
        /// (`xi_stride` floats between consecutive ξ).
        ///
        /// # Safety
        /// NEON; `src` has N² slots.
        #[target_feature(enable = "neon")]
        unsafe fn $output(src: *const f32, xi_stride: usize) -> [[V8; M]; M] {
            use std::arch::aarch64::{vdupq_n_f32, vld1q_f32};
            unsafe {
                // r[i] = row i of M times A: r[i][b] = sum_j Aᵀ[b][j] M[i][j].
                let mut r = [[[vdupq_n_f32(0.0); 2]; M]; $n];
                for (i, ri) in r.iter_mut().enumerate() {
                    let m: [V8; $n] = std::array::from_fn(|j| {
                        let p = src.add((i * $n + j) * xi_stride);
                        [vld1q_f32(p), vld1q_f32(p.add(4))]
                    });
                    *ri = combine!($at, m, M, $n);
                }
                // Y[a][b] = sum_i Aᵀ[a][i] r[i][b].
                let mut y = [[[vdupq_n_f32(0.0); 2]; M]; M];
                for b in 0..M {
                    let col: [V8; $n] = std::array::from_fn(|i| r[i][b]);
                    let v = combine!($at, col, M, $n);
                    for a in 0..M {
                        y[a][b] = v[a];
                    }
                }
                y
            }
        }
    };
}

#[cfg(target_arch = "aarch64")]
tile_transforms!(input_tile4, output_tile4, 4, BT4, AT4);
#[cfg(target_arch = "aarch64")]
tile_transforms!(input_tile6, output_tile6, 6, BT6, AT6);
#[cfg(target_arch = "aarch64")]
tile_transforms!(input_tile8, output_tile8, 8, BT8, AT8);

/// aarch64: one GEMM tile, 16 output channels (four vectors) x `K` tiles, over all input
/// channels: 4 weight loads and K scalar loads per 4K FMLAs by element.
///
/// # Safety
/// NEON; `u` is `[ic][16]`, `v` `[ic/8][..][8]` with `v_cb` floats per block, `m` has room for
/// the tile's `[K][16]` sums.
#[cfg(target_arch = "aarch64")]
#[inline]
#[target_feature(enable = "neon")]
unsafe fn gemm_k<const K: usize>(mut u: *const f32, v: *const f32, v_cb: usize, m: *mut f32, cbs: usize) {
    use std::arch::aarch64::{float32x4_t, vdupq_n_f32, vfmaq_n_f32, vld1q_f32, vst1q_f32};
    unsafe {
        let mut s: [[float32x4_t; 4]; K] = [[vdupq_n_f32(0.0); 4]; K];
        for cb in 0..cbs {
            let p = v.add(cb * v_cb);
            for ci in 0..BLOCK {
                let w = [vld1q_f32(u), vld1q_f32(u.add(4)), vld1q_f32(u.add(8)), vld1q_f32(u.add(12))];
                for (t, s) in s.iter_mut().enumerate() {
                    let x = *p.add(t * BLOCK + ci);
                    for (s, w) in s.iter_mut().zip(w) {
                        *s = vfmaq_n_f32(*s, w, x);
                    }
                }
                u = u.add(OC_TILE);
            }
        }
        for (t, s) in s.iter().enumerate() {
            for (l, s) in s.iter().enumerate() {
                vst1q_f32(m.add(t * OC_TILE + 4 * l), *s);
            }
        }
    }
}

/// `k` (1..=6) tiles of one GEMM.
///
/// # Safety
/// As [`gemm_k`].
#[cfg(target_arch = "aarch64")]
#[target_feature(enable = "neon")]
unsafe fn gemm(k: usize, u: *const f32, v: *const f32, v_cb: usize, m: *mut f32, cbs: usize) {
    unsafe {
        match k {
            6 => gemm_k::<6>(u, v, v_cb, m, cbs),
            5 => gemm_k::<5>(u, v, v_cb, m, cbs),
            4 => gemm_k::<4>(u, v, v_cb, m, cbs),
            3 => gemm_k::<3>(u, v, v_cb, m, cbs),
            2 => gemm_k::<2>(u, v, v_cb, m, cbs),
            _ => gemm_k::<1>(u, v, v_cb, m, cbs),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::direct_conv::{to_blocked, DirectConv};
    use super::*;

    #[test]
    fn transforms_are_exact_for_3_5_7() {
        for r in [3, 5, 7] {
            let t = Transforms::new(r).expect("transform");
            assert!(t.max_identity_error() < 1e-12, "r={r}: {}", t.max_identity_error());
        }
        assert!(Transforms::new(4).is_none());
        let same = |t: &Transforms, bt: &[f32], at: &[f32]| {
            bt.iter().zip(&t.bt).all(|(a, b)| (f64::from(*a) - b).abs() < 1e-12) && at.iter().zip(&t.at).all(|(a, b)| (f64::from(*a) - b).abs() < 1e-12)
        };
        assert!(same(&Transforms::new(3).unwrap(), BT4.as_flattened(), AT4.as_flattened()));
        assert!(same(&Transforms::new(5).unwrap(), BT6.as_flattened(), AT6.as_flattened()));
        assert!(same(&Transforms::new(7).unwrap(), BT8.as_flattened(), AT8.as_flattened()));
    }

    fn seeded(n: usize, seed: u64, scale: f32) -> Vec<f32> {
        let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5) * scale
            })
            .collect()
    }

    /// Each stride-1 encoder kernel size, odd and even output sizes, both output layouts,
    /// against the f64 reference, with weights scaled like a trained layer (He init).
    #[test]
    fn matches_reference_on_encoder_like_shapes() {
        if !super::super::direct_conv::cpu_supported() {
            return;
        }
        for (ic, oc, r, h, w) in [(32, 32, 7, 12, 17), (16, 32, 5, 9, 14), (32, 16, 3, 15, 20), (8, 16, 3, 3, 5), (16, 16, 3, 8, 10)] {
            let pad = r / 2;
            let geo = ConvGeometry { in_channels: ic, out_channels: oc, kernel: [r, r], stride: [1, 1], pad_before: [pad, pad], input_hw: [h, w], output_hw: [h, w] };
            let scale = (6.0 / (ic * r * r) as f32).sqrt() * 2.0;
            let kernel = seeded(oc * ic * r * r, 1, scale);
            let bias = seeded(oc, 2, 0.1);
            let input: Vec<f32> = seeded(ic * h * w, 3, 2.0).iter().map(|v| v.max(0.0)).collect();
            for relu in [false, true] {
                let want = DirectConv::reference(&geo, &kernel, &bias, relu, &input);
                let peak = want.iter().fold(0f32, |m, v| m.max(v.abs()));
                for layout in [Layout::Nchw, Layout::Blocked] {
                    let conv = WinogradConv::new(geo, &kernel, &bias, relu, layout).unwrap();
                    let mut got = vec![f32::NAN; want.len()];
                    conv.run(&to_blocked(&input, ic, h * w), &mut got, &mut Vec::new());
                    let want = if layout == Layout::Blocked { to_blocked(&want, oc, h * w) } else { want.clone() };
                    let worst = want.iter().zip(&got).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
                    assert!(worst <= 1e-5 * peak.max(1.0) * r as f32, "ic={ic} oc={oc} r={r} {h}x{w} {layout:?} relu={relu}: max |diff| {worst} (peak {peak})");
                }
            }
        }
    }
}
