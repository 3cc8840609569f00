//! The [`Recorder`]: one Rerun stream, the run's fixed colour ranges, and the per-stage entry point.

use std::collections::HashSet;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use rerun::RecordingStream;

use super::rrd_file::{RrdFile, RrdFileHandle, RrdTarget};
use super::{
    Guides, Histogram, RecordConfig, RecordError, Result, StrainGrid, blueprint, charts, guides,
    legend, paths, world,
};
use crate::math::Dim;
use crate::world::{GrainContact, Grains, Wall};

/// How long a flush may take before it is reported as failed.
const FLUSH_TIMEOUT: Duration = Duration::from_secs(60);

/// The static description of a run, logged once by [`Recorder::log_setup`].
#[derive(Clone, Copy, Debug)]
pub struct SetupData<'a> {
    /// 2 or 3 (must match the `D` of every [`StageData`]).
    pub dim: usize,
    /// The scene's name, the legend's title.
    pub title: &'a str,
    /// Markdown shown under the title in the legend (protocol, parameters…); may be empty.
    pub description: &'a str,
    /// Names of the scalars that will be logged, in the order their plots should appear in the
    /// default layout (each gets its own time-series view). Empty: one view of all `/plots`.
    pub plots: &'a [&'a str],
    /// Names of the histograms that will be logged (one bar-chart view each).
    pub histograms: &'a [&'a str],
    /// Names of the polar plots that will be logged (one view each).
    pub polar: &'a [&'a str],
    /// Recording properties (shown in the viewer's recording panel), logged under
    /// `/__properties/psdem`: e.g. the scene, psdem's version and commit, α, β.
    pub properties: &'a [(&'static str, String)],
}

impl<'a> SetupData<'a> {
    /// A setup with a title and nothing announced.
    pub fn new(dim: usize, title: &'a str) -> Self {
        Self {
            dim,
            title,
            description: "",
            plots: &[],
            histograms: &[],
            polar: &[],
            properties: &[],
        }
    }
}

/// Everything logged for one equilibration stage. Slots (indices) agree across `grains`,
/// `contacts` and `ref_pos`.
#[derive(Clone, Copy, Debug)]
pub struct StageData<'a, D: Dim> {
    /// Stage number (the `stage` timeline).
    pub stage: u64,
    /// Simulated time at the end of the stage (s; the `sim_time` timeline).
    pub sim_time: f64,
    /// Mass loss ΔM/M0 at the end of the stage (the `mass_loss_ppm` timeline, in millionths).
    pub mass_loss: f64,
    /// Grain state.
    pub grains: &'a Grains<D>,
    /// All walls; absent ones are not drawn.
    pub walls: &'a [Wall],
    /// Grain–grain contacts (near-contacts with `fn_ = 0` are ignored).
    pub contacts: &'a [GrainContact<D>],
    /// Positions when dissolution began, same slots as `grains` (for the displacement arrows).
    pub ref_pos: Option<&'a [D::Vector]>,
    /// The non-affine max-shear-strain grid, if computed this stage.
    pub strain: Option<&'a StrainGrid>,
    /// The total max-shear-strain grid, if computed this stage.
    pub strain_total: Option<&'a StrainGrid>,
    /// 3D: the non-affine grid of the mid y–z plane, if computed this stage.
    pub strain_yz: Option<&'a StrainGrid>,
    /// Measurement circles (spheres in 3D): centre and radius (m).
    pub circles: &'a [(D::Vector, f64)],
    /// Scalars, logged as `/plots/<name>`.
    pub scalars: &'a [(&'a str, f64)],
    /// Histograms, logged as `/hist/<name>`.
    pub histograms: &'a [(&'a str, &'a Histogram)],
    /// Per-bin values over 0–360° (counter-clockwise from +x), logged as roses `/fabric/<name>`.
    pub polar: &'a [(&'a str, &'a [f64])],
    /// Lower and upper corner of the sample (walls, or grain extent where a wall is absent).
    pub bounds: (D::Vector, D::Vector),
}

/// The colour ranges a recording fixes at its first stages (see [`Recorder::ranges`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ColorRanges {
    /// The grain colour range, in the colour field's units.
    pub grains: Option<(f64, f64)>,
    /// The force chains' reference force (N) and the half-width drawn at it (m).
    pub chains: Option<(f64, f64)>,
}

/// Severity of a [`Recorder::log_event`] line.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum EventLevel {
    /// Details.
    Debug,
    /// Stage events.
    #[default]
    Info,
    /// Something looks wrong but the run goes on.
    Warning,
    /// The run failed.
    Error,
}

impl EventLevel {
    fn rerun(self) -> &'static str {
        match self {
            EventLevel::Debug => rerun::TextLogLevel::DEBUG,
            EventLevel::Info => rerun::TextLogLevel::INFO,
            EventLevel::Warning => rerun::TextLogLevel::WARN,
            EventLevel::Error => rerun::TextLogLevel::ERROR,
        }
    }
}

/// What the recorder remembers between stages.
#[derive(Debug, Default)]
pub(super) struct State {
    /// 2 or 3 once known.
    pub dim: Option<usize>,
    /// Legend title and description from the setup.
    pub title: String,
    pub description: String,
    /// The grain colour range, fixed at the first stage that can set it.
    pub grain_range: Option<(f64, f64)>,
    /// Force-chain scale: reference force (N) and the half-width drawn at it (m).
    pub chain_scale: Option<(f64, f64)>,
    /// Polar plots whose static reference grid has been logged.
    pub polar_grids: HashSet<String>,
    /// The legend must be re-logged (a range was just fixed).
    pub legend_dirty: bool,
    /// Wall-clock time spent in `log_stage` (flush included).
    pub spent: Duration,
    /// The explanation last logged to `/guide`.
    pub story: String,
    /// The K_active series has its name and colour.
    pub k_active_styled: bool,
}

/// Records a run into a Rerun stream; see the module docs for the entities.
///
/// All methods take `&self` (the stream is thread-safe; the small state is behind a mutex), so a
/// recorder can be shared with an explorer thread.
#[derive(Debug)]
pub struct Recorder {
    rec: RecordingStream,
    config: RecordConfig,
    state: Mutex<State>,
    /// The `.rrd` file, if the recorder writes one.
    file: Option<RrdFileHandle>,
    /// A flush did not end within its deadline: dropping the stream could block for ever.
    stuck: AtomicBool,
}

impl Recorder {
    /// Stream to an `.rrd` file at `path`, written as the run goes.
    ///
    /// The file is written by [`RrdFile`] on Rerun's forwarding thread, every message as it
    /// comes; [`Recorder::log_stage`] ends with a flush, so once it returns the stage is in the
    /// file. A run killed afterwards leaves a file whose completed stages decode (only the
    /// footer, an index written by [`Recorder::finish_file`] or when the recorder is dropped,
    /// is missing). A write that fails (a full disk) makes the next flush an error naming the
    /// file and the OS error, and the file keeps every message before it.
    pub fn to_file(
        path: impl AsRef<Path>,
        app_id: &'static str,
        recording_name: &str,
    ) -> Result<Self> {
        Self::to_sinks(
            Some(path.as_ref()),
            Vec::new(),
            app_id,
            recording_name,
            None,
        )
    }

    /// Stream to an `.rrd` file at `path` (if any) and to `live` sinks beside it (a viewer,
    /// see [`super::Live`]), every message to each; with `recording_id`, as a further segment
    /// of that recording (a resumed run). With no file and no live sink the messages are
    /// dropped.
    pub fn to_sinks(
        path: Option<&Path>,
        live: Vec<Box<dyn rerun::sink::LogSink>>,
        app_id: &'static str,
        recording_name: &str,
        recording_id: Option<&str>,
    ) -> Result<Self> {
        let file = match path {
            Some(path) => Some(RrdFile::create(path).map_err(|e| create_error(path, e))?),
            None => None,
        };
        Self::with_file(file, live, app_id, recording_name, recording_id)
    }

    /// Stream into `target`, called `path` in messages, as [`Recorder::to_file`] streams into
    /// a file (a test injects a writer that fails here).
    pub fn to_target(
        path: &Path,
        target: Box<dyn RrdTarget>,
        app_id: &'static str,
        recording_name: &str,
    ) -> Result<Self> {
        let file = RrdFile::to_target(path, target).map_err(|e| create_error(path, e))?;
        Self::with_file(Some(file), Vec::new(), app_id, recording_name, None)
    }

    fn with_file(
        file: Option<(RrdFile, RrdFileHandle)>,
        live: Vec<Box<dyn rerun::sink::LogSink>>,
        app_id: &'static str,
        recording_name: &str,
        recording_id: Option<&str>,
    ) -> Result<Self> {
        let mut sinks = live;
        let mut handle = None;
        if let Some((sink, h)) = file {
            sinks.insert(0, Box::new(sink));
            handle = Some(h);
        }
        let mut builder = rerun::RecordingStreamBuilder::new(app_id).recording_name(recording_name);
        if let Some(id) = recording_id {
            builder = builder.recording_id(id.to_owned());
        }
        let rec = builder
            .set_sinks(sinks)
            .map_err(|source| RecordError::Create {
                path: handle
                    .as_ref()
                    .map(|h| h.path().to_path_buf())
                    .unwrap_or_default(),
                source,
            })?;
        // `log_tick` (a counter per log call) is noise next to `stage`; keep `log_time`.
        rec.set_log_tick_enabled(false);
        let mut r = Self::from_stream(rec);
        r.file = handle;
        Ok(r)
    }

    /// Stream to a further `.rrd` file of an earlier recording, `recording_id`: a resumed run's
    /// next segment. A viewer given every segment shows one recording.
    pub fn to_file_continuing(
        path: impl AsRef<Path>,
        app_id: &'static str,
        recording_name: &str,
        recording_id: &str,
    ) -> Result<Self> {
        Self::to_sinks(
            Some(path.as_ref()),
            Vec::new(),
            app_id,
            recording_name,
            Some(recording_id),
        )
    }

    /// The recording's id (the same in every segment of a resumed run).
    pub fn recording_id(&self) -> Option<String> {
        self.rec
            .store_info()
            .map(|i| i.store_id.recording_id().to_string())
    }

    /// The colour ranges fixed so far: the grains' and the force chains' (reference force and
    /// half-width). A resumed run takes them over, so its colours mean what they meant.
    pub fn ranges(&self) -> ColorRanges {
        let st = self.lock();
        ColorRanges {
            grains: st.grain_range,
            chains: st.chain_scale,
        }
    }

    /// Take over the colour ranges of an earlier segment (see [`Recorder::ranges`]).
    pub fn set_ranges(&self, r: ColorRanges) {
        let mut st = self.lock();
        st.grain_range = r.grains;
        st.chain_scale = r.chains;
        st.legend_dirty = true;
    }

    /// Log into a stream the caller owns (the live explorer's in-memory stream).
    pub fn from_stream(rec: RecordingStream) -> Self {
        Self {
            rec,
            config: RecordConfig::default(),
            state: Mutex::new(State::default()),
            file: None,
            stuck: AtomicBool::new(false),
        }
    }

    /// Use `config` (the scene's `[record]` section) instead of the defaults. Out-of-range
    /// values are clamped; call [`RecordConfig::validate`] first to report them.
    #[must_use]
    pub fn with_config(mut self, mut config: RecordConfig) -> Self {
        config.every = config.every.max(1);
        config.strain_cells = config.strain_cells.clamp(2, 4096);
        config.strain_range = config.effective_strain_range();
        if !(config.displacement_scale.is_finite() && config.displacement_scale > 0.0) {
            config.displacement_scale = 1.0;
        }
        self.config = config;
        self
    }

    /// The `[record]` settings in use (the caller skips computing what they turn off).
    pub fn config(&self) -> &RecordConfig {
        &self.config
    }

    /// Whether stage `stage` is one to log under `every`; see [`RecordConfig::should_log`].
    /// [`Recorder::log_stage`] itself logs whatever it is given.
    pub fn should_log(&self, stage: u64) -> bool {
        self.config.should_log(stage)
    }

    /// The underlying stream (to log extra entities).
    pub fn stream(&self) -> &RecordingStream {
        &self.rec
    }

    /// Wall-clock time spent in [`Recorder::log_stage`] so far, flushes included.
    pub fn time_spent(&self) -> Duration {
        self.lock().spent
    }

    /// Log the static parts once: the frame (2D y-flip or 3D z-up), the legend and the default
    /// blueprint. Call before the first stage.
    pub fn log_setup(&self, setup: &SetupData<'_>) -> Result<()> {
        if !matches!(setup.dim, 2 | 3) {
            return Err(RecordError::Mismatch(format!(
                "dimension {} is neither 2 nor 3",
                setup.dim
            )));
        }
        let mut st = self.lock();
        st.title = setup.title.to_owned();
        st.description = setup.description.to_owned();
        self.set_dim(&mut st, setup.dim)?;
        self.rec.send_recording_name(setup.title)?;
        if !setup.properties.is_empty() {
            let mut values = rerun::AnyValues::default();
            for (key, value) in setup.properties {
                let array = rerun::external::arrow::array::StringArray::from(vec![value.as_str()]);
                values = values.with_component_from_data(*key, std::sync::Arc::new(array));
            }
            self.rec.send_property("psdem", &values)?;
        }
        legend::log(&self.rec, &self.config, &st)?;
        st.legend_dirty = false;
        blueprint::default_blueprint(setup, &self.config)
            .send(&self.rec, rerun::blueprint::BlueprintActivation::default())?;
        drop(st);
        self.flush()
    }

    /// Set the `stage`, `sim_time` and `mass_loss_ppm` timelines for what is logged next (done
    /// by `log_stage`; useful to stamp events between stages). Rerun's timelines hold integers,
    /// so mass loss is counted in millionths: ΔM/M0 = 0.25 is 250000.
    pub fn set_time(&self, stage: u64, sim_time: f64, mass_loss: f64) {
        self.rec.set_time_sequence(
            paths::STAGE_TIMELINE,
            i64::try_from(stage).unwrap_or(i64::MAX),
        );
        self.rec
            .set_duration_secs(paths::SIM_TIME_TIMELINE, sim_time);
        if mass_loss.is_finite() {
            self.rec
                .set_time_sequence(paths::MASS_LOSS_TIMELINE, (mass_loss * 1e6).round() as i64);
        }
    }

    /// Log one equilibration stage (everything the config turns on), then flush, so the stage
    /// is on disk when this returns. Logs unconditionally: use [`Recorder::should_log`] to
    /// decide which stages to log and compute.
    pub fn log_stage<D: Dim>(&self, s: &StageData<'_, D>) -> Result<()> {
        let start = Instant::now();
        let mut st = self.lock();
        match st.dim {
            Some(d) if d != D::DIM => {
                return Err(RecordError::Mismatch(format!(
                    "a {}D stage in a recording set up as {d}D",
                    D::DIM
                )));
            }
            Some(_) => {}
            None => self.set_dim(&mut st, D::DIM)?,
        }
        self.set_time(s.stage, s.sim_time, s.mass_loss);
        let cfg = &self.config;
        let rec = &self.rec;

        if cfg.grains {
            world::log_grains(rec, cfg, &mut st, s)?;
        }
        if cfg.force_chains {
            world::log_chains(rec, cfg, &mut st, s)?;
        }
        world::log_walls(rec, s)?;
        if cfg.strain
            && let Some(grid) = s.strain
        {
            world::log_strain::<D>(rec, cfg, grid, paths::STRAIN)?;
        }
        if cfg.strain
            && let Some(grid) = s.strain_total
        {
            world::log_strain::<D>(rec, cfg, grid, paths::STRAIN_TOTAL)?;
        }
        if cfg.strain
            && let Some(grid) = s.strain_yz
        {
            let path = format!("{}/yz", paths::STRAIN_SLICES);
            world::log_strain::<D>(rec, cfg, grid, &path)?;
        }
        if cfg.displacement
            && let Some(ref_pos) = s.ref_pos
        {
            world::log_displacement(rec, cfg, s, ref_pos)?;
        }
        if cfg.circles && !s.circles.is_empty() {
            world::log_circles(rec, s)?;
        }
        charts::log_scalars(rec, s.scalars)?;
        if cfg.histograms {
            charts::log_histograms(rec, s.histograms)?;
        }
        if cfg.fabric {
            charts::log_polar(rec, &mut st, s.polar)?;
        }
        if st.legend_dirty {
            legend::log(&self.rec, cfg, &st)?;
            st.legend_dirty = false;
        }
        rec.log(
            format!("{}/record_time", paths::PLOTS),
            &rerun::Scalars::single(start.elapsed().as_secs_f64()),
        )?;
        self.flush()?;
        st.spent += start.elapsed();
        Ok(())
    }

    /// Add a line to the event log `/log`, stamped with the current stage (the last one logged
    /// or set with [`Recorder::set_time`]).
    pub fn log_event(&self, text: &str, level: EventLevel) -> Result<()> {
        self.rec.log(
            paths::LOG,
            &rerun::TextLog::new(text).with_level(level.rerun()),
        )?;
        Ok(())
    }

    /// Whether `story` differs from the explanation last logged (so a caller logs a phase's
    /// text once).
    pub fn story_differs(&self, story: &str) -> bool {
        self.lock().story != story
    }

    /// Log the guides of the current stage (after [`Recorder::log_stage`], or after
    /// [`Recorder::set_time`] for a phase before dissolution): the explanation when it changed,
    /// the K_active level, and the band overlays (2D). See [`guides`](super::guides).
    pub fn log_guides(&self, g: &Guides<'_>) -> Result<()> {
        let mut st = self.lock();
        if !g.story.is_empty() && st.story != g.story {
            guides::log_story(&self.rec, g.story)?;
            st.story = g.story.to_owned();
        }
        if let Some(k) = g.k_active.filter(|k| k.is_finite()) {
            let first = !st.k_active_styled;
            guides::log_k_active(&self.rec, k, first)?;
            st.k_active_styled = true;
        }
        if let Some(o) = &g.bands
            && st.dim == Some(2)
        {
            guides::log_bands(&self.rec, o)?;
        }
        if let Some(o) = &g.planes
            && st.dim == Some(3)
        {
            super::planes::log_planes(&self.rec, o)?;
        }
        Ok(())
    }

    /// Push everything logged so far through to the sinks (the file) and wait for it, at most
    /// [`FLUSH_TIMEOUT`]. A write of the file that failed is an error naming the file and the
    /// OS error.
    pub fn flush(&self) -> Result<()> {
        let result = self.rec.flush_with_timeout(FLUSH_TIMEOUT);
        if let Some(f) = self.file.as_ref().and_then(RrdFileHandle::failure) {
            return Err(RecordError::Write(f));
        }
        match result {
            Err(rerun::sink::SinkFlushError::Timeout) => {
                self.stuck.store(true, Ordering::Relaxed);
                Err(RecordError::Write(format!(
                    "the recording {} could not be written within {} s",
                    self.file_name(),
                    FLUSH_TIMEOUT.as_secs()
                )))
            }
            other => Ok(other?),
        }
    }

    /// Flush, then end the `.rrd` file with its footer (Rerun's index of the file); what is
    /// logged afterwards goes to the live sinks only. Without a file, only the flush.
    pub fn finish_file(&self) -> Result<()> {
        self.flush()?;
        match &self.file {
            Some(f) => f.finish().map_err(RecordError::Write),
            None => Ok(()),
        }
    }

    /// The `.rrd` file's name, for messages.
    fn file_name(&self) -> String {
        self.file
            .as_ref()
            .map_or_else(|| "stream".to_owned(), |f| f.path().display().to_string())
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Log the static frame of a `dim`-dimensional scene (once).
    fn set_dim(&self, st: &mut State, dim: usize) -> Result<()> {
        if st.dim == Some(dim) {
            return Ok(());
        }
        if let Some(d) = st.dim {
            return Err(RecordError::Mismatch(format!(
                "recording already set up as {d}D, not {dim}D"
            )));
        }
        st.dim = Some(dim);
        let flip = rerun::Transform3D::from_scale([1.0, -1.0, 1.0]);
        if dim == 2 {
            self.rec.log_static(paths::WORLD, &flip)?;
        } else {
            // The identity replaces a 2D flip left by an earlier run on the same stream.
            self.rec.log_static(
                paths::WORLD,
                &rerun::Transform3D::from_scale([1.0, 1.0, 1.0]),
            )?;
            self.rec
                .log_static(paths::WORLD, &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        }
        // Rose diagrams are drawn counter-clockwise from +x with y up, in a 2D view.
        self.rec.log_static(paths::FABRIC, &flip)?;
        Ok(())
    }
}

/// The `.rrd` file `path` could not be created (or its header written).
fn create_error(path: &Path, e: std::io::Error) -> RecordError {
    RecordError::Create {
        path: path.to_owned(),
        source: rerun::sink::FileSinkError::CreateFile {
            source: e,
            path: path.to_owned(),
        }
        .into(),
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.stuck.load(Ordering::Relaxed) {
            // A flush of this stream did not end within its deadline: a sink is blocked (a
            // write that never returns, a viewer that never answers). Rerun's
            // `RecordingStream` drop flushes and joins its forwarding thread without a
            // deadline, so dropping it would hang the process; the stream is leaked instead
            // (the process ends soon after, with the error already reported). Rerun would need
            // a close with a deadline for this to go.
            let rec = std::mem::replace(&mut self.rec, RecordingStream::disabled());
            std::mem::forget(rec);
        }
    }
}
