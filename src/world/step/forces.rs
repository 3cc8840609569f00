//! Stage 3, contacts: every contact force, block by block in parallel, with the law fixed at
//! compile time. A block adds its grain–grain contacts (see `kernel.rs`) and then its
//! grain–wall contacts to its grains' weights; the pairs that cross into a later block keep
//! their forces for the gather of stage 5 (see `neighbours.rs`), and each wall's force and
//! stiffness are summed block by block and the blocks combined in order: the same additions in
//! the same order on any number of threads.

use std::sync::Mutex;

use super::super::{Grains, PairList, Team, Wall, World};
#[cfg(target_arch = "x86_64")]
use super::kernel::block_pairs_avx2;
use super::kernel::{BlockTask, KernelView, Shared, block_pairs, wide_kernel_available};
use super::shares::{on_each_thread, shares, split_mut, take_share};
use super::wall_contacts::{WallSum, block_walls};
use crate::math::{Dim, VectorOps};
use crate::physics::{ContactStyle, LawConsts, with_style};

impl<D: Dim> World<D> {
    /// Stage 3 under the material's contact law: the one dispatch of the step on the law.
    ///
    /// With `init` each grain's force starts from its weight and its torque and ΣF_N from zero;
    /// without, they must already be so (the drift of stage 1 leaves them so).
    pub(super) fn contact_forces(&mut self, init: bool) {
        let law = self.material.law;
        with_style!(law, s => self.contact_forces_of(&s, init))
    }

    /// Stage 3 under the law `style`.
    fn contact_forces_of<S: ContactStyle>(&mut self, style: &S, init: bool) {
        let c = LawConsts::new(style, &self.material, self.dt);
        let team = self.team();
        let n = self.grains.len();
        let bsz = self.pairs.block.max(1);
        let (shared, tasks) = blocks(
            &mut self.grains,
            &mut self.pairs,
            &self.walls,
            &self.wall_pairs,
            (&mut self.wall_ft, &mut self.wall_a_prev, &mut self.wall_fn),
            self.gravity,
            self.wide_kernel && wide_kernel_available(),
        );
        let sums = run_blocks(team.as_deref(), n, bsz, tasks, |task| {
            block_forces(&c, &shared, task, init)
        });
        add_wall_sums(&mut self.walls, &sums);
    }
}

/// Cut the arrays of stage 3 into what every block reads and one task per block with its
/// pieces of what it writes: its pairs, its wall pairs (sorted by grain: a contiguous run per
/// block) and its grains. `wall_hist` holds the wall pairs' springs, contact radii of the
/// last step in contact and normal forces.
fn blocks<'a, D: Dim>(
    g: &'a mut Grains<D>,
    pairs: &'a mut PairList<D>,
    walls: &'a [Wall],
    wall_pairs: &'a [(u32, u32)],
    wall_hist: (&'a mut [D::Vector], &'a mut [f64], &'a mut [f64]),
    grav: D::Vector,
    wide: bool,
) -> (Shared<'a, D>, Vec<BlockTask<'a, D>>) {
    let bsz = pairs.block.max(1);
    let n = g.len();
    let blocks = n.div_ceil(bsz);
    let Grains {
        pos,
        vel,
        omega,
        radius,
        mass,
        force,
        torque,
        sum_fn,
        ..
    } = g;
    let PairList {
        i,
        j,
        ft,
        a_prev,
        fn_,
        force: pforce,
        cross: pcross,
        block_start,
        ..
    } = pairs;
    let block_start: &'a [u32] = block_start;
    let pair_bounds: Vec<usize> = block_start.iter().map(|&p| p as usize).collect();
    let grain_bounds: Vec<usize> = (0..=blocks).map(|b| (b * bsz).min(n)).collect();
    let wall_bounds: Vec<usize> = grain_bounds
        .iter()
        .map(|&g0| wall_pairs.partition_point(|&(k, _)| (k as usize) < g0))
        .collect();
    // Every split has exactly `blocks` pieces.
    let pair_state = split_mut(ft, &pair_bounds)
        .into_iter()
        .zip(split_mut(a_prev, &pair_bounds))
        .zip(split_mut(fn_, &pair_bounds))
        .zip(split_mut(pforce, &pair_bounds))
        .zip(split_mut(pcross, &pair_bounds));
    let (wall_ft, wall_a_prev, wall_fn) = wall_hist;
    let wall_state = split_mut(wall_ft, &wall_bounds)
        .into_iter()
        .zip(split_mut(wall_a_prev, &wall_bounds))
        .zip(split_mut(wall_fn, &wall_bounds))
        .zip(wall_bounds.iter().copied());
    let grain_state = split_mut(force, &grain_bounds)
        .into_iter()
        .zip(split_mut(torque, &grain_bounds))
        .zip(split_mut(sum_fn, &grain_bounds));
    let tasks = pair_state
        .zip(wall_state)
        .zip(grain_state)
        .enumerate()
        .map(|(b, ((pair, wall), grain))| {
            let ((((ft, pa), fn_), pf), pc) = pair;
            let (((wft, wa), wfn), wq0) = wall;
            let ((f, t), s) = grain;
            BlockTask {
                b,
                ft,
                pa,
                fn_,
                pf,
                pc,
                wq0,
                wft,
                wa,
                wfn,
                f,
                t,
                s,
            }
        })
        .collect();
    let view = KernelView {
        pos,
        vel,
        omega,
        radius,
        mass,
    };
    let shared = Shared {
        view,
        pi: i,
        pj: j,
        block_start,
        bsz,
        walls,
        wall_pairs,
        grav,
        wide,
    };
    (shared, tasks)
}

/// One block's stage 3: with `init` its grains' force from their weight, then its grain–grain
/// contacts, then its grain–wall contacts; returns its sums for each wall.
#[inline]
fn block_forces<S: ContactStyle, D: Dim>(
    c: &LawConsts<S>,
    sh: &Shared<'_, D>,
    mut task: BlockTask<'_, D>,
    init: bool,
) -> Vec<WallSum> {
    // Each grain's force starts from its weight (done by the drift pass unless `init`).
    if init {
        let base = task.b * sh.bsz;
        for (q, f) in task.f.iter_mut().enumerate() {
            *f = sh.grav * sh.view.mass[base + q];
        }
        task.t.fill(D::Angular::ZERO);
        task.s.fill(0.0);
    }
    #[cfg(target_arch = "x86_64")]
    if sh.wide {
        // SAFETY: `wide` is set only where the CPU has AVX2 (`World::wide_kernel`).
        unsafe { block_pairs_avx2(c, sh, &mut task) };
        return block_walls(c, sh, &mut task);
    }
    block_pairs::<S, D, false>(c, sh, &mut task);
    block_walls(c, sh, &mut task)
}

/// Run `run` on every block, thread t on the blocks of its share (the same grains as in the
/// other stages); returns the blocks' results in block order.
fn run_blocks<'a, D: Dim>(
    team: Option<&Team>,
    n: usize,
    bsz: usize,
    tasks: Vec<BlockTask<'a, D>>,
    run: impl Fn(BlockTask<'a, D>) -> Vec<WallSum> + Sync,
) -> Vec<Vec<WallSum>> {
    let bounds = shares(team.map_or(1, Team::size), n, bsz);
    let mut groups: Vec<Vec<BlockTask<'_, D>>> =
        (0..bounds.len() - 1).map(|_| Vec::new()).collect();
    for task in tasks {
        let t = bounds.partition_point(|&g0| g0 <= task.b * bsz) - 1;
        groups[t].push(task);
    }
    let groups: Vec<Mutex<Option<Vec<BlockTask<'_, D>>>>> =
        groups.into_iter().map(|g| Mutex::new(Some(g))).collect();
    on_each_thread(team, |t| {
        let Some(tasks) = take_share(&groups, t) else {
            return Vec::new();
        };
        tasks.into_iter().map(&run).collect::<Vec<_>>()
    })
    .into_iter()
    .flatten()
    .collect()
}

/// Each wall's force, stiffness and contact count: the blocks' sums, added in block order.
fn add_wall_sums(walls: &mut [Wall], sums: &[Vec<WallSum>]) {
    for wall in walls.iter_mut() {
        wall.force = 0.0;
        wall.stiffness = 0.0;
        wall.contacts = 0;
    }
    for block in sums {
        for (wall, sum) in walls.iter_mut().zip(block) {
            wall.force += sum.force;
            wall.stiffness += sum.stiffness;
            wall.contacts += sum.contacts;
        }
    }
}
