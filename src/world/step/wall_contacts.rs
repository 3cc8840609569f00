//! The grain–wall contacts of stage 3: each block's, after its grain–grain pairs, one contact
//! at a time, with each wall's force, stiffness and contact count summed by block.

use super::kernel::{BlockTask, Shared};
use crate::math::{Dim, VectorOps};
use crate::physics::{ContactStyle, LawConsts, PairInput, pair_force_a};

/// One block's contribution to a wall's force (N), stiffness (N/m) and contact count.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct WallSum {
    pub(super) force: f64,
    pub(super) stiffness: f64,
    pub(super) contacts: usize,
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
