//! The exact integer kernels of the NCC's cross term S_TI (see
//! [`ncc`](crate::vision::ncc)), and their run-time dispatch.
//!
//! Layout, shared by every kernel:
//! - the image region as *quads*: entry x of a row is the little-endian u32
//!   of region pixels x, x+1, x+2, x+3 (0 past the row's end). A run of 16
//!   quads starting at x + 4q is then, lane by lane, the four pixels under
//!   template columns 4q..4q+4 for the 16 positions x..x+16: one load gives a
//!   dot-product instruction all it needs, with no shuffle.
//! - the template as signed quads: four template pixels minus 128 as i8 (the
//!   signed operand of `vpdpbusd`), its rows padded with zeros to a multiple
//!   of 4 columns. The kernels return sum (T - 128) I; the caller adds
//!   128 S_I, which it has from the window sums (exact, integers).
//!
//! Each kernel computes [`ROWS`] output rows at once, walking the image rows
//! they share: every loaded run of quads feeds the [`ROWS`] accumulators of
//! the rows it lies under (each with its own template row), so there are
//! `ROWS x groups` independent accumulation chains, enough to hide the
//! multiply-add latency, and a load per multiply-add group instead of one
//! per output row.
//!
//! Sums are exact in i32: at most `MAX_TEMPLATE_PX` products of
//! 255 x 128 in magnitude (1.08e9 < 2^31).
//!
//! Kernels, best first ([`Kernel::best`] picks the first the CPU has):
//! AVX-512 VNNI (`vpdpbusd` on 64 bytes: 64 u8 x i8 products a
//! instruction), AVX-VNNI (the same on 32 bytes), AVX2 (`vpmaddwd` on the
//! even and odd bytes of each quad, 32 products in two instructions) and the
//! portable one (the AVX2 kernel's arithmetic in plain Rust, for any target).

/// Positions of a row every kernel computes together (one 512-bit vector of
/// i32 sums); rows of positions are padded to a multiple of it.
pub(crate) const GROUP: usize = 16;
/// Output rows every kernel computes together; the rows of positions are
/// padded to a multiple of it.
pub(crate) const ROWS: usize = 4;

/// One implementation of the cross-term kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    Portable,
    Avx2,
    AvxVnni,
    Avx512Vnni,
}

impl Kernel {
    /// Every kernel this CPU can run, best last.
    pub fn available() -> Vec<Kernel> {
        [
            Kernel::Portable,
            Kernel::Avx2,
            Kernel::AvxVnni,
            Kernel::Avx512Vnni,
        ]
        .into_iter()
        .filter(|k| k.is_supported())
        .collect()
    }

    /// The fastest kernel this CPU can run.
    pub(crate) fn best() -> Kernel {
        // is_x86_feature_detected! caches the CPUID answer: a relaxed load each.
        [Kernel::Avx512Vnni, Kernel::AvxVnni, Kernel::Avx2]
            .into_iter()
            .find(|k| k.is_supported())
            .unwrap_or(Kernel::Portable)
    }

    /// Whether this CPU can run the kernel.
    pub(crate) fn is_supported(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            match self {
                Kernel::Portable => true,
                Kernel::Avx2 => has!("avx2"),
                Kernel::AvxVnni => has!("avx2") && has!("avxvnni"),
                Kernel::Avx512Vnni => has!("avx512f") && has!("avx512bw") && has!("avx512vnni"),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            self == Kernel::Portable
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Kernel::Portable => "portable",
            Kernel::Avx2 => "avx2",
            Kernel::AvxVnni => "avx-vnni",
            Kernel::Avx512Vnni => "avx512-vnni",
        }
    }
}

/// The shape of one cross-term computation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Shape {
    /// Quads per template row (template width / 4, rounded up).
    pub(crate) quads_per_row: usize,
    /// Template rows.
    pub(crate) template_rows: usize,
    /// Groups of [`GROUP`] positions per output row.
    pub(crate) groups: usize,
    /// Output rows, a multiple of [`ROWS`].
    pub(crate) rows: usize,
    /// Quads per row of the region buffer, at least
    /// `groups * GROUP + 4 * quads_per_row`.
    pub(crate) quad_stride: usize,
}

impl Shape {
    /// Length the region quad buffer must have.
    pub(crate) fn quads_len(&self) -> usize {
        (self.rows + self.template_rows - 1) * self.quad_stride
    }

    /// Length of the output: `rows` rows of `groups * GROUP` sums.
    pub(crate) fn out_len(&self) -> usize {
        self.rows * self.groups * GROUP
    }

    fn fits(&self, quads: &[u32], t_quads: &[u32], out: &[i32]) -> bool {
        self.rows % ROWS == 0
            && self.template_rows > 0
            && self.quad_stride >= self.groups * GROUP + 4 * self.quads_per_row
            && quads.len() >= self.quads_len()
            && t_quads.len() >= self.template_rows * self.quads_per_row
            && out.len() >= self.out_len()
    }
}

/// `out[j * groups * GROUP + x]` = sum over the template of (T - 128) times
/// the region pixel under it, for the template's top-left corner at (x, j).
/// Returns false (and computes nothing) if the buffers do not fit `shape`,
/// or the kernel is not supported on this CPU.
pub(crate) fn cross_sums(
    kernel: Kernel,
    shape: &Shape,
    quads: &[u32],
    t_quads: &[u32],
    out: &mut [i32],
) -> bool {
    if !shape.fits(quads, t_quads, out) || !kernel.is_supported() {
        return false;
    }
    match kernel {
        Kernel::Portable => cross_sums_portable(shape, quads, t_quads, out),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU supports each kernel's features (checked above), and
        // the buffers fit the shape (checked above), which is all the
        // kernels' unchecked loads and stores rely on.
        Kernel::Avx2 => unsafe { x86::cross_sums_avx2(shape, quads, t_quads, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        Kernel::AvxVnni => unsafe { x86::cross_sums_avxvnni(shape, quads, t_quads, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        Kernel::Avx512Vnni => unsafe { x86::cross_sums_avx512vnni(shape, quads, t_quads, out) },
        #[cfg(not(target_arch = "x86_64"))]
        _ => return false,
    }
    true
}

/// The four signed template bytes of a quad, as i32.
#[inline(always)]
fn signed_bytes(t: u32) -> [i32; 4] {
    t.to_le_bytes().map(|b| i32::from(b as i8))
}

/// The portable kernel: the pairing of AVX2's `vpmaddwd` written as plain
/// integer arithmetic, which LLVM vectorises at the target's width.
fn cross_sums_portable(shape: &Shape, quads: &[u32], t_quads: &[u32], out: &mut [i32]) {
    let (nq, th, qs) = (shape.quads_per_row, shape.template_rows, shape.quad_stride);
    let out_stride = shape.groups * GROUP;
    for j in (0..shape.rows).step_by(ROWS) {
        for g in 0..shape.groups {
            let x0 = g * GROUP;
            let mut acc = [[0i32; GROUP]; ROWS];
            for i_off in 0..th + ROWS - 1 {
                let row = &quads[(j + i_off) * qs + x0..(j + i_off + 1) * qs];
                // The output rows k whose template row i_off - k exists.
                let k_lo = (i_off + 1).saturating_sub(th);
                let k_hi = i_off.min(ROWS - 1);
                for q in 0..nq {
                    let run = &row[4 * q..4 * q + GROUP];
                    for (k, acc_k) in acc.iter_mut().enumerate() {
                        if k < k_lo || k > k_hi {
                            continue;
                        }
                        let [t0, t1, t2, t3] = signed_bytes(t_quads[(i_off - k) * nq + q]);
                        for (a, &p) in acc_k.iter_mut().zip(run) {
                            let b = |s: u32| ((p >> s) & 0xff) as i32;
                            *a += b(0) * t0 + b(8) * t1 + b(16) * t2 + b(24) * t3;
                        }
                    }
                }
            }
            for (k, acc_k) in acc.iter().enumerate() {
                let start = (j + k) * out_stride + x0;
                out[start..start + GROUP].copy_from_slice(acc_k);
            }
        }
    }
}

// The AVX-512 and AVX-VNNI intrinsics are stable since Rust 1.89, above the
// declared MSRV (which the crate's let chains already exceed, 1.88); the
// toolchain this builds with is newer.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::incompatible_msrv)]
mod x86 {
    use super::{GROUP, ROWS, Shape, signed_bytes};
    use std::arch::x86_64::*;

    /// The AVX2 kernel: per run of 8 quads, the even bytes (masked) and the
    /// odd bytes (shifted, masked) are i16 pairs that `vpmaddwd` multiplies
    /// with the template's (t0, t2) and (t1, t3) pairs.
    ///
    /// # Safety
    /// The CPU supports AVX2; the buffers fit `shape` (`Shape::fits`).
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn cross_sums_avx2(
        shape: &Shape,
        quads: &[u32],
        t_quads: &[u32],
        out: &mut [i32],
    ) {
        let (nq, th, qs) = (shape.quads_per_row, shape.template_rows, shape.quad_stride);
        let out_stride = shape.groups * GROUP;
        let mask = _mm256_set1_epi32(0x00ff_00ff);
        let pair = |a: i32, b: i32| ((a as u32 & 0xffff) | ((b as u32) << 16)) as i32;
        for j in (0..shape.rows).step_by(ROWS) {
            for g in 0..shape.groups {
                let x0 = g * GROUP;
                let mut acc = [[_mm256_setzero_si256(); 2]; ROWS];
                for i_off in 0..th + ROWS - 1 {
                    // SAFETY: row j + i_off < rows + th - 1 lies in the buffer.
                    let base = unsafe { quads.as_ptr().add((j + i_off) * qs + x0) };
                    let k_lo = (i_off + 1).saturating_sub(th);
                    let k_hi = i_off.min(ROWS - 1);
                    for q in 0..nq {
                        let mut even = [_mm256_setzero_si256(); 2];
                        let mut odd = [_mm256_setzero_si256(); 2];
                        for h in 0..2 {
                            // SAFETY: x0 + 4q + 16 <= quad_stride (Shape::fits).
                            let v = unsafe {
                                _mm256_loadu_si256(base.add(4 * q + 8 * h).cast::<__m256i>())
                            };
                            even[h] = _mm256_and_si256(v, mask);
                            odd[h] = _mm256_and_si256(_mm256_srli_epi32::<8>(v), mask);
                        }
                        for (k, acc_k) in acc.iter_mut().enumerate() {
                            if k < k_lo || k > k_hi {
                                continue;
                            }
                            // SAFETY: (i_off - k) < th and q < nq.
                            let t = unsafe { *t_quads.get_unchecked((i_off - k) * nq + q) };
                            let [t0, t1, t2, t3] = signed_bytes(t);
                            let te = _mm256_set1_epi32(pair(t0, t2));
                            let to = _mm256_set1_epi32(pair(t1, t3));
                            for h in 0..2 {
                                acc_k[h] = _mm256_add_epi32(
                                    acc_k[h],
                                    _mm256_add_epi32(
                                        _mm256_madd_epi16(even[h], te),
                                        _mm256_madd_epi16(odd[h], to),
                                    ),
                                );
                            }
                        }
                    }
                }
                for (k, acc_k) in acc.iter().enumerate() {
                    for (h, a) in acc_k.iter().enumerate() {
                        // SAFETY: row j + k < rows, x0 + 8h + 8 <= groups * GROUP.
                        unsafe {
                            _mm256_storeu_si256(
                                out.as_mut_ptr()
                                    .add((j + k) * out_stride + x0 + 8 * h)
                                    .cast::<__m256i>(),
                                *a,
                            )
                        };
                    }
                }
            }
        }
    }

    /// The AVX-VNNI kernel: `vpdpbusd` on 256 bits, two vectors a group.
    ///
    /// # Safety
    /// The CPU supports AVX2 and AVX-VNNI; the buffers fit `shape`.
    #[target_feature(enable = "avx2,avxvnni")]
    pub(super) unsafe fn cross_sums_avxvnni(
        shape: &Shape,
        quads: &[u32],
        t_quads: &[u32],
        out: &mut [i32],
    ) {
        let (nq, th, qs) = (shape.quads_per_row, shape.template_rows, shape.quad_stride);
        let out_stride = shape.groups * GROUP;
        for j in (0..shape.rows).step_by(ROWS) {
            for g in 0..shape.groups {
                let x0 = g * GROUP;
                let mut acc = [[_mm256_setzero_si256(); 2]; ROWS];
                for i_off in 0..th + ROWS - 1 {
                    // SAFETY: row j + i_off < rows + th - 1 lies in the buffer.
                    let base = unsafe { quads.as_ptr().add((j + i_off) * qs + x0) };
                    let k_lo = (i_off + 1).saturating_sub(th);
                    let k_hi = i_off.min(ROWS - 1);
                    for q in 0..nq {
                        let mut v = [_mm256_setzero_si256(); 2];
                        for (h, vh) in v.iter_mut().enumerate() {
                            // SAFETY: x0 + 4q + 16 <= quad_stride (Shape::fits).
                            *vh = unsafe {
                                _mm256_loadu_si256(base.add(4 * q + 8 * h).cast::<__m256i>())
                            };
                        }
                        for (k, acc_k) in acc.iter_mut().enumerate() {
                            if k < k_lo || k > k_hi {
                                continue;
                            }
                            // SAFETY: (i_off - k) < th and q < nq.
                            let t = unsafe { *t_quads.get_unchecked((i_off - k) * nq + q) };
                            let t = _mm256_set1_epi32(t as i32);
                            for h in 0..2 {
                                acc_k[h] = _mm256_dpbusd_avx_epi32(acc_k[h], v[h], t);
                            }
                        }
                    }
                }
                for (k, acc_k) in acc.iter().enumerate() {
                    for (h, a) in acc_k.iter().enumerate() {
                        // SAFETY: row j + k < rows, x0 + 8h + 8 <= groups * GROUP.
                        unsafe {
                            _mm256_storeu_si256(
                                out.as_mut_ptr()
                                    .add((j + k) * out_stride + x0 + 8 * h)
                                    .cast::<__m256i>(),
                                *a,
                            )
                        };
                    }
                }
            }
        }
    }

    /// The AVX-512 VNNI kernel: blocks of two groups (8 independent
    /// accumulators of 16 lanes), one group for an odd last one.
    ///
    /// # Safety
    /// The CPU supports AVX-512 F, BW and VNNI; the buffers fit `shape`.
    #[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
    pub(super) unsafe fn cross_sums_avx512vnni(
        shape: &Shape,
        quads: &[u32],
        t_quads: &[u32],
        out: &mut [i32],
    ) {
        for j in (0..shape.rows).step_by(ROWS) {
            let mut g = 0;
            while g + 2 <= shape.groups {
                // SAFETY: forwarded (the caller's contract).
                unsafe { block512::<2>(shape, quads, t_quads, out, j, g) };
                g += 2;
            }
            if g < shape.groups {
                // SAFETY: forwarded.
                unsafe { block512::<1>(shape, quads, t_quads, out, j, g) };
            }
        }
    }

    /// `B` groups of positions starting at group `g`, output rows j..j+ROWS.
    ///
    /// # Safety
    /// As [`cross_sums_avx512vnni`], and g + B <= groups, j + ROWS <= rows.
    #[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
    #[inline]
    unsafe fn block512<const B: usize>(
        shape: &Shape,
        quads: &[u32],
        t_quads: &[u32],
        out: &mut [i32],
        j: usize,
        g: usize,
    ) {
        let (nq, th, qs) = (shape.quads_per_row, shape.template_rows, shape.quad_stride);
        let out_stride = shape.groups * GROUP;
        let x0 = g * GROUP;
        let mut acc = [[_mm512_setzero_si512(); B]; ROWS];
        for i_off in 0..th + ROWS - 1 {
            // SAFETY: row j + i_off < rows + th - 1 lies in the buffer.
            let base = unsafe { quads.as_ptr().add((j + i_off) * qs + x0) };
            let k_lo = (i_off + 1).saturating_sub(th);
            let k_hi = i_off.min(ROWS - 1);
            if k_lo == 0 && k_hi == ROWS - 1 {
                // Every output row takes this image row: no bound to check.
                for q in 0..nq {
                    let mut v = [_mm512_setzero_si512(); B];
                    for (b, vb) in v.iter_mut().enumerate() {
                        // SAFETY: x0 + 16 B + 4q <= quad_stride (Shape::fits).
                        *vb = unsafe { _mm512_loadu_si512(base.add(4 * q + GROUP * b).cast()) };
                    }
                    for (k, acc_k) in acc.iter_mut().enumerate() {
                        // SAFETY: (i_off - k) < th and q < nq.
                        let t = unsafe { *t_quads.get_unchecked((i_off - k) * nq + q) };
                        let t = _mm512_set1_epi32(t as i32);
                        for b in 0..B {
                            acc_k[b] = _mm512_dpbusd_epi32(acc_k[b], v[b], t);
                        }
                    }
                }
                continue;
            }
            for q in 0..nq {
                let mut v = [_mm512_setzero_si512(); B];
                for (b, vb) in v.iter_mut().enumerate() {
                    // SAFETY: as above.
                    *vb = unsafe { _mm512_loadu_si512(base.add(4 * q + GROUP * b).cast()) };
                }
                for (k, acc_k) in acc.iter_mut().enumerate() {
                    if k < k_lo || k > k_hi {
                        continue;
                    }
                    // SAFETY: (i_off - k) < th and q < nq.
                    let t = unsafe { *t_quads.get_unchecked((i_off - k) * nq + q) };
                    let t = _mm512_set1_epi32(t as i32);
                    for b in 0..B {
                        acc_k[b] = _mm512_dpbusd_epi32(acc_k[b], v[b], t);
                    }
                }
            }
        }
        for (k, acc_k) in acc.iter().enumerate() {
            for (b, a) in acc_k.iter().enumerate() {
                // SAFETY: row j + k < rows, x0 + 16 (b + 1) <= groups * GROUP.
                unsafe {
                    _mm512_storeu_si512(
                        out.as_mut_ptr()
                            .add((j + k) * out_stride + x0 + GROUP * b)
                            .cast(),
                        *a,
                    )
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// sum (T - 128) I from the definition, for every position.
    fn plain(
        t: &[u8],
        tw: usize,
        th: usize,
        region: &[u8],
        rw: usize,
        pw: usize,
        ph: usize,
    ) -> Vec<i32> {
        let mut out = Vec::new();
        for y in 0..ph {
            for x in 0..pw {
                let mut s = 0i32;
                for r in 0..th {
                    for c in 0..tw {
                        s += (i32::from(t[r * tw + c]) - 128)
                            * i32::from(region[(y + r) * rw + x + c]);
                    }
                }
                out.push(s);
            }
        }
        out
    }

    #[test]
    fn every_kernel_equals_the_plain_sums() {
        let kernels = Kernel::available();
        assert!(kernels.contains(&Kernel::Portable));
        for (tw, th, pw, ph) in [
            (32usize, 32usize, 40usize, 9usize),
            (5, 3, 17, 5),
            (8, 8, 33, 33),
            (13, 7, 70, 6),
        ] {
            let (rw, rh) = (pw + tw - 1, ph + th - 1);
            let t: Vec<u8> = (0..tw * th).map(|k| ((k * 37 + 11) % 256) as u8).collect();
            let region: Vec<u8> = (0..rw * rh).map(|k| ((k * 101 + 7) % 256) as u8).collect();
            let nq = tw.div_ceil(4);
            let t_quads: Vec<u32> = (0..th)
                .flat_map(|r| {
                    let t = &t;
                    (0..nq).map(move |q| {
                        u32::from_le_bytes(std::array::from_fn(|b| {
                            let c = 4 * q + b;
                            if c < tw { t[r * tw + c] ^ 0x80 } else { 0 }
                        }))
                    })
                })
                .collect();
            let groups = pw.div_ceil(GROUP);
            let rows = ph.div_ceil(ROWS) * ROWS;
            let shape = Shape {
                quads_per_row: nq,
                template_rows: th,
                groups,
                rows,
                quad_stride: groups * GROUP + 4 * nq,
            };
            let mut quads = vec![0u32; shape.quads_len()];
            for j in 0..rh {
                for x in 0..shape.quad_stride {
                    let px = |c: usize| if c < rw { region[j * rw + c] } else { 0 };
                    quads[j * shape.quad_stride + x] =
                        u32::from_le_bytes([px(x), px(x + 1), px(x + 2), px(x + 3)]);
                }
            }
            let want = plain(&t, tw, th, &region, rw, pw, ph);
            for &kernel in &kernels {
                let mut out = vec![0; shape.out_len()];
                assert!(cross_sums(kernel, &shape, &quads, &t_quads, &mut out));
                let got: Vec<i32> = (0..ph)
                    .flat_map(|y| out[y * groups * GROUP..y * groups * GROUP + pw].to_vec())
                    .collect();
                assert_eq!(got, want, "{} on {tw}x{th}, {pw}x{ph}", kernel.name());
            }
            // A buffer too short is refused, not read past.
            let mut out = vec![0; shape.out_len() - 1];
            assert!(!cross_sums(
                Kernel::Portable,
                &shape,
                &quads,
                &t_quads,
                &mut out
            ));
        }
    }
}
