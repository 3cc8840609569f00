//! Window pass 1 of the pair kernel: which of a window's pairs may touch. The baseline copy
//! tests one pair at a time ([`near_pairs`]); the AVX2 copy tests four pairs per instruction
//! ([`near_quads`], x86-64 only), with the same operations on the same numbers, so it lists the
//! same pairs with the same lanes, bit for bit.

use super::kernel::{BlockTask, Shared, WINDOW};
use super::lanes::{Lanes, set_lane};
use crate::math::{Dim, VectorOps};
use crate::physics::{ContactStyle, LawConsts};

/// The squared distance below which a pair may touch, as a factor of (Rᵢ + Rⱼ)²: a margin
/// above rounding, so that every pair with a positive overlap is listed (the exact test,
/// δ > 0, comes in pass 3).
pub(super) const NEAR_MARGIN: f64 = 1.0 + 1e-9;

/// Pass 1 over the window's pairs `k0 + q` for `q` in `qs`, one at a time, after `nt` listed
/// pairs; returns the new count. Each listed pair's index goes to `near` and its centre offset
/// x_j − x_i, radii and old spring to its lane. Clears every pair's spring and normal force
/// (a pair apart has none; pass 3 writes them for the pairs that touch).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn near_pairs<D: Dim>(
    sh: &Shared<'_, D>,
    p0: usize,
    k0: usize,
    qs: std::ops::Range<usize>,
    mut nt: usize,
    near: &mut [usize; WINDOW],
    lanes: &mut Lanes,
    task: &mut BlockTask<'_, D>,
) -> usize {
    let (pi, pj, view) = (sh.pi, sh.pj, &sh.view);
    let (ft_b, fn_b) = (&mut *task.ft, &mut *task.fn_);
    debug_assert!(qs.end <= WINDOW && k0 + qs.end <= ft_b.len() && ft_b.len() == fn_b.len());
    for q in qs {
        let k = k0 + q;
        let p = p0 + k;
        // SAFETY: pair indices are valid slots (check_pair_indices after every build);
        // p < pi.len() as k < np (the caller's window lies in the block).
        let (dx, ri, rj) = unsafe {
            let (i, j) = (*pi.get_unchecked(p) as usize, *pj.get_unchecked(p) as usize);
            let dx: D::Vector = *view.pos.get_unchecked(j) - *view.pos.get_unchecked(i);
            (
                dx,
                *view.radius.get_unchecked(i),
                *view.radius.get_unchecked(j),
            )
        };
        let rs = ri + rj;
        let close = dx.length_squared() < rs * rs * NEAR_MARGIN;
        // Written to lane nt, which the next pair overwrites unless this one is close
        // (nt ≤ q < WINDOW).
        let l = nt % WINDOW;
        near[l] = k;
        set_lane::<D>(&mut lanes.dx, l, dx);
        set_lane::<D>(&mut lanes.ft, l, ft_b[k]);
        lanes.ri[l] = ri;
        lanes.rj[l] = rj;
        nt += close as usize;
        ft_b[k] = D::Vector::ZERO;
        fn_b[k] = f64::NAN;
    }
    nt
}

/// Pass 1 over the window's pairs `k0..k0 + m`, four at a time with AVX2 (the grains'
/// positions and radii loaded four into a vector, the distance test in lanes, the listed pairs
/// packed to the front by a permutation and stored four lanes at once), the last `m % 4` with
/// [`near_pairs`]. The same subtractions, products and comparison per pair as [`near_pairs`]:
/// the same pairs listed, the same lanes. (Loads, not the AVX2 gather instruction: on the Zen 3
/// machine of the benchmarks a gather of four f64 is slower than four loads.)
///
/// # Safety
/// The CPU must have AVX2, and `k0 + m` must not exceed the block's pair count.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
#[allow(clippy::too_many_arguments)]
// The axis loop indexes the offsets and the lanes' rows by the same axis.
#[allow(clippy::needless_range_loop)]
pub(super) unsafe fn near_quads<D: Dim>(
    sh: &Shared<'_, D>,
    p0: usize,
    k0: usize,
    m: usize,
    near: &mut [usize; WINDOW],
    lanes: &mut Lanes,
    task: &mut BlockTask<'_, D>,
) -> usize {
    use std::arch::x86_64::*;
    // Positions and springs are read as arrays of f64: DIM components each, no padding.
    const { assert!(std::mem::size_of::<D::Vector>() == 8 * D::DIM) };
    const { assert!(std::mem::align_of::<D::Vector>() == 8) };
    let (pi, pj, view) = (sh.pi, sh.pj, &sh.view);
    let pos = view.pos.as_ptr().cast::<f64>();
    let rad = view.radius.as_ptr();
    let quads = m / 4;
    let mut nt = 0;
    // SAFETY: the caller guarantees AVX2 and k0 + m ≤ np. Pair indices are valid grain slots
    // (check_pair_indices), so every load reads inside `pos` or `radius`; pair
    // p0 + k0 + q + 3 < pi.len() for q < 4 × quads ≤ m, and the springs and normal forces of
    // pairs k0 + q .. k0 + q + 4 lie in the block's arrays. Each store of four lanes at nt ≤ q
    // ends at nt + 4 ≤ q + 4 ≤ m ≤ WINDOW.
    unsafe {
        let ft = task.ft.as_mut_ptr().cast::<f64>();
        let fnp = task.fn_.as_mut_ptr();
        let margin = _mm256_set1_pd(NEAR_MARGIN);
        for g in 0..quads {
            let q = 4 * g;
            let k = k0 + q;
            let p = p0 + k;
            let ix = [0, 1, 2, 3].map(|t| *pi.get_unchecked(p + t) as usize);
            let jx = [0, 1, 2, 3].map(|t| *pj.get_unchecked(p + t) as usize);
            let ri = load4(rad, ix, 1, 0);
            let rj = load4(rad, jx, 1, 0);
            let mut dx = [_mm256_setzero_pd(); 3];
            for (a, d) in dx.iter_mut().enumerate().take(D::DIM) {
                let xi = load4(pos, ix, D::DIM, a);
                let xj = load4(pos, jx, D::DIM, a);
                *d = _mm256_sub_pd(xj, xi);
            }
            // |dx|² summed x, y, z in that order, as `length_squared` does.
            let mut d2 = _mm256_mul_pd(dx[0], dx[0]);
            for d in dx.iter().take(D::DIM).skip(1) {
                d2 = _mm256_add_pd(d2, _mm256_mul_pd(*d, *d));
            }
            let rs = _mm256_add_pd(ri, rj);
            let lim = _mm256_mul_pd(_mm256_mul_pd(rs, rs), margin);
            // Ordered less-than: false for NaN, as `<` is.
            let mask = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(d2, lim)) as usize;
            let perm = _mm256_loadu_si256(PACK[mask].as_ptr().cast());
            let pack =
                |v: __m256d| _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(v), perm));
            let at = nt % WINDOW;
            for a in 0..D::DIM {
                _mm256_storeu_pd(lanes.dx[a].as_mut_ptr().add(at), pack(dx[a]));
                let fa = load4(ft.add(k * D::DIM + a), [0, 1, 2, 3], D::DIM, 0);
                _mm256_storeu_pd(lanes.ft[a].as_mut_ptr().add(at), pack(fa));
            }
            _mm256_storeu_pd(lanes.ri.as_mut_ptr().add(at), pack(ri));
            _mm256_storeu_pd(lanes.rj.as_mut_ptr().add(at), pack(rj));
            let ks = _mm256_setr_epi64x(k as i64, k as i64 + 1, k as i64 + 2, k as i64 + 3);
            let ks = _mm256_castpd_si256(pack(_mm256_castsi256_pd(ks)));
            _mm256_storeu_si256(near.as_mut_ptr().add(at).cast(), ks);
            nt += mask.count_ones() as usize;
            // The four pairs' springs and normal forces cleared.
            for a in 0..D::DIM {
                _mm256_storeu_pd(ft.add(k * D::DIM + 4 * a), _mm256_setzero_pd());
            }
            _mm256_storeu_pd(fnp.add(k), _mm256_set1_pd(f64::NAN));
        }
    }
    near_pairs(sh, p0, k0, 4 * quads..m, nt, near, lanes, task)
}

/// Pass 2's gathers in the AVX2 copy, four lanes per vector, for the first `nt` lanes rounded
/// up to whole groups of four (the lanes past `nt` hold indices of earlier pairs of the block,
/// as [`near_quads`] leaves them, or zeros: valid, loaded and never read): each pair's grains
/// (kept for pass 3), their masses when a dashpot needs them, the contact radius of the last
/// step when the law keeps it, and the grains' velocities and angular velocities. Loads only:
/// the values the one-lane-at-a-time gathers of `window_geometry` copy.
///
/// # Safety
/// The CPU must have AVX2, and `near` must hold pair indices of the block in all its entries.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(super) unsafe fn gather_quads<S: ContactStyle, D: Dim>(
    c: &LawConsts<S>,
    sh: &Shared<'_, D>,
    p0: usize,
    near: &[usize; WINDOW],
    nt: usize,
    lanes: &mut Lanes,
    task: &BlockTask<'_, D>,
) {
    use std::arch::x86_64::*;
    const { assert!(std::mem::size_of::<D::Vector>() == 8 * D::DIM) };
    // An angular vector is one f64 (2D, its z) or three (3D), in the rows `set_ang_lane` uses.
    let ws = std::mem::size_of::<D::Angular>() / 8;
    const { assert!(std::mem::align_of::<D::Angular>() == 8) };
    let view = &sh.view;
    let nv = ((nt + 3) & !3).min(WINDOW);
    // SAFETY: the caller guarantees AVX2 and valid `near` entries, so p0 + k indexes the pair
    // list, its grains are valid slots and k < np indexes `pa`; every four-lane store ends at
    // nv ≤ WINDOW.
    unsafe {
        let (vel, omega) = (
            view.vel.as_ptr().cast::<f64>(),
            view.omega.as_ptr().cast::<f64>(),
        );
        for l in (0..nv).step_by(4) {
            let ks = [0, 1, 2, 3].map(|t| *near.get_unchecked(l + t));
            let gi = ks.map(|k| *sh.pi.get_unchecked(p0 + k));
            let gj = ks.map(|k| *sh.pj.get_unchecked(p0 + k));
            lanes.gi[l..l + 4].copy_from_slice(&gi);
            lanes.gj[l..l + 4].copy_from_slice(&gj);
            let (ix, jx) = (gi.map(|i| i as usize), gj.map(|j| j as usize));
            if c.needs_mass {
                let mass = view.mass.as_ptr();
                _mm256_storeu_pd(lanes.mi.as_mut_ptr().add(l), load4(mass, ix, 1, 0));
                _mm256_storeu_pd(lanes.mj.as_mut_ptr().add(l), load4(mass, jx, 1, 0));
            }
            if S::KEEPS_CONTACT_RADIUS {
                let a = load4(task.pa.as_ptr(), ks, 1, 0);
                _mm256_storeu_pd(lanes.a_old.as_mut_ptr().add(l), a);
            }
            for a in 0..D::DIM {
                _mm256_storeu_pd(lanes.vi[a].as_mut_ptr().add(l), load4(vel, ix, D::DIM, a));
                _mm256_storeu_pd(lanes.vj[a].as_mut_ptr().add(l), load4(vel, jx, D::DIM, a));
            }
            for r in 0..ws {
                _mm256_storeu_pd(lanes.wi[r].as_mut_ptr().add(l), load4(omega, ix, ws, r));
                _mm256_storeu_pd(lanes.wj[r].as_mut_ptr().add(l), load4(omega, jx, ws, r));
            }
        }
    }
}

/// For each 4-bit mask of listed lanes, the 32-bit lane indices of
/// `_mm256_permutevar8x32_ps` that move those f64 (or 64-bit index) lanes, in order, to the
/// front.
#[cfg(target_arch = "x86_64")]
static PACK: [[i32; 8]; 16] = pack_table();

#[cfg(target_arch = "x86_64")]
const fn pack_table() -> [[i32; 8]; 16] {
    // The lanes past the listed ones repeat lane 0 whole (indices 0, 1), so that every f64
    // and every pair index stored there is one of the four pairs' own.
    let mut t = [[0, 1, 0, 1, 0, 1, 0, 1]; 16];
    let mut mask = 0;
    while mask < 16 {
        let (mut out, mut lane): (usize, i32) = (0, 0);
        while lane < 4 {
            if mask & (1 << lane) != 0 {
                t[mask][2 * out] = 2 * lane;
                t[mask][2 * out + 1] = 2 * lane + 1;
                out += 1;
            }
            lane += 1;
        }
        mask += 1;
    }
    t
}

/// Four f64 into one vector, lane t from `base[x[t] × stride + a]` (four scalar loads: on the
/// Zen 3 machine of the benchmarks the hardware gather is slower).
///
/// # Safety
/// AVX2 (the callers are inlined into the AVX2 copy), and each of the four reads in bounds.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn load4(
    base: *const f64,
    x: [usize; 4],
    stride: usize,
    a: usize,
) -> std::arch::x86_64::__m256d {
    // SAFETY: the caller's.
    unsafe {
        std::arch::x86_64::_mm256_setr_pd(
            *base.add(x[0] * stride + a),
            *base.add(x[1] * stride + a),
            *base.add(x[2] * stride + a),
            *base.add(x[3] * stride + a),
        )
    }
}
