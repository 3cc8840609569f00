//! Per-grain state in structure-of-arrays form.

use crate::math::{Dim, VectorOps};

/// Every grain's state, one `Vec` per quantity, all of the same length.
///
/// Index `k` is a grain's current slot; `id[k]` is its stable identity (slots are compacted when
/// fully dissolved grains are removed, ids never change).
#[derive(Clone, Debug, Default)]
pub struct Grains<D: Dim> {
    /// Stable identity of the grain in each slot.
    pub id: Vec<u32>,
    /// Centre position (m).
    pub pos: Vec<D::Vector>,
    /// Velocity (m/s).
    pub vel: Vec<D::Vector>,
    /// Angular velocity (rad/s).
    pub omega: Vec<D::Angular>,
    /// Current radius (m).
    pub radius: Vec<f64>,
    /// Radius when the grain was made (the reference for mass loss).
    pub radius0: Vec<f64>,
    /// Mass (kg; 2D disks of unit thickness).
    pub mass: Vec<f64>,
    /// 1 / mass.
    pub inv_mass: Vec<f64>,
    /// 1 / moment of inertia; 0 when rotation is blocked.
    pub inv_inertia: Vec<f64>,
    /// Rotation blocked (the paper's hindered rotation, HR).
    pub rot_blocked: Vec<bool>,
    /// Net force of the last step, damping excluded (N).
    pub force: Vec<D::Vector>,
    /// Net torque of the last step, damping excluded (N m).
    pub torque: Vec<D::Angular>,
    /// Sum of the normal contact force magnitudes on the grain, walls included (N): ΣF_N.
    pub sum_fn: Vec<f64>,
}

impl<D: Dim> Grains<D> {
    /// Number of grains.
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    /// No grains at all.
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }

    /// Append a grain at rest with `radius`, `density` and the blocked-rotation flag.
    pub fn push(&mut self, pos: D::Vector, radius: f64, density: f64, blocked: bool) {
        let id = self.id.len() as u32;
        self.id.push(id);
        self.pos.push(pos);
        self.vel.push(D::Vector::ZERO);
        self.omega.push(D::Angular::ZERO);
        self.radius.push(radius);
        self.radius0.push(radius);
        self.mass.push(0.0);
        self.inv_mass.push(0.0);
        self.inv_inertia.push(0.0);
        self.rot_blocked.push(blocked);
        self.force.push(D::Vector::ZERO);
        self.torque.push(D::Angular::ZERO);
        self.sum_fn.push(0.0);
        let k = self.len() - 1;
        self.update_mass(k, density);
    }

    /// Recompute mass and inertia of grain `k` from its current radius.
    #[inline]
    pub fn update_mass(&mut self, k: usize, density: f64) {
        let r = self.radius[k];
        let m = density * D::grain_volume(r);
        self.mass[k] = m;
        self.inv_mass[k] = if m > 0.0 { 1.0 / m } else { 0.0 };
        self.inv_inertia[k] = if self.rot_blocked[k] || m <= 0.0 {
            0.0
        } else {
            1.0 / (D::INERTIA_FACTOR * m * r * r)
        };
    }

    /// Mean radius of the grains present (m; 0 with none).
    pub fn mean_radius(&self) -> f64 {
        if self.radius.is_empty() {
            0.0
        } else {
            self.radius.iter().sum::<f64>() / self.radius.len() as f64
        }
    }

    /// Set the blocked-rotation flag of grain `k` (and its inertia).
    pub fn set_blocked(&mut self, k: usize, blocked: bool, density: f64) {
        self.rot_blocked[k] = blocked;
        if blocked {
            self.omega[k] = D::Angular::ZERO;
        }
        self.update_mass(k, density);
    }

    /// Keep only the grains for which `keep[k]` is true, preserving order.
    pub fn retain(&mut self, keep: &[bool]) {
        fn filter<T: Copy>(v: &mut Vec<T>, keep: &[bool]) {
            let mut k = 0;
            v.retain(|_| {
                k += 1;
                keep[k - 1]
            });
        }
        filter(&mut self.id, keep);
        filter(&mut self.pos, keep);
        filter(&mut self.vel, keep);
        filter(&mut self.omega, keep);
        filter(&mut self.radius, keep);
        filter(&mut self.radius0, keep);
        filter(&mut self.mass, keep);
        filter(&mut self.inv_mass, keep);
        filter(&mut self.inv_inertia, keep);
        filter(&mut self.rot_blocked, keep);
        filter(&mut self.force, keep);
        filter(&mut self.torque, keep);
        filter(&mut self.sum_fn, keep);
    }

    /// Total kinetic energy, translational and rotational (J).
    pub fn kinetic_energy(&self) -> f64 {
        let mut e = 0.0;
        for k in 0..self.len() {
            e += 0.5 * self.mass[k] * self.vel[k].length_squared();
            if self.inv_inertia[k] > 0.0 {
                e += 0.5 * self.omega[k].length_squared() / self.inv_inertia[k];
            }
        }
        e
    }
}
