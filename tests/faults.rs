//! Faults a run must meet with a clear error, never a hang: a scene that cannot run, a thread
//! count beyond the machine, and a disk that fills up (a real tiny file system where the test
//! may mount one; it says why and skips where it may not).

// Test helpers may panic: a panic here is a failed test with its message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{TINY_2D, psdem, scratch, text};
use rerun::external::re_log_encoding::DecoderApp;

fn assert_fails_with(out: &Output, needle: &str) {
    let all = text(out);
    assert!(!out.status.success(), "expected a failure:\n{all}");
    assert!(
        all.contains(needle),
        "the error should say `{needle}`:\n{all}"
    );
    assert!(!all.contains("panicked"), "a panic is not an error:\n{all}");
}

#[test]
fn a_scene_that_cannot_run_is_an_error_naming_the_key() {
    let d = scratch("faults", "norun");
    std::fs::write(d.join("tiny.toml"), TINY_2D).unwrap();
    for args in [
        &["check", "tiny.toml", "--set", "grains.count=0"][..],
        &["run", "tiny.toml", "--set", "grains.count=0", "--no-record"],
    ] {
        assert_fails_with(&psdem(&d, args), "grains.count: the scene has no grains");
    }
    // Listed grains, none of them inside the box (one right of it, one below it).
    let list = TINY_2D.replace(
        "source = \"generate\"\ncount = 200\nr_min = 0.4e-3\nr_max = 0.6e-3",
        "source = \"list\"\nlist = [{ pos = [0.02, 0.005], r = 5e-4 }, { pos = [0.005, -0.002], r = 5e-4 }]",
    );
    assert_ne!(list, TINY_2D, "the scene's grains section changed");
    std::fs::write(d.join("outside.toml"), &list).unwrap();
    for args in [
        &["check", "outside.toml"][..],
        &["run", "outside.toml", "--no-record"],
    ] {
        assert_fails_with(
            &psdem(&d, args),
            "grains.list: none of its 2 grain(s) has its centre inside the box",
        );
    }
}

#[test]
fn threads_beyond_the_machine_are_capped_with_one_warning() {
    let d = scratch("faults", "threads");
    std::fs::write(d.join("tiny.toml"), TINY_2D).unwrap();
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    let out = psdem(
        &d,
        &[
            "run",
            "tiny.toml",
            "--threads",
            "100000",
            "--no-record",
            "--quiet",
            "--out",
            "t.rrd",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let stderr = String::from_utf8_lossy(&out.stderr);
    let warnings: Vec<&str> = stderr.lines().filter(|l| l.contains("--threads")).collect();
    assert_eq!(
        warnings,
        [format!(
            "warning: --threads 100000 is more than the {cores} this machine can run at once; using {cores}"
        )],
        "{stderr}"
    );
    let summary = std::fs::read_to_string(d.join("t.summary.json")).unwrap();
    assert!(
        summary.contains(&format!("\"threads\": {cores},")),
        "the run used {cores} threads: {summary}"
    );
}

/// A tmpfs of `size` mounted at `dir` for the test's time (unmounted when dropped).
struct Mount(PathBuf);

impl Mount {
    /// The mount, or why there is none (not root, no mount in this container…).
    fn tmpfs(dir: &Path, size: &str) -> Result<Self, String> {
        std::fs::create_dir_all(dir).map_err(|e| e.to_string())?;
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .output()
            .map_err(|e| format!("cannot run mount: {e}"))?;
        if !out.status.success() {
            return Err(String::from_utf8_lossy(&out.stderr).trim().to_owned());
        }
        Ok(Self(dir.to_owned()))
    }
}

impl Drop for Mount {
    fn drop(&mut self) {
        Command::new("umount").arg("-l").arg(&self.0).status().ok();
    }
}

/// `psdem ARGS` in `dir` with the packing cache `cache`, killed (and the test failed) if it
/// has not ended after 60 s; the output and the time it took.
fn psdem_within_a_minute(dir: &Path, cache: &Path, args: &[&str]) -> (Output, Duration) {
    let start = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_psdem"))
        .args(args)
        .current_dir(dir)
        .env("PSDEM_CACHE", cache)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            child.kill().ok();
            let out = child.wait_with_output().unwrap();
            panic!(
                "psdem {} hung on a full disk (killed after 60 s):\n{}",
                args.join(" "),
                text(&out)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    (child.wait_with_output().unwrap(), start.elapsed())
}

/// The messages of an `.rrd`, every one of which must decode.
fn decoded_messages(path: &Path) -> usize {
    let file = std::fs::File::open(path).unwrap();
    let mut n = 0;
    for m in DecoderApp::decode_lazy(BufReader::new(file)) {
        let _msg = m.expect("every message of the recording decodes");
        n += 1;
    }
    n
}

/// The run of the issue on disks of several sizes (each fills up at another output: the
/// recording, the dumps, the metrics, the checkpoint, the packing cache…): every run ends
/// within 10 s, with a non-zero exit and an error naming a file on the full disk with the OS
/// error, and what it wrote stays readable.
#[cfg(target_os = "linux")]
#[test]
fn a_full_disk_ends_the_run_within_seconds_with_an_error_naming_the_file() {
    let d = scratch("faults", "full");
    std::fs::write(d.join("tiny.toml"), TINY_2D).unwrap();
    let small = d.join("SMALL");
    let mut named = Vec::new();
    // The disk's size, the run's outputs, and whether the packing cache is on the small disk
    // too; with `--no-record` the first writes to fail are the packing cache's and the
    // checkpoint's (written after every stage here).
    let dump: &[&str] = &["--dump", "csv,vtk"];
    let no_record: &[&str] = &["--no-record"];
    let cases = [
        ("256k", dump, false),
        ("48k", dump, true),
        ("96k", dump, false),
        ("160k", dump, true),
        ("640k", dump, false),
        ("8k", no_record, true),
        ("32k", no_record, false),
    ];
    for (size, outputs, cache_on_small) in cases {
        let mount = match Mount::tmpfs(&small, size) {
            Ok(m) => m,
            Err(why) => {
                eprintln!(
                    "skipped: cannot mount a tiny file system at {}: {why}",
                    small.display()
                );
                return;
            }
        };
        let cache = if cache_on_small {
            small.join("cache")
        } else {
            // A cache of its own for each run: every run forms and saves its packing.
            let c = d.join(format!("cache-{size}"));
            std::fs::remove_dir_all(&c).ok();
            c
        };
        let mut args = vec![
            "run",
            "tiny.toml",
            "--out",
            "SMALL/full.rrd",
            "--checkpoint-every",
            "1",
            "--quiet",
        ];
        args.extend_from_slice(outputs);
        let (out, took) = psdem_within_a_minute(&d, &cache, &args);
        let all = text(&out);
        assert!(
            !out.status.success(),
            "{size}: the run cannot succeed:\n{all}"
        );
        assert!(!all.contains("panicked"), "{size}: {all}");
        assert!(
            took < Duration::from_secs(10),
            "{size}: the run took {took:?} to end:\n{all}"
        );
        let error = all
            .lines()
            .find(|l| l.starts_with("error: "))
            .unwrap_or_else(|| panic!("{size}: no error line:\n{all}"));
        assert!(
            error.contains("SMALL/") && error.contains("No space left on device"),
            "{size}: the error names the file and the OS error: {error}"
        );
        // What was written is readable: the metrics end with a complete row, the recording
        // decodes message by message.
        let metrics = small.join("full.metrics.csv");
        if let Ok(csv) = std::fs::read_to_string(&metrics) {
            let fields = csv.lines().next().map_or(0, |h| h.split(',').count());
            assert!(csv.is_empty() || csv.ends_with('\n'), "{size}: {csv}");
            for line in csv.lines() {
                assert_eq!(line.split(',').count(), fields, "{size}: a cut row: {line}");
            }
        }
        let rrd = small.join("full.rrd");
        if rrd.exists() && std::fs::metadata(&rrd).unwrap().len() > 0 {
            assert!(decoded_messages(&rrd) > 0, "{size}: an empty recording");
        }
        eprintln!("{size}: ended in {took:.1?} with {error}");
        named.push(error.to_owned());
        drop(mount);
    }
    // The sizes above fill the disk at different outputs; if the outputs' sizes change, the
    // disk sizes may need to follow.
    for what in [
        "recording SMALL/full.rrd",
        "SMALL/full.dump/",
        "checkpoint SMALL/full.checkpoint",
        "to the cache",
    ] {
        assert!(
            named
                .iter()
                .any(|e| e.split(" (then also").next().unwrap().contains(what)),
            "no run failed first at `{what}`: {named:#?}"
        );
    }
}
