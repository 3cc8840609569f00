//! Headless runs (`psdem run`) and the [`Session`] that the explorer reuses: a protocol plus
//! its outputs (recording, metrics file, summary), advanced in step budgets.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use anyhow::{Context, Result, bail};

mod cache;
mod drive;
mod outputs;
mod recorder;
mod resume;
mod table;

use cache::{from_cache, lock_cache};
use drive::{drive, progress_bar};
pub use outputs::Outputs;
use outputs::first_of;
pub use recorder::app_id;
use recorder::{open_recorder, write_strain_picture};
use resume::{ResumeFile, resumed_outputs};
pub use table::summary_table;

use crate::dump::{Dumper, StageInfo};
use crate::math::{Dim, DimJob};
use crate::protocol::{
    CacheLock, Checkpoint, Event, Level, Phase, Progress, Protocol, checkpoint_key, checkpoint_path,
};
use crate::record::{DumpFormat, EventLevel, Live, Recorder, SetupData, StageData};
use crate::report::{MetricsWriter, StageReport, Summary, Wants};
use crate::scene::{Scene, build_world};

/// Options of a headless run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Output `.rrd` path; metrics and summary go beside it. Default `recordings/<scene>.rrd`.
    pub out: Option<PathBuf>,
    /// Threads (0 = all cores).
    pub threads: usize,
    /// Write no `.rrd` (metrics only).
    pub no_record: bool,
    /// Do not read or write the compacted-packing checkpoint.
    pub no_cache: bool,
    /// Show a progress bar.
    pub progress: bool,
    /// Replace the outputs of an earlier run at the same place (otherwise that is an error).
    pub force: bool,
    /// Dump formats instead of the scene's `[record] dump` (`Some(vec![])` turns dumps off).
    pub dump: Option<Vec<DumpFormat>>,
    /// Stream the recording live as well (to a viewer, or from a server of its own).
    pub live: Option<Live>,
    /// Continue from the checkpoint beside the outputs (`NAME.checkpoint`) instead of starting.
    pub resume: bool,
    /// During dissolution, write the checkpoint every this many stages (0: not by stages).
    pub checkpoint_every: u64,
    /// During dissolution, write the checkpoint every this many minutes of wall time (0: not by
    /// time).
    pub checkpoint_minutes: f64,
    /// Stop, as Ctrl-C does (checkpoint written, exit status 130), once this many dissolution
    /// stages are complete.
    pub stop_at_stage: Option<u64>,
}

/// A finished run: its summary, and the recorder while it may still serve viewers
/// ([`Live::Serve`] keeps serving until it is dropped).
pub struct Finished {
    /// The run's summary.
    pub summary: Summary,
    /// The recorder, if the run recorded.
    pub recorder: Option<Recorder>,
}

/// A protocol with its outputs.
pub struct Session<D: Dim> {
    /// The protocol being run.
    pub protocol: Protocol<D>,
    /// The recording, if any.
    pub recorder: Option<Recorder>,
    metrics: Option<MetricsWriter>,
    dumper: Option<Dumper>,
    /// The summary so far.
    pub summary: Summary,
    /// The last stage's report.
    pub last: Option<StageReport<D>>,
    /// Every event so far (phase changes, warnings), in order.
    pub log: Vec<String>,
    /// Added to stage numbers on the `stage` timeline (the explorer's restarts continue it).
    pub stage_offset: u64,
    /// When the session began.
    pub start: Instant,
    last_steps: u64,
    last_wall: f64,
    reported: Option<u64>,
    ckpt_saved: bool,
    use_cache: bool,
    /// Held while this session forms a packing that others may be waiting for.
    cache_lock: Option<CacheLock>,
    /// The packing cache could not be written (also warned as an event): a headless run
    /// stops with this error, the explorer goes on.
    pub(crate) cache_failure: Option<String>,
}

impl<D: Dim> Session<D> {
    /// Start a scene; with `use_cache`, formation and compaction come from a checkpoint when
    /// one with the scene's key exists. `dumper` writes the stages the scene's
    /// `[record] dump_every` selects.
    pub fn new(
        scene: Scene,
        recorder: Option<Recorder>,
        metrics: Option<MetricsWriter>,
        dumper: Option<Dumper>,
        use_cache: bool,
    ) -> Result<Self> {
        let world = build_world::<D>(&scene, None)?;
        let mut protocol = Protocol::with_world(scene, world);
        let mut from_checkpoint = false;
        let mut cache_lock = None;
        if use_cache && protocol.scene.paper().is_some() {
            cache_lock = lock_cache(&mut protocol);
            from_checkpoint = from_cache(&mut protocol)?;
            if from_checkpoint {
                cache_lock = None;
            }
        }
        let summary = Summary {
            scene: protocol.scene.name.clone(),
            dim: D::DIM as u8,
            from_checkpoint,
            threads: rayon::current_num_threads(),
            provenance: crate::provenance::Provenance::of(&protocol.scene),
            ..Default::default()
        };
        let s = Self {
            protocol,
            recorder,
            metrics,
            dumper,
            summary,
            last: None,
            log: Vec::new(),
            stage_offset: 0,
            start: Instant::now(),
            last_steps: 0,
            last_wall: 0.0,
            reported: None,
            ckpt_saved: from_checkpoint,
            use_cache,
            cache_lock,
            cache_failure: None,
        };
        s.log_setup()?;
        let mut s = s;
        // Resumed from a checkpoint, dissolution has just begun: report stage 0 now, before any
        // step (a fresh run reports it at the phase change).
        if s.protocol.phase() == Phase::Dissolving && s.protocol.stage == 0 {
            s.flush_events()?;
            s.report_stage()?;
        }
        Ok(s)
    }

    fn log_setup(&self) -> Result<()> {
        let Some(rec) = &self.recorder else {
            return Ok(());
        };
        let scene = &self.protocol.scene;
        let description = format!(
            "{}\n\n{} grains, {}D, α = {:.3e}, β = {}, HR = {:.0} %, {}.",
            scene.file.description,
            self.protocol.world.grains.len(),
            D::DIM,
            self.protocol.alpha,
            self.protocol.beta,
            self.protocol.hr * 100.0,
            self.protocol.boundary.label()
        );
        let cfg = rec.config();
        let hist: &[&str] = if cfg.histograms {
            &["radius", "normal_force"]
        } else {
            &[]
        };
        let polar: &[&str] = if cfg.fabric {
            &["contact_normals", "mean_normal_force"]
        } else {
            &[]
        };
        rec.log_setup(&SetupData {
            dim: D::DIM,
            title: &scene.name,
            description: &description,
            plots: &[
                "k0",
                "porosity",
                "mass_loss",
                "settlement",
                "coordination",
                "unbalanced_ratio",
            ],
            histograms: hist,
            polar,
            properties: &self.properties(),
        })?;
        Ok(())
    }

    /// The recording's properties: what the run is and what made it.
    fn properties(&self) -> Vec<(&'static str, String)> {
        let p = &self.protocol;
        let v = &self.summary.provenance;
        vec![
            ("scene", p.scene.name.clone()),
            ("scene_file", v.scene_file.clone()),
            ("dim", D::DIM.to_string()),
            ("grains", p.world.grains.len().to_string()),
            ("psdem_version", v.psdem_version.clone()),
            ("git_hash", v.git_hash.clone()),
            ("seed", v.seed.to_string()),
            ("alpha", format!("{:e}", p.alpha)),
            ("beta", p.beta.to_string()),
            ("hr", p.hr.to_string()),
            ("boundary", p.boundary.label().to_owned()),
        ]
    }

    /// Forget what was reported (after the protocol restarted dissolution).
    pub fn reset_outputs(&mut self) {
        self.reported = None;
        self.last = None;
        self.summary = Summary {
            scene: self.summary.scene.clone(),
            dim: self.summary.dim,
            threads: self.summary.threads,
            provenance: self.summary.provenance.clone(),
            ..Default::default()
        };
    }

    /// Log the grains and walls as they are now (the explorer shows formation and compaction).
    pub fn log_preview(&self) -> Result<()> {
        let Some(rec) = &self.recorder else {
            return Ok(());
        };
        let p = &self.protocol;
        let scalars = [("time_step", p.world.dt)];
        rec.log_stage(&StageData {
            stage: self.stage_offset,
            sim_time: p.world.time,
            mass_loss: p.mass_loss(),
            grains: &p.world.grains,
            walls: &p.world.walls,
            contacts: &[],
            ref_pos: None,
            strain: None,
            strain_total: None,
            strain_yz: None,
            circles: &[],
            scalars: &scalars,
            histograms: &[],
            polar: &[],
            bounds: p.world.bounds(),
        })?;
        Ok(())
    }

    /// Whether the protocol has finished.
    pub fn finished(&self) -> bool {
        self.protocol.phase() == Phase::Done
    }

    /// Run up to `budget` steps, then report a stage if one ended.
    pub fn advance(&mut self, budget: u64) -> Result<Progress> {
        if let Some(rec) = &self.recorder {
            crate::report::story::log_phase(rec, &self.protocol, self.stage_offset)?;
        }
        let progress = self.protocol.advance(budget);
        self.flush_events()?;
        if self.protocol.compacted.is_some() && !self.ckpt_saved {
            self.ckpt_saved = true;
            if self.use_cache {
                self.save_checkpoint();
            }
            // Runs waiting for this packing read it now.
            self.cache_lock = None;
        }
        let stage_end = progress == Progress::StageDone
            || (self.protocol.phase() == Phase::Dissolving && self.protocol.stage == 0)
            || (progress == Progress::Finished && self.protocol.phase() == Phase::Done);
        if stage_end
            && self.reported != Some(self.protocol.stage)
            && self.protocol.phase() != Phase::Unloading
        {
            self.report_stage()?;
        }
        Ok(progress)
    }

    fn save_checkpoint(&mut self) {
        let Some(w) = &self.protocol.compacted else {
            return;
        };
        let path = checkpoint_path(&self.protocol.scene);
        let c = Checkpoint::capture(w.as_ref(), checkpoint_key(&self.protocol.scene));
        match c.save(&path) {
            Ok(()) => self.protocol.events.push(Event::info(format!(
                "compacted packing saved to {}",
                path.display()
            ))),
            Err(e) => {
                let text = format!(
                    "cannot save the compacted packing to the cache {}: {e}",
                    path.display()
                );
                self.protocol
                    .events
                    .push(Event::warning(format!("warning: {text}")));
                self.cache_failure = Some(text);
            }
        }
    }

    fn flush_events(&mut self) -> Result<()> {
        for e in std::mem::take(&mut self.protocol.events) {
            if let Some(rec) = &self.recorder {
                // A watchdog stop has always gone to the event log at the info level: the
                // recording's reader learns of it from the text and the run's failure.
                let level = match e.level {
                    Level::Warning => EventLevel::Warning,
                    Level::Info | Level::Error => EventLevel::Info,
                };
                rec.log_event(&e.text, level)?;
            }
            self.log.push(e.text);
        }
        Ok(())
    }

    fn report_stage(&mut self) -> Result<()> {
        let p = &self.protocol;
        self.reported = Some(p.stage);
        let wall = self.start.elapsed().as_secs_f64();
        let steps = p.world.steps;
        let pss = if wall > self.last_wall {
            (steps - self.last_steps) as f64 * p.world.grains.len() as f64 / (wall - self.last_wall)
        } else {
            0.0
        };
        self.last_steps = steps;
        self.last_wall = wall;
        let last = p.phase() == Phase::Done;
        let logging = self
            .recorder
            .as_ref()
            .is_some_and(|r| r.should_log(p.stage) || last);
        // Without a recorder (`--no-record`) the last stage's strain picture still follows
        // the scene's `[record]` (its grid size).
        let cfg = self
            .recorder
            .as_ref()
            .map_or_else(|| p.scene.file.record.clone(), |r| r.config().clone());
        let wants = Wants {
            strain: (logging && cfg.strain) || last,
            onset: true,
            histograms: logging && cfg.histograms,
            fabric: logging && cfg.fabric,
            strain_cells: cfg.strain_cells,
        };
        let report = StageReport::measure(p, wall, pss, wants);
        if let Some(m) = &mut self.metrics {
            m.write(&report.metrics)
                .with_context(|| format!("cannot write {}", m.path().display()))?;
        }
        if let Some(d) = &mut self.dumper
            && p.scene.file.record.should_dump(p.stage, last)
        {
            let info = StageInfo {
                stage: p.stage,
                sim_time: p.world.time,
                mass_loss: p.mass_loss(),
            };
            d.dump(&p.world, info, p.measured_box())
                .context("cannot write the dumps")?;
        }
        let first_band =
            report.band.as_ref().is_some_and(|b| b.detected) && !self.summary.shear_band.detected;
        self.summary
            .update(&report, p.scene.file.measure.onset_window);
        self.summary.capped_stages = p.capped_stages;
        if first_band {
            self.protocol.events.push(Event::info(format!(
                "shear band detected at ΔM/M0 = {:.3}: {:.0}° from the horizontal, {:.1} grains thick",
                report.metrics.mass_loss, report.metrics.band_angle_deg, report.metrics.band_thickness_grains
            )));
            self.flush_events()?;
        }
        if logging && let Some(rec) = &self.recorder {
            let p = &self.protocol;
            let scalars = report.metrics.plot_scalars();
            let hists: Vec<(&str, &crate::measure::Histogram)> = [
                ("radius", report.radius_hist.as_ref()),
                ("normal_force", report.force_hist.as_ref()),
            ]
            .into_iter()
            .filter_map(|(n, h)| h.map(|h| (n, h)))
            .collect();
            let polar: Vec<(&str, &[f64])> = report
                .polar
                .iter()
                .map(|(n, v)| (*n, v.as_slice()))
                .collect();
            rec.log_stage(&StageData {
                stage: p.stage + self.stage_offset,
                sim_time: p.world.time,
                mass_loss: p.mass_loss(),
                grains: &p.world.grains,
                walls: &p.world.walls,
                contacts: &report.contacts,
                ref_pos: (p.strain_reference().len() == p.world.grains.len())
                    .then_some(p.strain_reference()),
                strain: report.strain.as_ref(),
                strain_total: report.strain_total.as_ref(),
                strain_yz: report.strain_yz.as_ref(),
                circles: &report.circles,
                scalars: &scalars,
                histograms: &hists,
                polar: &polar,
                bounds: p.world.bounds(),
            })?;
            crate::report::story::log_stage(rec, p, &report, &self.summary)?;
            rec.flush()?;
        }
        self.last = Some(report);
        Ok(())
    }
}

/// Run a scene headless to the end (or until `stop` is raised), writing its outputs as it goes.
/// The metrics file holds every completed stage even when the run is interrupted or fails.
/// With `opts.resume`, continue from the checkpoint beside the outputs (see `runner/resume.rs`).
pub fn run(scene: Scene, opts: &RunOptions, stop: &AtomicBool) -> Result<Summary> {
    run_keep(scene, opts, stop).map(|f| f.summary)
}

/// [`run`], handing back the recorder too (to keep a [`Live::Serve`] server up after the run).
pub fn run_keep(mut scene: Scene, opts: &RunOptions, stop: &AtomicBool) -> Result<Finished> {
    if !(opts.checkpoint_minutes.is_finite() && opts.checkpoint_minutes >= 0.0) {
        bail!(
            "--checkpoint-minutes must be a number of minutes ≥ 0 (0: no timed checkpoints), not {}",
            opts.checkpoint_minutes
        );
    }
    if let Some(formats) = &opts.dump {
        scene.file.record.dump = formats.clone();
    }
    // The stream first: a bad URL or a busy port is an error before any file is touched.
    let live = match &opts.live {
        Some(l) => {
            let opened = l.open().map_err(anyhow::Error::msg)?;
            eprintln!("{}", opened.note);
            opened.sink
        }
        None => None,
    };
    let outputs = Outputs::new(&scene, opts.out.as_deref());
    let resume = if opts.resume {
        let file = ResumeFile::load(&outputs.checkpoint)?;
        file.check_scene(&scene, &outputs.checkpoint)?;
        Some(file)
    } else {
        outputs.prepare(
            !opts.no_record,
            !scene.file.record.dump.is_empty(),
            opts.force,
        )?;
        None
    };
    outputs.write_scene(&scene)?;
    let (metrics, dumper) = match &resume {
        Some(file) => resumed_outputs(file, &outputs, &scene)?,
        None => (
            MetricsWriter::create(&outputs.metrics)
                .with_context(|| format!("cannot write {}", outputs.metrics.display()))?,
            outputs.dumper(&scene)?,
        ),
    };
    let segment = resume.as_ref().map_or(0, |f| f.segment + 1);
    let recording_id = resume.as_ref().and_then(|f| f.recording_id.as_deref());
    let recorder = open_recorder(&scene, opts, &outputs, live, segment, recording_id)?;
    let threads = if opts.threads > 0 {
        crate::threads::capped(opts.threads, "--threads")
    } else {
        crate::threads::capped(scene.file.time.threads, "time.threads")
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("cannot start the thread pool")?;
    pool.install(|| {
        scene.dimension().dispatch(RunJob {
            scene,
            recorder,
            metrics,
            dumper,
            opts,
            outputs: &outputs,
            stop,
            resume,
            segment,
        })
    })
}

/// [`run_dim`]'s arguments, for [`Dimension::dispatch`](crate::math::Dimension::dispatch).
struct RunJob<'a> {
    scene: Scene,
    recorder: Option<Recorder>,
    metrics: MetricsWriter,
    dumper: Option<Dumper>,
    opts: &'a RunOptions,
    outputs: &'a Outputs,
    stop: &'a AtomicBool,
    /// The checkpoint to continue from.
    resume: Option<ResumeFile>,
    /// The recording segment this run writes.
    segment: u32,
}

impl DimJob for RunJob<'_> {
    type Output = Result<Finished>;
    fn run<D: Dim>(self) -> Result<Finished> {
        run_dim::<D>(self)
    }
}

fn run_dim<D: Dim>(job: RunJob<'_>) -> Result<Finished> {
    let RunJob {
        scene,
        recorder,
        metrics,
        dumper,
        opts,
        outputs,
        stop,
        resume,
        segment,
    } = job;
    let mut s = match resume {
        Some(file) => {
            Session::<D>::resume(scene, file, &outputs.checkpoint, recorder, metrics, dumper)?
        }
        None => Session::<D>::new(scene, recorder, Some(metrics), dumper, !opts.no_cache)?,
    };
    s.protocol.world.parallel = rayon::current_num_threads() > 1;
    let bar = progress_bar(opts.progress);
    let mut printed = 0;
    let result = drive(&mut s, opts, outputs, segment, stop, &bar, &mut printed);
    for line in &s.log[printed..] {
        bar.println(format!("  {line}"));
    }
    bar.finish_and_clear();
    if s.protocol.failure.is_some() {
        s.summary.interrupted = true;
    }
    if let Err(e) = &result {
        s.summary.interrupted = true;
        s.log.push(format!("stopped by an error: {e:#}"));
    }
    s.summary.wall_time_s = s.start.elapsed().as_secs_f64();
    s.summary.steps = s.protocol.world.steps;
    // Every closing write is tried, even after a failure (what can still be written is), and
    // the first failure is the error, the later ones added to it.
    let closing = [
        s.summary
            .write(&outputs.summary)
            .with_context(|| format!("cannot write {}", outputs.summary.display())),
        s.recorder
            .as_ref()
            .map_or(Ok(()), |rec| rec.finish_file().map_err(anyhow::Error::from)),
        write_strain_picture(&s, outputs),
    ];
    first_of(std::iter::once(result).chain(closing))?;
    if let Some(f) = &s.protocol.failure {
        bail!("the run stopped: {f} (the outputs hold every completed stage)");
    }
    if s.protocol.world.grains.is_empty() && s.protocol.scene.paper().is_some() {
        bail!("every grain dissolved away");
    }
    if !s.summary.interrupted && outputs.checkpoint.exists() {
        std::fs::remove_file(&outputs.checkpoint)
            .with_context(|| format!("cannot remove {}", outputs.checkpoint.display()))?;
    }
    Ok(Finished {
        summary: s.summary.clone(),
        recorder: s.recorder.take(),
    })
}
