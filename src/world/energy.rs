//! The elastic energy stored in the contacts.

use super::World;
use crate::math::{Dim, VectorOps};
use crate::physics::{ContactStyle, with_style};

impl<D: Dim> World<D> {
    /// Elastic energy stored in the contacts' normal and tangential springs (J), each
    /// contact's [`ContactStyle::elastic_energy`].
    pub fn elastic_energy(&self) -> f64 {
        with_style!(self.material.law, s => self.elastic_energy_of(&s))
    }

    fn elastic_energy_of<S: ContactStyle>(&self, style: &S) -> f64 {
        let k = style.coeffs();
        let g = &self.grains;
        let mut e = 0.0;
        for p in 0..self.pairs.len() {
            let (i, j) = (self.pairs.i[p] as usize, self.pairs.j[p] as usize);
            let d = (g.pos[j] - g.pos[i]).length();
            let delta = g.radius[i] + g.radius[j] - d;
            if delta > 0.0 {
                let rstar = g.radius[i] * g.radius[j] / (g.radius[i] + g.radius[j]);
                let ft2 = self.pairs.ft[p].length_squared();
                e += S::elastic_energy(&k, delta, rstar, ft2, false);
            }
        }
        for (q, &(kg, w)) in self.wall_pairs.iter().enumerate() {
            let (kg, wall) = (kg as usize, &self.walls[w as usize]);
            let delta = -wall.gap(D::get(g.pos[kg], wall.axis), g.radius[kg]);
            if delta > 0.0 && wall.present() {
                let r = g.radius[kg];
                e += S::elastic_energy(&k, delta, r, self.wall_ft[q].length_squared(), true);
            }
        }
        e
    }
}
