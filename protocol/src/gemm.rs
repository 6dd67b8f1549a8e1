//! `C ← A·B + β·C` for the MLP's small fixed shapes, with little packing, bit-identical to
//! nalgebra's `gemm` (matrixmultiply) on every CPU.
//!
//! matrixmultiply computes each element of `A·B` as one chain of fused multiply-adds over `k`
//! from zero, in blocks of [`KC`] along `k` (the first block applies `β`, later ones add), and
//! adds `C` with one rounding at the end of each block, whichever of its kernels (AVX-512,
//! AVX2+FMA) the CPU picks. For the update's shapes (64×6, 64×64, 6×64 operands, 64 to 512
//! columns) most of its time is packing the operands into panels on every call. [`gemm`] runs
//! the same chains from the operands where they lie, register-tiled (16 rows × 6 columns of
//! accumulators, or 8 × 12 where at most 8 rows are left; a product over six terms in 16-row
//! strips that keep A in registers), so its results are the same bits. Only a weight gradient
//! over a long minibatch (`G·Hᵀ`, `k` ≥ 128) has its B block copied into panels first, as
//! matrixmultiply does, since each tile would otherwise read a few floats from each of `k`
//! cache lines.
//! Where the same bits are not guaranteed (a CPU without FMA, where matrixmultiply's AVX kernel
//! multiplies and adds separately; `f64`; a shape nalgebra would not hand to matrixmultiply) it
//! calls nalgebra's `gemm` itself.

use std::any::TypeId;
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Dyn, Matrix, RealField, Storage, StorageMut};

/// matrixmultiply's `k` block for `f32` (`S_KC`): a chain restarts from zero every `KC` terms.
pub const KC: usize = 256;

/// The largest `A` ([`gemm`] copies an `A` whose columns are not contiguous to the stack).
const A_COPY: usize = 64 * 64;

/// nalgebra hands a product to matrixmultiply only when all four dimensions exceed this.
const SMALL_DIM: usize = 5;

/// `C ← A·B + β·C` with `β` zero or one, as `c.gemm(1, a, b, beta)` computes it, bit for bit.
///
/// # Panics
/// If the shapes do not match, as nalgebra's `gemm` does.
#[inline]
pub fn gemm<T, SA, SB, SC>(
    c: &mut Matrix<T, Dyn, Dyn, SC>,
    a: &Matrix<T, Dyn, Dyn, SA>,
    b: &Matrix<T, Dyn, Dyn, SB>,
    beta: T,
) where
    T: RealField + Copy,
    SA: Storage<T, Dyn, Dyn>,
    SB: Storage<T, Dyn, Dyn>,
    SC: StorageMut<T, Dyn, Dyn>,
{
    let accumulate = beta == T::one();
    if accumulate || beta == T::zero() {
        if let Some(layout) = Layout::of("gemm", c, a, b) {
            // SAFETY: the layout is these matrices' (`Layout::of`), `c` borrowed uniquely.
            unsafe { layout.run(c, a, b, accumulate, &Epilogue::NONE) };
            return;
        }
    } else {
        Layout::shape("gemm", c, a, b);
    }
    let (m, k) = a.shape();
    if m > SMALL_DIM && c.ncols() > SMALL_DIM && k > SMALL_DIM {
        c.gemm(T::one(), a, b, beta);
    } else {
        small_gemm(c, a, b, beta);
    }
}

/// `C ← A·B + β·C` for a shape with a dimension ≤ [`SMALL_DIM`], by nalgebra's own arithmetic
/// for such shapes: one column `y` of C at a time, `y ← A₀·x₀ + β·y` (β·y left out for β = 0),
/// then `y ← A_p·x_p + y` for each further term, each product and each sum rounded once; so
/// the same bits as nalgebra's `gemm`. nalgebra 0.33's own small path is not used: it reads a
/// column of A that is strided in memory (a transposed view) past its end
/// (`axcpy_uninit` loops over the column's span, not its length), which corrupted memory in the
/// backward pass of a minibatch of 1 to 5 samples.
fn small_gemm<T, SA, SB, SC>(
    c: &mut Matrix<T, Dyn, Dyn, SC>,
    a: &Matrix<T, Dyn, Dyn, SA>,
    b: &Matrix<T, Dyn, Dyn, SB>,
    beta: T,
) where
    T: RealField + Copy,
    SA: Storage<T, Dyn, Dyn>,
    SB: Storage<T, Dyn, Dyn>,
    SC: StorageMut<T, Dyn, Dyn>,
{
    let (m, k) = a.shape();
    for j in 0..b.ncols() {
        if k == 0 {
            for i in 0..m {
                c[(i, j)] = if beta.is_zero() {
                    T::zero()
                } else {
                    c[(i, j)] * beta
                };
            }
            continue;
        }
        let x0 = b[(0, j)];
        for i in 0..m {
            let first = a[(i, 0)] * x0;
            c[(i, j)] = if beta.is_zero() {
                first
            } else {
                first + beta * c[(i, j)]
            };
        }
        for p in 1..k {
            let xp = b[(p, j)];
            for i in 0..m {
                c[(i, j)] = a[(i, p)] * xp + c[(i, j)];
            }
        }
    }
}

static OWN_KERNEL: AtomicBool = AtomicBool::new(true);

/// Whether [`gemm`] may use its own kernel (default `true`; process-wide). Benchmarks turn it
/// off to time matrixmultiply on the same work in the same run; the bits are the same.
pub fn set_own_kernel(enabled: bool) {
    OWN_KERNEL.store(enabled, Ordering::Relaxed);
}

/// Element-wise steps of the MLP done in [`gemm_fused`]'s store, in this order, on each
/// element `y` of `A·B`: the same operations as the separate passes over the stored product,
/// so the same bits.
#[derive(Debug)]
pub struct Fused<'a, T> {
    /// `y ← b_i + y`: the layer's bias (`m` long), as a product into a C that holds the bias.
    pub bias: Option<&'a [T]>,
    /// Then `y ← tanh(y)` ([`crate::activation::tanh_f32`]).
    pub tanh: bool,
    /// Then `y ← y·(1 − h²)`, `h` being C's element before the product: the gradient through
    /// a `tanh` whose output C held, written in its place (so the backward pass needs no
    /// second matrix of the layer's size, and its working set fits the cache at long
    /// minibatches). Each element's `h` is read before its result is stored.
    pub tanh_grad_in_place: bool,
    /// Then `sums_i ← Σ_j y_ij`, summed from zero in order of `j` (overwritten; `m` long):
    /// the bias gradient.
    pub column_sums: Option<&'a mut [T]>,
}

impl<T> Default for Fused<'_, T> {
    /// No step: the bare product.
    fn default() -> Self {
        Self {
            bias: None,
            tanh: false,
            tanh_grad_in_place: false,
            column_sums: None,
        }
    }
}

/// `C ← A·B` followed by the [`Fused`] steps, in one pass: `true` if done, `false` (nothing
/// touched) where the kernel does not apply — `T` not `f32`, not an AVX2 + FMA CPU, a shape
/// [`gemm`] would not take, `k` over [`KC`], or operands of the wrong size — and the caller
/// runs the steps apart.
///
/// # Panics
/// If the shapes do not match.
pub fn gemm_fused<T, SA, SB, SC>(
    c: &mut Matrix<T, Dyn, Dyn, SC>,
    a: &Matrix<T, Dyn, Dyn, SA>,
    b: &Matrix<T, Dyn, Dyn, SB>,
    fused: Fused<'_, T>,
) -> bool
where
    T: RealField + Copy,
    SA: Storage<T, Dyn, Dyn>,
    SB: Storage<T, Dyn, Dyn>,
    SC: StorageMut<T, Dyn, Dyn>,
{
    let Some(layout) = Layout::of("gemm_fused", c, a, b) else {
        return false;
    };
    let m = layout.m;
    let sized = fused.bias.is_none_or(|x| x.len() == m)
        && fused.column_sums.as_ref().is_none_or(|s| s.len() == m);
    if !sized || layout.k > KC {
        return false;
    }
    let mut column_sums = fused.column_sums;
    if let Some(s) = column_sums.as_deref_mut() {
        s.fill(T::zero());
    }
    // T is f32 (`Layout::of` checked it), so these are f32 pointers.
    let epi = Epilogue {
        bias: fused.bias.map_or(std::ptr::null(), |x| x.as_ptr().cast()),
        tanh: fused.tanh,
        tanh_grad: fused.tanh_grad_in_place,
        sums: column_sums.map_or(std::ptr::null_mut(), |s| s.as_mut_ptr().cast()),
    };
    // SAFETY: the layout is these matrices' (`Layout::of`), `c` borrowed uniquely; the
    // epilogue's slices were checked to cover m rows.
    unsafe { layout.run(c, a, b, false, &epi) };
    true
}

/// Shapes and strides of a product the kernel takes (see [`Layout::of`]).
struct Layout {
    m: usize,
    n: usize,
    k: usize,
    a_rs: usize,
    a_cs: usize,
    b_rs: usize,
    b_cs: usize,
    c_cs: usize,
}

impl Layout {
    /// `(m, n, k)` of `C(m×n) ← A(m×k)·B(k×n)`.
    ///
    /// # Panics
    /// If the shapes do not match (naming `op`).
    fn shape<T, SA, SB, SC>(
        op: &str,
        c: &Matrix<T, Dyn, Dyn, SC>,
        a: &Matrix<T, Dyn, Dyn, SA>,
        b: &Matrix<T, Dyn, Dyn, SB>,
    ) -> (usize, usize, usize)
    where
        T: RealField + Copy,
        SA: Storage<T, Dyn, Dyn>,
        SB: Storage<T, Dyn, Dyn>,
        SC: Storage<T, Dyn, Dyn>,
    {
        let ((m, k), (kb, n)) = (a.shape(), b.shape());
        assert_eq!(k, kb, "{op}: A columns vs B rows");
        assert_eq!(c.shape(), (m, n), "{op}: output shape");
        (m, n, k)
    }

    /// The layout if the kernel takes this product: `T` is `f32`, a shape nalgebra hands to
    /// matrixmultiply, C's columns contiguous, A's contiguous or small enough to copy, and the
    /// kernel on and supported by the CPU.
    ///
    /// # Panics
    /// If the shapes do not match (naming `op`).
    fn of<T, SA, SB, SC>(
        op: &str,
        c: &Matrix<T, Dyn, Dyn, SC>,
        a: &Matrix<T, Dyn, Dyn, SA>,
        b: &Matrix<T, Dyn, Dyn, SB>,
    ) -> Option<Layout>
    where
        T: RealField + Copy,
        SA: Storage<T, Dyn, Dyn>,
        SB: Storage<T, Dyn, Dyn>,
        SC: Storage<T, Dyn, Dyn>,
    {
        let (m, n, k) = Self::shape(op, c, a, b);
        let ((c_rs, c_cs), (a_rs, a_cs), (b_rs, b_cs)) = (c.strides(), a.strides(), b.strides());
        let takes = TypeId::of::<T>() == TypeId::of::<f32>()
            && m > SMALL_DIM
            && n > SMALL_DIM
            && k > SMALL_DIM
            && c_rs == 1
            && (a_rs == 1 || m * k <= A_COPY)
            && OWN_KERNEL.load(Ordering::Relaxed)
            && fma_kernel_available();
        takes.then_some(Layout {
            m,
            n,
            k,
            a_rs,
            a_cs,
            b_rs,
            b_cs,
            c_cs,
        })
    }

    /// Runs the kernel: `C ← A·B (+ C if accumulate)`, then `epi`'s steps.
    ///
    /// # Safety
    /// `self` is `Layout::of(c, a, b)` (so `T` is `f32` and the CPU has the kernel), and
    /// `epi`'s pointers are null or address `m` rows.
    unsafe fn run<T, SA, SB, SC>(
        &self,
        c: &mut Matrix<T, Dyn, Dyn, SC>,
        a: &Matrix<T, Dyn, Dyn, SA>,
        b: &Matrix<T, Dyn, Dyn, SB>,
        accumulate: bool,
        epi: &Epilogue,
    ) where
        T: RealField + Copy,
        SA: Storage<T, Dyn, Dyn>,
        SB: Storage<T, Dyn, Dyn>,
        SC: StorageMut<T, Dyn, Dyn>,
    {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: T is f32 (the caller's contract), so the pointer casts are identities; the
        // views' shapes and strides describe memory they own or borrow for these borrows'
        // lifetimes (nalgebra's invariant); the CPU has AVX2 and FMA (`Layout::of` checked).
        unsafe {
            let mut copy = std::mem::MaybeUninit::<[f32; A_COPY]>::uninit();
            let (a_ptr, lda) = self.a_contiguous(a.data.ptr().cast(), &mut copy);
            x86::gemm_f32(
                &x86::Gemm {
                    m: self.m,
                    n: self.n,
                    k: self.k,
                    a: a_ptr,
                    lda,
                    b: b.data.ptr().cast(),
                    rsb: self.b_rs,
                    csb: self.b_cs,
                    c: c.data.ptr_mut().cast(),
                    ldc: self.c_cs,
                    accumulate,
                },
                epi,
            );
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            // `Layout::of` is never `Some` here: no kernel.
            let _ = (c, a, b, accumulate, epi);
            unreachable!("protocol::gemm has no kernel on this architecture");
        }
    }

    /// `A`'s data with contiguous columns: `a` itself when its row stride is 1, else a copy of
    /// its `m × k` elements into `copy` (`m·k ≤ A_COPY`). Returns the pointer and column
    /// stride.
    ///
    /// # Safety
    /// `a` addresses an `m × k` matrix with this layout's strides.
    #[cfg(target_arch = "x86_64")]
    unsafe fn a_contiguous(
        &self,
        a: *const f32,
        copy: &mut std::mem::MaybeUninit<[f32; A_COPY]>,
    ) -> (*const f32, usize) {
        let (m, k, rs, cs) = (self.m, self.k, self.a_rs, self.a_cs);
        if rs == 1 {
            return (a, cs);
        }
        debug_assert!(m * k <= A_COPY);
        // Only the m·k elements written here are read.
        let dst = copy.as_mut_ptr() as *mut f32;
        if cs == 1 && m.is_multiple_of(8) && k.is_multiple_of(8) {
            // A transposed contiguous matrix (the backward pass's W2ᵀ): 8 × 8 blocks through
            // registers instead of one strided load per element.
            // SAFETY: as below; the CPU has AVX2 (`Layout::of` checked the kernel's features).
            unsafe { x86::transpose_copy(a, rs, m, k, dst) };
            return (dst as *const f32, m);
        }
        // SAFETY: the caller's shape and strides; dst holds A_COPY ≥ m·k elements.
        unsafe {
            for kk in 0..k {
                for i in 0..m {
                    dst.add(kk * m + i).write(*a.add(i * rs + kk * cs));
                }
            }
        }
        (dst as *const f32, m)
    }
}

/// [`Fused`] as pointers (null: the step is off), for the kernel's store.
#[derive(Clone, Copy)]
struct Epilogue {
    bias: *const f32,
    tanh: bool,
    /// `y ← y·(1 − h²)` with `h` C's element before the store ([`Fused::tanh_grad_in_place`]).
    tanh_grad: bool,
    sums: *mut f32,
}

impl Epilogue {
    /// Nothing but the product.
    const NONE: Epilogue = Epilogue {
        bias: std::ptr::null(),
        tanh: false,
        tanh_grad: false,
        sums: std::ptr::null_mut(),
    };

    fn is_none(&self) -> bool {
        self.bias.is_null() && !self.tanh && !self.tanh_grad && self.sums.is_null()
    }
}

/// Whether this CPU runs [`gemm`]'s own kernel (AVX2 and FMA, as matrixmultiply's FMA kernels
/// need); otherwise [`gemm`] is nalgebra's.
pub fn fma_kernel_available() -> bool {
    #[cfg(all(target_arch = "x86_64", not(feature = "matrixmultiply-only")))]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(any(not(target_arch = "x86_64"), feature = "matrixmultiply-only"))]
    {
        false
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! The AVX2 + FMA kernel: tiles of up to two 8-row vectors × six columns, or one vector ×
    //! twelve columns where at most 8 rows are left (12 accumulators, the A vectors and a
    //! broadcast: 14 or 15 of the 16 registers); for a product over six terms, 16-row strips
    //! with A in registers, column by column.
    use std::arch::x86_64::*;

    use super::{Epilogue, KC};
    use crate::activation::tanh_f32x8;

    impl Epilogue {
        /// The steps for the tile at row `i0`, in the `k` block that is the `first` and/or the
        /// `last`: the bias in the first block, the rest in the last; `None` if no step is
        /// left.
        ///
        /// # Safety
        /// Row `i0` lies inside the vectors the pointers address.
        unsafe fn at(&self, i0: usize, first: bool, last: bool) -> Option<Self> {
            // A step that is on, in its block, moved to the tile; null otherwise.
            let moved = |p: *const f32, on: bool, d: usize| {
                // SAFETY: the caller's; a null pointer is not moved.
                if on && !p.is_null() {
                    unsafe { p.add(d) }
                } else {
                    std::ptr::null()
                }
            };
            let e = Epilogue {
                bias: moved(self.bias, first, i0),
                tanh: last && self.tanh,
                tanh_grad: last && self.tanh_grad,
                sums: moved(self.sums, last, i0).cast_mut(),
            };
            (!e.is_none()).then_some(e)
        }
    }

    /// `dst[kk·m + i] ← a[i·rs + kk]` for `i < m`, `kk < k` (both multiples of 8): the
    /// column-major copy of a matrix whose rows are contiguous, in 8 × 8 blocks transposed in
    /// registers. Moves the values only, so the same bits as the element-wise copy.
    ///
    /// # Safety
    /// The CPU has AVX2; `a` addresses `m` rows of `k` floats at stride `rs`, `dst` `m·k`
    /// floats.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn transpose_copy(
        a: *const f32,
        rs: usize,
        m: usize,
        k: usize,
        dst: *mut f32,
    ) {
        // SAFETY: every block's rows i0..i0+8 and columns k0..k0+8 lie inside both matrices.
        unsafe {
            for i0 in (0..m).step_by(8) {
                for k0 in (0..k).step_by(8) {
                    let r = |i: usize| _mm256_loadu_ps(a.add((i0 + i) * rs + k0));
                    let (r0, r1, r2, r3) = (r(0), r(1), r(2), r(3));
                    let (r4, r5, r6, r7) = (r(4), r(5), r(6), r(7));
                    let t0 = _mm256_unpacklo_ps(r0, r1);
                    let t1 = _mm256_unpackhi_ps(r0, r1);
                    let t2 = _mm256_unpacklo_ps(r2, r3);
                    let t3 = _mm256_unpackhi_ps(r2, r3);
                    let t4 = _mm256_unpacklo_ps(r4, r5);
                    let t5 = _mm256_unpackhi_ps(r4, r5);
                    let t6 = _mm256_unpacklo_ps(r6, r7);
                    let t7 = _mm256_unpackhi_ps(r6, r7);
                    let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
                    let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
                    let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
                    let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
                    let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
                    let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
                    let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
                    let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
                    let col = |kk: usize| dst.add((k0 + kk) * m + i0);
                    _mm256_storeu_ps(col(0), _mm256_permute2f128_ps::<0x20>(u0, u4));
                    _mm256_storeu_ps(col(1), _mm256_permute2f128_ps::<0x20>(u1, u5));
                    _mm256_storeu_ps(col(2), _mm256_permute2f128_ps::<0x20>(u2, u6));
                    _mm256_storeu_ps(col(3), _mm256_permute2f128_ps::<0x20>(u3, u7));
                    _mm256_storeu_ps(col(4), _mm256_permute2f128_ps::<0x31>(u0, u4));
                    _mm256_storeu_ps(col(5), _mm256_permute2f128_ps::<0x31>(u1, u5));
                    _mm256_storeu_ps(col(6), _mm256_permute2f128_ps::<0x31>(u2, u6));
                    _mm256_storeu_ps(col(7), _mm256_permute2f128_ps::<0x31>(u3, u7));
                }
            }
        }
    }

    /// The widest `n` whose B block [`gemm_f32`] packs into panels (the update's 64, and 6).
    const PACK_N: usize = 64;
    /// The shortest `k` block it packs B for: below it the block's B rows stay in L1 anyway.
    const PACK_MIN_KC: usize = 128;
    /// Floats of the packed B block: `KC` terms × `PACK_N` columns rounded up to [`NR`].
    const PACK_LEN: usize = KC * PACK_N.div_ceil(NR) * NR;

    /// Copies the `kc × n` block of B at `b` (element `(kk, j)` at `b + kk·rsb + j`) into
    /// panels of [`NR`] columns, panel after panel, each `kc` rows of `NR` floats (the last
    /// panel's unused columns are left unwritten): so a tile reads its B values in order, from
    /// a few cache lines, instead of a few floats from each of `kc` lines. Moves the values
    /// only, so the product's bits do not change.
    ///
    /// # Safety
    /// `b` addresses that block, `n ≤ PACK_N`, `kc ≤ KC`, `dst` `PACK_LEN` floats.
    #[target_feature(enable = "avx2")]
    unsafe fn pack_b(b: *const f32, rsb: usize, kc: usize, n: usize, dst: *mut f32) {
        // SAFETY: the caller's; panel p of columns 6p..6p+6 starts at dst + 6p·kc.
        unsafe {
            let full = n / NR * NR;
            for kk in 0..kc {
                let row = b.add(kk * rsb);
                for j0 in (0..full).step_by(NR) {
                    let v = (row.add(j0) as *const [f32; NR]).read_unaligned();
                    (dst.add(j0 * kc + kk * NR) as *mut [f32; NR]).write_unaligned(v);
                }
                for j in full..n {
                    dst.add(full * kc + kk * NR + (j - full)).write(*row.add(j));
                }
            }
        }
    }

    /// Rows of C per tile (two vectors).
    const MR: usize = 16;
    /// Columns of C per tile of two vectors.
    const NR: usize = 6;
    /// Columns of C per tile of one vector (at most 8 rows): twelve chains, enough to hide the
    /// FMA's latency (4 cycles at 2 per cycle) where six would leave the pipes idle a quarter
    /// of the time, as in the 6-row head and its weight gradient.
    const NR1: usize = 12;

    /// `C ← A·B (+ C if accumulate)` for the operands `g`, then `epi`'s steps.
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA; `g`'s pointers address matrices of its shapes and strides,
    /// and `epi`'s of `m` rows (`sums` zeroed).
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gemm_f32(g: &Gemm, epi: &Epilogue) {
        let Gemm {
            m, n, k, rsb, csb, ..
        } = *g;
        // A long k with B's rows contiguous (a weight gradient, `G·Hᵀ`): each tile would
        // read a few floats of B from each of kc cache lines. Pack each block into panels.
        let pack = csb == 1 && rsb >= 16 && k >= PACK_MIN_KC && n <= PACK_N && m.is_multiple_of(MR);
        // SAFETY: the caller's.
        unsafe {
            if pack {
                packed_blocks(g, epi);
            } else {
                blocks(g, epi, std::ptr::null_mut());
            }
        }
    }

    /// [`gemm_f32`]'s operands: `A` is `m × k` with column `kk` at `a + kk·lda` (contiguous
    /// rows), `B(kk, j)` at `b + kk·rsb + j·csb`, `C` column `j` at `c + j·ldc`.
    pub(super) struct Gemm {
        pub(super) m: usize,
        pub(super) n: usize,
        pub(super) k: usize,
        pub(super) a: *const f32,
        pub(super) lda: usize,
        pub(super) b: *const f32,
        pub(super) rsb: usize,
        pub(super) csb: usize,
        pub(super) c: *mut f32,
        pub(super) ldc: usize,
        /// Add the product to C instead of overwriting it.
        pub(super) accumulate: bool,
    }

    /// [`blocks`] with B's blocks packed into a buffer on this frame's stack (a frame of its
    /// own, so that the other products do not pay for its stack pages).
    ///
    /// # Safety
    /// As [`gemm_f32`]'s, and B's block fits the buffer: `n ≤ PACK_N`, B's rows contiguous.
    #[target_feature(enable = "avx2,fma")]
    #[inline(never)]
    unsafe fn packed_blocks(g: &Gemm, epi: &Epilogue) {
        let mut packed = std::mem::MaybeUninit::<[f32; PACK_LEN]>::uninit();
        // SAFETY: the caller's; the buffer holds PACK_LEN floats.
        unsafe { blocks(g, epi, packed.as_mut_ptr() as *mut f32) }
    }

    /// The product in blocks of [`KC`] along `k`, tile by tile; each block of B first copied
    /// into panels at `packed` ([`pack_b`]) unless it is null.
    ///
    /// # Safety
    /// As [`gemm_f32`]'s; a non-null `packed` addresses `PACK_LEN` floats and B fits it.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn blocks(g: &Gemm, epi: &Epilogue, packed: *mut f32) {
        let Gemm {
            m,
            n,
            k,
            a,
            lda,
            b,
            rsb,
            csb,
            c,
            ldc,
            accumulate,
        } = *g;
        let pack = !packed.is_null();
        let mut k0 = 0;
        let mut add = accumulate;
        while k0 < k {
            let kc = KC.min(k - k0);
            let first = k0 == 0;
            let last = k0 + kc == k;
            // SAFETY (all calls below): the tiles stay inside the m × n output and the k
            // block stays inside 0..k, so every address is within the caller's matrices;
            // a packed block is read only where pack_b wrote it (m a multiple of MR: every
            // tile has NR columns but the last, whose panel holds its columns).
            unsafe {
                let ab = a.add(k0 * lda);
                let bb = b.add(k0 * rsb);
                if pack {
                    pack_b(bb, rsb, kc, n, packed);
                }
                // Where the tile at column j0 reads B (`base + j0·step`), and B's strides there.
                let (b_base, b_step, b_rs, b_cs) = if pack {
                    (packed as *const f32, kc, NR, 1)
                } else {
                    (bb, csb, rsb, csb)
                };
                // The tile of `rows` rows at (i0, j0) (a strip starts at column 0).
                let tile_at = |i0: usize, j0: usize, rows: usize| Tile {
                    rows,
                    kc,
                    a: ab.add(i0),
                    lda,
                    b: b_base.add(j0 * b_step),
                    rsb: b_rs,
                    csb: b_cs,
                    c: c.add(i0 + j0 * ldc),
                    ldc,
                    add,
                    epi: epi.at(i0, first, last),
                };
                let mut i0 = 0;
                while i0 < m {
                    let rows = MR.min(m - i0);
                    if rows == MR && k == STRIP_K {
                        strip(&tile_at(i0, 0, rows), n);
                        i0 += rows;
                        continue;
                    }
                    let nr = if rows <= 8 { NR1 } else { NR };
                    let mut j0 = 0;
                    while j0 < n {
                        let cols = nr.min(n - j0);
                        let t = tile_at(i0, j0, rows);
                        macro_rules! by_cols {
                            (1, $masked:literal) => {
                                match cols {
                                    12 => tile::<1, 12, $masked>(&t),
                                    11 => tile::<1, 11, $masked>(&t),
                                    10 => tile::<1, 10, $masked>(&t),
                                    9 => tile::<1, 9, $masked>(&t),
                                    8 => tile::<1, 8, $masked>(&t),
                                    7 => tile::<1, 7, $masked>(&t),
                                    6 => tile::<1, 6, $masked>(&t),
                                    5 => tile::<1, 5, $masked>(&t),
                                    4 => tile::<1, 4, $masked>(&t),
                                    3 => tile::<1, 3, $masked>(&t),
                                    2 => tile::<1, 2, $masked>(&t),
                                    _ => tile::<1, 1, $masked>(&t),
                                }
                            };
                            ($mv:literal, $masked:literal) => {
                                match cols {
                                    6 => tile::<$mv, 6, $masked>(&t),
                                    5 => tile::<$mv, 5, $masked>(&t),
                                    4 => tile::<$mv, 4, $masked>(&t),
                                    3 => tile::<$mv, 3, $masked>(&t),
                                    2 => tile::<$mv, 2, $masked>(&t),
                                    _ => tile::<$mv, 1, $masked>(&t),
                                }
                            };
                        }
                        match rows {
                            16 => by_cols!(2, false),
                            9..=15 => by_cols!(2, true),
                            8 => by_cols!(1, false),
                            _ => by_cols!(1, true),
                        }
                        j0 += cols;
                    }
                    i0 += rows;
                }
            }
            k0 += kc;
            add = true;
        }
    }

    /// One tile's operands (see [`gemm_f32`]); `rows` of C from `c`, `kc` terms.
    #[derive(Clone, Copy)]
    struct Tile {
        rows: usize,
        kc: usize,
        a: *const f32,
        lda: usize,
        b: *const f32,
        rsb: usize,
        csb: usize,
        c: *mut f32,
        ldc: usize,
        add: bool,
        /// This tile's steps ([`Epilogue::at`]).
        epi: Option<Epilogue>,
    }

    /// A mask of the first `rows` (0..=8) lanes.
    #[inline(always)]
    fn lanes(rows: usize) -> __m256i {
        const IDX: [i32; 8] = [0, 1, 2, 3, 4, 5, 6, 7];
        // SAFETY: IDX is 8 i32s; AVX2 is enabled in every caller.
        unsafe {
            let idx = _mm256_loadu_si256(IDX.as_ptr() as *const __m256i);
            _mm256_cmpgt_epi32(_mm256_set1_epi32(rows as i32), idx)
        }
    }

    /// Vector `v` of `MV` at `p`: the last one through `mask` if `MASKED`.
    ///
    /// # Safety
    /// `p` addresses 8 floats, or the mask's lanes of them for a masked last vector.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn load_vector<const MV: usize, const MASKED: bool>(
        p: *const f32,
        v: usize,
        mask: __m256i,
    ) -> __m256 {
        // SAFETY: the caller's.
        unsafe {
            if MASKED && v + 1 == MV {
                _mm256_maskload_ps(p, mask)
            } else {
                _mm256_loadu_ps(p)
            }
        }
    }

    /// Stores `y` as vector `v` of `MV` at `p`, as [`load_vector`] reads it.
    ///
    /// # Safety
    /// As [`load_vector`]'s, for writing.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn store_vector<const MV: usize, const MASKED: bool>(
        p: *mut f32,
        v: usize,
        y: __m256,
        mask: __m256i,
    ) {
        // SAFETY: the caller's.
        unsafe {
            if MASKED && v + 1 == MV {
                _mm256_maskstore_ps(p, mask, y)
            } else {
                _mm256_storeu_ps(p, y)
            }
        }
    }

    /// One `MV`-vector × `NC`-column tile over `kc` terms: `acc = fma(a, b, acc)` from zero in
    /// order of `k`, then stored or added to C. With `MASKED`, the last vector holds
    /// `rows − 8·(MV−1)` rows, read and written through a mask.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn tile<const MV: usize, const NC: usize, const MASKED: bool>(t: &Tile) {
        let mask = lanes(t.rows - 8 * (MV - 1));
        let mut acc = [[_mm256_setzero_ps(); MV]; NC];
        // SAFETY: as gemm_f32's; rows past `t.rows` are read and written through the mask only.
        unsafe {
            let load = |p: *const f32, v: usize| load_vector::<MV, MASKED>(p, v, mask);
            for kk in 0..t.kc {
                let ak = t.a.add(kk * t.lda);
                let mut av = [_mm256_setzero_ps(); MV];
                for (v, x) in av.iter_mut().enumerate() {
                    *x = load(ak.add(8 * v), v);
                }
                let bk = t.b.add(kk * t.rsb);
                for (j, accj) in acc.iter_mut().enumerate() {
                    let bv = _mm256_broadcast_ss(&*bk.add(j * t.csb));
                    for (x, &ai) in accj.iter_mut().zip(&av) {
                        *x = _mm256_fmadd_ps(ai, bv, *x);
                    }
                }
            }
            for (j, accj) in acc.iter().enumerate() {
                finish_column::<MV, MASKED>(t, j, accj, mask);
            }
        }
    }

    /// Column `j` of a tile (or strip) whose products are `acc`: added to C if the tile adds,
    /// then the epilogue's steps, then stored. With `MASKED`, the last vector goes through
    /// `mask`.
    ///
    /// # Safety
    /// As [`tile`]'s, for column `j` of `t`.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn finish_column<const MV: usize, const MASKED: bool>(
        t: &Tile,
        j: usize,
        acc: &[__m256; MV],
        mask: __m256i,
    ) {
        // SAFETY: the caller's; rows past `t.rows` only through the mask.
        unsafe {
            let load = |p: *const f32, v: usize| load_vector::<MV, MASKED>(p, v, mask);
            let store =
                |p: *mut f32, v: usize, y: __m256| store_vector::<MV, MASKED>(p, v, y, mask);
            let cj = t.c.add(j * t.ldc);
            for (v, &x) in acc.iter().enumerate() {
                let p = cj.add(8 * v);
                let mut y = if t.add {
                    _mm256_add_ps(load(p, v), x)
                } else {
                    x
                };
                if let Some(e) = &t.epi {
                    if !e.bias.is_null() {
                        y = _mm256_add_ps(load(e.bias.add(8 * v), v), y);
                    }
                    if e.tanh {
                        y = tanh_f32x8(y);
                    }
                    if e.tanh_grad {
                        // C holds h (never added to: `gemm_fused` makes one block, β = 0).
                        let h = load(p, v);
                        let one = _mm256_set1_ps(1.0);
                        y = _mm256_mul_ps(y, _mm256_sub_ps(one, _mm256_mul_ps(h, h)));
                    }
                    if !e.sums.is_null() {
                        let s = e.sums.add(8 * v);
                        store(s, v, _mm256_add_ps(load(s, v), y));
                    }
                }
                store(p, v, y);
            }
        }
    }

    /// Terms of the products [`strip`] takes: the first layer's `W1·X` and `∂H2 = W3ᵀ·G3`
    /// (the observation and action widths).
    const STRIP_K: usize = 6;

    /// A 16-row strip of C across all `n` columns of a product over [`STRIP_K`] terms: A's
    /// twelve vectors stay in registers and the columns are taken one at a time, six
    /// broadcasts and twelve FMAs each, where a 16 × 6 tile would reload A and drain its
    /// chains for every six columns. Each element is the same chain as in [`tile`], and the
    /// columns' steps run in the same order, so the same bits.
    ///
    /// # Safety
    /// As [`tile`]'s with `t.rows` = 16 and `t.kc` = [`STRIP_K`], for `n` columns from `t`'s.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn strip(t: &Tile, n: usize) {
        // SAFETY: the caller's.
        unsafe {
            let mut a = [[_mm256_setzero_ps(); 2]; STRIP_K];
            for (kk, ak) in a.iter_mut().enumerate() {
                let p = t.a.add(kk * t.lda);
                *ak = [_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8))];
            }
            // The products (added to C if the tile adds) first, with nothing else in the
            // registers; then the epilogue's steps over the stored columns, which are the
            // same steps on the same values (an f32 store and load is exact). Unless the
            // epilogue reads C's old values (`tanh_grad`): then each column's steps follow its
            // product, as in a tile.
            let mask = lanes(8);
            let product = |j: usize| {
                let bj = t.b.add(j * t.csb);
                let mut acc = [_mm256_setzero_ps(); 2];
                for (kk, ak) in a.iter().enumerate() {
                    let bv = _mm256_broadcast_ss(&*bj.add(kk * t.rsb));
                    acc[0] = _mm256_fmadd_ps(ak[0], bv, acc[0]);
                    acc[1] = _mm256_fmadd_ps(ak[1], bv, acc[1]);
                }
                acc
            };
            if t.epi.is_some_and(|e| e.tanh_grad) {
                for j in 0..n {
                    finish_column::<2, false>(t, j, &product(j), mask);
                }
                return;
            }
            let products = Tile { epi: None, ..*t };
            for j in 0..n {
                finish_column::<2, false>(&products, j, &product(j), mask);
            }
            if t.epi.is_some() {
                let then = Tile { add: false, ..*t };
                for j in 0..n {
                    let cj = t.c.add(j * t.ldc);
                    let y = [_mm256_loadu_ps(cj), _mm256_loadu_ps(cj.add(8))];
                    finish_column::<2, false>(&then, j, &y, mask);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, MatrixView};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    fn random(rng: &mut ChaCha8Rng, len: usize) -> Vec<f32> {
        (0..len).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    }

    /// Every shape and orientation the MLP uses, and the K blocks past 256: the same bits as
    /// nalgebra's gemm (matrixmultiply), for β = 0 and 1.
    #[test]
    fn gives_nalgebras_bits_for_the_mlps_shapes() {
        assert!(
            fma_kernel_available(),
            "this test machine has AVX2 + FMA, so the kernel itself is under test"
        );
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        // (m, k, n, A transposed, B transposed)
        let cases = [
            (64, 6, 64, false, false),
            (64, 64, 64, false, false),
            (6, 64, 64, false, false),
            (64, 6, 512, false, false),
            (6, 64, 700, false, false),
            (6, 64, 64, false, true),
            (64, 64, 64, false, true),
            (64, 6, 64, false, true),
            (64, 512, 6, false, true),
            (64, 300, 64, false, true),
            (64, 6, 64, true, false),
            (64, 64, 512, true, false),
            (13, 9, 7, false, false),
            (37, 600, 11, true, true),
            // One-vector tiles of twelve columns, with remainders of 11, 6 and 1 columns.
            (8, 64, 71, false, true),
            (7, 20, 18, true, false),
            (6, 64, 13, false, false),
            // Transposed A copied in 8 × 8 blocks.
            (16, 24, 9, true, false),
            (64, 64, 64, true, true),
            // Over six terms: two 16-row strips, then an 8-row tile.
            (40, 6, 13, false, false),
            (40, 6, 13, true, true),
        ];
        for (m, k, n, ta, tb) in cases {
            let a = random(&mut rng, m * k);
            let b = random(&mut rng, k * n);
            let a_view: MatrixView<'_, f32, Dyn, Dyn, Dyn, Dyn> = if ta {
                MatrixView::from_slice_with_strides_generic(&a, Dyn(m), Dyn(k), Dyn(k), Dyn(1))
            } else {
                MatrixView::from_slice_with_strides_generic(&a, Dyn(m), Dyn(k), Dyn(1), Dyn(m))
            };
            let b_view: MatrixView<'_, f32, Dyn, Dyn, Dyn, Dyn> = if tb {
                MatrixView::from_slice_with_strides_generic(&b, Dyn(k), Dyn(n), Dyn(n), Dyn(1))
            } else {
                MatrixView::from_slice_with_strides_generic(&b, Dyn(k), Dyn(n), Dyn(1), Dyn(k))
            };
            for beta in [0.0f32, 1.0] {
                let c0 = random(&mut rng, m * n);
                let mut want = DMatrix::from_column_slice(m, n, &c0);
                want.gemm(1.0, &a_view, &b_view, beta);
                let mut got = c0.clone();
                gemm(
                    &mut DMatrixViewMut::from_slice(&mut got, m, n),
                    &a_view,
                    &b_view,
                    beta,
                );
                let diff = got
                    .iter()
                    .zip(want.as_slice())
                    .filter(|(x, y)| x.to_bits() != y.to_bits())
                    .count();
                assert_eq!(diff, 0, "{m}×{k}·{k}×{n} (ta {ta}, tb {tb}, β {beta})");
            }
        }
    }

    /// Shapes with a dimension ≤ 5 (a minibatch of 1 to 5 samples, the one-row value head):
    /// nalgebra's bits where its own small path is sound (A's columns contiguous), and with a
    /// transposed A (strided columns, which nalgebra's small path read past their end) the bits
    /// nalgebra gives for the same A stored contiguously; β 0, 1 and another.
    #[test]
    fn small_shapes_give_nalgebras_bits_and_a_transposed_a_is_read_in_bounds() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for (m, k, n) in [
            (64, 64, 4),
            (64, 64, 1),
            (64, 6, 5),
            (6, 64, 3),
            (1, 64, 2),
            (5, 5, 5),
            (64, 0, 3),
        ] {
            let a = random(&mut rng, m * k);
            let b = random(&mut rng, k * n);
            let b_view =
                MatrixView::from_slice_with_strides_generic(&b, Dyn(k), Dyn(n), Dyn(1), Dyn(k));
            // A stored transposed (row-major): its columns are k apart in memory.
            let at: Vec<f32> = (0..m * k).map(|x| a[(x % k) * m + x / k]).collect();
            let a_strided =
                MatrixView::from_slice_with_strides_generic(&at, Dyn(m), Dyn(k), Dyn(k), Dyn(1));
            let a_plain =
                MatrixView::from_slice_with_strides_generic(&a, Dyn(m), Dyn(k), Dyn(1), Dyn(m));
            assert_eq!(a_strided, a_plain, "the same matrix, stored two ways");
            for beta in [0.0f32, 1.0, 0.5] {
                let c0 = random(&mut rng, m * n);
                let mut want = DMatrix::from_column_slice(m, n, &c0);
                want.gemm(1.0, &a_plain, &b_view, beta);
                for (a_view, how) in [(&a_plain, "contiguous"), (&a_strided, "transposed")] {
                    let mut got = c0.clone();
                    gemm(
                        &mut DMatrixViewMut::from_slice(&mut got, m, n),
                        a_view,
                        &b_view,
                        beta,
                    );
                    let same = got
                        .iter()
                        .zip(want.as_slice())
                        .all(|(x, y)| x.to_bits() == y.to_bits());
                    assert!(same, "{m}×{k}·{k}×{n}, A {how}, β {beta}");
                }
            }
        }
    }

    /// The fused steps give the bits of the separate passes they replace (the forward's bias
    /// and tanh; the backward's tanh gradient and bias gradient), masked rows included.
    #[test]
    fn fused_steps_give_the_separate_passes_bits() {
        use crate::activation::tanh_f32;
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for (m, k, n, a_t) in [
            (64, 6, 64, false),
            (64, 64, 512, false),
            (6, 64, 64, false),
            (13, 64, 7, false),
            (64, 6, 64, true),
            (64, 64, 64, true),
            (21, 33, 9, true),
            // Over six terms: 16-row strips and a 9-row tile.
            (41, 6, 70, false),
        ] {
            let a: Vec<f32> = random(&mut rng, m * k).iter().map(|x| 3.0 * x).collect();
            let b = random(&mut rng, k * n);
            let bias = random(&mut rng, m);
            let h = random(&mut rng, m * n);
            let a_view: MatrixView<'_, f32, Dyn, Dyn, Dyn, Dyn> = if a_t {
                MatrixView::from_slice_with_strides_generic(&a, Dyn(m), Dyn(k), Dyn(k), Dyn(1))
            } else {
                MatrixView::from_slice_with_strides_generic(&a, Dyn(m), Dyn(k), Dyn(1), Dyn(m))
            };
            let b_view = DMatrixView::from_slice(&b, k, n);
            let same =
                |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits());
            for tanh in [false, true] {
                // Separate: C = b, C += A·B, then tanh.
                let mut want = DMatrix::from_fn(m, n, |i, _| bias[i]);
                want.gemm(1.0, &a_view, &b_view, 1.0);
                if tanh {
                    want.iter_mut().for_each(|x| *x = tanh_f32(*x));
                }
                let mut got = DMatrix::from_element(m, n, f32::NAN);
                let fused = Fused {
                    bias: Some(&bias),
                    tanh,
                    ..Fused::default()
                };
                assert!(gemm_fused(&mut got, &a_view, &b_view, fused), "{m}×{k}×{n}");
                assert!(
                    same(got.as_slice(), want.as_slice()),
                    "bias, tanh {tanh}: {m}×{k}×{n}"
                );
            }
            // Separate: C = A·B, C ⊙= 1 − h², sums over columns.
            let mut want = DMatrix::from_element(m, n, 0.0f32);
            want.gemm(1.0, &a_view, &b_view, 0.0);
            for (x, &hv) in want.iter_mut().zip(&h) {
                *x *= 1.0 - hv * hv;
            }
            let mut want_sums = vec![0.0f32; m];
            for col in want.as_slice().chunks_exact(m) {
                for (s, &x) in want_sums.iter_mut().zip(col) {
                    *s += x;
                }
            }
            // In place: C holds h on entry.
            let mut got = DMatrix::from_column_slice(m, n, &h);
            let mut sums = vec![f32::NAN; m];
            let fused = Fused {
                tanh_grad_in_place: true,
                column_sums: Some(&mut sums),
                ..Fused::default()
            };
            assert!(gemm_fused(&mut got, &a_view, &b_view, fused));
            assert!(
                same(got.as_slice(), want.as_slice()),
                "tanh grad: {m}×{k}×{n}"
            );
            assert!(same(&sums, &want_sums), "column sums: {m}×{k}×{n}");
        }
        // Not taken: k past one block, a bias of the wrong length, or the kernel off.
        let (a, b) = (random(&mut rng, 64 * 300), random(&mut rng, 300 * 8));
        let (av, bv) = (
            DMatrixView::from_slice(&a, 64, 300),
            DMatrixView::from_slice(&b, 300, 8),
        );
        let mut c = DMatrix::from_element(64, 8, 7.0f32);
        assert!(!gemm_fused(&mut c, &av, &bv, Fused::default()));
        let short = [0.0f32; 3];
        let (a, b) = (random(&mut rng, 64 * 64), random(&mut rng, 64 * 8));
        let (av, bv) = (
            DMatrixView::from_slice(&a, 64, 64),
            DMatrixView::from_slice(&b, 64, 8),
        );
        let fused = Fused {
            bias: Some(&short),
            ..Fused::default()
        };
        assert!(!gemm_fused(&mut c, &av, &bv, fused));
        assert!(
            c.iter().all(|&x| x == 7.0),
            "a refused call touches nothing"
        );
    }

    #[test]
    fn f64_and_other_betas_are_nalgebras() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let a: Vec<f64> = (0..64 * 64).map(|_| rng.random_range(-1.0..1.0)).collect();
        let b: Vec<f64> = (0..64 * 64).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (av, bv) = (
            DMatrixView::from_slice(&a, 64, 64),
            DMatrixView::from_slice(&b, 64, 64),
        );
        let mut want = DMatrix::<f64>::zeros(64, 64);
        want.gemm(1.0, &av, &bv, 0.0);
        let mut got = DMatrix::<f64>::zeros(64, 64);
        gemm(&mut got, &av, &bv, 0.0);
        assert_eq!(got, want);
        // β = 0.5 is not a β the kernel takes: nalgebra's result.
        let (a32, b32): (Vec<f32>, Vec<f32>) = (
            a.iter().map(|&x| x as f32).collect(),
            b.iter().map(|&x| x as f32).collect(),
        );
        let (av, bv) = (
            DMatrixView::from_slice(&a32, 64, 64),
            DMatrixView::from_slice(&b32, 64, 64),
        );
        let mut want = DMatrix::<f32>::from_element(64, 64, 0.25);
        want.gemm(1.0, &av, &bv, 0.5);
        let mut got = DMatrix::<f32>::from_element(64, 64, 0.25);
        gemm(&mut got, &av, &bv, 0.5);
        assert_eq!(got, want);
    }
}
