//! The `psdem` command line: thin; the work is in the library.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use psdem::bench::{BenchOptions, bench};
use psdem::record::Live;
use psdem::runner::{Finished, RunOptions, run_keep};
use psdem::scene::{Scene, open_scene};

/// Discrete element simulation of pressure-solution grain dissolution, watched in Rerun.
///
/// With no command, opens the live explorer on the teaching demo (or, in a build without the
/// viewer, runs the demo headless).
#[derive(Parser, Debug)]
#[command(name = "psdem", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run a scene headless: recordings/NAME.rrd, NAME.metrics.csv, NAME.summary.json,
    /// NAME.scene.toml (and with --dump, NAME.dump/ and NAME.pvd). Existing outputs are kept
    /// unless --force.
    Run {
        /// Scene file, or the name of a built-in preset (`psdem presets` lists them).
        scene: String,
        /// Output recording (metrics and summary go beside it).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Threads (0 = the scene's `time.threads`, whose default 0 means all cores); results
        /// do not depend on it.
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Override a scene value, e.g. --set dissolution.beta=2 (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Write no .rrd (metrics and summary only).
        #[arg(long)]
        no_record: bool,
        /// Neither read nor write the compacted-packing checkpoint.
        #[arg(long)]
        no_cache: bool,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
        /// Replace the outputs of an earlier run at the same place (without it, that is an error).
        #[arg(long)]
        force: bool,
        /// Per-grain and per-contact files at the stages `[record] dump_every` selects:
        /// csv, vtk or csv,vtk (overrides the scene's `[record] dump`).
        #[arg(long, value_delimiter = ',', value_name = "FORMATS")]
        dump: Option<Vec<psdem::record::DumpFormat>>,
        /// Also stream the recording live to a viewer listening at URL (default
        /// rerun+http://127.0.0.1:9876/proxy, where `psdem view` or `rerun` listen). Without a
        /// viewer there the run says so and goes on writing the file.
        #[arg(long, value_name = "URL", num_args = 0..=1, require_equals = true,
              default_missing_value = psdem::record::DEFAULT_CONNECT_URL, conflicts_with = "serve")]
        connect: Option<String>,
        /// Also serve the recording over gRPC on PORT (default 9876) for viewers to connect to
        /// (`psdem view rerun+http://HOST:PORT/proxy`); after the run it keeps serving until
        /// Ctrl-C.
        #[arg(long, value_name = "PORT", num_args = 0..=1, require_equals = true,
              default_missing_value = "9876")]
        serve: Option<u16>,
        /// Continue an interrupted run from its checkpoint (NAME.checkpoint beside the outputs;
        /// the same scene, --set values and --out), bit for bit.
        #[arg(long, conflicts_with = "force")]
        resume: bool,
        /// During dissolution, write the checkpoint every N stages (0: not by stages).
        #[arg(long, default_value_t = 0, value_name = "N")]
        checkpoint_every: u64,
        /// During dissolution, write the checkpoint every M minutes of wall time (0: not by time).
        #[arg(long, default_value_t = 10.0, value_name = "M")]
        checkpoint_minutes: f64,
        /// Stop as Ctrl-C does (checkpoint written, exit status 130) once N stages are complete.
        #[arg(long, value_name = "N")]
        stop_at_stage: Option<u64>,
    },
    /// Validate a scene without running it.
    Check {
        /// Scene file or preset name.
        scene: String,
        /// Override a scene value (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Print the scene with every default filled in (TOML that `psdem run` accepts).
        #[arg(long)]
        print: bool,
    },
    /// List the built-in preset scenes, one line each.
    Presets,
    /// Particle-steps per second of the bare integrator on a scene.
    Bench {
        /// Scene file or preset name (e.g. assets/scenes/bench-2d.toml).
        scene: String,
        /// Take the grains from this CSV packing (x,y,z,r).
        #[arg(long)]
        grains: Option<PathBuf>,
        /// Resize the --grains packing to about this many grains: copies side by side along
        /// the horizontal axes, or a narrower column (the box resized to match).
        #[arg(long)]
        count: Option<usize>,
        /// Untimed steps first.
        #[arg(long, default_value_t = 5000)]
        relax: u64,
        /// Timed steps.
        #[arg(long, default_value_t = 20000)]
        steps: u64,
        /// Threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Run the contact kernel's baseline copy even where the CPU has AVX2.
        #[arg(long)]
        scalar: bool,
    },
    /// Open the live explorer on a scene.
    Explore {
        /// Scene file or preset name.
        #[arg(default_value = "demo-2d")]
        scene: String,
        /// Override a scene value (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Error against run time: the scene at a ladder of accuracy settings against the finest.
    Converge {
        /// Scene file or preset name.
        scene: String,
        /// Output folder (converge.csv, work_precision.svg, converge.rrd, one run per setting).
        #[arg(long)]
        out: PathBuf,
        /// Override a scene value for every run (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Runs at a time (0 = one per core).
        #[arg(long, default_value_t = 0)]
        jobs: usize,
        /// A short ladder (reference, α, tolerance, time step, one extra seed).
        #[arg(long)]
        quick: bool,
        /// Reuse finished runs made with the same arguments (e.g. after running commands.txt on a cluster).
        #[arg(long)]
        reuse: bool,
        /// Write a Slurm array script (DIR/converge.sbatch, one task per setting) instead of running.
        #[arg(long, conflicts_with = "gather")]
        slurm: bool,
        /// Start no run: analyse the finished runs in DIR (after the Slurm array).
        #[arg(long)]
        gather: bool,
    },
    /// A parameter study: every `--set key=v1,v2,…` is an axis, the runs their Cartesian
    /// product; sweep.csv gathers every run's summary, sweep.svg compares their curves.
    Sweep {
        /// Scene file or preset name.
        scene: String,
        /// Output folder (run-NNN.* per run, sweep.csv, sweep.svg).
        #[arg(long)]
        out: PathBuf,
        /// An axis `key=v1,v2,…`, or one value for every run (repeatable).
        #[arg(long = "set", value_name = "KEY=V1,V2,…")]
        sets: Vec<String>,
        /// Runs at a time (0 = one per core).
        #[arg(long, default_value_t = 0)]
        jobs: usize,
        /// Threads of each run.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Write a Slurm array script (DIR/sweep.sbatch) instead of running.
        #[arg(long, conflicts_with = "gather")]
        slurm: bool,
        /// Only gather the finished runs' summaries into sweep.csv (after a Slurm array).
        #[arg(long)]
        gather: bool,
        /// Keep the finished runs made with the same arguments (DIR/run-NNN.cmd) and start
        /// only the others (after an interruption or a failed run).
        #[arg(long, conflicts_with_all = ["gather", "slurm"])]
        reuse: bool,
    },
    /// Stiff and extreme cases: each must run stably or stop with a clear error.
    StressTest {
        /// Grains per case (3D cases take half).
        #[arg(long, default_value_t = 300)]
        grains: usize,
        /// Step budget per case (a case still running after it counts as a hang).
        #[arg(long, default_value_t = 2_000_000)]
        steps: u64,
    },
    /// Open a recording in the viewer: an .rrd file, a gRPC URL (`psdem run --serve`), or,
    /// with nothing, listen on port 9876 for `psdem run --connect`.
    View {
        /// The .rrd file or a rerun+http://HOST:PORT/proxy URL.
        file: Option<String>,
    },
    /// Two or more runs on the same plots (K0, porosity, settlement, band angle against
    /// ΔM/M0), from their NAME.metrics.csv files, into one recording (`psdem view` it); runs
    /// made with `--dump csv` also show their grains side by side (from NAME.dump/).
    Compare {
        /// The runs' metrics files (NAME.metrics.csv).
        #[arg(required = true, num_args = 2..)]
        runs: Vec<PathBuf>,
        /// The recording to write.
        #[arg(long, default_value = "recordings/compare.rrd")]
        out: PathBuf,
        /// The runs' names in the plots (default: from the paths).
        #[arg(long, value_delimiter = ',')]
        names: Vec<String>,
        /// The grains' friction coefficient μ: draws K_active = (1 − sin φ)/(1 + sin φ),
        /// φ = atan μ, on the K0 plot.
        #[arg(long)]
        friction: Option<f64>,
    },
    /// The shear bands of the strain between two dumped stages of a run (its NAME.dump/,
    /// written with `--dump csv`), measured as the run measures them; `--png` draws the strain
    /// picture with the bands.
    Bands {
        /// The dump folder (NAME.dump).
        dump: PathBuf,
        /// The stage measured (default: the last dumped).
        #[arg(long)]
        stage: Option<u64>,
        /// The stage the displacement is measured from (default: the first dumped, stage 0,
        /// the start of dissolution).
        #[arg(long)]
        reference: Option<u64>,
        /// Write the strain picture (PNG) here.
        #[arg(long)]
        png: Option<PathBuf>,
        /// Cells across the picture's grid (the scene's record.strain_cells).
        #[arg(long, default_value_t = 100)]
        cells: usize,
        /// The picture's colour range, γmax at the top of the scale (record.strain_range).
        #[arg(long, default_value_t = 0.2)]
        strain_range: f64,
    },
}

fn load(scene: &str, sets: &[String]) -> Result<Scene> {
    Ok(open_scene(scene, sets)?)
}

fn main() -> ExitCode {
    // Output piped into a reader that stops early (`psdem bands … | head -1`) ends the process
    // quietly, as for other command-line tools, instead of a panic in `println!`.
    #[cfg(unix)]
    // SAFETY: the first statement of main, before any other thread exists; it sets the
    // default action of SIGPIPE, which Rust's runtime had set to "ignore".
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn dispatch(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        None => default_job(),
        Some(Command::Run {
            scene,
            out,
            threads,
            sets,
            no_record,
            no_cache,
            quiet,
            force,
            dump,
            connect,
            serve,
            resume,
            checkpoint_every,
            checkpoint_minutes,
            stop_at_stage,
        }) => {
            let scene = load(&scene, &sets)?;
            let stop = Arc::new(AtomicBool::new(false));
            let s = stop.clone();
            ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))
                .context("cannot install the Ctrl-C handler")?;
            let opts = RunOptions {
                out,
                threads,
                no_record,
                no_cache,
                progress: !quiet,
                force,
                dump,
                live: connect.map(Live::Connect).or(serve.map(Live::Serve)),
                resume,
                checkpoint_every,
                checkpoint_minutes,
                stop_at_stage,
            };
            let Finished { summary, recorder } = run_keep(scene, &opts, &stop)?;
            println!("{}", psdem::runner::summary_table(&summary));
            if let (Some(port), Some(_), false) = (serve, &recorder, summary.interrupted) {
                eprintln!(
                    "the run is done; still serving the recording on port {port} (Ctrl-C to stop)"
                );
                while !stop.load(Ordering::SeqCst) {
                    std::thread::sleep(std::time::Duration::from_millis(100));
                }
            }
            drop(recorder);
            Ok(if summary.interrupted {
                ExitCode::from(130)
            } else {
                ExitCode::SUCCESS
            })
        }
        Some(Command::Check { scene, sets, print }) => {
            let s = load(&scene, &sets)?;
            let n = s.grain_inits(None)?.len();
            if print {
                print!("{}", psdem::provenance::scene_toml(&s)?);
                return Ok(ExitCode::SUCCESS);
            }
            println!(
                "{}: valid ({}D, {n} grains, protocol: {})",
                s.origin,
                s.file.dim,
                protocol_name(&s)
            );
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Bench {
            scene,
            grains,
            count,
            relax,
            steps,
            threads,
            scalar,
        }) => {
            let scene = load(&scene, &[])?;
            let r = bench(
                &scene,
                &BenchOptions {
                    grains,
                    count,
                    relax,
                    steps,
                    threads,
                    scalar,
                },
            )?;
            let [i, n, c, w] = r.stage_seconds;
            println!(
                "scene={} grains={} steps={} threads={threads} dt={:.4e} contacts={} pairs={} cross_pairs={} rebuilds={} ke={:.3e} seconds={:.3}",
                scene.name,
                r.grains,
                r.steps,
                r.dt,
                r.contacts,
                r.pairs,
                r.cross_pairs,
                r.rebuilds,
                r.kinetic_energy,
                r.seconds
            );
            println!(
                "stage_seconds integrate={i:.3} neighbours={n:.3} contacts={c:.3} servo={w:.3} kernel={}",
                r.kernel
            );
            println!("particle_steps_per_s={:.4e}", r.particle_steps_per_s);
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Converge {
            scene,
            out,
            sets,
            jobs,
            quick,
            reuse,
            slurm,
            gather,
        }) => {
            let opts = psdem::converge::ConvergeOptions {
                out,
                sets,
                jobs,
                quick,
                reuse,
                gather,
                ..Default::default()
            };
            if slurm {
                let (script, tasks) = psdem::converge::write_slurm_script(&scene, &opts)?;
                println!(
                    "wrote {} ({tasks} array tasks): submit it with sbatch",
                    script.display()
                );
                return Ok(ExitCode::SUCCESS);
            }
            let r = psdem::converge::converge(&scene, &opts)?;
            print!("{}", psdem::converge::print_report(&r));
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Sweep {
            scene,
            out,
            sets,
            jobs,
            threads,
            slurm,
            gather,
            reuse,
        }) => {
            let opts = psdem::sweep::SweepOptions {
                out,
                sets,
                jobs,
                threads,
                slurm,
                gather,
                reuse,
                exe: None,
            };
            let r = psdem::sweep::sweep(&scene, &opts)?;
            if slurm {
                println!(
                    "wrote {} ({} array tasks): submit it with sbatch",
                    r.written.display(),
                    r.runs
                );
                return Ok(ExitCode::SUCCESS);
            }
            println!(
                "{}: {} of {} run(s) gathered",
                r.written.display(),
                r.gathered,
                r.runs
            );
            if let Some(plot) = &r.plot {
                println!("{}: {} run(s) drawn", plot.display(), r.plotted);
            }
            if !r.failed.is_empty() {
                anyhow::bail!(
                    "{} run(s) failed: {} (their logs are DIR/<run>.log)",
                    r.failed.len(),
                    r.failed.join(", ")
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::StressTest { grains, steps }) => {
            let results = psdem::stress::stress_test(grains, steps);
            println!(
                "{:<36} {:>8} {:>10} {:>8}  outcome",
                "case", "seconds", "overlap/R", "ΔM/M0"
            );
            for r in &results {
                println!(
                    "{:<36} {:>8.1} {:>10.2e} {:>8.3}  {}{}",
                    r.name,
                    r.seconds,
                    r.max_overlap_ratio,
                    r.mass_loss,
                    if r.handled { "" } else { "NOT HANDLED: " },
                    r.outcome
                );
            }
            let ok = results.iter().filter(|r| r.handled).count();
            println!("stress-test: {ok} of {} cases handled", results.len());
            Ok(if ok == results.len() {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Some(Command::Presets) => {
            for p in psdem::scene::BUILT_IN {
                println!("{:<28}  {}", p.name, p.description());
            }
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Explore { scene, sets }) => explore(load(&scene, &sets)?),
        Some(Command::View { file }) => view(file),
        Some(Command::Compare {
            runs,
            out,
            names,
            friction,
        }) => {
            let opts = psdem::compare::CompareOptions {
                runs,
                names,
                out,
                friction,
            };
            let compared = psdem::compare::compare(&opts)?;
            let names: Vec<&str> = compared.iter().map(|r| r.name.as_str()).collect();
            println!(
                "wrote {} ({}); open it with psdem view {}",
                opts.out.display(),
                names.join(", "),
                opts.out.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Bands {
            dump,
            stage,
            reference,
            png,
            cells,
            strain_range,
        }) => {
            let range_ok = strain_range.is_finite() && strain_range > 0.0;
            if !range_ok || !(2..=4096).contains(&cells) {
                anyhow::bail!("--strain-range must be positive and --cells lie in 2..=4096");
            }
            let opts = psdem::remeasure::RemeasureOptions {
                dir: dump,
                stage,
                reference,
                png: png.clone(),
                cells,
                strain_range,
            };
            let r = psdem::remeasure::remeasure(&opts)?;
            print!("{}", psdem::remeasure::print(&r));
            if let Some(p) = png {
                println!("wrote {}", p.display());
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn protocol_name(s: &Scene) -> &'static str {
    if s.paper().is_some() {
        "paper"
    } else {
        "free run"
    }
}

#[cfg(feature = "viewer")]
fn default_job() -> Result<ExitCode> {
    explore(load("demo-2d", &[])?)
}

#[cfg(not(feature = "viewer"))]
fn default_job() -> Result<ExitCode> {
    let scene = load("demo-2d", &[])?;
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))
        .context("cannot install the Ctrl-C handler")?;
    let summary = psdem::runner::run(
        scene,
        &RunOptions {
            progress: true,
            ..Default::default()
        },
        &stop,
    )?;
    println!("{}", psdem::runner::summary_table(&summary));
    Ok(ExitCode::SUCCESS)
}

#[cfg(feature = "viewer")]
fn explore(scene: Scene) -> Result<ExitCode> {
    psdem::explore::explore_scene(scene)?;
    Ok(ExitCode::SUCCESS)
}

#[cfg(not(feature = "viewer"))]
fn explore(_scene: Scene) -> Result<ExitCode> {
    anyhow::bail!(
        "this psdem was built without the viewer (--no-default-features); rebuild with the default features to explore"
    )
}

#[cfg(feature = "viewer")]
fn view(file: Option<String>) -> Result<ExitCode> {
    match file {
        Some(f) if f.contains("://") => psdem::explore::view_url(&f)?,
        Some(f) => psdem::explore::view_file(std::path::Path::new(&f))?,
        None => psdem::explore::view_listen(psdem::record::DEFAULT_SERVE_PORT)?,
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(not(feature = "viewer"))]
fn view(_file: Option<String>) -> Result<ExitCode> {
    anyhow::bail!(
        "this psdem was built without the viewer (--no-default-features); rebuild with the default features to view recordings"
    )
}
