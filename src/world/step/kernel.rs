//! The contact kernel of stage 3, generic over the law's [`ContactStyle`] (monomorphised, so
//! the loop carries no branch on the law): one block's grain–grain contacts, in windows of
//! [`WINDOW`] pairs (its grain–wall contacts follow, in `wall_contacts.rs`).
//!
//! Pairs go in windows of [`WINDOW`], in three passes, none with a branch that depends on the
//! data until the forces:
//! 1. [`near_pairs`] (`near.rs`; four pairs at a time in the AVX2 copy): which pairs may
//!    touch (d² < (Rᵢ+Rⱼ)², a margin above rounding): their indices and springs are kept in a
//!    short list; every pair's spring and normal force are cleared, as is right for those
//!    apart;
//! 2. [`window_geometry`]: for the listed pairs, the geometry, the law's stiffnesses and
//!    dashpots, and the stored spring scaled and rotated into the new tangent plane:
//!    straight-line work on [`Lanes`], a structure of arrays, with every branch a select, so
//!    the compiler runs several pairs per instruction (nearly all of a contact's square roots
//!    and divisions are here; pairs apart, 40 % of a Verlet list, cost none);
//! 3. [`window_forces`]: the forces of those that touch (δ > 0, the exact test), added to the
//!    grains in pair order, so the same additions in the same order as one pair at a time.
//!
//! Each lane runs the operations [`pair_force_a`](crate::physics::pair_force_a) runs for one
//! pair, in the same order, so the results are the same bits. On a CPU with AVX2 the kernel
//! runs as a copy compiled for it ([`block_pairs_avx2`], chosen at run time), four pairs per
//! instruction: IEEE arithmetic lane by lane, no fused multiply–add, so again the same bits.
//! That copy also tests four pairs per vector in pass 1 and packs the listed ones to the front
//! ([`near_quads`](super::near::near_quads)), gathers their grains' values four lanes per
//! vector in pass 2 ([`gather_quads`](super::near::gather_quads)), rotates the springs in pass
//! 2 and computes every listed pair's force, torques and max(F_n, 0) in lanes
//! ([`window_contacts`](super::lanes::window_contacts), pass 2b: relative velocity, dashpots,
//! Coulomb cap as a select), transposes what each pair adds to its two grains into four-f64
//! records (pass 2c, [`window_records`]), and pass 3 adds those to the block's grains, held as
//! such records while its pairs run ([`Records`]): one vector addition a grain (two in 3D)
//! where the baseline copy makes seven scalar ones (four in 2D), each component's additions in
//! the same order. Pass 2 computes every lane's
//! distance and contact radius in a loop of its own (their chain of two square roots is long;
//! in a short loop the CPU runs the window's chains at once), and restores a rotated spring's
//! magnitude after its loop, only in a window with a lane that needs it (rare: a square root
//! and a division spared per pair).
//!
//! A law that [keeps the contact radius](ContactStyle::KEEPS_CONTACT_RADIUS) (Hertz–Mindlin, for
//! its tangential rescale) reads each listed pair's radius of the last step in pass 2 and
//! overwrites it in pass 3 for the pairs that touch; for any other law that array is never
//! touched.

use super::super::Wall;
use super::lanes::{Lanes, ang_lane, lane, set_ang_lane, set_lane, window_contacts};
use super::near::near_pairs;
#[cfg(target_arch = "x86_64")]
use super::near::{gather_quads, near_quads};
#[cfg(target_arch = "x86_64")]
use super::records::window_records;
use super::records::{RECORDS, Records, add_record};
use crate::math::{Dim, VectorOps};
use crate::physics::{
    ContactStyle, LawConsts, PairCoeffs, PairInput, PairOutput, pair_coeffs, pair_force_rotated,
    rotate_spring,
};

/// Pairs per window of the grain–grain kernel.
pub(super) const WINDOW: usize = 16;

/// The grain arrays the contact kernel reads (borrowed apart from the force arrays it writes).
pub(super) struct KernelView<'a, D: Dim> {
    pub(super) pos: &'a [D::Vector],
    pub(super) vel: &'a [D::Vector],
    pub(super) omega: &'a [D::Angular],
    pub(super) radius: &'a [f64],
    pub(super) mass: &'a [f64],
}

/// What every block of stage 3 reads: the grains, the pair indices, the walls and their pairs.
pub(super) struct Shared<'a, D: Dim> {
    pub(super) view: KernelView<'a, D>,
    /// First and second grain of each pair.
    pub(super) pi: &'a [u32],
    pub(super) pj: &'a [u32],
    /// First pair of each block, plus the total.
    pub(super) block_start: &'a [u32],
    /// Grains per block.
    pub(super) bsz: usize,
    pub(super) walls: &'a [Wall],
    pub(super) wall_pairs: &'a [(u32, u32)],
    /// Gravitational acceleration (each grain's force starts from its weight).
    pub(super) grav: D::Vector,
    /// Run the AVX2 copy of the pair kernel ([`block_pairs_avx2`]; only where the CPU has it).
    pub(super) wide: bool,
}

/// One block's share of the force loop: its pairs' and wall pairs' state and its grains' sums.
pub(super) struct BlockTask<'a, D: Dim> {
    /// The block.
    pub(super) b: usize,
    /// Its pairs' tangential springs, contact radii of the last step in contact, normal
    /// forces, and forces and n × F_t for cross pairs.
    pub(super) ft: &'a mut [D::Vector],
    pub(super) pa: &'a mut [f64],
    pub(super) fn_: &'a mut [f64],
    pub(super) pf: &'a mut [D::Vector],
    pub(super) pc: &'a mut [D::Angular],
    /// Its first wall pair, and its wall pairs' tangential springs, contact radii of the last
    /// step in contact and normal forces.
    pub(super) wq0: usize,
    pub(super) wft: &'a mut [D::Vector],
    pub(super) wa: &'a mut [f64],
    pub(super) wfn: &'a mut [f64],
    /// Its grains' force, torque and ΣF_N.
    pub(super) f: &'a mut [D::Vector],
    pub(super) t: &'a mut [D::Angular],
    pub(super) s: &'a mut [f64],
}

/// Whether this CPU can run [`block_pairs_avx2`].
pub fn wide_kernel_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The block's grain–grain contacts: [`block_pairs`] compiled for AVX2.
///
/// # Safety
/// The CPU must have AVX2 ([`wide_kernel_available`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn block_pairs_avx2<S: ContactStyle, D: Dim>(
    c: &LawConsts<S>,
    sh: &Shared<'_, D>,
    task: &mut BlockTask<'_, D>,
) {
    block_pairs::<S, D, true>(c, sh, task)
}

/// The block's grain–grain contacts, window by window (see the module documentation). `WIDE`
/// (the AVX2 copy) also rotates the springs in the lanes of pass 2 and computes the forces in
/// the lanes of pass 2b, four at a time; the baseline copy, whose lanes the compiler does not
/// vectorise, rotates each touching pair's spring with [`rotate_spring`]'s branches and
/// computes its force in pass 3 (the same operations: the same bits).
#[inline(always)]
pub(super) fn block_pairs<S: ContactStyle, D: Dim, const WIDE: bool>(
    c: &LawConsts<S>,
    sh: &Shared<'_, D>,
    task: &mut BlockTask<'_, D>,
) {
    let p0 = sh.block_start[task.b] as usize;
    let np = task.ft.len();
    // Pass 3's unchecked writes rest on this: every per-pair array of the block has its length.
    assert!(
        [task.fn_.len(), task.pf.len(), task.pc.len(), task.pa.len()] == [np; 4],
        "pair state arrays of unequal lengths (a bug: please report it)"
    );
    if WIDE {
        // The block's grains' sums as four-f64 records for the AVX2 pass 3 (see `Records`),
        // in a buffer kept by the thread. (Taken out rather than borrowed in a closure: a
        // closure would not be compiled for AVX2 with the copy that calls it.)
        let mut buf = RECORDS.take();
        // SAFETY: WIDE only in the AVX2 copy (`block_pairs_avx2`).
        let mut acc = unsafe { Records::load(&mut buf, task) };
        windows::<S, D, WIDE>(c, sh, p0, np, &mut acc, task);
        // SAFETY: as for `load`.
        unsafe { acc.store(task) };
        RECORDS.set(buf);
    } else {
        windows::<S, D, WIDE>(c, sh, p0, np, &mut Records { rec: &mut [] }, task);
    }
}

/// The block's pairs, window by window: passes 1 to 3.
#[inline(always)]
fn windows<S: ContactStyle, D: Dim, const WIDE: bool>(
    c: &LawConsts<S>,
    sh: &Shared<'_, D>,
    p0: usize,
    np: usize,
    acc: &mut Records<'_>,
    task: &mut BlockTask<'_, D>,
) {
    let mut k0 = 0;
    // Filled anew by every window (only the first `nt` entries are read); set up once here,
    // so that no window pays for clearing them.
    let mut lanes = Lanes::default();
    let mut near = [0usize; WINDOW];
    while k0 < np {
        let m = WINDOW.min(np - k0);
        let nt = if WIDE {
            // SAFETY: WIDE only in the AVX2 copy (`block_pairs_avx2`); k0 + m ≤ np.
            #[cfg(target_arch = "x86_64")]
            unsafe {
                near_quads(sh, p0, k0, m, &mut near, &mut lanes, task)
            }
            // (There is no AVX2 copy elsewhere: never taken.)
            #[cfg(not(target_arch = "x86_64"))]
            near_pairs(sh, p0, k0, 0..m, 0, &mut near, &mut lanes, task)
        } else {
            near_pairs(sh, p0, k0, 0..m, 0, &mut near, &mut lanes, task)
        };
        window_geometry::<S, D, WIDE>(c, sh, p0, &near, nt, &mut lanes, task);
        if WIDE {
            window_contacts::<S, D>(c, nt, &mut lanes);
            // SAFETY: WIDE only in the AVX2 copy.
            #[cfg(target_arch = "x86_64")]
            unsafe {
                window_records::<D>(nt, &mut lanes)
            };
        }
        window_forces::<S, D, WIDE>(c, sh, &near, &lanes, nt, acc, task);
        k0 += m;
    }
}

/// Window pass 2: the geometry of the first `nt` lanes (unit normal, overlap, negative when
/// apart, and the contact radius [`ContactStyle::contact_radius`], NaN when apart and 0 for a
/// law without one), and the law's [`pair_coeffs`] and [`ContactStyle::spring_scale`] at it.
/// Straight-line code over the lanes, with no branch: the compiler vectorises it.
#[inline(always)]
// Lane and axis loops index several arrays by the same index: the form the compiler vectorises.
#[allow(clippy::needless_range_loop)]
fn window_geometry<S: ContactStyle, D: Dim, const WIDE: bool>(
    c: &LawConsts<S>,
    sh: &Shared<'_, D>,
    p0: usize,
    near: &[usize; WINDOW],
    nt: usize,
    lanes: &mut Lanes,
    task: &BlockTask<'_, D>,
) {
    let (pi, pj, view) = (sh.pi, sh.pj, &sh.view);
    #[cfg(target_arch = "x86_64")]
    if WIDE {
        // SAFETY: WIDE only in the AVX2 copy; every entry of `near` is a pair of the block
        // (pass 1 fills the lanes past the listed ones with pairs of its own, or zeros).
        unsafe { gather_quads(c, sh, p0, near, nt, lanes, task) };
    }
    let gathered = if WIDE && cfg!(target_arch = "x86_64") {
        0
    } else {
        nt
    };
    for (l, &k) in near.iter().enumerate().take(gathered) {
        let p = p0 + k;
        // SAFETY: as in `near_pairs`.
        let (i, j) = unsafe { (*pi.get_unchecked(p), *pj.get_unchecked(p)) };
        // Kept for pass 3.
        lanes.gi[l] = i;
        lanes.gj[l] = j;
        let (i, j) = (i as usize, j as usize);
        if c.needs_mass {
            // SAFETY: as in `near_pairs`.
            unsafe {
                lanes.mi[l] = *view.mass.get_unchecked(i);
                lanes.mj[l] = *view.mass.get_unchecked(j);
            }
        }
        if S::KEEPS_CONTACT_RADIUS {
            lanes.a_old[l] = task.pa[k];
        }
        if WIDE {
            // SAFETY: as in `near_pairs`.
            let (vi, vj, wi, wj) = unsafe {
                (
                    *view.vel.get_unchecked(i),
                    *view.vel.get_unchecked(j),
                    *view.omega.get_unchecked(i),
                    *view.omega.get_unchecked(j),
                )
            };
            set_lane::<D>(&mut lanes.vi, l, vi);
            set_lane::<D>(&mut lanes.vj, l, vj);
            set_ang_lane::<D>(&mut lanes.wi, l, wi);
            set_ang_lane::<D>(&mut lanes.wj, l, wj);
        }
    }
    // Wide: whole groups of four lanes (the lanes past `nt` hold earlier or zero values,
    // computed and never read), so the loop has no remainder.
    let nv = if WIDE {
        ((nt + 3) & !3).min(WINDOW)
    } else {
        nt
    };
    let mut any_rescaled = false;
    // First the distance, overlap and contact radius of every lane, in a loop of their own:
    // each lane's chain of two square roots is long, and a short loop lets the CPU run the
    // chains of all the window's lanes at once.
    for l in 0..nv {
        let mut d2 = lanes.dx[0][l] * lanes.dx[0][l];
        for a in 1..D::DIM {
            d2 += lanes.dx[a][l] * lanes.dx[a][l];
        }
        let d = d2.sqrt();
        let (ri, rj) = (lanes.ri[l], lanes.rj[l]);
        let rs = ri + rj;
        // Coincident centres have no normal: treated as apart (NaN fails `delta > 0`).
        let delta = if d > 0.0 { rs - d } else { f64::NAN };
        lanes.dist[l] = d;
        lanes.delta[l] = delta;
        lanes.a[l] = S::contact_radius(ri * rj / rs, delta);
    }
    for l in 0..nv {
        let (d, a) = (lanes.dist[l], lanes.a[l]);
        let inv = 1.0 / d;
        for ax in 0..D::DIM {
            lanes.n[ax][l] = lanes.dx[ax][l] * inv;
        }
        let mstar = if c.needs_mass {
            lanes.mi[l] * lanes.mj[l] / (lanes.mi[l] + lanes.mj[l])
        } else {
            0.0
        };
        let k = pair_coeffs(c, a, mstar, false);
        lanes.kn[l] = k.kn;
        lanes.kt[l] = k.kt;
        lanes.cn[l] = k.cn;
        lanes.ct[l] = k.ct;
        lanes.scale[l] = if S::KEEPS_CONTACT_RADIUS {
            S::spring_scale(&c.law, lanes.a_old[l], a)
        } else {
            1.0
        };
        if !WIDE {
            continue;
        }
        // The stored spring scaled and rotated into the tangent plane, as `rotate_spring`
        // does (the same products and sums, in glam's order), its branches as selects.
        let mut sp = [0.0; 3];
        for ax in 0..D::DIM {
            sp[ax] = if S::KEEPS_CONTACT_RADIUS {
                lanes.ft[ax][l] * lanes.scale[l]
            } else {
                lanes.ft[ax][l]
            };
        }
        let n = |ax: usize| lanes.n[ax][l];
        let mut along = sp[0] * n(0);
        let mut old2 = sp[0] * sp[0];
        for ax in 1..D::DIM {
            along += sp[ax] * n(ax);
            old2 += sp[ax] * sp[ax];
        }
        let mut r = [0.0; 3];
        for ax in 0..D::DIM {
            r[ax] = sp[ax] - n(ax) * along;
        }
        let new2 = old2 - along * along;
        let turned = along != 0.0;
        // Implies `turned` (along² > 0). Rare: a frame that turned by more than ~10⁻⁶ rad in
        // one step (in the benchmark packings, one touching pair in 10⁴).
        let rescaled = new2 > 0.0 && along * along > 1e-12 * old2;
        for ax in 0..D::DIM {
            lanes.ft[ax][l] = if turned { r[ax] } else { sp[ax] };
        }
        lanes.old2[l] = if rescaled { old2 } else { f64::NAN };
        any_rescaled |= rescaled;
    }
    // The magnitude restored where it is measurable, r √(|s|² / |r|²) (`rotate_spring`), after
    // the loop: its square root and division are spent only in a window that needs them.
    if WIDE && any_rescaled {
        rescale_springs::<D>(lanes, nv);
    }
}

/// Pass 2's rare step: each lane whose `old2` is set (not NaN) gets its rotated spring r (in
/// `ft`) scaled back to the stored spring's magnitude, r √(|s|² / |r|²), with `rotate_spring`'s
/// operations (|r|² summed x, y, z).
#[cold]
#[inline(never)]
fn rescale_springs<D: Dim>(lanes: &mut Lanes, nv: usize) {
    for l in 0..nv {
        let old2 = lanes.old2[l];
        if old2.is_nan() {
            continue;
        }
        let r = lane::<D>(&lanes.ft, l);
        let restore = (old2 / r.length_squared()).sqrt();
        set_lane::<D>(&mut lanes.ft, l, r * restore);
    }
}

/// Window pass 3: the forces of the first `nt` pairs of `near` that touch, added to the
/// block's grains (or kept for the gather of stage 5 when the second grain lies in a later
/// block), and their new springs, contact radii and normal forces. The AVX2 copy only adds
/// what pass 2b left in the lanes; the baseline copy computes each force here first.
#[inline(always)]
// `!(delta > 0.0)` is meant: it is true for NaN, which `delta <= 0.0` is not.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
// The lane index reads `near` and several lanes' arrays at once.
#[allow(clippy::needless_range_loop)]
fn window_forces<S: ContactStyle, D: Dim, const WIDE: bool>(
    c: &LawConsts<S>,
    sh: &Shared<'_, D>,
    near: &[usize; WINDOW],
    lanes: &Lanes,
    nt: usize,
    acc: &mut Records<'_>,
    task: &mut BlockTask<'_, D>,
) {
    let view = &sh.view;
    let base = task.b * sh.bsz;
    let end = base + task.f.len();
    let (ft_b, fn_b, pf_b, pc_b) = (&mut *task.ft, &mut *task.fn_, &mut *task.pf, &mut *task.pc);
    let pa_b = &mut *task.pa;
    let (f_b, t_b, s_b) = (&mut *task.f, &mut *task.t, &mut *task.s);
    for t in 0..nt.min(WINDOW) {
        let delta = lanes.delta[t];
        // `delta > 0` is false for NaN (coincident centres): not a contact.
        if !(delta > 0.0) {
            continue;
        }
        let (k, i, j) = (near[t], lanes.gi[t] as usize, lanes.gj[t] as usize);
        // The contact's normal force, new spring, force on i, and torques on i and j.
        let (fn_, fpos, spring, force_i, ti, tj, cross) = if WIDE {
            (
                lanes.fn_[t],
                lanes.fpos[t],
                lane::<D>(&lanes.spring, t),
                lane::<D>(&lanes.force, t),
                ang_lane::<D>(&lanes.ti, t),
                ang_lane::<D>(&lanes.tj, t),
                ang_lane::<D>(&lanes.cross, t),
            )
        } else {
            let (mut n, mut spring) = (D::Vector::ZERO, D::Vector::ZERO);
            for a in 0..D::DIM {
                D::set(&mut n, a, lanes.n[a][t]);
                D::set(&mut spring, a, lanes.ft[a][t]);
            }
            if S::KEEPS_CONTACT_RADIUS {
                spring = spring * lanes.scale[t];
            }
            spring = rotate_spring(spring, n);
            let coeffs = PairCoeffs {
                kn: lanes.kn[t],
                kt: lanes.kt[t],
                cn: lanes.cn[t],
                ct: lanes.ct[t],
            };
            // SAFETY: as in `near_pairs`.
            let out = unsafe { pair_contact::<S, D>(c, view, i, j, n, delta, coeffs, spring) };
            (
                out.fn_,
                out.fn_.max(0.0),
                out.ft_spring,
                out.force_i,
                out.cross * lanes.ri[t],
                out.cross * lanes.rj[t],
                out.cross,
            )
        };
        // SAFETY: k < np, the length of every per-pair array of the block (asserted in
        // `block_pairs`);
        // i lies in this block (block_start), so i − base < f_b.len(); j − base is used only
        // when j < end.
        unsafe {
            // This step's contact radius replaces the last step's (read in pass 2).
            if S::KEEPS_CONTACT_RADIUS {
                *pa_b.get_unchecked_mut(k) = lanes.a[t];
            }
            let li = i - base;
            if WIDE {
                let per = Records::per::<D>();
                add_record(acc, per * li, &lanes.rec[0][t]);
                if D::DIM == 3 {
                    add_record(acc, per * li + 1, &lanes.rec[2][t]);
                }
                if j < end {
                    let lj = j - base;
                    add_record(acc, per * lj, &lanes.rec[1][t]);
                    if D::DIM == 3 {
                        add_record(acc, per * lj + 1, &lanes.rec[3][t]);
                    }
                } else {
                    *pf_b.get_unchecked_mut(k) = force_i;
                    *pc_b.get_unchecked_mut(k) = cross;
                }
                *ft_b.get_unchecked_mut(k) = spring;
                *fn_b.get_unchecked_mut(k) = fn_;
                continue;
            }
            *f_b.get_unchecked_mut(li) += force_i;
            *t_b.get_unchecked_mut(li) += ti;
            *s_b.get_unchecked_mut(li) += fpos;
            if j < end {
                let lj = j - base;
                *f_b.get_unchecked_mut(lj) -= force_i;
                *t_b.get_unchecked_mut(lj) += tj;
                *s_b.get_unchecked_mut(lj) += fpos;
            } else {
                *pf_b.get_unchecked_mut(k) = force_i;
                *pc_b.get_unchecked_mut(k) = cross;
            }
            *ft_b.get_unchecked_mut(k) = spring;
            *fn_b.get_unchecked_mut(k) = fn_;
        }
    }
}

/// The force of a touching pair `(i, j)` from its geometry, its law's coefficients and its
/// spring scaled and rotated (see [`window_geometry`]).
///
/// # Safety
/// `i` and `j` must be below the length of every array of `v`. The neighbour list only holds
/// such pairs: it is built from `0..len` and remapped on removals, and `check_pair_indices`
/// asserts it after every build.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn pair_contact<S: ContactStyle, D: Dim>(
    c: &LawConsts<S>,
    v: &KernelView<'_, D>,
    i: usize,
    j: usize,
    n: D::Vector,
    delta: f64,
    coeffs: PairCoeffs,
    spring: D::Vector,
) -> PairOutput<D> {
    debug_assert!(i < v.pos.len() && j < v.pos.len());
    // SAFETY: the caller guarantees i, j are valid for all the arrays read here.
    let (ri, rj, vi, vj, wi, wj) = unsafe {
        (
            *v.radius.get_unchecked(i),
            *v.radius.get_unchecked(j),
            *v.vel.get_unchecked(i),
            *v.vel.get_unchecked(j),
            *v.omega.get_unchecked(i),
            *v.omega.get_unchecked(j),
        )
    };
    let vrel = (vj + D::ang_cross(wj, n * (-rj))) - (vi + D::ang_cross(wi, n * ri));
    let input = PairInput::<D> {
        n,
        delta,
        vrel,
        // Unused: the coefficients and the rotated spring come from `window_geometry`.
        rstar: 0.0,
        mstar: 0.0,
        ft_old: spring,
        a_old: 0.0,
        mu: c.mu,
        wall: false,
    };
    pair_force_rotated(c, &input, coeffs, spring)
}
