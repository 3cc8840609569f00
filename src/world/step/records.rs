//! The AVX2 copy's pass 3 records: what a pair adds to its two grains, transposed from the
//! lanes of pass 2b into one four-f64 record per lane and grain (pass 2c, [`window_records`]),
//! and the block's grains' force, torque and ΣF_N held as such records while its pairs are
//! added ([`Records`]), so that pass 3 adds a pair to a grain with one vector addition (two in
//! 3D) instead of seven scalar ones (four in 2D).

use super::kernel::{BlockTask, WINDOW};
use super::lanes::Lanes;
use crate::math::Dim;

/// Four f64, aligned to 32 bytes so that a record is one aligned vector load or store.
#[derive(Clone, Copy, Default)]
#[repr(C, align(32))]
pub(super) struct Rec(pub(super) [f64; 4]);

/// The AVX2 copy's pass 2c: each of the first `nt` lanes' results that pass 3 adds to the
/// grains, transposed from the rows of pass 2b into one record per lane and grain
/// ([`Lanes::rec`]), so that pass 3 adds a grain's force and ΣF_N (and in 2D its torque) with
/// one vector addition. −F is F with its sign bit flipped, and a − b = a + (−b) exactly: the
/// same bits as subtracting.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(super) unsafe fn window_records<D: Dim>(nt: usize, lanes: &mut Lanes) {
    use std::arch::x86_64::*;
    let nv = ((nt + 3) & !3).min(WINDOW);
    // SAFETY: AVX2 (the caller's); every load and store of four lanes at l ends at
    // l + 4 ≤ nv ≤ WINDOW.
    unsafe {
        let ld = |r: &[f64; WINDOW], l: usize| _mm256_loadu_pd(r.as_ptr().add(l));
        let neg = |v: __m256d| _mm256_xor_pd(v, _mm256_set1_pd(-0.0));
        for l in (0..nv).step_by(4) {
            let (fx, fy, fp) = (
                ld(&lanes.force[0], l),
                ld(&lanes.force[1], l),
                ld(&lanes.fpos, l),
            );
            let (ri, rj) = if D::DIM == 2 {
                (
                    [fx, fy, fp, ld(&lanes.ti[0], l)],
                    [neg(fx), neg(fy), fp, ld(&lanes.tj[0], l)],
                )
            } else {
                let fz = ld(&lanes.force[2], l);
                let z = _mm256_setzero_pd();
                let t = |rows: &[[f64; WINDOW]; 3]| {
                    [ld(&rows[0], l), ld(&rows[1], l), ld(&rows[2], l), z]
                };
                store_records(&mut lanes.rec[2], l, t(&lanes.ti));
                store_records(&mut lanes.rec[3], l, t(&lanes.tj));
                ([fx, fy, fz, fp], [neg(fx), neg(fy), neg(fz), fp])
            };
            store_records(&mut lanes.rec[0], l, ri);
            store_records(&mut lanes.rec[1], l, rj);
        }
    }
}

/// Four rows of four lanes each, transposed into the records of lanes l..l + 4: record l + t
/// holds lane t of each row, in row order.
///
/// # Safety
/// AVX2, and l + 4 ≤ WINDOW.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn store_records(
    out: &mut [Rec; WINDOW],
    l: usize,
    [a, b, c, d]: [std::arch::x86_64::__m256d; 4],
) {
    use std::arch::x86_64::*;
    // SAFETY: the caller's.
    unsafe {
        let (ab0, ab1) = (_mm256_unpacklo_pd(a, b), _mm256_unpackhi_pd(a, b));
        let (cd0, cd1) = (_mm256_unpacklo_pd(c, d), _mm256_unpackhi_pd(c, d));
        let p = out.as_mut_ptr().add(l).cast::<f64>();
        _mm256_storeu_pd(p, _mm256_permute2f128_pd::<0x20>(ab0, cd0));
        _mm256_storeu_pd(p.add(4), _mm256_permute2f128_pd::<0x20>(ab1, cd1));
        _mm256_storeu_pd(p.add(8), _mm256_permute2f128_pd::<0x31>(ab0, cd0));
        _mm256_storeu_pd(p.add(12), _mm256_permute2f128_pd::<0x31>(ab1, cd1));
    }
}

thread_local! {
    /// The buffer of [`Records`], one per thread, grown to the largest block.
    pub(super) static RECORDS: std::cell::RefCell<Vec<Rec>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// A block's grains' force, torque and ΣF_N as four-f64 records, for the AVX2 copy's pass 3,
/// which adds a pair's contribution to a grain with one vector addition (two in 3D) instead
/// of seven scalar ones (four in 2D): in 3D (F, ΣF_N) and (torque, 0), two records a grain, in
/// 2D (F, ΣF_N, torque), one. Loaded from the block's arrays before its pairs and stored back
/// after them (before the walls), with each component's additions in the same order: the same
/// bits.
pub(super) struct Records<'b> {
    pub(super) rec: &'b mut [Rec],
}

impl<'b> Records<'b> {
    /// Records per grain.
    pub(super) const fn per<D: Dim>() -> usize {
        if D::DIM == 2 { 1 } else { 2 }
    }

    /// The block's grains' force, torque and ΣF_N as records, in a buffer grown to fit.
    ///
    /// # Safety
    /// The CPU must have AVX2 (only the AVX2 copy calls it; it is inlined there).
    #[inline(always)]
    pub(super) unsafe fn load<D: Dim>(buf: &'b mut Vec<Rec>, task: &BlockTask<'_, D>) -> Self {
        let (nb, per) = (task.f.len(), Self::per::<D>());
        if buf.len() < per * nb {
            buf.resize(per * nb, Rec::default());
        }
        let rec = &mut buf[..per * nb];
        // In 3D, four f64 loaded whole where they lie in a row (see `load_wide`); the rest one
        // grain at a time.
        let done = {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: AVX2 (the caller's); `rec` was just sized to the block's grains.
            unsafe {
                load_wide::<D>(rec, task)
            }
            #[cfg(not(target_arch = "x86_64"))]
            0
        };
        // (The rest sliced off rather than skipped: `skip` on the zip loses its fast path.)
        let grains = (task.f[done..].iter())
            .zip(task.t[done..].iter())
            .zip(task.s[done..].iter());
        for (r, ((&f, &t), &s)) in rec[per * done..].chunks_exact_mut(per).zip(grains) {
            let (f, t) = (D::to_xyz(f), D::ang_to_xyz(t));
            if D::DIM == 2 {
                r[0] = Rec([f[0], f[1], s, t[2]]);
            } else {
                r[0] = Rec([f[0], f[1], f[2], s]);
                r[1] = Rec([t[0], t[1], t[2], 0.0]);
            }
        }
        Self { rec }
    }

    /// The records back into the block's grains' force, torque and ΣF_N.
    ///
    /// # Safety
    /// The CPU must have AVX2 (only the AVX2 copy calls it; it is inlined there).
    #[inline(always)]
    pub(super) unsafe fn store<D: Dim>(&self, task: &mut BlockTask<'_, D>) {
        let done = {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: AVX2 (the caller's); `rec` holds the block's grains' records (`load`).
            unsafe {
                store_wide::<D>(self.rec, task)
            }
            #[cfg(not(target_arch = "x86_64"))]
            0
        };
        let per = Self::per::<D>();
        let grains = (task.f[done..].iter_mut())
            .zip(task.t[done..].iter_mut())
            .zip(task.s[done..].iter_mut());
        for (r, ((f, t), s)) in self.rec[per * done..].chunks_exact(per).zip(grains) {
            if D::DIM == 2 {
                let a = r[0].0;
                (*f, *s, *t) = (
                    D::from_xyz([a[0], a[1], 0.0]),
                    a[2],
                    D::ang_from_xyz([0.0, 0.0, a[3]]),
                );
            } else {
                let (a, b) = (r[0].0, r[1].0);
                (*f, *s, *t) = (
                    D::from_xyz([a[0], a[1], a[2]]),
                    a[3],
                    D::ang_from_xyz([b[0], b[1], b[2]]),
                );
            }
        }
    }
}

/// How many of the block's grains [`load_wide`] and [`store_wide`] move: all but the last in 3D,
/// none in 2D. (Forces and torques are then read as arrays of f64, three to a grain.)
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn wide_grains<D: Dim>(records: usize, task: &BlockTask<'_, D>) -> usize {
    if D::DIM != 3 {
        return 0;
    }
    const { assert!(std::mem::size_of::<D::Vector>() == 8 * D::DIM) };
    let nb = task.f.len();
    assert!(std::mem::size_of::<D::Angular>() == 24);
    // The raw reads and writes of `load_wide` and `store_wide` rest on these lengths (once a
    // block: no cost to speak of).
    assert!(
        records == 2 * nb && task.t.len() == nb && task.s.len() == nb,
        "block arrays of unequal lengths (a bug: please report it)"
    );
    nb.saturating_sub(1)
}

/// [`Records::load`] with AVX2, in 3D, for all the block's grains but the last: a force and a
/// torque are three f64 each, loaded as four with the next grain's first, which ΣF_N or a zero
/// then replaces. Returns how many grains it did, the first ones (none in 2D, whose scalar
/// loop compiles as well). Moves only: the same bits.
///
/// # Safety
/// AVX2, and `rec` holds [`Records::per`] records for each of the block's grains.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn load_wide<D: Dim>(rec: &mut [Rec], task: &BlockTask<'_, D>) -> usize {
    use std::arch::x86_64::*;
    let wide = wide_grains(rec.len(), task);
    let (f, t, s) = (
        task.f.as_ptr().cast::<f64>(),
        task.t.as_ptr().cast::<f64>(),
        task.s.as_ptr(),
    );
    let out = rec.as_mut_ptr().cast::<f64>();
    // SAFETY: the caller's: grain g's four f64 end at 3g + 4 ≤ 3nb as g < nb − 1; its records
    // are at f64 8g and 8g + 4 of `rec`, 32-byte aligned.
    unsafe {
        for g in 0..wide {
            let fv = _mm256_loadu_pd(f.add(3 * g));
            let r0 = _mm256_blend_pd::<0b1000>(fv, _mm256_broadcast_sd(&*s.add(g)));
            let tv = _mm256_loadu_pd(t.add(3 * g));
            let r1 = _mm256_blend_pd::<0b1000>(tv, _mm256_setzero_pd());
            _mm256_store_pd(out.add(8 * g), r0);
            _mm256_store_pd(out.add(8 * g + 4), r1);
        }
    }
    wide
}

/// [`Records::store`] with AVX2, for the grains [`load_wide`] did: a grain's force and torque
/// are stored as four f64, the fourth landing on the next grain's first component, which that
/// grain's own store, coming next, overwrites (the last grain is left to the caller). Returns
/// how many grains it did. Moves only: the same bits.
///
/// # Safety
/// AVX2, and `rec` holds [`Records::per`] records for each of the block's grains.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn store_wide<D: Dim>(rec: &[Rec], task: &mut BlockTask<'_, D>) -> usize {
    use std::arch::x86_64::*;
    let wide = wide_grains(rec.len(), task);
    let (f, t, s) = (
        task.f.as_mut_ptr().cast::<f64>(),
        task.t.as_mut_ptr().cast::<f64>(),
        task.s.as_mut_ptr(),
    );
    let inp = rec.as_ptr().cast::<f64>();
    // SAFETY: the caller's: grain g's four f64 end at 3g + 4 ≤ 3nb as g < nb − 1; its records
    // are at f64 8g and 8g + 4 of `rec`, 32-byte aligned.
    unsafe {
        for g in 0..wide {
            let (r0, r1) = (
                _mm256_load_pd(inp.add(8 * g)),
                _mm256_load_pd(inp.add(8 * g + 4)),
            );
            _mm256_storeu_pd(f.add(3 * g), r0);
            _mm_storeh_pd(s.add(g), _mm256_extractf128_pd::<1>(r0));
            _mm256_storeu_pd(t.add(3 * g), r1);
        }
    }
    wide
}

/// Add a lane's record to record `r` of the block's grains.
///
/// # Safety
/// `r` must be below the records' length (a grain of the block: i − base, or j − base for
/// j < end, times the records per grain, plus at most one).
#[inline(always)]
// An index loop over the four lanes: the form that compiles to one vector addition (an
// iterator over the pair of arrays did not).
#[allow(clippy::needless_range_loop)]
pub(super) unsafe fn add_record(acc: &mut Records<'_>, r: usize, v: &Rec) {
    debug_assert!(r < acc.rec.len());
    // SAFETY: the caller's.
    let a = unsafe { &mut acc.rec.get_unchecked_mut(r).0 };
    for c in 0..4 {
        a[c] += v.0[c];
    }
}
