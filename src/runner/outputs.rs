//! The files of a run and the rule that keeps them: a run never overwrites an earlier run's
//! outputs unless asked to (`--force`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use crate::dump::Dumper;
use crate::scene::Scene;

/// The output files of a run, all named after the recording's stem `NAME`.
#[derive(Clone, Debug)]
pub struct Outputs {
    /// The recording, `NAME.rrd`.
    pub rrd: PathBuf,
    /// One row per stage, `NAME.metrics.csv`.
    pub metrics: PathBuf,
    /// The summary, `NAME.summary.json`.
    pub summary: PathBuf,
    /// The resolved scene, `NAME.scene.toml`.
    pub scene: PathBuf,
    /// The folder of the per-stage dumps, `NAME.dump/`.
    pub dump_dir: PathBuf,
    /// The ParaView collection of the VTK dumps, `NAME.pvd`.
    pub pvd: PathBuf,
    /// The state to resume from, `NAME.checkpoint` (`psdem run --resume`).
    pub checkpoint: PathBuf,
    /// The last stage's strain map with its shear bands drawn, `NAME.strain.png`.
    pub strain_png: PathBuf,
}

impl Outputs {
    /// Outputs for `out` (or `recordings/<name>.rrd`).
    pub fn new(scene: &Scene, out: Option<&Path>) -> Self {
        let rrd = out
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("recordings").join(format!("{}.rrd", scene.name)));
        let stem = rrd.with_extension("");
        let with = |ext: &str| PathBuf::from(format!("{}.{ext}", stem.display()));
        Self {
            metrics: with("metrics.csv"),
            summary: with("summary.json"),
            scene: with("scene.toml"),
            dump_dir: with("dump"),
            pvd: with("pvd"),
            checkpoint: with("checkpoint"),
            strain_png: with("strain.png"),
            rrd,
        }
    }

    /// The files (and the dump folder) that a run writing a recording (`record`) and dumps
    /// (`dump`) would write, in the order they are checked.
    fn planned(&self, record: bool, dump: bool) -> Vec<&Path> {
        let mut v = vec![
            self.metrics.as_path(),
            &self.summary,
            &self.scene,
            &self.checkpoint,
            &self.strain_png,
        ];
        if record {
            v.insert(0, &self.rrd);
        }
        if dump {
            v.push(&self.dump_dir);
            v.push(&self.pvd);
        }
        v
    }

    /// Make way for a run's outputs. Without `force`, an existing output is an error naming
    /// the file (nothing is touched); with it, they are replaced: the dump folder is emptied
    /// first so no stage of an earlier run is left in it. Also creates the output folder.
    pub fn prepare(&self, record: bool, dump: bool, force: bool) -> Result<()> {
        if let Some(dir) = self.rrd.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create the output folder {}", dir.display()))?;
        }
        // `symlink_metadata`: a dangling link is an existing output too.
        let taken: Vec<&Path> = self
            .planned(record, dump)
            .into_iter()
            .filter(|p| p.symlink_metadata().is_ok())
            .collect();
        if !force && let Some(first) = taken.first() {
            let more = match taken.len() {
                1 => String::new(),
                n => format!(" (and {} more of its outputs)", n - 1),
            };
            bail!(
                "{} already exists{more}: an earlier run's output is kept; pass --force to \
                 overwrite it, or choose another --out",
                first.display()
            );
        }
        if force && self.dump_dir.is_dir() {
            std::fs::remove_dir_all(&self.dump_dir)
                .with_context(|| format!("cannot clear {}", self.dump_dir.display()))?;
        }
        if force {
            // An earlier run's state to resume from and its later recording segments.
            let stale = std::iter::once(self.checkpoint.clone())
                .chain((1..).map(|k| self.segment(k)).take_while(|p| p.exists()));
            for p in stale.filter(|p| p.exists()).collect::<Vec<_>>() {
                std::fs::remove_file(&p)
                    .with_context(|| format!("cannot remove {}", p.display()))?;
            }
        }
        Ok(())
    }

    /// The recording's segment `k`: `NAME.rrd` for 0, then `NAME.partK.rrd` for the segments
    /// that runs resumed with `--resume` write (one recording id across them all).
    pub fn segment(&self, k: u32) -> PathBuf {
        if k == 0 {
            return self.rrd.clone();
        }
        let stem = self.rrd.with_extension("");
        PathBuf::from(format!("{}.part{k}.rrd", stem.display()))
    }

    /// Write the resolved scene (`NAME.scene.toml`).
    pub fn write_scene(&self, scene: &Scene) -> Result<()> {
        let text = crate::provenance::scene_toml(scene)
            .context("cannot write the resolved scene as TOML")?;
        crate::protocol::write_atomically(&self.scene, text.as_bytes())
            .with_context(|| format!("cannot write {}", self.scene.display()))
    }

    /// The dumper the scene's `[record] dump` asks for, if any.
    pub fn dumper(&self, scene: &Scene) -> Result<Option<Dumper>> {
        let formats = &scene.file.record.dump;
        if formats.is_empty() {
            return Ok(None);
        }
        Dumper::create(&self.dump_dir, &self.pvd, formats)
            .map(Some)
            .with_context(|| format!("cannot write the dumps in {}", self.dump_dir.display()))
    }
}

/// The first error of `results`, if any, with every later one added to its message (a full
/// disk fails every write after the first; the first names what failed first).
pub(super) fn first_of(results: impl IntoIterator<Item = Result<()>>) -> Result<()> {
    let mut errors = results.into_iter().filter_map(Result::err);
    let Some(first) = errors.next() else {
        return Ok(());
    };
    let mut said = vec![format!("{first:#}")];
    for e in errors {
        let text = format!("{e:#}");
        if !said.contains(&text) {
            said.push(text);
        }
    }
    let later = &said[1..];
    if later.is_empty() {
        return Err(first);
    }
    Err(anyhow::anyhow!(
        "{first:#} (then also: {})",
        later.join("; ")
    ))
}
