//! Error against run time (`psdem converge SCENE --out DIR`): a work–precision study of the
//! accuracy settings of a scene.
//!
//! The scene runs at a ladder of settings, one factor at a time away from a fine
//! **reference** (α/4, tolerance/2, time-step fraction/2 of the scene's values by default, see
//! [`Ladder`]):
//!
//! | row | α | tolerance | time step | seed |
//! |---|---|---|---|---|
//! | `reference` | α/4 | tol/2 | fraction/2 | scene |
//! | `alpha_x0.5`, `alpha_x1`, `alpha_x2` | × scene α | ref | ref | scene |
//! | `tol_x1`, `tol_x3`, `tol_x10` | ref | × scene tolerance | ref | scene |
//! | `dt_x1`, `dt_x1.6` | ref | ref | × scene fraction (capped) | scene |
//! | `seed+1`, `seed+2` | ref | ref | ref | scene + k |
//!
//! "Tolerance" is the equilibrium criterion of every stage: the unbalanced-force ratio limit
//! `protocol.tolerance` and, scaled with it, the inertial-number limit `protocol.inertial_limit`
//! (a stage is in equilibrium only when both hold, so tightening one alone may change nothing).
//! The time step is `time.fraction` (or `time.dt` when the scene fixes the step). So that the
//! time-step rows vary only the integrator, the step counts defined in steps
//! (`dissolution.shrink_steps`, `protocol.growth_steps`, `protocol.max_steps`) are scaled to keep
//! their simulated duration; `dissolution.max_stages` is raised in proportion to the number of
//! stages a finer setting needs. When the scene sizes its stages by mass
//! (`dissolution.stage_mass_loss`), α only sets the stage size, so the α rows scale
//! `stage_mass_loss` in proportion.
//!
//! Each run is an independent `psdem run … --no-record --threads 1` process (`jobs` at a time),
//! so a larger study can go through a cluster scheduler: `DIR/commands.txt` lists every command,
//! and with [`ConvergeOptions::reuse`] finished runs are read instead of rerun. Runs that share a
//! compacted-packing checkpoint (the α rows and the reference) wait for its first writer.
//!
//! **Errors.** On a common grid of [`Ladder::grid_points`] mass losses from 0 to the smallest
//! final ΔM/M0 over all runs, each run's K0, porosity and settlement are interpolated linearly in
//! ΔM/M0 (rows with a NaN value are skipped for that quantity); the error is the difference from
//! the reference's curve, its RMS and maximum magnitude taken over the grid points where both are
//! defined. The band-angle error is |angle − reference angle| of the final band when both runs
//! detect one, and NaN otherwise. The **seed scatter** is, for each error, the RMS over the
//! `seed+k` rows of their error against the reference: the typical difference between two
//! realisations of the packing, against which a setting's error can be judged.
//!
//! **Cost.** `wall_time_s` and `particle_steps` are those of the dissolution phase (from the
//! stage-0 row of the metrics to the last), the part the settings control and the same whether or
//! not formation and compaction came from the checkpoint cache; `particle_steps` = steps × grains
//! at stage 0. The whole run's figures are in `wall_time_total_s` and `particle_steps_total`.
//!
//! **Outputs** in DIR: `converge.csv` (one row per setting plus `seed_scatter`; undefined values
//! are written `nan`), `work_precision.svg` (error against wall time, log–log), `converge.rrd`
//! (the same plot as `Points2D` of log10 values, and the table as a `TextDocument`), and per
//! setting `<setting>.metrics.csv`, `.summary.json`, `.log` (the run's output) and `.cmd` (its
//! arguments).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};

use crate::physics::ContactLaw;
use crate::protocol::checkpoint_path;
use crate::scene::{Scene, default_fraction};

/// The ladder of accuracy settings, as factors of the scene's own values.
#[derive(Clone, Debug, PartialEq)]
pub struct Ladder {
    /// The reference's α as a factor of the scene's α.
    pub reference_alpha: f64,
    /// The reference's tolerance as a factor of the scene's.
    pub reference_tolerance: f64,
    /// The reference's time-step fraction as a factor of the scene's.
    pub reference_fraction: f64,
    /// α rows, as factors of the scene's α (tolerance and time step at the reference).
    pub alpha: Vec<f64>,
    /// Tolerance rows, as factors of the scene's tolerance (α and time step at the reference).
    pub tolerance: Vec<f64>,
    /// Time-step rows, as factors of the scene's fraction (α and tolerance at the reference).
    pub fraction: Vec<f64>,
    /// Extra seeds at the reference setting (`seed+1` … `seed+N`), for the seed scatter.
    pub seeds: u64,
    /// Largest time-step fraction tried with linear contacts.
    pub fraction_cap_linear: f64,
    /// Largest time-step fraction tried with Hertz–Mindlin contacts.
    pub fraction_cap_hertz: f64,
    /// Scale `protocol.inertial_limit` together with `protocol.tolerance`.
    pub scale_inertial_limit: bool,
    /// Scale the step counts (`shrink_steps`, `growth_steps`, `max_steps`) with the time step so
    /// that their simulated duration stays the scene's.
    pub keep_physical_time: bool,
    /// Points of the common mass-loss grid.
    pub grid_points: usize,
}

impl Default for Ladder {
    fn default() -> Self {
        Self {
            reference_alpha: 0.25,
            reference_tolerance: 0.5,
            reference_fraction: 0.5,
            alpha: vec![0.5, 1.0, 2.0],
            tolerance: vec![1.0, 3.0, 10.0],
            fraction: vec![1.0, 1.6],
            seeds: 2,
            fraction_cap_linear: 0.5,
            fraction_cap_hertz: 0.35,
            scale_inertial_limit: true,
            keep_physical_time: true,
            grid_points: 40,
        }
    }
}

impl Ladder {
    /// The short ladder for tests and CI: the reference, `alpha_x1`, `tol_x3`, `dt_x1` and
    /// `seed+1` (this ladder's reference and other choices kept).
    #[must_use]
    pub fn quick(&self) -> Self {
        Self {
            alpha: vec![1.0],
            tolerance: vec![3.0],
            fraction: vec![1.0],
            seeds: 1,
            ..self.clone()
        }
    }

    fn validate(&self) -> Result<()> {
        let factors = [
            self.reference_alpha,
            self.reference_tolerance,
            self.reference_fraction,
        ];
        let all = factors
            .iter()
            .chain(&self.alpha)
            .chain(&self.tolerance)
            .chain(&self.fraction);
        for &f in all.chain([self.fraction_cap_linear, self.fraction_cap_hertz].iter()) {
            ensure!(
                f.is_finite() && f > 0.0,
                "every ladder factor must be a positive number, got {f}"
            );
        }
        ensure!(
            self.grid_points >= 2,
            "the mass-loss grid needs at least 2 points, got {}",
            self.grid_points
        );
        Ok(())
    }
}

/// Options of a convergence study.
#[derive(Clone, Debug, Default)]
pub struct ConvergeOptions {
    /// Output folder (created if needed).
    pub out: PathBuf,
    /// The user's `--set key=value` overrides, applied to the scene before the ladder.
    pub sets: Vec<String>,
    /// Runs at a time (0 = the available cores).
    pub jobs: usize,
    /// Use [`Ladder::quick`] of `ladder`.
    pub quick: bool,
    /// The ladder.
    pub ladder: Ladder,
    /// Read a setting's finished outputs in DIR instead of rerunning it, when they were made
    /// with the same arguments (its `.cmd` file) and the run was not interrupted.
    pub reuse: bool,
    /// The psdem executable for the runs (default: this executable).
    pub exe: Option<PathBuf>,
    /// No progress lines on stderr.
    pub quiet: bool,
}

/// Which factor a row varies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Factor {
    /// The reference itself.
    Reference,
    /// The dissolution rate α (the stage size).
    Alpha,
    /// The equilibrium tolerance.
    Tolerance,
    /// The time-step fraction.
    TimeStep,
    /// Another seed at the reference setting.
    Seed,
}

impl Factor {
    /// Lower-case name (the CSV's `factor` column).
    pub fn label(self) -> &'static str {
        match self {
            Factor::Reference => "reference",
            Factor::Alpha => "alpha",
            Factor::Tolerance => "tolerance",
            Factor::TimeStep => "time_step",
            Factor::Seed => "seed",
        }
    }
}

/// One rung of the ladder: the values it runs at and the `--set` overrides that give them.
#[derive(Clone, Debug, PartialEq)]
pub struct Setting {
    /// Row name (`reference`, `alpha_x2`, `seed+1`, …); also the stem of its files.
    pub name: String,
    /// The factor it varies.
    pub factor: Factor,
    /// Dissolution rate constant α.
    pub alpha: f64,
    /// Unbalanced-force ratio limit.
    pub tolerance: f64,
    /// Inertial-number limit.
    pub inertial_limit: f64,
    /// Time-step fraction (or the fixed step in seconds when the scene fixes `time.dt`).
    pub time_step: f64,
    /// Seed.
    pub seed: u64,
    /// The run's `key=value` overrides (applied after the user's).
    pub sets: Vec<String>,
}

/// The scene values the ladder is built on (after the user's overrides).
#[derive(Clone, Debug, PartialEq)]
pub struct Base {
    /// α.
    pub alpha: f64,
    /// `protocol.tolerance`.
    pub tolerance: f64,
    /// `protocol.inertial_limit`.
    pub inertial_limit: f64,
    /// `time.fraction` (or its default by contact law), or `time.dt` when `fixed_dt`.
    pub time_step: f64,
    /// The scene fixes the step (`time.dt`), so the ladder scales that instead of the fraction.
    pub fixed_dt: bool,
    /// Hertz–Mindlin contacts (a lower fraction cap).
    pub hertz: bool,
    /// Seed.
    pub seed: u64,
    /// `dissolution.max_stages`.
    pub max_stages: u64,
    /// `dissolution.shrink_steps`.
    pub shrink_steps: u64,
    /// `protocol.growth_steps`.
    pub growth_steps: u64,
    /// `protocol.max_steps`.
    pub max_steps: u64,
    /// `dissolution.stage_mass_loss`: stages sized by mass, which the α rows then scale.
    pub stage_mass_loss: Option<f64>,
}

impl Base {
    /// Read the values from a validated scene; the study needs the paper protocol and α > 0.
    pub fn of(scene: &Scene) -> Result<Self> {
        let Some(p) = scene.paper() else {
            bail!(
                "{}: a convergence study needs the paper protocol (protocol.kind = \"paper\"), not a free run",
                scene.origin
            )
        };
        let f = &scene.file;
        let alpha = f.dissolution.alpha;
        ensure!(
            alpha > 0.0,
            "{}: dissolution.alpha is {alpha}: a convergence study needs dissolution (α > 0)",
            scene.origin
        );
        let (time_step, fixed_dt) = match f.time.dt {
            Some(dt) => (dt, true),
            None => (
                f.time
                    .fraction
                    .unwrap_or_else(|| default_fraction(&f.material.law)),
                false,
            ),
        };
        Ok(Self {
            alpha,
            tolerance: p.tolerance,
            inertial_limit: p.inertial_limit,
            time_step,
            fixed_dt,
            hertz: matches!(f.material.law, ContactLaw::HertzMindlin { .. }),
            seed: f.seed,
            max_stages: f.dissolution.max_stages,
            shrink_steps: f.dissolution.shrink_steps,
            growth_steps: p.growth_steps,
            max_steps: p.max_steps,
            stage_mass_loss: f.dissolution.stage_mass_loss,
        })
    }
}

fn scale_steps(n: u64, ratio: f64) -> u64 {
    ((n as f64 * ratio).round() as u64).max(1)
}

/// The rungs of `ladder` on `base`, in report order (reference, α, tolerance, time step,
/// seeds), and notes on capped or dropped rungs. Pure.
pub fn plan_ladder(base: &Base, ladder: &Ladder) -> Result<(Vec<Setting>, Vec<String>)> {
    ladder.validate()?;
    let cap = if base.fixed_dt {
        f64::INFINITY
    } else if base.hertz {
        ladder.fraction_cap_hertz
    } else {
        ladder.fraction_cap_linear
    };
    let inertial = |f: f64| {
        if ladder.scale_inertial_limit {
            base.inertial_limit * f
        } else {
            base.inertial_limit
        }
    };
    let r_alpha = base.alpha * ladder.reference_alpha;
    let r_tol = base.tolerance * ladder.reference_tolerance;
    let r_inertial = inertial(ladder.reference_tolerance);
    let r_ts = (base.time_step * ladder.reference_fraction).min(cap);
    let make = |name: String,
                factor,
                alpha: f64,
                tolerance: f64,
                inertial_limit: f64,
                time_step: f64,
                seed: u64| {
        let dt_ratio = base.time_step / time_step;
        let stage_ratio = base.alpha / alpha
            * if ladder.keep_physical_time {
                1.0
            } else {
                dt_ratio
            };
        let step_key = if base.fixed_dt {
            "time.dt"
        } else {
            "time.fraction"
        };
        let mut sets = vec![
            format!("dissolution.alpha={alpha:?}"),
            format!("protocol.tolerance={tolerance:?}"),
            format!("protocol.inertial_limit={inertial_limit:?}"),
            format!("{step_key}={time_step:?}"),
            format!("seed={seed}"),
            format!(
                "dissolution.max_stages={}",
                base.max_stages
                    .max(scale_steps(base.max_stages, stage_ratio))
            ),
        ];
        if let Some(m) = base.stage_mass_loss {
            // Stages sized by mass: α only sets the stage size, through this key.
            sets.push(format!(
                "dissolution.stage_mass_loss={:?}",
                m * alpha / base.alpha
            ));
        }
        if ladder.keep_physical_time {
            sets.push(format!(
                "dissolution.shrink_steps={}",
                scale_steps(base.shrink_steps, dt_ratio)
            ));
            sets.push(format!(
                "protocol.growth_steps={}",
                scale_steps(base.growth_steps, dt_ratio)
            ));
            sets.push(format!(
                "protocol.max_steps={}",
                scale_steps(base.max_steps, dt_ratio)
            ));
        }
        Setting {
            name,
            factor,
            alpha,
            tolerance,
            inertial_limit,
            time_step,
            seed,
            sets,
        }
    };
    let mut notes = Vec::new();
    let mut all = vec![make(
        "reference".into(),
        Factor::Reference,
        r_alpha,
        r_tol,
        r_inertial,
        r_ts,
        base.seed,
    )];
    for &f in &ladder.alpha {
        all.push(make(
            format!("alpha_x{f}"),
            Factor::Alpha,
            base.alpha * f,
            r_tol,
            r_inertial,
            r_ts,
            base.seed,
        ));
    }
    for &f in &ladder.tolerance {
        all.push(make(
            format!("tol_x{f}"),
            Factor::Tolerance,
            r_alpha,
            base.tolerance * f,
            inertial(f),
            r_ts,
            base.seed,
        ));
    }
    for &f in &ladder.fraction {
        let wanted = base.time_step * f;
        if wanted > cap {
            notes.push(format!(
                "dt_x{f}: the time-step fraction {wanted:.3} is capped at {cap}"
            ));
        }
        all.push(make(
            format!("dt_x{f}"),
            Factor::TimeStep,
            r_alpha,
            r_tol,
            r_inertial,
            wanted.min(cap),
            base.seed,
        ));
    }
    for k in 1..=ladder.seeds {
        let seed = base
            .seed
            .checked_add(k)
            .context("the scene's seed is too large to add the seed rows to")?;
        all.push(make(
            format!("seed+{k}"),
            Factor::Seed,
            r_alpha,
            r_tol,
            r_inertial,
            r_ts,
            seed,
        ));
    }
    let mut settings: Vec<Setting> = Vec::new();
    for s in all {
        if let Some(same) = settings
            .iter()
            .find(|o| o.sets == s.sets || o.name == s.name)
        {
            notes.push(format!(
                "{} is dropped: it runs the same as {}",
                s.name, same.name
            ));
        } else {
            settings.push(s);
        }
    }
    Ok((settings, notes))
}

/// Where one setting's files go in DIR.
#[derive(Clone, Debug, PartialEq)]
pub struct RunFiles {
    /// The `--out` path given to the run (no recording is written).
    pub rrd: PathBuf,
    /// Its per-stage metrics.
    pub metrics: PathBuf,
    /// Its summary.
    pub summary: PathBuf,
    /// Its stdout and stderr.
    pub log: PathBuf,
    /// Its arguments (what `reuse` compares).
    pub cmd: PathBuf,
}

impl RunFiles {
    /// The files of setting `name` in `dir`.
    pub fn new(dir: &Path, name: &str) -> Self {
        let f = |ext: &str| dir.join(format!("{name}.{ext}"));
        Self {
            rrd: f("rrd"),
            metrics: f("metrics.csv"),
            summary: f("summary.json"),
            log: f("log"),
            cmd: f("cmd"),
        }
    }
}

/// One run of a study.
#[derive(Clone, Debug)]
pub struct PlannedRun {
    /// Its setting.
    pub setting: Setting,
    /// Arguments of the psdem executable.
    pub args: Vec<String>,
    /// Its files.
    pub files: RunFiles,
    /// The compacted-packing checkpoint it reads or writes.
    pub checkpoint: Option<PathBuf>,
    /// Its finished outputs are read instead of running it.
    pub reuse: bool,
}

/// A study's runs, ready to start (or to hand to a cluster scheduler: `DIR/commands.txt`).
#[derive(Clone, Debug)]
pub struct Plan {
    /// Scene name.
    pub scene: String,
    /// The executable the runs use.
    pub exe: PathBuf,
    /// The runs, in report order.
    pub runs: Vec<PlannedRun>,
    /// Notes on the ladder (capped or dropped rungs).
    pub notes: Vec<String>,
    /// Points of the common mass-loss grid.
    pub grid_points: usize,
}

fn shell_quote(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-./=+:,@%".contains(c));
    if plain {
        s.to_owned()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

fn command_line(args: &[String]) -> String {
    args.iter()
        .map(|a| shell_quote(a))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Plan a study: validate every setting's scene, write `DIR/commands.txt` (one shell command
/// per run) and each setting's `.cmd`, and decide which runs `reuse` can skip.
pub fn plan(scene_path: &Path, opts: &ConvergeOptions) -> Result<Plan> {
    let scene = Scene::load(scene_path, &opts.sets)
        .with_context(|| format!("cannot load the scene {}", scene_path.display()))?;
    let base = Base::of(&scene)?;
    let ladder = if opts.quick {
        opts.ladder.quick()
    } else {
        opts.ladder.clone()
    };
    let (settings, notes) = plan_ladder(&base, &ladder)?;
    let dir = &opts.out;
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create the output folder {}", dir.display()))?;
    let dir =
        std::path::absolute(dir).with_context(|| format!("cannot resolve {}", dir.display()))?;
    let scene_abs = std::path::absolute(scene_path)
        .with_context(|| format!("cannot resolve {}", scene_path.display()))?;
    let exe = match &opts.exe {
        Some(p) => p.clone(),
        None => std::env::current_exe()
            .context("cannot find the psdem executable to start the runs with")?,
    };
    let mut runs = Vec::new();
    let mut commands = format!(
        "# psdem converge {}: one run per line, each independent\n",
        scene_abs.display()
    );
    for setting in settings {
        let files = RunFiles::new(&dir, &setting.name);
        let mut args: Vec<String> = [
            "run",
            &scene_abs.display().to_string(),
            "--out",
            &files.rrd.display().to_string(),
        ]
        .into_iter()
        .map(str::to_owned)
        .collect();
        args.extend(["--no-record", "--quiet", "--threads", "1"].map(str::to_owned));
        let all_sets: Vec<String> = opts.sets.iter().chain(&setting.sets).cloned().collect();
        for s in &all_sets {
            args.push("--set".into());
            args.push(s.clone());
        }
        let run_scene = Scene::load(&scene_abs, &all_sets)
            .with_context(|| format!("setting `{}` does not make a valid scene", setting.name))?;
        let checkpoint = run_scene
            .paper()
            .is_some()
            .then(|| checkpoint_path(&run_scene));
        let cmd = format!("{}\n", command_line(&args));
        let reuse = opts.reuse && reusable(&files, &cmd);
        if std::fs::read_to_string(&files.cmd).ok().as_deref() != Some(cmd.as_str()) {
            std::fs::write(&files.cmd, &cmd)
                .with_context(|| format!("cannot write {}", files.cmd.display()))?;
        }
        commands.push_str(&format!(
            "{} {}",
            shell_quote(&exe.display().to_string()),
            cmd
        ));
        runs.push(PlannedRun {
            setting,
            args,
            files,
            checkpoint,
            reuse,
        });
    }
    let list = dir.join("commands.txt");
    std::fs::write(&list, commands).with_context(|| format!("cannot write {}", list.display()))?;
    Ok(Plan {
        scene: scene.name,
        exe,
        runs,
        notes,
        grid_points: ladder.grid_points,
    })
}

fn modified(p: &Path) -> Option<std::time::SystemTime> {
    std::fs::metadata(p).and_then(|m| m.modified()).ok()
}

/// Finished outputs made with arguments `cmd`: the same `.cmd`, a summary no older than it,
/// not interrupted, and a metrics file.
fn reusable(files: &RunFiles, cmd: &str) -> bool {
    if std::fs::read_to_string(&files.cmd).ok().as_deref() != Some(cmd) || !files.metrics.exists() {
        return false;
    }
    match (modified(&files.cmd), modified(&files.summary)) {
        (Some(c), Some(s)) if s >= c => {}
        _ => return false,
    }
    let Ok(text) = std::fs::read_to_string(&files.summary) else {
        return false;
    };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return false;
    };
    v.get("interrupted").and_then(serde_json::Value::as_bool) == Some(false)
}

/// Run a study and write its outputs (see the module docs); a failing run is an error naming
/// its setting with the tail of its output, and the finished runs' files stay in DIR.
pub fn converge(scene_path: &Path, opts: &ConvergeOptions) -> Result<ConvergeReport> {
    let plan = plan(scene_path, opts)?;
    let jobs = if opts.jobs > 0 {
        opts.jobs
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    };
    run_all(&plan, jobs, opts.quiet)?;
    let mut settings = Vec::new();
    let mut runs = Vec::new();
    for r in &plan.runs {
        let read = |p: &Path| {
            std::fs::read_to_string(p).with_context(|| {
                format!("setting `{}`: cannot read {}", r.setting.name, p.display())
            })
        };
        let mut data =
            parse_run(&read(&r.files.metrics)?, &read(&r.files.summary)?).with_context(|| {
                format!(
                    "setting `{}`: cannot use its outputs {}",
                    r.setting.name,
                    r.files.metrics.display()
                )
            })?;
        data.reused = r.reuse;
        settings.push(r.setting.clone());
        runs.push(data);
    }
    let mut report = analyse(&plan.scene, settings, runs, plan.grid_points)?;
    report.dir = std::path::absolute(&opts.out).unwrap_or_else(|_| opts.out.clone());
    let mut notes = plan.notes.clone();
    notes.append(&mut report.notes);
    report.notes = notes;
    let reused = plan.runs.iter().filter(|r| r.reuse).count();
    if reused > 0 {
        report.notes.push(format!(
            "{reused} run(s) read from earlier outputs in {}",
            report.dir.display()
        ));
    }
    write_outputs(&report)?;
    Ok(report)
}

fn log_tail(path: &Path, lines: usize) -> String {
    match std::fs::read_to_string(path) {
        Ok(t) => {
            let v: Vec<&str> = t.lines().filter(|l| !l.trim().is_empty()).collect();
            if v.is_empty() {
                "    (no output)".into()
            } else {
                v[v.len().saturating_sub(lines)..]
                    .iter()
                    .map(|l| format!("    {l}"))
                    .collect::<Vec<_>>()
                    .join("\n")
            }
        }
        Err(e) => format!("    (cannot read {}: {e})", path.display()),
    }
}

fn spawn(exe: &Path, run: &PlannedRun) -> Result<Child> {
    let name = &run.setting.name;
    let log = std::fs::File::create(&run.files.log)
        .with_context(|| format!("setting `{name}`: cannot write {}", run.files.log.display()))?;
    let err = log
        .try_clone()
        .with_context(|| format!("setting `{name}`: cannot share {}", run.files.log.display()))?;
    Command::new(exe)
        .args(&run.args)
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err)
        .spawn()
        .with_context(|| format!("setting `{name}`: cannot start {}", exe.display()))
}

/// Order in which runs start: the reference and the seeds first (the longest runs).
fn schedule_order(runs: &[PlannedRun]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..runs.len()).collect();
    order.sort_by_key(|&i| match runs[i].setting.factor {
        Factor::Reference => 0,
        Factor::Seed => 1,
        _ => 2,
    });
    order
}

/// Run the plan's runs that are not reused, `jobs` at a time. A run that shares a checkpoint
/// with one started earlier waits until that checkpoint exists or that run has ended.
fn run_all(plan: &Plan, jobs: usize, quiet: bool) -> Result<()> {
    let runs = &plan.runs;
    let mut pending: Vec<usize> = schedule_order(runs)
        .into_iter()
        .filter(|&i| !runs[i].reuse)
        .collect();
    let total = pending.len();
    let jobs = jobs.clamp(1, total.max(1));
    let mut ended: Vec<bool> = runs.iter().map(|r| r.reuse).collect();
    let mut first_writer: HashMap<&Path, usize> = HashMap::new();
    let mut leader: Vec<Option<usize>> = vec![None; runs.len()];
    for &i in &pending {
        if let Some(c) = runs[i].checkpoint.as_deref() {
            let l = *first_writer.entry(c).or_insert(i);
            leader[i] = (l != i).then_some(l);
        }
    }
    let ready = |i: usize, ended: &[bool]| match leader[i] {
        None => true,
        Some(l) => ended[l] || runs[i].checkpoint.as_deref().is_some_and(Path::exists),
    };
    if !quiet {
        eprintln!(
            "converge: {total} run(s) of {} ({} reused), {jobs} at a time; output of each in {}/<setting>.log",
            runs.len(),
            runs.len() - total,
            runs.first()
                .and_then(|r| r.files.log.parent())
                .map_or_else(String::new, |d| d.display().to_string())
        );
    }
    let mut running: Vec<(usize, Child, Instant)> = Vec::new();
    let mut failures: Vec<String> = Vec::new();
    let mut skipped: Vec<String> = Vec::new();
    let mut done = 0;
    let mut told_waiting = false;
    loop {
        let mut k = 0;
        while k < running.len() {
            let status = running[k].1.try_wait();
            if let Ok(None) = status {
                k += 1;
                continue;
            }
            let (i, mut child, t0) = running.swap_remove(k);
            let name = &runs[i].setting.name;
            ended[i] = true;
            done += 1;
            let secs = t0.elapsed().as_secs_f64();
            match status {
                Ok(Some(s)) if s.success() => {
                    if !quiet {
                        eprintln!("converge: [{done}/{total}] {name} finished in {secs:.1} s");
                    }
                }
                Ok(Some(s)) => failures.push(format!(
                    "setting `{name}` failed ({s}) after {secs:.1} s; the end of {}:\n{}\n  command: {} {}",
                    runs[i].files.log.display(),
                    log_tail(&runs[i].files.log, 15),
                    shell_quote(&plan.exe.display().to_string()),
                    command_line(&runs[i].args)
                )),
                Err(e) => {
                    // Best effort: the process is lost to us either way.
                    let _ = child.kill();
                    let _ = child.wait();
                    failures.push(format!("setting `{name}`: cannot wait for its process: {e}"));
                }
                Ok(None) => {}
            }
        }
        if !failures.is_empty() {
            skipped.extend(pending.drain(..).map(|i| runs[i].setting.name.clone()));
        }
        while running.len() < jobs && !pending.is_empty() && failures.is_empty() {
            let pick = pending
                .iter()
                .position(|&i| ready(i, &ended))
                .or(running.is_empty().then_some(0));
            let Some(p) = pick else { break };
            let i = pending.remove(p);
            match spawn(&plan.exe, &runs[i]) {
                Ok(child) => running.push((i, child, Instant::now())),
                Err(e) => {
                    ended[i] = true;
                    failures.push(format!("{e:#}"));
                }
            }
        }
        if running.is_empty() && pending.is_empty() {
            break;
        }
        if !failures.is_empty() && !quiet && !running.is_empty() && !told_waiting {
            told_waiting = true;
            eprintln!(
                "converge: a run failed; waiting for the {} running one(s) to finish",
                running.len()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    if failures.is_empty() {
        return Ok(());
    }
    let dir = runs
        .first()
        .and_then(|r| r.files.log.parent())
        .map_or_else(String::new, |d| d.display().to_string());
    let not_started = if skipped.is_empty() {
        String::new()
    } else {
        format!("\nnot started: {}", skipped.join(", "))
    };
    bail!(
        "{} of {} run(s) failed; the finished runs' files stay in {dir} (reuse skips them next time):\n{}{not_started}",
        failures.len(),
        total,
        failures.join("\n")
    )
}

/// One run's curves and cost, read from its metrics and summary.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunData {
    /// ΔM/M0 of each stage (file order).
    pub mass_loss: Vec<f64>,
    /// K0 of each stage.
    pub k0: Vec<f64>,
    /// Porosity of each stage.
    pub porosity: Vec<f64>,
    /// Settlement Δh/h0 of each stage.
    pub settlement: Vec<f64>,
    /// Wall time of the dissolution phase (s).
    pub wall_time_s: f64,
    /// Wall time of the whole run (s).
    pub wall_time_total_s: f64,
    /// Steps of the dissolution phase × grains at stage 0.
    pub particle_steps: u64,
    /// Steps of the whole run × grains at stage 0.
    pub particle_steps_total: u64,
    /// Final band angle (deg; NaN when none).
    pub band_angle_deg: f64,
    /// Stages whose equilibration hit the step cap.
    pub capped_stages: u64,
    /// Read from an earlier study's outputs.
    pub reused: bool,
}

impl RunData {
    /// Largest mass loss reached.
    pub fn mass_loss_final(&self) -> f64 {
        self.mass_loss
            .iter()
            .copied()
            .filter(|m| m.is_finite())
            .fold(f64::NAN, f64::max)
    }
}

fn num_field(s: &str) -> f64 {
    s.trim().parse().unwrap_or(f64::NAN)
}

/// Parse a run's `metrics.csv` (columns found by header name) and `summary.json`.
pub fn parse_run(metrics_csv: &str, summary_json: &str) -> Result<RunData> {
    let mut lines = metrics_csv.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<&str> = lines
        .next()
        .context("the metrics file is empty")?
        .split(',')
        .map(str::trim)
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("the metrics file has no `{name}` column"))
    };
    let cols = [
        col("mass_loss")?,
        col("k0")?,
        col("porosity")?,
        col("settlement")?,
        col("wall_time_s")?,
        col("steps")?,
        col("grains")?,
    ];
    let mut rows: Vec<[f64; 7]> = Vec::new();
    for (n, line) in lines.enumerate() {
        let fields: Vec<&str> = line.split(',').collect();
        ensure!(
            fields.len() >= header.len(),
            "metrics line {} has {} fields, the header {}",
            n + 2,
            fields.len(),
            header.len()
        );
        rows.push(cols.map(|c| num_field(fields[c])));
    }
    ensure!(
        !rows.is_empty(),
        "the metrics file has no stages (did the run reach dissolution?)"
    );
    let (first, last) = (rows[0], rows[rows.len() - 1]);
    let grains = if first[6].is_finite() { first[6] } else { 0.0 };
    let steps = |v: f64| if v.is_finite() && v > 0.0 { v } else { 0.0 };
    let summary: serde_json::Value =
        serde_json::from_str(summary_json).context("the summary is not valid JSON")?;
    if summary
        .get("interrupted")
        .and_then(serde_json::Value::as_bool)
        == Some(true)
    {
        bail!("the run was interrupted before it finished");
    }
    let get = |k: &str| summary.get(k).and_then(serde_json::Value::as_f64);
    let band = &summary["shear_band"];
    let band_angle_deg = if band["detected"].as_bool() == Some(true) {
        band["angle_deg"].as_f64().unwrap_or(f64::NAN)
    } else {
        f64::NAN
    };
    let total_steps = get("steps").unwrap_or(last[5]);
    Ok(RunData {
        mass_loss: rows.iter().map(|r| r[0]).collect(),
        k0: rows.iter().map(|r| r[1]).collect(),
        porosity: rows.iter().map(|r| r[2]).collect(),
        settlement: rows.iter().map(|r| r[3]).collect(),
        wall_time_s: last[4] - first[4],
        wall_time_total_s: get("wall_time_s").unwrap_or(last[4]),
        particle_steps: ((steps(last[5]) - steps(first[5])).max(0.0) * grains).round() as u64,
        particle_steps_total: (steps(total_steps) * grains).round() as u64,
        band_angle_deg,
        capped_stages: get("capped_stages").unwrap_or(0.0) as u64,
        reused: false,
    })
}

/// The points `(x, y)` with both finite, sorted by `x` (stable, so equal `x` keep file order).
pub fn clean_curve(xs: &[f64], ys: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mut pts: Vec<(f64, f64)> = xs
        .iter()
        .zip(ys)
        .map(|(&x, &y)| (x, y))
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    pts.into_iter().unzip()
}

/// Linear interpolation of the sorted curve `(xs, ys)` at `q`; NaN outside `[xs[0], xs[last]]`
/// or for an empty curve. Where several points share `x = q`, the first is taken.
pub fn interpolate(xs: &[f64], ys: &[f64], q: f64) -> f64 {
    let n = xs.len().min(ys.len());
    if n == 0 || !(xs[0]..=xs[n - 1]).contains(&q) {
        return f64::NAN;
    }
    let i = xs[..n].partition_point(|&x| x < q);
    if xs[i] == q || i == 0 {
        return ys[i];
    }
    let t = (q - xs[i - 1]) / (xs[i] - xs[i - 1]);
    ys[i - 1] + t * (ys[i] - ys[i - 1])
}

/// `points` mass losses evenly spaced from 0 to `end`, both included.
pub fn mass_loss_grid(points: usize, end: f64) -> Vec<f64> {
    let n = points.max(2);
    (0..n)
        .map(|i| {
            if i + 1 == n {
                end
            } else {
                end * (i as f64 / (n - 1) as f64)
            }
        })
        .collect()
}

/// A run's quantity `ys` (against `xs` = its mass loss) on `grid`.
pub fn on_grid(xs: &[f64], ys: &[f64], grid: &[f64]) -> Vec<f64> {
    let (x, y) = clean_curve(xs, ys);
    grid.iter().map(|&q| interpolate(&x, &y, q)).collect()
}

/// Differences within this fraction of the values are rounding (interpolating one curve on
/// another's stages), not error.
pub const ROUNDING: f64 = 1e-9;

/// RMS and largest magnitude of `run − reference` over the points where both are finite
/// (NaN, NaN when there are none); differences within [`ROUNDING`] count as 0.
pub fn curve_errors(run: &[f64], reference: &[f64]) -> (f64, f64) {
    let diff = |a: f64, b: f64| {
        if (a - b).abs() <= ROUNDING * a.abs().max(b.abs()) {
            0.0
        } else {
            a - b
        }
    };
    let d: Vec<f64> = run
        .iter()
        .zip(reference)
        .map(|(&a, &b)| diff(a, b))
        .filter(|d| d.is_finite())
        .collect();
    if d.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    (rms, d.iter().fold(0.0, |m: f64, x| m.max(x.abs())))
}

/// |angle − reference| when both runs found a band, else NaN.
pub fn band_error(angle_deg: f64, reference_deg: f64) -> f64 {
    (angle_deg - reference_deg).abs()
}

/// The errors of one row (or the seed scatter).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorSet {
    /// RMS error of K0(ΔM/M0).
    pub k0_rms: f64,
    /// Largest error of K0(ΔM/M0).
    pub k0_max: f64,
    /// RMS error of porosity(ΔM/M0).
    pub porosity_rms: f64,
    /// Largest error of porosity(ΔM/M0).
    pub porosity_max: f64,
    /// RMS error of settlement(ΔM/M0).
    pub settlement_rms: f64,
    /// Largest error of settlement(ΔM/M0).
    pub settlement_max: f64,
    /// Error of the final band angle (deg).
    pub band_angle_deg: f64,
}

impl ErrorSet {
    fn fields(&self) -> [f64; 7] {
        [
            self.k0_rms,
            self.k0_max,
            self.porosity_rms,
            self.porosity_max,
            self.settlement_rms,
            self.settlement_max,
            self.band_angle_deg,
        ]
    }

    fn from_fields(f: [f64; 7]) -> Self {
        let [
            k0_rms,
            k0_max,
            porosity_rms,
            porosity_max,
            settlement_rms,
            settlement_max,
            band_angle_deg,
        ] = f;
        Self {
            k0_rms,
            k0_max,
            porosity_rms,
            porosity_max,
            settlement_rms,
            settlement_max,
            band_angle_deg,
        }
    }

    /// Errors of `run` against `reference` on `grid`.
    pub fn between(run: &RunData, reference: &RunData, grid: &[f64]) -> Self {
        let err = |r: &[f64], f: &[f64]| {
            curve_errors(
                &on_grid(&run.mass_loss, r, grid),
                &on_grid(&reference.mass_loss, f, grid),
            )
        };
        let (k0_rms, k0_max) = err(&run.k0, &reference.k0);
        let (porosity_rms, porosity_max) = err(&run.porosity, &reference.porosity);
        let (settlement_rms, settlement_max) = err(&run.settlement, &reference.settlement);
        let band_angle_deg = band_error(run.band_angle_deg, reference.band_angle_deg);
        Self {
            k0_rms,
            k0_max,
            porosity_rms,
            porosity_max,
            settlement_rms,
            settlement_max,
            band_angle_deg,
        }
    }
}

/// The seed scatter: each error's RMS over the seed rows where it is finite (NaN if nowhere).
pub fn seed_scatter(seed_errors: &[ErrorSet]) -> ErrorSet {
    let mut out = [f64::NAN; 7];
    for (k, o) in out.iter_mut().enumerate() {
        let v: Vec<f64> = seed_errors
            .iter()
            .map(|e| e.fields()[k])
            .filter(|x| x.is_finite())
            .collect();
        if !v.is_empty() {
            *o = (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        }
    }
    ErrorSet::from_fields(out)
}

/// Whether `err` is within `scatter` for the RMS errors of K0, porosity and settlement, judged
/// on those whose scatter is finite; `None` when none is.
pub fn below_scatter(err: &ErrorSet, scatter: &ErrorSet) -> Option<bool> {
    let pairs = [
        (err.k0_rms, scatter.k0_rms),
        (err.porosity_rms, scatter.porosity_rms),
        (err.settlement_rms, scatter.settlement_rms),
    ];
    let judged: Vec<&(f64, f64)> = pairs.iter().filter(|(_, s)| s.is_finite()).collect();
    if judged.is_empty() {
        return None;
    }
    Some(judged.iter().all(|(e, s)| e.is_finite() && e <= s))
}

/// One row of the study.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvergeRow {
    /// The setting it ran at.
    pub setting: Setting,
    /// Its run.
    pub run: RunData,
    /// Its errors against the reference.
    pub err: ErrorSet,
    /// Within the seed scatter (see [`below_scatter`]); `None` for seed rows or without seeds.
    pub below_scatter: Option<bool>,
}

/// The outcome of a study.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvergeReport {
    /// Scene name.
    pub scene: String,
    /// Output folder.
    pub dir: PathBuf,
    /// End of the common mass-loss grid (the smallest final ΔM/M0).
    pub grid_end: f64,
    /// Points of the grid.
    pub grid_points: usize,
    /// The rows in ladder order, the reference first.
    pub rows: Vec<ConvergeRow>,
    /// The seed scatter.
    pub scatter: ErrorSet,
    /// Index in `rows` of the cheapest non-seed row within the seed scatter.
    pub cheapest: Option<usize>,
    /// Notes (capped rungs, capped stages, reused runs).
    pub notes: Vec<String>,
}

impl ConvergeReport {
    /// The cheapest row within the seed scatter.
    pub fn cheapest_row(&self) -> Option<&ConvergeRow> {
        self.cheapest.and_then(|i| self.rows.get(i))
    }
}

/// The lowest-wall-time non-seed row within the seed scatter.
pub fn cheapest(rows: &[ConvergeRow]) -> Option<usize> {
    rows.iter()
        .enumerate()
        .filter(|(_, r)| {
            r.setting.factor != Factor::Seed
                && r.below_scatter == Some(true)
                && r.run.wall_time_s.is_finite()
        })
        .min_by(|a, b| a.1.run.wall_time_s.total_cmp(&b.1.run.wall_time_s))
        .map(|(i, _)| i)
}

/// Errors, seed scatter and the cheapest choice from the runs (`settings[i]` ran as `runs[i]`;
/// the first [`Factor::Reference`] is the reference). Pure.
pub fn analyse(
    scene: &str,
    settings: Vec<Setting>,
    runs: Vec<RunData>,
    grid_points: usize,
) -> Result<ConvergeReport> {
    ensure!(
        settings.len() == runs.len(),
        "{} settings but {} runs",
        settings.len(),
        runs.len()
    );
    let r = settings
        .iter()
        .position(|s| s.factor == Factor::Reference)
        .context("the study has no reference run")?;
    let mut grid_end = f64::INFINITY;
    for (s, run) in settings.iter().zip(&runs) {
        let m = run.mass_loss_final();
        ensure!(
            m > 0.0,
            "setting `{}` lost no mass (final ΔM/M0 = {m}), so it has no curve to compare",
            s.name
        );
        grid_end = grid_end.min(m);
    }
    let grid = mass_loss_grid(grid_points, grid_end);
    let reference = runs[r].clone();
    let mut notes = Vec::new();
    let mut rows: Vec<ConvergeRow> = settings
        .into_iter()
        .zip(runs)
        .map(|(setting, run)| {
            if run.capped_stages > 0 {
                notes.push(format!(
                    "{}: {} stage(s) hit the equilibration step cap (protocol.max_steps) before the tolerance was met",
                    setting.name, run.capped_stages
                ));
            }
            let err = ErrorSet::between(&run, &reference, &grid);
            ConvergeRow { setting, run, err, below_scatter: None }
        })
        .collect();
    let seeds: Vec<ErrorSet> = rows
        .iter()
        .filter(|r| r.setting.factor == Factor::Seed)
        .map(|r| r.err)
        .collect();
    let scatter = seed_scatter(&seeds);
    for row in &mut rows {
        if row.setting.factor != Factor::Seed {
            row.below_scatter = below_scatter(&row.err, &scatter);
        }
    }
    if seeds.is_empty() {
        notes.push("no seed rows, so no seed scatter to judge the errors against".into());
    }
    let cheapest = cheapest(&rows);
    Ok(ConvergeReport {
        scene: scene.to_owned(),
        dir: PathBuf::new(),
        grid_end,
        grid_points: grid.len(),
        rows,
        scatter,
        cheapest,
        notes,
    })
}

fn csv_num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.6e}")
    } else {
        "nan".into()
    }
}

/// The columns of `converge.csv`, the required ones first.
pub const CSV_HEADER: &str = concat!(
    "setting,wall_time_s,particle_steps,err_k0_rms,err_k0_max,err_porosity_rms,err_settlement_rms,err_band_angle_deg,",
    "err_porosity_max,err_settlement_max,below_scatter,factor,alpha,tolerance,inertial_limit,time_step,seed,",
    "mass_loss_final,band_angle_deg,wall_time_total_s,particle_steps_total,capped_stages,reused"
);

/// `converge.csv`: one row per setting, then `seed_scatter`; undefined values are `nan`.
pub fn csv_text(r: &ConvergeReport) -> String {
    let mut out = format!("{CSV_HEADER}\n");
    let errs = |e: &ErrorSet| {
        [
            e.k0_rms,
            e.k0_max,
            e.porosity_rms,
            e.settlement_rms,
            e.band_angle_deg,
            e.porosity_max,
            e.settlement_max,
        ]
        .map(csv_num)
        .join(",")
    };
    for row in &r.rows {
        let (s, run) = (&row.setting, &row.run);
        let below = row
            .below_scatter
            .map_or("nan".to_owned(), |b| b.to_string());
        out.push_str(&format!(
            "{},{:.3},{},{},{below},{},{:e},{:e},{:e},{:e},{},{},{},{:.3},{},{},{}\n",
            s.name,
            run.wall_time_s,
            run.particle_steps,
            errs(&row.err),
            s.factor.label(),
            s.alpha,
            s.tolerance,
            s.inertial_limit,
            s.time_step,
            s.seed,
            csv_num(run.mass_loss_final()),
            csv_num(run.band_angle_deg),
            run.wall_time_total_s,
            run.particle_steps_total,
            run.capped_stages,
            run.reused
        ));
    }
    out.push_str(&format!(
        "seed_scatter,nan,nan,{},nan,seed_scatter{}\n",
        errs(&r.scatter),
        ",nan".repeat(11)
    ));
    out
}

/// The metric series of the plots: name, colour, and the RMS error they show.
const SERIES: [(&str, &str, [u8; 4]); 3] = [
    ("k0", "#1f77b4", [31, 119, 180, 255]),
    ("porosity", "#ff7f0e", [255, 127, 14, 255]),
    ("settlement", "#2ca02c", [44, 160, 44, 255]),
];

fn series_value(e: &ErrorSet, k: usize) -> f64 {
    [e.k0_rms, e.porosity_rms, e.settlement_rms][k]
}

/// A log10 axis from decade `lo` to decade `hi`, mapped onto pixels `px0` → `px1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogAxis {
    /// Lowest decade (log10).
    pub lo: f64,
    /// Highest decade (log10).
    pub hi: f64,
    /// Pixel of `lo`.
    pub px0: f64,
    /// Pixel of `hi`.
    pub px1: f64,
}

impl LogAxis {
    /// Whole decades around the positive finite `values`, with a margin so that no value sits
    /// on an edge (two decades around 1e-3–1e-2 if there are none).
    pub fn fit(values: impl IntoIterator<Item = f64>, px0: f64, px1: f64) -> Self {
        let logs: Vec<f64> = values
            .into_iter()
            .filter(|v| v.is_finite() && *v > 0.0)
            .map(f64::log10)
            .collect();
        let (lo, hi) = if logs.is_empty() {
            (-3.0, -1.0)
        } else {
            let min = logs.iter().copied().fold(f64::INFINITY, f64::min);
            let max = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            ((min - 0.05).floor(), (max + 0.05).ceil())
        };
        Self { lo, hi, px0, px1 }
    }

    /// Pixel of a positive value.
    pub fn px(&self, v: f64) -> f64 {
        self.px0 + (v.log10() - self.lo) / (self.hi - self.lo) * (self.px1 - self.px0)
    }

    /// Whether a value lies on the axis.
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite() && v > 0.0 && (self.lo - 1e-9..=self.hi + 1e-9).contains(&v.log10())
    }
}

fn decade_label(k: i32) -> String {
    if (-3..=4).contains(&k) {
        format!("{}", 10f64.powi(k))
    } else {
        format!("1e{k}")
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A titled SVG element: the title (a tooltip in browsers) on a group around it, which every
/// renderer accepts.
fn titled(element: &str, title: &str) -> String {
    format!("<g><title>{}</title>{element}</g>\n", xml_escape(title))
}

fn marker(k: usize, x: f64, y: f64, hollow: bool, colour: &str, title: &str) -> String {
    let fill = if hollow { "white" } else { colour };
    let style = format!("fill=\"{fill}\" stroke=\"{colour}\" stroke-width=\"1.5\"");
    let shape = match k {
        0 => format!("<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"4.5\" {style}/>"),
        1 => format!(
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"8\" height=\"8\" {style}/>",
            x - 4.0,
            y - 4.0
        ),
        _ => format!(
            "<polygon points=\"{:.1},{:.1} {:.1},{:.1} {:.1},{:.1}\" {style}/>",
            x,
            y - 5.0,
            x - 4.5,
            y + 4.0,
            x + 4.5,
            y + 4.0
        ),
    };
    titled(&shape, title)
}

/// The plot frame of the SVG in pixels: left, right, top, bottom.
#[derive(Clone, Copy)]
struct Frame {
    left: f64,
    right: f64,
    top: f64,
    bottom: f64,
}

/// Grid lines, ticks and decade labels of both axes, the frame and the axis titles.
fn svg_axes(s: &mut String, f: Frame, xa: LogAxis, ya: LogAxis) {
    let Frame {
        left,
        right,
        top,
        bottom,
    } = f;
    for (axis, horizontal) in [(xa, true), (ya, false)] {
        for k in axis.lo as i32..=axis.hi as i32 {
            for m in 1..10 {
                let v = f64::from(m) * 10f64.powi(k);
                if !axis.contains(v) {
                    continue;
                }
                let p = axis.px(v);
                let (stroke, len) = if m == 1 {
                    ("#cccccc", 6.0)
                } else {
                    ("#eeeeee", 3.0)
                };
                if horizontal {
                    s.push_str(&format!("<line x1=\"{p:.1}\" y1=\"{top}\" x2=\"{p:.1}\" y2=\"{bottom}\" stroke=\"{stroke}\"/>\n"));
                    s.push_str(&format!("<line x1=\"{p:.1}\" y1=\"{bottom}\" x2=\"{p:.1}\" y2=\"{:.1}\" stroke=\"black\"/>\n", bottom + len));
                    if m == 1 {
                        s.push_str(&format!(
                            "<text x=\"{p:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>\n",
                            bottom + 20.0,
                            decade_label(k)
                        ));
                    }
                } else {
                    s.push_str(&format!("<line x1=\"{left}\" y1=\"{p:.1}\" x2=\"{right}\" y2=\"{p:.1}\" stroke=\"{stroke}\"/>\n"));
                    s.push_str(&format!("<line x1=\"{:.1}\" y1=\"{p:.1}\" x2=\"{left}\" y2=\"{p:.1}\" stroke=\"black\"/>\n", left - len));
                    if m == 1 {
                        s.push_str(&format!(
                            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>\n",
                            left - 9.0,
                            p + 4.0,
                            decade_label(k)
                        ));
                    }
                }
            }
        }
    }
    s.push_str(&format!("<rect x=\"{left}\" y=\"{top}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"black\"/>\n", right - left, bottom - top));
    s.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">wall time of the dissolution phase (s)</text>\n",
        (left + right) / 2.0,
        bottom + 42.0
    ));
    s.push_str(&format!(
        "<text transform=\"translate(22 {:.1}) rotate(-90)\" text-anchor=\"middle\">RMS error against the reference</text>\n",
        (top + bottom) / 2.0
    ));
}

/// The reference's wall time (dotted), the seed scatter (dashed) and a marker per row and
/// metric, each row labelled by its setting. Returns how many markers were drawn.
fn svg_data(
    s: &mut String,
    f: Frame,
    xa: LogAxis,
    ya: LogAxis,
    r: &ConvergeReport,
    rows: &[&ConvergeRow],
) -> usize {
    let Frame {
        left,
        right,
        top,
        bottom,
    } = f;
    if let Some(rf) = rows
        .iter()
        .find(|row| row.setting.factor == Factor::Reference)
    {
        let x = xa.px(rf.run.wall_time_s);
        s.push_str(&format!("<line x1=\"{x:.1}\" y1=\"{top}\" x2=\"{x:.1}\" y2=\"{bottom}\" stroke=\"#555555\" stroke-dasharray=\"2 3\"/>\n"));
        s.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"10\" fill=\"#555555\">reference</text>\n",
            x + 3.0,
            top + 12.0
        ));
    }
    for (k, (name, colour, _)) in SERIES.iter().enumerate() {
        let sc = series_value(&r.scatter, k);
        if ya.contains(sc) {
            let y = ya.px(sc);
            let line = format!(
                "<line x1=\"{left}\" y1=\"{y:.1}\" x2=\"{right}\" y2=\"{y:.1}\" stroke=\"{colour}\" stroke-width=\"1.5\" stroke-dasharray=\"6 4\"/>"
            );
            s.push_str(&titled(&line, &format!("seed scatter of {name}: {sc:.3e}")));
        }
    }
    let mut drawn = 0;
    for row in rows
        .iter()
        .filter(|row| row.setting.factor != Factor::Reference)
    {
        let x = xa.px(row.run.wall_time_s);
        let mut label_y = f64::INFINITY;
        for (k, (name, colour, _)) in SERIES.iter().enumerate() {
            let e = series_value(&row.err, k);
            if !ya.contains(e) {
                continue;
            }
            let y = ya.px(e);
            label_y = label_y.min(y);
            let title = format!(
                "{}: {name} RMS error {e:.3e}, {:.1} s",
                row.setting.name, row.run.wall_time_s
            );
            s.push_str(&marker(
                k,
                x,
                y,
                row.setting.factor == Factor::Seed,
                colour,
                &title,
            ));
            drawn += 1;
        }
        if label_y.is_finite() {
            s.push_str(&format!(
                "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"9\" fill=\"#444444\">{}</text>\n",
                x + 6.0,
                label_y - 6.0,
                xml_escape(&row.setting.name)
            ));
        }
    }
    drawn
}

/// The legend to the right of the frame.
fn svg_legend(s: &mut String, f: Frame) {
    let lx = f.right + 20.0;
    for (k, (name, colour, _)) in SERIES.iter().enumerate() {
        let y = f.top + 10.0 + 22.0 * k as f64;
        s.push_str(&marker(k, lx + 8.0, y, false, colour, name));
        s.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{:.1}\">{name}</text>\n",
            lx + 22.0,
            y + 4.0
        ));
    }
    let y = f.top + 10.0 + 22.0 * 3.0;
    s.push_str(&format!("<line x1=\"{lx}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"black\" stroke-dasharray=\"6 4\"/>\n", lx + 16.0));
    s.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\">seed scatter</text>\n",
        lx + 22.0,
        y + 4.0
    ));
    s.push_str(&marker(0, lx + 8.0, y + 22.0, true, "black", "other seeds"));
    s.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\">other seeds</text>\n",
        lx + 22.0,
        y + 26.0
    ));
    s.push_str(&format!(
        "<text x=\"{lx}\" y=\"{:.1}\" font-size=\"10\">dotted: the reference</text>\n",
        y + 50.0
    ));
}

/// `work_precision.svg`: RMS error of K0, porosity and settlement against the dissolution
/// phase's wall time, log–log, with the seed scatter as dashed lines. The reference (error 0)
/// is the dotted vertical line; seed rows are hollow markers.
pub fn svg_text(r: &ConvergeReport) -> String {
    let (w, h) = (780.0, 480.0);
    let f = Frame {
        left: 80.0,
        right: 580.0,
        top: 50.0,
        bottom: 420.0,
    };
    let rows: Vec<&ConvergeRow> = r
        .rows
        .iter()
        .filter(|row| row.run.wall_time_s.is_finite() && row.run.wall_time_s > 0.0)
        .collect();
    let xa = LogAxis::fit(rows.iter().map(|row| row.run.wall_time_s), f.left, f.right);
    let errors = rows
        .iter()
        .filter(|row| row.setting.factor != Factor::Reference)
        .flat_map(|row| (0..3).map(|k| series_value(&row.err, k)))
        .chain((0..3).map(|k| series_value(&r.scatter, k)));
    let ya = LogAxis::fit(errors, f.bottom, f.top);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"{w}\" height=\"{h}\" fill=\"white\"/>\n"
    );
    s.push_str(&format!(
        "<text x=\"{:.1}\" y=\"28\" text-anchor=\"middle\" font-size=\"15\">Work–precision: {} (errors against the reference on ΔM/M0 ∈ [0, {:.3}])</text>\n",
        (f.left + f.right) / 2.0,
        xml_escape(&r.scene),
        r.grid_end
    ));
    svg_axes(&mut s, f, xa, ya);
    if svg_data(&mut s, f, xa, ya, r, &rows) == 0 {
        s.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" fill=\"#888888\">no positive errors to plot</text>\n",
            (f.left + f.right) / 2.0,
            (f.top + f.bottom) / 2.0
        ));
    }
    svg_legend(&mut s, f);
    s.push_str("</svg>\n");
    s
}

fn table(r: &ConvergeReport) -> (Vec<&'static str>, Vec<Vec<String>>) {
    let header = vec![
        "setting",
        "wall_s",
        "particle_steps",
        "k0_rms",
        "k0_max",
        "por_rms",
        "por_max",
        "settl_rms",
        "settl_max",
        "band_deg",
        "below_scatter",
    ];
    let e = |v: f64| {
        if v.is_finite() {
            format!("{v:.2e}")
        } else {
            "-".into()
        }
    };
    let errs = |x: &ErrorSet| {
        [
            x.k0_rms,
            x.k0_max,
            x.porosity_rms,
            x.porosity_max,
            x.settlement_rms,
            x.settlement_max,
        ]
        .map(e)
    };
    let band = |v: f64| {
        if v.is_finite() {
            format!("{v:.1}")
        } else {
            "-".into()
        }
    };
    let mut rows: Vec<Vec<String>> = r
        .rows
        .iter()
        .map(|row| {
            let run = &row.run;
            let mut c = vec![
                row.setting.name.clone(),
                format!("{:.1}", run.wall_time_s),
                format!("{:.3e}", run.particle_steps as f64),
            ];
            c.extend(errs(&row.err));
            c.push(band(row.err.band_angle_deg));
            c.push(match row.below_scatter {
                Some(true) => "yes".into(),
                Some(false) => "no".into(),
                None => "-".into(),
            });
            c
        })
        .collect();
    let mut c = vec!["seed_scatter".to_owned(), "-".into(), "-".into()];
    c.extend(errs(&r.scatter));
    c.push(band(r.scatter.band_angle_deg));
    c.push("-".into());
    rows.push(c);
    (header, rows)
}

fn cheapest_line(r: &ConvergeReport) -> String {
    match r.cheapest_row() {
        Some(row) => format!(
            "cheapest below seed scatter: {} ({:.1} s)",
            row.setting.name, row.run.wall_time_s
        ),
        None if r.rows.iter().all(|row| row.below_scatter.is_none()) => {
            "cheapest below seed scatter: none (no seed scatter to judge against)".into()
        }
        None => "cheapest below seed scatter: none".into(),
    }
}

/// The table (aligned columns), the notes, and the cheapest setting within the seed scatter.
pub fn print_report(r: &ConvergeReport) -> String {
    let (header, rows) = table(r);
    let width = |k: usize| {
        rows.iter()
            .map(|c| c[k].chars().count())
            .chain([header[k].len()])
            .max()
            .unwrap_or(0)
    };
    let widths: Vec<usize> = (0..header.len()).map(width).collect();
    let line = |cells: Vec<String>| {
        let v: Vec<String> = cells
            .iter()
            .enumerate()
            .map(|(k, c)| {
                if k == 0 {
                    format!("{c:<w$}", w = widths[k])
                } else {
                    format!("{c:>w$}", w = widths[k])
                }
            })
            .collect();
        format!("{}\n", v.join("  ").trim_end())
    };
    let mut out = format!(
        "convergence of {}: errors against `reference` on {} points of ΔM/M0 from 0 to {:.4}; wall time of the dissolution phase\n",
        r.scene, r.grid_points, r.grid_end
    );
    out.push_str(&line(header.iter().map(|h| (*h).to_owned()).collect()));
    for c in rows {
        out.push_str(&line(c));
    }
    for n in &r.notes {
        out.push_str(&format!("note: {n}\n"));
    }
    out.push_str(&cheapest_line(r));
    out.push('\n');
    out
}

/// The table as markdown (the recording's `table` document).
pub fn markdown_table(r: &ConvergeReport) -> String {
    let (header, rows) = table(r);
    let mut out = format!(
        "# Convergence of {}\n\nErrors against `reference` on {} points of ΔM/M0 from 0 to {:.4}; wall time of the dissolution phase. The plot `work_precision` shows log10(error) against log10(wall time / s).\n\n",
        r.scene, r.grid_points, r.grid_end
    );
    out.push_str(&format!(
        "| {} |\n|{}\n",
        header.join(" | "),
        "---|".repeat(header.len())
    ));
    for c in rows {
        out.push_str(&format!("| {} |\n", c.join(" | ")));
    }
    for n in &r.notes {
        out.push_str(&format!("\n- {n}"));
    }
    out.push_str(&format!("\n\n**{}**\n", cheapest_line(r)));
    out
}

/// `converge.rrd`: per metric, `Points2D` of (log10 wall time, log10 RMS error) labelled by
/// setting, a line at the seed scatter, and the table at `table`.
fn write_rrd(path: &Path, r: &ConvergeReport) -> Result<()> {
    let rec = rerun::RecordingStreamBuilder::new("psdem_converge")
        .recording_name(r.scene.clone())
        .save(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    // A 2D view draws y downwards; flip it so that larger errors are higher.
    rec.log_static(
        "work_precision",
        &rerun::Transform3D::from_scale([1.0, -1.0, 1.0]),
    )?;
    let rows: Vec<&ConvergeRow> = r
        .rows
        .iter()
        .filter(|row| {
            row.setting.factor != Factor::Reference
                && row.run.wall_time_s > 0.0
                && row.run.wall_time_s.is_finite()
        })
        .collect();
    let (x0, x1) = rows
        .iter()
        .map(|row| row.run.wall_time_s.log10() as f32)
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    for (k, (name, _, colour)) in SERIES.iter().enumerate() {
        let pts: Vec<([f32; 2], String)> = rows
            .iter()
            .filter_map(|row| {
                let e = series_value(&row.err, k);
                (e.is_finite() && e > 0.0).then(|| {
                    (
                        [row.run.wall_time_s.log10() as f32, e.log10() as f32],
                        row.setting.name.clone(),
                    )
                })
            })
            .collect();
        let (pos, labels): (Vec<[f32; 2]>, Vec<String>) = pts.into_iter().unzip();
        rec.log_static(
            format!("work_precision/{name}"),
            &rerun::Points2D::new(pos)
                .with_labels(labels)
                .with_colors([*colour])
                .with_radii([rerun::components::Radius::new_ui_points(5.0)]),
        )?;
        let sc = series_value(&r.scatter, k);
        if sc.is_finite() && sc > 0.0 && x0.is_finite() {
            let y = sc.log10() as f32;
            rec.log_static(
                format!("work_precision/{name}/seed_scatter"),
                &rerun::LineStrips2D::new([[[x0 - 0.1, y], [x1 + 0.1, y]]]).with_colors([*colour]),
            )?;
        }
    }
    rec.log_static(
        "table",
        &rerun::TextDocument::from_markdown(markdown_table(r)),
    )?;
    rec.flush_with_timeout(Duration::from_secs(30))
        .with_context(|| format!("cannot finish writing {}", path.display()))?;
    Ok(())
}

/// Write `converge.csv`, `work_precision.svg` and `converge.rrd` into the report's folder.
pub fn write_outputs(r: &ConvergeReport) -> Result<()> {
    let write = |name: &str, text: String| {
        let p = r.dir.join(name);
        std::fs::write(&p, text).with_context(|| format!("cannot write {}", p.display()))
    };
    write("converge.csv", csv_text(r))?;
    write("work_precision.svg", svg_text(r))?;
    write_rrd(&r.dir.join("converge.rrd"), r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setting(name: &str, factor: Factor) -> Setting {
        Setting {
            name: name.into(),
            factor,
            alpha: 1e-5,
            tolerance: 1e-3,
            inertial_limit: 1e-3,
            time_step: 0.25,
            seed: 1,
            sets: vec![],
        }
    }

    /// A run with K0 = 0.5 + a m, porosity = 0.2 − b m, settlement = c m at m = 0, 0.01, …, end.
    fn run(a: f64, b: f64, c: f64, end: f64, wall: f64) -> RunData {
        let n = (end / 0.01).round() as usize;
        let m: Vec<f64> = (0..=n).map(|i| i as f64 * 0.01).collect();
        RunData {
            k0: m.iter().map(|x| 0.5 + a * x).collect(),
            porosity: m.iter().map(|x| 0.2 - b * x).collect(),
            settlement: m.iter().map(|x| c * x).collect(),
            mass_loss: m,
            wall_time_s: wall,
            wall_time_total_s: wall + 1.0,
            particle_steps: (wall * 1000.0) as u64,
            particle_steps_total: (wall * 1000.0) as u64 + 10,
            band_angle_deg: 50.0,
            capped_stages: 0,
            reused: false,
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-9 * (1.0 + b.abs())
    }

    #[test]
    fn interpolation_is_linear_exact_at_nodes_and_nan_outside() {
        let (x, y) = clean_curve(&[0.2, 0.0, f64::NAN, 0.1], &[4.0, 0.0, 9.0, 1.0]);
        assert_eq!(x, vec![0.0, 0.1, 0.2]);
        assert_eq!(y, vec![0.0, 1.0, 4.0]);
        assert_eq!(interpolate(&x, &y, 0.1), 1.0);
        assert!(close(interpolate(&x, &y, 0.05), 0.5));
        assert!(close(interpolate(&x, &y, 0.175), 3.25));
        assert_eq!(interpolate(&x, &y, 0.0), 0.0);
        assert_eq!(interpolate(&x, &y, 0.2), 4.0);
        assert!(interpolate(&x, &y, 0.2001).is_nan());
        assert!(interpolate(&x, &y, -0.1).is_nan());
        assert!(interpolate(&[], &[], 0.0).is_nan());
        // Repeated mass loss (a stage that dissolved nothing) must not divide by zero.
        let v = interpolate(&[0.0, 0.1, 0.1, 0.2], &[0.0, 1.0, 3.0, 5.0], 0.15);
        assert!(close(v, 4.0), "{v}");
    }

    #[test]
    fn nan_rows_are_skipped_per_quantity() {
        let grid = mass_loss_grid(3, 0.2);
        assert_eq!(grid, vec![0.0, 0.1, 0.2]);
        let g = on_grid(&[0.0, 0.1, 0.2], &[1.0, f64::NAN, 3.0], &grid);
        assert_eq!(g, vec![1.0, 2.0, 3.0]);
        let g = on_grid(&[0.0, 0.1, 0.2], &[1.0, 2.0, f64::NAN], &grid);
        assert!(g[2].is_nan() && g[1] == 2.0);
    }

    #[test]
    fn grid_has_the_points_and_ends_exactly() {
        let g = mass_loss_grid(40, 0.237);
        assert_eq!(g.len(), 40);
        assert_eq!(g[0], 0.0);
        assert_eq!(g[39], 0.237);
        assert!(g.windows(2).all(|w| close(w[1] - w[0], 0.237 / 39.0)));
    }

    #[test]
    fn curve_errors_are_rms_and_max_over_defined_points() {
        let (rms, max) = curve_errors(&[1.0, 2.0, 3.0, 5.0], &[1.0, 2.5, 2.0, f64::NAN]);
        assert!(close(rms, ((0.25 + 1.0) / 3.0f64).sqrt()), "{rms}");
        assert_eq!(max, 1.0);
        assert_eq!(
            curve_errors(&[0.1 + 3e-17, 0.3], &[0.1, 0.1 + 0.2]),
            (0.0, 0.0),
            "rounding is not error"
        );
        assert!(curve_errors(&[0.1 + 1e-8], &[0.1]).0 > 0.0);
        let (rms, max) = curve_errors(&[f64::NAN], &[1.0]);
        assert!(rms.is_nan() && max.is_nan());
        assert!(band_error(55.0, 50.0) == 5.0 && band_error(45.0, 50.0) == 5.0);
        assert!(band_error(f64::NAN, 50.0).is_nan() && band_error(50.0, f64::NAN).is_nan());
    }

    #[test]
    fn errors_against_the_reference_match_the_analytic_values() {
        let grid = mass_loss_grid(40, 0.2);
        let reference = run(1.0, 0.1, 0.5, 0.25, 100.0);
        // K0 off by a constant 0.01; porosity slope off by 0.02 (error 0.02 m); settlement exact.
        let mut r = run(1.0, 0.12, 0.5, 0.2, 10.0);
        r.k0.iter_mut().for_each(|k| *k += 0.01);
        r.band_angle_deg = 53.0;
        let e = ErrorSet::between(&r, &reference, &grid);
        assert!(close(e.k0_rms, 0.01) && close(e.k0_max, 0.01), "{e:?}");
        let rms = 0.02 * (grid.iter().map(|m| m * m).sum::<f64>() / 40.0).sqrt();
        assert!(close(e.porosity_rms, rms), "{} vs {rms}", e.porosity_rms);
        assert!(close(e.porosity_max, 0.02 * 0.2), "{e:?}");
        assert!(
            e.settlement_rms < 1e-12 && e.settlement_max < 1e-12,
            "{e:?}"
        );
        assert_eq!(e.band_angle_deg, 3.0);
        let own = ErrorSet::between(&reference, &reference, &grid);
        assert_eq!(own.fields()[..6], [0.0; 6]);
    }

    #[test]
    fn seed_scatter_is_the_rms_over_seeds() {
        let e = |v: f64| ErrorSet::from_fields([v, 2.0 * v, v, v, v, v, f64::NAN]);
        let mut b = e(0.03);
        b.band_angle_deg = 4.0;
        let s = seed_scatter(&[e(0.01), b]);
        assert!(close(s.k0_rms, (5e-4f64).sqrt()), "{s:?}");
        assert!(close(s.k0_max, 2.0 * (5e-4f64).sqrt()));
        assert_eq!(s.band_angle_deg, 4.0, "NaN seeds are left out");
        assert!(seed_scatter(&[]).k0_rms.is_nan());
    }

    #[test]
    fn below_scatter_judges_only_metrics_with_a_scatter() {
        let sc = ErrorSet::from_fields([0.01, 0.0, 0.02, 0.0, f64::NAN, 0.0, 1.0]);
        let mut e = ErrorSet::from_fields([0.01, 9.0, 0.015, 9.0, 5.0, 9.0, 9.0]);
        assert_eq!(
            below_scatter(&e, &sc),
            Some(true),
            "max and band errors do not count; settlement has no scatter"
        );
        e.k0_rms = 0.011;
        assert_eq!(below_scatter(&e, &sc), Some(false));
        e.k0_rms = f64::NAN;
        assert_eq!(
            below_scatter(&e, &sc),
            Some(false),
            "an undefined error is not below the scatter"
        );
        assert_eq!(
            below_scatter(&e, &ErrorSet::from_fields([f64::NAN; 7])),
            None
        );
    }

    fn study() -> ConvergeReport {
        let settings = vec![
            setting("reference", Factor::Reference),
            setting("alpha_x1", Factor::Alpha),
            setting("alpha_x2", Factor::Alpha),
            setting("tol_x10", Factor::Tolerance),
            setting("seed+1", Factor::Seed),
            setting("seed+2", Factor::Seed),
        ];
        let mut seed1 = run(1.02, 0.1, 0.5, 0.3, 95.0);
        seed1.band_angle_deg = f64::NAN;
        let runs = vec![
            run(1.0, 0.1, 0.5, 0.26, 100.0),
            run(1.01, 0.1, 0.5, 0.25, 30.0),  // within the scatter
            run(1.10, 0.1, 0.5, 0.27, 12.0),  // K0 error too large
            run(1.00, 0.1, 0.52, 0.25, 20.0), // settlement error too large
            seed1,
            run(0.99, 0.11, 0.49, 0.25, 90.0), // a cheap seed must not be picked
        ];
        analyse("synthetic", settings, runs, 40).expect("analysis")
    }

    #[test]
    fn the_cheapest_setting_within_the_scatter_is_chosen() {
        let r = study();
        assert!(close(r.grid_end, 0.25), "{}", r.grid_end);
        assert_eq!(r.rows.len(), 6);
        let names: Vec<_> = r.rows.iter().map(|x| x.below_scatter).collect();
        assert_eq!(
            names,
            vec![Some(true), Some(true), Some(false), Some(false), None, None]
        );
        assert_eq!(
            r.cheapest_row().map(|x| x.setting.name.as_str()),
            Some("alpha_x1")
        );
        assert_eq!(r.rows[0].err.k0_rms, 0.0);
        assert!(r.scatter.k0_rms > r.rows[1].err.k0_rms);
        assert_eq!(
            r.scatter.band_angle_deg, 0.0,
            "seed+2 agrees with the reference; seed+1 has no band"
        );
        assert!(r.rows[4].err.band_angle_deg.is_nan());
        let text = print_report(&r);
        assert!(
            text.contains("cheapest below seed scatter: alpha_x1 (30.0 s)"),
            "{text}"
        );
        let widths: Vec<usize> = text
            .lines()
            .skip(1)
            .take(8)
            .map(|l| l.chars().count())
            .collect();
        assert!(
            widths.iter().all(|&w| w == widths[0]),
            "columns not aligned: {widths:?}\n{text}"
        );
        assert!(
            text.lines().any(|l| l.starts_with("seed_scatter")),
            "{text}"
        );
    }

    #[test]
    fn without_seeds_there_is_no_cheapest_choice() {
        let settings = vec![
            setting("reference", Factor::Reference),
            setting("alpha_x1", Factor::Alpha),
        ];
        let runs = vec![run(1.0, 0.1, 0.5, 0.2, 10.0), run(1.0, 0.1, 0.5, 0.2, 1.0)];
        let r = analyse("s", settings, runs, 10).expect("analysis");
        assert_eq!(r.cheapest, None);
        assert!(
            print_report(&r).contains("none (no seed scatter"),
            "{}",
            print_report(&r)
        );
        let settings = vec![setting("alpha_x1", Factor::Alpha)];
        assert!(
            analyse("s", settings, vec![run(1.0, 0.1, 0.5, 0.2, 1.0)], 10).is_err(),
            "a study needs its reference"
        );
        let settings = vec![setting("reference", Factor::Reference)];
        let e = analyse("s", settings, vec![run(1.0, 0.1, 0.5, 0.0, 1.0)], 10)
            .expect_err("no mass loss");
        assert!(
            e.to_string().contains("reference") && e.to_string().contains("lost no mass"),
            "{e}"
        );
    }

    #[test]
    fn csv_has_the_required_columns_zero_reference_and_scatter_row() {
        let r = study();
        let text = csv_text(&r);
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().expect("header").split(',').collect();
        let required = "setting,wall_time_s,particle_steps,err_k0_rms,err_k0_max,err_porosity_rms,err_settlement_rms,err_band_angle_deg";
        assert_eq!(header[..8].join(","), required);
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), 7);
        assert!(rows.iter().all(|r| r.len() == header.len()), "{text}");
        let col = |name: &str| header.iter().position(|h| *h == name).expect("column");
        assert_eq!(rows[0][0], "reference");
        for c in [
            "err_k0_rms",
            "err_k0_max",
            "err_porosity_rms",
            "err_settlement_rms",
            "err_band_angle_deg",
        ] {
            assert_eq!(rows[0][col(c)].parse::<f64>().expect("number"), 0.0, "{c}");
        }
        assert_eq!(rows[1][col("wall_time_s")], "30.000");
        assert_eq!(rows[1][col("particle_steps")], "30000");
        assert_eq!(rows[4][col("err_band_angle_deg")], "nan");
        let last = &rows[6];
        assert_eq!(last[0], "seed_scatter");
        let k0: f64 = last[col("err_k0_rms")].parse().expect("number");
        assert!(close(k0, r.scatter.k0_rms) || (k0 - r.scatter.k0_rms).abs() < 1e-6 * k0);
        assert_eq!(last[col("factor")], "seed_scatter");
    }

    #[test]
    fn log_axes_span_whole_decades() {
        let a = LogAxis::fit([2.0, 30.0], 0.0, 200.0);
        assert_eq!((a.lo, a.hi), (0.0, 2.0));
        assert!(close(a.px(10.0), 100.0) && close(a.px(1.0), 0.0) && close(a.px(100.0), 200.0));
        // A lone value, or one on a decade, gets a margin rather than sitting on the edge.
        let b = LogAxis::fit([0.01], 400.0, 0.0);
        assert_eq!((b.lo, b.hi), (-3.0, -1.0));
        assert!(close(b.px(0.01), 200.0), "{b:?}");
        assert!(b.contains(0.01) && !b.contains(0.5) && !b.contains(0.0));
        let c = LogAxis::fit([0.0, f64::NAN], 0.0, 1.0);
        assert_eq!((c.lo, c.hi), (-3.0, -1.0));
    }

    #[test]
    fn svg_plots_every_nonzero_error_and_the_scatter_lines() {
        let r = study();
        let svg = svg_text(&r);
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        // Markers drawn (errors exactly 0 are not): K0 of alpha_x1, alpha_x2, seed+1, seed+2;
        // porosity of seed+2; settlement of tol_x10 and seed+2. Plus the legend's markers (a
        // circle, square and triangle, and a hollow circle for the seeds) and the frame.
        assert_eq!(svg.matches("<circle").count(), 4 + 2, "{svg}");
        assert_eq!(svg.matches("<rect x").count(), 1 + 1 + 1, "{svg}");
        assert_eq!(svg.matches("<polygon").count(), 2 + 1, "{svg}");
        assert_eq!(
            svg.matches("fill=\"white\" stroke=").count(),
            1 + 3 + 1,
            "hollow seed markers and the legend's"
        );
        assert_eq!(
            svg.matches("stroke-dasharray=\"6 4\"").count(),
            3 + 1,
            "three scatter lines and the legend"
        );
        assert!(svg.contains(">reference</text>") && svg.contains(">alpha_x2</text>"));
        assert!(svg.contains("wall time") && svg.contains("RMS error"));
    }

    #[test]
    fn parse_run_finds_columns_by_name_and_takes_the_dissolution_phase() {
        let csv = "stage,porosity,mass_loss,k0,settlement,grains,wall_time_s,steps,band_angle_deg\n\
                   0,0.20,0.0,0.50,0.0,100,5.0,1000,NaN\n\
                   1,0.19,0.05,NaN,0.01,100,7.0,1500,NaN\n\
                   2,0.18,0.10,0.55,0.02,98,9.5,2100,51.00\n";
        let summary = r#"{"steps": 2100, "grains": 100, "wall_time_s": 10.0, "capped_stages": 2, "interrupted": false,
                        "shear_band": {"detected": true, "angle_deg": 51.0, "thickness_grains": 8.0}}"#;
        let r = parse_run(csv, summary).expect("parse");
        assert_eq!(r.mass_loss, vec![0.0, 0.05, 0.10]);
        assert_eq!(r.porosity, vec![0.20, 0.19, 0.18]);
        assert!(r.k0[1].is_nan());
        assert_eq!(r.wall_time_s, 4.5);
        assert_eq!(r.wall_time_total_s, 10.0);
        assert_eq!(r.particle_steps, 110_000);
        assert_eq!(r.particle_steps_total, 210_000);
        assert_eq!(r.band_angle_deg, 51.0);
        assert_eq!(r.capped_stages, 2);
        assert_eq!(r.mass_loss_final(), 0.10);
        let no_band = r#"{"steps": 1, "interrupted": false, "shear_band": {"detected": false, "angle_deg": null}}"#;
        assert!(
            parse_run(csv, no_band)
                .expect("parse")
                .band_angle_deg
                .is_nan()
        );
        let e = parse_run("stage,mass_loss\n0,0\n", summary).expect_err("no k0 column");
        assert!(format!("{e:#}").contains("`k0`"), "{e:#}");
        let e = parse_run(csv, r#"{"interrupted": true}"#).expect_err("interrupted");
        assert!(format!("{e:#}").contains("interrupted"), "{e:#}");
        let short = format!("{}1,0.19\n", csv);
        let e = parse_run(&short, summary).expect_err("short line");
        assert!(format!("{e:#}").contains("line 5"), "{e:#}");
    }

    fn base(hertz: bool, fraction: f64) -> Base {
        Base {
            alpha: 2e-5,
            tolerance: 1e-3,
            inertial_limit: 2e-3,
            time_step: fraction,
            fixed_dt: false,
            hertz,
            seed: 7,
            max_stages: 2000,
            shrink_steps: 200,
            growth_steps: 8000,
            max_steps: 40000,
            stage_mass_loss: None,
        }
    }

    fn value(s: &Setting, key: &str) -> String {
        let prefix = format!("{key}=");
        s.sets
            .iter()
            .find_map(|x| x.strip_prefix(&prefix))
            .unwrap_or_else(|| panic!("{} has no {key}: {:?}", s.name, s.sets))
            .to_owned()
    }

    #[test]
    fn the_default_ladder_varies_one_factor_at_a_time() {
        let (s, notes) = plan_ladder(&base(false, 0.25), &Ladder::default()).expect("plan");
        let names: Vec<&str> = s.iter().map(|x| x.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "reference",
                "alpha_x0.5",
                "alpha_x1",
                "alpha_x2",
                "tol_x1",
                "tol_x3",
                "tol_x10",
                "dt_x1",
                "dt_x1.6",
                "seed+1",
                "seed+2"
            ]
        );
        assert!(notes.is_empty(), "{notes:?}");
        let by = |n: &str| s.iter().find(|x| x.name == n).expect("row");
        let r = by("reference");
        assert!(
            close(r.alpha, 5e-6)
                && close(r.tolerance, 5e-4)
                && close(r.inertial_limit, 1e-3)
                && close(r.time_step, 0.125)
        );
        assert_eq!(value(r, "dissolution.alpha"), "5e-6");
        assert_eq!(value(r, "time.fraction"), "0.125");
        // Half the time step: twice the steps per stage, growth and cap; four times the stages.
        assert_eq!(value(r, "dissolution.shrink_steps"), "400");
        assert_eq!(value(r, "protocol.growth_steps"), "16000");
        assert_eq!(value(r, "protocol.max_steps"), "80000");
        assert_eq!(value(r, "dissolution.max_stages"), "8000");
        let a = by("alpha_x1");
        assert!(close(a.alpha, 2e-5) && close(a.tolerance, 5e-4) && close(a.time_step, 0.125));
        assert_eq!(value(a, "dissolution.max_stages"), "2000");
        let t = by("tol_x10");
        assert!(
            close(t.alpha, 5e-6)
                && close(t.tolerance, 1e-2)
                && close(t.inertial_limit, 2e-2)
                && close(t.time_step, 0.125)
        );
        let d = by("dt_x1.6");
        assert!(close(d.time_step, 0.4) && close(d.alpha, 5e-6) && close(d.tolerance, 5e-4));
        assert_eq!(value(d, "dissolution.shrink_steps"), "125");
        let sd = by("seed+2");
        assert_eq!((sd.seed, value(sd, "seed")), (9, "9".to_owned()));
        assert_eq!(sd.sets[..4], r.sets[..4]);
    }

    #[test]
    fn time_steps_are_capped_and_duplicates_dropped() {
        let (s, notes) = plan_ladder(&base(true, 0.3), &Ladder::default()).expect("plan");
        let d = s.iter().find(|x| x.name == "dt_x1.6").expect("row");
        assert!(close(d.time_step, 0.35), "Hertz cap: {d:?}");
        assert!(
            notes
                .iter()
                .any(|n| n.contains("dt_x1.6") && n.contains("capped")),
            "{notes:?}"
        );
        let ladder = Ladder {
            fraction: vec![1.0, 1.0],
            ..Ladder::default()
        };
        let (s, notes) = plan_ladder(&base(false, 0.25), &ladder).expect("plan");
        assert_eq!(s.iter().filter(|x| x.factor == Factor::TimeStep).count(), 1);
        assert!(notes.iter().any(|n| n.contains("dropped")), "{notes:?}");
        let fixed = Base {
            fixed_dt: true,
            time_step: 1e-6,
            ..base(false, 0.0)
        };
        let (s, _) = plan_ladder(&fixed, &Ladder::default()).expect("plan");
        let d = s.iter().find(|x| x.name == "dt_x1.6").expect("row");
        assert_eq!(value(d, "time.dt"), format!("{:?}", 1e-6 * 1.6));
        assert!(
            plan_ladder(
                &base(false, 0.25),
                &Ladder {
                    alpha: vec![0.0],
                    ..Ladder::default()
                }
            )
            .is_err()
        );
    }

    #[test]
    fn with_stages_sized_by_mass_the_alpha_rows_scale_the_stage_mass() {
        let by_mass = Base {
            stage_mass_loss: Some(1e-3),
            ..base(false, 0.25)
        };
        let (s, _) = plan_ladder(&by_mass, &Ladder::default()).expect("plan");
        let by = |n: &str| s.iter().find(|x| x.name == n).expect("row");
        assert_eq!(
            value(by("reference"), "dissolution.stage_mass_loss"),
            "0.00025"
        );
        assert_eq!(
            value(by("alpha_x2"), "dissolution.stage_mass_loss"),
            "0.002"
        );
        assert_eq!(
            value(by("tol_x3"), "dissolution.stage_mass_loss"),
            "0.00025"
        );
        let (plain, _) = plan_ladder(&base(false, 0.25), &Ladder::default()).expect("plan");
        assert!(
            plain
                .iter()
                .all(|x| !x.sets.iter().any(|k| k.contains("stage_mass_loss")))
        );
    }

    #[test]
    fn the_quick_ladder_has_five_rows() {
        let (s, _) = plan_ladder(&base(false, 0.25), &Ladder::default().quick()).expect("plan");
        let names: Vec<&str> = s.iter().map(|x| x.name.as_str()).collect();
        assert_eq!(
            names,
            ["reference", "alpha_x1", "tol_x3", "dt_x1", "seed+1"]
        );
    }

    /// A stand-in for `psdem run`: stages of ΔM/M0 = 1000 α up to 0.1, K0 drifting with the
    /// stage size and the seed, wall time ∝ stages / (tolerance × fraction). With `fail_seed`
    /// it fails for that seed.
    #[cfg(unix)]
    fn fake_psdem(dir: &Path, name: &str, fail_seed: Option<u64>) -> PathBuf {
        use std::os::unix::fs::PermissionsExt;
        let fail = fail_seed.map_or(String::new(), |s| {
            format!("if [ \"$seed\" = {s} ]; then echo 'step 1234: something' >&2; echo 'error: the run blew up at stage 3' >&2; exit 1; fi")
        });
        let script = format!(
            r#"#!/bin/sh
out=""; alpha=""; seed=""; tol=""; frac=""
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out="$2"; shift ;;
    dissolution.alpha=*) alpha="${{1#dissolution.alpha=}}" ;;
    protocol.tolerance=*) tol="${{1#protocol.tolerance=}}" ;;
    time.fraction=*) frac="${{1#time.fraction=}}" ;;
    seed=*) seed="${{1#seed=}}" ;;
  esac
  shift
done
{fail}
stem="${{out%.rrd}}"
awk -v a="$alpha" -v s="$seed" -v t="$tol" -v f="$frac" -v stem="$stem" 'BEGIN {{
  dm = a * 1000; n = 0; m = 0
  csv = stem ".metrics.csv"
  print "stage,sim_time_s,mass_loss,settlement,porosity,k0,grains,wall_time_s,steps,band_angle_deg" > csv
  while (1) {{
    k0 = 0.5 + m + 20 * dm * m + (s - 7) * 0.01 * m
    printf "%d,0,%.9e,%.9e,%.9e,%.9e,200,%.6f,%d,NaN\n", n, m, 0.5 * m, 0.2 - 0.1 * m, k0, 1 + n * 1e-6 / (t * f), 1000 + 100 * n > csv
    if (m >= 0.1) break
    n++; m = n * dm
  }}
  printf "{{\"steps\": %d, \"grains\": 200, \"wall_time_s\": %.6f, \"capped_stages\": 0, \"interrupted\": false, \"shear_band\": {{\"detected\": true, \"angle_deg\": 50.0}}}}\n", 1000 + 100 * n, 2 + n * 1e-6 / (t * f) > (stem ".summary.json")
}}'
"#
        );
        let p = dir.join(name);
        std::fs::write(&p, script).expect("write the fake psdem");
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755))
            .expect("make it executable");
        p
    }

    /// (entity, component, instance count) of every row of a recording, by Rerun's decoder.
    fn decoded(path: &Path) -> Vec<(String, String, usize)> {
        use rerun::external::arrow::array::Array as _;
        use rerun::external::re_log_encoding::DecoderApp;
        use rerun::log::{Chunk, LogMsg};
        let file = std::fs::File::open(path).expect("open the recording");
        let mut out = Vec::new();
        for msg in DecoderApp::decode_lazy(std::io::BufReader::new(file)) {
            if let LogMsg::ArrowMsg(store, arrow) = msg.expect("the recording decodes") {
                if store.is_blueprint() {
                    continue;
                }
                let chunk = Chunk::from_arrow_msg(&arrow).expect("a chunk");
                for (ident, column) in chunk.components().iter() {
                    for i in (0..chunk.num_rows()).filter(|&i| !column.list_array.is_null(i)) {
                        out.push((
                            chunk.entity_path().to_string(),
                            ident.to_string(),
                            column.list_array.value_length(i) as usize,
                        ));
                    }
                }
            }
        }
        out
    }

    const TINY: &str = r#"
name = "tiny"
dim = 2
seed = 7
[grains]
source = "generate"
count = 50
r_min = 0.4e-3
r_max = 0.6e-3
[material]
law = { style = "linear", kn = 1e8, ks = 1e8 }
[box]
size = [0.01, 0.01]
[dissolution]
alpha = 1.5e-5
"#;

    /// One test for every process-spawning case, so that no two tests write and start scripts
    /// at the same time (a script still open for writing elsewhere cannot be executed).
    #[cfg(unix)]
    #[test]
    fn a_study_runs_its_processes_reuses_them_and_names_a_failing_setting() {
        let dir = std::env::temp_dir().join(format!("psdem-converge-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("tmp dir");
        let scene = dir.join("tiny.toml");
        std::fs::write(&scene, TINY).expect("scene");
        let out = dir.join("study");
        let opts = |exe: PathBuf, reuse: bool| ConvergeOptions {
            out: out.clone(),
            sets: vec!["dissolution.target_mass_loss=0.1".into()],
            jobs: 2,
            quick: true,
            reuse,
            exe: Some(exe),
            quiet: true,
            ..Default::default()
        };
        let good = fake_psdem(&dir, "good.sh", None);
        let bad = fake_psdem(&dir, "bad.sh", Some(8));
        let broken = fake_psdem(&dir, "broken.sh", Some(7));

        let r = converge(&scene, &opts(good, false)).expect("the study runs");
        let names: Vec<&str> = r.rows.iter().map(|x| x.setting.name.as_str()).collect();
        assert_eq!(
            names,
            ["reference", "alpha_x1", "tol_x3", "dt_x1", "seed+1"]
        );
        // α = 3.75e-6 at the reference: stages of 0.00375 up to 0.10125; alpha_x1: 0.015 to 0.105.
        assert!(close(r.grid_end, 0.10125), "{}", r.grid_end);
        let k0 = |name: &str| {
            r.rows
                .iter()
                .find(|x| x.setting.name == name)
                .expect("row")
                .err
                .k0_rms
        };
        let rms_m = (mass_loss_grid(40, r.grid_end)
            .iter()
            .map(|m| m * m)
            .sum::<f64>()
            / 40.0)
            .sqrt();
        assert!(
            (k0("seed+1") - 0.01 * rms_m).abs() < 1e-6,
            "{} vs {}",
            k0("seed+1"),
            0.01 * rms_m
        );
        assert!(k0("alpha_x1") > 0.1 * rms_m, "the larger stages drift K0");
        assert_eq!((k0("tol_x3"), k0("dt_x1")), (0.0, 0.0));
        // tol_x3 has 6 times, dt_x1 2 times the reference's (tolerance × fraction): the cheapest.
        assert_eq!(
            r.cheapest_row().map(|x| x.setting.name.as_str()),
            Some("tol_x3"),
            "{}",
            print_report(&r)
        );
        let reference = &r.rows[0].run;
        assert!(
            close(reference.wall_time_s, 27.0 * 1e-6 / (5e-4 * 0.125)),
            "{reference:?}"
        );
        assert_eq!(reference.particle_steps, 27 * 100 * 200);
        for f in [
            "converge.csv",
            "work_precision.svg",
            "converge.rrd",
            "commands.txt",
            "reference.cmd",
            "seed+1.log",
        ] {
            assert!(out.join(f).exists(), "{f} missing");
        }
        let rows = decoded(&out.join("converge.rrd"));
        let count = |entity: &str, component: &str| {
            rows.iter()
                .filter(|(e, c, _)| e == entity && c.contains(component))
                .map(|r| r.2)
                .collect::<Vec<_>>()
        };
        // K0 errors are positive for alpha_x1 and seed+1 only; porosity and settlement are exact.
        assert_eq!(count("/work_precision/k0", "positions"), [2], "{rows:?}");
        assert_eq!(count("/work_precision/k0", "labels"), [2], "{rows:?}");
        assert_eq!(
            count("/work_precision/porosity", "positions"),
            [0],
            "{rows:?}"
        );
        assert_eq!(
            count("/work_precision/k0/seed_scatter", "strips"),
            [1],
            "{rows:?}"
        );
        assert!(
            count("/work_precision/porosity/seed_scatter", "strips").is_empty(),
            "a zero scatter has no line"
        );
        assert_eq!(count("/table", "text"), [1], "{rows:?}");
        let csv = std::fs::read_to_string(out.join("converge.csv")).expect("csv");
        assert_eq!(csv.lines().count(), 1 + 5 + 1);
        let commands = std::fs::read_to_string(out.join("commands.txt")).expect("commands");
        assert_eq!(
            commands.lines().filter(|l| !l.starts_with('#')).count(),
            5,
            "{commands}"
        );
        assert!(
            commands
                .contains("--set dissolution.target_mass_loss=0.1 --set dissolution.alpha=3.75e-6"),
            "{commands}"
        );

        // Every output is there with the same arguments: nothing runs, even with a failing exe.
        let again = converge(&scene, &opts(broken.clone(), true)).expect("all reused");
        assert!(again.rows.iter().all(|x| x.run.reused));
        assert_eq!(
            again.rows.iter().map(|x| x.err).collect::<Vec<_>>(),
            r.rows.iter().map(|x| x.err).collect::<Vec<_>>()
        );

        // A failing run names its setting and the end of its output; finished files stay.
        for f in std::fs::read_dir(&out).expect("list") {
            let p = f.expect("entry").path();
            if p.extension().is_some_and(|e| e == "json") {
                std::fs::remove_file(p).expect("remove");
            }
        }
        let opts1 = ConvergeOptions {
            jobs: 1,
            ..opts(bad, false)
        };
        let e = converge(&scene, &opts1).expect_err("seed+1 fails");
        let msg = format!("{e:#}");
        assert!(
            msg.contains("setting `seed+1` failed") && msg.contains("blew up at stage 3"),
            "{msg}"
        );
        assert!(
            msg.contains("not started: alpha_x1, tol_x3, dt_x1"),
            "{msg}"
        );
        assert!(
            out.join("reference.summary.json").exists(),
            "the reference finished first and stays"
        );
        let e = converge(&scene, &opts(broken, false)).expect_err("the reference fails");
        assert!(
            format!("{e:#}").contains("setting `reference` failed"),
            "{e:#}"
        );
        let e = converge(&scene, &opts(dir.join("missing-exe"), false))
            .expect_err("no such executable");
        assert!(format!("{e:#}").contains("cannot start"), "{e:#}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn shell_quoting_keeps_plain_words() {
        assert_eq!(
            shell_quote("dissolution.alpha=5e-6"),
            "dissolution.alpha=5e-6"
        );
        assert_eq!(shell_quote("/a b/c"), "'/a b/c'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
    }
}
