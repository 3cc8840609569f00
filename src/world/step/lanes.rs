//! The pair kernel's lanes: a window's listed pairs as a structure of arrays (one lane a
//! pair), and pass 2b of the AVX2 copy, which computes every lane's contact force at once.

use super::kernel::WINDOW;
use super::records::Rec;
use crate::math::Dim;
use crate::physics::{ContactStyle, LawConsts, PairCoeffs, contact_force};

/// A window's listed pairs, one lane each: what pass 1 found (j − i and the radii), what pass
/// 2 gathers (masses, the contact radius of the last step and, for the AVX2 copy, the grains'
/// velocities) and what passes 2 and 2b compute.
#[derive(Clone, Copy, Default)]
pub(super) struct Lanes {
    /// The pair's grains i and j (pass 1), read again by passes 2 and 3.
    pub(super) gi: [u32; WINDOW],
    pub(super) gj: [u32; WINDOW],
    /// x_j − x_i, by axis.
    pub(super) dx: [[f64; WINDOW]; 3],
    pub(super) ri: [f64; WINDOW],
    pub(super) rj: [f64; WINDOW],
    pub(super) mi: [f64; WINDOW],
    pub(super) mj: [f64; WINDOW],
    pub(super) a_old: [f64; WINDOW],
    /// The stored tangential spring, by axis; pass 2 scales and rotates it.
    pub(super) ft: [[f64; WINDOW]; 3],
    /// The unit normal, by axis.
    pub(super) n: [[f64; WINDOW]; 3],
    /// |x_j − x_i|.
    pub(super) dist: [f64; WINDOW],
    pub(super) delta: [f64; WINDOW],
    pub(super) a: [f64; WINDOW],
    pub(super) kn: [f64; WINDOW],
    pub(super) kt: [f64; WINDOW],
    pub(super) cn: [f64; WINDOW],
    pub(super) ct: [f64; WINDOW],
    pub(super) scale: [f64; WINDOW],
    /// The stored spring's |s|² where pass 2 must restore the rotated spring's magnitude,
    /// NaN elsewhere (the AVX2 copy).
    pub(super) old2: [f64; WINDOW],
    /// The AVX2 copy's pass 2b (see [`window_contacts`]): the grains' velocities and angular
    /// velocities (by [`ang_lane`]), and the contact's normal force, new spring, force on i and
    /// n × F_t; and what pass 3 adds to the grains: the torques (n × F_t) Rᵢ and (n × F_t) Rⱼ
    /// (by [`ang_lane`]) and max(F_n, 0).
    pub(super) vi: [[f64; WINDOW]; 3],
    pub(super) vj: [[f64; WINDOW]; 3],
    pub(super) wi: [[f64; WINDOW]; 3],
    pub(super) wj: [[f64; WINDOW]; 3],
    pub(super) fn_: [f64; WINDOW],
    pub(super) spring: [[f64; WINDOW]; 3],
    pub(super) force: [[f64; WINDOW]; 3],
    pub(super) cross: [[f64; WINDOW]; 3],
    pub(super) ti: [[f64; WINDOW]; 3],
    pub(super) tj: [[f64; WINDOW]; 3],
    pub(super) fpos: [f64; WINDOW],
    /// The AVX2 copy's additions of each lane to its grains, as four-f64 records (see
    /// [`window_records`](super::records::window_records)): `rec[0]` to grain i and `rec[1]` to
    /// grain j, in 3D (F, max(F_n, 0)) on i and (−F, max(F_n, 0)) on j, in 2D the same with the
    /// torque as fourth; in 3D `rec[2]` and `rec[3]` the torques on i and j (a zero fourth).
    pub(super) rec: [[Rec; WINDOW]; 4],
}

/// Lane `l` of a vector's rows (the first two in 2D). Written out axis by axis, without a
/// loop, so that the compiler never keeps a loop over the axes in the gathers.
#[inline(always)]
pub(super) fn set_lane<D: Dim>(rows: &mut [[f64; WINDOW]; 3], l: usize, v: D::Vector) {
    let xyz = D::to_xyz(v);
    rows[0][l] = xyz[0];
    rows[1][l] = xyz[1];
    if D::DIM == 3 {
        rows[2][l] = xyz[2];
    }
}

/// Lane `l` of a vector's rows.
#[inline(always)]
pub(super) fn lane<D: Dim>(rows: &[[f64; WINDOW]; 3], l: usize) -> D::Vector {
    D::from_xyz([rows[0][l], rows[1][l], rows[2][l]])
}

/// Lane `l` of an angular vector's rows: in 3D its x, y and z in rows 0, 1 and 2; in 2D its
/// one component (z) in row 0.
#[inline(always)]
pub(super) fn ang_lane<D: Dim>(rows: &[[f64; WINDOW]; 3], l: usize) -> D::Angular {
    if D::DIM == 2 {
        D::ang_from_xyz([0.0, 0.0, rows[0][l]])
    } else {
        D::ang_from_xyz([rows[0][l], rows[1][l], rows[2][l]])
    }
}

/// Store an angular vector in lane `l` of its rows (see [`ang_lane`]).
#[inline(always)]
pub(super) fn set_ang_lane<D: Dim>(rows: &mut [[f64; WINDOW]; 3], l: usize, w: D::Angular) {
    let xyz = D::ang_to_xyz(w);
    if D::DIM == 2 {
        rows[0][l] = xyz[2];
    } else {
        rows[0][l] = xyz[0];
        rows[1][l] = xyz[1];
        rows[2][l] = xyz[2];
    }
}

/// Window pass 2b, the AVX2 copy's: the contact force of each of the first `nt` lanes, as the
/// baseline copy's `pair_contact` computes it (the same operations in the same order, the
/// Coulomb cap as a select), from what pass 2 left in the lanes; lanes apart compute values
/// never read.
#[inline(always)]
#[allow(clippy::needless_range_loop)]
pub(super) fn window_contacts<S: ContactStyle, D: Dim>(
    c: &LawConsts<S>,
    nt: usize,
    lanes: &mut Lanes,
) {
    let nv = ((nt + 3) & !3).min(WINDOW);
    for l in 0..nv {
        // Built whole from the rows (no per-axis indexing, whose bounds checks would keep the
        // loop from being vectorised).
        let (n, spring, vi, vj) = (
            lane::<D>(&lanes.n, l),
            lane::<D>(&lanes.ft, l),
            lane::<D>(&lanes.vi, l),
            lane::<D>(&lanes.vj, l),
        );
        let (wi, wj) = (ang_lane::<D>(&lanes.wi, l), ang_lane::<D>(&lanes.wj, l));
        let (ri, rj) = (lanes.ri[l], lanes.rj[l]);
        let vrel = (vj + D::ang_cross(wj, n * (-rj))) - (vi + D::ang_cross(wi, n * ri));
        let coeffs = PairCoeffs {
            kn: lanes.kn[l],
            kt: lanes.kt[l],
            cn: lanes.cn[l],
            ct: lanes.ct[l],
        };
        let out = contact_force::<S, D, true>(c, n, lanes.delta[l], vrel, c.mu, coeffs, spring);
        lanes.fn_[l] = out.fn_;
        set_lane::<D>(&mut lanes.spring, l, out.ft_spring);
        set_lane::<D>(&mut lanes.force, l, out.force_i);
        set_ang_lane::<D>(&mut lanes.cross, l, out.cross);
        // The products and the clamp pass 3 of the baseline copy computes per pair.
        set_ang_lane::<D>(&mut lanes.ti, l, out.cross * ri);
        set_ang_lane::<D>(&mut lanes.tj, l, out.cross * rj);
        lanes.fpos[l] = out.fn_.max(0.0);
    }
}
