//! `psdem sweep`: a parameter study over lists of `--set` values. Every `--set key=v1,v2,…`
//! is an axis; the runs are the Cartesian product of the axes (the last axis varying fastest),
//! each a `psdem run` child process with its own outputs in the study's folder. The runs go a
//! few at a time on this machine (`--jobs`), or to a Slurm job array (`--slurm` writes the
//! script and exits; `--gather` later reads the finished runs back). Every run's
//! `summary.json` is gathered into one `sweep.csv`, and every run's K0, porosity and settlement
//! against ΔM/M0 are drawn in `sweep.svg`.
//!
//! The job machinery ([`jobs`]: the runs as child processes, a few at a time or as a Slurm
//! array) and the typed metrics reader ([`metrics_csv`]) are shared with `psdem converge`.

mod gather;
pub mod jobs;
pub(crate) mod metrics_csv;
mod plot;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

pub use gather::gather;
use jobs::{ArrayScript, Job, RunOptions, run_jobs};
pub use plot::{Curve, read_curves, svg_text};

use crate::protocol::checkpoint_path;
use crate::scene::{SceneArg, open_scene};

/// Options of a sweep.
#[derive(Clone, Debug, Default)]
pub struct SweepOptions {
    /// The study's folder.
    pub out: PathBuf,
    /// `key=v1,v2,…` axes (a single value is an axis of one: set for every run).
    pub sets: Vec<String>,
    /// Runs at a time (0 = one per core).
    pub jobs: usize,
    /// Threads of each run.
    pub threads: usize,
    /// Write the Slurm array script and stop.
    pub slurm: bool,
    /// Only gather the summaries of runs already made.
    pub gather: bool,
    /// Skip the runs whose finished outputs were made with the same arguments (their
    /// `run-NNN.cmd`): a sweep interrupted, or with a failed run, starts only what is missing.
    pub reuse: bool,
    /// The psdem executable the runs use (default: this one).
    pub exe: Option<PathBuf>,
}

/// One axis: a key and its values (TOML text, as `--set` takes them).
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// The dotted scene key.
    pub key: String,
    /// Its values.
    pub values: Vec<String>,
}

/// Split `key=v1,v2,…` into an axis; commas inside brackets, braces or quotes belong to a
/// value (`box.size=[0.02,0.02],[0.03,0.03]` has two values).
pub fn parse_axis(set: &str) -> Result<Axis> {
    let (key, list) = set
        .split_once('=')
        .with_context(|| format!("--set {set}: expected key=v1,v2,…"))?;
    let (mut values, mut depth, mut quote, mut cur) = (Vec::new(), 0i32, false, String::new());
    for c in list.chars() {
        match c {
            '"' => quote = !quote,
            '[' | '{' if !quote => depth += 1,
            ']' | '}' if !quote => depth -= 1,
            ',' if !quote && depth == 0 => {
                values.push(std::mem::take(&mut cur).trim().to_owned());
                continue;
            }
            _ => {}
        }
        cur.push(c);
    }
    values.push(cur.trim().to_owned());
    if key.trim().is_empty() || values.iter().any(String::is_empty) {
        bail!("--set {set}: an empty key or value");
    }
    Ok(Axis {
        key: key.trim().to_owned(),
        values,
    })
}

/// The Cartesian product of the axes: one list of `key=value` per run, the last axis fastest.
pub fn product(axes: &[Axis]) -> Vec<Vec<String>> {
    axes.iter().fold(vec![Vec::new()], |runs, axis| {
        runs.iter()
            .flat_map(|r| {
                axis.values.iter().map(move |v| {
                    let mut r = r.clone();
                    r.push(format!("{}={v}", axis.key));
                    r
                })
            })
            .collect()
    })
}

/// One run of a sweep.
#[derive(Clone, Debug)]
pub struct SweepRun {
    /// Its process: name `run-000`, … (the stem of its files), arguments, log, checkpoint.
    pub job: Job,
    /// Its overrides.
    pub sets: Vec<String>,
    /// The values of the axes with more than one value (`dissolution.alpha=1e-6,
    /// protocol.hr=0`), or its name when no axis varies: its label in the plot.
    pub label: String,
    /// Its summary.
    pub summary: PathBuf,
    /// Its per-stage metrics.
    pub metrics: PathBuf,
    /// Its finished outputs are kept instead of running it (`--reuse`).
    pub reuse: bool,
}

/// A planned sweep.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The axes.
    pub axes: Vec<Axis>,
    /// The runs.
    pub runs: Vec<SweepRun>,
    /// The executable.
    pub exe: PathBuf,
}

/// Plan the runs: every combination must make a valid scene (an error names the first that
/// does not).
pub fn plan(scene: &str, opts: &SweepOptions) -> Result<Plan> {
    let axes = opts
        .sets
        .iter()
        .map(|s| parse_axis(s))
        .collect::<Result<Vec<_>>>()?;
    let found = SceneArg::find(scene)?;
    let child_scene = found.for_child();
    let exe = match &opts.exe {
        Some(p) => p.clone(),
        None => std::env::current_exe().context("cannot find the psdem executable")?,
    };
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create {}", opts.out.display()))?;
    let dir = std::path::absolute(&opts.out)
        .with_context(|| format!("cannot resolve {}", opts.out.display()))?;
    let threads = opts.threads.max(1).to_string();
    let mut runs = Vec::new();
    for (k, sets) in product(&axes).into_iter().enumerate() {
        let name = format!("run-{k:03}");
        let s = open_scene(&child_scene, &sets)
            .with_context(|| format!("{name} ({}) is not a valid scene", sets.join(" ")))?;
        let swept: Vec<&str> = axes
            .iter()
            .zip(&sets)
            .filter(|(a, _)| a.values.len() > 1)
            .map(|(_, set)| set.as_str())
            .collect();
        let rrd = dir.join(format!("{name}.rrd"));
        let mut args: Vec<String> = ["run", &child_scene, "--out", &rrd.display().to_string()]
            .into_iter()
            .chain(["--no-record", "--quiet", "--force", "--threads", &threads])
            .map(str::to_owned)
            .collect();
        for set in &sets {
            args.extend(["--set".to_owned(), set.clone()]);
        }
        let (summary, metrics) = (
            dir.join(format!("{name}.summary.json")),
            dir.join(format!("{name}.metrics.csv")),
        );
        let cmd_file = dir.join(format!("{name}.cmd"));
        let cmd = format!("{}\n", jobs::command_line(&args));
        let reuse = opts.reuse && jobs::reusable(&cmd_file, &cmd, &summary, &metrics);
        if !opts.gather {
            jobs::write_command(&cmd_file, &cmd)?;
        }
        runs.push(SweepRun {
            job: Job {
                what: format!("{name} ({})", sets.join(" ")),
                log: dir.join(format!("{name}.log")),
                checkpoint: s.paper().is_some().then(|| checkpoint_path(&s)),
                args,
                name: name.clone(),
            },
            label: if swept.is_empty() {
                name.clone()
            } else {
                swept.join(", ")
            },
            summary,
            metrics,
            reuse,
            sets,
        });
    }
    Ok(Plan { axes, runs, exe })
}

/// The runs' jobs, in run order.
pub fn jobs(plan: &Plan) -> Vec<Job> {
    plan.runs.iter().map(|r| r.job.clone()).collect()
}

/// The Slurm array script: task `i` runs `run-i`; `--cpus-per-task` sets the run's threads.
pub fn slurm_script(plan: &Plan, dir: &Path, scene: &str) -> String {
    let comment = [
        format!(
            "psdem sweep of {scene}: one array task per run; submit with `sbatch {}`,",
            dir.join("sweep.sbatch").display()
        ),
        format!(
            "then gather with `psdem sweep {scene} --out {} --gather` and the same --set lists.",
            dir.display()
        ),
    ];
    let spec = ArrayScript {
        job_name: "psdem-sweep",
        comment: &comment,
        dir,
    };
    jobs::slurm_script(&plan.exe, &jobs(plan), &spec)
}

/// Run every run, `parallel` at a time; a failed run does not stop the others. A run whose
/// packing checkpoint another run forms waits until it exists (or that run has ended), so a
/// packing is formed once. Returns the failed runs' names; their messages (with the end of
/// their logs) go to stderr.
pub fn run_local(plan: &Plan, parallel: usize) -> Vec<String> {
    let order: Vec<usize> = (0..plan.runs.len())
        .filter(|&i| !plan.runs[i].reuse)
        .collect();
    let opts = RunOptions {
        command: "sweep",
        parallel,
        quiet: false,
        stop_on_failure: false,
    };
    let outcome = run_jobs(&plan.exe, &jobs(plan), &order, opts);
    for f in &outcome.failures {
        eprintln!("sweep: {}", f.message);
    }
    outcome
        .failures
        .iter()
        .map(|f| plan.runs[f.index].job.name.clone())
        .collect()
}

/// What a sweep did.
#[derive(Debug)]
pub struct SweepReport {
    /// Runs planned.
    pub runs: usize,
    /// Runs with a summary in `sweep.csv`.
    pub gathered: usize,
    /// Runs that failed.
    pub failed: Vec<String>,
    /// The file written: `sweep.csv`, or the Slurm script.
    pub written: PathBuf,
    /// The comparison plot (`sweep.svg`; none with `--slurm`).
    pub plot: Option<PathBuf>,
    /// Runs drawn in it (those with a readable metrics file).
    pub plotted: usize,
}

/// Plan, then run locally and gather, or write the Slurm script, or only gather.
pub fn sweep(scene: &str, opts: &SweepOptions) -> Result<SweepReport> {
    let plan = plan(scene, opts)?;
    let dir = std::path::absolute(&opts.out)?;
    let runs = plan.runs.len();
    if opts.slurm {
        let script = dir.join("sweep.sbatch");
        std::fs::write(&script, slurm_script(&plan, &dir, scene))
            .with_context(|| format!("cannot write {}", script.display()))?;
        return Ok(SweepReport {
            runs,
            gathered: 0,
            failed: Vec::new(),
            written: script,
            plot: None,
            plotted: 0,
        });
    }
    let failed = if opts.gather {
        Vec::new()
    } else {
        let jobs = match opts.jobs {
            0 => crate::threads::available(),
            j => crate::threads::capped(j, "--jobs"),
        };
        let reused = plan.runs.iter().filter(|r| r.reuse).count();
        eprintln!(
            "sweep: {runs} run(s) ({reused} reused), {jobs} at a time; logs in {}",
            dir.display()
        );
        run_local(&plan, jobs)
    };
    let written = dir.join("sweep.csv");
    let gathered = gather(&plan, &written)?;
    let (curves, missing) = read_curves(&plan);
    let plot = dir.join("sweep.svg");
    std::fs::write(&plot, svg_text(scene, &curves, &missing))
        .with_context(|| format!("cannot write {}", plot.display()))?;
    Ok(SweepReport {
        runs,
        gathered,
        failed,
        written,
        plot: Some(plot),
        plotted: curves.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_split_at_top_level_commas_and_multiply_out() {
        let a = parse_axis("dissolution.alpha=1e-6, 2e-6,4e-6").unwrap();
        assert_eq!(a.key, "dissolution.alpha");
        assert_eq!(a.values, ["1e-6", "2e-6", "4e-6"]);
        let b = parse_axis("box.size=[0.02,0.02],[0.03, 0.03]").unwrap();
        assert_eq!(b.values, ["[0.02,0.02]", "[0.03, 0.03]"]);
        let c = parse_axis(r#"record.dump=["csv","vtk"]"#).unwrap();
        assert_eq!(c.values, [r#"["csv","vtk"]"#]);
        assert!(parse_axis("protocol.hr=0,").is_err());
        assert!(parse_axis("nokey").is_err());
        let hr = parse_axis("protocol.hr=0,0.8").unwrap();
        let runs = product(&[a, hr]);
        assert_eq!(runs.len(), 6);
        assert_eq!(runs[0], ["dissolution.alpha=1e-6", "protocol.hr=0"]);
        assert_eq!(runs[1], ["dissolution.alpha=1e-6", "protocol.hr=0.8"]);
        assert_eq!(runs[5], ["dissolution.alpha=4e-6", "protocol.hr=0.8"]);
        assert_eq!(product(&[]), vec![Vec::<String>::new()]);
    }
}
