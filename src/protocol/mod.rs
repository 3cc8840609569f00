//! The paper's protocol (§2) as a resumable state machine.
//!
//! ```text
//! Forming     grains grow from their placement size to full size: no friction, no gravity
//! Settling    first, still frictionless and weightless, the grown packing's stress is released
//!             (the top wall, or every wall when isotropic, backs off to 2 % of the target) so
//!             that compaction loads monotonically; then friction and gravity on, relax
//! Compacting  servo wall(s) to the target stress (zero lateral strain: top wall; isotropic:
//!             every wall); the compacted packing is checkpointed here
//! Unloading   free surface only: the top wall is removed, relax under self weight
//! Dissolving  stages of { shrink R ← R − α(ΣF_N)^β Δt for `shrink_steps` steps,
//!             equilibrate until unbalanced ratio and inertial number < limits }
//! Done
//! ```
//! [`Protocol::advance`] runs at most a given number of steps and returns at every stage end,
//! so the command line and the live explorer drive it alike and can change α and β between
//! stages.

mod checkpoint;
mod quasi_static;

pub use checkpoint::{Checkpoint, checkpoint_key, checkpoint_path};
pub use quasi_static::Balance;

pub use crate::scene::Boundary;

use crate::math::{Dim, VectorOps};
use crate::scene::Rng;
use crate::scene::{PaperProtocol, ProtocolSpec, Scene, SceneError, build_world};
use crate::world::{Side, WallMode, World};

/// Where the protocol is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Grains growing to full size.
    Forming,
    /// Friction and gravity on, relaxing.
    Settling,
    /// Servo walls compacting to the target stress.
    Compacting,
    /// Top wall removed (free surface), relaxing under self weight.
    Unloading,
    /// Staged dissolution.
    Dissolving,
    /// A free run (no protocol).
    FreeRun,
    /// Finished.
    Done,
}

impl Phase {
    /// A label for people.
    pub fn label(self) -> &'static str {
        match self {
            Phase::Forming => "forming",
            Phase::Settling => "settling",
            Phase::Compacting => "compacting",
            Phase::Unloading => "unloading",
            Phase::Dissolving => "dissolving",
            Phase::FreeRun => "free run",
            Phase::Done => "done",
        }
    }
}

/// What [`Protocol::advance`] stopped at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    /// The step budget ran out mid-phase.
    Running,
    /// A phase ended (the new phase is [`Protocol::phase`]).
    PhaseChanged,
    /// A dissolution stage (or a free-run frame) ended: measure and record now.
    StageDone,
    /// The protocol finished.
    Finished,
}

/// Stress (fraction of the target) the formation stress is released to before settling.
pub const RELEASE_STRESS: f64 = 0.02;

/// How often (in steps) the equilibrium criteria are checked.
pub const CHECK_EVERY: u64 = 50;

/// The protocol driving a world.
#[derive(Clone, Debug)]
pub struct Protocol<D: Dim> {
    /// The simulated system.
    pub world: World<D>,
    /// The scene it came from.
    pub scene: Scene,
    /// Current phase.
    pub phase: Phase,
    /// Dissolution rate constant α (changeable between stages).
    pub alpha: f64,
    /// Dissolution exponent β (changeable between stages).
    pub beta: f64,
    /// Fraction of grains with blocked rotation during dissolution.
    pub hr: f64,
    /// Boundary condition during dissolution.
    pub boundary: Boundary,
    /// Dissolution stages completed.
    pub stage: u64,
    /// Positions when dissolution began (for displacements and strain), by slot.
    pub ref_pos: Vec<D::Vector>,
    /// With a strain window (`measure.strain_window` > 0): `(mass loss, positions)` at the
    /// ends of recent stages, oldest first; the first is the strain reference.
    strain_history: std::collections::VecDeque<(f64, Vec<D::Vector>)>,
    /// Height of the packing when dissolution began (m).
    pub h0: f64,
    /// Steps of the last equilibration.
    pub last_equilibration_steps: u64,
    /// Stages whose equilibration hit the step cap.
    pub capped_stages: u64,
    /// Grains removed because they dissolved away.
    pub removed_grains: usize,
    /// Phase changes and warnings not yet reported (drained by the caller).
    pub events: Vec<String>,
    /// The compacted packing, kept to restart dissolution with other settings.
    pub compacted: Option<Box<World<D>>>,
    /// Why the run stopped early (a watchdog fired), if it did.
    pub failure: Option<String>,
    energy_bound: f64,
    growing: bool,
    growth_paused: bool,
    growth_done_steps: u64,
    paused_steps: u64,
    growth_end: Option<u64>,
    /// Settling: the formation stress has been released (see the module documentation).
    released: bool,
    phase_steps: u64,
    shrink_left: u64,
    growth: Vec<f64>,
    stage_shrink: Vec<f64>,
    /// Each grain's largest shrinkage this stage (m): the radius and overlap caps.
    stage_cap: Vec<f64>,
    /// Stage size by mass: each grain's shrinkage per step this stage (m), from the forces at
    /// the stage start; empty when the law is applied with the current forces.
    stage_plan: Vec<f64>,
    /// The scene's α, against which a changed α scales `stage_mass_loss`.
    alpha_scene: f64,
    /// Dissolution time of the last stage (s) when stages are sized by mass.
    pub last_stage_time: f64,
    m0_sum: f64,
    fraction: f64,
    friction: (f64, f64),
    gravity: D::Vector,
    damping: f64,
    frame_next: f64,
}

impl<D: Dim> Protocol<D> {
    /// Build the world of a scene and start its protocol from the beginning.
    pub fn new(scene: Scene) -> Result<Self, SceneError> {
        let world = build_world::<D>(&scene, None)?;
        Ok(Self::with_world(scene, world))
    }

    /// Start the protocol on a world fresh from [`build_world`].
    pub fn with_world(scene: Scene, world: World<D>) -> Self {
        let fraction = scene
            .file
            .time
            .fraction
            .unwrap_or_else(|| crate::scene::default_fraction(&scene.file.material.law));
        let ds = &scene.file.dissolution;
        let pp = scene.paper().cloned().unwrap_or_default();
        let mut p = Self {
            alpha: ds.alpha,
            beta: ds.beta,
            hr: pp.hr,
            boundary: pp.boundary,
            phase: Phase::Forming,
            stage: 0,
            ref_pos: Vec::new(),
            strain_history: Default::default(),
            h0: 0.0,
            last_equilibration_steps: 0,
            capped_stages: 0,
            removed_grains: 0,
            events: Vec::new(),
            compacted: None,
            failure: None,
            energy_bound: f64::INFINITY,
            growing: false,
            growth_paused: false,
            growth_done_steps: 0,
            paused_steps: 0,
            growth_end: None,
            released: false,
            phase_steps: 0,
            shrink_left: 0,
            growth: Vec::new(),
            stage_shrink: Vec::new(),
            stage_cap: Vec::new(),
            stage_plan: Vec::new(),
            alpha_scene: ds.alpha,
            last_stage_time: 0.0,
            m0_sum: 0.0,
            fraction,
            friction: (
                world.material.friction,
                world.walls.first().map_or(0.0, |w| w.friction),
            ),
            gravity: world.gravity,
            damping: world.material.damping.local,
            frame_next: 0.0,
            world,
            scene,
        };
        // Watchdog: kinetic energy beyond all grains moving at 10 m/s (or 10× a free run's
        // initial energy) is a numerical blow-up, never physics in these scenes.
        let density = p.world.material.density;
        let mass: f64 = p
            .world
            .grains
            .radius0
            .iter()
            .map(|&r| density * D::grain_volume(r))
            .sum();
        p.energy_bound = (0.5 * mass * 100.0).max(10.0 * p.world.grains.kinetic_energy());
        match p.scene.file.protocol.clone() {
            ProtocolSpec::FreeRun { frame_interval, .. } => {
                p.phase = Phase::FreeRun;
                p.frame_next = frame_interval;
            }
            ProtocolSpec::Paper(pp) => p.begin_forming(&pp),
        }
        p
    }

    /// The paper-protocol parameters (defaults for a free run).
    pub fn params(&self) -> PaperProtocol {
        self.scene.paper().cloned().unwrap_or_default()
    }

    fn begin_forming(&mut self, pp: &PaperProtocol) {
        let w = &mut self.world;
        w.material.friction = 0.0;
        for wall in &mut w.walls {
            wall.friction = 0.0;
        }
        w.gravity = D::Vector::ZERO;
        w.material.damping.local = pp.relax_damping;
        let steps = pp.growth_steps.max(1) as f64;
        self.growth = (0..w.grains.len())
            .map(|k| (w.grains.radius0[k] - w.grains.radius[k]).max(0.0) / steps)
            .collect();
        self.growing = self.growth.iter().any(|&g| g > 0.0);
        self.phase = Phase::Forming;
        self.phase_steps = 0;
    }

    /// The positions the strain field is measured from: when dissolution began, or with a
    /// strain window the end of the latest stage at least `measure.strain_window` of mass loss
    /// ago (the oldest kept, early on).
    pub fn strain_reference(&self) -> &[D::Vector] {
        self.strain_history
            .front()
            .map_or(self.ref_pos.as_slice(), |(_, pos)| pos.as_slice())
    }

    /// Keep the current positions for a strain window and drop the ones it no longer needs.
    fn note_strain_reference(&mut self) {
        let window = self.scene.file.measure.strain_window;
        if window <= 0.0 {
            return;
        }
        let ml = self.mass_loss();
        self.strain_history
            .push_back((ml, self.world.grains.pos.clone()));
        while self
            .strain_history
            .get(1)
            .is_some_and(|(m, _)| *m <= ml - window)
        {
            self.strain_history.pop_front();
        }
    }

    /// Mass loss ΔM/M0 since dissolution began (paper eq. 1–2; removed grains count as lost).
    pub fn mass_loss(&self) -> f64 {
        if self.m0_sum <= 0.0 {
            return 0.0;
        }
        1.0 - self
            .world
            .grains
            .radius
            .iter()
            .map(|&r| r.powi(D::DIM as i32))
            .sum::<f64>()
            / self.m0_sum
    }

    /// Height of the packing: the top wall if present, else the mean top of the highest 1 % of
    /// grains; minus the bottom wall.
    pub fn height(&self) -> f64 {
        let w = &self.world;
        let v = D::VERTICAL;
        let bottom = w
            .walls
            .iter()
            .find(|x| x.axis == v && x.side == Side::Lower)
            .map_or(0.0, |x| x.position);
        if let Some(top) = w
            .walls
            .iter()
            .find(|x| x.axis == v && x.side == Side::Upper && x.present())
        {
            return top.position - bottom;
        }
        let mut tops: Vec<f64> = (0..w.grains.len())
            .map(|k| D::get(w.grains.pos[k], v) + w.grains.radius[k])
            .collect();
        if tops.is_empty() {
            return 0.0;
        }
        tops.sort_by(|a, b| b.total_cmp(a));
        let n = (tops.len() / 100).max(1);
        tops[..n].iter().sum::<f64>() / n as f64 - bottom
    }

    /// Settlement Δh/h0 since dissolution began (positive = the packing got shorter).
    pub fn settlement(&self) -> f64 {
        if self.h0 > 0.0 {
            (self.h0 - self.height()) / self.h0
        } else {
            0.0
        }
    }

    /// Confining pressure for the inertial number (Pa).
    fn pressure(&self) -> f64 {
        let pp = self.params();
        match self.phase {
            Phase::Compacting | Phase::Dissolving if self.boundary != Boundary::FreeSurface => {
                pp.stress
            }
            _ => {
                // Self weight at mid-height as the least confinement that applies.
                let rho = self.world.material.density;
                let g = self.gravity.length();
                (self.world.mean_wall_stress())
                    .max(0.5 * rho * g * self.height() * 0.6)
                    .max(1.0)
            }
        }
    }

    fn balanced(&self) -> bool {
        let pp = self.params();
        let b = self.world.balance(self.pressure());
        b.unbalanced_ratio < pp.tolerance && b.inertial_number < pp.inertial_limit
    }

    /// Run at most `budget` steps; return early when a phase or a stage ends.
    pub fn advance(&mut self, budget: u64) -> Progress {
        let start = self.world.steps;
        // Every tick but a finished one takes at least one step, so `budget` ticks suffice.
        for _ in 0..budget {
            let left = budget.saturating_sub(self.world.steps - start);
            if left == 0 {
                break;
            }
            let p = self.tick(left);
            if p != Progress::Running {
                return p;
            }
        }
        Progress::Running
    }

    /// Steps an equilibration phase may take in one go (at most `left`): up to the next health
    /// check, the next equilibrium check or the phase's step cap `cap`, whichever comes first.
    /// Nothing is looked at in between, so the result is the same as one step per tick, and
    /// [`World::steps`] runs the chunk with one pass over the grains fewer per step.
    fn chunk(&self, left: u64, cap: u64) -> u64 {
        let to_health = CHECK_EVERY - self.world.steps % CHECK_EVERY;
        let to_check = CHECK_EVERY - self.phase_steps % CHECK_EVERY;
        let to_cap = cap.saturating_sub(self.phase_steps).max(1);
        left.min(to_health).min(to_check).min(to_cap).max(1)
    }

    /// Take the next chunk of an equilibration phase (see [`Self::chunk`]).
    fn equilibrate(&mut self, left: u64, cap: u64) {
        let k = self.chunk(left, cap);
        self.world.steps(k);
        self.phase_steps += k;
    }

    /// One tick of the protocol: one step, or in an equilibration phase up to `left` steps.
    fn tick(&mut self, left: u64) -> Progress {
        if self.world.steps % CHECK_EVERY == 0 && self.phase != Phase::Done {
            if let Err(e) = self.world.check_health(self.energy_bound) {
                let hint = if self.phase == Phase::Forming
                    && matches!(e, crate::world::HealthError::Runaway { .. })
                {
                    format!(
                        " — during formation: the grains grow faster than the packing relaxes (growth takes {} steps, and stiff contacts make each step short); raise protocol.growth_steps",
                        self.params().growth_steps
                    )
                } else {
                    String::new()
                };
                self.failure = Some(format!("{e}{hint}"));
                let e = format!("{e}{hint}");
                self.events.push(format!("stopped: {e}"));
                self.phase = Phase::Done;
                return Progress::Finished;
            }
        }
        let pp = self.params();
        match self.phase {
            Phase::Done => Progress::Finished,
            Phase::FreeRun => self.tick_free_run(),
            Phase::Forming => {
                // Grow by 1/`growth_steps` of the size gap per step, and only while no contact
                // carries more than twice the force the target stress puts on a grain: growth
                // then never stores more elastic energy than compaction will, whatever the
                // stiffness (a stiff law has a small time step, so growth per step would
                // otherwise outrun the packing's relaxation).
                // Pauses are capped at `growth_steps` steps in all, so growth into a jammed
                // state (a box sized near the jamming density) still finishes.
                if self.growing {
                    if self.phase_steps % 10 == 0 {
                        self.growth_paused = self.paused_steps < pp.growth_steps
                            && self.world.max_contact_force() > self.growth_force_limit(&pp);
                    }
                    if self.growth_paused {
                        self.paused_steps += 1;
                    } else {
                        self.grow();
                    }
                }
                self.world.step();
                self.phase_steps += 1;
                // After growth, a short relaxation: a loose packing is a frictionless gas whose
                // grains never come to rest without gravity (local damping acts on forces), so
                // the paper's next step — friction and gravity on — follows after at most
                // growth_steps/10 steps, or as soon as a jammed packing is in equilibrium.
                if !self.growing && self.growth_end.is_none() {
                    self.growth_end = Some(self.phase_steps);
                }
                let after = self.growth_end.map_or(0, |e| self.phase_steps - e);
                let relaxed = !self.growing
                    && (after >= (pp.growth_steps / 10).max(CHECK_EVERY)
                        || (self.phase_steps % CHECK_EVERY == 0 && self.balanced()));
                if relaxed || self.phase_steps >= 2 * pp.growth_steps.max(1) + pp.max_steps {
                    self.note_cap("formation", relaxed);
                    self.begin_settling();
                    return Progress::PhaseChanged;
                }
                Progress::Running
            }
            Phase::Settling => {
                self.equilibrate(left, pp.max_steps);
                if !self.released {
                    // Done when the packing has followed the wall: the servo wall(s) back at
                    // the release stress (not merely out of contact) and in equilibrium.
                    let target = RELEASE_STRESS * pp.stress;
                    let low = self.phase_steps % CHECK_EVERY == 0
                        && self.servo_walls().iter().all(|&w| {
                            let s = self.world.wall_stress(w);
                            s >= 0.5 * target && s <= 2.0 * target
                        })
                        && self.balanced();
                    if low || self.phase_steps >= pp.max_steps {
                        self.note_cap("release of the formation stress", low);
                        self.end_release();
                    }
                    return Progress::Running;
                }
                let relaxed = self.phase_steps % CHECK_EVERY == 0 && self.balanced();
                if relaxed || self.phase_steps >= pp.max_steps {
                    self.note_cap("settling", relaxed);
                    self.begin_compacting(&pp);
                    return Progress::PhaseChanged;
                }
                Progress::Running
            }
            Phase::Compacting => {
                self.equilibrate(left, pp.max_steps);
                let done = self.phase_steps % CHECK_EVERY == 0
                    && self.stress_reached(&pp)
                    && self.balanced();
                if done || self.phase_steps >= pp.max_steps {
                    self.note_cap("compaction", done);
                    self.events.push(format!(
                        "target stress reached: σ = {:.1} kPa on the servo wall(s) after {} steps",
                        self.servo_stress() / 1e3,
                        self.phase_steps
                    ));
                    self.compacted = Some(Box::new(self.world.clone()));
                    self.after_compaction();
                    return Progress::PhaseChanged;
                }
                Progress::Running
            }
            Phase::Unloading => {
                self.equilibrate(left, pp.max_steps);
                let relaxed = self.phase_steps % CHECK_EVERY == 0 && self.balanced();
                if relaxed || self.phase_steps >= pp.max_steps {
                    self.note_cap("unloading", relaxed);
                    self.begin_dissolving();
                    return Progress::StageDone;
                }
                Progress::Running
            }
            Phase::Dissolving => self.tick_dissolving(&pp, left),
        }
    }

    /// Contact force above which growth waits: 2 σ d^(dim−1) (a unit thickness in 2D).
    fn growth_force_limit(&self, pp: &PaperProtocol) -> f64 {
        let g = &self.world.grains;
        let d = 2.0 * g.radius0.iter().sum::<f64>() / g.len().max(1) as f64;
        2.0 * pp.stress * d.powi(D::DIM as i32 - 1)
    }

    /// One growth increment; the last one lands every grain exactly on its final radius.
    fn grow(&mut self) {
        let density = self.world.material.density;
        let g = &mut self.world.grains;
        let mut all_done = true;
        for k in 0..g.len() {
            if g.radius[k] < g.radius0[k] {
                g.radius[k] = (g.radius[k] + self.growth[k]).min(g.radius0[k]);
                g.update_mass(k, density);
                all_done &= g.radius[k] >= g.radius0[k];
            }
        }
        self.growth_done_steps += 1;
        if all_done {
            self.growing = false;
            self.events.push(format!(
                "grains at full size after {} steps",
                self.phase_steps
            ));
        }
        if all_done || self.growth_done_steps % 100 == 0 {
            self.world
                .update_time_step(self.scene.file.time.dt, self.fraction);
        }
    }

    fn tick_free_run(&mut self) -> Progress {
        let (duration, interval) = match self.scene.file.protocol {
            ProtocolSpec::FreeRun {
                duration,
                frame_interval,
            } => (duration, frame_interval),
            ProtocolSpec::Paper(_) => (0.0, 0.0),
        };
        if self.world.time >= duration {
            self.phase = Phase::Done;
            return Progress::Finished;
        }
        self.world.step();
        if interval > 0.0 && self.world.time >= self.frame_next {
            self.frame_next += interval;
            self.stage += 1;
            return Progress::StageDone;
        }
        Progress::Running
    }

    fn note_cap(&mut self, what: &str, reached: bool) {
        if !reached {
            let b = self.world.balance(self.pressure());
            self.events.push(format!(
                "warning: {what} stopped at the step cap of {} steps (unbalanced ratio {:.2e}, inertial number {:.2e})",
                self.phase_steps, b.unbalanced_ratio, b.inertial_number
            ));
        } else {
            self.events
                .push(format!("{what} done after {} steps", self.phase_steps));
        }
    }

    /// After growth: if the grown packing presses on the walls harder than a few % of the
    /// target, the top wall (every wall when isotropic) is servo-controlled to
    /// [`RELEASE_STRESS`] of the target, frictionless and weightless, before friction and gravity
    /// come on. Otherwise compaction would first unload the top and leave a locked-in
    /// horizontal stress (an overconsolidated packing, K0 > 1).
    fn begin_settling(&mut self) {
        self.phase = Phase::Settling;
        self.phase_steps = 0;
        let stress = self.params().stress;
        let v = D::VERTICAL;
        let isotropic = self.boundary == Boundary::Isotropic;
        let mut any = false;
        for w in 0..self.world.walls.len() {
            let wall = &self.world.walls[w];
            let top = wall.axis == v && wall.side == Side::Upper;
            if wall.present()
                && (top || isotropic)
                && self.world.wall_stress(w) > 5.0 * RELEASE_STRESS * stress
            {
                self.world.walls[w].mode = WallMode::Servo {
                    stress: RELEASE_STRESS * stress,
                };
                any = true;
            }
        }
        self.released = !any;
        if any {
            self.events.push(format!(
                "releasing the formation stress ({:.1} kPa on the top wall) to {:.1} kPa",
                self.top_stress() / 1e3,
                RELEASE_STRESS * stress / 1e3
            ));
        } else {
            self.end_release();
        }
    }

    /// Walls fixed again; friction and gravity on.
    fn end_release(&mut self) {
        self.released = true;
        for wall in &mut self.world.walls {
            if matches!(wall.mode, WallMode::Servo { .. }) {
                wall.mode = WallMode::Fixed;
                wall.velocity = 0.0;
            }
        }
        self.world.material.friction = self.friction.0;
        for wall in &mut self.world.walls {
            wall.friction = self.friction.1;
        }
        self.world.gravity = self.gravity;
        self.phase_steps = 0;
    }

    /// Normal stress on the top wall (Pa).
    fn top_stress(&self) -> f64 {
        let v = D::VERTICAL;
        (0..self.world.walls.len())
            .find(|&w| self.world.walls[w].axis == v && self.world.walls[w].side == Side::Upper)
            .map_or(0.0, |w| self.world.wall_stress(w))
    }

    fn servo_walls(&self) -> Vec<usize> {
        (0..self.world.walls.len())
            .filter(|&w| matches!(self.world.walls[w].mode, WallMode::Servo { .. }))
            .collect()
    }

    fn servo_stress(&self) -> f64 {
        let ws = self.servo_walls();
        if ws.is_empty() {
            return 0.0;
        }
        ws.iter().map(|&w| self.world.wall_stress(w)).sum::<f64>() / ws.len() as f64
    }

    fn stress_reached(&self, pp: &PaperProtocol) -> bool {
        self.servo_walls().iter().all(|&w| {
            (self.world.wall_stress(w) - pp.stress).abs() <= pp.stress_tolerance * pp.stress
        })
    }

    fn begin_compacting(&mut self, pp: &PaperProtocol) {
        let v = D::VERTICAL;
        let isotropic = self.boundary == Boundary::Isotropic;
        for wall in &mut self.world.walls {
            let top = wall.axis == v && wall.side == Side::Upper;
            if wall.present() && (top || isotropic) {
                wall.mode = WallMode::Servo { stress: pp.stress };
            }
        }
        self.world.servo_soft = true;
        self.phase = Phase::Compacting;
        self.phase_steps = 0;
    }

    fn after_compaction(&mut self) {
        self.world.servo_soft = false;
        self.phase_steps = 0;
        if self.boundary == Boundary::FreeSurface {
            let v = D::VERTICAL;
            for wall in &mut self.world.walls {
                if wall.axis == v && wall.side == Side::Upper {
                    wall.mode = WallMode::Absent;
                    wall.velocity = 0.0;
                }
            }
            self.world.invalidate_neighbours();
            self.events.push("top wall removed: free surface".into());
            self.phase = Phase::Unloading;
        } else {
            self.begin_dissolving();
            self.phase = Phase::Dissolving;
        }
    }

    /// Continue from a compacted packing (a checkpoint restored into a fresh world).
    pub fn resume_compacted(&mut self, mut world: World<D>) {
        world.material.friction = self.friction.0;
        world.material.damping.local = self.params().relax_damping;
        for wall in &mut world.walls {
            wall.friction = self.friction.1;
        }
        world.gravity = self.gravity;
        self.compacted = Some(Box::new(world.clone()));
        self.world = world;
        self.after_compaction();
    }

    /// Restart dissolution from the compacted packing with another hindered-rotation fraction
    /// and boundary. Returns false when there is no compacted packing yet, or when the
    /// boundary needs another compaction (isotropic ↔ confined): then the caller rebuilds.
    pub fn restart_dissolution(&mut self, hr: f64, boundary: Boundary) -> bool {
        let Some(packed) = self.compacted.clone() else {
            return false;
        };
        let iso = |b: Boundary| b == Boundary::Isotropic;
        if iso(boundary) != iso(self.boundary) {
            return false;
        }
        self.world = *packed;
        self.hr = hr;
        self.boundary = boundary;
        self.stage = 0;
        self.capped_stages = 0;
        self.removed_grains = 0;
        self.after_compaction();
        true
    }

    /// Block rotation of a seeded random fraction `hr` of the grains (and free the others).
    fn apply_hindered_rotation(&mut self) {
        let n = self.world.grains.len();
        let count = (self.hr * n as f64).round() as usize;
        let mut order: Vec<usize> = (0..n).collect();
        let mut rng = Rng::new(self.scene.file.seed ^ 0x4852_4852);
        for k in 0..count.min(n) {
            let j = k + (rng.next_u64() % (n - k) as u64) as usize;
            order.swap(k, j);
        }
        let density = self.world.material.density;
        let mut blocked = vec![false; n];
        for &k in &order[..count.min(n)] {
            blocked[k] = true;
        }
        for (k, &b) in blocked.iter().enumerate() {
            self.world.grains.set_blocked(k, b, density);
        }
    }

    fn begin_dissolving(&mut self) {
        self.apply_hindered_rotation();
        self.world.material.damping.local = self.params().relax_damping.max(self.damping);
        let g = &mut self.world.grains;
        g.radius0.clone_from(&g.radius);
        self.m0_sum = g.radius.iter().map(|&r| r.powi(D::DIM as i32)).sum();
        self.ref_pos.clone_from(&g.pos);
        self.strain_history.clear();
        self.note_strain_reference();
        self.h0 = self.height();
        self.stage = 0;
        self.shrink_left = self.scene.file.dissolution.shrink_steps;
        self.begin_stage();
        self.phase = Phase::Dissolving;
        self.phase_steps = 0;
        let by_mass = self
            .scene
            .file
            .dissolution
            .stage_mass_loss
            .map_or(String::new(), |m| {
                format!(
                    ", stages of ΔM/M0 = {:.2e}",
                    m * self.alpha / self.alpha_scene
                )
            });
        self.events.push(format!(
            "dissolution begins: α = {:.3e}, β = {}, HR = {:.0} %, {}{by_mass}",
            self.alpha,
            self.beta,
            self.hr * 100.0,
            self.boundary.label()
        ));
    }

    /// Reset the per-stage shrinkage and set each grain's cap for the stage: the smaller of
    /// `max_shrink_fraction` of its initial radius and `max_shrink_overlap` of its largest
    /// contact overlap now.
    fn begin_stage(&mut self) {
        let ds = &self.scene.file.dissolution;
        let overlaps = self.world.max_overlaps();
        let g = &self.world.grains;
        self.stage_shrink = vec![0.0; g.len()];
        self.stage_cap = (0..g.len())
            .map(|k| {
                (ds.max_shrink_fraction * g.radius0[k]).min(ds.max_shrink_overlap * overlaps[k])
            })
            .collect();
        self.stage_plan.clear();
        if let Some(m) = ds.stage_mass_loss {
            let scale = if self.alpha_scene > 0.0 {
                self.alpha / self.alpha_scene
            } else {
                1.0
            };
            let left = (ds.target_mass_loss - self.mass_loss()).max(0.0);
            let want = (m * scale).min(left) * self.m0_sum;
            let rates: Vec<f64> = g.sum_fn.iter().map(|&f| self.rate(f)).collect();
            let (tau, dr) = plan_stage::<D>(&g.radius, &rates, &self.stage_cap, want);
            self.last_stage_time = tau;
            let steps = ds.shrink_steps.max(1) as f64;
            self.stage_plan = dr.into_iter().map(|d| d / steps).collect();
        }
    }

    /// Apply one step of the dissolution law with a per-stage cap on each grain's shrinkage.
    fn shrink(&mut self) {
        let dt = self.world.dt;
        let planned = !self.stage_plan.is_empty();
        let density = self.world.material.density;
        for k in 0..self.world.grains.len() {
            let step = if planned {
                self.stage_plan[k]
            } else {
                self.rate(self.world.grains.sum_fn[k]) * dt
            };
            let dr = step.min(self.stage_cap[k] - self.stage_shrink[k]);
            if dr > 0.0 {
                let g = &mut self.world.grains;
                g.radius[k] -= dr;
                self.stage_shrink[k] += dr;
                g.update_mass(k, density);
            }
        }
    }

    /// The law's shrink rate α (ΣF_N)^β (m/s) for a grain's normal-force sum (tension ignored).
    fn rate(&self, sum_fn: f64) -> f64 {
        let f = sum_fn.max(0.0);
        if self.beta == 1.0 {
            self.alpha * f
        } else {
            self.alpha * f.powf(self.beta)
        }
    }

    fn tick_dissolving(&mut self, pp: &PaperProtocol, left: u64) -> Progress {
        if self.shrink_left > 0 {
            self.shrink();
            self.shrink_left -= 1;
            self.world.step();
            return Progress::Running;
        }
        self.equilibrate(left, pp.max_steps);
        let balanced = self.phase_steps % CHECK_EVERY == 0 && self.balanced();
        if !(balanced || self.phase_steps >= pp.max_steps) {
            return Progress::Running;
        }
        if !balanced {
            self.capped_stages += 1;
        }
        self.last_equilibration_steps = self.phase_steps;
        self.stage += 1;
        self.remove_dissolved();
        self.note_strain_reference();
        self.world
            .update_time_step(self.scene.file.time.dt, self.fraction);
        let ds = &self.scene.file.dissolution;
        if self.mass_loss() >= ds.target_mass_loss
            || self.stage >= ds.max_stages
            || self.world.grains.is_empty()
        {
            self.phase = Phase::Done;
            self.events.push(format!(
                "dissolution done: ΔM/M0 = {:.3} after {} stages ({} capped)",
                self.mass_loss(),
                self.stage,
                self.capped_stages
            ));
        } else {
            self.phase_steps = 0;
            self.shrink_left = ds.shrink_steps;
            self.begin_stage();
        }
        Progress::StageDone
    }

    fn remove_dissolved(&mut self) {
        let frac = self.scene.file.dissolution.removal_fraction;
        let g = &self.world.grains;
        let keep: Vec<bool> = (0..g.len())
            .map(|k| g.radius[k] >= frac * g.radius0[k] && g.radius[k] > 0.0)
            .collect();
        if keep.iter().all(|&k| k) {
            return;
        }
        // Removed grains keep counting in M0 (their mass is lost), so mass loss stays exact.
        let mut k = 0;
        self.ref_pos.retain(|_| {
            k += 1;
            keep[k - 1]
        });
        for (_, pos) in &mut self.strain_history {
            let mut k = 0;
            pos.retain(|_| {
                k += 1;
                keep[k - 1]
            });
        }
        let n = self.world.remove_grains(&keep);
        self.removed_grains += n;
        self.events
            .push(format!("{n} grain(s) dissolved away and were removed"));
    }
}

/// Size a stage by mass: the dissolution time τ at which shrinking every grain by
/// min(rate·τ, cap) removes `want` (in units of ΣR^D), and those shrinkages. When even the caps
/// remove less, τ is the time at which the last grain reaches its cap and every loaded grain
/// shrinks by its cap; with no grain loaded (or nothing wanted) τ = 0 and nothing shrinks.
fn plan_stage<D: Dim>(radius: &[f64], rate: &[f64], cap: &[f64], want: f64) -> (f64, Vec<f64>) {
    let d = D::DIM as i32;
    let shrink = |tau: f64| -> Vec<f64> {
        (0..radius.len())
            .map(|k| (rate[k] * tau).min(cap[k].max(0.0)).min(radius[k]))
            .collect()
    };
    let removed = |dr: &[f64]| -> f64 {
        (0..radius.len())
            .map(|k| radius[k].powi(d) - (radius[k] - dr[k]).powi(d))
            .sum()
    };
    // Beyond the longest time to reach a cap, nothing changes.
    let t_max = (0..radius.len())
        .filter(|&k| rate[k] > 0.0)
        .map(|k| cap[k].max(0.0).min(radius[k]) / rate[k])
        .fold(0.0_f64, f64::max);
    if t_max <= 0.0 || want <= 0.0 {
        return (0.0, vec![0.0; radius.len()]);
    }
    let full = shrink(t_max);
    if removed(&full) <= want {
        return (t_max, full);
    }
    // Removed mass grows monotonically with τ: bisect to a relative 1e-12.
    let (mut lo, mut hi) = (0.0, t_max);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if removed(&shrink(mid)) < want {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-12 * hi {
            break;
        }
    }
    (hi, shrink(hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{D2, D3};

    fn removed(d: i32, r: &[f64], dr: &[f64]) -> f64 {
        r.iter()
            .zip(dr)
            .map(|(&r, &x)| r.powi(d) - (r - x).powi(d))
            .sum()
    }

    #[test]
    fn a_stage_sized_by_mass_removes_that_mass_in_proportion_to_the_rates() {
        let r = [1e-3, 0.8e-3, 0.5e-3, 1.2e-3];
        let rate = [2.0, 1.0, 0.0, 4.0];
        let cap = [1.0; 4];
        let m0: f64 = r.iter().map(|x: &f64| x * x).sum();
        let (tau, dr) = plan_stage::<D2>(&r, &rate, &cap, 1e-3 * m0);
        assert!((removed(2, &r, &dr) / (1e-3 * m0) - 1.0).abs() < 1e-9);
        for k in 0..4 {
            assert!((dr[k] - rate[k] * tau).abs() <= 1e-12 * dr[0], "grain {k}");
        }
        assert_eq!(dr[2], 0.0, "an unloaded grain does not dissolve");
        let m03: f64 = r.iter().map(|x: &f64| x.powi(3)).sum();
        let (_, dr3) = plan_stage::<D3>(&r, &rate, &cap, 2e-3 * m03);
        assert!((removed(3, &r, &dr3) / (2e-3 * m03) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn capped_grains_stop_at_their_cap_and_the_others_make_up_the_mass() {
        let r = [1e-3; 3];
        let rate = [1.0, 1.0, 10.0];
        let cap = [1e-5, 1e-5, 1e-6];
        let want = removed(2, &r, &[5e-6, 5e-6, 1e-6]);
        let (tau, dr) = plan_stage::<D2>(&r, &rate, &cap, want);
        assert_eq!(dr[2], 1e-6, "the fast grain is held at its cap");
        assert!((dr[0] / 5e-6 - 1.0).abs() < 1e-9 && dr[1] == dr[0] && dr[0] == tau);
        assert!((removed(2, &r, &dr) / want - 1.0).abs() < 1e-9);
        // More than the caps allow: every loaded grain at its cap.
        let (_, all) = plan_stage::<D2>(&r, &rate, &cap, 1.0);
        assert_eq!(all, cap.to_vec());
        // Nothing loaded: nothing shrinks, and τ = 0.
        assert_eq!(
            plan_stage::<D2>(&r, &[0.0; 3], &cap, want),
            (0.0, vec![0.0; 3])
        );
    }
}
