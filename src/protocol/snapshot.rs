//! The protocol's state during dissolution as plain data, for `psdem run --resume`.
//!
//! A [`ProtocolState`] holds the world ([`WorldState`]) and everything the protocol carries
//! from one step to the next: α, β, HR and the boundary, the stage count, M0 (as Σ R0^dim), the
//! reference positions and the strain window's history, the starting height, the counters
//! (capped stages, removed grains, steps of the last stage), the dissolution time, the
//! continuous scheme's rate factor and step counters or the staged scheme's per-grain
//! shrinkage, the strain-rate gauge's window and the stage's peaks, and the friction, gravity
//! and damping the phases switch. The protocol draws no random numbers during dissolution (the
//! hindered-rotation draw happens once, when it begins, and its result is in the blocked
//! flags), so there is no generator state to keep.
//!
//! It can be taken between any two calls of [`Protocol::advance`] once dissolution has begun.
//! A protocol rebuilt from it with [`Protocol::from_state`] continues bit for bit, provided its
//! caller keeps advancing in the same step budgets (the continuous scheme's shrinkage is
//! applied per chunk of steps, and a budget ends a chunk).

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::dissolving::Dissolving;
use super::gauge::Gauge;
use super::phase::{Phase, PhaseState};
use super::{Boundary, Protocol, StagePeaks, StrainReference};
use crate::math::Dim;
use crate::scene::{Scene, build_world};
use crate::world::{WorldState, flatten, unflatten};

/// The protocol's state during (or at the end of) dissolution; see the module documentation.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ProtocolState {
    world: WorldState,
    /// The dissolving scheme's own state; `None` once dissolution is done.
    scheme: Option<Dissolving>,
    alpha: f64,
    beta: f64,
    hr: f64,
    boundary: Boundary,
    stage: u64,
    ref_pos: Vec<f64>,
    /// The measured box when dissolution began, `[lo, hi]` flattened.
    ref_box: Vec<f64>,
    /// `(mass loss, positions, measured box)` of the kept strain references.
    strain_history: Vec<(f64, Vec<f64>, Vec<f64>)>,
    h0: f64,
    last_equilibration_steps: u64,
    capped_stages: u64,
    removed_grains: usize,
    energy_bound: f64,
    alpha_scene: f64,
    last_stage_time: f64,
    dissolution_time: f64,
    rate_factor: f64,
    inertial_number: f64,
    peaks: StagePeaks,
    last_peaks: StagePeaks,
    gauge: Option<Gauge>,
    m0_sum: f64,
    fraction: f64,
    friction: (f64, f64),
    gravity: Vec<f64>,
    damping: f64,
}

impl ProtocolState {
    /// Dissolution stages completed when it was taken.
    pub fn stage(&self) -> u64 {
        self.stage
    }

    /// Grains in the saved world.
    pub fn grains(&self) -> usize {
        self.world.grains()
    }
}

impl<D: Dim> Protocol<D> {
    /// The state to resume from, or an error when the protocol is not dissolving (or done
    /// dissolving) or a watchdog stopped it.
    pub fn state(&self) -> Result<ProtocolState, String> {
        if let Some(f) = &self.failure {
            return Err(format!("the run stopped ({f})"));
        }
        let scheme = match &self.state {
            PhaseState::Dissolving(d) => Some(d.clone()),
            PhaseState::Done if self.m0_sum > 0.0 => None,
            _ => {
                return Err(format!(
                    "dissolution has not begun (the protocol is {})",
                    self.phase().label()
                ));
            }
        };
        Ok(ProtocolState {
            world: WorldState::capture(&self.world),
            scheme,
            alpha: self.alpha,
            beta: self.beta,
            hr: self.hr,
            boundary: self.boundary,
            stage: self.stage,
            ref_pos: flatten::<D>(&self.ref_pos),
            ref_box: flatten::<D>(&[self.ref_box.0, self.ref_box.1]),
            strain_history: self
                .strain_history
                .iter()
                .map(|r| {
                    let b = flatten::<D>(&[r.measured_box.0, r.measured_box.1]);
                    (r.mass_loss, flatten::<D>(&r.pos), b)
                })
                .collect(),
            h0: self.h0,
            last_equilibration_steps: self.last_equilibration_steps,
            capped_stages: self.capped_stages,
            removed_grains: self.removed_grains,
            energy_bound: self.energy_bound,
            alpha_scene: self.alpha_scene,
            last_stage_time: self.last_stage_time,
            dissolution_time: self.dissolution_time,
            rate_factor: self.rate_factor,
            inertial_number: self.inertial_number,
            peaks: self.peaks,
            last_peaks: self.last_peaks,
            gauge: self.gauge.clone(),
            m0_sum: self.m0_sum,
            fraction: self.fraction,
            friction: self.friction,
            gravity: flatten::<D>(&[self.gravity]),
            damping: self.damping,
        })
    }

    /// The protocol of `scene` as `state` left it: its world built from the scene, then every
    /// saved value put back. An error says what does not fit.
    pub fn from_state(scene: Scene, state: &ProtocolState) -> Result<Self, String> {
        let world = build_world::<D>(&scene, None).map_err(|e| e.to_string())?;
        let mut p = Self::with_world(scene, world);
        state.world.restore(&mut p.world)?;
        let n = p.world.grains.len();
        let bad = || "its reference positions do not match its grains (a damaged checkpoint)";
        let positions = |v: &[f64]| unflatten::<D>(v).filter(|x| x.len() == n).ok_or_else(bad);
        p.ref_pos = positions(&state.ref_pos)?;
        let corners = |v: &[f64]| match unflatten::<D>(v).as_deref() {
            Some(&[lo, hi]) => Ok((lo, hi)),
            _ => Err("its reference box is not two corners (a damaged checkpoint)"),
        };
        p.ref_box = corners(&state.ref_box)?;
        p.strain_history = state
            .strain_history
            .iter()
            .map(|(m, pos, b)| {
                Ok(StrainReference {
                    mass_loss: *m,
                    pos: positions(pos)?,
                    measured_box: corners(b)?,
                })
            })
            .collect::<Result<VecDeque<_>, &str>>()?;
        p.gravity = unflatten::<D>(&state.gravity)
            .and_then(|g| g.first().copied())
            .ok_or_else(bad)?;
        if let Some(Dissolving::Staged(s)) = &state.scheme
            && !s.fits(n)
        {
            return Err(bad().into());
        }
        p.state = match &state.scheme {
            Some(d) => PhaseState::Dissolving(d.clone()),
            None => PhaseState::Done,
        };
        p.alpha = state.alpha;
        p.beta = state.beta;
        p.hr = state.hr;
        p.boundary = state.boundary;
        p.stage = state.stage;
        p.h0 = state.h0;
        p.last_equilibration_steps = state.last_equilibration_steps;
        p.capped_stages = state.capped_stages;
        p.removed_grains = state.removed_grains;
        p.energy_bound = state.energy_bound;
        p.alpha_scene = state.alpha_scene;
        p.last_stage_time = state.last_stage_time;
        p.dissolution_time = state.dissolution_time;
        p.rate_factor = state.rate_factor;
        p.inertial_number = state.inertial_number;
        p.peaks = state.peaks;
        p.last_peaks = state.last_peaks;
        p.gauge = state.gauge.clone();
        p.m0_sum = state.m0_sum;
        p.fraction = state.fraction;
        p.friction = state.friction;
        p.damping = state.damping;
        p.events.clear();
        p.compacted = None;
        debug_assert!(matches!(p.phase(), Phase::Dissolving | Phase::Done));
        Ok(p)
    }
}
