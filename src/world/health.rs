//! Watchdogs: non-finite state, runaway energy, grains escaping the walls.

use super::{Side, World};
use crate::math::{Dim, VectorOps};

/// What went wrong, naming the grain.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum HealthError {
    /// A position, velocity, spin or force is NaN or infinite.
    #[error(
        "grain {id} has a non-finite {what} at step {step}: the time step is too large for the contacts (stiffer than the step allows?) or a grain vanished"
    )]
    NonFinite {
        /// Stable grain id.
        id: u32,
        /// Which quantity.
        what: &'static str,
        /// Step number.
        step: u64,
    },
    /// A grain left the box through a wall.
    #[error(
        "grain {id} escaped through the {wall} wall at step {step} (overlap larger than its radius): the contact is too soft for the load, or the time step too large"
    )]
    Escaped {
        /// Stable grain id.
        id: u32,
        /// Which wall.
        wall: String,
        /// Step number.
        step: u64,
    },
    /// Kinetic energy grew far beyond what the loads can supply.
    #[error(
        "kinetic energy {energy:.3e} J exceeds the bound {bound:.3e} J at step {step} (fastest grain {id}): the integration is unstable"
    )]
    Runaway {
        /// Kinetic energy (J).
        energy: f64,
        /// The bound it broke (J).
        bound: f64,
        /// Fastest grain.
        id: u32,
        /// Step number.
        step: u64,
    },
}

impl<D: Dim> World<D> {
    /// Check every grain: finite state, inside the walls (within its radius), and kinetic
    /// energy below `energy_bound` (J; pass infinity to skip).
    pub fn check_health(&self, energy_bound: f64) -> Result<(), HealthError> {
        let g = &self.grains;
        let step = self.steps;
        for k in 0..g.len() {
            let id = g.id[k];
            let checks: [(&'static str, bool); 4] = [
                ("position", g.pos[k].is_finite_all()),
                ("velocity", g.vel[k].is_finite_all()),
                ("spin", g.omega[k].is_finite_all()),
                (
                    "force",
                    g.force[k].is_finite_all() && g.radius[k].is_finite(),
                ),
            ];
            if let Some((what, _)) = checks.iter().find(|(_, ok)| !ok) {
                return Err(HealthError::NonFinite { id, what, step });
            }
            for wall in self.walls.iter().filter(|w| w.present()) {
                if wall.gap(D::get(g.pos[k], wall.axis), g.radius[k]) < -g.radius[k] {
                    let names = ["x", "y", "z"];
                    let side = if wall.side == Side::Lower {
                        "lower"
                    } else {
                        "upper"
                    };
                    return Err(HealthError::Escaped {
                        id,
                        wall: format!("{side} {}", names[wall.axis]),
                        step,
                    });
                }
            }
        }
        let ke = g.kinetic_energy();
        if ke > energy_bound {
            let id = (0..g.len())
                .max_by(|&a, &b| {
                    g.vel[a]
                        .length_squared()
                        .total_cmp(&g.vel[b].length_squared())
                })
                .map_or(0, |k| g.id[k]);
            return Err(HealthError::Runaway {
                energy: ke,
                bound: energy_bound,
                id,
                step,
            });
        }
        Ok(())
    }
}
