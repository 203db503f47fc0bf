//! Matrix products against a constant operand packed once at load: `C = A · B (+ bias)
//! (ReLU)`, with `A` small in rows (the runtime's products have 1 to ~20 rows, or im2col rows
//! of a small convolution) and `B` a weight matrix.
//!
//! `B` is packed into panels of 16 columns, `[n / 16][k][16]` (zero-padded columns), so one
//! panel streams from memory in order. When every weight is exactly an IEEE half (the
//! exporter stores large weights as float16 behind a Cast, so the folded f32 values are), the
//! panels hold the halves and the kernel widens them with F16C: the same products, half the
//! memory traffic (the LSTM's recurrent matrix is 16 MiB in f32 and streams once per step).
//!
//! Kernels (picked at run time, [`kernel_name`]): AVX2 + FMA (+ F16C for half panels) on
//! x86_64, a tile of up to 6 rows x 16 columns (12 accumulators, 2 weight loads + 6 broadcasts
//! per 12 FMAs); one row is a matrix-vector product, unrolled 4 deep in k (8 independent
//! accumulators). Products of [`AVX512_MIN_ROWS`] rows or more take AVX-512F where the CPU has
//! it: a tile of up to 16 rows x 16 columns (one 512-bit accumulator a row, one weight load and
//! widening per 16 FMAs), so a panel is read, and its halves widened, once per 16 rows instead of
//! once per 6 (the streaming planner's 16-row recurrent product). Its sums run in the same order as
//! the 6-row tile's, k ascending into one accumulator per element. On aarch64 with NEON (`is_aarch64_feature_detected!("neon")`) the same tile
//! shapes in 128-bit registers: up to 6 rows x 16 columns (24 accumulators, 4 weight loads + 6
//! scalar loads per 24 FMLAs by element), one row unrolled 4 deep in k (16 accumulators); f32
//! panels only (no halves off x86). Elsewhere a portable loop (same packing), also the
//! reference the NEON kernel is tested against.

use std::ops::Range;

/// Columns per panel.
pub const PANEL: usize = 16;
/// Rows per register tile.
const ROWS: usize = 6;
/// Rows per AVX-512 register tile.
const ROWS512: usize = 16;
/// Fewest rows for which a product takes the AVX-512 tile. Measured on a 2-vCPU AMD EPYC guest
/// (session 42), `m x 1152 . 1152 x 4608` on half panels, otherwise idle: 4 rows 0.37 ms against
/// 0.47 ms on the 6-row AVX2 tile, 6 rows 0.38 against 0.52, 16 rows 0.79-0.83 ms (~210 GFLOP/s);
/// 2 rows the same on both, and one row stays on the one-row kernel.
pub const AVX512_MIN_ROWS: usize = 4;

/// `B` (`k x n`) packed for [`PackedB::run`].
#[derive(Debug, Clone)]
pub struct PackedB {
    k: usize,
    n: usize,
    f32s: Vec<f32>,
    halves: Vec<u16>,
}

/// Where `A` and `C` lie: element `(i, j)` at `ptr + i * row + j * col` (in f32s).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Strides {
    /// Stride between rows.
    pub row: usize,
    /// Stride between columns.
    pub col: usize,
}

/// What the kernel does with a finished sum.
#[derive(Debug, Clone, Copy)]
pub struct Epilogue<'a> {
    /// Added per column (`n` values).
    pub bias: Option<&'a [f32]>,
    /// `max(x, 0)` after the bias.
    pub relu: bool,
}

fn half_exact(v: f32) -> Option<u16> {
    let h = f32_to_f16(v);
    (f16_to_f32(h).to_bits() == v.to_bits()).then_some(h)
}

/// IEEE binary16 from f32, round to nearest even (normal, subnormal, inf, nan).
fn f32_to_f16(v: f32) -> u16 {
    let x = v.to_bits();
    let sign = ((x >> 16) & 0x8000) as u16;
    let exp = ((x >> 23) & 0xff) as i32;
    let man = x & 0x7f_ffff;
    if exp == 0xff {
        return sign | 0x7c00 | if man != 0 { 0x200 } else { 0 };
    }
    let e = exp - 127 + 15;
    if e >= 0x1f {
        return sign | 0x7c00;
    }
    if e <= 0 {
        if e < -10 {
            return sign;
        }
        let m = man | 0x80_0000;
        let shift = (14 - e) as u32;
        let half = 1u32 << (shift - 1);
        let rest = m & ((1 << shift) - 1);
        let mut r = m >> shift;
        if rest > half || (rest == half && r & 1 == 1) {
            r += 1;
        }
        return sign | r as u16;
    }
    let mut r = ((e as u32) << 10) | (man >> 13);
    let rest = man & 0x1fff;
    if rest > 0x1000 || (rest == 0x1000 && r & 1 == 1) {
        r += 1;
    }
    sign | r as u16
}

/// f32 from IEEE binary16.
fn f16_to_f32(h: u16) -> f32 {
    let sign = u32::from(h & 0x8000) << 16;
    let exp = u32::from((h >> 10) & 0x1f);
    let man = u32::from(h & 0x3ff);
    let bits = match (exp, man) {
        (0, 0) => sign,
        (0, _) => {
            let mut e = 127 - 15 + 1;
            let mut m = man;
            while m & 0x400 == 0 {
                m <<= 1;
                e -= 1;
            }
            sign | (e << 23) | ((m & 0x3ff) << 13)
        }
        (0x1f, 0) => sign | 0x7f80_0000,
        (0x1f, _) => sign | 0x7fc0_0000 | (man << 13),
        _ => sign | ((exp + 127 - 15) << 23) | (man << 13),
    };
    f32::from_bits(bits)
}

fn f16c() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("f16c")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether the AVX2 + FMA kernels run here.
pub fn avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        super::direct_conv::cpu_supported()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether the NEON kernel runs here (aarch64 with Advanced SIMD, which every ARMv8-A Linux
/// core has; checked at run time all the same).
pub fn neon() -> bool {
    #[cfg(target_arch = "aarch64")]
    {
        std::arch::is_aarch64_feature_detected!("neon")
    }
    #[cfg(not(target_arch = "aarch64"))]
    {
        false
    }
}

/// Whether the AVX-512F tile runs here (x86_64 with AVX-512F, AVX2, FMA and F16C).
pub fn avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        avx2_fma() && f16c() && std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The kernel [`PackedB::run`] takes on this machine: `"avx2+fma+f16c+avx512f"` (AVX-512F for
/// products of [`AVX512_MIN_ROWS`] rows or more), `"avx2+fma+f16c"`, `"neon"` or `"portable"`.
pub fn kernel_name() -> &'static str {
    if avx512() {
        "avx2+fma+f16c+avx512f"
    } else if avx2_fma() && f16c() {
        "avx2+fma+f16c"
    } else if neon() {
        "neon"
    } else {
        "portable"
    }
}

impl PackedB {
    /// Pack `B[kk][j] = b[kk * strides.row + j * strides.col]`, `k x n`. Halves when every
    /// value is exactly one and the CPU widens them (F16C), else f32.
    pub fn pack(b: &[f32], k: usize, n: usize, strides: Strides) -> Self {
        let panels = n.div_ceil(PANEL);
        let mut f32s = vec![0f32; panels * k * PANEL];
        for p in 0..panels {
            for kk in 0..k {
                for l in 0..PANEL {
                    let j = p * PANEL + l;
                    if j < n {
                        f32s[(p * k + kk) * PANEL + l] = b[kk * strides.row + j * strides.col];
                    }
                }
            }
        }
        let halves: Option<Vec<u16>> = if avx2_fma() && f16c() { f32s.iter().map(|&v| half_exact(v)).collect() } else { None };
        match halves {
            Some(halves) => Self { k, n, f32s: Vec::new(), halves },
            None => Self { k, n, f32s, halves: Vec::new() },
        }
    }

    /// Inner dimension.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Columns.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Whether the panels hold halves (exact: every weight is one).
    pub fn is_half(&self) -> bool {
        !self.halves.is_empty()
    }

    /// Column panels (16 columns each, the last one zero-padded).
    pub fn panels(&self) -> usize {
        self.n.div_ceil(PANEL)
    }

    /// `C[i][j] = epilogue(Σ_kk A[i][kk] B[kk][j])` for `m` rows.
    ///
    /// # Safety
    /// `a` is valid for reads of `m x k` elements at `a_strides`; `c` for writes of `m x n`
    /// at `c_strides`; `c` overlaps neither `a` nor the bias.
    pub unsafe fn run(&self, m: usize, a: *const f32, a_strides: Strides, c: *mut f32, c_strides: Strides, epi: Epilogue<'_>) {
        // SAFETY: forwarded; every panel.
        unsafe { self.run_panels(0..self.panels(), m, a, a_strides, c, c_strides, epi) }
    }

    /// [`PackedB::run`] for the columns of `panels` only (columns `16 * panels.start ..
    /// min(16 * panels.end, n)`): the same sums, in the same order, as the whole product gives
    /// them, so that products split by panels across threads are bit-identical to one run.
    ///
    /// # Safety
    /// As [`PackedB::run`]; `panels.end <= self.panels()`. Only the columns of `panels` are
    /// written.
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn run_panels(&self, panels: Range<usize>, m: usize, a: *const f32, a_strides: Strides, c: *mut f32, c_strides: Strides, epi: Epilogue<'_>) {
        if let Some(bias) = epi.bias {
            assert_eq!(bias.len(), self.n, "gemm bias length");
        }
        assert!(panels.end <= self.panels(), "gemm panels {panels:?} of {}", self.panels());
        #[cfg(target_arch = "x86_64")]
        if avx2_fma() && f16c() {
            // SAFETY: features checked (halves are only packed when F16C is present).
            unsafe {
                if m >= AVX512_MIN_ROWS && avx512() {
                    if self.is_half() {
                        x86_512::run::<true>(self, self.halves.as_ptr().cast(), panels, m, a, a_strides, c, c_strides, epi);
                    } else {
                        x86_512::run::<false>(self, self.f32s.as_ptr().cast(), panels, m, a, a_strides, c, c_strides, epi);
                    }
                } else if self.is_half() {
                    x86::run::<true>(self, self.halves.as_ptr().cast(), panels, m, a, a_strides, c, c_strides, epi);
                } else {
                    x86::run::<false>(self, self.f32s.as_ptr().cast(), panels, m, a, a_strides, c, c_strides, epi);
                }
            }
            return;
        }
        #[cfg(target_arch = "aarch64")]
        if neon() {
            // SAFETY: NEON checked; f32 panels (halves are only packed with F16C, on x86).
            unsafe { neon::run(self, self.f32s.as_ptr(), panels, m, a, a_strides, c, c_strides, epi) };
            return;
        }
        // SAFETY: forwarded.
        unsafe { self.run_portable(panels, m, a, a_strides, c, c_strides, epi) }
    }

    /// The portable kernel (f32 panels; also the reference the tests compare against).
    ///
    /// # Safety
    /// As [`PackedB::run`].
    #[allow(clippy::too_many_arguments)]
    unsafe fn run_portable(&self, panels: Range<usize>, m: usize, a: *const f32, a_st: Strides, c: *mut f32, c_st: Strides, epi: Epilogue<'_>) {
        let mut acc = [0f32; PANEL];
        for p in panels {
            for i in 0..m {
                acc.fill(0.0);
                for kk in 0..self.k {
                    // SAFETY: i < m, kk < k (caller's contract).
                    let av = unsafe { *a.add(i * a_st.row + kk * a_st.col) };
                    let w = (p * self.k + kk) * PANEL;
                    for (l, s) in acc.iter_mut().enumerate() {
                        let wv = if self.is_half() { f16_to_f32(self.halves[w + l]) } else { self.f32s[w + l] };
                        *s += av * wv;
                    }
                }
                for (l, s) in acc.iter().enumerate() {
                    let j = p * PANEL + l;
                    if j < self.n {
                        let mut v = *s + epi.bias.map_or(0.0, |b| b[j]);
                        if epi.relu {
                            v = v.max(0.0);
                        }
                        // SAFETY: i < m, j < n.
                        unsafe { *c.add(i * c_st.row + j * c_st.col) = v };
                    }
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{Epilogue, PackedB, Strides, PANEL, ROWS};
    use std::ops::Range;

    #[inline]
    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn load<const HALF: bool>(w: *const u8, at: usize) -> __m256 {
        unsafe {
            if HALF {
                _mm256_cvtph_ps(_mm_loadu_si128(w.cast::<u16>().add(at).cast()))
            } else {
                _mm256_loadu_ps(w.cast::<f32>().add(at))
            }
        }
    }

    /// # Safety
    /// AVX2, FMA (and F16C when HALF); as [`PackedB::run`].
    #[target_feature(enable = "avx2,fma,f16c")]
    pub(super) unsafe fn run<const HALF: bool>(b: &PackedB, w: *const u8, panels: Range<usize>, m: usize, a: *const f32, a_st: Strides, c: *mut f32, c_st: Strides, epi: Epilogue<'_>) {
        unsafe {
            for p in panels {
                let panel = p * b.k * PANEL;
                let mut i = 0;
                while i < m {
                    let rows = (m - i).min(ROWS);
                    let acc = match rows {
                        1 => {
                            let v = row1::<HALF>(w, panel, b.k, a.add(i * a_st.row), a_st.col);
                            let mut t = [[_mm256_setzero_ps(); 2]; ROWS];
                            t[0] = v;
                            t
                        }
                        2 => tile::<HALF, 2>(w, panel, b.k, a.add(i * a_st.row), a_st),
                        3 => tile::<HALF, 3>(w, panel, b.k, a.add(i * a_st.row), a_st),
                        4 => tile::<HALF, 4>(w, panel, b.k, a.add(i * a_st.row), a_st),
                        5 => tile::<HALF, 5>(w, panel, b.k, a.add(i * a_st.row), a_st),
                        _ => tile::<HALF, 6>(w, panel, b.k, a.add(i * a_st.row), a_st),
                    };
                    store(b.n, p, &acc[..rows], i, c, c_st, epi);
                    i += rows;
                }
            }
        }
    }

    /// One row: 16 columns, k unrolled by 4 into 8 accumulators.
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn row1<const HALF: bool>(w: *const u8, panel: usize, k: usize, a: *const f32, a_col: usize) -> [__m256; 2] {
        unsafe {
            let mut s = [_mm256_setzero_ps(); 8];
            let mut kk = 0;
            while kk + 4 <= k {
                for u in 0..4 {
                    let x = _mm256_set1_ps(*a.add((kk + u) * a_col));
                    let at = panel + (kk + u) * PANEL;
                    s[2 * u] = _mm256_fmadd_ps(x, load::<HALF>(w, at), s[2 * u]);
                    s[2 * u + 1] = _mm256_fmadd_ps(x, load::<HALF>(w, at + 8), s[2 * u + 1]);
                }
                kk += 4;
            }
            while kk < k {
                let x = _mm256_set1_ps(*a.add(kk * a_col));
                let at = panel + kk * PANEL;
                s[0] = _mm256_fmadd_ps(x, load::<HALF>(w, at), s[0]);
                s[1] = _mm256_fmadd_ps(x, load::<HALF>(w, at + 8), s[1]);
                kk += 1;
            }
            let lo = _mm256_add_ps(_mm256_add_ps(s[0], s[2]), _mm256_add_ps(s[4], s[6]));
            let hi = _mm256_add_ps(_mm256_add_ps(s[1], s[3]), _mm256_add_ps(s[5], s[7]));
            [lo, hi]
        }
    }

    /// R rows x 16 columns: 2 weight loads and R broadcasts per 2R FMAs.
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn tile<const HALF: bool, const R: usize>(w: *const u8, panel: usize, k: usize, a: *const f32, a_st: Strides) -> [[__m256; 2]; ROWS] {
        unsafe {
            let mut s = [[_mm256_setzero_ps(); 2]; ROWS];
            for kk in 0..k {
                let at = panel + kk * PANEL;
                let w0 = load::<HALF>(w, at);
                let w1 = load::<HALF>(w, at + 8);
                for (r, s) in s.iter_mut().enumerate().take(R) {
                    let x = _mm256_set1_ps(*a.add(r * a_st.row + kk * a_st.col));
                    s[0] = _mm256_fmadd_ps(x, w0, s[0]);
                    s[1] = _mm256_fmadd_ps(x, w1, s[1]);
                }
            }
            s
        }
    }

    #[inline]
    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn store(n: usize, p: usize, acc: &[[__m256; 2]], i0: usize, c: *mut f32, c_st: Strides, epi: Epilogue<'_>) {
        unsafe {
            let j0 = p * PANEL;
            let cols = (n - j0).min(PANEL);
            let mut bias = [0f32; PANEL];
            if let Some(b) = epi.bias {
                bias[..cols].copy_from_slice(&b[j0..j0 + cols]);
            }
            let b0 = _mm256_loadu_ps(bias.as_ptr());
            let b1 = _mm256_loadu_ps(bias.as_ptr().add(8));
            for (r, s) in acc.iter().enumerate() {
                let mut v0 = _mm256_add_ps(s[0], b0);
                let mut v1 = _mm256_add_ps(s[1], b1);
                if epi.relu {
                    v0 = _mm256_max_ps(v0, _mm256_setzero_ps());
                    v1 = _mm256_max_ps(v1, _mm256_setzero_ps());
                }
                let dst = c.add((i0 + r) * c_st.row + j0 * c_st.col);
                if c_st.col == 1 && cols == PANEL {
                    _mm256_storeu_ps(dst, v0);
                    _mm256_storeu_ps(dst.add(8), v1);
                } else {
                    let mut lanes = [0f32; PANEL];
                    _mm256_storeu_ps(lanes.as_mut_ptr(), v0);
                    _mm256_storeu_ps(lanes.as_mut_ptr().add(8), v1);
                    for (l, v) in lanes.iter().take(cols).enumerate() {
                        *dst.add(l * c_st.col) = *v;
                    }
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86_512 {
    use std::arch::x86_64::*;

    use super::{Epilogue, PackedB, Strides, PANEL, ROWS512};
    use std::ops::Range;

    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn load<const HALF: bool>(w: *const u8, at: usize) -> __m512 {
        unsafe {
            if HALF {
                _mm512_cvtph_ps(_mm256_loadu_si256(w.cast::<u16>().add(at).cast()))
            } else {
                _mm512_loadu_ps(w.cast::<f32>().add(at))
            }
        }
    }

    /// # Safety
    /// AVX-512F (and the panels of `b` in `w`: halves when HALF); as [`PackedB::run`].
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn run<const HALF: bool>(b: &PackedB, w: *const u8, panels: Range<usize>, m: usize, a: *const f32, a_st: Strides, c: *mut f32, c_st: Strides, epi: Epilogue<'_>) {
        unsafe {
            for p in panels {
                let panel = p * b.k * PANEL;
                let mut i = 0;
                while i < m {
                    let rows = (m - i).min(ROWS512);
                    let a0 = a.add(i * a_st.row);
                    let acc = match rows {
                        1 => tile::<HALF, 1>(w, panel, b.k, a0, a_st),
                        2 => tile::<HALF, 2>(w, panel, b.k, a0, a_st),
                        3 => tile::<HALF, 3>(w, panel, b.k, a0, a_st),
                        4 => tile::<HALF, 4>(w, panel, b.k, a0, a_st),
                        5 => tile::<HALF, 5>(w, panel, b.k, a0, a_st),
                        6 => tile::<HALF, 6>(w, panel, b.k, a0, a_st),
                        7 => tile::<HALF, 7>(w, panel, b.k, a0, a_st),
                        8 => tile::<HALF, 8>(w, panel, b.k, a0, a_st),
                        9 => tile::<HALF, 9>(w, panel, b.k, a0, a_st),
                        10 => tile::<HALF, 10>(w, panel, b.k, a0, a_st),
                        11 => tile::<HALF, 11>(w, panel, b.k, a0, a_st),
                        12 => tile::<HALF, 12>(w, panel, b.k, a0, a_st),
                        13 => tile::<HALF, 13>(w, panel, b.k, a0, a_st),
                        14 => tile::<HALF, 14>(w, panel, b.k, a0, a_st),
                        15 => tile::<HALF, 15>(w, panel, b.k, a0, a_st),
                        _ => tile::<HALF, 16>(w, panel, b.k, a0, a_st),
                    };
                    store(b.n, p, &acc[..rows], i, c, c_st, epi);
                    i += rows;
                }
            }
        }
    }

    /// R rows x 16 columns: one weight load (widened from halves when HALF) and R broadcasts
    /// per R FMAs, k ascending into one accumulator per row.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn tile<const HALF: bool, const R: usize>(w: *const u8, panel: usize, k: usize, a: *const f32, a_st: Strides) -> [__m512; ROWS512] {
        unsafe {
            let mut s = [_mm512_setzero_ps(); ROWS512];
            for kk in 0..k {
                let wv = load::<HALF>(w, panel + kk * PANEL);
                for (r, s) in s.iter_mut().enumerate().take(R) {
                    *s = _mm512_fmadd_ps(_mm512_set1_ps(*a.add(r * a_st.row + kk * a_st.col)), wv, *s);
                }
            }
            s
        }
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn store(n: usize, p: usize, acc: &[__m512], i0: usize, c: *mut f32, c_st: Strides, epi: Epilogue<'_>) {
        unsafe {
            let j0 = p * PANEL;
            let cols = (n - j0).min(PANEL);
            let mut bias = [0f32; PANEL];
            if let Some(b) = epi.bias {
                bias[..cols].copy_from_slice(&b[j0..j0 + cols]);
            }
            let bv = _mm512_loadu_ps(bias.as_ptr());
            for (r, s) in acc.iter().enumerate() {
                let mut v = _mm512_add_ps(*s, bv);
                if epi.relu {
                    v = _mm512_max_ps(v, _mm512_setzero_ps());
                }
                let dst = c.add((i0 + r) * c_st.row + j0 * c_st.col);
                if c_st.col == 1 && cols == PANEL {
                    _mm512_storeu_ps(dst, v);
                } else {
                    let mut lanes = [0f32; PANEL];
                    _mm512_storeu_ps(lanes.as_mut_ptr(), v);
                    for (l, v) in lanes.iter().take(cols).enumerate() {
                        *dst.add(l * c_st.col) = *v;
                    }
                }
            }
        }
    }
}

#[cfg(target_arch = "aarch64")]
mod neon {
    use std::arch::aarch64::*;

    use super::{Epilogue, PackedB, Strides, PANEL, ROWS};
    use std::ops::Range;

    /// Four 4-lane vectors: the 16 columns of one panel row.
    type Row = [float32x4_t; 4];

    #[inline]
    #[target_feature(enable = "neon")]
    unsafe fn load(w: *const f32, at: usize) -> Row {
        unsafe { [vld1q_f32(w.add(at)), vld1q_f32(w.add(at + 4)), vld1q_f32(w.add(at + 8)), vld1q_f32(w.add(at + 12))] }
    }

    /// # Safety
    /// NEON; `w` the f32 panels of `b`; as [`PackedB::run`].
    #[target_feature(enable = "neon")]
    pub(super) unsafe fn run(b: &PackedB, w: *const f32, panels: Range<usize>, m: usize, a: *const f32, a_st: Strides, c: *mut f32, c_st: Strides, epi: Epilogue<'_>) {
        unsafe {
            for p in panels {
                let panel = p * b.k * PANEL;
                let mut i = 0;
                while i < m {
                    let rows = (m - i).min(ROWS);
                    let acc = match rows {
                        1 => {
                            let mut t = [[vdupq_n_f32(0.0); 4]; ROWS];
                            t[0] = row1(w, panel, b.k, a.add(i * a_st.row), a_st.col);
                            t
                        }
                        2 => tile::<2>(w, panel, b.k, a.add(i * a_st.row), a_st),
                        3 => tile::<3>(w, panel, b.k, a.add(i * a_st.row), a_st),
                        4 => tile::<4>(w, panel, b.k, a.add(i * a_st.row), a_st),
                        5 => tile::<5>(w, panel, b.k, a.add(i * a_st.row), a_st),
                        _ => tile::<6>(w, panel, b.k, a.add(i * a_st.row), a_st),
                    };
                    store(b.n, p, &acc[..rows], i, c, c_st, epi);
                    i += rows;
                }
            }
        }
    }

    /// One row: 16 columns, k unrolled by 4 into 16 accumulators.
    #[inline]
    #[target_feature(enable = "neon")]
    unsafe fn row1(w: *const f32, panel: usize, k: usize, a: *const f32, a_col: usize) -> Row {
        unsafe {
            let mut s = [[vdupq_n_f32(0.0); 4]; 4];
            let mut kk = 0;
            while kk + 4 <= k {
                for (u, su) in s.iter_mut().enumerate() {
                    let x = *a.add((kk + u) * a_col);
                    let wv = load(w, panel + (kk + u) * PANEL);
                    for (acc, wv) in su.iter_mut().zip(wv) {
                        *acc = vfmaq_n_f32(*acc, wv, x);
                    }
                }
                kk += 4;
            }
            while kk < k {
                let x = *a.add(kk * a_col);
                let wv = load(w, panel + kk * PANEL);
                for (acc, wv) in s[0].iter_mut().zip(wv) {
                    *acc = vfmaq_n_f32(*acc, wv, x);
                }
                kk += 1;
            }
            std::array::from_fn(|l| vaddq_f32(vaddq_f32(s[0][l], s[1][l]), vaddq_f32(s[2][l], s[3][l])))
        }
    }

    /// R rows x 16 columns: 4 weight loads and R scalar loads per 4R FMLAs.
    #[inline]
    #[target_feature(enable = "neon")]
    unsafe fn tile<const R: usize>(w: *const f32, panel: usize, k: usize, a: *const f32, a_st: Strides) -> [Row; ROWS] {
        unsafe {
            let mut s = [[vdupq_n_f32(0.0); 4]; ROWS];
            for kk in 0..k {
                let wv = load(w, panel + kk * PANEL);
                for (r, s) in s.iter_mut().enumerate().take(R) {
                    let x = *a.add(r * a_st.row + kk * a_st.col);
                    for (acc, wv) in s.iter_mut().zip(wv) {
                        *acc = vfmaq_n_f32(*acc, wv, x);
                    }
                }
            }
            s
        }
    }

    /// Bias, ReLU (`max(x, 0)` with `FMAXNM`: 0 for a NaN sum, as the portable `f32::max`)
    /// and the store of the panel's `cols` columns.
    #[inline]
    #[target_feature(enable = "neon")]
    unsafe fn store(n: usize, p: usize, acc: &[Row], i0: usize, c: *mut f32, c_st: Strides, epi: Epilogue<'_>) {
        unsafe {
            let j0 = p * PANEL;
            let cols = (n - j0).min(PANEL);
            let mut bias = [0f32; PANEL];
            if let Some(b) = epi.bias {
                bias[..cols].copy_from_slice(&b[j0..j0 + cols]);
            }
            let bv = load(bias.as_ptr(), 0);
            let zero = vdupq_n_f32(0.0);
            for (r, s) in acc.iter().enumerate() {
                let mut v: Row = std::array::from_fn(|l| vaddq_f32(s[l], bv[l]));
                if epi.relu {
                    for v in &mut v {
                        *v = vmaxnmq_f32(*v, zero);
                    }
                }
                let dst = c.add((i0 + r) * c_st.row + j0 * c_st.col);
                if c_st.col == 1 && cols == PANEL {
                    for (l, v) in v.iter().enumerate() {
                        vst1q_f32(dst.add(4 * l), *v);
                    }
                } else {
                    let mut lanes = [0f32; PANEL];
                    for (l, v) in v.iter().enumerate() {
                        vst1q_f32(lanes.as_mut_ptr().add(4 * l), *v);
                    }
                    for (l, v) in lanes.iter().take(cols).enumerate() {
                        *dst.add(l * c_st.col) = *v;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_roundtrip_is_exact_for_halves_only() {
        for v in [0.0f32, -0.0, 1.0, -2.5, 65504.0, 6.1035156e-5, 5.9604645e-8, 0.333251953125] {
            assert_eq!(half_exact(v).map(f16_to_f32), Some(v), "{v}");
        }
        assert_eq!(half_exact(0.1), None);
        assert_eq!(half_exact(1.0 + 1.0 / 4096.0), None);
    }

    /// The kernel [`PackedB::run`] picks (NEON on aarch64) against the portable loop, on
    /// pseudo-random sizes (every row count of the tile, k with and without a 4-deep
    /// remainder, n with partial panels), row-major and strided A and C (as the arena's im2col
    /// convolution writes NCHW), with and without bias and ReLU. The sums differ by rounding
    /// only (fused multiply-adds, another order in the one-row kernel): within 1e-5 relative
    /// to the sum of |a b| terms. On aarch64 the test also checks the NEON kernel was the one
    /// taken.
    #[test]
    fn picked_kernel_matches_portable_on_random_sizes() {
        #[cfg(target_arch = "aarch64")]
        assert_eq!(kernel_name(), "neon");
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for case in 0..60 {
            let m = 1 + (next() % 40) as usize; // 7 rows and up take the AVX-512 tile where the CPU has it
            let k = 1 + (next() % 300) as usize;
            let n = 1 + (next() % 70) as usize;
            let unit = |x: u64| ((x >> 11) as f32 / (1u64 << 53) as f32) * 2.0 - 1.0;
            let a: Vec<f32> = (0..m * k).map(|_| unit(next())).collect();
            let b: Vec<f32> = (0..k * n).map(|_| unit(next())).collect();
            let bias: Vec<f32> = (0..n).map(|_| unit(next())).collect();
            // Odd cases: A column-major (a_st.col = m), C column-major (c_st.col = m).
            let strided = case % 2 == 1;
            let a_st = if strided { Strides { row: 1, col: m } } else { Strides { row: k, col: 1 } };
            let c_st = if strided { Strides { row: 1, col: m } } else { Strides { row: n, col: 1 } };
            let a_at = |i: usize, kk: usize| a[i * a_st.row + kk * a_st.col];
            let packed = PackedB::pack(&b, k, n, Strides { row: n, col: 1 });
            assert!(!packed.is_half() || avx2_fma());
            for (with_bias, relu) in [(false, false), (true, false), (true, true)] {
                let epi = Epilogue { bias: with_bias.then_some(bias.as_slice()), relu };
                let mut got = vec![f32::NAN; m * n];
                let mut want = vec![f32::NAN; m * n];
                unsafe {
                    packed.run(m, a.as_ptr(), a_st, got.as_mut_ptr(), c_st, epi);
                    packed.run_portable(0..packed.panels(), m, a.as_ptr(), a_st, want.as_mut_ptr(), c_st, epi);
                }
                for i in 0..m {
                    for j in 0..n {
                        let at = i * c_st.row + j * c_st.col;
                        let mass: f32 = (0..k).map(|kk| (a_at(i, kk) * b[kk * n + j]).abs()).sum::<f32>() + if with_bias { bias[j].abs() } else { 0.0 };
                        let (g, w) = (got[at], want[at]);
                        assert!(g.is_finite() && (g - w).abs() <= 1e-5 * (1.0 + mass), "case {case} m{m} k{k} n{n} strided {strided} bias {with_bias} relu {relu} ({i},{j}): {g} vs portable {w}");
                        if relu {
                            assert!(g >= 0.0);
                        }
                    }
                }
            }
        }
    }

    /// The AVX-512 tile sums in the 6-row AVX2 tile's order (k ascending, one fused
    /// multiply-add at a time), so switching between them changes no output bit (the one-row
    /// kernel's 4-deep unroll is another order and is not compared).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx512_tile_gives_the_avx2_tiles_bits() {
        if !avx512() {
            eprintln!("no AVX-512F here: nothing to compare");
            return;
        }
        let (m, k, n) = (16, 300, 40);
        let a: Vec<f32> = (0..m * k).map(|i| ((i * 7919 % 1000) as f32 / 500.0) - 1.0).collect();
        for halves in [false, true] {
            let b: Vec<f32> = (0..k * n).map(|i| { let v = ((i * 104729 % 1000) as f32 / 500.0) - 1.0; if halves { (v * 512.0).round() / 512.0 } else { v + 1e-7 } }).collect();
            let packed = PackedB::pack(&b, k, n, Strides { row: n, col: 1 });
            assert_eq!(packed.is_half(), halves);
            let bias: Vec<f32> = (0..n).map(|j| j as f32 * 0.01).collect();
            let epi = Epilogue { bias: Some(&bias), relu: false };
            let st_a = Strides { row: k, col: 1 };
            let st_c = Strides { row: n, col: 1 };
            let (mut wide, mut narrow) = (vec![0f32; m * n], vec![0f32; m * n]);
            let w: *const u8 = if halves { packed.halves.as_ptr().cast() } else { packed.f32s.as_ptr().cast() };
            // SAFETY: features checked above; buffers of m x k and m x n.
            unsafe {
                if halves {
                    x86_512::run::<true>(&packed, w, 0..packed.panels(), m, a.as_ptr(), st_a, wide.as_mut_ptr(), st_c, epi);
                    x86::run::<true>(&packed, w, 0..packed.panels(), m, a.as_ptr(), st_a, narrow.as_mut_ptr(), st_c, epi);
                } else {
                    x86_512::run::<false>(&packed, w, 0..packed.panels(), m, a.as_ptr(), st_a, wide.as_mut_ptr(), st_c, epi);
                    x86::run::<false>(&packed, w, 0..packed.panels(), m, a.as_ptr(), st_a, narrow.as_mut_ptr(), st_c, epi);
                }
            }
            assert!(wide.iter().zip(&narrow).all(|(x, y)| x.to_bits() == y.to_bits()), "halves {halves}: the two tiles disagree");
        }
    }

    /// Every row count of the tiles (1..=6 and a remainder; 7, 16, 17 and 35 rows for the
    /// AVX-512 tile), odd k and n, against f64.
    #[test]
    fn packed_product_matches_f64_reference() {
        let seeded = |n: usize, s: u64| -> Vec<f32> { (0..n).map(|i| (((i as u64 * 2654435761 + s * 97) % 1000) as f32 / 500.0) - 1.0).collect() };
        for (m, k, n) in [(1, 37, 21), (2, 5, 16), (5, 256, 40), (6, 3, 17), (13, 64, 33), (1, 1024, 48), (7, 19, 16), (16, 1152, 48), (17, 40, 35), (35, 9, 5)] {
            let a = seeded(m * k, 1);
            // Halves: values on a 1/512 grid are exact halves, so the f16 path runs when it can.
            let b: Vec<f32> = seeded(k * n, 2).iter().map(|v| (v * 512.0).round() / 512.0).collect();
            let bias = seeded(n, 3);
            for relu in [false, true] {
                let packed = PackedB::pack(&b, k, n, Strides { row: n, col: 1 });
                let mut c = vec![f32::NAN; m * n];
                unsafe { packed.run(m, a.as_ptr(), Strides { row: k, col: 1 }, c.as_mut_ptr(), Strides { row: n, col: 1 }, Epilogue { bias: Some(&bias), relu }) };
                for i in 0..m {
                    for j in 0..n {
                        let mut want: f64 = (0..k).map(|kk| f64::from(a[i * k + kk]) * f64::from(b[kk * n + j])).sum::<f64>() + f64::from(bias[j]);
                        if relu {
                            want = want.max(0.0);
                        }
                        let got = f64::from(c[i * n + j]);
                        assert!((got - want).abs() <= 1e-5 * (1.0 + want.abs()), "m{m} k{k} n{n} ({i},{j}): {got} vs {want}");
                    }
                }
            }
        }
    }
}
