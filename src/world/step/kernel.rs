//! The contact kernel of stage 3, generic over the law's [`ContactStyle`] (monomorphised, so
//! the loop carries no branch on the law): one block's grain–grain contacts, in windows of
//! [`WINDOW`] pairs, and its grain–wall contacts.
//!
//! Pairs go in windows of [`WINDOW`], in three passes, none with a branch that depends on the
//! data until the forces:
//! 1. [`window_near`]: which pairs may touch (d² < (Rᵢ+Rⱼ)², a margin above rounding): their
//!    indices and springs are kept in a short list; every pair's spring and normal force are
//!    cleared, as is right for those apart;
//! 2. [`window_geometry`]: the geometry of the listed pairs (straight-line work, whose square
//!    roots and divisions overlap; pairs apart, 40 % of a Verlet list, cost none);
//! 3. [`window_forces`]: the forces of those that touch (δ > 0, the exact test), in pair
//!    order, so the same additions in the same order as one pair at a time.
//!
//! A law that [keeps the contact radius](ContactStyle::KEEPS_CONTACT_RADIUS) (Hertz–Mindlin, for
//! its tangential rescale) reads each touching pair's radius of the last step in pass 3, before
//! overwriting it with the one pass 2 computed; for any other law that array is never touched.

use super::super::Wall;
use crate::math::{Dim, VectorOps};
use crate::physics::{ContactStyle, LawConsts, PairInput, PairOutput, pair_force_a};

/// Pairs per window of the grain–grain kernel.
const WINDOW: usize = 16;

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

/// One block's contribution to a wall's force (N), stiffness (N/m) and contact count.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct WallSum {
    pub(super) force: f64,
    pub(super) stiffness: f64,
    pub(super) contacts: usize,
}

/// The block's grain–grain contacts, window by window (see the module documentation).
#[inline(always)]
pub(super) fn block_pairs<S: ContactStyle, D: Dim>(
    c: &LawConsts<S>,
    sh: &Shared<'_, D>,
    task: &mut BlockTask<'_, D>,
) {
    let p0 = sh.block_start[task.b] as usize;
    let np = task.ft.len();
    let mut k0 = 0;
    // Filled anew by every window (only the first `nt` entries are read); set up once here,
    // so that no window pays for clearing them.
    let mut geo = [(D::Vector::ZERO, 0.0f64, 0.0f64); WINDOW];
    let mut near = [0usize; WINDOW];
    let mut old_ft = [D::Vector::ZERO; WINDOW];
    while k0 < np {
        let m = WINDOW.min(np - k0);
        let nt = window_near(sh, p0, k0, m, &mut near, &mut old_ft, task);
        window_geometry::<S, D>(sh, p0, &near, nt, &mut geo);
        window_forces(c, sh, p0, &near, &geo, &old_ft, nt, task);
        k0 += m;
    }
}

/// Window pass 1: which of the block's pairs `k0..k0 + m` may touch; returns how many, whose
/// indices and old springs are the first entries of `near` and `old_ft`. Clears every pair's
/// spring and normal force.
#[inline(always)]
fn window_near<D: Dim>(
    sh: &Shared<'_, D>,
    p0: usize,
    k0: usize,
    m: usize,
    near: &mut [usize; WINDOW],
    old_ft: &mut [D::Vector; WINDOW],
    task: &mut BlockTask<'_, D>,
) -> usize {
    let (pi, pj, view) = (sh.pi, sh.pj, &sh.view);
    let (ft_b, fn_b) = (&mut *task.ft, &mut *task.fn_);
    let mut nt = 0;
    for q in 0..m {
        let k = k0 + q;
        let p = p0 + k;
        // SAFETY: pair indices are valid slots (check_pair_indices after every build);
        // p < pi.len() as k < np.
        let close = unsafe {
            let (i, j) = (*pi.get_unchecked(p) as usize, *pj.get_unchecked(p) as usize);
            let dx: D::Vector = *view.pos.get_unchecked(j) - *view.pos.get_unchecked(i);
            let rs = *view.radius.get_unchecked(i) + *view.radius.get_unchecked(j);
            dx.length_squared() < rs * rs * (1.0 + 1e-9)
        };
        near[nt] = k;
        old_ft[nt] = ft_b[k];
        nt += close as usize;
        ft_b[k] = D::Vector::ZERO;
        fn_b[k] = f64::NAN;
    }
    nt
}

/// Window pass 2: the geometry of the first `nt` pairs of `near`.
#[inline(always)]
fn window_geometry<S: ContactStyle, D: Dim>(
    sh: &Shared<'_, D>,
    p0: usize,
    near: &[usize; WINDOW],
    nt: usize,
    geo: &mut [(D::Vector, f64, f64); WINDOW],
) {
    let (pi, pj) = (sh.pi, sh.pj);
    for (g, &k) in geo.iter_mut().zip(near).take(nt) {
        let p = p0 + k;
        // SAFETY: as in `window_near`.
        *g = unsafe {
            let (i, j) = (*pi.get_unchecked(p) as usize, *pj.get_unchecked(p) as usize);
            pair_geometry::<S, D>(&sh.view, i, j)
        };
    }
}

/// Window pass 3: the forces of the first `nt` pairs of `near` that touch, added to the
/// block's grains (or kept for the gather of stage 5 when the second grain lies in a later
/// block), and their new springs and normal forces.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
// `!(delta > 0.0)` is meant: it is true for NaN, which `delta <= 0.0` is not.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
fn window_forces<S: ContactStyle, D: Dim>(
    c: &LawConsts<S>,
    sh: &Shared<'_, D>,
    p0: usize,
    near: &[usize; WINDOW],
    geo: &[(D::Vector, f64, f64); WINDOW],
    old_ft: &[D::Vector; WINDOW],
    nt: usize,
    task: &mut BlockTask<'_, D>,
) {
    let (pi, pj, view) = (sh.pi, sh.pj, &sh.view);
    let base = task.b * sh.bsz;
    let end = base + task.f.len();
    let (ft_b, fn_b, pf_b, pc_b) = (&mut *task.ft, &mut *task.fn_, &mut *task.pf, &mut *task.pc);
    let pa_b = &mut *task.pa;
    let (f_b, t_b, s_b) = (&mut *task.f, &mut *task.t, &mut *task.s);
    for t in 0..nt {
        let (k, (n, delta, a)) = (near[t], geo[t]);
        let (i, j) = (pi[p0 + k] as usize, pj[p0 + k] as usize);
        // `delta > 0` is false for NaN (coincident centres): not a contact.
        if !(delta > 0.0) {
            continue;
        }
        // The contact radius of the pair's last step in contact, replaced by this step's.
        let a_old = if S::KEEPS_CONTACT_RADIUS {
            std::mem::replace(&mut pa_b[k], a)
        } else {
            0.0
        };
        let hist = (old_ft[t], a_old);
        // SAFETY: as in `window_near`.
        let out = unsafe { pair_contact::<S, D>(c, view, i, j, n, delta, a, hist) };
        let fpos = out.fn_.max(0.0);
        // SAFETY: i lies in this block (block_start), so i − base < f_b.len(); j − base is
        // used only when j < end. radius has every grain.
        unsafe {
            let li = i - base;
            *f_b.get_unchecked_mut(li) += out.force_i;
            *t_b.get_unchecked_mut(li) += out.cross * *view.radius.get_unchecked(i);
            *s_b.get_unchecked_mut(li) += fpos;
            if j < end {
                let lj = j - base;
                *f_b.get_unchecked_mut(lj) -= out.force_i;
                *t_b.get_unchecked_mut(lj) += out.cross * *view.radius.get_unchecked(j);
                *s_b.get_unchecked_mut(lj) += fpos;
            } else {
                pf_b[k] = out.force_i;
                pc_b[k] = out.cross;
            }
        }
        ft_b[k] = out.ft_spring;
        fn_b[k] = out.fn_;
    }
}

/// The geometry of pair `(i, j)`: unit normal, overlap (negative when apart) and the contact
/// radius [`ContactStyle::contact_radius`] (NaN when apart; 0 for a law without one).
/// Straight-line code, so that the square roots of several pairs overlap in the pipeline.
///
/// # Safety
/// `i` and `j` must be below the length of every array of `v`. The neighbour list only holds
/// such pairs: it is built from `0..len` and remapped on removals, and `check_pair_indices`
/// asserts it after every build.
#[inline(always)]
unsafe fn pair_geometry<S: ContactStyle, D: Dim>(
    v: &KernelView<'_, D>,
    i: usize,
    j: usize,
) -> (D::Vector, f64, f64) {
    debug_assert!(i < v.pos.len() && j < v.pos.len());
    // SAFETY: the caller guarantees i, j are valid for all the arrays read here.
    let (xi, xj, ri, rj) = unsafe {
        (
            *v.pos.get_unchecked(i),
            *v.pos.get_unchecked(j),
            *v.radius.get_unchecked(i),
            *v.radius.get_unchecked(j),
        )
    };
    let dx = xj - xi;
    let d = dx.length_squared().sqrt();
    let rs = ri + rj;
    // Coincident centres have no normal: treated as apart (NaN fails `delta > 0`).
    let delta = if d > 0.0 { rs - d } else { f64::NAN };
    let a = S::contact_radius(ri * rj / rs, delta);
    (dx * (1.0 / d), delta, a)
}

/// The force of a touching pair `(i, j)` from its geometry (see [`pair_geometry`]).
///
/// # Safety
/// As [`pair_geometry`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn pair_contact<S: ContactStyle, D: Dim>(
    c: &LawConsts<S>,
    v: &KernelView<'_, D>,
    i: usize,
    j: usize,
    n: D::Vector,
    delta: f64,
    a: f64,
    (ft_old, a_old): (D::Vector, f64),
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
    let mstar = if c.needs_mass {
        // SAFETY: as above.
        let (mi, mj) = unsafe { (*v.mass.get_unchecked(i), *v.mass.get_unchecked(j)) };
        mi * mj / (mi + mj)
    } else {
        0.0
    };
    let input = PairInput::<D> {
        n,
        delta,
        vrel,
        // Unused: the contact radius `a` comes from `pair_geometry`.
        rstar: 0.0,
        mstar,
        ft_old,
        a_old,
        mu: c.mu,
        wall: false,
    };
    pair_force_a(c, &input, a)
}

/// The block's grain–wall contacts; returns each wall's force, stiffness and contact count
/// summed over them (the blocks are combined in order afterwards).
#[inline(always)]
pub(super) fn block_walls<S: ContactStyle, D: Dim>(
    c: &LawConsts<S>,
    sh: &Shared<'_, D>,
    task: &mut BlockTask<'_, D>,
) -> Vec<WallSum> {
    let (view, walls, wall_pairs) = (&sh.view, sh.walls, sh.wall_pairs);
    let base = task.b * sh.bsz;
    let wq0 = task.wq0;
    let (wft_b, wa_b, wfn_b) = (&mut *task.wft, &mut *task.wa, &mut *task.wfn);
    let (f_b, t_b, s_b) = (&mut *task.f, &mut *task.t, &mut *task.s);
    let mut sums = vec![WallSum::default(); walls.len()];
    for q in 0..wft_b.len() {
        let (k, w) = wall_pairs[wq0 + q];
        let (k, w) = (k as usize, w as usize);
        let wall = &walls[w];
        let r = view.radius[k];
        let gap = wall.gap(D::get(view.pos[k], wall.axis), r);
        if gap >= 0.0 || !wall.present() {
            wft_b[q] = D::Vector::ZERO;
            wfn_b[q] = 0.0;
            continue;
        }
        let nrm = D::unit(wall.axis) * (-wall.side.inward());
        let vwall = D::unit(wall.axis) * wall.velocity;
        let vrel = vwall - (view.vel[k] + D::ang_cross(view.omega[k], nrm * r));
        let a = S::contact_radius(r, -gap);
        let a_old = if S::KEEPS_CONTACT_RADIUS {
            std::mem::replace(&mut wa_b[q], a)
        } else {
            0.0
        };
        let input = PairInput::<D> {
            n: nrm,
            delta: -gap,
            vrel,
            rstar: r,
            mstar: view.mass[k],
            ft_old: wft_b[q],
            a_old,
            mu: wall.friction,
            wall: true,
        };
        let out = pair_force_a(c, &input, a);
        let li = k - base;
        f_b[li] += out.force_i;
        t_b[li] += out.cross * r;
        s_b[li] += out.fn_.max(0.0);
        wft_b[q] = out.ft_spring;
        wfn_b[q] = out.fn_;
        let sum = &mut sums[w];
        sum.force += out.fn_.max(0.0);
        sum.stiffness += out.kn;
        sum.contacts += 1;
    }
    sums
}
