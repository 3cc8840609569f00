//! Turn a validated [`Scene`] into a [`World`].

use super::generate::{Rng, random_placement};
use super::{GrainInit, GrainsSpec, Scene, SceneError, wall_indices};
use crate::math::{Dim, VectorOps};
use crate::physics::{ContactLaw, ContactStyle, critical_time_step, with_style};
use crate::world::{Side, Wall, WallMode, World};

/// Default time-step fraction of each law, [`ContactStyle::default_fraction`] (see
/// [`World::update_time_step`]).
pub fn default_fraction(law: &ContactLaw) -> f64 {
    with_style!(law, s => s.default_fraction())
}

impl Scene {
    /// The grains of the scene as they enter the world (generated, read or listed).
    /// `csv_override` replaces the scene's grain source (the `bench --grains` option).
    pub fn grain_inits(
        &self,
        csv_override: Option<&[[f64; 4]]>,
    ) -> Result<Vec<GrainInit>, SceneError> {
        let dim = self.dimension().number();
        let from_rows = |rows: &[[f64; 4]]| -> Vec<GrainInit> {
            rows.iter()
                .map(|r| GrainInit {
                    pos: [r[0], r[1], r[2]],
                    r: r[3],
                    r_final: r[3],
                    vel: [0.0; 3],
                    spin: [0.0; 3],
                    blocked: false,
                })
                .collect()
        };
        if let Some(rows) = csv_override {
            return Ok(from_rows(rows));
        }
        match &self.file.grains {
            GrainsSpec::Generate {
                count,
                r_min,
                r_max,
                initial_scale,
            } => {
                let mut rng = Rng::new(self.file.seed);
                random_placement(
                    *count,
                    *r_min,
                    *r_max,
                    *initial_scale,
                    &self.file.domain.size,
                    &mut rng,
                )
                .map_err(|m| self.err("grains.count", m))
            }
            GrainsSpec::Csv { path } => {
                let rows = super::read_csv(&self.resolve(path), dim)
                    .map_err(|m| self.err("grains.path", m))?;
                Ok(from_rows(&rows))
            }
            GrainsSpec::List { list } => Ok(list
                .iter()
                .map(|g| {
                    let mut p = [0.0; 3];
                    let mut v = [0.0; 3];
                    let mut s = [0.0; 3];
                    p[..dim].copy_from_slice(&g.pos);
                    v[..g.vel.len()].copy_from_slice(&g.vel);
                    if dim == 2 {
                        if let Some(&w) = g.spin.first() {
                            s[0] = w;
                        }
                    } else {
                        s[..g.spin.len()].copy_from_slice(&g.spin);
                    }
                    GrainInit {
                        pos: p,
                        r: g.r,
                        r_final: g.r,
                        vel: v,
                        spin: s,
                        blocked: g.blocked,
                    }
                })
                .collect()),
        }
    }
}

/// Build the world of a scene (dimension `D` must match `scene.file.dim`). Gravity is set as
/// the scene says; the paper protocol switches it off for formation itself.
pub fn build_world<D: Dim>(
    scene: &Scene,
    csv_override: Option<&[[f64; 4]]>,
) -> Result<World<D>, SceneError> {
    let f = &scene.file;
    if f.dim as usize != D::DIM {
        return Err(scene.err(
            "dim",
            format!("internal: a {}D world for a {}D scene", D::DIM, f.dim),
        ));
    }
    let size = &f.domain.size;
    let mut walls = Vec::new();
    for (axis, &extent) in size.iter().enumerate() {
        for (side, pos) in [(Side::Lower, 0.0), (Side::Upper, extent)] {
            let mut w = Wall::new(axis, side, pos);
            w.friction = f.domain.wall_friction;
            walls.push(w);
        }
    }
    for name in &f.domain.open {
        for w in wall_indices(name, D::DIM).unwrap_or_default() {
            walls[w].mode = WallMode::Absent;
        }
    }
    for m in &f.domain.moving {
        for w in wall_indices(&m.wall, D::DIM).unwrap_or_default() {
            walls[w].mode = WallMode::Moving {
                velocity: m.velocity,
            };
            walls[w].velocity = m.velocity;
        }
    }
    let gravity = D::unit(D::VERTICAL) * (-f.domain.gravity);
    let mut world = World::<D>::new(walls, f.material, gravity);
    let mut inits = scene.grain_inits(csv_override)?;
    sort_spatially(&mut inits, D::DIM);
    for g in &inits {
        let pos = D::from_xyz(g.pos);
        world.grains.push(pos, g.r, f.material.density, g.blocked);
        let k = world.grains.len() - 1;
        world.grains.radius0[k] = g.r_final;
        world.grains.vel[k] = D::from_xyz(g.vel);
        world.grains.omega[k] = spin::<D>(g.spin);
        if g.blocked {
            world.grains.omega[k] = D::Angular::ZERO;
        }
    }
    let n = inits.len().max(1) as f64;
    let r_mean = inits.iter().map(|g| g.r_final).sum::<f64>() / n;
    world.skin = f.time.skin * r_mean.max(1e-12);
    world.parallel = f.time.threads != 1;
    world.update_time_step(
        f.time.dt,
        f.time
            .fraction
            .unwrap_or_else(|| default_fraction(&f.material.law)),
    );
    world.refresh_forces();
    Ok(world)
}

/// Order grains along a Z-order (Morton) curve over cells of one largest diameter, so that
/// neighbours in space are near in memory and each block of the force loop is a compact patch
/// (few pairs cross between blocks). Within a cell, by x. The order is a pure function of the
/// grains, so it is the same on every machine and thread count.
fn sort_spatially(inits: &mut [GrainInit], dim: usize) {
    let h = 2.0 * inits.iter().map(|g| g.r_final).fold(0.0, f64::max);
    if h <= 0.0 || !h.is_finite() || inits.is_empty() {
        return;
    }
    let mut lo = [f64::INFINITY; 3];
    for g in inits.iter() {
        for (a, l) in lo.iter_mut().enumerate().take(dim) {
            *l = l.min(g.pos[a]);
        }
    }
    let key = |g: &GrainInit| {
        let mut code = 0u64;
        for (a, (&p, &l)) in g.pos.iter().zip(lo.iter()).enumerate().take(dim) {
            // Up to 21 bits per axis (2M cells) is far beyond any scene.
            let c = ((p - l) / h).floor().clamp(0.0, 2_097_151.0) as u64;
            code |= spread_bits(c, dim) << a;
        }
        (code, g.pos[0].to_bits())
    };
    inits.sort_by_key(key);
}

/// Spread the low 21 bits of `x` so that bit k moves to bit k·dim (Morton interleaving).
fn spread_bits(x: u64, dim: usize) -> u64 {
    let mut out = 0u64;
    for k in 0..21 {
        out |= ((x >> k) & 1) << (k * dim);
    }
    out
}

/// A spin from `[wz, _, _]` in 2D or `[wx, wy, wz]` in 3D.
fn spin<D: Dim>(s: [f64; 3]) -> D::Angular {
    if D::DIM == 2 {
        D::ang_from_xyz([0.0, 0.0, s[0]])
    } else {
        D::ang_from_xyz(s)
    }
}

impl<D: Dim> World<D> {
    /// Recompute the time step from the current smallest grain (after radii changed): a fixed
    /// `dt` if given, else `fraction` of the critical step. A vanishing grain cannot collapse the
    /// step: radii are floored at 1 % of the mean initial radius.
    pub fn update_time_step(&mut self, fixed: Option<f64>, fraction: f64) {
        if let Some(dt) = fixed {
            self.dt = dt;
            return;
        }
        let g = &self.grains;
        if g.is_empty() {
            self.dt = if self.dt > 0.0 { self.dt } else { 1e-6 };
            return;
        }
        let r0_mean = g.radius0.iter().sum::<f64>() / g.len() as f64;
        let floor = 0.01 * r0_mean;
        let r_min = g
            .radius
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
            .max(floor);
        let m_min = self.material.density * D::grain_volume(r_min);
        self.dt = critical_time_step(&self.material, m_min, r_min, fraction);
    }
}
