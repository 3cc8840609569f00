//! The explorer's panel logic without a window: panel state → commands → simulation state,
//! through the real simulation thread and the toy simulation. Runs in the headless build too.

// Test helpers may panic: a panic here is a failed test with its message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

// The explorer's toy simulation, compiled from the library's source file (the library builds
// it for its unit tests only): its `super::panel` and `super::sim` are these imports.
#[path = "../src/explore/fake.rs"]
mod fake;
use psdem::explore::{panel, sim};

use fake::FakeSimulation;
use psdem::explore::{Boundary, Command, PanelState, SimThreadOptions, sim_thread};

const WAIT: Duration = Duration::from_secs(10);

#[test]
fn a_teaching_session_drives_the_simulation_through_the_panel() {
    let (sim, state) = FakeSimulation::new(150);
    let handle = sim_thread(Box::new(sim), SimThreadOptions::default()).unwrap();
    let mut panel = PanelState::from_status(&handle.status());
    let send = |cmd: Option<Command>| {
        if let Some(cmd) = cmd {
            assert!(handle.send(cmd));
        }
    };

    // Set the law and the boundary before starting.
    send(panel.set_alpha(5e-7));
    send(panel.set_beta(2.0));
    send(panel.set_boundary(Boundary::Isotropic));
    send(panel.start());
    let status = handle
        .wait_for(WAIT, |s| s.readout.stage >= 3)
        .expect("stages advance");
    panel.observe(&status);
    {
        let s = state.lock().unwrap();
        assert_eq!(
            (s.alpha, s.beta, s.boundary),
            (5e-7, 2.0, Boundary::Isotropic)
        );
    }

    // α mid-run takes effect without a restart; HR restarts dissolution.
    let restarts = state.lock().unwrap().restarts;
    send(panel.set_alpha(1e-6));
    handle
        .wait_for(WAIT, |_| state.lock().unwrap().alpha == 1e-6)
        .expect("α applied");
    assert_eq!(
        state.lock().unwrap().restarts,
        restarts,
        "α must not restart"
    );
    send(panel.set_hr(0.8));
    handle
        .wait_for(WAIT, |_| state.lock().unwrap().restarts == restarts + 1)
        .expect("HR restarts dissolution");

    // Pause, then one stage at a time.
    panel.observe(&handle.status());
    send(panel.pause());
    let paused = handle
        .wait_for(WAIT, |s| !s.readout.running)
        .expect("paused");
    panel.observe(&paused);
    send(panel.step_stage());
    let stepped = handle
        .wait_for(WAIT, |s| {
            s.readout.stage == paused.readout.stage + 1 && !s.readout.running
        })
        .expect("exactly one more stage");
    panel.observe(&stepped);
    assert!(!panel.readout.running);

    // A scene change re-reads the controls into the panel.
    send(panel.set_preset("fake-large"));
    let status = handle
        .wait_for(WAIT, |s| {
            s.controls.preset == "fake-large" && s.readout.message.is_some()
        })
        .expect("a new packing forms");
    panel.observe(&status);
    assert_eq!(panel.controls.preset, "fake-large");
    assert!(
        panel
            .readout
            .message
            .as_deref()
            .unwrap()
            .contains("forming a new packing")
    );
}
