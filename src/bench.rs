//! `psdem bench`: particle-steps per second on a scene, the measure of speed.
//!
//! Reads the scene (optionally with its grains from a CSV packing, optionally resized to about
//! `count` grains by [`resize_packing`]), runs `relax` untimed steps, then times `steps` steps
//! of the bare integrator (no protocol, no measurement, no logging), on a rayon pool of
//! `threads` threads.

use std::time::Instant;

use anyhow::{Context, Result};

use crate::math::{Dim, DimJob};
use crate::scene::{Scene, build_world, read_csv};
use crate::world::World;

/// Steps per call of [`World::steps`]: the protocol's equilibration chunk.
const CHUNK: u64 = crate::protocol::CHECK_EVERY;

/// Benchmark settings.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Grains from this CSV instead of the scene's own source.
    pub grains: Option<std::path::PathBuf>,
    /// Resize the CSV packing to about this many grains ([`resize_packing`]; needs `grains`).
    pub count: Option<usize>,
    /// Untimed steps first.
    pub relax: u64,
    /// Timed steps.
    pub steps: u64,
    /// Threads (≥ 1).
    pub threads: usize,
    /// Run the contact kernel's baseline copy even where the CPU has AVX2 (the same results).
    pub scalar: bool,
}

/// What a benchmark measured.
#[derive(Clone, Debug)]
pub struct BenchResult {
    /// Grains.
    pub grains: usize,
    /// Timed steps.
    pub steps: u64,
    /// Seconds of the timed part.
    pub seconds: f64,
    /// Grains × steps / seconds.
    pub particle_steps_per_s: f64,
    /// Grain–grain contacts at the end.
    pub contacts: usize,
    /// Candidate pairs in the neighbour list at the end.
    pub pairs: usize,
    /// Of those, pairs whose grains lie in different blocks of the force loop.
    pub cross_pairs: usize,
    /// Neighbour-list rebuilds during the timed part.
    pub rebuilds: u64,
    /// Kinetic energy at the end (J), to compare states with another code.
    pub kinetic_energy: f64,
    /// Time step (s).
    pub dt: f64,
    /// Per-stage seconds of the timed part: integrate, neighbours, contacts, servo (the
    /// counters of [`crate::world::StageTimes`]).
    pub stage_seconds: [f64; 4],
    /// The contact kernel's copy that ran: `avx2` or `baseline`.
    pub kernel: &'static str,
}

/// Run the benchmark.
pub fn bench(scene: &Scene, opts: &BenchOptions) -> Result<BenchResult> {
    let dim = scene.dimension().number();
    let mut rows = match &opts.grains {
        Some(p) => Some(read_csv(p, dim).map_err(anyhow::Error::msg)?),
        None => None,
    };
    let resized = match opts.count {
        Some(count) => {
            let Some(packing) = rows.as_deref() else {
                anyhow::bail!("--count {count} resizes a packing: give one with --grains F.csv");
            };
            let (grains, size) = resize_packing(packing, dim, &scene.file.domain.size, count)
                .map_err(anyhow::Error::msg)?;
            rows = Some(grains);
            let mut resized = scene.clone();
            resized.file.domain.size = size;
            Some(resized)
        }
        None => None,
    };
    let scene = resized.as_ref().unwrap_or(scene);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(crate::threads::capped(opts.threads.max(1), "--threads"))
        .build()
        .context("cannot start the thread pool")?;
    let job = BenchJob {
        scene,
        rows: rows.as_deref(),
        opts,
    };
    pool.install(|| scene.dimension().dispatch(job))
}

/// A packing of about `count` grains made from `rows` (settled in a box of `size`): for more
/// grains than the packing has, whole copies side by side along the horizontal axes (x in 2D;
/// x and y in 3D), each shifted by the box's extent, the box widened to match; for fewer, the
/// `count` grains with the lowest centres, in the same box. Returns the grains and the box.
///
/// Copies meet where the packing met its frictionless side walls, so the tiled pile is settled
/// as the original was (at each seam two grains that pressed on a wall now press on each
/// other). The lowest grains stay settled: a grain rests on grains whose centres are lower, so
/// every grain kept keeps what it rests on; only the load of the grains above is gone.
pub fn resize_packing(
    rows: &[[f64; 4]],
    dim: usize,
    size: &[f64],
    count: usize,
) -> Result<(Vec<[f64; 4]>, Vec<f64>), String> {
    let n = rows.len();
    if n == 0 || count == 0 {
        return Err(format!(
            "--count {count}: needs a packing and a count of at least 1"
        ));
    }
    // The horizontal axes: all but the last (vertical) one.
    let h = dim.saturating_sub(1).max(1);
    if size.len() < dim {
        return Err(format!(
            "box.size has {} entries for a {dim}D scene",
            size.len()
        ));
    }
    let f = count as f64 / n as f64;
    // The factor per horizontal axis.
    let per_axis = |f: f64| if h == 2 { f.sqrt() } else { f };
    let mut new_size = size.to_vec();
    if f >= 1.0 {
        // Copies per horizontal axis, their product as close to f as whole numbers allow.
        let mut k = vec![1usize; h];
        k[0] = (per_axis(f).round() as usize).max(1);
        if h == 2 {
            k[1] = ((f / k[0] as f64).round() as usize).max(1);
        }
        let mut out = Vec::with_capacity(n * k.iter().product::<usize>());
        for c in 0..k.iter().product::<usize>() {
            let (cx, cy) = (c % k[0], c / k[0]);
            for r in rows {
                let mut g = *r;
                g[0] += cx as f64 * size[0];
                if h == 2 {
                    g[1] += cy as f64 * size[1];
                }
                out.push(g);
            }
        }
        for (v, &k) in new_size.iter_mut().zip(&k) {
            *v *= k as f64;
        }
        Ok((out, new_size))
    } else {
        // The `count` lowest centres (ties in packing order, so the choice is deterministic).
        let v = dim.saturating_sub(1);
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&p, &q| rows[p][v].total_cmp(&rows[q][v]));
        let mut keep = order[..count].to_vec();
        keep.sort_unstable();
        Ok((keep.into_iter().map(|k| rows[k]).collect(), new_size))
    }
}

/// [`bench_dim`]'s arguments, for [`Dimension::dispatch`](crate::math::Dimension::dispatch).
struct BenchJob<'a> {
    scene: &'a Scene,
    rows: Option<&'a [[f64; 4]]>,
    opts: &'a BenchOptions,
}

impl DimJob for BenchJob<'_> {
    type Output = Result<BenchResult>;
    fn run<D: Dim>(self) -> Result<BenchResult> {
        bench_dim::<D>(self.scene, self.rows, self.opts)
    }
}

fn bench_dim<D: Dim>(
    scene: &Scene,
    rows: Option<&[[f64; 4]]>,
    opts: &BenchOptions,
) -> Result<BenchResult> {
    let mut world = build_world::<D>(scene, rows)?;
    world.parallel = opts.threads > 1;
    world.wide_kernel = !opts.scalar;
    let kernel = if world.wide_kernel && crate::world::wide_kernel_available() {
        "avx2"
    } else {
        "baseline"
    };
    // In chunks of at most `CHUNK` steps, as the protocol's equilibration runs them.
    let run = |world: &mut World<D>, n: u64| {
        let mut left = n;
        while left > 0 {
            let k = left.min(CHUNK);
            world.steps(k);
            left -= k;
        }
    };
    run(&mut world, opts.relax);
    let (times0, rebuilds0) = (world.times, world.rebuilds);
    let start = Instant::now();
    run(&mut world, opts.steps);
    let seconds = start.elapsed().as_secs_f64();
    let t = world.times;
    let n = world.grains.len();
    Ok(BenchResult {
        grains: n,
        steps: opts.steps,
        seconds,
        particle_steps_per_s: n as f64 * opts.steps as f64 / seconds.max(1e-12),
        contacts: world.balance(1.0).contacts,
        pairs: world.pairs.len(),
        cross_pairs: world.pairs.cross_pairs.len(),
        rebuilds: world.rebuilds - rebuilds0,
        kinetic_energy: world.grains.kinetic_energy(),
        dt: world.dt,
        stage_seconds: [
            t.integrate - times0.integrate,
            t.neighbours - times0.neighbours,
            t.contacts - times0.contacts,
            t.servo - times0.servo,
        ],
        kernel,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2 × 2 square lattice of radius-0.25 disks filling a 1 × 1 box, and its 3D analogue.
    fn lattice(dim: usize) -> Vec<[f64; 4]> {
        let mut out = Vec::new();
        for k in 0..(if dim == 3 { 8 } else { 4 }) {
            let (x, y, z) = (k & 1, (k >> 1) & 1, (k >> 2) & 1);
            out.push([
                0.25 + 0.5 * x as f64,
                0.25 + 0.5 * y as f64,
                0.25 + 0.5 * z as f64,
                0.25,
            ]);
        }
        out
    }

    #[test]
    fn copies_tile_the_horizontal_axes_and_widen_the_box() {
        // 2D: 4 disks to about 12 → 3 copies along x, the box 3 wide, y untouched.
        let (g, size) = resize_packing(&lattice(2), 2, &[1.0, 1.0], 12).unwrap();
        assert_eq!((g.len(), size.clone()), (12, vec![3.0, 1.0]));
        assert!(
            g.iter()
                .all(|p| p[0] - p[3] >= 0.0 && p[0] + p[3] <= 3.0 + 1e-12)
        );
        assert!(g.iter().any(|p| (p[0] - 2.75).abs() < 1e-12));
        // 3D: 8 spheres to about 48 → 6 copies, 2 along x and 3 along y; z untouched.
        let (g, size) = resize_packing(&lattice(3), 3, &[1.0, 1.0, 1.0], 48).unwrap();
        assert_eq!((g.len(), size), (48, vec![2.0, 3.0, 1.0]));
        // No two grains coincide.
        for (a, p) in g.iter().enumerate() {
            for q in &g[a + 1..] {
                let d2: f64 = (0..3).map(|k| (p[k] - q[k]).powi(2)).sum();
                assert!(d2 > 0.2, "{p:?} {q:?}");
            }
        }
    }

    #[test]
    fn a_smaller_count_keeps_the_lowest_grains_in_the_same_box() {
        // The two lowest disks of the 2D lattice (y = 0.25), the box unchanged.
        let (g, size) = resize_packing(&lattice(2), 2, &[1.0, 1.0], 2).unwrap();
        assert_eq!(size, vec![1.0, 1.0]);
        assert_eq!(g, vec![[0.25, 0.25, 0.25, 0.25], [0.75, 0.25, 0.25, 0.25]]);
        // Three of the four lowest spheres (z = 0.25), ties in packing order.
        let mut rows = lattice(3);
        rows.reverse();
        let (g, _) = resize_packing(&rows, 3, &[1.0, 1.0, 1.0], 3).unwrap();
        assert_eq!(g.len(), 3);
        assert!(g.iter().all(|p| p[2] == 0.25));
        assert_eq!(g[0], rows[4]);
    }

    #[test]
    fn a_zero_count_is_an_error_naming_the_option() {
        let e = resize_packing(&lattice(2), 2, &[1.0, 1.0], 0).unwrap_err();
        assert!(e.contains("--count 0"), "{e}");
    }
}
