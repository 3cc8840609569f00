//! One time step, velocity Verlet, in five stages, in this order:
//!
//! 1. **kick + drift** (`integrate.rs`): v += ½Δt (F + F_damp)/m, x += Δt v (rotations likewise);
//!    each grain's force is reset to its weight, its torque and ΣF_N to zero; moving and servo
//!    walls advance (servo walls at the velocity stage 4 set); the largest displacement since the
//!    last neighbour build is tracked;
//! 2. **neighbours** (`rebuild.rs`): rebuild the Verlet list of grain pairs and of grain–wall
//!    pairs when a grain may have crossed half the skin;
//! 3. **contacts** (`forces.rs`, `kernel.rs`), block by block, added to each grain's weight: the
//!    block's grain–grain contacts (in windows of 16 pairs: which may touch, then their
//!    geometry, so that the square roots of several pairs overlap, then their forces), then its
//!    grain–wall contacts (ΣF_N per grain and each wall's force and stiffness are gathered
//!    here);
//! 4. **servo** (`servo.rs`): servo walls set their next velocity from the stress they measured;
//! 5. **gather + kick** (`integrate.rs`), grain by grain: the forces of the pairs that cross
//!    blocks, then v += ½Δt (F + F_damp)/m.
//!
//! [`World::steps`] calls them in this order, each timed into its own counter of
//! [`StageTimes`]. It runs stage 5 of one step and stage 1 of the next as one pass over the
//! grains (same numbers, one pass fewer); on a CPU with AVX2 that pass's kicks and drift run
//! four grains per vector (`grain_quads.rs`).
//!
//! With several threads, the grains are cut into one share of whole blocks per thread
//! (`shares.rs`) and each stage runs the shares in parallel; which thread computes a block never
//! changes its numbers, so any thread count gives the same bits.
//!
//! Local (Cundall) damping enters only the kicks; `grains.force` keeps the undamped net force,
//! so the unbalanced-force ratio measures true equilibrium.

mod forces;
mod grain_quads;
mod integrate;
mod kernel;
mod lanes;
mod near;
mod rebuild;
mod records;
mod servo;
mod shares;
mod wall_contacts;

pub use kernel::wide_kernel_available;

use std::time::Instant;

#[cfg(doc)]
use super::StageTimes;
use super::World;
use crate::math::Dim;

impl<D: Dim> World<D> {
    /// Advance one time step. See the module documentation for the order of the stages.
    pub fn step(&mut self) {
        self.steps(1);
    }

    /// Advance `n` time steps: the stages in their order, stage 5 of each step but the last
    /// fused with stage 1 of the next. The numbers are those of `n` calls of [`Self::step`], bit
    /// for bit: the closing half kick of a step and the opening half kick and drift of the next
    /// use the same forces, so one pass over the grain arrays does both. The servo (stage 4)
    /// reads only the walls and the positions, so it may run before that pass.
    pub fn steps(&mut self, n: u64) {
        if n == 0 {
            return;
        }
        let mut clock = Laps::start();
        let mut moved = self.kick_drift(); // 1
        clock.lap(&mut self.times.integrate);
        for s in 0..n {
            self.update_neighbours(moved); // 2
            clock.lap(&mut self.times.neighbours);
            self.contact_forces(false); // 3
            clock.lap(&mut self.times.contacts);
            self.servo(); // 4
            clock.lap(&mut self.times.servo);
            self.advance_time();
            if s + 1 < n {
                moved = self.gather_kick_drift(); // 5, and 1 of the next step
            } else {
                self.gather_kick(); // 5
            }
            clock.lap(&mut self.times.integrate);
        }
    }

    /// Compute forces for the current state without moving anything (after building a world,
    /// so that the first kick uses real forces): stages 2 and 3, each grain's force starting
    /// from its weight, and the gather of stage 5 without its kick.
    pub fn refresh_forces(&mut self) {
        self.update_neighbours(f64::INFINITY);
        self.contact_forces(true);
        self.gather();
    }

    /// The clock moves on by one step.
    fn advance_time(&mut self) {
        self.time += self.dt;
        self.steps += 1;
    }
}

/// A stopwatch whose laps go into stage counters.
struct Laps(Instant);

impl Laps {
    fn start() -> Self {
        Self(Instant::now())
    }

    /// Add the time since the last lap to `counter` (s).
    fn lap(&mut self, counter: &mut f64) {
        let now = Instant::now();
        *counter += (now - self.0).as_secs_f64();
        self.0 = now;
    }
}
