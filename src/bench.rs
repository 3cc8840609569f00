//! `psdem bench`: particle-steps per second on a scene, the measure of speed.
//!
//! Reads the scene (optionally with its grains from a CSV packing), runs `relax` untimed steps,
//! then times `steps` steps of the bare integrator (no protocol, no measurement, no logging),
//! on a rayon pool of `threads` threads.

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
    /// Untimed steps first.
    pub relax: u64,
    /// Timed steps.
    pub steps: u64,
    /// Threads (≥ 1).
    pub threads: usize,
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
}

/// Run the benchmark.
pub fn bench(scene: &Scene, opts: &BenchOptions) -> Result<BenchResult> {
    let rows = match &opts.grains {
        Some(p) => Some(read_csv(p, scene.dimension().number()).map_err(anyhow::Error::msg)?),
        None => None,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads.max(1))
        .build()
        .context("cannot start the thread pool")?;
    let job = BenchJob {
        scene,
        rows: rows.as_deref(),
        opts,
    };
    pool.install(|| scene.dimension().dispatch(job))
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
    })
}
