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
//! Dissolving  R ← R − α(ΣF_N)^β Δt, continuous (every step, the rate held below the
//!             inertial target; measured every `stage_interval` of ΔM/M0) or staged (stages
//!             of { shrink for `shrink_steps` steps, equilibrate until unbalanced ratio and
//!             agitation number < limits })
//! Done
//! ```
//! Each phase lives in its own module with the state only it uses; its tick returns the
//! transition to the next phase explicitly. [`Protocol::phase`] gives the plain tag.
//! [`Protocol::advance`] runs at most a given number of steps and returns at every stage end,
//! so the command line and the live explorer drive it alike and can change α and β between
//! stages. What happens along the way is queued in [`Protocol::events`], each with a [`Level`].

mod checkpoint;
mod compacting;
mod continuous;
mod dissolving;
mod event;
mod forming;
mod free_run;
mod gauge;
mod phase;
mod quasi_static;
mod settling;
mod snapshot;
mod staged;
mod unloading;

pub use checkpoint::{CacheLock, Checkpoint, checkpoint_key, checkpoint_path, write_atomically};
pub use event::{Event, Level};
pub use gauge::{SAMPLE_EVERY, StagePeaks};
pub use phase::{Phase, Progress};
pub use quasi_static::Balance;
pub use snapshot::ProtocolState;

pub use crate::scene::Boundary;

use crate::math::{Dim, VectorOps};
use crate::scene::{PaperProtocol, ProtocolSpec, Scene, SceneError, build_world};
use crate::world::{Side, WallMode, World};
use forming::Forming;
use free_run::FreeRun;
use phase::{PhaseState, Transition};

/// Stress (fraction of the target) the formation stress is released to before settling.
pub const RELEASE_STRESS: f64 = 0.02;

/// How often (in steps) the equilibrium criteria are checked.
pub const CHECK_EVERY: u64 = 50;

/// A box's lower and upper corners.
type Corners<D> = (<D as Dim>::Vector, <D as Dim>::Vector);

/// A kept strain reference of a windowed strain field: the positions at the end of a stage,
/// its mass loss and its measured box.
#[derive(Clone, Debug)]
pub(crate) struct StrainReference<D: Dim> {
    pub(crate) mass_loss: f64,
    pub(crate) pos: Vec<D::Vector>,
    pub(crate) measured_box: Corners<D>,
}

/// The protocol driving a world.
#[derive(Clone, Debug)]
pub struct Protocol<D: Dim> {
    /// The simulated system.
    pub world: World<D>,
    /// The scene it came from.
    pub scene: Scene,
    /// The current phase and the state only it uses.
    state: PhaseState,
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
    /// The measured box ([`Self::measured_box`]) when dissolution began: the strain's
    /// homogeneous deformation is the box's since then.
    pub ref_box: (D::Vector, D::Vector),
    /// With a strain or onset window (`measure.strain_window`, `measure.onset_window` > 0):
    /// `(mass loss, positions, measured box)` at the ends of recent stages, oldest first,
    /// reaching back the longer window.
    strain_history: std::collections::VecDeque<StrainReference<D>>,
    /// Height of the packing when dissolution began (m).
    pub h0: f64,
    /// Steps of the last equilibration.
    pub last_equilibration_steps: u64,
    /// Stages whose equilibration hit the step cap.
    pub capped_stages: u64,
    /// Grains removed because they dissolved away.
    pub removed_grains: usize,
    /// Phase changes and warnings not yet reported (drained by the caller).
    pub events: Vec<Event>,
    /// The compacted packing, kept to restart dissolution with other settings.
    pub compacted: Option<Box<World<D>>>,
    /// Why the run stopped early (a watchdog fired), if it did.
    pub failure: Option<String>,
    energy_bound: f64,
    /// The scene's α, against which a changed α scales `stage_mass_loss`.
    alpha_scene: f64,
    /// Dissolution time of the last stage (s): the time the law ran for, α (ΣF_N)^β times it
    /// being each grain's shrinkage (staged: `shrink_steps` Δt, or the time solved for when
    /// stages are sized by mass; continuous: Σ rate × Δt).
    pub last_stage_time: f64,
    /// Dissolution time since dissolution began (s), the sum of the stages' times.
    pub dissolution_time: f64,
    /// Continuous scheme: the rate factor r (dissolution time per mechanical time) at the end
    /// of the last stage; 1 for the staged scheme.
    pub rate_factor: f64,
    /// The inertial number I = γ̇ d̄ √(ρ/p) of the latest sample (wall motion; `gauge.rs`).
    pub inertial_number: f64,
    /// The current stage's largest sampled inertial number and unbalanced ratio so far.
    pub peaks: StagePeaks,
    /// The largest values sampled in the last completed stage.
    pub last_peaks: StagePeaks,
    /// The strain-rate gauge's current window.
    gauge: Option<gauge::Gauge>,
    /// Σ R^dim when dissolution began: the initial mass M0 up to a constant.
    m0_sum: f64,
    /// Fraction of the critical time step used.
    fraction: f64,
    /// The scene's grain and wall friction, off during formation.
    friction: (f64, f64),
    /// The scene's gravity, off during formation.
    gravity: D::Vector,
    /// The scene's local damping, at least the relaxation damping during dissolution.
    damping: f64,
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
            state: PhaseState::Forming(Forming::default()),
            stage: 0,
            ref_pos: Vec::new(),
            ref_box: (D::Vector::default(), D::Vector::default()),
            strain_history: Default::default(),
            h0: 0.0,
            last_equilibration_steps: 0,
            capped_stages: 0,
            removed_grains: 0,
            events: Vec::new(),
            compacted: None,
            failure: None,
            energy_bound: f64::INFINITY,
            alpha_scene: ds.alpha,
            last_stage_time: 0.0,
            dissolution_time: 0.0,
            rate_factor: 1.0,
            inertial_number: 0.0,
            peaks: StagePeaks::default(),
            last_peaks: StagePeaks::default(),
            gauge: None,
            m0_sum: 0.0,
            fraction,
            friction: (
                world.material.friction,
                world.walls.first().map_or(0.0, |w| w.friction),
            ),
            gravity: world.gravity,
            damping: world.material.damping.local,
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
        p.state = match p.scene.file.protocol.clone() {
            ProtocolSpec::FreeRun {
                duration,
                frame_interval,
            } => PhaseState::FreeRun(FreeRun::new(duration, frame_interval)),
            ProtocolSpec::Paper(pp) => PhaseState::Forming(Forming::begin(&mut p, &pp)),
        };
        p
    }

    /// Where the protocol is.
    pub fn phase(&self) -> Phase {
        self.state.phase()
    }

    /// The paper-protocol parameters (defaults for a free run).
    pub fn params(&self) -> PaperProtocol {
        self.scene.paper().cloned().unwrap_or_default()
    }

    /// The positions the strain field is measured from: when dissolution began, or with a
    /// strain window the end of the latest stage at least `measure.strain_window` of mass loss
    /// ago (the oldest kept, early on).
    pub fn strain_reference(&self) -> &[D::Vector] {
        self.reference_for(self.scene.file.measure.strain_window).0
    }

    /// The homogeneous deformation of the strain field since [`Self::strain_reference`]: the
    /// stretch of the measured box since then ([`crate::measure::box_map`]).
    pub fn strain_reference_map(&self) -> glam::DMat3 {
        let (_, then) = self.reference_for(self.scene.file.measure.strain_window);
        crate::measure::box_map::<D>(then, self.measured_box())
    }

    /// The positions the incremental strain field of the band onset is measured from, and
    /// the homogeneous deformation since then: the end of the latest stage at least
    /// `measure.onset_window` of mass loss ago (the oldest kept, early on); `None` when the
    /// onset is not measured (`onset_window = 0`).
    pub fn onset_reference(&self) -> Option<(&[D::Vector], glam::DMat3)> {
        let w = self.scene.file.measure.onset_window;
        (w > 0.0).then(|| {
            let (pos, then) = self.reference_for(w);
            (pos, crate::measure::box_map::<D>(then, self.measured_box()))
        })
    }

    /// The latest kept positions (and measured box) at least `window` of mass loss back (the
    /// oldest kept if none is that old); with no window, those when dissolution began.
    fn reference_for(&self, window: f64) -> (&[D::Vector], Corners<D>) {
        let start = (self.ref_pos.as_slice(), self.ref_box);
        if window <= 0.0 {
            return start;
        }
        let ml = self.mass_loss();
        self.strain_history
            .iter()
            .rev()
            .find(|r| r.mass_loss <= ml - window)
            .or_else(|| self.strain_history.front())
            .map_or(start, |r| (r.pos.as_slice(), r.measured_box))
    }

    /// Keep the current positions for the strain and onset windows and drop the ones they no
    /// longer need.
    fn note_strain_reference(&mut self) {
        let m = &self.scene.file.measure;
        let window = m.strain_window.max(m.onset_window);
        if window <= 0.0 {
            return;
        }
        let ml = self.mass_loss();
        let measured_box = self.measured_box();
        self.strain_history.push_back(StrainReference {
            mass_loss: ml,
            pos: self.world.grains.pos.clone(),
            measured_box,
        });
        while self
            .strain_history
            .get(1)
            .is_some_and(|r| r.mass_loss <= ml - window)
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

    /// The box the packing's measures use (porosity, stress volume, circles): the walls, and
    /// with a free surface the packing's height (see [`Self::height`]) as its top, so that
    /// porosity and settlement share one definition of the top.
    pub fn measured_box(&self) -> (D::Vector, D::Vector) {
        let (lo, hi) = self.world.bounds();
        let v = D::VERTICAL;
        let top_wall = self
            .world
            .walls
            .iter()
            .any(|x| x.axis == v && x.side == Side::Upper && x.present());
        if top_wall || self.world.grains.is_empty() {
            return (lo, hi);
        }
        let mut hi = hi;
        D::set(&mut hi, v, D::get(lo, v) + self.height());
        (lo, hi)
    }

    /// Settlement Δh/h0 since dissolution began (positive = the packing got shorter).
    pub fn settlement(&self) -> f64 {
        if self.h0 > 0.0 {
            (self.h0 - self.height()) / self.h0
        } else {
            0.0
        }
    }

    /// Confining pressure for the inertial number (Pa) in `phase`.
    fn pressure(&self, phase: Phase) -> f64 {
        let pp = self.params();
        match phase {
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

    /// Quasi-static in `phase`: unbalanced-force ratio and inertial number below their limits.
    fn balanced(&self, phase: Phase) -> bool {
        let pp = self.params();
        let b = self.world.balance(self.pressure(phase));
        b.unbalanced_ratio < pp.tolerance && b.agitation < pp.inertial_limit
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

    /// Steps an equilibration phase may take in one go (at most `left`), `steps` into the
    /// phase: up to the next health check, the next equilibrium check or the phase's step cap
    /// `cap`, whichever comes first. Nothing is looked at in between, so the result is the same
    /// as one step per tick, and [`World::steps`] runs the chunk with one pass over the grains
    /// fewer per step.
    fn chunk(&self, steps: u64, left: u64, cap: u64) -> u64 {
        let to_health = CHECK_EVERY - self.world.steps % CHECK_EVERY;
        let to_check = CHECK_EVERY - steps % CHECK_EVERY;
        let to_cap = cap.saturating_sub(steps).max(1);
        left.min(to_health).min(to_check).min(to_cap).max(1)
    }

    /// Take the next chunk of an equilibration phase (see [`Self::chunk`]), counting it in the
    /// phase's `steps`.
    fn equilibrate(&mut self, steps: &mut u64, left: u64, cap: u64) {
        let k = self.chunk(*steps, left, cap);
        self.world.steps(k);
        *steps += k;
    }

    /// One chunk of a dissolution stage's equilibration (`steps` into it, at most `left`),
    /// sampling the stage's peaks every `SAMPLE_EVERY` steps: `None` while it goes on,
    /// `Some(balanced)` once in equilibrium or at the step cap `cap` (counted as capped).
    fn equilibrate_stage(&mut self, steps: &mut u64, left: u64, cap: u64) -> Option<bool> {
        self.equilibrate(steps, left, cap);
        if steps.is_multiple_of(gauge::SAMPLE_EVERY) {
            self.sample();
        }
        let balanced = steps.is_multiple_of(CHECK_EVERY) && self.balanced(Phase::Dissolving);
        if !(balanced || *steps >= cap) {
            return None;
        }
        if !balanced {
            self.capped_stages += 1;
        }
        Some(balanced)
    }

    /// One tick of the protocol: one step, or in an equilibration phase up to `left` steps.
    fn tick(&mut self, left: u64) -> Progress {
        if self.world.steps.is_multiple_of(CHECK_EVERY)
            && self.phase() != Phase::Done
            && let Err(e) = self.world.check_health(self.energy_bound)
        {
            self.stop(e);
            return Progress::Finished;
        }
        let pp = self.params();
        // The phase's state is taken out while it ticks, so that it and the rest of the
        // protocol can both be borrowed mutably.
        let mut state = std::mem::replace(&mut self.state, PhaseState::Done);
        let transition = match &mut state {
            PhaseState::Done => Transition::Stay(Progress::Finished),
            PhaseState::FreeRun(s) => s.tick(self),
            PhaseState::Forming(s) => s.tick(self, &pp),
            PhaseState::Settling(s) => s.tick(self, &pp, left),
            PhaseState::Compacting(s) => s.tick(self, &pp, left),
            PhaseState::Unloading(s) => s.tick(self, &pp, left),
            PhaseState::Dissolving(s) => s.tick(self, &pp, left),
        };
        match transition {
            Transition::Stay(progress) => {
                self.state = state;
                progress
            }
            Transition::To(next, progress) => {
                self.state = next;
                progress
            }
        }
    }

    /// The watchdog fired: record why and finish.
    fn stop(&mut self, e: crate::world::HealthError) {
        let hint = if self.phase() == Phase::Forming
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
        self.events.push(Event::error(format!("stopped: {e}")));
        self.state = PhaseState::Done;
    }

    /// Report the end of an equilibration `what` in `phase` after `steps` steps: done, or
    /// (when not `reached`) a warning that it stopped at the step cap.
    fn note_cap(&mut self, phase: Phase, what: &str, steps: u64, reached: bool) {
        if !reached {
            let b = self.world.balance(self.pressure(phase));
            self.events.push(Event::warning(format!(
                "warning: {what} stopped at the step cap of {steps} steps (unbalanced ratio {:.2e}, agitation number {:.2e})",
                b.unbalanced_ratio, b.agitation
            )));
        } else {
            self.events
                .push(Event::info(format!("{what} done after {steps} steps")));
        }
    }

    /// Normal stress on the top wall (Pa).
    fn top_stress(&self) -> f64 {
        let v = D::VERTICAL;
        (0..self.world.walls.len())
            .find(|&w| self.world.walls[w].axis == v && self.world.walls[w].side == Side::Upper)
            .map_or(0.0, |w| self.world.wall_stress(w))
    }

    /// The walls under servo control.
    fn servo_walls(&self) -> Vec<usize> {
        (0..self.world.walls.len())
            .filter(|&w| matches!(self.world.walls[w].mode, WallMode::Servo { .. }))
            .collect()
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
        self.state = self.after_compaction();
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
        self.state = self.after_compaction();
        true
    }
}
