//! One time step, velocity Verlet, in five stages:
//!
//! 1. **kick + drift**: v += ½Δt (F + F_damp)/m, x += Δt v (rotations likewise); moving and
//!    servo walls advance; the largest displacement since the last neighbour build is tracked;
//! 2. **neighbours**: rebuild the Verlet list when a grain may have crossed half the skin;
//! 3. **forces**, block by block, starting from each grain's weight: the block's grain–grain
//!    contacts (in windows of 16 pairs: which may touch, then their geometry, so that the
//!    square roots of several pairs overlap, then their forces), then its grain–wall contacts
//!    (ΣF_N per grain and each wall's force and stiffness are gathered here);
//! 4. **servo**: servo walls set their next velocity from the stress they measured;
//! 5. **gather + kick**, grain by grain: the pairs that cross blocks, then
//!    v += ½Δt (F + F_damp)/m.
//!
//! [`World::steps`] runs stage 5 of one step and stage 1 of the next as one pass over the grains
//! (same numbers, one pass fewer).
//!
//! With several threads, the grains are cut into one share of whole blocks per thread and each
//! stage runs the shares in parallel; which thread computes a block never changes its numbers,
//! so any thread count gives the same bits.
//!
//! Local (Cundall) damping enters only the kicks; `grains.force` keeps the undamped net force,
//! so the unbalanced-force ratio measures true equilibrium.

use std::sync::{Arc, Mutex};
use std::time::Instant;

use super::{PairList, Team, WallMode, World};
use crate::math::{Dim, VectorOps};
use crate::physics::{LawConsts, PairInput, pair_force_law, pair_force_law_a};

/// The grain arrays the contact kernel reads (borrowed apart from the force arrays it writes).
struct KernelView<'a, D: Dim> {
    pos: &'a [D::Vector],
    vel: &'a [D::Vector],
    omega: &'a [D::Angular],
    radius: &'a [f64],
    mass: &'a [f64],
}

/// One block's share of the force loop: its pairs' and wall pairs' state and its grains' sums.
struct BlockTask<'a, D: Dim> {
    b: usize,
    ft: &'a mut [D::Vector],
    fn_: &'a mut [f64],
    pf: &'a mut [D::Vector],
    pc: &'a mut [D::Angular],
    wq0: usize,
    wft: &'a mut [D::Vector],
    wfn: &'a mut [f64],
    f: &'a mut [D::Vector],
    t: &'a mut [D::Angular],
    s: &'a mut [f64],
}

/// One block's contribution to a wall's force (N), stiffness (N/m) and contact count.
#[derive(Clone, Copy, Debug, Default)]
struct WallSum {
    force: f64,
    stiffness: f64,
    contacts: usize,
}

/// Grains per rayon task in the element-wise loops.
const MIN_LEN: usize = 1024;

/// Servo gain `a` of REFERENCE §4 and the cap on a servo wall's travel per step, as a fraction
/// of the mean grain radius.
pub const SERVO_GAIN: f64 = 0.5;
/// See [`SERVO_GAIN`].
pub const SERVO_MAX_STEP: f64 = 1e-3;
/// Smallest relative stress error used for the soft servo's cap (so it never stalls).
pub const SERVO_SOFT_FLOOR: f64 = 3e-3;

impl<D: Dim> World<D> {
    /// Advance one time step. See the module documentation for the order of the stages.
    pub fn step(&mut self) {
        self.steps(1);
    }

    /// Advance `n` time steps. The numbers are those of `n` calls of [`Self::step`], bit for
    /// bit; the closing half kick of each step and the opening half kick and drift of the next
    /// go in one pass over the grains (stage 4 of one step and stage 1 of the next share the
    /// same forces), which saves a pass over the grain arrays per step. The servo (stage 5)
    /// reads only the walls and the positions, so it runs before that pass.
    pub fn steps(&mut self, n: u64) {
        if n == 0 {
            return;
        }
        let t0 = Instant::now();
        let mut moved = self.kick_drift();
        self.times.integrate += t0.elapsed().as_secs_f64();
        for s in 0..n {
            let t1 = Instant::now();
            self.update_neighbours(moved);
            let t2 = Instant::now();
            let c = LawConsts::new(&self.material, self.dt);
            self.pair_forces(&c, false);
            let t3 = Instant::now();
            self.servo();
            self.time += self.dt;
            self.steps += 1;
            let t4 = Instant::now();
            if s + 1 < n {
                moved = self.gather_kick_drift();
            } else {
                self.gather_and_kick();
            }
            let t5 = Instant::now();
            self.times.integrate += (t5 - t4).as_secs_f64();
            self.times.neighbours += (t2 - t1).as_secs_f64();
            self.times.contacts += (t3 - t2).as_secs_f64();
            self.times.walls += (t4 - t3).as_secs_f64();
        }
    }

    /// Compute forces for the current state without moving anything (after building a world,
    /// so that the first kick uses real forces).
    pub fn refresh_forces(&mut self) {
        self.update_neighbours(f64::INFINITY);
        let c = LawConsts::new(&self.material, self.dt);
        self.pair_forces(&c, true);
        self.gather_pass::<true, false, false, false>();
    }

    fn use_threads(&self) -> bool {
        self.parallel && rayon::current_num_threads() > 1
    }

    /// The team that shares a step's work: as many threads as the pool has, or none (this
    /// thread alone) for one thread or a small world.
    fn team(&mut self) -> Option<Arc<Team>> {
        if !(self.use_threads() && self.grains.len() >= 2 * MIN_LEN) {
            return None;
        }
        let want = rayon::current_num_threads();
        if self.team.0.as_ref().map(|t| t.size()) != Some(want) {
            self.team.0 = Some(Arc::new(Team::new(want)));
        }
        self.team.0.clone()
    }

    /// Half kick then drift; returns the largest (displacement + growth) since the last build.
    fn kick_drift(&mut self) -> f64 {
        self.pass::<false, false, true>()
    }

    /// Stage 5 of this step and stage 1 of the next in one pass (see [`Self::steps`]).
    fn gather_kick_drift(&mut self) -> f64 {
        self.pass::<true, true, true>()
    }

    /// The cross-block pairs and the closing half kick (stage 5).
    fn gather_and_kick(&mut self) {
        self.pass::<true, true, false>();
    }

    /// [`Self::gather_pass`] with local damping on or off as the material has it.
    fn pass<const GATHER: bool, const KICK: bool, const DRIFT: bool>(&mut self) -> f64 {
        if self.material.damping.local > 0.0 {
            self.gather_pass::<GATHER, KICK, true, DRIFT>()
        } else {
            self.gather_pass::<GATHER, KICK, false, DRIFT>()
        }
    }

    /// Moving and servo walls advance one step; returns how close a grain and a wall, or two
    /// grains, may have come since the last build, given the grains' largest `moved`.
    fn move_walls(&mut self, moved: f64) -> f64 {
        let dt = self.dt;
        let mut wall_moved: f64 = 0.0;
        for (w, wall) in self.walls.iter_mut().enumerate() {
            if matches!(wall.mode, WallMode::Moving { .. } | WallMode::Servo { .. }) {
                if let WallMode::Moving { velocity } = wall.mode {
                    wall.velocity = velocity;
                }
                wall.position += wall.velocity * dt;
            }
            if let Some(&b) = self.build_wall_pos.get(w) {
                wall_moved = wall_moved.max((wall.position - b).abs());
            }
        }
        // Two grains approach each other by at most 2·moved; a grain and a wall by
        // moved + wall_moved. Either must stay below the skin.
        (2.0 * moved).max(moved + wall_moved)
    }

    fn update_neighbours(&mut self, moved: f64) {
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
        self.wall_ft = super::neighbours::carry_history(&oi, &ow, &self.wall_ft, &wi, &ww);
        self.wall_fn = vec![0.0; wi.len()];
        self.wall_pairs = wi.into_iter().zip(ww).collect();
        self.build_pos.clone_from(&g.pos);
        self.build_radius.clone_from(&g.radius);
        self.build_wall_pos = self.walls.iter().map(|w| w.position).collect();
        self.dirty = false;
        self.rebuilds += 1;
        self.check_pair_indices();
    }

    /// Grain–grain forces, with the law fixed at compile time: blocks of grains in parallel, then
    /// the cross-block pairs (see `neighbours.rs`); the same additions in the same order on any
    /// number of threads.
    ///
    /// With `init` each grain's force starts from its weight and its torque and ΣF_N from zero;
    /// without, they must already be so (a drift pass of [`Self::gather_pass`] leaves them so).
    fn pair_forces(&mut self, c: &LawConsts, init: bool) {
        if c.hertz {
            self.pair_forces_blocked::<true>(c, init)
        } else {
            self.pair_forces_blocked::<false>(c, init)
        }
    }

    /// The geometry of pair `(i, j)`: unit normal, overlap (negative when apart) and the Hertz
    /// contact radius √(R* δ) (NaN when apart; 0 for the linear law). Straight-line code, so
    /// that the square roots of several pairs overlap in the pipeline.
    ///
    /// # Safety
    /// `i` and `j` must be below the length of every array of `v`. The neighbour list only holds
    /// such pairs: it is built from `0..len` and remapped on removals, and
    /// [`Self::check_pair_indices`] asserts it after every build.
    #[inline(always)]
    unsafe fn pair_geometry<const HERTZ: bool>(
        v: &KernelView<'_, D>,
        i: usize,
        j: usize,
    ) -> (D::Vector, f64, f64) {
        debug_assert!(i < v.pos.len() && j < v.pos.len());
        // SAFETY: the caller guarantees i, j are valid for all the arrays read here.
        let (xi, xj, ri, rj) = unsafe {
            (
                *v.pos.get_unchecked(i),
                *v.pos.get_unchecked(j),
                *v.radius.get_unchecked(i),
                *v.radius.get_unchecked(j),
            )
        };
        let dx = xj - xi;
        let d = dx.length_squared().sqrt();
        let rs = ri + rj;
        // Coincident centres have no normal: treated as apart (NaN fails `delta > 0`).
        let delta = if d > 0.0 { rs - d } else { f64::NAN };
        let a = if HERTZ {
            (ri * rj / rs * delta).sqrt()
        } else {
            0.0
        };
        (dx * (1.0 / d), delta, a)
    }

    /// The force of a touching pair `(i, j)` from its geometry (see [`Self::pair_geometry`]).
    ///
    /// # Safety
    /// As [`Self::pair_geometry`].
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn pair_contact<const HERTZ: bool>(
        c: &LawConsts,
        v: &KernelView<'_, D>,
        i: usize,
        j: usize,
        n: D::Vector,
        delta: f64,
        a: f64,
        ft_old: D::Vector,
    ) -> crate::physics::PairOutput<D> {
        debug_assert!(i < v.pos.len() && j < v.pos.len());
        // SAFETY: the caller guarantees i, j are valid for all the arrays read here.
        let (ri, rj, vi, vj, wi, wj) = unsafe {
            (
                *v.radius.get_unchecked(i),
                *v.radius.get_unchecked(j),
                *v.vel.get_unchecked(i),
                *v.vel.get_unchecked(j),
                *v.omega.get_unchecked(i),
                *v.omega.get_unchecked(j),
            )
        };
        let vrel = (vj + D::ang_cross(wj, n * (-rj))) - (vi + D::ang_cross(wi, n * ri));
        let mstar = if c.needs_mass {
            // SAFETY: as above.
            let (mi, mj) = unsafe { (*v.mass.get_unchecked(i), *v.mass.get_unchecked(j)) };
            mi * mj / (mi + mj)
        } else {
            0.0
        };
        let input = PairInput::<D> {
            n,
            delta,
            vrel,
            // Unused: the Hertz contact radius `a` comes from `pair_geometry`.
            rstar: 0.0,
            mstar,
            ft_old,
            mu: c.mu,
            wall: false,
        };
        pair_force_law_a::<D, HERTZ>(c, &input, a)
    }

    /// The invariant the unchecked accesses rest on: every pair index is a valid grain slot and
    /// every pair of a block has its first grain in that block.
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

    fn pair_forces_blocked<const HERTZ: bool>(&mut self, c: &LawConsts, init: bool) {
        let team = self.team();
        let grav = self.gravity;
        let bsz = self.pairs.block.max(1);
        let g = &mut self.grains;
        let n = g.len();
        let view = KernelView {
            pos: &g.pos,
            vel: &g.vel,
            omega: &g.omega,
            radius: &g.radius,
            mass: &g.mass,
        };
        let PairList {
            i: pi,
            j: pj,
            ft,
            fn_,
            force: pforce,
            cross: pcross,
            block_start,
            block: _,
            ..
        } = &mut self.pairs;
        let (pi, pj, bs): (&[u32], &[u32], &[u32]) = (pi, pj, block_start);
        let walls = &self.walls;
        let wall_pairs = &self.wall_pairs;
        let blocks = n.div_ceil(bsz);
        // Each block's pairs, wall pairs (sorted by grain: a contiguous run per block) and grains.
        let pair_bounds: Vec<usize> = bs.iter().map(|&p| p as usize).collect();
        let grain_bounds: Vec<usize> = (0..=blocks).map(|b| (b * bsz).min(n)).collect();
        let wall_bounds: Vec<usize> = grain_bounds
            .iter()
            .map(|&g0| wall_pairs.partition_point(|&(k, _)| (k as usize) < g0))
            .collect();
        let mut ft_s = split_mut(ft, &pair_bounds).into_iter();
        let mut fn_s = split_mut(fn_, &pair_bounds).into_iter();
        let mut pf_s = split_mut(pforce, &pair_bounds).into_iter();
        let mut pc_s = split_mut(pcross, &pair_bounds).into_iter();
        let mut wft_s = split_mut(&mut self.wall_ft, &wall_bounds).into_iter();
        let mut wfn_s = split_mut(&mut self.wall_fn, &wall_bounds).into_iter();
        let mut f_s = split_mut(&mut g.force, &grain_bounds).into_iter();
        let mut t_s = split_mut(&mut g.torque, &grain_bounds).into_iter();
        let mut s_s = split_mut(&mut g.sum_fn, &grain_bounds).into_iter();
        let mut tasks = Vec::with_capacity(blocks);
        for (b, &wq0) in wall_bounds.iter().enumerate().take(blocks) {
            // Every iterator has exactly `blocks` pieces.
            let (
                Some(ft),
                Some(fn_),
                Some(pf),
                Some(pc),
                Some(wft),
                Some(wfn),
                Some(f),
                Some(t),
                Some(s),
            ) = (
                ft_s.next(),
                fn_s.next(),
                pf_s.next(),
                pc_s.next(),
                wft_s.next(),
                wfn_s.next(),
                f_s.next(),
                t_s.next(),
                s_s.next(),
            )
            else {
                break;
            };
            tasks.push(BlockTask {
                b,
                ft,
                fn_,
                pf,
                pc,
                wq0,
                wft,
                wfn,
                f,
                t,
                s,
            });
        }
        let run = |task: BlockTask<'_, D>| -> Vec<WallSum> {
            let BlockTask {
                b,
                ft: ft_b,
                fn_: fn_b,
                pf: pf_b,
                pc: pc_b,
                wq0,
                wft: wft_b,
                wfn: wfn_b,
                f: f_b,
                t: t_b,
                s: s_b,
            } = task;
            let base = b * bsz;
            let end = base + f_b.len();
            // Each grain's force starts from its weight (done by the drift pass unless `init`).
            if init {
                for (q, f) in f_b.iter_mut().enumerate() {
                    *f = grav * view.mass[base + q];
                }
                t_b.fill(D::Angular::ZERO);
                s_b.fill(0.0);
            }
            let p0 = bs[b] as usize;
            // Pairs go in windows of `WINDOW`, in three passes, none with a branch that depends
            // on the data until the forces:
            // 1. which pairs may touch (d² < (Rᵢ+Rⱼ)², a margin above rounding): their indices
            //    and springs are kept in a short list; every pair's spring and normal force
            //    are cleared, as is right for those apart;
            // 2. the geometry of the listed pairs (straight-line work, whose square roots and
            //    divisions overlap; pairs apart, 40 % of a Verlet list, cost none);
            // 3. the forces of those that touch (δ > 0, the exact test), in pair order, so the
            //    same additions in the same order as one pair at a time.
            const WINDOW: usize = 16;
            let np = ft_b.len();
            let mut k0 = 0;
            // Filled anew by every window (only the first `nt` entries are read); set up
            // once here, so that no window pays for clearing them.
            let mut geo = [(D::Vector::ZERO, 0.0f64, 0.0f64); WINDOW];
            let mut near = [0usize; WINDOW];
            let mut old_ft = [D::Vector::ZERO; WINDOW];
            while k0 < np {
                let m = WINDOW.min(np - k0);
                let mut nt = 0;
                for q in 0..m {
                    let k = k0 + q;
                    let p = p0 + k;
                    // SAFETY: pair indices are valid slots (check_pair_indices after every
                    // build); p < pi.len() as k < np.
                    let close = unsafe {
                        let (i, j) = (*pi.get_unchecked(p) as usize, *pj.get_unchecked(p) as usize);
                        let dx: D::Vector = *view.pos.get_unchecked(j) - *view.pos.get_unchecked(i);
                        let rs = *view.radius.get_unchecked(i) + *view.radius.get_unchecked(j);
                        dx.length_squared() < rs * rs * (1.0 + 1e-9)
                    };
                    near[nt] = k;
                    old_ft[nt] = ft_b[k];
                    nt += close as usize;
                    ft_b[k] = D::Vector::ZERO;
                    fn_b[k] = f64::NAN;
                }
                for (g, &k) in geo.iter_mut().zip(&near).take(nt) {
                    let p = p0 + k;
                    // SAFETY: as above.
                    *g = unsafe {
                        let (i, j) = (*pi.get_unchecked(p) as usize, *pj.get_unchecked(p) as usize);
                        Self::pair_geometry::<HERTZ>(&view, i, j)
                    };
                }
                for t in 0..nt {
                    let (k, (n, delta, a)) = (near[t], geo[t]);
                    let (i, j) = (pi[p0 + k] as usize, pj[p0 + k] as usize);
                    // `delta > 0` is false for NaN (coincident centres): not a contact.
                    if !(delta > 0.0) {
                        continue;
                    }
                    // SAFETY: as above.
                    let out = unsafe {
                        Self::pair_contact::<HERTZ>(c, &view, i, j, n, delta, a, old_ft[t])
                    };
                    let fpos = out.fn_.max(0.0);
                    // SAFETY: i lies in this block (block_start), so i − base < f_b.len();
                    // j − base is used only when j < end. radius has every grain.
                    unsafe {
                        let li = i - base;
                        *f_b.get_unchecked_mut(li) += out.force_i;
                        *t_b.get_unchecked_mut(li) += out.cross * *view.radius.get_unchecked(i);
                        *s_b.get_unchecked_mut(li) += fpos;
                        if j < end {
                            let lj = j - base;
                            *f_b.get_unchecked_mut(lj) -= out.force_i;
                            *t_b.get_unchecked_mut(lj) += out.cross * *view.radius.get_unchecked(j);
                            *s_b.get_unchecked_mut(lj) += fpos;
                        } else {
                            pf_b[k] = out.force_i;
                            pc_b[k] = out.cross;
                        }
                    }
                    ft_b[k] = out.ft_spring;
                    fn_b[k] = out.fn_;
                }
                k0 += m;
            }
            // The block's grain–wall contacts; each wall's force, stiffness and contact count
            // are summed per block and the blocks combined in order afterwards.
            let mut sums = vec![WallSum::default(); walls.len()];
            for q in 0..wft_b.len() {
                let (k, w) = wall_pairs[wq0 + q];
                let (k, w) = (k as usize, w as usize);
                let wall = &walls[w];
                let r = view.radius[k];
                let gap = wall.gap(D::get(view.pos[k], wall.axis), r);
                if gap >= 0.0 || !wall.present() {
                    wft_b[q] = D::Vector::ZERO;
                    wfn_b[q] = 0.0;
                    continue;
                }
                let nrm = D::unit(wall.axis) * (-wall.side.inward());
                let vwall = D::unit(wall.axis) * wall.velocity;
                let vrel = vwall - (view.vel[k] + D::ang_cross(view.omega[k], nrm * r));
                let input = PairInput::<D> {
                    n: nrm,
                    delta: -gap,
                    vrel,
                    rstar: r,
                    mstar: view.mass[k],
                    ft_old: wft_b[q],
                    mu: wall.friction,
                    wall: true,
                };
                let out = pair_force_law::<D, HERTZ>(c, &input);
                let li = k - base;
                f_b[li] += out.force_i;
                t_b[li] += out.cross * r;
                s_b[li] += out.fn_.max(0.0);
                wft_b[q] = out.ft_spring;
                wfn_b[q] = out.fn_;
                let sum = &mut sums[w];
                sum.force += out.fn_.max(0.0);
                sum.stiffness += out.kn;
                sum.contacts += 1;
            }
            sums
        };
        // Thread t runs the blocks of its share (the same grains as in the other stages).
        let bounds = shares(size_of(&team), n, bsz);
        let mut groups: Vec<Vec<BlockTask<'_, D>>> =
            (0..bounds.len() - 1).map(|_| Vec::new()).collect();
        for task in tasks {
            let t = bounds.partition_point(|&g0| g0 <= task.b * bsz) - 1;
            groups[t].push(task);
        }
        let groups: Vec<Mutex<Option<Vec<BlockTask<'_, D>>>>> =
            groups.into_iter().map(|g| Mutex::new(Some(g))).collect();
        let sums: Vec<Vec<WallSum>> = on_each_thread(team.as_deref(), |t| {
            let Some(tasks) = take_share(&groups, t) else {
                return Vec::new();
            };
            tasks.into_iter().map(run).collect::<Vec<_>>()
        })
        .into_iter()
        .flatten()
        .collect();
        for wall in &mut self.walls {
            wall.force = 0.0;
            wall.stiffness = 0.0;
            wall.contacts = 0;
        }
        for block in &sums {
            for (wall, sum) in self.walls.iter_mut().zip(block) {
                wall.force += sum.force;
                wall.stiffness += sum.stiffness;
                wall.contacts += sum.contacts;
            }
        }
    }

    /// The per-grain pass, in up to three parts, each optional: with `GATHER`, add each
    /// grain's cross-block pairs (in pair order, see `neighbours.rs`) and, with `KICK`, apply
    /// the closing half kick v += ½Δt (F + F_damp)/m; with `DRIFT`, the opening half kick of the
    /// next step and the drift x += Δt v, after which the force is reset to the weight and the
    /// torque and ΣF_N to zero, ready for the next step's contacts (so that the force loop need
    /// not make a pass of its own for it). With `DRIFT` it moves the walls too and returns what
    /// [`Self::move_walls`] returns (infinite when the neighbour list must be rebuilt anyway).
    fn gather_pass<const GATHER: bool, const KICK: bool, const DAMP: bool, const DRIFT: bool>(
        &mut self,
    ) -> f64 {
        let (h, dt) = (0.5 * self.dt, self.dt);
        let c = self.material.damping.local;
        let team = self.team();
        let g = &mut self.grains;
        let pl = &self.pairs;
        let (cs, cp, pfn, pforce, pcross): (&[u32], &[u32], &[f64], &[D::Vector], &[D::Angular]) = (
            &pl.cross_start,
            &pl.cross_pairs,
            &pl.fn_,
            &pl.force,
            &pl.cross,
        );
        let (radius, im, ii) = (&g.radius, &g.inv_mass, &g.inv_inertia);
        // Displacements count only against a list built for these grains (after removals the
        // list is rebuilt whatever the displacement).
        let (bp, br) = (&self.build_pos, &self.build_radius);
        let tracked = DRIFT && bp.len() == g.len();
        let k = PassConsts {
            h,
            dt,
            damping: c,
            grav: self.gravity,
            tracked,
        };
        let bounds = shares(size_of(&team), g.len(), pl.block);
        let parts: Vec<_> = split_mut(&mut g.force, &bounds)
            .into_iter()
            .zip(split_mut(&mut g.torque, &bounds))
            .zip(split_mut(&mut g.sum_fn, &bounds))
            .zip(split_mut(&mut g.pos, &bounds))
            .zip(split_mut(&mut g.vel, &bounds))
            .zip(split_mut(&mut g.omega, &bounds))
            .zip(bounds.iter().copied())
            .map(|((((((f, t), s), x), v), w), off)| {
                Mutex::new(Some(ShareMut {
                    off,
                    f,
                    t,
                    s,
                    x,
                    v,
                    w,
                }))
            })
            .collect();
        let mass = &g.mass;
        let cross = CrossPairs {
            cp,
            pfn,
            pforce,
            pcross,
        };
        let (d2, grow) = on_each_thread(team.as_deref(), |th| {
            let Some(m) = take_share(&parts, th) else {
                return (0.0, 0.0);
            };
            let r = m.off..m.off + m.f.len();
            let built = if tracked {
                (&bp[r.clone()], &br[r.clone()])
            } else {
                (&bp[..0], &br[..0])
            };
            let grains = ShareRead {
                im: &im[r.clone()],
                ii: &ii[r.clone()],
                mass: &mass[r.clone()],
                radius: &radius[r.clone()],
                bp: built.0,
                br: built.1,
                cs: if GATHER {
                    &cs[r.start..r.end + 1]
                } else {
                    &cs[..0]
                },
            };
            grain_pass::<D, GATHER, KICK, DAMP, DRIFT>(m, &grains, &cross, &k)
        })
        .into_iter()
        .fold((0.0, 0.0), max2);
        if !DRIFT {
            return 0.0;
        }
        // max_k(|dx_k| + growth_k) ≤ max|dx| + max growth: a safe bound.
        let moved = if tracked {
            d2.sqrt() + grow.max(0.0)
        } else {
            f64::INFINITY
        };
        self.move_walls(moved)
    }

    /// Servo walls (REFERENCE §4): v = a A (σ_target − σ) / (k_sum Δt) towards the grains,
    /// capped at [`SERVO_MAX_STEP`] mean radii per step. With `servo_soft` (compaction) the cap
    /// shrinks with the square of the relative stress error, so that the wall arrives at the
    /// target slowly: a wall still moving fast when the target is reached overshoots it (the
    /// stress it measures lags the packing by a wave transit), and backing off leaves a
    /// locked-in horizontal stress (K0 > 1).
    fn servo(&mut self) {
        if !self
            .walls
            .iter()
            .any(|w| matches!(w.mode, WallMode::Servo { .. }))
        {
            return;
        }
        let (lo, hi) = self.wall_box();
        let n = self.grains.len().max(1) as f64;
        let r_mean = self.grains.radius.iter().sum::<f64>() / n;
        let cap = SERVO_MAX_STEP * r_mean / self.dt;
        for wall in &mut self.walls {
            if let WallMode::Servo { stress } = wall.mode {
                let area = D::cross_section(hi - lo, wall.axis);
                let measured = wall.force / area;
                let cap = if self.servo_soft && stress > 0.0 {
                    let e = ((stress - measured) / stress)
                        .abs()
                        .clamp(SERVO_SOFT_FLOOR, 1.0);
                    cap * e * e
                } else {
                    cap
                };
                let inward = if wall.stiffness > 0.0 {
                    SERVO_GAIN * area * (stress - measured) / (wall.stiffness * self.dt)
                } else {
                    cap
                };
                wall.velocity = wall.side.inward() * inward.clamp(-cap, cap);
            }
        }
    }

    /// The box spanned by the present walls (absent walls: the grains' extent).
    pub fn wall_box(&self) -> (D::Vector, D::Vector) {
        self.bounds()
    }

    /// Normal stress on wall `w` (Pa; force per unit length in 2D of unit thickness).
    pub fn wall_stress(&self, w: usize) -> f64 {
        let (lo, hi) = self.wall_box();
        let wall = &self.walls[w];
        wall.force / D::cross_section(hi - lo, wall.axis)
    }

    /// Elastic energy stored in the contacts' normal and tangential springs (J).
    pub fn elastic_energy(&self) -> f64 {
        let c = LawConsts::new(&self.material, self.dt);
        let g = &self.grains;
        let normal = |delta: f64, rstar: f64, wall: bool| {
            if c.hertz {
                let e = if wall { c.e_gw } else { c.e_gg };
                8.0 / 15.0 * e * rstar.sqrt() * delta.powf(2.5)
            } else {
                0.5 * c.kn * delta * delta
            }
        };
        let tangential = |ft: D::Vector, delta: f64, rstar: f64, wall: bool| {
            let kt = if c.hertz {
                8.0 * (if wall { c.g_gw } else { c.g_gg }) * (rstar * delta).sqrt()
            } else {
                c.kt
            };
            if kt > 0.0 {
                0.5 * ft.length_squared() / kt
            } else {
                0.0
            }
        };
        let mut e = 0.0;
        for p in 0..self.pairs.len() {
            let (i, j) = (self.pairs.i[p] as usize, self.pairs.j[p] as usize);
            let d = (g.pos[j] - g.pos[i]).length();
            let delta = g.radius[i] + g.radius[j] - d;
            if delta > 0.0 {
                let rstar = g.radius[i] * g.radius[j] / (g.radius[i] + g.radius[j]);
                e +=
                    normal(delta, rstar, false) + tangential(self.pairs.ft[p], delta, rstar, false);
            }
        }
        for (q, &(k, w)) in self.wall_pairs.iter().enumerate() {
            let wall = &self.walls[w as usize];
            let delta = -wall.gap(D::get(g.pos[k as usize], wall.axis), g.radius[k as usize]);
            if delta > 0.0 && wall.present() {
                let r = g.radius[k as usize];
                e += normal(delta, r, true) + tangential(self.wall_ft[q], delta, r, true);
            }
        }
        e
    }
}

/// The per-grain pass's constants (see [`World::gather_pass`]).
struct PassConsts<D: Dim> {
    h: f64,
    dt: f64,
    damping: f64,
    grav: D::Vector,
    tracked: bool,
}

/// One thread's share of the grain arrays the per-grain pass writes; `off` is its first grain.
struct ShareMut<'a, D: Dim> {
    off: usize,
    f: &'a mut [D::Vector],
    t: &'a mut [D::Angular],
    s: &'a mut [f64],
    x: &'a mut [D::Vector],
    v: &'a mut [D::Vector],
    w: &'a mut [D::Angular],
}

/// The same share of the arrays the per-grain pass reads (`bp`, `br` empty when untracked;
/// `cs`, with the gather, has one more entry than the share has grains).
struct ShareRead<'a, D: Dim> {
    im: &'a [f64],
    ii: &'a [f64],
    mass: &'a [f64],
    radius: &'a [f64],
    bp: &'a [D::Vector],
    br: &'a [f64],
    cs: &'a [u32],
}

/// The cross-block pairs (all of them; see `neighbours.rs`).
struct CrossPairs<'a, D: Dim> {
    cp: &'a [u32],
    pfn: &'a [f64],
    pforce: &'a [D::Vector],
    pcross: &'a [D::Angular],
}

/// Larger of each component. A bare compare-and-select (one `maxsd`): `f64::max`'s NaN
/// handling would add three instructions to the loop-carried chain of every grain. A NaN is
/// skipped either way (the health check reports it).
#[inline(always)]
fn max2(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    (
        if b.0 > a.0 { b.0 } else { a.0 },
        if b.1 > a.1 { b.1 } else { a.1 },
    )
}

/// The per-grain pass over one share (see [`World::gather_pass`]); returns the largest
/// (squared displacement, growth) since the build when tracked. A function of its own, with
/// every array a slice of the share, so that the compiler keeps the slices in registers and
/// drops the bounds checks.
#[inline(never)]
fn grain_pass<D: Dim, const GATHER: bool, const KICK: bool, const DAMP: bool, const DRIFT: bool>(
    m: ShareMut<'_, D>,
    g: &ShareRead<'_, D>,
    x: &CrossPairs<'_, D>,
    k: &PassConsts<D>,
) -> (f64, f64) {
    let ShareMut {
        off: _,
        f,
        t,
        s,
        x: pos,
        v,
        w,
    } = m;
    let n = f.len();
    let (f, t, s, pos, v, w) = (
        &mut f[..n],
        &mut t[..n],
        &mut s[..n],
        &mut pos[..n],
        &mut v[..n],
        &mut w[..n],
    );
    let (im, ii, mass, radius) = (&g.im[..n], &g.ii[..n], &g.mass[..n], &g.radius[..n]);
    let cs = if GATHER { &g.cs[..n + 1] } else { g.cs };
    let tracked = DRIFT && k.tracked && g.bp.len() >= n && g.br.len() >= n;
    let (h, dt, c, grav) = (k.h, k.dt, k.damping, k.grav);
    let kick = |q: usize, f: D::Vector, t: D::Angular, v: &mut D::Vector, w: &mut D::Angular| {
        if DAMP {
            *v += (f - f.abs_signed_by(*v) * c) * (im[q] * h);
            *w += (t - t.abs_signed_by(*w) * c) * (ii[q] * h);
        } else {
            *v += f * (im[q] * h);
            *w += t * (ii[q] * h);
        }
    };
    let mut acc = (0.0, 0.0);
    for q in 0..n {
        // Each grain's values in locals: one load and one store per array.
        let (mut fq, mut tq) = (f[q], t[q]);
        if GATHER {
            let (c0, c1) = (cs[q] as usize, cs[q + 1] as usize);
            if c0 < c1 {
                let mut sq = s[q];
                for &p in &x.cp[c0..c1] {
                    let p = p as usize;
                    if x.pfn[p].is_nan() {
                        continue;
                    }
                    fq -= x.pforce[p];
                    tq += x.pcross[p] * radius[q];
                    sq += x.pfn[p].max(0.0);
                }
                f[q] = fq;
                t[q] = tq;
                s[q] = sq;
            }
        }
        let (mut vq, mut wq) = (v[q], w[q]);
        if KICK {
            kick(q, fq, tq, &mut vq, &mut wq);
        }
        if DRIFT {
            kick(q, fq, tq, &mut vq, &mut wq);
            let xq = pos[q] + vq * dt;
            pos[q] = xq;
            f[q] = grav * mass[q];
            t[q] = D::Angular::ZERO;
            s[q] = 0.0;
            if tracked {
                acc = max2(acc, ((xq - g.bp[q]).length_squared(), radius[q] - g.br[q]));
            }
        }
        if KICK || DRIFT {
            v[q] = vq;
            w[q] = wq;
        }
    }
    acc
}

/// Grain boundaries of each of `threads` shares of `n` grains: whole blocks of `block` grains,
/// as equal in number as possible, so that a thread handles the same grains in every stage of
/// a step and they stay in its cache. Which thread computes what never changes a result.
fn shares(threads: usize, n: usize, block: usize) -> Vec<usize> {
    let bsz = if block > 0 {
        block
    } else {
        super::neighbours::block_size(n)
    };
    let blocks = n.div_ceil(bsz).max(1);
    let t = threads.clamp(1, blocks);
    (0..=t).map(|k| ((k * blocks / t) * bsz).min(n)).collect()
}

/// `s` cut at `bounds` (from `shares`) into consecutive pieces.
fn split_mut<'a, X>(mut s: &'a mut [X], bounds: &[usize]) -> Vec<&'a mut [X]> {
    let mut out = Vec::with_capacity(bounds.len().saturating_sub(1));
    for w in bounds.windows(2) {
        let (a, r) = std::mem::take(&mut s).split_at_mut(w[1] - w[0]);
        out.push(a);
        s = r;
    }
    out
}

/// Run `f(t)` once on each member t of the team, or `f(0)` here without one.
fn on_each_thread<R: Send>(team: Option<&Team>, f: impl Fn(usize) -> R + Sync) -> Vec<R> {
    match team {
        Some(team) => team.run_collect(f),
        None => vec![f(0)],
    }
}

/// Threads in a team (1 without one).
fn size_of(team: &Option<Arc<Team>>) -> usize {
    team.as_ref().map_or(1, |t| t.size())
}

/// Take share `t` out of its slot (each share is taken by exactly one thread).
fn take_share<X>(parts: &[Mutex<Option<X>>], t: usize) -> Option<X> {
    parts
        .get(t)?
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .take()
}
