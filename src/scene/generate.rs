//! Where grains come from: seeded random placement, CSV files, explicit lists.

use std::path::Path;

/// A grain before it enters a world: `[x, y, z]` (z = 0 in 2D), radius, velocity, spin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrainInit {
    /// Centre (m).
    pub pos: [f64; 3],
    /// Radius at placement (m).
    pub r: f64,
    /// Final radius after formation (m): `r / initial_scale`.
    pub r_final: f64,
    /// Velocity (m/s).
    pub vel: [f64; 3],
    /// Spin (rad/s; only `[0]` in 2D).
    pub spin: [f64; 3],
    /// Rotation blocked.
    pub blocked: bool,
}

/// A small, fast, seedable generator (SplitMix64): the same seed gives the same packing on
/// every machine, with no dependence on a crate's stream stability across versions.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// Seeded generator.
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// The most cells the grid of [`random_placement`] may have for `count` grains: 16 per grain
/// plus 2^20 (a packing at random-placement density needs about 1.6 per grain; each cell costs
/// 24 bytes, so the limit keeps the grid within a few hundred bytes per grain).
pub fn placement_cell_limit(count: usize) -> f64 {
    16.0 * count as f64 + (1u64 << 20) as f64
}

/// The cells of [`random_placement`]'s grid over a box of `size` for grains of final radius up
/// to `r_max` placed at `scale`: one cell per 2 r_max scale along each axis (at least one).
/// A float, so that no box can overflow it (never NaN: each factor is at least 1).
pub fn placement_cells(r_max: f64, scale: f64, size: &[f64]) -> f64 {
    let h = 2.0 * r_max * scale;
    size.iter().map(|&s| (s / h).floor().max(1.0)).product()
}

/// Place `count` grains with final radii uniform in [r_min, r_max], scaled by `scale`, at
/// random non-overlapping positions inside `size` (walls at 0 and `size`). Largest first, so
/// the hard ones go in while there is room. A box whose grid would exceed
/// [`placement_cell_limit`] is an error (the scene's validation reports it first).
pub fn random_placement(
    count: usize,
    r_min: f64,
    r_max: f64,
    scale: f64,
    size: &[f64],
    rng: &mut Rng,
) -> Result<Vec<GrainInit>, String> {
    let dim = size.len();
    let mut finals: Vec<f64> = (0..count)
        .map(|_| rng.range(r_min, r_max.max(r_min)))
        .collect();
    finals.sort_by(|a, b| b.total_cmp(a));
    let cells = placement_cells(r_max, scale, size);
    if cells > placement_cell_limit(count) {
        return Err(format!(
            "the box would need a placement grid of {cells:.3e} cells, more than the {:.0} allowed for {count} grains",
            placement_cell_limit(count)
        ));
    }
    let h = 2.0 * r_max * scale;
    let dims: Vec<usize> = size
        .iter()
        .map(|&s| ((s / h).floor() as usize).max(1))
        .collect();
    let cells: usize = dims.iter().product();
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); cells];
    let mut out: Vec<GrainInit> = Vec::with_capacity(count);
    let cell_of = |p: &[f64; 3]| -> [usize; 3] {
        let mut c = [0; 3];
        for a in 0..dim {
            c[a] = ((p[a] / size[a] * dims[a] as f64) as usize).min(dims[a] - 1);
        }
        c
    };
    let flat = |c: [usize; 3]| -> usize {
        let mut i = 0;
        for a in (0..dim).rev() {
            i = i * dims[a] + c[a];
        }
        i
    };
    for &rf in &finals {
        let r = rf * scale;
        let mut placed = false;
        for _ in 0..20_000 {
            let mut p = [0.0; 3];
            for a in 0..dim {
                p[a] = rng.range(r, size[a] - r);
            }
            let c = cell_of(&p);
            let mut ok = true;
            let lo = |a: usize| if a < dim { c[a].saturating_sub(1) } else { 0 };
            let hi = |a: usize| {
                if a < dim {
                    (c[a] + 1).min(dims[a] - 1)
                } else {
                    0
                }
            };
            'search: for z in lo(2)..=hi(2) {
                for y in lo(1)..=hi(1) {
                    for x in lo(0)..=hi(0) {
                        for &g in &grid[flat([x, y, z])] {
                            let q = &out[g as usize];
                            let d2: f64 = (0..dim).map(|a| (q.pos[a] - p[a]).powi(2)).sum();
                            if d2 < (q.r + r) * (q.r + r) {
                                ok = false;
                                break 'search;
                            }
                        }
                    }
                }
            }
            if ok {
                grid[flat(c)].push(out.len() as u32);
                out.push(GrainInit {
                    pos: p,
                    r,
                    r_final: rf,
                    vel: [0.0; 3],
                    spin: [0.0; 3],
                    blocked: false,
                });
                placed = true;
                break;
            }
        }
        if !placed {
            return Err(format!(
                "could place only {} of {count} grains without overlap; use fewer grains, a larger box or a smaller grains.initial_scale",
                out.len()
            ));
        }
    }
    Ok(out)
}

/// Centres closer than this fraction of the smaller radius count as the same position.
pub const COINCIDENT: f64 = 1e-9;

/// The first grain (in order) whose centre lies within [`COINCIDENT`] of the smaller radius of
/// an earlier grain's centre, as `(earlier, later)` indices. Such grains never get a contact
/// (coincident centres have no normal) or get an absurd one (a normal from rounding). Grains
/// are binned on a grid of cells [`COINCIDENT`] × the largest radius wide, so each is compared
/// with those in its 3³ cells only.
pub fn coincident(points: &[([f64; 3], f64)]) -> Option<(usize, usize)> {
    let r_max = points.iter().map(|p| p.1).fold(0.0, f64::max);
    let cell = COINCIDENT * r_max;
    if !(cell > 0.0 && cell.is_finite()) {
        return None;
    }
    // Coordinates beyond ±9e18 cells saturate into the edge cells: still compared exactly.
    let key = |p: &[f64; 3]| p.map(|x| (x / cell).floor() as i64);
    let mut grid: std::collections::HashMap<[i64; 3], Vec<usize>> = Default::default();
    for (k, (p, r)) in points.iter().enumerate() {
        let c = key(p);
        for dz in -1..=1i64 {
            for dy in -1..=1i64 {
                for dx in -1..=1i64 {
                    let n = [
                        c[0].saturating_add(dx),
                        c[1].saturating_add(dy),
                        c[2].saturating_add(dz),
                    ];
                    for &j in grid.get(&n).into_iter().flatten() {
                        let (q, rq) = &points[j];
                        let d2: f64 = (0..3).map(|a| (p[a] - q[a]).powi(2)).sum();
                        let tol = COINCIDENT * r.min(*rq);
                        if d2 < tol * tol {
                            return Some((j, k));
                        }
                    }
                }
            }
        }
        grid.entry(c).or_default().push(k);
    }
    None
}

/// Read grains from a CSV file with a header naming the columns `x,y,z,r` (any order, extra
/// columns ignored; `z` may be left out in 2D). Returns `[x, y, z, r]` rows. Two grains at the
/// same position ([`coincident`]) are an error naming both lines.
pub fn read_csv(path: &Path, dim: usize) -> Result<Vec<[f64; 4]>, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let (_, header) = lines
        .next()
        .ok_or_else(|| format!("{} is empty: expected a header `x,y,z,r`", path.display()))?;
    let names: Vec<String> = header
        .split(',')
        .map(|s| s.trim().to_ascii_lowercase())
        .collect();
    let col = |n: &str| names.iter().position(|h| h == n);
    let need: &[&str] = if dim == 2 {
        &["x", "y", "r"]
    } else {
        &["x", "y", "z", "r"]
    };
    for n in need {
        if col(n).is_none() {
            return Err(format!(
                "{}: the header `{header}` has no column `{n}` (expected x,y,z,r)",
                path.display()
            ));
        }
    }
    let (cx, cy, cr) = (
        col("x").unwrap_or(0),
        col("y").unwrap_or(1),
        col("r").unwrap_or(3),
    );
    let cz = col("z");
    let mut rows = Vec::new();
    let mut line_of = Vec::new();
    for (ln, line) in lines {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let get = |c: usize, n: &str| -> Result<f64, String> {
            let s = fields.get(c).ok_or_else(|| {
                format!("{} line {}: missing column `{n}`", path.display(), ln + 1)
            })?;
            let v: f64 = s.parse().map_err(|_| {
                format!(
                    "{} line {}: `{s}` in column `{n}` is not a number",
                    path.display(),
                    ln + 1
                )
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!(
                    "{} line {}: column `{n}` is not finite ({s})",
                    path.display(),
                    ln + 1
                ))
            }
        };
        let z = match (cz, dim) {
            (Some(c), 3) => get(c, "z")?,
            _ => 0.0,
        };
        let r = get(cr, "r")?;
        if r <= 0.0 {
            return Err(format!(
                "{} line {}: radius must be positive, got {r}",
                path.display(),
                ln + 1
            ));
        }
        rows.push([get(cx, "x")?, get(cy, "y")?, z, r]);
        line_of.push(ln + 1);
    }
    let points: Vec<([f64; 3], f64)> = rows.iter().map(|g| ([g[0], g[1], g[2]], g[3])).collect();
    if let Some((a, b)) = coincident(&points) {
        let (p, q) = (rows[a], rows[b]);
        return Err(format!(
            "{} lines {} and {} (grains {} and {}) put two grains at the same position: ({}, {}, {}) and ({}, {}, {}), closer than {COINCIDENT:e} of their radius; coincident grains cannot touch, remove one",
            path.display(),
            line_of[a],
            line_of[b],
            a + 1,
            b + 1,
            p[0],
            p[1],
            p[2],
            q[0],
            q[1],
            q[2],
        ));
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placement_is_seeded_and_overlap_free() {
        let a =
            random_placement(400, 1.0, 1.5, 0.5, &[60.0, 60.0], &mut Rng::new(3)).expect("fits");
        let b =
            random_placement(400, 1.0, 1.5, 0.5, &[60.0, 60.0], &mut Rng::new(3)).expect("fits");
        assert_eq!(a, b);
        for i in 0..a.len() {
            for j in i + 1..a.len() {
                let d = ((a[i].pos[0] - a[j].pos[0]).powi(2) + (a[i].pos[1] - a[j].pos[1]).powi(2))
                    .sqrt();
                assert!(d >= a[i].r + a[j].r);
            }
            assert!(a[i].pos[0] >= a[i].r && a[i].pos[0] <= 60.0 - a[i].r);
        }
    }

    #[test]
    fn overfull_box_is_an_error_not_a_hang() {
        let e = random_placement(2000, 1.0, 1.0, 1.0, &[20.0, 20.0], &mut Rng::new(1))
            .expect_err("cannot fit");
        assert!(e.contains("could place only"), "{e}");
    }

    #[test]
    fn coincident_centres_are_found_exactly_or_within_1e_9_of_the_radius() {
        let g = |x: f64, y: f64| ([x, y, 0.0], 1e-3);
        assert_eq!(coincident(&[g(0.0, 0.0), g(2e-3, 0.0), g(4e-3, 0.0)]), None);
        let same = [g(0.0, 0.0), g(2e-3, 0.0), g(4e-3, 0.0), g(2e-3, 0.0)];
        assert_eq!(coincident(&same), Some((1, 3)));
        // 0.5e-12 m apart is within 1e-9 × 1 mm; 2e-12 m apart is not.
        assert_eq!(
            coincident(&[g(1.0, 1.0), g(1.0 + 0.5e-12, 1.0)]),
            Some((0, 1))
        );
        assert_eq!(coincident(&[g(1.0, 1.0), g(1.0 + 2e-12, 1.0)]), None);
        // Across a cell boundary of the grid.
        let c = COINCIDENT * 1e-3;
        assert_eq!(
            coincident(&[g(c * 0.9999, 0.0), g(c * 1.0001, 0.0)]),
            Some((0, 1))
        );
    }

    #[test]
    fn a_huge_box_is_an_error_not_a_huge_grid() {
        for side in [1e4, 1e300] {
            let e = random_placement(10, 1.0e-3, 1.0e-3, 1.0, &[side, side], &mut Rng::new(1))
                .expect_err("too big");
            assert!(e.contains("placement grid"), "{e}");
        }
    }

    #[test]
    fn csv_errors_name_the_line_and_column() {
        let dir = std::env::temp_dir().join(format!("psdem-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("tmp");
        let p = dir.join("a.csv");
        std::fs::write(&p, "x,y,r\n0,0,1\n").expect("write");
        assert!(read_csv(&p, 3).expect_err("no z").contains("no column `z`"));
        assert_eq!(read_csv(&p, 2).expect("2d ok"), vec![[0.0, 0.0, 0.0, 1.0]]);
        std::fs::write(&p, "x,y,z,r\n0,0,0,NaN\n").expect("write");
        assert!(read_csv(&p, 3).expect_err("nan").contains("line 2"));
        std::fs::write(&p, "x,y,z,r\n0,0\n").expect("write");
        assert!(
            read_csv(&p, 3)
                .expect_err("short")
                .contains("missing column")
        );
        // Line numbers count the header and skip comments and blank lines.
        std::fs::write(&p, "x,y,r\n0,0,1\n# a comment\n\n5,0,1\n0,0,1\n").expect("write");
        let e = read_csv(&p, 2).expect_err("coincident");
        assert!(e.contains("lines 2 and 6 (grains 1 and 3)"), "{e}");
    }
}
