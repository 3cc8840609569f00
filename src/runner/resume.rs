//! Checkpoints of a run in progress, and `psdem run --resume`.
//!
//! During dissolution a run writes `NAME.checkpoint` beside its outputs: every
//! `--checkpoint-every N` stages, every `--checkpoint-minutes M` of wall time (default 10), and
//! when it is interrupted (Ctrl-C, `--stop-at-stage`). The file holds everything the run needs
//! to go on as if it had never stopped:
//!
//! - the protocol and its world ([`ProtocolState`]: grains, walls with their servo state, the
//!   pair list with its tangential springs and contact history, the scheme's state, counters);
//! - the outputs so far: the metrics file's text, the dump index and collection, the summary,
//!   the recording's id, segment number and colour ranges, which stage was last reported, and
//!   the wall time used;
//! - what it was made from: psdem's version and commit, and the resolved scene.
//!
//! `psdem run SCENE --resume` (same `--out`) checks the scene against the saved one (any key
//! but `time.threads` differing is an error naming the keys), rewrites the metrics file and the
//! dump index to the checkpoint's rows (rows of stages after the checkpoint are computed
//! again, identically), records into the next segment `NAME.partK.rrd` of the same recording
//! id, and continues: the metrics rows, the summary and the final state equal an uninterrupted
//! run's, bit for bit (wall-clock columns aside). A finished run deletes its checkpoint.
//!
//! The file is `psdemCK1`, an FNV-1a 64 checksum of the rest, and the state as MessagePack
//! (every `f64` stored as its 8 bytes); it is written to a temporary file in the same folder
//! and renamed over the old one, so a crash never leaves half a checkpoint.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use serde::{Deserialize, Serialize};

use super::Session;
use crate::dump::{Dumper, StageInfo};
use crate::math::Dim;
use crate::protocol::{Event, Protocol, ProtocolState, write_atomically};
use crate::provenance::{GIT_HASH, Provenance, VERSION, resolved_scene};
use crate::record::{ColorRanges, Recorder};
use crate::report::{MetricsWriter, Summary};
use crate::scene::Scene;

/// The first bytes of a checkpoint file.
const MAGIC: &[u8; 8] = b"psdemCK1";

/// Bumped whenever the checkpoint's content changes shape.
const FORMAT: u32 = 1;

/// Scene keys a resumed run may change: they do not change results.
const FREE_KEYS: &[&str] = &["time.threads"];

/// A run's checkpoint (see the module documentation).
#[derive(Serialize, Deserialize)]
pub(super) struct ResumeFile {
    format: u32,
    psdem_version: String,
    git_hash: String,
    /// The resolved scene as TOML.
    scene: String,
    /// The recording segment the run that wrote it was writing (0: `NAME.rrd`).
    pub(super) segment: u32,
    /// The recording's id, if it recorded.
    pub(super) recording_id: Option<String>,
    ranges: ColorRanges,
    /// The metrics file's text (header and rows).
    pub(super) metrics: String,
    /// The dumps written to the collection and the dump index's text.
    pub(super) dumps: Option<(Vec<StageInfo>, String)>,
    summary: Summary,
    reported: Option<u64>,
    wall_s: f64,
    last_steps: u64,
    last_wall: f64,
    protocol: ProtocolState,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

/// The resolved scene (every default filled in) as TOML.
fn scene_text(scene: &Scene) -> Result<String> {
    toml::to_string(&resolved_scene(scene)).context("cannot write the resolved scene as TOML")
}

/// The dotted keys whose values differ between two tables (`a` saved, `b` now).
fn differences(a: &toml::Table, b: &toml::Table, prefix: &str, out: &mut Vec<String>) {
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    for k in keys {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match (a.get(k), b.get(k)) {
            (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => {
                differences(x, y, &key, out);
            }
            (x, y) if x == y || FREE_KEYS.contains(&key.as_str()) => {}
            (x, y) => {
                let show = |v: Option<&toml::Value>| v.map_or("absent".into(), |v| v.to_string());
                out.push(format!("{key} (saved {}, now {})", show(x), show(y)));
            }
        }
    }
}

impl ResumeFile {
    /// Read and check a checkpoint; every way it can be unusable is an error naming the file.
    pub(super) fn load(path: &Path) -> Result<Self> {
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => bail!(
                "there is no checkpoint to resume from at {} (a run writes one during \
                 dissolution, and deletes it when it finishes; check --out)",
                path.display()
            ),
            Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
        };
        let damaged = |why: &str| anyhow!("{} is not a usable checkpoint: {why}", path.display());
        if bytes.len() < 16 || &bytes[..8] != MAGIC {
            return Err(damaged("it is not a psdem checkpoint"));
        }
        let (sum, body) = bytes[8..].split_at(8);
        if sum != fnv1a(body).to_le_bytes() {
            return Err(damaged("its checksum does not match (a damaged file)"));
        }
        let file: Self = rmp_serde::from_slice(body)
            .map_err(|e| damaged(&format!("it cannot be decoded ({e})")))?;
        if file.format != FORMAT || file.psdem_version != VERSION {
            return Err(damaged(&format!(
                "it was written by psdem {} (checkpoint format {}); this is psdem {VERSION} \
                 (format {FORMAT}), whose results may differ",
                file.psdem_version, file.format
            )));
        }
        Ok(file)
    }

    /// Check that `scene` is the scene the checkpoint was written for.
    pub(super) fn check_scene(&self, scene: &Scene, path: &Path) -> Result<()> {
        let saved: toml::Table = toml::from_str(&self.scene)
            .with_context(|| format!("{} holds an unreadable scene", path.display()))?;
        let now: toml::Table =
            toml::from_str(&scene_text(scene)?).context("cannot read back the resolved scene")?;
        let mut diff = Vec::new();
        differences(&saved, &now, "", &mut diff);
        if !diff.is_empty() {
            bail!(
                "the scene differs from the one {} was written for: {}; resume with the same \
                 scene and --set values, or start anew with --force",
                path.display(),
                diff.join(", ")
            );
        }
        Ok(())
    }

    /// Write atomically (see the module documentation); returns the size in bytes.
    fn save(&self, path: &Path) -> Result<usize> {
        let body = rmp_serde::to_vec_named(self).context("cannot encode the checkpoint")?;
        let mut bytes = Vec::with_capacity(body.len() + 16);
        bytes.extend_from_slice(MAGIC);
        bytes.extend_from_slice(&fnv1a(&body).to_le_bytes());
        bytes.extend_from_slice(&body);
        write_atomically(path, &bytes)
            .with_context(|| format!("cannot write the checkpoint {}", path.display()))?;
        Ok(bytes.len())
    }
}

/// A resumed run's metrics writer and dumper, continuing from `file`'s rows.
pub(super) fn resumed_outputs(
    file: &ResumeFile,
    outputs: &super::Outputs,
    scene: &Scene,
) -> Result<(MetricsWriter, Option<Dumper>)> {
    let metrics = MetricsWriter::resume(&outputs.metrics, &file.metrics)
        .with_context(|| format!("cannot write {}", outputs.metrics.display()))?;
    let formats = &scene.file.record.dump;
    let dumper = if formats.is_empty() {
        None
    } else {
        let d = match file.dumps.clone() {
            Some((written, index)) => {
                Dumper::resume(&outputs.dump_dir, &outputs.pvd, formats, written, &index)
            }
            None => Dumper::create(&outputs.dump_dir, &outputs.pvd, formats),
        };
        Some(
            d.with_context(|| format!("cannot write the dumps in {}", outputs.dump_dir.display()))?,
        )
    };
    Ok((metrics, dumper))
}

impl<D: Dim> Session<D> {
    /// The session `file` saved, continuing with these outputs.
    pub(super) fn resume(
        scene: Scene,
        file: ResumeFile,
        path: &Path,
        recorder: Option<Recorder>,
        metrics: MetricsWriter,
        dumper: Option<Dumper>,
    ) -> Result<Self> {
        let protocol = Protocol::<D>::from_state(scene, &file.protocol)
            .map_err(|e| anyhow!("cannot resume from {}: {e}", path.display()))?;
        if let Some(rec) = &recorder {
            rec.set_ranges(file.ranges);
        }
        let mut summary = file.summary;
        summary.interrupted = false;
        summary.threads = rayon::current_num_threads();
        summary.provenance = Provenance::of(&protocol.scene);
        let start = Instant::now()
            .checked_sub(Duration::from_secs_f64(file.wall_s.max(0.0)))
            .unwrap_or_else(Instant::now);
        let mut s = Self {
            protocol,
            recorder,
            metrics: Some(metrics),
            dumper,
            summary,
            last: None,
            log: Vec::new(),
            stage_offset: 0,
            start,
            last_steps: file.last_steps,
            last_wall: file.last_wall,
            reported: file.reported,
            ckpt_saved: true,
            use_cache: false,
            cache_lock: None,
            cache_failure: None,
        };
        s.log_setup()?;
        if file.git_hash != GIT_HASH {
            s.protocol.events.push(Event::warning(format!(
                "warning: the checkpoint was written by psdem commit {}, this is {GIT_HASH}",
                file.git_hash
            )));
        }
        s.protocol.events.push(Event::info(format!(
            "resumed from {} at stage {} (ΔM/M0 = {:.4}, step {}), {} grains",
            path.display(),
            s.protocol.stage,
            s.protocol.mass_loss(),
            s.protocol.world.steps,
            file.protocol.grains()
        )));
        Ok(s)
    }

    /// Write the run's checkpoint to `outputs.checkpoint`, the recording being segment
    /// `segment`; reported as an event. Returns the file's size in bytes, or `None` when the
    /// run is in no state to resume from (before dissolution, after a failure: said in an
    /// event). A file that cannot be read or written is an error naming it; the previous
    /// checkpoint is then left as it was.
    pub(super) fn save_resume(
        &mut self,
        outputs: &super::Outputs,
        segment: u32,
    ) -> Result<Option<usize>> {
        let t = Instant::now();
        let protocol = match self.protocol.state() {
            Ok(p) => p,
            Err(e) => {
                self.protocol
                    .events
                    .push(Event::info(format!("no checkpoint written: {e}")));
                return Ok(None);
            }
        };
        let metrics = std::fs::read_to_string(&outputs.metrics)
            .with_context(|| format!("cannot read {}", outputs.metrics.display()))?;
        let dumps =
            match &self.dumper {
                Some(d) => Some(d.state().with_context(|| {
                    format!("cannot read the dump index in {}", d.dir().display())
                })?),
                None => None,
            };
        let file = ResumeFile {
            format: FORMAT,
            psdem_version: VERSION.to_owned(),
            git_hash: GIT_HASH.to_owned(),
            scene: scene_text(&self.protocol.scene)?,
            segment,
            recording_id: self.recorder.as_ref().and_then(Recorder::recording_id),
            ranges: self
                .recorder
                .as_ref()
                .map(Recorder::ranges)
                .unwrap_or_default(),
            metrics,
            dumps,
            summary: self.summary.clone(),
            reported: self.reported,
            wall_s: self.start.elapsed().as_secs_f64(),
            last_steps: self.last_steps,
            last_wall: self.last_wall,
            protocol,
        };
        let size = file.save(&outputs.checkpoint)?;
        self.protocol.events.push(Event::info(format!(
            "checkpoint at stage {} written to {} ({:.2} MB in {:.2} s)",
            self.protocol.stage,
            outputs.checkpoint.display(),
            size as f64 / 1e6,
            t.elapsed().as_secs_f64()
        )));
        Ok(Some(size))
    }
}

/// When a run writes its checkpoint: every `every` stages and every `minutes` of wall time (0
/// turns either off).
#[derive(Clone, Copy, Debug)]
pub(super) struct CheckpointClock {
    every: u64,
    period: Option<Duration>,
    last_stage: Option<u64>,
    last_time: Instant,
}

impl CheckpointClock {
    pub(super) fn new(every: u64, minutes: f64) -> Self {
        Self {
            every,
            period: (minutes > 0.0).then(|| Duration::from_secs_f64(minutes * 60.0)),
            last_stage: None,
            last_time: Instant::now(),
        }
    }

    /// Whether a checkpoint is due now, at `stage` (`stage_end`: a stage just ended).
    pub(super) fn due(&self, stage: u64, stage_end: bool) -> bool {
        let by_stage = self.every > 0
            && stage_end
            && stage.is_multiple_of(self.every)
            && self.last_stage != Some(stage);
        let by_time = self.period.is_some_and(|p| self.last_time.elapsed() >= p);
        by_stage || by_time
    }

    /// A checkpoint was written at `stage`.
    pub(super) fn written(&mut self, stage: u64) {
        self.last_stage = Some(stage);
        self.last_time = Instant::now();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_differences_name_their_keys() {
        let a: toml::Table = toml::from_str(
            "seed = 1\n[dissolution]\nbeta = 1.0\nalpha = 1e-5\n[time]\nthreads = 2\n",
        )
        .unwrap();
        let b: toml::Table = toml::from_str(
            "seed = 1\n[dissolution]\nbeta = 2.0\n[time]\nthreads = 1\n[box]\nopen = true\n",
        )
        .unwrap();
        let mut d = Vec::new();
        differences(&a, &b, "", &mut d);
        assert_eq!(
            d,
            [
                "box (saved absent, now { open = true })",
                "dissolution.alpha (saved 0.00001, now absent)",
                "dissolution.beta (saved 1.0, now 2.0)"
            ]
        );
    }

    #[test]
    fn a_damaged_checkpoint_is_a_clear_error() {
        let dir = std::env::temp_dir().join(format!("psdem-resume-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("x.checkpoint");
        let err = |bytes: &[u8]| {
            std::fs::write(&path, bytes).unwrap();
            format!("{:#}", ResumeFile::load(&path).err().unwrap())
        };
        assert!(err(b"hello").contains("not a psdem checkpoint"));
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&fnv1a(b"xyz").to_le_bytes());
        b.extend_from_slice(b"xyz");
        assert!(err(&b).contains("cannot be decoded"), "{}", err(&b));
        let last = b.len() - 1;
        b[last] ^= 1;
        assert!(err(&b).contains("checksum"));
        std::fs::remove_file(&path).unwrap();
        let missing = format!("{:#}", ResumeFile::load(&path).err().unwrap());
        assert!(
            missing.contains("no checkpoint to resume from"),
            "{missing}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
