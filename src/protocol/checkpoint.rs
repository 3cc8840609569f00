//! Checkpoints of the compacted packing, so that runs differing only in dissolution settings
//! (α, β, HR, stage size, target, zero lateral strain ↔ free surface, recording) skip
//! formation and compaction.
//!
//! The cache key is a 64-bit FNV-1a hash of psdem's version, of [`PACKING_REVISION`], and of
//! every scene value that
//! shapes the compacted packing: `dim`, `seed`, `[grains]` (and a CSV file's contents),
//! `[material]`, `[box]`, `[time]` and the protocol's compaction settings (stress, growth,
//! damping, tolerances, step cap, and whether compaction is isotropic). Checkpoints live in
//! `recordings/cache/<key>.json` (or `$PSDEM_CACHE`), one JSON file each; delete the
//! folder to clear the cache. Several runs may share a cache at once: the first to need a
//! packing holds the entry's [`CacheLock`] while it forms it, the others wait and read it, and
//! every write goes through a temporary file of its own ([`write_atomically`]). Restoring a checkpoint continues bit for bit as the run that wrote
//! it would have.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::math::Dim;
use crate::scene::{Boundary, GrainsSpec, Scene};
use crate::world::{WallMode, World};

/// A saved compacted packing.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The cache key it was saved under.
    pub key: String,
    /// Dimension.
    pub dim: u8,
    // Every float is stored as its IEEE-754 bit pattern: JSON integers round-trip exactly, so a
    // restored run continues bit for bit.
    id: Vec<u32>,
    pos: Vec<[u64; 3]>,
    vel: Vec<[u64; 3]>,
    omega: Vec<[u64; 3]>,
    radius: Vec<u64>,
    radius0: Vec<u64>,
    pair_i: Vec<u32>,
    pair_j: Vec<u32>,
    pair_ft: Vec<[u64; 3]>,
    // The contact radius of each pair's last step in contact (Hertz–Mindlin's tangential
    // rescale). Absent from a checkpoint written before it was kept: only a checkpoint of a law
    // that keeps none can be such (the key of a Hertz–Mindlin scene changed with the rescale's
    // parameter), so absent reads as zeros.
    #[serde(default)]
    pair_a_prev: Vec<u64>,
    wall_pairs: Vec<(u32, u32)>,
    wall_ft: Vec<[u64; 3]>,
    #[serde(default)]
    wall_a_prev: Vec<u64>,
    walls: Vec<(u64, u64, WallMode)>,
    force: Vec<[u64; 3]>,
    torque: Vec<[u64; 3]>,
    sum_fn: Vec<u64>,
    pair_fn: Vec<u64>,
    wall_fn: Vec<u64>,
    wall_state: Vec<(u64, u64, usize)>,
    dt: u64,
    time: u64,
    steps: u64,
}

fn b3(v: [f64; 3]) -> [u64; 3] {
    v.map(f64::to_bits)
}
fn f3(v: [u64; 3]) -> [f64; 3] {
    v.map(f64::from_bits)
}
fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}
fn floats(v: &[u64]) -> Vec<f64> {
    v.iter().map(|&x| f64::from_bits(x)).collect()
}

/// `v` as floats, or `n` zeros when `v` is empty (a field absent from an older checkpoint).
fn floats_or_zeros(v: &[u64], n: usize) -> Vec<f64> {
    if v.is_empty() {
        vec![0.0; n]
    } else {
        floats(v)
    }
}

fn fnv1a(bytes: &[u8], mut h: u64) -> u64 {
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    h
}

/// Bumped whenever the code that forms and compacts a packing changes its result (grain order,
/// force summation order, formation protocol), so that stale checkpoints are never reused.
pub const PACKING_REVISION: u32 = 5;

/// The cache key of a scene's compacted packing (see the module documentation).
pub fn checkpoint_key(scene: &Scene) -> String {
    let f = &scene.file;
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut feed = |s: String| h = fnv1a(s.as_bytes(), fnv1a(b"|", h));
    feed(format!("{}|{PACKING_REVISION}", env!("CARGO_PKG_VERSION")));
    feed(format!("{}|{}", f.dim, f.seed));
    feed(format!("{:?}", f.grains));
    if let GrainsSpec::Csv { path } = &f.grains {
        feed(std::fs::read_to_string(scene.resolve(path)).unwrap_or_default());
    }
    feed(format!("{:?}|{:?}|{:?}", f.material, f.domain, f.time));
    if let Some(p) = scene.paper() {
        feed(format!(
            "{}|{}|{}|{}|{}|{}|{}|{}",
            p.stress,
            p.growth_steps,
            p.relax_damping,
            p.tolerance,
            p.inertial_limit,
            p.max_steps,
            p.stress_tolerance,
            p.boundary == Boundary::Isotropic
        ));
    }
    format!("{h:016x}")
}

/// Where a scene's checkpoint lives.
pub fn checkpoint_path(scene: &Scene) -> PathBuf {
    let dir = std::env::var_os("PSDEM_CACHE")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("recordings/cache"));
    // Named by the key alone, so presets that differ only in dissolution settings share it.
    dir.join(format!("{}.json", checkpoint_key(scene)))
}

impl Checkpoint {
    /// Capture a world.
    pub fn capture<D: Dim>(world: &World<D>, key: String) -> Self {
        let g = &world.grains;
        Self {
            key,
            dim: D::DIM as u8,
            id: g.id.clone(),
            pos: g.pos.iter().map(|&v| b3(D::to_xyz(v))).collect(),
            vel: g.vel.iter().map(|&v| b3(D::to_xyz(v))).collect(),
            omega: g.omega.iter().map(|&w| b3(D::ang_to_xyz(w))).collect(),
            radius: bits(&g.radius),
            radius0: bits(&g.radius0),
            pair_i: world.pairs.i.clone(),
            pair_j: world.pairs.j.clone(),
            pair_ft: world.pairs.ft.iter().map(|&v| b3(D::to_xyz(v))).collect(),
            pair_a_prev: bits(&world.pairs.a_prev),
            wall_pairs: world.wall_pairs.clone(),
            wall_ft: world.wall_ft.iter().map(|&v| b3(D::to_xyz(v))).collect(),
            wall_a_prev: bits(&world.wall_a_prev),
            walls: world
                .walls
                .iter()
                .map(|w| (w.position.to_bits(), w.velocity.to_bits(), w.mode))
                .collect(),
            force: g.force.iter().map(|&v| b3(D::to_xyz(v))).collect(),
            torque: g.torque.iter().map(|&w| b3(D::ang_to_xyz(w))).collect(),
            sum_fn: bits(&g.sum_fn),
            pair_fn: bits(&world.pairs.fn_),
            wall_fn: bits(&world.wall_fn),
            wall_state: world
                .walls
                .iter()
                .map(|w| (w.force.to_bits(), w.stiffness.to_bits(), w.contacts))
                .collect(),
            dt: world.dt.to_bits(),
            time: world.time.to_bits(),
            steps: world.steps,
        }
    }

    /// Put the saved state into a world built from the same scene.
    pub fn restore<D: Dim>(&self, world: &mut World<D>) -> Result<(), String> {
        if self.dim as usize != D::DIM || self.walls.len() != world.walls.len() {
            return Err("the checkpoint does not match the scene (dimension or walls)".into());
        }
        let n = self.pos.len();
        let lens = [
            self.vel.len(),
            self.omega.len(),
            self.radius.len(),
            self.radius0.len(),
            self.id.len(),
            self.force.len(),
            self.torque.len(),
            self.sum_fn.len(),
        ];
        let np = self.pair_i.len();
        if lens.iter().any(|&l| l != n)
            || [self.pair_j.len(), self.pair_ft.len(), self.pair_fn.len()]
                .iter()
                .any(|&l| l != np)
            || ![0, np].contains(&self.pair_a_prev.len())
            || self.wall_ft.len() != self.wall_pairs.len()
            || ![0, self.wall_pairs.len()].contains(&self.wall_a_prev.len())
            || self.wall_fn.len() != self.wall_pairs.len()
            || self.wall_state.len() != self.walls.len()
        {
            return Err("the checkpoint is inconsistent (array lengths differ)".into());
        }
        if self
            .pair_i
            .iter()
            .chain(&self.pair_j)
            .any(|&k| k as usize >= n)
            || self
                .wall_pairs
                .iter()
                .any(|&(k, w)| k as usize >= n || w as usize >= self.walls.len())
        {
            return Err("the checkpoint is inconsistent (contact indices out of range)".into());
        }
        let density = world.material.density;
        let mut g = crate::world::Grains::<D>::default();
        for k in 0..n {
            g.push(
                D::from_xyz(f3(self.pos[k])),
                f64::from_bits(self.radius[k]),
                density,
                false,
            );
            g.id[k] = self.id[k];
            g.vel[k] = D::from_xyz(f3(self.vel[k]));
            g.omega[k] = D::ang_from_xyz(f3(self.omega[k]));
            g.radius0[k] = f64::from_bits(self.radius0[k]);
            g.force[k] = D::from_xyz(f3(self.force[k]));
            g.torque[k] = D::ang_from_xyz(f3(self.torque[k]));
            g.sum_fn[k] = f64::from_bits(self.sum_fn[k]);
        }
        world.grains = g;
        world.pairs = Default::default();
        world.pairs.i = self.pair_i.clone();
        world.pairs.j = self.pair_j.clone();
        world.pairs.ft = self.pair_ft.iter().map(|&v| D::from_xyz(f3(v))).collect();
        world.pairs.a_prev = floats_or_zeros(&self.pair_a_prev, np);
        world.wall_pairs = self.wall_pairs.clone();
        world.wall_ft = self.wall_ft.iter().map(|&v| D::from_xyz(f3(v))).collect();
        world.wall_a_prev = floats_or_zeros(&self.wall_a_prev, self.wall_pairs.len());
        world.pairs.fn_ = floats(&self.pair_fn);
        world.wall_fn = floats(&self.wall_fn);
        for ((w, &(p, v, m)), &(f, k, c)) in world
            .walls
            .iter_mut()
            .zip(&self.walls)
            .zip(&self.wall_state)
        {
            w.position = f64::from_bits(p);
            w.velocity = f64::from_bits(v);
            w.mode = m;
            w.force = f64::from_bits(f);
            w.stiffness = f64::from_bits(k);
            w.contacts = c;
        }
        world.dt = f64::from_bits(self.dt);
        world.time = f64::from_bits(self.time);
        world.steps = self.steps;
        // Forces are those of the saved step; the next step rebuilds the neighbour list (the
        // contact history carries over), so the run continues as the original would have.
        world.invalidate_neighbours();
        Ok(())
    }

    /// Write to `path` (creating its folder) atomically: see [`write_atomically`].
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        write_atomically(
            path,
            &serde_json::to_vec(self).map_err(std::io::Error::other)?,
        )
    }

    /// Read from `path`: `None` if absent or saved under another key, an error if it cannot
    /// be read or decoded.
    pub fn load(path: &Path, key: &str) -> Result<Option<Self>, String> {
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e.to_string()),
        };
        let c: Checkpoint = serde_json::from_slice(&bytes).map_err(|e| e.to_string())?;
        Ok((c.key == key).then_some(c))
    }
}

/// Write `bytes` to `path` (creating its folder) so that no reader ever sees part of them: into
/// a temporary file of a unique name in the same folder, synced, then renamed over `path`.
/// Several processes writing the same path at once each write their own temporary file, and
/// `path` ends as one of their complete files.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir)?;
    let name = path
        .file_name()
        .map_or("file".into(), |n| n.to_string_lossy());
    let prefix = format!(".{name}.");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    // Readable by all as a plain file would be (a temporary file is private by default).
    #[cfg(unix)]
    builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644));
    let mut tmp = builder.tempfile_in(dir)?;
    // Through the file itself: the temporary file's own writer would add its made-up name to
    // the error (the caller names the file meant).
    std::io::Write::write_all(tmp.as_file_mut(), bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// An exclusive lock on one cache entry, held by the run that forms its packing: other runs of
/// the same packing wait in [`CacheLock::acquire`] until it is released (the holder saved the
/// packing, finished, failed or died: the system releases the lock of a dead process), then
/// read the packing instead of forming it again. The lock is `<key>.lock` beside the
/// checkpoint, an empty file that stays (removing it would race with a waiting run).
///
/// Within one process a lock already held is not waited for (the explorer starts a new session
/// before it drops the one it replaces, which may hold the same entry): [`CacheLock::acquire`]
/// then returns no lock, and the atomic writes keep the entry whole.
#[derive(Debug)]
pub struct CacheLock {
    _file: std::fs::File,
    path: PathBuf,
}

/// The cache locks this process holds.
static HELD: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

fn held() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    HELD.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Drop for CacheLock {
    fn drop(&mut self) {
        held().retain(|p| p != &self.path);
    }
}

impl CacheLock {
    /// Take the lock of the cache entry `checkpoint`, waiting while another process holds it.
    /// Returns the lock (`None` when this process holds it already) and, when it had to wait,
    /// for how long.
    pub fn acquire(
        checkpoint: &Path,
    ) -> std::io::Result<(Option<Self>, Option<std::time::Duration>)> {
        let path = checkpoint.with_extension("lock");
        if held().contains(&path) {
            return Ok((None, None));
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)?;
        let waited = match file.try_lock() {
            Ok(()) => None,
            Err(std::fs::TryLockError::WouldBlock) => {
                let t = std::time::Instant::now();
                file.lock()?;
                Some(t.elapsed())
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(e),
        };
        held().push(path.clone());
        Ok((Some(Self { _file: file, path }), waited))
    }
}
