//! Per-grain and per-contact files at chosen stages (the scene's `[record] dump`, or
//! `psdem run --dump csv,vtk`), for analysis outside psdem (pandas, ParaView, …).
//!
//! Beside a run's `NAME.rrd` a [`Dumper`] writes, at every dumped stage `S` (six digits):
//!
//! | file | content |
//! |---|---|
//! | `NAME.dump/grains_S.csv` | one row per grain: [`GrainRow`] |
//! | `NAME.dump/contacts_S.csv` | one row per grain–grain contact (overlap > 0): [`ContactRow`] |
//! | `NAME.dump/grains_S.vtp` | VTK XML PolyData: grains as points (one vertex cell each) with the grain fields as point data |
//! | `NAME.dump/contacts_S.vtp` | VTK XML PolyData: the grain centres as points, one line (`VTK_LINE`) per contact with its forces as cell data |
//! | `NAME.dump/index.csv` | one row per dumped stage: stage, simulated time, ΔM/M0, grain and contact counts, the measured box (the walls' inner faces; a free surface's top at the packing's height) |
//! | `NAME.pvd` | a ParaView collection of every dumped stage's two `.vtp` files (parts 0 and 1), `timestep` = the stage number |
//!
//! Grains are named by their stable id ([`crate::world::Grains::id`]): a grain keeps its id
//! from the first stage to the last, through removals and checkpoints, so rows of different
//! stages join on it. Every number is written in full (shortest round-trip) precision, SI units.
//! Files are complete when the stage's call returns (the collection is rewritten atomically),
//! so an interrupted run leaves readable dumps of the stages it finished.

mod csv;
pub mod read;
mod vtk;

use std::io::Write;
use std::path::{Path, PathBuf};

pub use self::csv::{ContactRow, GrainRow};

use crate::math::Dim;
use crate::record::DumpFormat;
use crate::world::{GrainContact, World};

/// Where a dumped stage sits in the run.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StageInfo {
    /// Stage number (0 = the start of dissolution).
    pub stage: u64,
    /// Simulated time at the end of the stage (s).
    pub sim_time: f64,
    /// Mass loss ΔM/M0 at the end of the stage.
    pub mass_loss: f64,
}

/// The columns of `index.csv`: the box corners are always three numbers (z = 0 in 2D, where
/// the vertical is y).
pub const INDEX_HEADER: &str = "stage,sim_time_s,mass_loss,grains,contacts,\
box_lo_x_m,box_lo_y_m,box_lo_z_m,box_hi_x_m,box_hi_y_m,box_hi_z_m";

/// Writes the dumps of one run.
#[derive(Debug)]
pub struct Dumper {
    dir: PathBuf,
    pvd: PathBuf,
    csv: bool,
    vtk: bool,
    /// Stages written to the collection so far.
    written: Vec<StageInfo>,
}

impl Dumper {
    /// Dumps into `dir` (created) and, for VTK, the collection `pvd`, in `formats`.
    pub fn create(dir: &Path, pvd: &Path, formats: &[DumpFormat]) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let index = dir.join("index.csv");
        std::fs::write(&index, format!("{INDEX_HEADER}\n")).map_err(|e| named(&index, e))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            pvd: pvd.to_path_buf(),
            csv: formats.contains(&DumpFormat::Csv),
            vtk: formats.contains(&DumpFormat::Vtk),
            written: Vec::new(),
        })
    }

    /// A resumed run's dumper: the stages `written` to the collection and the index's text
    /// (`index.csv`) as a checkpoint saved them; the index is rewritten to that text, so the
    /// stages the interrupted run dumped after its checkpoint are dumped again, once.
    pub fn resume(
        dir: &Path,
        pvd: &Path,
        formats: &[DumpFormat],
        written: Vec<StageInfo>,
        index: &str,
    ) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let path = dir.join("index.csv");
        std::fs::write(&path, index).map_err(|e| named(&path, e))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            pvd: pvd.to_path_buf(),
            csv: formats.contains(&DumpFormat::Csv),
            vtk: formats.contains(&DumpFormat::Vtk),
            written,
        })
    }

    /// The stages written to the collection so far, and the index's text (for a checkpoint).
    pub fn state(&self) -> std::io::Result<(Vec<StageInfo>, String)> {
        Ok((
            self.written.clone(),
            std::fs::read_to_string(self.dir.join("index.csv"))?,
        ))
    }

    /// The folder of the per-stage files.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The file of `kind` (`grains`, `contacts`) at `stage` with extension `ext`.
    pub fn stage_file(&self, kind: &str, stage: u64, ext: &str) -> PathBuf {
        read::stage_file(&self.dir, kind, stage, ext)
    }

    /// Write the world's grains and contacts as they are now; `measured` is the box the
    /// stage's measurements use (its corners go to the index).
    pub fn dump<D: Dim>(
        &mut self,
        world: &World<D>,
        info: StageInfo,
        measured: (D::Vector, D::Vector),
    ) -> std::io::Result<()> {
        let contacts: Vec<GrainContact<D>> = world.grain_contacts(0.0);
        let g = &world.grains;
        if self.csv {
            let p = self.stage_file("grains", info.stage, "csv");
            whole(&p, csv::write_grains(&p, g))?;
            let p = self.stage_file("contacts", info.stage, "csv");
            whole(&p, csv::write_contacts(&p, g, &contacts))?;
        }
        if self.vtk {
            let p = self.stage_file("grains", info.stage, "vtp");
            whole(&p, vtk::write_grains(&p, g, info))?;
            let p = self.stage_file("contacts", info.stage, "vtp");
            whole(&p, vtk::write_contacts(&p, g, &contacts, info))?;
            self.written.push(info);
            if let Err(e) = self.write_collection() {
                self.written.pop();
                return Err(e);
            }
        }
        let path = self.dir.join("index.csv");
        let (lo, hi) = (D::to_xyz(measured.0), D::to_xyz(measured.1));
        let line = format!(
            "{},{},{},{},{},{},{},{},{},{},{}\n",
            info.stage,
            info.sim_time,
            info.mass_loss,
            g.len(),
            contacts.len(),
            lo[0],
            lo[1],
            lo[2],
            hi[0],
            hi[1],
            hi[2]
        );
        append_line(&path, &line).map_err(|e| named(&path, e))
    }

    /// Rewrite `NAME.pvd` (via a temporary file, so a reader never sees half of it).
    fn write_collection(&self) -> std::io::Result<()> {
        let base = self.pvd.parent().unwrap_or(Path::new(""));
        let rel = |kind: &str, stage: u64| {
            let f = self.stage_file(kind, stage, "vtp");
            f.strip_prefix(base).unwrap_or(&f).display().to_string()
        };
        let entries: Vec<(u64, String, String)> = self
            .written
            .iter()
            .map(|i| (i.stage, rel("grains", i.stage), rel("contacts", i.stage)))
            .collect();
        crate::protocol::write_atomically(&self.pvd, vtk::collection(&entries).as_bytes())
            .map_err(|e| named(&self.pvd, e))
    }
}

/// `e` with the file `path` named in its message (the kind kept).
fn named(path: &Path, e: std::io::Error) -> std::io::Error {
    std::io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

/// A stage file's write `result`: on failure the partial file is removed (a reader never
/// meets half a stage) and the error names it.
fn whole(path: &Path, result: std::io::Result<()>) -> std::io::Result<()> {
    result.map_err(|e| {
        std::fs::remove_file(path).ok();
        named(path, e)
    })
}

/// Append `line` to the file `path` whole, or cut the file back to where it was and fail.
fn append_line(path: &Path, line: &str) -> std::io::Result<()> {
    let mut f = std::fs::OpenOptions::new().append(true).open(path)?;
    let len = f.metadata()?.len();
    f.write_all(line.as_bytes()).inspect_err(|_| {
        // Best effort: the error is the write's.
        f.set_len(len).ok();
    })
}

#[cfg(test)]
mod tests;
