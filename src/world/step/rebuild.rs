//! Stage 2, neighbours: the Verlet lists of grain pairs and grain–wall pairs, rebuilt when a
//! grain may have crossed half the skin.

use super::super::World;
use crate::math::Dim;

impl<D: Dim> World<D> {
    /// Rebuild both lists if the world changed (`dirty`), the grains were renumbered, or
    /// `moved` (how close two bodies may have come since the last build) reached the skin.
    pub(super) fn update_neighbours(&mut self, moved: f64) {
        if !(self.dirty || moved >= self.skin || self.build_pos.len() != self.grains.len()) {
            return;
        }
        let g = &self.grains;
        self.pairs.rebuild(&g.pos, &g.radius, self.skin);
        // Wall candidates, sorted by (grain, wall), with their history carried over.
        let mut wi = Vec::new();
        let mut ww = Vec::new();
        for k in 0..g.len() {
            for (w, wall) in self.walls.iter().enumerate() {
                if wall.present() && wall.gap(D::get(g.pos[k], wall.axis), g.radius[k]) < self.skin
                {
                    wi.push(k as u32);
                    ww.push(w as u32);
                }
            }
        }
        let (oi, ow): (Vec<u32>, Vec<u32>) = self.wall_pairs.iter().copied().unzip();
        (self.wall_ft, self.wall_a_prev) = super::super::neighbours::carry_history(
            &oi,
            &ow,
            &self.wall_ft,
            &self.wall_a_prev,
            &wi,
            &ww,
        );
        self.wall_fn = vec![0.0; wi.len()];
        self.wall_pairs = wi.into_iter().zip(ww).collect();
        self.build_pos.clone_from(&g.pos);
        self.build_radius.clone_from(&g.radius);
        self.build_wall_pos = self.walls.iter().map(|w| w.position).collect();
        self.dirty = false;
        self.rebuilds += 1;
        self.check_pair_indices();
    }

    /// The invariant the unchecked accesses of the contact kernel rest on: every pair index is
    /// a valid grain slot and every pair of a block has its first grain in that block.
    fn check_pair_indices(&self) {
        let n = self.grains.len();
        let pl = &self.pairs;
        let ok_idx = pl.i.iter().chain(&pl.j).all(|&k| (k as usize) < n);
        let bsz = pl.block.max(1);
        let ok_blocks = pl.block_start.len() == n.div_ceil(bsz) + 1
            && (0..pl.block_start.len() - 1).all(|b| {
                (pl.block_start[b] as usize..pl.block_start[b + 1] as usize)
                    .all(|p| pl.i[p] as usize / bsz == b)
            });
        assert!(
            ok_idx && ok_blocks,
            "neighbour list inconsistent with the grains (a bug: please report it)"
        );
    }
}
