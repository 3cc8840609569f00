//! Neighbour search: a cell grid with a Verlet skin.
//!
//! Candidate pairs `(i, j)`, `i < j`, whose surfaces are closer than the skin are kept sorted by
//! `(i, j)`. The list stays valid while no grain has moved (plus grown) by more than half the
//! skin since the build; radii that shrink never invalidate it. Each pair carries its
//! tangential spring and its contact radius of the last step in contact (the history of the
//! Hertz–Mindlin rescale), copied across rebuilds by a merge of the two sorted lists.
//!
//! For the force loop the grains are cut into blocks of [`block_size`] slots (a function of the
//! grain count only, so the result cannot depend on the number of threads). A block owns the pairs whose first grain it holds
//! (they are contiguous, the list being sorted by `i`); it adds their forces to its own grains in
//! pair order. A pair whose second grain lies in a later block is a *cross* pair: its force is
//! stored and added to that grain afterwards, in pair order (`cross`). So one and many threads
//! add the same numbers in the same order and give bitwise identical forces.

use rayon::prelude::*;

use crate::math::{Dim, VectorOps};

/// Target grain slots per block of the force loop (see the module documentation).
pub const BLOCK_TARGET: usize = 1024;

/// Grains per block for `n` grains: about [`BLOCK_TARGET`], with the number of blocks a multiple
/// of 4 so that 2 or 4 threads get equal shares. A function of `n` only, never of the thread
/// count, so the result is the same on any number of threads.
pub fn block_size(n: usize) -> usize {
    if n <= BLOCK_TARGET {
        return BLOCK_TARGET;
    }
    let blocks = n.div_ceil(BLOCK_TARGET).next_multiple_of(4);
    n.div_ceil(blocks)
}

/// Candidate grain pairs and their per-pair state (structure of arrays).
#[derive(Clone, Debug, Default)]
pub struct PairList<D: Dim> {
    /// First grain (slot) of each pair.
    pub i: Vec<u32>,
    /// Second grain (slot), `j > i`.
    pub j: Vec<u32>,
    /// Tangential spring force on `i`.
    pub ft: Vec<D::Vector>,
    /// Contact radius a of the pair's last step in contact (m), kept by a law whose tangential
    /// spring is rescaled by it (Hertz–Mindlin); 0 for a new pair and for other laws. Only
    /// meaningful while the pair's spring is not zero (a pair apart has its spring cleared).
    pub a_prev: Vec<f64>,
    /// Normal force of the last step (N; 0 when not touching).
    pub fn_: Vec<f64>,
    /// Total force on `i` of the last step (filled by the parallel path).
    pub force: Vec<D::Vector>,
    /// n × tangential force (filled by the parallel path).
    pub cross: Vec<D::Angular>,
    /// Grains per block ([`block_size`] of the grain count at the last build).
    pub block: usize,
    /// First pair of each block of `block` grains, plus the total (length blocks + 1).
    pub block_start: Vec<u32>,
    /// CSR offsets into `cross`, one per grain plus one.
    pub cross_start: Vec<u32>,
    /// Cross pairs whose second grain is each grain, in ascending pair order.
    pub cross_pairs: Vec<u32>,
}

impl<D: Dim> PairList<D> {
    /// Number of candidate pairs.
    pub fn len(&self) -> usize {
        self.i.len()
    }

    /// No pairs.
    pub fn is_empty(&self) -> bool {
        self.i.is_empty()
    }

    /// Rebuild from positions and radii with cutoff `R_i + R_j + skin`, keeping the tangential
    /// history of pairs that persist.
    pub fn rebuild(&mut self, pos: &[D::Vector], radius: &[f64], skin: f64) {
        let n = pos.len();
        let grid = CellGrid::<D>::new(pos, radius, skin);
        const CHUNK: usize = 512;
        let chunks: Vec<Vec<(u32, u32)>> = (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let mut out = Vec::new();
                let mut js = Vec::new();
                for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                    js.clear();
                    grid.for_each_near(pos[i], |j| {
                        if j > i {
                            let cut = radius[i] + radius[j] + skin;
                            if (pos[j] - pos[i]).length_squared() < cut * cut {
                                js.push(j as u32);
                            }
                        }
                    });
                    js.sort_unstable();
                    out.extend(js.iter().map(|&j| (i as u32, j)));
                }
                out
            })
            .collect();
        let total: usize = chunks.iter().map(Vec::len).sum();
        let mut ni = Vec::with_capacity(total);
        let mut nj = Vec::with_capacity(total);
        for c in &chunks {
            for &(a, b) in c {
                ni.push(a);
                nj.push(b);
            }
        }
        let (ft, a_prev) = carry_history(&self.i, &self.j, &self.ft, &self.a_prev, &ni, &nj);
        self.i = ni;
        self.j = nj;
        self.ft = ft;
        self.a_prev = a_prev;
        self.fn_ = vec![0.0; total];
        self.force = vec![D::Vector::ZERO; total];
        self.cross = vec![D::Angular::ZERO; total];
        self.build_blocks(n);
    }

    /// Renumber grains after removals: `map[old] = Some(new)` or `None` for a removed grain.
    /// Pairs of removed grains are dropped; order (and so sortedness) is preserved.
    pub fn remap(&mut self, map: &[Option<u32>]) {
        // The per-pair results of the last force pass move with their pairs, so measurements
        // taken before the next step (contact forces, the unbalanced-force ratio) read each
        // pair's own force.
        let n = self.len();
        let results = self.fn_.len() == n && self.force.len() == n && self.cross.len() == n;
        let mut k = 0;
        for p in 0..n {
            if let (Some(a), Some(b)) = (map[self.i[p] as usize], map[self.j[p] as usize]) {
                self.i[k] = a;
                self.j[k] = b;
                self.ft[k] = self.ft[p];
                self.a_prev[k] = self.a_prev[p];
                if results {
                    self.fn_[k] = self.fn_[p];
                    self.force[k] = self.force[p];
                    self.cross[k] = self.cross[p];
                }
                k += 1;
            }
        }
        self.i.truncate(k);
        self.j.truncate(k);
        self.ft.truncate(k);
        self.a_prev.truncate(k);
        if results {
            self.fn_.truncate(k);
            self.force.truncate(k);
            self.cross.truncate(k);
        } else {
            self.fn_ = vec![0.0; k];
            self.force = vec![D::Vector::ZERO; k];
            self.cross = vec![D::Angular::ZERO; k];
        }
    }

    fn build_blocks(&mut self, n: usize) {
        let bsz = block_size(n);
        self.block = bsz;
        let blocks = n.div_ceil(bsz);
        let mut start = Vec::with_capacity(blocks + 1);
        let mut p = 0;
        for b in 0..blocks {
            while p < self.len() && (self.i[p] as usize) < b * bsz {
                p += 1;
            }
            start.push(p as u32);
        }
        start.push(self.len() as u32);
        let mut count = vec![0u32; n + 1];
        for p in 0..self.len() {
            let (a, b) = (self.i[p] as usize, self.j[p] as usize);
            if a / bsz != b / bsz {
                count[b + 1] += 1;
            }
        }
        for g in 0..n {
            count[g + 1] += count[g];
        }
        let mut fill = count.clone();
        let mut cross = vec![0u32; count[n] as usize];
        for p in 0..self.len() {
            let (a, b) = (self.i[p] as usize, self.j[p] as usize);
            if a / bsz != b / bsz {
                cross[fill[b] as usize] = p as u32;
                fill[b] += 1;
            }
        }
        self.block_start = start;
        self.cross_start = count;
        self.cross_pairs = cross;
    }
}

/// Copy per-pair state (the spring `old` and the contact radius `old_a`) from an old sorted
/// pair list to a new one (zero for new pairs).
pub(crate) fn carry_history<T: Copy + Default>(
    oi: &[u32],
    oj: &[u32],
    old: &[T],
    old_a: &[f64],
    ni: &[u32],
    nj: &[u32],
) -> (Vec<T>, Vec<f64>) {
    let mut out = vec![T::default(); ni.len()];
    let mut out_a = vec![0.0; ni.len()];
    let mut o = 0;
    for p in 0..ni.len() {
        let key = ((ni[p] as u64) << 32) | nj[p] as u64;
        while o < oi.len() && (((oi[o] as u64) << 32) | oj[o] as u64) < key {
            o += 1;
        }
        if o < oi.len() && oi[o] == ni[p] && oj[o] == nj[p] {
            out[p] = old[o];
            out_a[p] = old_a[o];
        }
    }
    (out, out_a)
}

/// A uniform grid of cubic cells of side ≥ 2 R_max + skin over the grains' bounding box.
struct CellGrid<D: Dim> {
    lo: D::Vector,
    inv_h: f64,
    dims: [usize; 3],
    start: Vec<u32>,
    items: Vec<u32>,
}

impl<D: Dim> CellGrid<D> {
    fn new(pos: &[D::Vector], radius: &[f64], skin: f64) -> Self {
        let r_max = radius.iter().copied().fold(0.0, f64::max);
        let h = (2.0 * r_max + skin).max(1e-12);
        let mut lo = D::splat(f64::INFINITY);
        let mut hi = D::splat(f64::NEG_INFINITY);
        for &p in pos {
            lo = D::min(lo, p);
            hi = D::max(hi, p);
        }
        if pos.is_empty() {
            lo = D::Vector::ZERO;
            hi = D::Vector::ZERO;
        }
        let mut dims = [1usize; 3];
        // Bound the cell count: very sparse scenes get larger cells rather than a huge grid.
        let mut h_eff = h;
        loop {
            let mut total = 1usize;
            for (a, d) in dims.iter_mut().enumerate().take(D::DIM) {
                *d = (((D::get(hi, a) - D::get(lo, a)) / h_eff).floor() as usize + 1).max(1);
                total = total.saturating_mul(*d);
            }
            if total <= 8 * pos.len().max(1) + 64 {
                break;
            }
            h_eff *= 2.0;
        }
        let inv_h = 1.0 / h_eff;
        let cells = dims[0] * dims[1] * dims[2];
        let mut start = vec![0u32; cells + 1];
        let cell_of: Vec<usize> = pos
            .iter()
            .map(|&p| Self::index(lo, inv_h, dims, p))
            .collect();
        for &c in &cell_of {
            start[c + 1] += 1;
        }
        for c in 0..cells {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut items = vec![0u32; pos.len()];
        for (g, &c) in cell_of.iter().enumerate() {
            items[fill[c] as usize] = g as u32;
            fill[c] += 1;
        }
        Self {
            lo,
            inv_h,
            dims,
            start,
            items,
        }
    }

    #[inline]
    fn coords(lo: D::Vector, inv_h: f64, dims: [usize; 3], p: D::Vector) -> [usize; 3] {
        let mut c = [0usize; 3];
        for a in 0..D::DIM {
            let x = ((D::get(p, a) - D::get(lo, a)) * inv_h).floor();
            c[a] = if x.is_finite() && x > 0.0 {
                (x as usize).min(dims[a] - 1)
            } else {
                0
            };
        }
        c
    }

    #[inline]
    fn index(lo: D::Vector, inv_h: f64, dims: [usize; 3], p: D::Vector) -> usize {
        let c = Self::coords(lo, inv_h, dims, p);
        (c[2] * dims[1] + c[1]) * dims[0] + c[0]
    }

    /// Call `f(j)` for every grain in the cells around `p` (3^DIM cells).
    #[inline]
    fn for_each_near(&self, p: D::Vector, mut f: impl FnMut(usize)) {
        let c = Self::coords(self.lo, self.inv_h, self.dims, p);
        let range = |a: usize| {
            if a < D::DIM {
                c[a].saturating_sub(1)..=(c[a] + 1).min(self.dims[a] - 1)
            } else {
                0..=0
            }
        };
        for z in range(2) {
            for y in range(1) {
                let row = (z * self.dims[1] + y) * self.dims[0];
                let xr = range(0);
                let (s, e) = (self.start[row + xr.start()], self.start[row + xr.end() + 1]);
                for &g in &self.items[s as usize..e as usize] {
                    f(g as usize);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{D2, D3};
    use glam::{DVec2, DVec3};

    /// Brute force reference: all pairs within the cutoff.
    fn brute<D: Dim>(pos: &[D::Vector], r: &[f64], skin: f64) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        for i in 0..pos.len() {
            for j in i + 1..pos.len() {
                let cut = r[i] + r[j] + skin;
                if (pos[j] - pos[i]).length_squared() < cut * cut {
                    out.push((i as u32, j as u32));
                }
            }
        }
        out
    }

    fn lcg(s: &mut u64) -> f64 {
        *s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*s >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn grid_finds_exactly_the_brute_force_pairs_with_a_wide_size_ratio() {
        let mut s = 7;
        let n = 600;
        // Radii over a 20:1 ratio: the grid's cell follows the largest grain.
        let r: Vec<f64> = (0..n).map(|_| 0.05 + 0.95 * lcg(&mut s).powi(3)).collect();
        let p2: Vec<DVec2> = (0..n)
            .map(|_| DVec2::new(lcg(&mut s), lcg(&mut s)) * 30.0)
            .collect();
        let mut l2 = PairList::<D2>::default();
        l2.rebuild(&p2, &r, 0.1);
        let got: Vec<(u32, u32)> = l2.i.iter().zip(&l2.j).map(|(&a, &b)| (a, b)).collect();
        assert_eq!(got, brute::<D2>(&p2, &r, 0.1));
        let p3: Vec<DVec3> = (0..n)
            .map(|_| DVec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) * 12.0)
            .collect();
        let mut l3 = PairList::<D3>::default();
        l3.rebuild(&p3, &r, 0.1);
        let got: Vec<(u32, u32)> = l3.i.iter().zip(&l3.j).map(|(&a, &b)| (a, b)).collect();
        assert_eq!(got, brute::<D3>(&p3, &r, 0.1));
    }

    #[test]
    fn blocks_cover_the_grains_in_a_multiple_of_four() {
        for n in [1, 1000, 1024, 1025, 2500, 9167, 10567, 100_000] {
            let b = block_size(n);
            let blocks = n.div_ceil(b);
            assert!(b * blocks >= n && b * (blocks - 1) < n, "n = {n}");
            if n > BLOCK_TARGET {
                assert_eq!(blocks % 4, 0, "n = {n}");
                assert!(b <= BLOCK_TARGET, "n = {n}");
            }
        }
    }

    #[test]
    fn history_survives_a_rebuild_and_adjacency_is_in_pair_order() {
        let pos = vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(1.9, 0.0),
            DVec2::new(3.8, 0.0),
        ];
        let r = vec![1.0; 3];
        let mut l = PairList::<D2>::default();
        l.rebuild(&pos, &r, 0.2);
        assert_eq!((l.i.clone(), l.j.clone()), (vec![0, 1], vec![1, 2]));
        l.ft[1] = DVec2::new(0.0, 3.0);
        l.a_prev[1] = 0.25;
        l.rebuild(&pos, &r, 0.2);
        assert_eq!(l.ft[1], DVec2::new(0.0, 3.0));
        assert_eq!(l.a_prev[1], 0.25);
        assert_eq!((l.ft[0], l.a_prev[0]), (DVec2::ZERO, 0.0));
        // One block: no cross pairs.
        assert_eq!(l.block_start, vec![0, 2]);
        assert!(l.cross_pairs.is_empty());
        // A removal carries both along with their pair.
        l.remap(&[None, Some(0), Some(1)]);
        assert_eq!((l.i.clone(), l.j.clone()), (vec![0], vec![1]));
        assert_eq!((l.ft[0], l.a_prev[0]), (DVec2::new(0.0, 3.0), 0.25));
    }
}
