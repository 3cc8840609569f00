//! Error against run time (`psdem converge SCENE --out DIR`): a work–precision study of the
//! accuracy settings of a scene.
//!
//! The scene runs at a ladder of settings, one factor at a time away from a fine
//! **reference**, see [`Ladder`]. For a scene with the continuous scheme (every preset) the
//! knob is the inertial target I*, and every row but the seeds dissolves the scene's own
//! packing:
//!
//! | row | scheme | I* | time step | seed |
//! |---|---|---|---|---|
//! | `reference` | continuous | I*/4 (quick: I*/2) | scene | scene |
//! | `target_x1`, `target_x2`, `target_x4` (quick: ×1, ×4) | continuous | × scene I* | scene | scene |
//! | `dt_x1.6` (full ladder only) | continuous | I*/4 | × scene fraction (capped) | scene |
//! | `staged` | staged, at the scene's α, tolerance and `shrink_steps` | — | scene | scene |
//! | `no_equilibrate` (or `equilibrate`) | continuous with `dissolution.equilibrate` flipped | scene I* | scene | scene |
//! | `seed+1`, `seed+2` (quick: one) | continuous | as the reference | scene | scene + k |
//!
//! For a staged scene the ladder is (α/4, tolerance/2, time-step fraction/2 of the scene's
//! values by default, and a `continuous` row at the scene's I*):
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
//! Each run is an independent `psdem run … --no-record --threads 1` process, a job of the study
//! job runner that `psdem sweep` uses too (`crate::sweep::jobs`): `jobs` at a time here, or one
//! Slurm array task each ([`write_slurm_script`] writes `DIR/converge.sbatch`, and
//! [`ConvergeOptions::gather`] then analyses the finished runs without starting any).
//! `DIR/commands.txt` lists every command, and with [`ConvergeOptions::reuse`] finished runs are
//! read instead of rerun. Runs that share a compacted-packing checkpoint (the α rows and the
//! reference) wait for its first writer.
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
//! arguments); with `--slurm`, `converge.sbatch` instead of the analysis.

mod analysis;
mod jobs;
mod ladder;
mod plot;
mod results;
#[cfg(test)]
mod test_support;
mod writers;

use std::path::PathBuf;

use anyhow::{Result, ensure};

pub use crate::svg::LogAxis;
pub use analysis::{
    ConvergeReport, ConvergeRow, ErrorSet, ROUNDING, analyse, band_error, below_scatter, cheapest,
    clean_curve, curve_errors, interpolate, mass_loss_grid, on_grid, seed_scatter,
};
pub use jobs::{Plan, PlannedRun, RunFiles, plan};
pub use ladder::{Base, Factor, Ladder, Setting, plan_ladder};
pub use plot::svg_text;
pub use results::{RunData, parse_run};
pub use writers::{CSV_HEADER, csv_text, markdown_table, print_report, write_outputs};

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
    /// Start no run: every setting's outputs must be in DIR, made with the same arguments
    /// (after the Slurm array of [`write_slurm_script`], or `commands.txt` run by hand).
    pub gather: bool,
}

/// Run a study and write its outputs (see the module docs); a failing run is an error naming
/// its setting with the tail of its output, and the finished runs' files stay in DIR.
pub fn converge(scene: &str, opts: &ConvergeOptions) -> Result<ConvergeReport> {
    let plan = plan(scene, opts)?;
    if opts.gather {
        let missing: Vec<String> = plan
            .runs
            .iter()
            .enumerate()
            .filter(|(_, r)| !r.reuse)
            .map(|(k, r)| format!("{} (array task {k})", r.setting.name))
            .collect();
        ensure!(
            missing.is_empty(),
            "--gather: {} of {} setting(s) have no finished outputs made with these arguments in {}: {}; run them (converge.sbatch, commands.txt) or leave out --gather",
            missing.len(),
            plan.runs.len(),
            opts.out.display(),
            missing.join(", ")
        );
    } else {
        let jobs = if opts.jobs > 0 {
            crate::threads::capped(opts.jobs, "--jobs")
        } else {
            crate::threads::available()
        };
        jobs::run_all(&plan, jobs, opts.quiet)?;
    }
    let (settings, runs) = results::read_runs(&plan)?;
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

/// Plan the study and write `DIR/converge.sbatch`, a Slurm job array with one task per
/// setting, instead of running it; `--gather` then analyses the finished runs. Returns the
/// script and the number of tasks.
pub fn write_slurm_script(scene: &str, opts: &ConvergeOptions) -> Result<(PathBuf, usize)> {
    let plan = plan(scene, opts)?;
    let dir = std::path::absolute(&opts.out).unwrap_or_else(|_| opts.out.clone());
    Ok((jobs::write_slurm(&plan, &dir, scene)?, plan.runs.len()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::converge::test_support::close;
    use std::path::Path;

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
scheme = "staged"
alpha = 1.5e-5
"#;

    /// The quick study of [`TINY`] into `out` with the runs made by `exe`.
    #[cfg(unix)]
    fn study_options(out: &Path, exe: PathBuf, reuse: bool) -> ConvergeOptions {
        ConvergeOptions {
            out: out.to_path_buf(),
            sets: vec!["dissolution.target_mass_loss=0.1".into()],
            jobs: 2,
            quick: true,
            reuse,
            exe: Some(exe),
            quiet: true,
            gather: false,
            // The staged ladder alone: the stand-in's figures are for its rows.
            ladder: Ladder {
                staged_row: false,
                ..Ladder::default()
            },
        }
    }

    /// The rows, errors, cheapest choice and cost of the study made by the good stand-in.
    #[cfg(unix)]
    fn check_rows(r: &ConvergeReport) {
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
            print_report(r)
        );
        let reference = &r.rows[0].run;
        assert!(
            close(reference.wall_time_s, 27.0 * 1e-6 / (5e-4 * 0.125)),
            "{reference:?}"
        );
        assert_eq!(reference.particle_steps, 27 * 100 * 200);
    }

    /// The files of the study in `out`: every output, the recording's content, the CSV rows
    /// and the command list.
    #[cfg(unix)]
    fn check_outputs(out: &Path) {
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
    }

    /// A failing run names its setting and the end of its output; finished files stay.
    #[cfg(unix)]
    fn check_failures(scene: &Path, out: &Path, bad: PathBuf, broken: PathBuf, missing: PathBuf) {
        for f in std::fs::read_dir(out).expect("list") {
            let p = f.expect("entry").path();
            if p.extension().is_some_and(|e| e == "json") {
                std::fs::remove_file(p).expect("remove");
            }
        }
        let opts1 = ConvergeOptions {
            jobs: 1,
            ..study_options(out, bad, false)
        };
        let e = converge(scene.to_str().unwrap(), &opts1).expect_err("seed+1 fails");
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
        let e = converge(scene.to_str().unwrap(), &study_options(out, broken, false))
            .expect_err("the reference fails");
        assert!(
            format!("{e:#}").contains("setting `reference` failed"),
            "{e:#}"
        );
        let e = converge(scene.to_str().unwrap(), &study_options(out, missing, false))
            .expect_err("no such executable");
        assert!(format!("{e:#}").contains("cannot start"), "{e:#}");
    }

    /// The Slurm path: `converge.sbatch` run task by task as Slurm does, then `gather`, gives
    /// the study `expected` (a gather before the tasks names the settings it lacks).
    #[cfg(unix)]
    fn check_slurm(scene: &Path, out: &Path, exe: PathBuf, expected: &ConvergeReport) {
        let opts = study_options(out, exe, false);
        let (script, tasks) = write_slurm_script(scene.to_str().unwrap(), &opts).expect("script");
        assert_eq!(tasks, 5);
        assert_eq!(script, out.join("converge.sbatch"));
        let body = std::fs::read_to_string(&script).expect("script text");
        assert!(body.contains("#SBATCH --array=0-4"), "{body}");
        assert!(
            !out.join("reference.summary.json").exists(),
            "--slurm runs nothing"
        );
        let gather = ConvergeOptions {
            gather: true,
            ..opts
        };
        let e = converge(scene.to_str().unwrap(), &gather).expect_err("nothing ran yet");
        assert!(
            format!("{e:#}").contains("5 of 5 setting(s)")
                && format!("{e:#}").contains("reference (array task 0)"),
            "{e:#}"
        );
        for task in 0..tasks {
            let o = std::process::Command::new("bash")
                .arg(&script)
                .env("SLURM_ARRAY_TASK_ID", task.to_string())
                .env("SLURM_CPUS_PER_TASK", "2")
                .output()
                .expect("bash");
            assert!(o.status.success(), "task {task}: {o:?}");
        }
        let r = converge(scene.to_str().unwrap(), &gather).expect("gathered");
        assert!(r.rows.iter().all(|x| x.run.reused));
        assert_eq!(
            r.rows.iter().map(|x| x.err).collect::<Vec<_>>(),
            expected.rows.iter().map(|x| x.err).collect::<Vec<_>>()
        );
        check_outputs(out);
    }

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
        let good = fake_psdem(&dir, "good.sh", None);
        let bad = fake_psdem(&dir, "bad.sh", Some(8));
        let broken = fake_psdem(&dir, "broken.sh", Some(7));

        let r = converge(
            scene.to_str().unwrap(),
            &study_options(&out, good.clone(), false),
        )
        .expect("the study runs");
        check_rows(&r);
        check_outputs(&out);

        // Every output is there with the same arguments: nothing runs, even with a failing exe.
        let again = converge(
            scene.to_str().unwrap(),
            &study_options(&out, broken.clone(), true),
        )
        .expect("all reused");
        assert!(again.rows.iter().all(|x| x.run.reused));
        assert_eq!(
            again.rows.iter().map(|x| x.err).collect::<Vec<_>>(),
            r.rows.iter().map(|x| x.err).collect::<Vec<_>>()
        );

        check_slurm(&scene, &dir.join("slurm"), good, &r);
        check_failures(&scene, &out, bad, broken, dir.join("missing-exe"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
