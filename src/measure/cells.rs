//! A cell list for fixed-radius neighbour queries over a point set (O(N) build and query).

use crate::math::{Dim, VectorOps};

/// Points binned into cubic cells at least as wide as the query radius, so every neighbour
/// within that radius lies in the 3^DIM cells around a point's own.
pub(crate) struct CellList<D: Dim> {
    origin: D::Vector,
    size: f64,
    dims: [usize; 3],
    /// `start[c]..start[c + 1]` indexes `items` for cell `c`.
    start: Vec<u32>,
    items: Vec<u32>,
}

impl<D: Dim> CellList<D> {
    /// Bin the points for which `include` holds, with cells at least `radius` wide (wider if
    /// that would make far more cells than points).
    pub(crate) fn new(points: &[D::Vector], include: impl Fn(usize) -> bool, radius: f64) -> Self {
        let chosen: Vec<u32> = (0..points.len())
            .filter(|&k| include(k))
            .map(|k| k as u32)
            .collect();
        let mut lo = D::splat(f64::INFINITY);
        let mut hi = D::splat(f64::NEG_INFINITY);
        for &k in &chosen {
            lo = D::min(lo, points[k as usize]);
            hi = D::max(hi, points[k as usize]);
        }
        if chosen.is_empty() {
            lo = D::Vector::ZERO;
            hi = D::Vector::ZERO;
        }
        let limit = 4 * chosen.len() + 64;
        let mut size = if radius > 0.0 { radius } else { 1.0 };
        let mut dims = Self::dims_for(lo, hi, size);
        while dims.iter().product::<usize>() > limit {
            size *= 1.5;
            dims = Self::dims_for(lo, hi, size);
        }
        let mut list = Self {
            origin: lo,
            size,
            dims,
            start: Vec::new(),
            items: Vec::new(),
        };
        list.fill(points, &chosen);
        list
    }

    fn dims_for(lo: D::Vector, hi: D::Vector, size: f64) -> [usize; 3] {
        let mut dims = [1; 3];
        for (a, d) in dims.iter_mut().enumerate().take(D::DIM) {
            *d = ((D::get(hi, a) - D::get(lo, a)) / size).floor().max(0.0) as usize + 1;
        }
        dims
    }

    /// Counting sort of the chosen points by cell.
    fn fill(&mut self, points: &[D::Vector], chosen: &[u32]) {
        let n_cells: usize = self.dims.iter().product();
        let cell_of: Vec<usize> = chosen
            .iter()
            .map(|&k| self.flat(self.coords(points[k as usize])))
            .collect();
        let mut start = vec![0u32; n_cells + 1];
        for &c in &cell_of {
            start[c + 1] += 1;
        }
        for c in 0..n_cells {
            start[c + 1] += start[c];
        }
        let mut next = start.clone();
        let mut items = vec![0u32; chosen.len()];
        for (&k, &c) in chosen.iter().zip(&cell_of) {
            items[next[c] as usize] = k;
            next[c] += 1;
        }
        self.start = start;
        self.items = items;
    }

    fn coords(&self, p: D::Vector) -> [usize; 3] {
        let mut c = [0; 3];
        for (a, v) in c.iter_mut().enumerate().take(D::DIM) {
            let x = ((D::get(p, a) - D::get(self.origin, a)) / self.size).floor();
            *v = (x.max(0.0) as usize).min(self.dims[a] - 1);
        }
        c
    }

    fn flat(&self, c: [usize; 3]) -> usize {
        c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])
    }

    /// Call `f` with every binned point in the cells around `p` (a superset of those within
    /// the radius given at construction).
    pub(crate) fn for_each_near(&self, p: D::Vector, mut f: impl FnMut(usize)) {
        let c = self.coords(p);
        let range = |a: usize| c[a].saturating_sub(1)..=(c[a] + 1).min(self.dims[a] - 1);
        for z in range(2) {
            for y in range(1) {
                for x in range(0) {
                    let cell = self.flat([x, y, z]);
                    let (s, e) = (self.start[cell] as usize, self.start[cell + 1] as usize);
                    self.items[s..e].iter().for_each(|&k| f(k as usize));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::D3;
    use glam::DVec3;

    #[test]
    fn finds_exactly_the_brute_force_neighbours() {
        let mut s = 12345u64;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let pts: Vec<DVec3> = (0..2000)
            .map(|_| DVec3::new(next(), next(), next() * 0.5))
            .collect();
        let r = 0.07;
        let list = CellList::<D3>::new(&pts, |k| k % 7 != 0, r);
        for (i, &p) in pts.iter().enumerate().step_by(37) {
            let mut found = Vec::new();
            list.for_each_near(p, |k| {
                if (pts[k] - p).length() <= r {
                    found.push(k)
                }
            });
            found.sort_unstable();
            let brute: Vec<usize> = (0..pts.len())
                .filter(|&k| k % 7 != 0 && (pts[k] - p).length() <= r)
                .collect();
            assert_eq!(found, brute, "point {i}");
        }
    }
}
