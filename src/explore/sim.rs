//! The simulation thread: owns a [`LiveSimulation`], applies the panel's [`Command`]s between
//! steps, and steps in small budgets so a command takes effect within a few tens of
//! milliseconds. The UI talks to it only through a channel (commands in) and a shared
//! [`SimStatus`] (readout out), so it never waits on the simulation.
//! The simulation runs in its own rayon pool, one core short of the machine, so the viewer
//! always has a core to draw on.

use std::path::Path;
use std::sync::mpsc::{self, RecvTimeoutError, TryRecvError};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use rerun::external::re_log;

use super::panel::{Command, Controls, Readout};

/// A simulation the explorer can drive. It logs to its own recording stream.
pub trait LiveSimulation: Send + 'static {
    /// Applies one command. α and β take effect from the next stage; HR, boundary, preset and
    /// grain-count changes restart dissolution (the simulation reports a new packing's
    /// progress through [`Readout::message`]). `Start`/`Pause`/`StepStage` set
    /// [`Readout::running`]; the thread calls [`Self::advance`] only while it is true.
    fn apply(&mut self, cmd: &Command) -> anyhow::Result<()>;

    /// Runs up to `max_steps` time steps, then returns; logs what it records itself.
    fn advance(&mut self, max_steps: u64) -> anyhow::Result<()>;

    /// What the panel shows; called after every budget, so keep it cheap.
    fn readout(&self) -> Readout;

    /// The values behind the panel's controls. Read at start and after `SetPreset`/`Reset`.
    fn controls(&self) -> Controls {
        Controls::default()
    }
}

/// Writes the recording so far to a file and returns a line for the user.
pub type Saver = Box<dyn FnMut(&Path) -> anyhow::Result<String> + Send>;

/// Tuning and hooks of the simulation thread.
pub struct SimThreadOptions {
    /// Wall time one `advance` call should take; the step budget adapts to it.
    pub slice: Duration,
    /// Step budget of the first `advance` call.
    pub initial_budget: u64,
    /// Upper bound of the step budget.
    pub max_budget: u64,
    /// How long the thread sleeps waiting for a command while paused.
    pub idle_poll: Duration,
    /// Handles [`Command::SaveRecording`] instead of the simulation, when given.
    pub saver: Option<Saver>,
    /// Called after every publication of a new status (e.g. to request a repaint).
    pub on_publish: Option<Box<dyn Fn() + Send>>,
    /// Threads of the rayon pool the simulation runs in; `None`: all cores but one, so the
    /// viewer keeps a core to draw on.
    pub sim_threads: Option<usize>,
}

impl Default for SimThreadOptions {
    fn default() -> Self {
        Self {
            slice: Duration::from_millis(20),
            initial_budget: 50,
            max_budget: 1 << 22,
            idle_poll: Duration::from_millis(100),
            saver: None,
            on_publish: None,
            sim_threads: None,
        }
    }
}

/// What the simulation thread last published.
#[derive(Clone, Debug, Default)]
pub struct SimStatus {
    /// The simulation's readout.
    pub readout: Readout,
    /// The latest save result or error, for the user.
    pub notice: Option<String>,
    /// The simulation's control values (see [`LiveSimulation::controls`]).
    pub controls: Controls,
    /// Bumped whenever `controls` was re-read, so the panel adopts it once.
    pub controls_generation: u64,
    /// Commands applied so far.
    pub commands_applied: u64,
    /// `advance` calls so far.
    pub advances: u64,
    /// The step budget the thread now gives `advance`.
    pub budget: u64,
    /// Wall time of the last `advance` call.
    pub last_advance: Duration,
    /// False once the thread has ended.
    pub alive: bool,
}

enum Message {
    Command(Command),
    Quit,
}

/// The UI's side of the simulation thread. Dropping it stops the thread.
pub struct SimHandle {
    tx: mpsc::Sender<Message>,
    status: Arc<Mutex<SimStatus>>,
    thread: Option<JoinHandle<()>>,
}

impl SimHandle {
    /// Queues a command; false when the thread has ended.
    pub fn send(&self, cmd: Command) -> bool {
        self.tx.send(Message::Command(cmd)).is_ok()
    }

    /// The latest status, or `None` if the thread is publishing right now (never blocks).
    pub fn try_status(&self) -> Option<SimStatus> {
        match self.status.try_lock() {
            Ok(status) => Some(status.clone()),
            Err(std::sync::TryLockError::Poisoned(poisoned)) => Some(poisoned.into_inner().clone()),
            Err(std::sync::TryLockError::WouldBlock) => None,
        }
    }

    /// The latest status (waits only for a publication in progress, a few microseconds).
    pub fn status(&self) -> SimStatus {
        lock(&self.status).clone()
    }

    /// Polls the status until `done` holds or `timeout` passes; for tests and scripts.
    pub fn wait_for(
        &self,
        timeout: Duration,
        done: impl Fn(&SimStatus) -> bool,
    ) -> Option<SimStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            let status = self.status();
            if done(&status) {
                return Some(status);
            }
            if Instant::now() >= deadline || !status.alive {
                return None;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Stops the thread and waits up to `timeout` for it; false if it did not end in time
    /// (it is then left to finish its current `advance` on its own).
    pub fn shutdown(&mut self, timeout: Duration) -> bool {
        self.tx.send(Message::Quit).ok();
        let Some(thread) = self.thread.take() else {
            return true;
        };
        let deadline = Instant::now() + timeout;
        while !thread.is_finished() {
            if Instant::now() >= deadline {
                re_log::warn!("the simulation thread did not stop within {timeout:?}");
                return false;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        if thread.join().is_err() {
            re_log::error!("the simulation thread panicked");
        }
        true
    }
}

impl Drop for SimHandle {
    fn drop(&mut self) {
        self.shutdown(Duration::from_secs(2));
    }
}

/// Starts the simulation thread.
pub fn sim_thread(
    sim: Box<dyn LiveSimulation>,
    options: SimThreadOptions,
) -> anyhow::Result<SimHandle> {
    let threads = options.sim_threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, |n| n.get().saturating_sub(1).max(1))
    });
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("psdem-sim-{i}"))
        .build()
        .context("could not start the simulation's thread pool")?;
    let (tx, rx) = mpsc::channel();
    let status = Arc::new(Mutex::new(SimStatus {
        readout: sim.readout(),
        controls: sim.controls(),
        controls_generation: 1,
        budget: options.initial_budget.max(1),
        alive: true,
        ..SimStatus::default()
    }));
    let thread = std::thread::Builder::new()
        .name("psdem-sim".to_owned())
        .spawn({
            let status = Arc::clone(&status);
            move || {
                let mut worker = Worker {
                    sim,
                    rx,
                    status,
                    options,
                    halted: false,
                };
                // The simulation's parallel loops run in `pool`, not the global pool.
                pool.install(|| worker.run());
                lock(&worker.status).alive = false;
                if let Some(on_publish) = &worker.options.on_publish {
                    on_publish();
                }
            }
        })
        .context("could not start the simulation thread")?;
    Ok(SimHandle {
        tx,
        status,
        thread: Some(thread),
    })
}

struct Worker {
    sim: Box<dyn LiveSimulation>,
    rx: mpsc::Receiver<Message>,
    status: Arc<Mutex<SimStatus>>,
    options: SimThreadOptions,
    /// Set when `advance` failed: no stepping until the next command.
    halted: bool,
}

impl Worker {
    fn run(&mut self) {
        let mut budget = self.options.initial_budget.max(1);
        loop {
            let stepping = self.stepping(&self.sim.readout());
            let Some(batch) = self.receive(stepping) else {
                return; // Quit, or the UI is gone.
            };
            let (applied, notice, controls) = self.apply_all(batch);

            let mut last_advance = None;
            if self.stepping(&self.sim.readout()) {
                let start = Instant::now();
                let result = self.sim.advance(budget);
                let elapsed = start.elapsed();
                last_advance = Some(elapsed);
                budget = adapt_budget(budget, elapsed, self.options.slice, self.options.max_budget);
                if let Err(err) = result {
                    re_log::error!("simulation stopped: {err:#}");
                    self.halted = true;
                    self.publish_notice(format!("Simulation stopped: {err:#}"));
                }
            }
            if applied > 0 || last_advance.is_some() {
                self.publish(applied, notice, controls, last_advance, budget);
            }
        }
    }

    fn stepping(&self, readout: &Readout) -> bool {
        readout.running && !readout.done && !self.halted
    }

    /// Collects the waiting commands; waits for one while not stepping. `None` means stop.
    fn receive(&self, stepping: bool) -> Option<Vec<Command>> {
        let mut batch = Vec::new();
        if !stepping {
            match self.rx.recv_timeout(self.options.idle_poll) {
                Ok(Message::Command(cmd)) => batch.push(cmd),
                Ok(Message::Quit) | Err(RecvTimeoutError::Disconnected) => return None,
                Err(RecvTimeoutError::Timeout) => return Some(batch),
            }
        }
        loop {
            match self.rx.try_recv() {
                Ok(Message::Command(cmd)) => batch.push(cmd),
                Ok(Message::Quit) | Err(TryRecvError::Disconnected) => return None,
                Err(TryRecvError::Empty) => return Some(coalesce(batch)),
            }
        }
    }

    /// Applies a batch; returns how many, the last notice, and re-read controls if needed.
    fn apply_all(&mut self, batch: Vec<Command>) -> (u64, Option<String>, Option<Controls>) {
        let mut notice = None;
        let mut reread_controls = false;
        for cmd in &batch {
            self.halted = false;
            let result = match (cmd, self.options.saver.as_mut()) {
                (Command::SaveRecording(path), Some(saver)) => {
                    saver(path.as_path()).map(|line| notice = Some(line))
                }
                _ => self.sim.apply(cmd),
            };
            if let Err(err) = result {
                re_log::warn!("{cmd:?} failed: {err:#}");
                notice = Some(format!("{} failed: {err:#}", command_name(cmd)));
            }
            reread_controls |= matches!(cmd, Command::SetPreset(_) | Command::Reset);
        }
        let controls = reread_controls.then(|| self.sim.controls());
        (batch.len() as u64, notice, controls)
    }

    fn publish(
        &self,
        applied: u64,
        notice: Option<String>,
        controls: Option<Controls>,
        last_advance: Option<Duration>,
        budget: u64,
    ) {
        let readout = self.sim.readout();
        {
            let mut status = lock(&self.status);
            status.readout = readout;
            status.commands_applied += applied;
            status.budget = budget;
            if notice.is_some() {
                status.notice = notice;
            }
            if let Some(controls) = controls {
                status.controls = controls;
                status.controls_generation += 1;
            }
            if let Some(elapsed) = last_advance {
                status.last_advance = elapsed;
                status.advances += 1;
            }
        }
        if let Some(on_publish) = &self.options.on_publish {
            on_publish();
        }
    }

    fn publish_notice(&self, notice: String) {
        lock(&self.status).notice = Some(notice);
    }
}

/// Locks the status even if a panic poisoned it (the status is plain data).
fn lock(status: &Mutex<SimStatus>) -> MutexGuard<'_, SimStatus> {
    status
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Merges adjacent commands where the later one makes the earlier one redundant.
fn coalesce(batch: Vec<Command>) -> Vec<Command> {
    let mut out: Vec<Command> = Vec::with_capacity(batch.len());
    for cmd in batch {
        match out.last_mut() {
            Some(last) if cmd.supersedes(last) => *last = cmd,
            _ => out.push(cmd),
        }
    }
    out
}

/// Scales the step budget so one `advance` takes about `slice`, at most doubling or halving.
fn adapt_budget(budget: u64, elapsed: Duration, slice: Duration, max_budget: u64) -> u64 {
    let ratio = slice.as_secs_f64() / elapsed.as_secs_f64().max(1e-9);
    let scaled = (budget as f64 * ratio.clamp(0.5, 2.0)).round() as u64;
    scaled.clamp(1, max_budget.max(1))
}

fn command_name(cmd: &Command) -> &'static str {
    match cmd {
        Command::Start => "Start",
        Command::Pause => "Pause",
        Command::StepStage => "Step",
        Command::Reset => "Reset",
        Command::SetAlpha(_) => "Setting α",
        Command::SetBeta(_) => "Setting β",
        Command::SetHr(_) => "Setting HR",
        Command::SetBoundary(_) => "Changing the boundary",
        Command::SetPreset(_) => "Changing the scene",
        Command::SetGrains(_) => "Changing the grain count",
        Command::SaveRecording(_) => "Saving the recording",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::explore::fake::FakeSimulation;
    use crate::explore::panel::PanelState;

    const WAIT: Duration = Duration::from_secs(5);

    #[test]
    fn coalescing_keeps_order_and_only_merges_neighbours() {
        let batch = vec![
            Command::SetAlpha(1.0),
            Command::SetAlpha(2.0),
            Command::SetBeta(1.5),
            Command::SetAlpha(3.0),
            Command::Start,
            Command::Start,
        ];
        assert_eq!(
            coalesce(batch),
            vec![
                Command::SetAlpha(2.0),
                Command::SetBeta(1.5),
                Command::SetAlpha(3.0),
                Command::Start,
                Command::Start,
            ]
        );
    }

    #[test]
    fn budget_tracks_the_slice() {
        let slice = Duration::from_millis(20);
        assert_eq!(
            adapt_budget(100, Duration::from_millis(10), slice, 1000),
            200
        );
        assert_eq!(
            adapt_budget(100, Duration::from_millis(80), slice, 1000),
            50
        );
        assert_eq!(adapt_budget(600, Duration::ZERO, slice, 1000), 1000);
        assert_eq!(adapt_budget(1, Duration::from_secs(1), slice, 1000), 1);
    }

    #[test]
    fn paused_simulation_does_not_step() {
        let (sim, state) = FakeSimulation::new(200);
        let handle = sim_thread(Box::new(sim), SimThreadOptions::default()).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(handle.status().advances, 0);
        assert_eq!(state.lock().unwrap().steps, 0);
    }

    #[test]
    fn panel_commands_reach_the_simulation_state() {
        let (sim, state) = FakeSimulation::new(200);
        let handle = sim_thread(Box::new(sim), SimThreadOptions::default()).unwrap();
        let mut panel = PanelState::from_status(&handle.status());

        let cmds: Vec<Command> = [
            panel.set_alpha(2e-6),
            panel.set_beta(2.0),
            panel.set_hr(0.8),
            panel.start(),
        ]
        .into_iter()
        .flatten()
        .collect();
        assert_eq!(cmds.len(), 4);
        for cmd in cmds {
            assert!(handle.send(cmd));
        }
        let status = handle
            .wait_for(WAIT, |s| s.readout.stage >= 2)
            .expect("stages advance after Start");
        panel.observe(&status);
        assert!(panel.readout.running);
        let s = state.lock().unwrap().clone();
        assert_eq!((s.alpha, s.beta, s.hr), (2e-6, 2.0, 0.8));
        assert_eq!(s.restarts, 1, "HR restarts dissolution once");
    }

    #[test]
    fn step_stage_runs_exactly_one_stage_then_pauses() {
        let (sim, _state) = FakeSimulation::new(200);
        let handle = sim_thread(Box::new(sim), SimThreadOptions::default()).unwrap();
        let panel = PanelState::from_status(&handle.status());
        handle.send(panel.step_stage().unwrap());
        let status = handle
            .wait_for(WAIT, |s| s.readout.stage == 1 && !s.readout.running)
            .expect("one stage, then paused");
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(handle.status().readout.stage, status.readout.stage);
    }

    #[test]
    fn pause_applies_while_running_and_reset_rewinds() {
        let (sim, _state) = FakeSimulation::new(200);
        let handle = sim_thread(Box::new(sim), SimThreadOptions::default()).unwrap();
        handle.send(Command::Start);
        handle
            .wait_for(WAIT, |s| s.readout.stage >= 1)
            .expect("running");
        let sent = Instant::now();
        handle.send(Command::Pause);
        let paused = handle
            .wait_for(WAIT, |s| !s.readout.running)
            .expect("paused");
        assert!(
            sent.elapsed() < Duration::from_millis(500),
            "Pause took {:?}",
            sent.elapsed()
        );
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(handle.status().readout.stage, paused.readout.stage);

        handle.send(Command::Reset);
        handle
            .wait_for(WAIT, |s| s.readout.stage == 0 && s.controls_generation == 2)
            .expect("reset rewinds and re-reads the controls");
    }

    #[test]
    fn grain_count_change_reports_packing_progress() {
        let (sim, state) = FakeSimulation::new(200);
        let handle = sim_thread(Box::new(sim), SimThreadOptions::default()).unwrap();
        let mut panel = PanelState::from_status(&handle.status());
        handle.send(panel.set_grains(300).unwrap());
        handle.send(Command::Start);
        handle
            .wait_for(WAIT, |s| {
                s.readout
                    .message
                    .as_deref()
                    .is_some_and(|m| m.contains("forming a new packing"))
            })
            .expect("progress message while forming");
        handle
            .wait_for(WAIT, |s| {
                s.readout.message.is_none() && s.readout.stage >= 1
            })
            .expect("dissolution resumes once the packing is formed");
        assert_eq!(state.lock().unwrap().grains, 300);
    }

    #[test]
    fn saver_handles_save_and_errors_become_notices() {
        let (sim, _state) = FakeSimulation::new(200);
        let saved = Arc::new(Mutex::new(Vec::new()));
        let options = SimThreadOptions {
            saver: Some(Box::new({
                let saved = Arc::clone(&saved);
                move |path: &Path| {
                    saved.lock().unwrap().push(path.to_owned());
                    if path.ends_with("bad.rrd") {
                        anyhow::bail!("disk full");
                    }
                    Ok(format!("saved to {}", path.display()))
                }
            })),
            ..SimThreadOptions::default()
        };
        let handle = sim_thread(Box::new(sim), options).unwrap();
        handle.send(Command::SaveRecording("a.rrd".into()));
        handle
            .wait_for(WAIT, |s| s.notice.as_deref() == Some("saved to a.rrd"))
            .expect("save notice");
        handle.send(Command::SaveRecording("bad.rrd".into()));
        handle
            .wait_for(WAIT, |s| {
                s.notice.as_deref().is_some_and(|n| n.contains("disk full"))
            })
            .expect("error notice");
        assert_eq!(saved.lock().unwrap().len(), 2);
    }

    #[test]
    fn advance_error_halts_until_the_next_command() {
        let (sim, state) = FakeSimulation::new(200);
        state.lock().unwrap().fail_at_stage = Some(2);
        let handle = sim_thread(Box::new(sim), SimThreadOptions::default()).unwrap();
        handle.send(Command::Start);
        let status = handle
            .wait_for(WAIT, |s| {
                s.notice.as_deref().is_some_and(|n| n.contains("stopped"))
            })
            .expect("the error is reported");
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(
            handle.status().advances,
            status.advances,
            "no stepping while halted"
        );
    }

    #[test]
    fn dropping_the_handle_stops_the_thread() {
        let (sim, state) = FakeSimulation::new(200);
        let handle = sim_thread(Box::new(sim), SimThreadOptions::default()).unwrap();
        handle.send(Command::Start);
        handle.wait_for(WAIT, |s| s.advances > 0).unwrap();
        drop(handle);
        let steps = state.lock().unwrap().steps;
        std::thread::sleep(Duration::from_millis(30));
        assert_eq!(state.lock().unwrap().steps, steps);
    }
}
