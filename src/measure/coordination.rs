//! Coordination numbers: global (with and without rattlers) and inside a measurement region.
//!
//! A contact is "real" when its overlap is positive. The contact list may also hold
//! "virtual" near-contacts (negative overlap, a gap below the recorder's threshold, paper:
//! 1e-6 R); `include_gaps = true` counts every contact in the list, as the paper's global
//! coordination does, while `false` counts real contacts only, as its local coordination does.

use crate::math::{Dim, VectorOps};
use crate::world::GrainContact;

/// Global coordination of a packing.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Coordination {
    /// Mean coordination `Z = 2C/N`.
    pub z: f64,
    /// Mechanical coordination without rattlers, `Zm = (2C − N1)/(N − N0 − N1)`, with `N0`,
    /// `N1` the grains with no and one contact (0 when every grain is a rattler).
    pub z_mech: f64,
    /// Number of contacts counted, `C`.
    pub contacts: usize,
    /// Grains with fewer than two contacts, `N0 + N1`.
    pub rattlers: usize,
}

/// Whether `c` is counted: real contacts always, near-contacts when `include_gaps`.
#[inline]
fn counted<D: Dim>(c: &GrainContact<D>, include_gaps: bool) -> bool {
    include_gaps || c.overlap > 0.0
}

/// Contacts per grain (length `n_grains`; contacts naming a grain beyond it are ignored).
pub fn contacts_per_grain<D: Dim>(
    n_grains: usize,
    contacts: &[GrainContact<D>],
    include_gaps: bool,
) -> Vec<u32> {
    let mut count = vec![0u32; n_grains];
    for c in contacts.iter().filter(|c| counted(c, include_gaps)) {
        if c.i < n_grains && c.j < n_grains {
            count[c.i] += 1;
            count[c.j] += 1;
        }
    }
    count
}

/// Global coordination of `n_grains` grains (pass the number of grains still present).
pub fn coordination<D: Dim>(
    n_grains: usize,
    contacts: &[GrainContact<D>],
    include_gaps: bool,
) -> Coordination {
    let count = contacts_per_grain(n_grains, contacts, include_gaps);
    let c: usize = count.iter().map(|&k| k as usize).sum::<usize>() / 2;
    let n0 = count.iter().filter(|&&k| k == 0).count();
    let n1 = count.iter().filter(|&&k| k == 1).count();
    let z = if n_grains > 0 {
        2.0 * c as f64 / n_grains as f64
    } else {
        0.0
    };
    let active = n_grains - n0 - n1;
    let z_mech = if active > 0 {
        (2 * c - n1) as f64 / active as f64
    } else {
        0.0
    };
    Coordination {
        z,
        z_mech,
        contacts: c,
        rattlers: n0 + n1,
    }
}

/// Mean number of contacts of the grains (radius > 0) whose centre lies in the circle
/// (sphere) of radius `rm` at `centre`, counting all their contacts, also those with grains
/// outside. 0 when no grain centre lies in the region.
pub fn region_coordination<D: Dim>(
    pos: &[D::Vector],
    radius: &[f64],
    contacts: &[GrainContact<D>],
    centre: D::Vector,
    rm: f64,
    include_gaps: bool,
) -> f64 {
    let count = contacts_per_grain(pos.len(), contacts, include_gaps);
    let (mut sum, mut n) = (0u64, 0u64);
    for (k, &p) in pos.iter().enumerate() {
        let present = radius.get(k).is_some_and(|&r| r > 0.0);
        if present && (p - centre).length_squared() <= rm * rm {
            sum += u64::from(count[k]);
            n += 1;
        }
    }
    if n > 0 { sum as f64 / n as f64 } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::D2;
    use glam::DVec2;

    fn contact(i: usize, j: usize, overlap: f64) -> GrainContact<D2> {
        GrainContact {
            i,
            j,
            normal: DVec2::X,
            branch: DVec2::X,
            fn_: overlap.max(0.0),
            ft: DVec2::ZERO,
            overlap,
        }
    }

    #[test]
    fn chain_with_rattlers() {
        // Triangle 0-1-2 plus a pendant grain 3 on 2 and a loose grain 4; 5 linked by a gap.
        let cs = [
            contact(0, 1, 1e-4),
            contact(1, 2, 1e-4),
            contact(0, 2, 1e-4),
            contact(2, 3, 1e-4),
            contact(4, 5, -1e-9),
        ];
        let c = coordination(6, &cs, false);
        assert_eq!(c.contacts, 4);
        assert!((c.z - 8.0 / 6.0).abs() < 1e-12);
        // N0 = 2 (grains 4, 5), N1 = 1 (grain 3): Zm = (8 − 1)/(6 − 3).
        assert_eq!(c.rattlers, 3);
        assert!((c.z_mech - 7.0 / 3.0).abs() < 1e-12);
        let g = coordination(6, &cs, true);
        assert_eq!(g.contacts, 5);
        assert!((g.z - 10.0 / 6.0).abs() < 1e-12);
        // Now N0 = 0, N1 = 3 (3, 4, 5): Zm = (10 − 3)/(6 − 3).
        assert!((g.z_mech - 7.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn square_lattice_region_coordination_is_four() {
        let n = 21;
        let pos: Vec<DVec2> = (0..n * n)
            .map(|k| DVec2::new((k % n) as f64, (k / n) as f64))
            .collect();
        let mut cs = Vec::new();
        for k in 0..n * n {
            if k % n + 1 < n {
                cs.push(contact(k, k + 1, 1e-6));
            }
            if k / n + 1 < n {
                cs.push(contact(k, k + n, 1e-6));
            }
        }
        let radius = vec![0.5; n * n];
        let z = region_coordination::<D2>(&pos, &radius, &cs, DVec2::splat(10.0), 5.0, false);
        assert!((z - 4.0).abs() < 1e-12);
        assert_eq!(
            region_coordination::<D2>(&pos, &radius, &cs, DVec2::splat(-50.0), 1.0, false),
            0.0
        );
    }
}
