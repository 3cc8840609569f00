//! The simulated system: grains, walls, the contact list and the time step.
//!
//! [`World::step`] advances one time step (velocity Verlet); see `step/mod.rs` for its stages.

mod energy;
mod grains;
mod health;
mod neighbours;
mod snapshot;
mod step;
mod team;
mod walls;

pub use grains::Grains;
pub use health::HealthError;
pub use neighbours::PairList;
pub use snapshot::{WorldState, flatten, unflatten};
pub use step::wide_kernel_available;
pub use team::Team;
pub use walls::{Side, Wall, WallMode};

use crate::math::{Dim, VectorOps};
use crate::physics::Material;

/// A grain–grain contact (or near-contact) as measurements and recordings see it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrainContact<D: Dim> {
    /// Slot of the first grain.
    pub i: usize,
    /// Slot of the second grain (`j > i`).
    pub j: usize,
    /// Unit normal from `i` to `j`.
    pub normal: D::Vector,
    /// Branch vector `x_j − x_i` (m).
    pub branch: D::Vector,
    /// Normal force magnitude (N, positive = compression; 0 for a near-contact).
    pub fn_: f64,
    /// Tangential force on `i` (N).
    pub ft: D::Vector,
    /// Overlap `R_i + R_j − d` (m): positive in contact, negative for a gap.
    pub overlap: f64,
}

/// A grain–wall contact as measurements and recordings see it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallContact {
    /// Slot of the grain.
    pub grain: usize,
    /// Index into [`World::walls`].
    pub wall: usize,
    /// Normal force magnitude (N).
    pub fn_: f64,
    /// Overlap (m, positive in contact).
    pub overlap: f64,
}

/// Wall-clock time spent in each stage of the step since the world was made (s), one counter
/// per stage (see `step/mod.rs` for the stages).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Stages 1 and 5, the per-grain passes: the half kicks (with local damping), the drift,
    /// the reset of each grain's force to its weight, the gather of the forces of pairs that
    /// cross blocks, and the advance of moving and servo walls.
    pub integrate: f64,
    /// Stage 2: neighbour-list checks and rebuilds (grain pairs and grain–wall pairs).
    pub neighbours: f64,
    /// Stage 3: grain–grain and grain–wall contact forces (one pass over the blocks computes
    /// both) and each wall's sums of force and stiffness.
    pub contacts: f64,
    /// Stage 4: the servo walls' velocities from the stress they measured.
    pub servo: f64,
}

/// The whole simulated system.
#[derive(Clone, Debug)]
pub struct World<D: Dim> {
    /// Grain state.
    pub grains: Grains<D>,
    /// Rigid walls (2 per axis: lower then upper, axis by axis).
    pub walls: Vec<Wall>,
    /// Material, contact law and damping.
    pub material: Material,
    /// Gravitational acceleration (m/s²).
    pub gravity: D::Vector,
    /// Current time step (s).
    pub dt: f64,
    /// Simulated time (s).
    pub time: f64,
    /// Steps taken.
    pub steps: u64,
    /// Verlet skin of the neighbour list (m).
    pub skin: f64,
    /// Force computation on several threads (result identical to one thread).
    pub parallel: bool,
    /// Run the contact kernel's copy compiled for AVX2 where the CPU has it (on by default;
    /// the same bits as the baseline copy, which `false` forces: `psdem bench --scalar`).
    pub wide_kernel: bool,
    /// Servo walls slow down as they near their target stress (compaction; see `servo`).
    pub servo_soft: bool,
    /// Local damping skips grains without a contact (ΣF_N = 0), so that a grain that has lost
    /// its support falls at g rather than (1 − c) g (dissolution; off while a packing forms and
    /// settles, where undamped flights would only make equilibrium slower to reach).
    pub free_fall: bool,
    /// Time spent per stage of the step.
    pub times: StageTimes,
    /// Grain–grain candidate pairs with their tangential history.
    pub(crate) pairs: PairList<D>,
    /// Grain–wall candidate contacts `(grain, wall)` with tangential history.
    pub(crate) wall_pairs: Vec<(u32, u32)>,
    /// Tangential spring force of each wall pair (on the grain).
    pub(crate) wall_ft: Vec<D::Vector>,
    /// Contact radius of each wall pair's last step in contact (see [`PairList::a_prev`]).
    pub(crate) wall_a_prev: Vec<f64>,
    /// Normal force of each wall pair in the last step.
    pub(crate) wall_fn: Vec<f64>,
    /// Positions and wall positions at the last neighbour-list build.
    pub(crate) build_pos: Vec<D::Vector>,
    pub(crate) build_radius: Vec<f64>,
    pub(crate) build_wall_pos: Vec<f64>,
    /// The neighbour list must be rebuilt before the next force evaluation.
    pub(crate) dirty: bool,
    /// Number of neighbour-list builds.
    pub rebuilds: u64,
    /// The threads that share a step (made on first use; a clone makes its own).
    pub(crate) team: TeamSlot,
}

/// A world's [`Team`]. Cloning a world does not share it: two worlds stepped on two threads
/// at once must not share helpers.
#[derive(Debug, Default)]
pub(crate) struct TeamSlot(pub(crate) Option<std::sync::Arc<Team>>);

impl Clone for TeamSlot {
    fn clone(&self) -> Self {
        Self(None)
    }
}

impl<D: Dim> World<D> {
    /// An empty world with the given walls and material; add grains, then call
    /// [`World::update_time_step`].
    pub fn new(walls: Vec<Wall>, material: Material, gravity: D::Vector) -> Self {
        Self {
            grains: Grains::default(),
            walls,
            material,
            gravity,
            dt: 0.0,
            time: 0.0,
            steps: 0,
            skin: 0.0,
            parallel: false,
            wide_kernel: true,
            times: StageTimes::default(),
            pairs: PairList::default(),
            wall_pairs: Vec::new(),
            wall_ft: Vec::new(),
            wall_a_prev: Vec::new(),
            wall_fn: Vec::new(),
            build_pos: Vec::new(),
            build_radius: Vec::new(),
            build_wall_pos: Vec::new(),
            dirty: true,
            rebuilds: 0,
            team: TeamSlot::default(),
            servo_soft: false,
            free_fall: false,
        }
    }

    /// Lower and upper corner of the region bounded by the walls. An absent wall's side is
    /// taken from the grains (their extreme surface), so a free surface still bounds a volume.
    pub fn bounds(&self) -> (D::Vector, D::Vector) {
        let mut lo = D::splat(f64::INFINITY);
        let mut hi = D::splat(f64::NEG_INFINITY);
        for w in self.walls.iter().filter(|w| w.present()) {
            match w.side {
                Side::Lower => D::set(&mut lo, w.axis, w.position),
                Side::Upper => D::set(&mut hi, w.axis, w.position),
            }
        }
        for axis in 0..D::DIM {
            if !D::get(lo, axis).is_finite() {
                let m = (0..self.grains.len())
                    .map(|k| D::get(self.grains.pos[k], axis) - self.grains.radius[k])
                    .fold(f64::INFINITY, f64::min);
                D::set(&mut lo, axis, m);
            }
            if !D::get(hi, axis).is_finite() {
                let m = (0..self.grains.len())
                    .map(|k| D::get(self.grains.pos[k], axis) + self.grains.radius[k])
                    .fold(f64::NEG_INFINITY, f64::max);
                D::set(&mut hi, axis, m);
            }
        }
        (lo, hi)
    }

    /// Every grain–grain contact, plus near-contacts whose gap is below `gap_rel` times the
    /// smaller radius (the paper's "virtual" contacts use `gap_rel = 1e-6`; pass 0 for real
    /// contacts only).
    pub fn grain_contacts(&self, gap_rel: f64) -> Vec<GrainContact<D>> {
        let g = &self.grains;
        let mut out = Vec::new();
        for p in 0..self.pairs.len() {
            let (i, j) = (self.pairs.i[p] as usize, self.pairs.j[p] as usize);
            let branch = g.pos[j] - g.pos[i];
            let d = branch.length();
            let overlap = g.radius[i] + g.radius[j] - d;
            if overlap > -gap_rel * g.radius[i].min(g.radius[j]) && d > 0.0 {
                out.push(GrainContact {
                    i,
                    j,
                    normal: branch / d,
                    branch,
                    fn_: if overlap > 0.0 {
                        self.pairs.fn_[p].max(0.0)
                    } else {
                        0.0
                    },
                    ft: self.pairs.ft[p],
                    overlap,
                });
            }
        }
        out
    }

    /// Every grain–wall contact of the last step.
    pub fn wall_contacts(&self) -> Vec<WallContact> {
        let mut out = Vec::new();
        for (q, &(k, w)) in self.wall_pairs.iter().enumerate() {
            let (k, w) = (k as usize, w as usize);
            let wall = &self.walls[w];
            let overlap = -wall.gap(D::get(self.grains.pos[k], wall.axis), self.grains.radius[k]);
            if overlap > 0.0 {
                out.push(WallContact {
                    grain: k,
                    wall: w,
                    fn_: self.wall_fn[q],
                    overlap,
                });
            }
        }
        out
    }

    /// Each grain's largest contact overlap (grain–grain or grain–wall, m; 0 without contacts).
    pub fn max_overlaps(&self) -> Vec<f64> {
        let mut out = vec![0.0f64; self.grains.len()];
        for c in self.grain_contacts(0.0) {
            out[c.i] = out[c.i].max(c.overlap);
            out[c.j] = out[c.j].max(c.overlap);
        }
        for c in self.wall_contacts() {
            out[c.grain] = out[c.grain].max(c.overlap);
        }
        out
    }

    /// The largest normal contact force of the last step (grain–grain or grain–wall, N).
    pub fn max_contact_force(&self) -> f64 {
        let grains = self
            .pairs
            .fn_
            .iter()
            .filter(|f| !f.is_nan())
            .fold(0.0f64, |a, &f| a.max(f));
        self.wall_fn.iter().fold(grains, |a, &f| a.max(f))
    }

    /// Ask for a neighbour-list rebuild before the next step (after grains were added,
    /// removed or moved by hand).
    pub fn invalidate_neighbours(&mut self) {
        self.dirty = true;
    }
}

impl<D: Dim> World<D> {
    /// Remove the grains with `keep[k] == false` (fully dissolved ones), keeping the order of
    /// the rest and the tangential history of their contacts. Returns how many were removed.
    pub fn remove_grains(&mut self, keep: &[bool]) -> usize {
        let mut map = Vec::with_capacity(keep.len());
        let mut next = 0u32;
        for &k in keep {
            map.push(if k {
                next += 1;
                Some(next - 1)
            } else {
                None
            });
        }
        let removed = keep.len() - next as usize;
        if removed == 0 {
            return 0;
        }
        self.grains.retain(keep);
        self.pairs.remap(&map);
        let mut kept_pairs = Vec::with_capacity(self.wall_pairs.len());
        let mut kept_ft = Vec::with_capacity(self.wall_pairs.len());
        let mut kept_a = Vec::with_capacity(self.wall_pairs.len());
        for (q, &(k, w)) in self.wall_pairs.iter().enumerate() {
            if let Some(nk) = map[k as usize] {
                kept_pairs.push((nk, w));
                kept_ft.push(self.wall_ft[q]);
                kept_a.push(self.wall_a_prev[q]);
            }
        }
        self.wall_fn = vec![0.0; kept_pairs.len()];
        self.wall_pairs = kept_pairs;
        self.wall_ft = kept_ft;
        self.wall_a_prev = kept_a;
        self.build_pos.clear();
        self.dirty = true;
        removed
    }
}
