//! Live streaming, tested against Rerun's own gRPC code: `psdem run --connect` into the server a
//! Rerun viewer listens with (`re_grpc_server::spawn_with_recv`, here on a port of the test's
//! own), `--serve` read back by Rerun's own client (`re_grpc_client::stream`), and a run with no
//! viewer listening. What arrives live must be what the `.rrd` holds.
#![cfg(feature = "viewer")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufReader;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use rerun::external::re_log_encoding::DecoderApp;
use rerun::external::re_viewer::external::re_log_channel::{DataSourceMessage, LogReceiver};
use rerun::external::{re_grpc_client, re_grpc_server, re_uri, re_viewer};
use rerun::log::{Chunk, LogMsg};

const TINY: &str = r#"
name = "tiny"
dim = 2
seed = 2
[grains]
source = "generate"
count = 200
r_min = 0.4e-3
r_max = 0.6e-3
[material]
law = { style = "linear", kn = 1e8, ks = 1e8 }
damping = { local = 0.7 }
[box]
size = [0.014, 0.0145]
[protocol]
kind = "paper"
growth_steps = 2000
max_steps = 20000
[dissolution]
alpha = 5e-5
target_mass_loss = 0.01
max_shrink_fraction = 5e-3
[record]
strain_cells = 16
"#;

/// A scratch folder holding the tiny scene.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("psdem-live-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("tiny.toml"), TINY).unwrap();
    d
}

/// A port nothing listens on, never the same twice in this run: the tests run at once, and a
/// port handed to two of them (the system may give a released port out again) would let one
/// test's server answer another's probe.
fn free_port() -> u16 {
    static TAKEN: Mutex<BTreeSet<u16>> = Mutex::new(BTreeSet::new());
    loop {
        let port = TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        if TAKEN.lock().unwrap().insert(port) {
            return port;
        }
    }
}

fn psdem(dir: &Path, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_psdem"))
        .args([
            "run",
            "tiny.toml",
            "--out",
            "out/tiny.rrd",
            "--no-cache",
            "--quiet",
        ])
        .args(extra)
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// What a stream of messages holds: the application id, and per entity path the number of
/// rows logged (recording data only, not the blueprint).
#[derive(Debug, Default, PartialEq)]
struct Content {
    app_id: Option<String>,
    rows: BTreeMap<String, usize>,
}

impl Content {
    fn add(&mut self, msg: &LogMsg) {
        match msg {
            LogMsg::SetStoreInfo(info) if !info.info.store_id.is_blueprint() => {
                self.app_id = Some(info.info.application_id().to_string());
            }
            LogMsg::ArrowMsg(store, arrow) if !store.is_blueprint() => {
                let chunk = Chunk::from_arrow_msg(arrow).unwrap();
                *self
                    .rows
                    .entry(chunk.entity_path().to_string())
                    .or_default() += chunk.num_rows();
            }
            _ => {}
        }
    }

    fn of_file(path: &Path) -> Self {
        let mut c = Content::default();
        let file = std::fs::File::open(path).unwrap();
        for msg in DecoderApp::decode_lazy(BufReader::new(file)) {
            c.add(&msg.unwrap());
        }
        c
    }
}

/// Collect what `rx` receives until `done` says the sender is finished and `quiet` has passed
/// with nothing new.
fn collect(rx: &LogReceiver, mut done: impl FnMut() -> bool, quiet: Duration) -> Content {
    let mut c = Content::default();
    let mut last = Instant::now();
    let start = Instant::now();
    loop {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "no end in sight"
        );
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(m) => {
                if let Some(DataSourceMessage::LogMsg(msg)) = m.into_data() {
                    c.add(&msg);
                    last = Instant::now();
                }
            }
            Err(_) => {
                if done() && last.elapsed() > quiet {
                    return c;
                }
            }
        }
    }
}

fn finish(child: Child) -> (bool, String) {
    let out = child.wait_with_output().unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

#[test]
fn connect_streams_into_a_listening_viewer_what_the_file_holds() {
    let dir = scratch("connect");
    let port = free_port();
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let _entered = runtime.enter();
    let addr = std::net::SocketAddr::from(([127, 0, 0, 1], port));
    let (rx, _proxy) = re_grpc_server::spawn_with_recv(
        addr,
        re_grpc_server::ServerOptions::default(),
        re_grpc_server::shutdown::never(),
    );
    // Wait until the server accepts connections.
    let t0 = Instant::now();
    while std::net::TcpStream::connect(addr).is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the server did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let url = format!("--connect=rerun+http://127.0.0.1:{port}/proxy");
    let mut child = psdem(&dir, &[&url]);
    let live = collect(
        &rx,
        || child.try_wait().unwrap().is_some(),
        Duration::from_secs(2),
    );
    let (ok, text) = finish(child);
    assert!(ok, "{text}");
    assert!(text.contains("streaming to the viewer at"), "{text}");
    let file = Content::of_file(&dir.join("out/tiny.rrd"));
    assert_eq!(live.app_id.as_deref(), Some("psdem-2d"));
    let grains = file.rows.get("/world/grains").copied().unwrap_or(0);
    assert!(grains >= 2, "the file has {grains} grain frames: {file:?}");
    assert_eq!(live, file, "what the viewer received differs from the file");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn serve_is_read_by_rerun_s_own_client_and_keeps_serving_after_the_run() {
    let dir = scratch("serve");
    let port = free_port();
    let mut child = psdem(&dir, &[&format!("--serve={port}")]);
    let addr = std::net::SocketAddr::from(([127, 0, 0, 1], port));
    let t0 = Instant::now();
    while std::net::TcpStream::connect(addr).is_err() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "psdem exited: {}",
            finish(child).1
        );
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "psdem did not serve"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let _entered = runtime.enter();
    let handle = re_viewer::AsyncRuntimeHandle::new_native(runtime.handle().clone());
    let uri: re_uri::ProxyUri = format!("rerun+http://127.0.0.1:{port}/proxy")
        .parse()
        .unwrap();
    let rx = re_grpc_client::stream(&handle, uri);
    let summary = dir.join("out/tiny.summary.json");
    let live = collect(&rx, || summary.exists(), Duration::from_secs(3));
    // The run is over, yet psdem still serves (a late viewer gets everything): stop it as
    // Ctrl-C would.
    assert!(child.try_wait().unwrap().is_none(), "psdem stopped serving");
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let (ok, text) = finish(child);
    assert!(ok, "Ctrl-C after the run is a normal end: {text}");
    assert!(text.contains("still serving"), "{text}");
    let file = Content::of_file(&dir.join("out/tiny.rrd"));
    assert_eq!(live.app_id.as_deref(), Some("psdem-2d"));
    assert_eq!(live, file, "what the client read differs from the file");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn with_no_viewer_listening_the_run_says_so_and_writes_the_file() {
    let dir = scratch("none");
    let port = free_port();
    let t0 = Instant::now();
    let child = psdem(
        &dir,
        &[&format!("--connect=rerun+http://127.0.0.1:{port}/proxy")],
    );
    let (ok, text) = finish(child);
    assert!(ok, "{text}");
    assert!(text.contains("no viewer is listening at"), "{text}");
    let file = Content::of_file(&dir.join("out/tiny.rrd"));
    assert!(file.rows.get("/world/grains").copied().unwrap_or(0) >= 2);
    // The same run without --connect, for its time: the missing viewer cost no waiting.
    let t1 = Instant::now();
    let plain = psdem(&dir, &["--force"]);
    let (ok2, text2) = finish(plain);
    assert!(ok2, "{text2}");
    let (with, without) = (t1.duration_since(t0), t1.elapsed());
    assert!(
        with < without * 2 + Duration::from_secs(10),
        "with an absent viewer {with:?}, without {without:?}"
    );
    let bad = psdem(&dir, &["--force", "--connect=http//nowhere"]);
    let (ok3, text3) = finish(bad);
    assert!(!ok3);
    assert!(text3.contains("--connect http//nowhere"), "{text3}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A viewer that goes away during the run (its server's runtime shut down, as a killed
/// viewer's connections close): the run goes on to its end, writes its file, and says once
/// that the viewer is gone.
#[test]
fn a_viewer_killed_during_the_run_is_reported_once_and_the_run_goes_on() {
    let dir = scratch("killed");
    let port = free_port();
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let addr = std::net::SocketAddr::from(([127, 0, 0, 1], port));
    let (rx, proxy) = {
        let _entered = runtime.enter();
        re_grpc_server::spawn_with_recv(
            addr,
            re_grpc_server::ServerOptions::default(),
            re_grpc_server::shutdown::never(),
        )
    };
    let t0 = Instant::now();
    while std::net::TcpStream::connect(addr).is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the server did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let url = format!("--connect=rerun+http://127.0.0.1:{port}/proxy");
    let mut child = psdem(&dir, &[&url]);
    // The first message arrives, then the viewer dies.
    let t1 = Instant::now();
    loop {
        assert!(
            t1.elapsed() < Duration::from_secs(60),
            "nothing reached the viewer"
        );
        if let Ok(m) = rx.recv_timeout(Duration::from_millis(100))
            && matches!(m.into_data(), Some(DataSourceMessage::LogMsg(_)))
        {
            break;
        }
    }
    drop(proxy);
    runtime.shutdown_background();
    drop(rx);
    let t2 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t2.elapsed() > Duration::from_secs(120) {
            child.kill().ok();
            panic!("the run did not end after its viewer went away");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let (ok, text) = finish(child);
    assert!(ok, "{text}");
    assert_eq!(
        text.matches("lost the viewer at").count(),
        1,
        "said once: {text}"
    );
    assert!(
        text.contains("were not streamed to the viewer at"),
        "how much the viewer missed: {text}"
    );
    let file = Content::of_file(&dir.join("out/tiny.rrd"));
    let grains = file.rows.get("/world/grains").copied().unwrap_or(0);
    assert!(grains >= 2, "the file has {grains} grain frames: {file:?}");
    std::fs::remove_dir_all(&dir).ok();
}
