//! The real simulation behind the explorer: a [`Session`] (2D or 3D) driven through the
//! [`LiveSimulation`] trait, logging to the viewer's in-memory stream.
//!
//! α and β change the running protocol from the next stage. HR and the boundary restart
//! dissolution from the compacted packing kept in memory when the compaction fits (zero lateral
//! strain ↔ free surface); otherwise (to or from isotropic), a preset or a grain count change,
//! a new packing is formed, with its progress shown in the readout.

use anyhow::{Context, Result};

use super::panel::{Command, Controls, Readout};
use super::sim::LiveSimulation;
use crate::math::{D2, D3};
use crate::protocol::{Boundary, Phase, Progress};
use crate::record::{EventLevel, Recorder};
use crate::runner::Session;
use crate::scene::{GrainsSpec, PRESETS, ProtocolSpec, Scene, find_scene};

enum AnySession {
    D2(Box<Session<D2>>),
    D3(Box<Session<D3>>),
}

macro_rules! with_session {
    ($s:expr, $v:ident => $body:expr) => {
        match $s {
            AnySession::D2($v) => $body,
            AnySession::D3($v) => $body,
        }
    };
}

/// psdem's simulation as the explorer drives it.
pub struct PsdemSim {
    rec: rerun::RecordingStream,
    scene: Scene,
    preset: String,
    session: AnySession,
    running: bool,
    stop_after_stage: bool,
    /// Stages logged by earlier runs in this window, so a restart continues the timeline.
    stage_offset: u64,
    pss: f64,
    last_clock: std::time::Instant,
    last_steps: u64,
}

fn start_session(scene: Scene, rec: &rerun::RecordingStream, offset: u64) -> Result<AnySession> {
    let recorder = Recorder::from_stream(rec.clone()).with_config(scene.file.record.clone());
    let mut s = match scene.file.dim {
        2 => AnySession::D2(Box::new(Session::new(scene, Some(recorder), None, true)?)),
        _ => AnySession::D3(Box::new(Session::new(scene, Some(recorder), None, true)?)),
    };
    with_session!(&mut s, x => x.stage_offset = offset);
    Ok(s)
}

impl PsdemSim {
    /// Start on a scene; formation runs in `advance`, so this returns at once.
    pub fn new(scene: Scene, rec: rerun::RecordingStream) -> Result<Self> {
        let preset = scene.name.clone();
        let session = start_session(scene.clone(), &rec, 0)?;
        Ok(Self {
            rec,
            scene,
            preset,
            session,
            running: false,
            stop_after_stage: false,
            stage_offset: 0,
            pss: 0.0,
            last_clock: std::time::Instant::now(),
            last_steps: 0,
        })
    }

    fn log(&self, text: &str) {
        with_session!(&self.session, s => if let Some(r) = &s.recorder {
            let _ = r.log_event(text, EventLevel::Info);
        });
    }

    fn stage(&self) -> u64 {
        with_session!(&self.session, s => s.protocol.stage)
    }

    /// Start again from a new scene (a new packing is formed, or taken from the cache).
    fn rebuild(&mut self, scene: Scene, why: &str) -> Result<()> {
        self.stage_offset += self.stage() + 1;
        self.session = start_session(scene.clone(), &self.rec, self.stage_offset)?;
        self.scene = scene;
        self.log(&format!("restart: {why}"));
        Ok(())
    }

    /// Restart dissolution with new HR/boundary: from the packing in memory when it fits.
    fn restart(&mut self, hr: f64, boundary: Boundary, why: &str) -> Result<()> {
        let offset = self.stage_offset + self.stage() + 1;
        let reused = with_session!(&mut self.session, s => {
            let ok = s.protocol.restart_dissolution(hr, boundary);
            if ok {
                s.stage_offset = offset;
                s.reset_outputs();
            }
            ok
        });
        if reused {
            self.stage_offset = offset;
            self.log(&format!("restart from the compacted packing: {why}"));
            return Ok(());
        }
        let mut scene = self.scene.clone();
        if let ProtocolSpec::Paper(p) = &mut scene.file.protocol {
            p.hr = hr;
            p.boundary = boundary;
        }
        self.rebuild(scene, &format!("{why} (needs a new compaction)"))
    }

    fn hr_boundary(&self) -> (f64, Boundary) {
        with_session!(&self.session, s => (s.protocol.hr, s.protocol.boundary))
    }
}

impl LiveSimulation for PsdemSim {
    fn apply(&mut self, cmd: &Command) -> Result<()> {
        match cmd {
            Command::Start => self.running = true,
            Command::Pause => self.running = false,
            Command::StepStage => {
                self.running = true;
                self.stop_after_stage = true;
            }
            Command::SetAlpha(a) => {
                with_session!(&mut self.session, s => s.protocol.alpha = *a);
                self.log(&format!("α = {a:.3e} from the next stage"));
            }
            Command::SetBeta(b) => {
                with_session!(&mut self.session, s => s.protocol.beta = b.clamp(1.0, 2.0));
                self.log(&format!("β = {b:.2} from the next stage"));
            }
            Command::SetHr(hr) => {
                let (_, b) = self.hr_boundary();
                self.restart(hr.clamp(0.0, 1.0), b, &format!("HR = {:.0} %", hr * 100.0))?;
            }
            Command::SetBoundary(b) => {
                let (hr, _) = self.hr_boundary();
                self.restart(hr, *b, &format!("boundary {}", b.label()))?;
            }
            Command::Reset => {
                let (hr, b) = self.hr_boundary();
                self.restart(hr, b, "reset")?;
            }
            Command::SetPreset(name) => {
                let scene = Scene::load(&find_scene(name), &[])
                    .with_context(|| format!("cannot load the preset {name}"))?;
                self.preset = name.clone();
                self.rebuild(scene, &format!("preset {name}"))?;
            }
            Command::SetGrains(n) => {
                let mut scene = self.scene.clone();
                if let GrainsSpec::Generate { count, .. } = &mut scene.file.grains {
                    // Keep the packing density: scale the box with the grain count.
                    let scale =
                        (*n as f64 / (*count).max(1) as f64).powf(1.0 / scene.file.dim as f64);
                    *count = *n;
                    for s in &mut scene.file.domain.size {
                        *s *= scale;
                    }
                    scene.validate()?;
                    self.rebuild(scene, &format!("{n} grains"))?;
                }
            }
            // Saving is handled by the explorer's recording tap.
            Command::SaveRecording(_) => {}
        }
        Ok(())
    }

    fn advance(&mut self, max_steps: u64) -> Result<()> {
        if !self.running {
            return Ok(());
        }
        let (progress, phase, steps) = with_session!(&mut self.session, s => {
            let p = s.advance(max_steps)?;
            if s.protocol.phase() != Phase::Dissolving && s.protocol.phase() != Phase::Done && s.protocol.world.steps % 4000 < max_steps {
                s.log_preview()?;
            }
            (p, s.protocol.phase(), s.protocol.world.steps * s.protocol.world.grains.len() as u64)
        });
        let dt = self.last_clock.elapsed().as_secs_f64();
        if dt > 0.5 {
            self.pss = (steps.saturating_sub(self.last_steps)) as f64 / dt;
            self.last_steps = steps;
            self.last_clock = std::time::Instant::now();
        }
        if (progress == Progress::StageDone && self.stop_after_stage && phase == Phase::Dissolving)
            || phase == Phase::Done
        {
            self.running = false;
            self.stop_after_stage = false;
        }
        Ok(())
    }

    fn readout(&self) -> Readout {
        with_session!(&self.session, s => {
            let p = &s.protocol;
            let last = s.last.as_ref().map(|r| &r.metrics);
            let message = match p.phase() {
                Phase::Forming | Phase::Settling | Phase::Compacting | Phase::Unloading => Some(format!(
                    "forming a new packing: {} ({} steps)", p.phase().label(), p.world.steps
                )),
                _ => p.failure.clone(),
            };
            Readout {
                stage: p.stage,
                phase: p.phase().label().to_owned(),
                mass_loss: p.mass_loss(),
                k0: last.map_or(f64::NAN, |m| m.k0),
                porosity: last.map_or(f64::NAN, |m| m.porosity),
                particle_steps_per_s: self.pss,
                running: self.running,
                message,
                done: p.phase() == Phase::Done,
            }
        })
    }

    fn controls(&self) -> Controls {
        let (hr, boundary) = self.hr_boundary();
        let grains = match &self.scene.file.grains {
            GrainsSpec::Generate { count, .. } if self.scene.name.starts_with("demo") => {
                Some(*count)
            }
            _ => None,
        };
        let alpha = with_session!(&self.session, s => s.protocol.alpha);
        let beta = with_session!(&self.session, s => s.protocol.beta);
        Controls {
            presets: PRESETS.iter().map(|s| s.to_string()).collect(),
            preset: self.preset.clone(),
            grains,
            grains_range: 200..=10_000,
            alpha,
            alpha_range: (alpha / 1e3)..=(alpha * 1e3),
            beta,
            hr,
            boundary,
        }
    }
}

/// Open the explorer on a scene.
#[cfg(feature = "viewer")]
pub fn explore_scene(scene: Scene) -> Result<()> {
    let title = format!("psdem — {}", scene.name);
    super::run_explorer(
        move |rec| Ok(Box::new(PsdemSim::new(scene, rec)?) as Box<dyn LiveSimulation>),
        &title,
    )
}
