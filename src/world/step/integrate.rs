//! Stages 1 and 5, the per-grain passes: kick + drift (with the walls' advance) and
//! gather + kick, fused into one pass between two steps.

use std::sync::Mutex;

use super::super::{WallMode, World};
#[cfg(target_arch = "x86_64")]
use super::grain_quads;
use super::shares::{on_each_thread, shares, size_of, split_mut, take_share};
use crate::math::{Dim, VectorOps};

impl<D: Dim> World<D> {
    /// Stage 1: half kick then drift; returns the largest (displacement + growth) since the
    /// last build.
    pub(super) fn kick_drift(&mut self) -> f64 {
        self.pass::<false, false, true>()
    }

    /// Stage 5 of this step and stage 1 of the next in one pass (see [`Self::steps`]).
    pub(super) fn gather_kick_drift(&mut self) -> f64 {
        self.pass::<true, true, true>()
    }

    /// Stage 5: the cross-block pairs and the closing half kick.
    pub(super) fn gather_kick(&mut self) {
        self.pass::<true, true, false>();
    }

    /// The cross-block pairs alone (stage 5 without its kick, for [`Self::refresh_forces`]).
    pub(super) fn gather(&mut self) {
        self.gather_pass::<true, false, false, false>();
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

    /// The per-grain pass, in up to three parts, each optional: with `GATHER`, add each
    /// grain's cross-block pairs (in pair order, see `neighbours.rs`) and, with `KICK`, apply
    /// the closing half kick v += ½Δt (F + F_damp)/m; with `DRIFT`, the opening half kick of the
    /// next step and the drift x += Δt v, after which the force is reset to the weight and the
    /// torque and ΣF_N to zero, ready for the next step's contacts (so that the force loop need
    /// not make a pass of its own for it). With `DRIFT` it moves the walls too and returns what
    /// [`Self::move_walls`] returns (infinite when the neighbour list must be rebuilt anyway).
    #[allow(clippy::type_complexity)] // one tuple of the pair list's five read-only columns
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
            free_fall: self.free_fall,
            wide: self.wide_kernel && super::kernel::wide_kernel_available(),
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
}

/// The per-grain pass's constants (see [`World::gather_pass`]).
struct PassConsts<D: Dim> {
    h: f64,
    dt: f64,
    damping: f64,
    grav: D::Vector,
    tracked: bool,
    free_fall: bool,
    /// Kicks and drift four grains at a time in the AVX2 copy (`grain_quads.rs`).
    wide: bool,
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
    let kick = |q: usize,
                f: D::Vector,
                t: D::Angular,
                touching: bool,
                v: &mut D::Vector,
                w: &mut D::Angular| {
        if DAMP && touching {
            // Cundall's local damping, −c |F| sign(v) per component; with `free_fall` on
            // grains in contact only: it stands in for the energy lost at contacts, and a
            // grain that has lost its contacts falls at g, not at (1 − c) g.
            *v += (f - f.abs_signed_by(*v) * c) * (im[q] * h);
            *w += (t - t.abs_signed_by(*w) * c) * (ii[q] * h);
        } else {
            *v += f * (im[q] * h);
            *w += t * (ii[q] * h);
        }
    };
    let mut acc = (0.0, 0.0);
    // The grains the AVX2 copy has done, four at a time (after every grain's gather).
    let (mut done, mut gathered) = (0, false);
    #[cfg(target_arch = "x86_64")]
    if k.wide && (KICK || DRIFT) {
        if GATHER {
            for q in 0..n {
                gather_one(q, cs, x, radius, f, t, s);
            }
            gathered = true;
        }
        let consts = grain_quads::Consts {
            h,
            dt,
            damping: c,
            grav: D::to_xyz(grav),
            free_fall: k.free_fall,
        };
        let mut flat = grain_quads::Flat {
            f: flat_mut(f),
            t: flat_mut(t),
            s: &mut *s,
            x: flat_mut(pos),
            v: flat_mut(v),
            w: flat_mut(w),
            im,
            ii,
            mass,
            radius,
            bp: if tracked { flat(&g.bp[..n]) } else { &[] },
            br: if tracked { &g.br[..n] } else { &[] },
        };
        let (vd, ad) = (D::DIM, std::mem::size_of::<D::Angular>() / 8);
        // SAFETY: `wide` only where the CPU has AVX2 (`World::wide_kernel`); the flat arrays
        // hold the share's n grains (`grain_quads` checks their lengths).
        (done, acc) = unsafe {
            match (vd, ad) {
                (2, 1) => grain_quads::grain_quads::<2, 1, KICK, DAMP, DRIFT>(
                    &mut flat, &consts, n, tracked,
                ),
                _ => grain_quads::grain_quads::<3, 3, KICK, DAMP, DRIFT>(
                    &mut flat, &consts, n, tracked,
                ),
            }
        };
    }
    for q in done..n {
        if GATHER && !gathered {
            gather_one(q, cs, x, radius, f, t, s);
        }
        // Each grain's values in locals: one load and one store per array.
        let (fq, tq) = (f[q], t[q]);
        let (mut vq, mut wq) = (v[q], w[q]);
        let touching = !k.free_fall || s[q] > 0.0;
        if KICK {
            kick(q, fq, tq, touching, &mut vq, &mut wq);
        }
        if DRIFT {
            kick(q, fq, tq, touching, &mut vq, &mut wq);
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

/// Add grain q's cross-block pairs (in pair order) to its force, torque and ΣF_N: −F for the
/// pair's later grain, its torque arm's share n × F_t · Rq, and max(F_n, 0). A pair apart
/// (normal force NaN) adds nothing.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gather_one<D: Dim>(
    q: usize,
    cs: &[u32],
    x: &CrossPairs<'_, D>,
    radius: &[f64],
    f: &mut [D::Vector],
    t: &mut [D::Angular],
    s: &mut [f64],
) {
    let (c0, c1) = (cs[q] as usize, cs[q + 1] as usize);
    if c0 < c1 {
        let (mut fq, mut tq, mut sq) = (f[q], t[q], s[q]);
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

/// An array of vectors (DVec2, DVec3 or f64: `repr(C)` rows of f64, no padding) as its f64.
#[cfg(target_arch = "x86_64")]
fn flat<V: VectorOps>(a: &[V]) -> &[f64] {
    const { assert!(std::mem::size_of::<V>().is_multiple_of(8) && std::mem::align_of::<V>() == 8) };
    // SAFETY: V is made of f64 only (size a multiple of 8, alignment 8, no padding: checked
    // above and by the types' definitions), so the memory is len × size/8 valid f64.
    unsafe { std::slice::from_raw_parts(a.as_ptr().cast(), std::mem::size_of_val(a) / 8) }
}

/// [`flat`] for a mutable array.
#[cfg(target_arch = "x86_64")]
fn flat_mut<V: VectorOps>(a: &mut [V]) -> &mut [f64] {
    const { assert!(std::mem::size_of::<V>().is_multiple_of(8) && std::mem::align_of::<V>() == 8) };
    // SAFETY: as in `flat`; the borrow of `a` is moved into the result.
    unsafe { std::slice::from_raw_parts_mut(a.as_mut_ptr().cast(), std::mem::size_of_val(a) / 8) }
}
