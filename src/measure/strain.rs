//! The strain field of the displacement accumulated since dissolution began.
//!
//! **Definition.** For each grain `i`, the best-fit affine map of its neighbourhood (the
//! grains whose *reference* centres lie within `neighbourhood` of its own;
//! [`STRAIN_FIT_DIAMETERS_2D`] and [`STRAIN_FIT_DIAMETERS_3D`] mean diameters in a run) is `F = (Σ x Xᵀ)(Σ X Xᵀ)⁻¹`, with `X = Xj − Xi` the
//! reference and `x = xj − xi` the current relative positions (unweighted least squares;
//! rigid translation drops out). Its strain is the Green–Lagrange tensor `E = ½(FᵀF − I)`,
//! extension positive, with *tensorial* shear components: a finite-strain measure (a rigid
//! rotation of a band's grains gives 0, where the small strain `sym(F) − I` gives
//! `(cos θ − 1) I`), equal to the small strain to first order (simple shear `ux = γ y` gives
//! `Exy = γ/2`, `Eyy = γ²/2`). The maximum shear strain in the plane of axes `(a, b)` is the
//! radius of Mohr's circle, `γmax = √(((Eaa − Ebb)/2)² + Eab²)`.
//!
//! **Total and non-affine.** The *total* strain is `E(F)`. The *non-affine* strain is
//! `E(F F_h⁻¹)`, the deformation of the neighbourhood relative to the homogeneous deformation
//! `F_h` of the box, `diag(Lᵢ/Lᵢ⁰)` from its walls ([`box_map`]; the packing's height where
//! there is no top wall): under zero lateral strain the one-dimensional compaction (γmax ≈
//! ε_v/2 of the total strain) drops out, and what remains is the localised shear a band is made
//! of. The box's deformation is used rather than the least-squares affine fit of all grains
//! ([`homogeneous_map`]) because rigid walls fix the packing's homogeneous deformation to the
//! box's whatever happens inside, while the fit of the grains absorbs part of any band's own
//! shear, the more the wider the band: a band 13 grains wide in a box 20 across leaves less
//! non-affine shear inside it than outside.
//! A grain whose neighbourhood is degenerate (fewer than DIM neighbours, or collinear /
//! coplanar ones) has no strain. Removed grains (radius ≤ 0) are ignored.
//!
//! **Grid.** [`strain_field`] averages γmax per cell of a regular grid spanning the box in
//! the plane `x`–vertical, and fills cells holding no grain centre from the nearest filled
//! cell up to about a grain diameter away, so the image has no holes inside the packing
//! while cells beyond its free surface stay NaN. In 3D only grains within a slab of
//! ±`neighbourhood` about the mid-plane `y = (lo.y + hi.y)/2` are rasterised; their fits
//! still use all their 3D neighbours. [`strain_slices`] gives the field in several vertical
//! slices of a 3D box (x–z and y–z). The band measurement ([`super::bands`]) works on the
//! per-grain tensors ([`strain_tensors`]) instead, in 3D on the full tensor.

use std::collections::VecDeque;

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use crate::math::{Dim, VectorOps};

use super::cells::CellList;
use super::stress::Tensor3;

/// γmax rasterised on a regular grid in a vertical plane.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StrainGrid {
    /// Cells along the grid's x axis.
    pub nx: usize,
    /// Cells along the grid's y axis (the vertical).
    pub ny: usize,
    /// World coordinates of the grid's lower-left corner (along `plane`).
    pub origin: [f64; 2],
    /// Cell size along the grid's x and y (m).
    pub cell: [f64; 2],
    /// γmax per cell, row-major, row 0 at the lowest vertical coordinate; NaN where no grain.
    pub values: Vec<f64>,
    /// World axes of the grid's x and y: `[0, 1]` in 2D, `[0, 2]` in 3D.
    pub plane: [usize; 2],
    /// 3D: the coordinate, along the third axis (the one not in `plane`), of the slice.
    pub slice_coord: Option<f64>,
}

impl StrainGrid {
    /// Value of cell `(ix, iy)`.
    #[inline]
    pub fn get(&self, ix: usize, iy: usize) -> f64 {
        self.values[iy * self.nx + ix]
    }

    /// World coordinates (along `plane`) of the centre of cell `(ix, iy)`.
    #[inline]
    pub fn centre(&self, ix: usize, iy: usize) -> [f64; 2] {
        [
            self.origin[0] + (ix as f64 + 0.5) * self.cell[0],
            self.origin[1] + (iy as f64 + 0.5) * self.cell[1],
        ]
    }

    /// Width and height of the grid (m).
    pub fn extent(&self) -> [f64; 2] {
        [self.nx as f64 * self.cell[0], self.ny as f64 * self.cell[1]]
    }

    /// Bilinear interpolation at world point `p` (along `plane`); `None` outside the grid or
    /// next to a NaN cell.
    pub fn sample(&self, p: [f64; 2]) -> Option<f64> {
        if self.nx == 0 || self.ny == 0 {
            return None;
        }
        let fx = (p[0] - self.origin[0]) / self.cell[0] - 0.5;
        let fy = (p[1] - self.origin[1]) / self.cell[1] - 0.5;
        let inside = |f: f64, n: usize| f >= -0.5 && f <= n as f64 - 0.5;
        if !inside(fx, self.nx) || !inside(fy, self.ny) {
            return None;
        }
        let (fx, fy) = (
            fx.clamp(0.0, (self.nx - 1) as f64),
            fy.clamp(0.0, (self.ny - 1) as f64),
        );
        let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.nx - 1), (y0 + 1).min(self.ny - 1));
        let (tx, ty) = (fx - x0 as f64, fy - y0 as f64);
        let bottom = self.get(x0, y0) * (1.0 - tx) + self.get(x1, y0) * tx;
        let top = self.get(x0, y1) * (1.0 - tx) + self.get(x1, y1) * tx;
        let v = bottom * (1.0 - ty) + top * ty;
        v.is_finite().then_some(v)
    }
}

/// Maximum shear strain in the plane of axes `plane`: `√(((εaa − εbb)/2)² + εab²)`.
pub fn max_shear_strain(eps: &Tensor3, plane: [usize; 2]) -> f64 {
    let [a, b] = plane;
    (0.25 * (eps[a][a] - eps[b][b]).powi(2) + eps[a][b].powi(2)).sqrt()
}

/// Outer product `u vᵀ` as a matrix.
#[inline]
fn outer(u: DVec3, v: DVec3) -> DMat3 {
    DMat3::from_cols(u * v.x, u * v.y, u * v.z)
}

/// The best-fit affine map `F = (Σ x Xᵀ)(Σ X Xᵀ)⁻¹` of the neighbours of grain `i` within
/// `radius` (reference positions), or `None` for a degenerate neighbourhood. In 2D the
/// out-of-plane axis maps to itself.
fn fit_map<D: Dim>(
    ref_pos: &[D::Vector],
    pos: &[D::Vector],
    cells: &CellList<D>,
    i: usize,
    radius: f64,
) -> Option<DMat3> {
    let (mut a, mut b, mut n) = (DMat3::ZERO, DMat3::ZERO, 0usize);
    let r2 = radius * radius;
    cells.for_each_near(ref_pos[i], |j| {
        let big_x = ref_pos[j] - ref_pos[i];
        if j != i && big_x.length_squared() <= r2 {
            // Scaled by the radius so the conditioning test below is unit-free.
            let xr = DVec3::from_array(D::to_xyz(big_x)) / radius;
            let xc = DVec3::from_array(D::to_xyz(pos[j] - pos[i])) / radius;
            a += outer(xr, xr);
            b += outer(xc, xr);
            n += 1;
        }
    });
    solve_map::<D>(a, b, n)
}

/// `F = b a⁻¹` from the sums `a = Σ X Xᵀ`, `b = Σ x Xᵀ` of `n` pairs, `None` when `a` is
/// singular to within 1e-6 of its scale (collinear or coplanar points) or `n < DIM`.
fn solve_map<D: Dim>(mut a: DMat3, mut b: DMat3, n: usize) -> Option<DMat3> {
    let trace = a.x_axis.x + a.y_axis.y + a.z_axis.z;
    if D::DIM == 2 {
        a.z_axis.z = 1.0;
        b.z_axis.z = 1.0;
    }
    let scale = (trace / D::DIM as f64).powi(D::DIM as i32);
    let det = a.determinant();
    if n < D::DIM || det.is_nan() || det <= 1e-6 * scale {
        return None;
    }
    Some(b * a.inverse())
}

/// The Green–Lagrange strain `E = ½(FᵀF − I)` of the map `F`: a finite-strain measure that a
/// rigid rotation leaves at zero, and that equals the small strain `sym(F) − I` to first order.
pub fn green_lagrange(f: DMat3) -> Tensor3 {
    let c = f.transpose() * f;
    let mut e = [[0.0; 3]; 3];
    for (r, row) in e.iter_mut().enumerate() {
        for (k, v) in row.iter_mut().enumerate() {
            *v = 0.5 * (c.col(k)[r] - if r == k { 1.0 } else { 0.0 });
        }
    }
    e
}

/// The homogeneous deformation of a box: the stretch of each axis, `diag(Lᵢ / Lᵢ⁰)`, from the
/// box `[lo0, hi0]` of the reference configuration to the box `[lo, hi]` now (walls, and the
/// packing's height where there is no top wall). An axis whose reference extent is not
/// positive keeps its length.
pub fn box_map<D: Dim>(reference: (D::Vector, D::Vector), now: (D::Vector, D::Vector)) -> DMat3 {
    let mut d = [1.0; 3];
    for (a, v) in d.iter_mut().enumerate().take(D::DIM) {
        let l0 = D::get(reference.1, a) - D::get(reference.0, a);
        let l = D::get(now.1, a) - D::get(now.0, a);
        if l0 > 0.0 && l > 0.0 {
            *v = l / l0;
        }
    }
    DMat3::from_diagonal(DVec3::from_array(d))
}

/// The least-squares affine map of every present grain's reference position to its current
/// one, about their centroids, `F = (Σ x Xᵀ)(Σ X Xᵀ)⁻¹`; identity when the grains do not
/// define one. Not the homogeneous deformation a band search should subtract when a band
/// spans much of the box (the fit absorbs the band's own shear); [`box_map`] is.
pub fn homogeneous_map<D: Dim>(ref_pos: &[D::Vector], pos: &[D::Vector], radius: &[f64]) -> DMat3 {
    let n = ref_pos.len().min(pos.len()).min(radius.len());
    let present = || (0..n).filter(|&k| radius[k] > 0.0);
    let count = present().count();
    if count == 0 {
        return DMat3::IDENTITY;
    }
    let xyz = |v: D::Vector| DVec3::from_array(D::to_xyz(v));
    let (c_ref, c_cur) = present().fold((DVec3::ZERO, DVec3::ZERO), |(a, b), k| {
        (a + xyz(ref_pos[k]), b + xyz(pos[k]))
    });
    let (c_ref, c_cur) = (c_ref / count as f64, c_cur / count as f64);
    // Scaled by the spread of the reference so the conditioning test is unit-free.
    let spread = present()
        .map(|k| (xyz(ref_pos[k]) - c_ref).length_squared())
        .sum::<f64>()
        .sqrt()
        .max(f64::MIN_POSITIVE);
    let (mut a, mut b) = (DMat3::ZERO, DMat3::ZERO);
    for k in present() {
        let xr = (xyz(ref_pos[k]) - c_ref) / spread;
        let xc = (xyz(pos[k]) - c_cur) / spread;
        a += outer(xr, xr);
        b += outer(xc, xr);
    }
    solve_map::<D>(a, b, count).unwrap_or(DMat3::IDENTITY)
}

/// The per-grain strain of one field, fitted once: the total strain and the non-affine strain
/// that the band search reads.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GrainStrains {
    /// Green–Lagrange strain of each grain's fitted map `F` (None where there is no fit).
    pub total: Vec<Option<Tensor3>>,
    /// Green–Lagrange strain of `F F_h⁻¹`: each grain's deformation relative to the
    /// homogeneous deformation `F_h` given (a run's: [`box_map`]; None where there is no fit).
    pub non_affine: Vec<Option<Tensor3>>,
    /// The homogeneous map `F_h`, `[row][column]` (2D: `[2][2] = 1`).
    pub homogeneous: [[f64; 3]; 3],
}

/// Fitted maps of the grains chosen by `select` (None elsewhere and where degenerate).
fn maps_where<D: Dim>(
    ref_pos: &[D::Vector],
    pos: &[D::Vector],
    radius: &[f64],
    neighbourhood: f64,
    select: impl Fn(usize) -> bool + Sync,
) -> Vec<Option<DMat3>> {
    let n = ref_pos.len().min(pos.len()).min(radius.len());
    let present = |k: usize| k < n && radius[k] > 0.0;
    let cells = CellList::<D>::new(&ref_pos[..n], present, neighbourhood);
    // Each grain's fit reads only the positions: in parallel on the run's threads, the same
    // numbers on any number of them.
    (0..n)
        .into_par_iter()
        .map(|i| {
            let wanted = present(i) && select(i) && neighbourhood > 0.0;
            if wanted {
                fit_map(ref_pos, pos, &cells, i, neighbourhood)
            } else {
                None
            }
        })
        .collect()
}

/// Total strain tensors of the grains chosen by `select`.
fn strains_where<D: Dim>(
    ref_pos: &[D::Vector],
    pos: &[D::Vector],
    radius: &[f64],
    neighbourhood: f64,
    select: impl Fn(usize) -> bool + Sync,
) -> Vec<Option<Tensor3>> {
    maps_where::<D>(ref_pos, pos, radius, neighbourhood, select)
        .into_iter()
        .map(|f| f.map(green_lagrange))
        .collect()
}

/// Green–Lagrange strain tensor of every grain (3×3, zero out-of-plane row in 2D), from the
/// best-fit affine map of its neighbours within `neighbourhood` in the reference configuration.
pub fn strain_tensors<D: Dim>(
    ref_pos: &[D::Vector],
    pos: &[D::Vector],
    radius: &[f64],
    neighbourhood: f64,
) -> Vec<Option<Tensor3>> {
    strains_where::<D>(ref_pos, pos, radius, neighbourhood, |_| true)
}

/// The total and the non-affine strain of every grain (see [`GrainStrains`]) relative to the
/// homogeneous deformation `fh`, from one fit.
pub fn grain_strains<D: Dim>(
    ref_pos: &[D::Vector],
    pos: &[D::Vector],
    radius: &[f64],
    neighbourhood: f64,
    fh: DMat3,
) -> GrainStrains {
    let maps = maps_where::<D>(ref_pos, pos, radius, neighbourhood, |_| true);
    let inv = if fh.determinant().abs() > 0.0 {
        fh.inverse()
    } else {
        DMat3::IDENTITY
    };
    GrainStrains {
        total: maps.iter().map(|f| f.map(green_lagrange)).collect(),
        non_affine: maps
            .iter()
            .map(|f| f.map(|f| green_lagrange(f * inv)))
            .collect(),
        homogeneous: [0, 1, 2].map(|r| [0, 1, 2].map(|c| fh.col(c)[r])),
    }
}

/// The non-affine strain tensors alone ([`GrainStrains::non_affine`]) relative to `fh`.
pub fn non_affine_tensors<D: Dim>(
    ref_pos: &[D::Vector],
    pos: &[D::Vector],
    radius: &[f64],
    neighbourhood: f64,
    fh: DMat3,
) -> Vec<Option<Tensor3>> {
    grain_strains::<D>(ref_pos, pos, radius, neighbourhood, fh).non_affine
}

/// γmax of every grain in the plane `x`–vertical (NaN where there is no fit).
pub fn grain_max_shear<D: Dim>(
    ref_pos: &[D::Vector],
    pos: &[D::Vector],
    radius: &[f64],
    neighbourhood: f64,
) -> Vec<f64> {
    let plane = [0, D::VERTICAL];
    let eps = strain_tensors::<D>(ref_pos, pos, radius, neighbourhood);
    eps.iter()
        .map(|e| e.map_or(f64::NAN, |e| max_shear_strain(&e, plane)))
        .collect()
}

/// Radius of the strain fit in mean grain diameters, in 2D: the neighbourhood of
/// [`grain_shear`] and of the strain map in a 2D run. Chosen by the noise and resolution test
/// in `tests/bands.rs`: the smallest radius, in steps of half a diameter, whose non-affine
/// γmax under a grain-scale noise of 0.02 d̄ per grain has its mean and its scatter below a
/// third of 0.01 (the strain of a weak band), and which resolves a band 6 grains wide within a
/// grain.
pub const STRAIN_FIT_DIAMETERS_2D: f64 = 2.5;

/// Radius of the strain fit in mean grain diameters, in 3D, chosen by the same test in 3D.
/// It is larger than in 2D although a sphere holds more neighbours than a circle: the 3D
/// maximum shear is the largest over every plane, so the same noise raises it more.
pub const STRAIN_FIT_DIAMETERS_3D: f64 = 3.0;

/// The strain fit's radius in mean diameters for a dimension (2 or 3).
pub const fn strain_fit_diameters(dim: usize) -> f64 {
    if dim == 3 {
        STRAIN_FIT_DIAMETERS_3D
    } else {
        STRAIN_FIT_DIAMETERS_2D
    }
}

/// Maximum shear strain of the full 3D tensor: `(ε₁ − ε₃)/2`, half the difference of its
/// largest and smallest principal strains (eigenvalues by the trigonometric solution of the
/// characteristic cubic).
pub fn max_shear_3d(eps: &Tensor3) -> f64 {
    let off = eps[0][1].powi(2) + eps[0][2].powi(2) + eps[1][2].powi(2);
    let q = (eps[0][0] + eps[1][1] + eps[2][2]) / 3.0;
    let p2 = (0..3).map(|a| (eps[a][a] - q).powi(2)).sum::<f64>() + 2.0 * off;
    let p = (p2 / 6.0).sqrt();
    if p.is_nan() || p <= 0.0 {
        return 0.0;
    }
    let b = |r: usize, c: usize| (eps[r][c] - if r == c { q } else { 0.0 }) / p;
    let det = b(0, 0) * (b(1, 1) * b(2, 2) - b(1, 2) * b(2, 1))
        - b(0, 1) * (b(1, 0) * b(2, 2) - b(1, 2) * b(2, 0))
        + b(0, 2) * (b(1, 0) * b(2, 1) - b(1, 1) * b(2, 0));
    let phi = (0.5 * det).clamp(-1.0, 1.0).acos() / 3.0;
    let e1 = q + 2.0 * p * phi.cos();
    let e3 = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    0.5 * (e1 - e3)
}

/// The maximum shear strain of every grain's non-affine strain ([`GrainStrains::non_affine`]),
/// as the band measurement reads it: in 2D the in-plane γmax, in 3D [`max_shear_3d`] (NaN
/// where there is no fit). `fit_diameters` is the neighbourhood in mean diameters of the
/// present grains, `fh` the homogeneous deformation.
pub fn grain_shear<D: Dim>(
    ref_pos: &[D::Vector],
    pos: &[D::Vector],
    radius: &[f64],
    fit_diameters: f64,
    fh: DMat3,
) -> Vec<f64> {
    let present: Vec<f64> = radius.iter().copied().filter(|&r| r > 0.0).collect();
    let mean_d = 2.0 * present.iter().sum::<f64>() / present.len().max(1) as f64;
    let eps = non_affine_tensors::<D>(ref_pos, pos, radius, fit_diameters * mean_d, fh);
    eps.iter()
        .map(|e| e.map_or(f64::NAN, |e| shear_measure::<D>(&e)))
        .collect()
}

/// The band measurement's shear measure of a tensor: 2D the in-plane γmax, 3D [`max_shear_3d`].
pub fn shear_measure<D: Dim>(e: &Tensor3) -> f64 {
    if D::DIM == 2 {
        max_shear_strain(e, [0, 1])
    } else {
        max_shear_3d(e)
    }
}

/// An empty grid over `[lo, hi]` in `plane`, `cells_across` cells across the horizontal and
/// near-square cells.
fn empty_grid(lo: [f64; 2], hi: [f64; 2], cells_across: usize, plane: [usize; 2]) -> StrainGrid {
    let ext = [hi[0] - lo[0], hi[1] - lo[1]];
    let mut grid = StrainGrid {
        origin: lo,
        plane,
        ..StrainGrid::default()
    };
    if !(ext[0] > 0.0 && ext[1] > 0.0) || cells_across == 0 {
        return grid;
    }
    grid.nx = cells_across;
    grid.ny = ((ext[1] / (ext[0] / cells_across as f64)).round() as usize).max(1);
    grid.cell = [ext[0] / grid.nx as f64, ext[1] / grid.ny as f64];
    grid.values = vec![f64::NAN; grid.nx * grid.ny];
    grid
}

/// Average `(point, value)` samples per cell; cells without samples stay NaN.
fn average_into(grid: &mut StrainGrid, samples: impl Iterator<Item = ([f64; 2], f64)>) {
    let mut sum = vec![0.0; grid.values.len()];
    let mut count = vec![0u32; grid.values.len()];
    for (p, v) in samples {
        let fx = ((p[0] - grid.origin[0]) / grid.cell[0]).floor();
        let fy = ((p[1] - grid.origin[1]) / grid.cell[1]).floor();
        if fx < 0.0 || fy < 0.0 || fx >= grid.nx as f64 || fy >= grid.ny as f64 || !v.is_finite() {
            continue;
        }
        let k = fy as usize * grid.nx + fx as usize;
        sum[k] += v;
        count[k] += 1;
    }
    for ((v, s), c) in grid.values.iter_mut().zip(sum).zip(count) {
        if c > 0 {
            *v = s / c as f64;
        }
    }
}

/// Fill NaN cells from the nearest filled cell (8-connected breadth-first search from all
/// filled cells at once), at most `max_steps` cells away.
fn fill_holes(grid: &mut StrainGrid, max_steps: usize) {
    let (nx, ny) = (grid.nx, grid.ny);
    let mut dist = vec![usize::MAX; nx * ny];
    let mut queue = VecDeque::new();
    for (k, v) in grid.values.iter().enumerate() {
        if v.is_finite() {
            dist[k] = 0;
            queue.push_back(k);
        }
    }
    while let Some(k) = queue.pop_front() {
        if dist[k] >= max_steps {
            continue;
        }
        let (x, y) = ((k % nx) as isize, (k / nx) as isize);
        for (dx, dy) in NEIGHBOURS_8 {
            let (u, w) = (x + dx, y + dy);
            if u < 0 || w < 0 || u >= nx as isize || w >= ny as isize {
                continue;
            }
            let m = w as usize * nx + u as usize;
            if dist[m] == usize::MAX {
                dist[m] = dist[k] + 1;
                grid.values[m] = grid.values[k];
                queue.push_back(m);
            }
        }
    }
}

/// Offsets of the 8 neighbours of a grid cell.
pub(crate) const NEIGHBOURS_8: [(isize, isize); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// The γmax field of the displacement from `ref_pos` to `pos`, rasterised over the box
/// `[lo, hi]` in the plane `x`–vertical with `cells_across` cells across the horizontal (see
/// the module docs for the definition). In 3D the slice is the slab `|y − y_mid| ≤
/// neighbourhood`.
pub fn strain_field<D: Dim>(
    ref_pos: &[D::Vector],
    pos: &[D::Vector],
    radius: &[f64],
    lo: D::Vector,
    hi: D::Vector,
    cells_across: usize,
    neighbourhood: f64,
) -> StrainGrid {
    let slice = (D::DIM == 3).then_some(SLICES_3D[0]);
    let grids = fields::<D>(
        ref_pos,
        pos,
        radius,
        (lo, hi),
        cells_across,
        neighbourhood,
        &[slice],
    );
    grids.into_iter().next().unwrap_or_default()
}

/// The γmax map [`strain_field`] draws, from tensors already fitted ([`strain_tensors`] with
/// the same `neighbourhood`): the same grid, without fitting the tensors a second time when the
/// band measurement needs them too.
pub fn strain_field_of<D: Dim>(
    eps: &[Option<Tensor3>],
    pos: &[D::Vector],
    radius: &[f64],
    (lo, hi): (D::Vector, D::Vector),
    cells_across: usize,
    neighbourhood: f64,
) -> StrainGrid {
    let slice = (D::DIM == 3).then_some(SLICES_3D[0]);
    rasterise::<D>(eps, pos, radius, lo, hi, cells_across, neighbourhood, slice)
}

/// The γmax map of one vertical slice of a 3D box, `(axis normal to it, position as a
/// fraction of the box along it)`, from tensors already fitted (as [`strain_field_of`], which
/// gives the slice `(1, 0.5)`): the grains of the slab `±neighbourhood` about it.
pub fn strain_slice_of<D: Dim>(
    eps: &[Option<Tensor3>],
    pos: &[D::Vector],
    radius: &[f64],
    (lo, hi): (D::Vector, D::Vector),
    cells_across: usize,
    neighbourhood: f64,
    slice: (usize, f64),
) -> StrainGrid {
    let slice = (D::DIM == 3).then_some(slice);
    rasterise::<D>(eps, pos, radius, lo, hi, cells_across, neighbourhood, slice)
}

/// The slices [`strain_slices`] takes in 3D: `(axis normal to the slice, position as a
/// fraction of the box along it)`. Three x–z slices (normal y) and three y–z slices (normal
/// x), at a quarter, half and three quarters of the box; the x–z mid-plane, which
/// [`strain_field`] gives and the recording shows, comes first.
pub const SLICES_3D: [(usize, f64); 6] = [
    (1, 0.5),
    (1, 0.25),
    (1, 0.75),
    (0, 0.5),
    (0, 0.25),
    (0, 0.75),
];

/// The γmax field in several vertical slices. 2D: the one plane, as [`strain_field`]. 3D: the
/// slices of [`SLICES_3D`], each through the grains of the slab `±neighbourhood` about it
/// (x–z slices in the plane `[0, 2]`, y–z slices in `[1, 2]`). The strain tensors are fitted
/// once, for the grains in any slab.
pub fn strain_slices<D: Dim>(
    ref_pos: &[D::Vector],
    pos: &[D::Vector],
    radius: &[f64],
    lo: D::Vector,
    hi: D::Vector,
    cells_across: usize,
    neighbourhood: f64,
) -> Vec<StrainGrid> {
    let slices: Vec<Option<(usize, f64)>> = if D::DIM == 2 {
        vec![None]
    } else {
        SLICES_3D.iter().copied().map(Some).collect()
    };
    fields::<D>(
        ref_pos,
        pos,
        radius,
        (lo, hi),
        cells_across,
        neighbourhood,
        &slices,
    )
}

/// The γmax grids of `slices` (`None`: the whole 2D plane), the strain tensors fitted once for
/// the grains any of them holds.
fn fields<D: Dim>(
    ref_pos: &[D::Vector],
    pos: &[D::Vector],
    radius: &[f64],
    (lo, hi): (D::Vector, D::Vector),
    cells_across: usize,
    neighbourhood: f64,
    slices: &[Option<(usize, f64)>],
) -> Vec<StrainGrid> {
    let eps = strains_where::<D>(ref_pos, pos, radius, neighbourhood, |k| {
        slices
            .iter()
            .any(|s| s.is_none_or(|s| in_slab::<D>(pos[k], lo, hi, s, neighbourhood)))
    });
    slices
        .iter()
        .map(|&s| rasterise::<D>(&eps, pos, radius, lo, hi, cells_across, neighbourhood, s))
        .collect()
}

/// Whether `p` lies in the slab `±half` about the slice `(axis, fraction)` of `[lo, hi]`.
fn in_slab<D: Dim>(
    p: D::Vector,
    lo: D::Vector,
    hi: D::Vector,
    slice: (usize, f64),
    half: f64,
) -> bool {
    let (axis, f) = slice;
    let at = D::get(lo, axis) + f * (D::get(hi, axis) - D::get(lo, axis));
    (D::get(p, axis) - at).abs() <= half
}

/// Rasterise the γmax of the grains of one slice (all grains in 2D) on a grid over the box.
#[allow(clippy::too_many_arguments)]
fn rasterise<D: Dim>(
    eps: &[Option<Tensor3>],
    pos: &[D::Vector],
    radius: &[f64],
    lo: D::Vector,
    hi: D::Vector,
    cells_across: usize,
    neighbourhood: f64,
    slice: Option<(usize, f64)>,
) -> StrainGrid {
    let plane = match slice {
        Some((0, _)) => [1, D::VERTICAL],
        _ => [0, D::VERTICAL],
    };
    let corner = |v: D::Vector| [D::get(v, plane[0]), D::get(v, plane[1])];
    let mut grid = empty_grid(corner(lo), corner(hi), cells_across, plane);
    grid.slice_coord =
        slice.map(|(axis, f)| D::get(lo, axis) + f * (D::get(hi, axis) - D::get(lo, axis)));
    if grid.values.is_empty() {
        return grid;
    }
    let samples = eps.iter().enumerate().filter_map(|(k, e)| {
        let inside = slice.is_none_or(|s| in_slab::<D>(pos[k], lo, hi, s, neighbourhood));
        e.filter(|_| inside)
            .map(|e| (corner(pos[k]), max_shear_strain(&e, plane)))
    });
    average_into(&mut grid, samples);
    let d_max = 2.0 * radius.iter().copied().fold(0.0, f64::max);
    let steps = (d_max / grid.cell[0].min(grid.cell[1])).ceil() as usize + 1;
    fill_holes(&mut grid, steps);
    grid
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{D2, D3};
    use glam::{DVec2, DVec3};

    fn rng(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// A jittered square arrangement of unit-diameter grains filling `[0, n]²`.
    fn packing_2d(n: usize) -> (Vec<DVec2>, Vec<f64>) {
        let mut r = rng(7);
        let pos = (0..n * n)
            .map(|k| {
                let (x, y) = ((k % n) as f64 + 0.5, (k / n) as f64 + 0.5);
                DVec2::new(x + 0.2 * (r() - 0.5), y + 0.2 * (r() - 0.5))
            })
            .collect();
        (pos, vec![0.5; n * n])
    }

    fn field_2d(map: impl Fn(DVec2) -> DVec2) -> StrainGrid {
        let (pos, radius) = packing_2d(30);
        let current: Vec<DVec2> = pos.iter().map(|&p| map(p)).collect();
        strain_field::<D2>(
            &pos,
            &current,
            &radius,
            DVec2::ZERO,
            DVec2::splat(30.0),
            15,
            3.0,
        )
    }

    /// Green–Lagrange strain of simple shear `ux = γ y`: `E = [[0, γ/2], [γ/2, γ²/2]]`, whose
    /// Mohr radius is `√((γ²/4)² + (γ/2)²)`.
    fn simple_shear_gamma_max(gamma: f64) -> f64 {
        ((gamma * gamma / 4.0).powi(2) + (gamma / 2.0).powi(2)).sqrt()
    }

    #[test]
    fn simple_shear_gives_its_finite_strain_everywhere() {
        let gamma = 0.02;
        let grid = field_2d(|p| DVec2::new(p.x + gamma * p.y, p.y));
        assert_eq!((grid.nx, grid.ny), (15, 15));
        let want = simple_shear_gamma_max(gamma);
        assert!(
            grid.values.iter().all(|v| (v - want).abs() < 1e-12),
            "{:?}",
            grid.values
        );
    }

    #[test]
    fn green_lagrange_is_zero_for_a_rotation_and_exact_for_stretch() {
        let t: f64 = 0.4;
        let rot = DMat3::from_rotation_z(t);
        let e = green_lagrange(rot);
        assert!(e.iter().flatten().all(|v| v.abs() < 1e-15), "{e:?}");
        // The small strain sym(R) − I of the same rotation is (cos t − 1) = −0.079 on the
        // diagonal: what a finite-strain measure removes.
        let stretch = DMat3::from_diagonal(DVec3::new(1.0, 1.0, 0.75));
        let e = green_lagrange(stretch);
        assert!((e[2][2] - 0.5 * (0.5625 - 1.0)).abs() < 1e-15 && e[0][0] == 0.0);
    }

    #[test]
    fn the_homogeneous_map_is_recovered_and_an_affine_field_has_no_non_affine_strain() {
        let (pos, radius) = packing_2d(20);
        // Zero lateral strain at 25 % with a slight tilt: an affine map, F = [[1, 0.03], [0, 0.75]].
        let current: Vec<DVec2> = pos
            .iter()
            .map(|p| DVec2::new(p.x + 0.03 * p.y + 1.0, 0.75 * p.y - 2.0))
            .collect();
        let fit = homogeneous_map::<D2>(&pos, &current, &radius);
        let s = grain_strains::<D2>(&pos, &current, &radius, 3.0, fit);
        let f = s.homogeneous;
        assert!(
            (f[0][0] - 1.0).abs() < 1e-12 && (f[0][1] - 0.03).abs() < 1e-12,
            "{f:?}"
        );
        assert!(
            f[1][0].abs() < 1e-12 && (f[1][1] - 0.75).abs() < 1e-12,
            "{f:?}"
        );
        assert!(f[2][2] == 1.0, "{f:?}");
        let total: Vec<f64> = s
            .total
            .iter()
            .flatten()
            .map(|e| max_shear_strain(e, [0, 1]))
            .collect();
        assert!(
            total.iter().all(|g| *g > 0.1),
            "the compaction is in the total strain"
        );
        for e in s.non_affine.iter().flatten() {
            assert!(e.iter().flatten().all(|v| v.abs() < 1e-12), "{e:?}");
        }
        // In 3D likewise.
        let n = 8;
        let p3: Vec<DVec3> = (0..n * n * n)
            .map(|k| DVec3::new((k % n) as f64, ((k / n) % n) as f64, (k / (n * n)) as f64))
            .map(|c| {
                c + DVec3::new(
                    0.1 * (c.y * 1.3).sin(),
                    0.1 * (c.z * 0.7).cos(),
                    0.1 * (c.x * 2.1).sin(),
                )
            })
            .collect();
        let c3: Vec<DVec3> = p3
            .iter()
            .map(|p| DVec3::new(p.x, p.y + 0.02 * p.x, 0.75 * p.z))
            .collect();
        let r3 = vec![0.5; p3.len()];
        let s3 = grain_strains::<D3>(&p3, &c3, &r3, 2.0, homogeneous_map::<D3>(&p3, &c3, &r3));
        assert!(
            (s3.homogeneous[2][2] - 0.75).abs() < 1e-12
                && (s3.homogeneous[1][0] - 0.02).abs() < 1e-12
        );
        assert!(
            s3.non_affine
                .iter()
                .flatten()
                .all(|e| e.iter().flatten().all(|v| v.abs() < 1e-12))
        );
        // Nothing present: the identity.
        assert_eq!(homogeneous_map::<D2>(&[], &[], &[]), DMat3::IDENTITY);
    }

    #[test]
    fn the_box_map_is_the_stretch_of_each_axis() {
        let (lo, hi) = (DVec2::new(0.0, 0.0), DVec2::new(2.0, 4.0));
        let f = box_map::<D2>((lo, hi), (DVec2::new(0.5, 0.0), DVec2::new(2.5, 3.0)));
        assert_eq!(f, DMat3::from_diagonal(DVec3::new(1.0, 0.75, 1.0)));
        let f = box_map::<D3>(
            (DVec3::ZERO, DVec3::new(1.0, 2.0, 4.0)),
            (DVec3::ZERO, DVec3::new(1.0, 2.0, 3.0)),
        );
        assert_eq!(f, DMat3::from_diagonal(DVec3::new(1.0, 1.0, 0.75)));
        // A degenerate reference keeps the length.
        let f = box_map::<D2>((lo, lo), (lo, hi));
        assert_eq!(f, DMat3::IDENTITY);
    }

    #[test]
    fn rotation_and_isotropic_compression_give_no_shear() {
        let t: f64 = 0.01;
        let rot =
            field_2d(|p| DVec2::new(t.cos() * p.x - t.sin() * p.y, t.sin() * p.x + t.cos() * p.y));
        assert!(rot.values.iter().all(|v| v.abs() < 1e-12));
        let comp = field_2d(|p| p * 0.98);
        assert!(comp.values.iter().all(|v| v.abs() < 1e-12));
    }

    #[test]
    fn strain_tensor_convention() {
        let (pos, radius) = packing_2d(10);
        let current: Vec<DVec2> = pos
            .iter()
            .map(|p| DVec2::new(p.x * 1.01, p.y + 0.04 * p.x))
            .collect();
        let eps = strain_tensors::<D2>(&pos, &current, &radius, 3.0);
        let e = eps[55].expect("interior grain has a fit");
        // F = [[1.01, 0], [0.04, 1]]: E = ½(FᵀF − I) = [[(1.01² + 0.04² − 1)/2, 0.02], [0.02, 0]].
        let exx = 0.5 * (1.01f64.powi(2) + 0.04f64.powi(2) - 1.0);
        assert!((e[0][0] - exx).abs() < 1e-12 && e[1][1].abs() < 1e-12);
        assert!((e[0][1] - 0.02).abs() < 1e-12 && e[2][2].abs() < 1e-12);
        let g = grain_max_shear::<D2>(&pos, &current, &radius, 3.0);
        assert!((g[55] - ((exx / 2.0).powi(2) + 0.02f64.powi(2)).sqrt()).abs() < 1e-12);
        // A lone grain has no fit.
        assert!(strain_tensors::<D2>(&pos[..1], &current[..1], &radius[..1], 3.0)[0].is_none());
    }

    #[test]
    fn free_surface_stays_empty_and_holes_are_filled() {
        // Grains fill only the lower half of the box; one interior grain is removed.
        let (pos, mut radius) = packing_2d(20);
        radius[10 * 20 / 2 + 5] = 0.0;
        let grid = strain_field::<D2>(
            &pos,
            &pos,
            &radius,
            DVec2::ZERO,
            DVec2::new(20.0, 40.0),
            40,
            3.0,
        );
        assert_eq!((grid.nx, grid.ny), (40, 80));
        for iy in 0..grid.ny {
            for ix in 0..grid.nx {
                let y = grid.centre(ix, iy)[1];
                if y < 20.0 {
                    assert!(grid.get(ix, iy).abs() < 1e-12, "hole at {ix} {iy}");
                } else if y > 25.0 {
                    assert!(grid.get(ix, iy).is_nan());
                }
            }
        }
    }

    #[test]
    fn three_d_slice_reports_the_xz_plane() {
        let (n, mut r) = (12, rng(3));
        let pos: Vec<DVec3> = (0..n * n * n)
            .map(|k| {
                let c = DVec3::new((k % n) as f64, ((k / n) % n) as f64, (k / (n * n)) as f64);
                c + DVec3::splat(0.5) + DVec3::new(r() - 0.5, r() - 0.5, r() - 0.5) * 0.2
            })
            .collect();
        let radius = vec![0.5; pos.len()];
        let (lo, hi) = (DVec3::ZERO, DVec3::splat(n as f64));
        let gamma = 0.01;
        let xz: Vec<DVec3> = pos
            .iter()
            .map(|p| DVec3::new(p.x + gamma * p.z, p.y, p.z))
            .collect();
        let grid = strain_field::<D3>(&pos, &xz, &radius, lo, hi, 6, 3.0);
        assert_eq!(grid.plane, [0, 2]);
        assert_eq!(grid.slice_coord, Some(6.0));
        let want = simple_shear_gamma_max(gamma);
        assert!(grid.values.iter().all(|v| (v - want).abs() < 1e-12));
        // Shear in the x–y plane has no x–z component.
        let xy: Vec<DVec3> = pos
            .iter()
            .map(|p| DVec3::new(p.x + gamma * p.y, p.y, p.z))
            .collect();
        let grid = strain_field::<D3>(&pos, &xy, &radius, lo, hi, 6, 3.0);
        assert!(grid.values.iter().all(|v| v.abs() < 1e-12));
        // The map from tensors fitted once for every grain is the same map, bit for bit.
        let wavy: Vec<DVec3> = pos
            .iter()
            .map(|p| *p + DVec3::new(0.02 * (p.z * 0.7).sin(), 0.0, 0.01 * (p.x * 0.5).cos()))
            .collect();
        let eps = strain_tensors::<D3>(&pos, &wavy, &radius, 3.0);
        assert_eq!(
            strain_field_of::<D3>(&eps, &wavy, &radius, (lo, hi), 6, 3.0),
            strain_field::<D3>(&pos, &wavy, &radius, lo, hi, 6, 3.0)
        );
        let (p2, r2) = packing_2d(20);
        let c2: Vec<DVec2> = p2
            .iter()
            .map(|p| *p + DVec2::new(0.03 * (p.y * 0.4).sin(), 0.0))
            .collect();
        let (lo2, hi2) = (DVec2::ZERO, DVec2::splat(20.0));
        let e2 = strain_tensors::<D2>(&p2, &c2, &r2, 3.0);
        assert_eq!(
            strain_field_of::<D2>(&e2, &c2, &r2, (lo2, hi2), 10, 3.0),
            strain_field::<D2>(&p2, &c2, &r2, lo2, hi2, 10, 3.0)
        );
    }

    #[test]
    fn max_shear_3d_of_known_tensors() {
        // Principal strains 0.03, −0.01, 0.005 rotated about z by 30°: (0.03 + 0.01)/2.
        let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        let (a, b) = (0.03, -0.01);
        let eps = [
            [a * c * c + b * s * s, (a - b) * c * s, 0.0],
            [(a - b) * c * s, a * s * s + b * c * c, 0.0],
            [0.0, 0.0, 0.005],
        ];
        assert!((max_shear_3d(&eps) - 0.02).abs() < 1e-12);
        // Simple shear γ = 0.1 in x–z: γ/2; isotropic: 0.
        let shear = [[0.0, 0.0, 0.05], [0.0, 0.0, 0.0], [0.05, 0.0, 0.0]];
        assert!((max_shear_3d(&shear) - 0.05).abs() < 1e-12);
        let iso = [[0.01, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.01]];
        assert_eq!(max_shear_3d(&iso), 0.0);
    }

    #[test]
    fn bilinear_sampling() {
        let grid = StrainGrid {
            nx: 2,
            ny: 2,
            origin: [0.0, 0.0],
            cell: [1.0, 1.0],
            values: vec![0.0, 1.0, 2.0, 3.0],
            plane: [0, 1],
            slice_coord: None,
        };
        assert_eq!(grid.sample([1.0, 1.0]), Some(1.5));
        assert_eq!(grid.sample([0.5, 0.5]), Some(0.0));
        assert_eq!(grid.sample([0.2, 0.5]), Some(0.0));
        assert_eq!(grid.sample([2.5, 0.5]), None);
    }
}
