//! One time step, velocity Verlet, in five stages:
//!
//! 1. **kick + drift**: v += ½Δt (F + F_damp)/m, x += Δt v (rotations likewise); moving and
//!    servo walls advance; the largest displacement since the last neighbour build is tracked;
//! 2. **neighbours**: rebuild the Verlet list when a grain may have crossed half the skin;
//! 3. **forces**: grain–grain contacts, grain–wall contacts, gravity (ΣF_N per grain and the
//!    force and stiffness on each wall are gathered here);
//! 4. **kick**: v += ½Δt (F + F_damp)/m;
//! 5. **servo**: servo walls set their next velocity from the stress they measured.
//!
//! Local (Cundall) damping enters only the kicks; `grains.force` keeps the undamped net force,
//! so the unbalanced-force ratio measures true equilibrium.

use std::time::Instant;

use rayon::prelude::*;

use super::neighbours::BLOCK;
use super::{PairList, WallMode, World};
use crate::math::{Dim, VectorOps};
use crate::physics::{LawConsts, PairInput, pair_force, pair_force_law};

/// The grain arrays the contact kernel reads (borrowed apart from the force arrays it writes).
struct KernelView<'a, D: Dim> {
    pos: &'a [D::Vector],
    vel: &'a [D::Vector],
    omega: &'a [D::Angular],
    radius: &'a [f64],
    mass: &'a [f64],
}

/// Grains per rayon task in the element-wise loops.
const MIN_LEN: usize = 1024;

/// Servo gain `a` of REFERENCE §4 and the cap on a servo wall's travel per step, as a fraction
/// of the mean grain radius.
pub const SERVO_GAIN: f64 = 0.5;
/// See [`SERVO_GAIN`].
pub const SERVO_MAX_STEP: f64 = 1e-3;

impl<D: Dim> World<D> {
    /// Advance one time step. See the module documentation for the order of the stages.
    pub fn step(&mut self) {
        let t0 = Instant::now();
        let moved = self.kick_drift();
        let t1 = Instant::now();
        self.update_neighbours(moved);
        let t2 = Instant::now();
        let c = LawConsts::new(&self.material, self.dt);
        self.pair_forces(&c);
        let t3 = Instant::now();
        self.wall_and_body_forces(&c);
        let t4 = Instant::now();
        self.kick();
        self.servo();
        self.time += self.dt;
        self.steps += 1;
        let t5 = Instant::now();
        self.times.integrate += (t1 - t0).as_secs_f64() + (t5 - t4).as_secs_f64() * 0.5;
        self.times.neighbours += (t2 - t1).as_secs_f64();
        self.times.contacts += (t3 - t2).as_secs_f64();
        self.times.walls += (t4 - t3).as_secs_f64() + (t5 - t4).as_secs_f64() * 0.5;
    }

    /// Compute forces for the current state without moving anything (after building a world,
    /// so that the first kick uses real forces).
    pub fn refresh_forces(&mut self) {
        self.update_neighbours(f64::INFINITY);
        let c = LawConsts::new(&self.material, self.dt);
        self.pair_forces(&c);
        self.wall_and_body_forces(&c);
    }

    fn use_threads(&self) -> bool {
        self.parallel && rayon::current_num_threads() > 1
    }

    /// Half kick then drift; returns the largest (displacement + growth) since the last build.
    fn kick_drift(&mut self) -> f64 {
        if self.material.damping.local > 0.0 {
            self.kick_drift_impl::<true>()
        } else {
            self.kick_drift_impl::<false>()
        }
    }

    fn kick_drift_impl<const DAMP: bool>(&mut self) -> f64 {
        let (h, dt) = (0.5 * self.dt, self.dt);
        let c = self.material.damping.local;
        let parallel = self.parallel && self.grains.len() >= 4 * MIN_LEN;
        let g = &mut self.grains;
        let moved = if g.len() == self.build_pos.len() {
            let (force, torque, im, ii, radius) =
                (&g.force, &g.torque, &g.inv_mass, &g.inv_inertia, &g.radius);
            let (bp, br) = (&self.build_pos, &self.build_radius);
            // Returns (squared displacement, growth) since the build.
            let one = |k: usize,
                       x: &mut D::Vector,
                       v: &mut D::Vector,
                       w: &mut D::Angular|
             -> (f64, f64) {
                let (f, t) = (force[k], torque[k]);
                if DAMP {
                    *v += (f - f.abs_signed_by(*v) * c) * (im[k] * h);
                    *w += (t - t.abs_signed_by(*w) * c) * (ii[k] * h);
                } else {
                    *v += f * (im[k] * h);
                    *w += t * (ii[k] * h);
                }
                *x += *v * dt;
                ((*x - bp[k]).length_squared(), radius[k] - br[k])
            };
            let max2 = |a: (f64, f64), b: (f64, f64)| (a.0.max(b.0), a.1.max(b.1));
            let (d2, grow) = if parallel {
                g.pos
                    .par_iter_mut()
                    .zip(g.vel.par_iter_mut())
                    .zip(g.omega.par_iter_mut())
                    .enumerate()
                    .with_min_len(MIN_LEN)
                    .map(|(k, ((x, v), w))| one(k, x, v, w))
                    .reduce(|| (0.0, 0.0), max2)
            } else {
                g.pos
                    .iter_mut()
                    .zip(g.vel.iter_mut())
                    .zip(g.omega.iter_mut())
                    .enumerate()
                    .map(|(k, ((x, v), w))| one(k, x, v, w))
                    .fold((0.0, 0.0), max2)
            };
            // max_k(|dx_k| + growth_k) ≤ max|dx| + max growth: a safe bound.
            d2.sqrt() + grow.max(0.0)
        } else {
            f64::INFINITY
        };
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
    fn pair_forces(&mut self, c: &LawConsts) {
        if c.hertz {
            self.pair_forces_blocked::<true>(c)
        } else {
            self.pair_forces_blocked::<false>(c)
        }
    }

    /// The contact of pair `(i, j)`, or `None` when the two grains do not touch.
    ///
    /// # Safety
    /// `i` and `j` must be below the length of every array of `v`. The neighbour list only holds
    /// such pairs: it is built from `0..len` and remapped on removals, and
    /// [`Self::check_pair_indices`] asserts it after every build.
    #[inline(always)]
    unsafe fn pair_contact<const HERTZ: bool>(
        c: &LawConsts,
        v: &KernelView<'_, D>,
        i: usize,
        j: usize,
        ft_old: D::Vector,
    ) -> Option<crate::physics::PairOutput<D>> {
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
        let d2 = dx.length_squared();
        let rs = ri + rj;
        if d2 >= rs * rs || d2 == 0.0 {
            return None;
        }
        let d = d2.sqrt();
        let n = dx * (1.0 / d);
        // SAFETY: as above.
        let (vi, vj, wi, wj) = unsafe {
            (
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
            delta: rs - d,
            vrel,
            rstar: if HERTZ { ri * rj / rs } else { 0.0 },
            mstar,
            ft_old,
            mu: c.mu,
            wall: false,
        };
        Some(pair_force_law::<D, HERTZ>(c, &input))
    }

    /// The invariant the unchecked accesses rest on: every pair index is a valid grain slot and
    /// every pair of a block has its first grain in that block.
    fn check_pair_indices(&self) {
        let n = self.grains.len();
        let pl = &self.pairs;
        let ok_idx = pl.i.iter().chain(&pl.j).all(|&k| (k as usize) < n);
        let ok_blocks = pl.block_start.len() == n.div_ceil(BLOCK) + 1
            && (0..pl.block_start.len() - 1).all(|b| {
                (pl.block_start[b] as usize..pl.block_start[b + 1] as usize)
                    .all(|p| pl.i[p] as usize / BLOCK == b)
            });
        assert!(
            ok_idx && ok_blocks,
            "neighbour list inconsistent with the grains (a bug: please report it)"
        );
    }

    fn pair_forces_blocked<const HERTZ: bool>(&mut self, c: &LawConsts) {
        let threads = self.use_threads();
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
            cross_start,
            cross_pairs,
        } = &mut self.pairs;
        let (pi, pj, bs): (&[u32], &[u32], &[u32]) = (pi, pj, block_start);
        let blocks = n.div_ceil(BLOCK);
        let mut tasks = Vec::with_capacity(blocks);
        let (mut ft_r, mut fn_r, mut pf_r, mut pc_r) =
            (&mut ft[..], &mut fn_[..], &mut pforce[..], &mut pcross[..]);
        let (mut f_r, mut t_r, mut s_r) = (&mut g.force[..], &mut g.torque[..], &mut g.sum_fn[..]);
        for b in 0..blocks {
            let np = (bs[b + 1] - bs[b]) as usize;
            let ng = BLOCK.min(n - b * BLOCK);
            let (a, r) = std::mem::take(&mut ft_r).split_at_mut(np);
            ft_r = r;
            let (bn, r) = std::mem::take(&mut fn_r).split_at_mut(np);
            fn_r = r;
            let (pf, r) = std::mem::take(&mut pf_r).split_at_mut(np);
            pf_r = r;
            let (pc, r) = std::mem::take(&mut pc_r).split_at_mut(np);
            pc_r = r;
            let (f, r) = std::mem::take(&mut f_r).split_at_mut(ng);
            f_r = r;
            let (t, r) = std::mem::take(&mut t_r).split_at_mut(ng);
            t_r = r;
            let (sf, r) = std::mem::take(&mut s_r).split_at_mut(ng);
            s_r = r;
            tasks.push((b, a, bn, pf, pc, f, t, sf));
        }
        let run = |(b, ft_b, fn_b, pf_b, pc_b, f_b, t_b, s_b): (
            usize,
            &mut [D::Vector],
            &mut [f64],
            &mut [D::Vector],
            &mut [D::Angular],
            &mut [D::Vector],
            &mut [D::Angular],
            &mut [f64],
        )| {
            f_b.fill(D::Vector::ZERO);
            t_b.fill(D::Angular::ZERO);
            s_b.fill(0.0);
            let base = b * BLOCK;
            let end = base + f_b.len();
            let p0 = bs[b] as usize;
            for k in 0..ft_b.len() {
                let (i, j) = (pi[p0 + k] as usize, pj[p0 + k] as usize);
                // SAFETY: pair indices are valid slots (check_pair_indices after every build).
                match unsafe { Self::pair_contact::<HERTZ>(c, &view, i, j, ft_b[k]) } {
                    Some(out) => {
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
                                *t_b.get_unchecked_mut(lj) +=
                                    out.cross * *view.radius.get_unchecked(j);
                                *s_b.get_unchecked_mut(lj) += fpos;
                            } else {
                                pf_b[k] = out.force_i;
                                pc_b[k] = out.cross;
                            }
                        }
                        ft_b[k] = out.ft_spring;
                        fn_b[k] = out.fn_;
                    }
                    None => {
                        ft_b[k] = D::Vector::ZERO;
                        fn_b[k] = f64::NAN;
                    }
                }
            }
        };
        if threads {
            tasks.into_par_iter().for_each(run);
        } else {
            tasks.into_iter().for_each(run);
        }
        // Cross pairs, added to their second grain in pair order.
        let (cs, cp, pfn, pforce, pcross, radius): (
            &[u32],
            &[u32],
            &[f64],
            &[D::Vector],
            &[D::Angular],
            &[f64],
        ) = (cross_start, cross_pairs, fn_, pforce, pcross, &g.radius);
        let add = |(k, (f, (t, s))): (usize, (&mut D::Vector, (&mut D::Angular, &mut f64)))| {
            for &p in &cp[cs[k] as usize..cs[k + 1] as usize] {
                let p = p as usize;
                if pfn[p].is_nan() {
                    continue;
                }
                *f -= pforce[p];
                *t += pcross[p] * radius[k];
                *s += pfn[p].max(0.0);
            }
        };
        if threads && n >= 4 * MIN_LEN {
            g.force
                .par_iter_mut()
                .zip(g.torque.par_iter_mut().zip(g.sum_fn.par_iter_mut()))
                .enumerate()
                .with_min_len(MIN_LEN)
                .for_each(add);
        } else {
            g.force
                .iter_mut()
                .zip(g.torque.iter_mut().zip(g.sum_fn.iter_mut()))
                .enumerate()
                .for_each(add);
        }
    }

    fn wall_and_body_forces(&mut self, c: &LawConsts) {
        for wall in &mut self.walls {
            wall.force = 0.0;
            wall.stiffness = 0.0;
            wall.contacts = 0;
        }
        let g = &mut self.grains;
        for q in 0..self.wall_pairs.len() {
            let (k, w) = (self.wall_pairs[q].0 as usize, self.wall_pairs[q].1 as usize);
            let wall = &mut self.walls[w];
            let r = g.radius[k];
            let gap = wall.gap(D::get(g.pos[k], wall.axis), r);
            if gap >= 0.0 || !wall.present() {
                self.wall_ft[q] = D::Vector::ZERO;
                self.wall_fn[q] = 0.0;
                continue;
            }
            let n = D::unit(wall.axis) * (-wall.side.inward());
            let vwall = D::unit(wall.axis) * wall.velocity;
            let vrel = vwall - (g.vel[k] + D::ang_cross(g.omega[k], n * r));
            let input = PairInput::<D> {
                n,
                delta: -gap,
                vrel,
                rstar: r,
                mstar: g.mass[k],
                ft_old: self.wall_ft[q],
                mu: wall.friction,
                wall: true,
            };
            let out = pair_force(c, &input);
            g.force[k] += out.force_i;
            g.torque[k] += out.cross * r;
            g.sum_fn[k] += out.fn_.max(0.0);
            self.wall_ft[q] = out.ft_spring;
            self.wall_fn[q] = out.fn_;
            wall.force += out.fn_.max(0.0);
            wall.stiffness += out.kn;
            wall.contacts += 1;
        }
        let grav = self.gravity;
        if grav != D::Vector::ZERO {
            for k in 0..g.len() {
                g.force[k] += grav * g.mass[k];
            }
        }
    }

    fn kick(&mut self) {
        if self.material.damping.local > 0.0 {
            self.kick_impl::<true>()
        } else {
            self.kick_impl::<false>()
        }
    }

    fn kick_impl<const DAMP: bool>(&mut self) {
        let h = 0.5 * self.dt;
        let c = self.material.damping.local;
        let parallel = self.parallel && self.grains.len() >= 4 * MIN_LEN;
        let g = &mut self.grains;
        let (force, torque, im, ii) = (&g.force, &g.torque, &g.inv_mass, &g.inv_inertia);
        let one = |k: usize, v: &mut D::Vector, w: &mut D::Angular| {
            let (f, t) = (force[k], torque[k]);
            if DAMP {
                *v += (f - f.abs_signed_by(*v) * c) * (im[k] * h);
                *w += (t - t.abs_signed_by(*w) * c) * (ii[k] * h);
            } else {
                *v += f * (im[k] * h);
                *w += t * (ii[k] * h);
            }
        };
        if parallel {
            g.vel
                .par_iter_mut()
                .zip(g.omega.par_iter_mut())
                .enumerate()
                .with_min_len(MIN_LEN)
                .for_each(|(k, (v, w))| one(k, v, w));
        } else {
            g.vel
                .iter_mut()
                .zip(g.omega.iter_mut())
                .enumerate()
                .for_each(|(k, (v, w))| one(k, v, w));
        }
    }

    /// Servo walls (REFERENCE §4): v = a A (σ_target − σ) / (k_sum Δt) towards the grains,
    /// capped at [`SERVO_MAX_STEP`] mean radii per step.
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
