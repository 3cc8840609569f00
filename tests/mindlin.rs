//! Hertz–Mindlin's tangential spring when a contact unloads, against Mindlin and Deresiewicz's
//! no-slip result, for a grain pair and a grain against a wall.
//!
//! The rig drives one contact through the world's own kernel: each "step" places the bodies at
//! a chosen overlap δ (the centres stay on one axis, so the normal never turns) and gives them a
//! relative tangential velocity v_t, whose increment S_t v_t Δt the kernel adds to the spring, so
//! the tangential displacement is u_t = Σ v_t Δt; then `refresh_forces` computes the contact.
//! Moduli: G* = G/(2(2 − ν)), E* = E/(2(1 − ν²)), R* = R/2 between two equal grains;
//! G* = G/(2 − ν), E* = E/(1 − ν²), R* = R against a rigid wall; E = 2G(1 + ν).
//! Mindlin's no-slip stiffness S_t(δ) = 8G* √(R* δ), Hertz's F_n(δ) = 4/3 E* √R* δ^{3/2}.

// Test helpers may panic: a panic here is a failed test with its message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use glam::DVec3;
use psdem::math::D3;
use psdem::protocol::Checkpoint;
use psdem::scene::{Scene, build_world};
use psdem::world::World;

const G: f64 = 2.9e9;
const NU: f64 = 0.3;
const MU: f64 = 0.5;
const R: f64 = 1e-3;
/// The loaded overlap, 1e-3 R (the order of the paper's contacts at 100 kPa).
const DELTA0: f64 = 1e-6;

/// One contact driven through the kernel: two grains along x (tangent y) or one grain on the
/// floor (normal z, tangent x).
struct Rig {
    w: World<D3>,
    wall: bool,
    /// Tangential displacement applied so far (m).
    u: f64,
}

impl Rig {
    fn new(wall: bool, rescale: bool) -> Self {
        let grains = if wall {
            format!("list = [{{ pos = [0.5, 0.5, {R}], r = {R} }}]")
        } else {
            format!(
                "list = [{{ pos = [0.4, 0.5, 0.5], r = {R} }}, {{ pos = [0.6, 0.5, 0.5], r = {R} }}]"
            )
        };
        let text = format!(
            "dim = 3\n[grains]\nsource = \"list\"\n{grains}\n[material]\ndensity = 2650.0\nfriction = {MU}\nlaw = {{ style = \"hertz_mindlin\", shear_modulus = {G}, poisson = {NU}, tangential_rescale = {rescale} }}\n[box]\nsize = [1.0, 1.0, 1.0]\nwall_friction = {MU}\ngravity = 0.0\n[protocol]\nkind = \"free_run\"\nduration = 1.0\n"
        );
        let s = Scene::from_str(&text, "t", PathBuf::new(), "t", &[]).expect("valid");
        let w = build_world::<D3>(&s, None).expect("world builds");
        Self { w, wall, u: 0.0 }
    }

    /// Effective shear and Young's moduli and radius of the contact.
    fn moduli(&self) -> (f64, f64, f64) {
        let e = 2.0 * G * (1.0 + NU);
        if self.wall {
            (G / (2.0 - NU), e / (1.0 - NU * NU), R)
        } else {
            (G / (2.0 * (2.0 - NU)), e / (2.0 * (1.0 - NU * NU)), R / 2.0)
        }
    }

    /// Mindlin's S_t(δ) = 8G* √(R* δ).
    fn kt(&self, delta: f64) -> f64 {
        let (g, _, rs) = self.moduli();
        8.0 * g * (rs * delta).sqrt()
    }

    /// Hertz's F_n(δ) = 4/3 E* √R* δ^{3/2}.
    fn fn_(&self, delta: f64) -> f64 {
        let (_, e, rs) = self.moduli();
        4.0 / 3.0 * e * rs.sqrt() * delta.powf(1.5)
    }

    /// One step at overlap `delta` with tangential displacement increment `du`; returns the
    /// overlap as the kernel computes it from the positions and the tangential force on the
    /// (first) grain along the tangent (the spring; no dashpot is set).
    fn step(&mut self, delta: f64, du: f64) -> (f64, f64) {
        let v = du / self.w.dt;
        let g = &mut self.w.grains;
        let d = if self.wall {
            g.pos[0] = DVec3::new(0.5, 0.5, R - delta);
            // The wall moves by +du relative to the grain.
            g.vel[0] = DVec3::new(-v, 0.0, 0.0);
            R - g.pos[0].z
        } else {
            g.pos[0] = DVec3::new(0.5 - (R - 0.5 * delta), 0.5, 0.5);
            g.pos[1] = DVec3::new(0.5 + (R - 0.5 * delta), 0.5, 0.5);
            g.vel[1] = DVec3::new(0.0, v, 0.0);
            2.0 * R - (g.pos[1] - g.pos[0]).length()
        };
        self.w.refresh_forces();
        self.u += v * self.w.dt;
        let f = self.w.grains.force[0];
        (d, if self.wall { f.x } else { f.y })
    }

    /// Half the tangential displacement at which the loaded contact would slide: μ F_n / S_t
    /// at δ0 (so F_t / μ F_n = ½ there).
    fn u_half_slip(&self) -> f64 {
        0.5 * MU * self.fn_(DELTA0) / self.kt(DELTA0)
    }
}

/// Load the contact to δ0, displace it tangentially to u0 (half the slip displacement) in 100
/// steps, then reduce δ linearly to 0.2 δ0 in 400 steps with u0 held. Returns the largest
/// relative deviation of F_t from Mindlin and Deresiewicz's no-slip value S_t(δ) u0, capped at
/// μ F_n(δ) once that is smaller (then it slides), over the unloading, and the tangential
/// energies F_t² / (2 S_t(δ)) along it.
fn unload(wall: bool, rescale: bool) -> (f64, Vec<f64>) {
    let mut rig = Rig::new(wall, rescale);
    let u0 = rig.u_half_slip();
    rig.step(DELTA0, 0.0);
    for _ in 0..100 {
        rig.step(DELTA0, u0 / 100.0);
    }
    let (mut worst, mut energies) = (0.0f64, Vec::new());
    for k in 0..=400 {
        let (d, ft) = rig.step(DELTA0 * (1.0 - 0.8 * k as f64 / 400.0), 0.0);
        let want = (rig.kt(d) * rig.u).min(MU * rig.fn_(d));
        worst = worst.max((ft - want).abs() / want);
        energies.push(ft * ft / (2.0 * rig.kt(d)));
    }
    (worst, energies)
}

#[test]
fn an_unloading_contact_follows_mindlins_no_slip_force_until_it_slides() {
    for wall in [false, true] {
        let what = if wall {
            "grain–wall"
        } else {
            "grain–grain"
        };
        // With the rescale F_t = S_t(δ0) u0 Π a_k/a_{k−1} = S_t(δ) u0 up to the rounding of a
        // few hundred products (~1e-16 each), then μ F_n(δ): 1e-9 is far above rounding and
        // far below any modelling difference.
        let (on, e_on) = unload(wall, true);
        assert!(
            on < 1e-9,
            "{what}, rescale on: F_t is {on:.2e} (relative) off the no-slip value"
        );
        // Without it F_t stays at S_t(δ0) u0 until μ F_n(δ) caps it: at δ = 0.63 δ0, where it
        // starts to slide, that is √(1/0.63) − 1 = 26 % above the elastic value (the test
        // above would fail).
        let (off, e_off) = unload(wall, false);
        assert!(
            off > 0.2,
            "{what}, rescale off: F_t only {off:.2e} off the no-slip value"
        );
        // The elastic tangential energy F_t²/(2 S_t) = ½ S_t u0² falls with S_t as the contact
        // unloads; without the rescale it grows as 1/S_t (by √(1/0.63) before sliding).
        for pair in e_on.windows(2) {
            assert!(
                pair[1] <= pair[0] * (1.0 + 1e-12),
                "{what}: the tangential energy grew on unloading: {pair:?}"
            );
        }
        let grown = e_off.iter().copied().fold(0.0, f64::max) / e_off[0];
        assert!(
            grown > 1.2,
            "{what}, rescale off: the energy grew only by {grown}"
        );
    }
}

/// Net work done on the contact's tangential spring over the closed path (δ0, 0) → (δ0, u0) →
/// (δ1, u0) → (δ1, 0) → (δ0, 0) in the (δ, u_t) plane with δ1 = 0.7 δ0 (no slip anywhere), minus
/// the tangential energy left at the end: the energy the cycle dissipated. Also returns the
/// analytic values with and without the rescale, in terms of S_0 = S_t(δ0), S_1 = S_t(δ1).
fn cycle(wall: bool, rescale: bool) -> (f64, f64, f64) {
    let mut rig = Rig::new(wall, rescale);
    let u0 = rig.u_half_slip();
    let delta1 = 0.7 * DELTA0;
    let mut work = 0.0;
    // Tangential moves at fixed δ, from the force there: the spring is linear in u over a
    // step, so the trapezoid rule is exact for the work F_t du done on it (the spring's force
    // on the first body is along its motion relative to the other, so this is the work the
    // drive does). Returns the overlap.
    let mut moves = |rig: &mut Rig, delta: f64, du: f64, n: usize| {
        let (d, mut ft) = rig.step(delta, 0.0);
        for _ in 0..n {
            let (_, f) = rig.step(delta, du);
            work += 0.5 * (ft + f) * du;
            ft = f;
        }
        d
    };
    let d0 = moves(&mut rig, DELTA0, u0 / 100.0, 100);
    for k in 1..=200 {
        rig.step(DELTA0 + (delta1 - DELTA0) * k as f64 / 200.0, 0.0);
    }
    let d1 = moves(&mut rig, delta1, -u0 / 100.0, 100);
    let mut last = (0.0, 0.0);
    for k in 1..=200 {
        last = rig.step(delta1 + (DELTA0 - delta1) * k as f64 / 200.0, 0.0);
    }
    let (d_end, ft_end) = last;
    let left = ft_end * ft_end / (2.0 * rig.kt(d_end));
    let (k0, k1) = (rig.kt(d0), rig.kt(d1));
    // With the rescale: ½ S_0 u0² put in, S_1/S_0 of it kept on unloading, ½ S_1 u0² taken
    // back, nothing left: ½ (S_0 − S_1) u0² dissipated. Without: the spring keeps S_0 u0 while
    // unloaded, is unwound at S_1 to (S_0 − S_1) u0, so the drive takes back
    // S_0 u0² − ½ S_1 u0² and (S_0 − S_1)² u0² / (2 S_0) is left: the cycle creates
    // ½ (S_0 − S_1) u0² + (S_0 − S_1)² u0² / (2 S_0).
    let on = 0.5 * (k0 - k1) * u0 * u0;
    let off = -(0.5 * (k0 - k1) * u0 * u0 + (k0 - k1).powi(2) * u0 * u0 / (2.0 * k0));
    (work - left, on, off)
}

#[test]
fn a_closed_load_unload_cycle_creates_no_energy() {
    for wall in [false, true] {
        let what = if wall {
            "grain–wall"
        } else {
            "grain–grain"
        };
        // The work sums are exact but for rounding (a few hundred terms of ~1e-16): 1e-6.
        let (dissipated, on, _) = cycle(wall, true);
        assert!(
            dissipated >= 0.0 && (dissipated - on).abs() <= 1e-6 * on,
            "{what}, rescale on: dissipated {dissipated:.6e} J, want {on:.6e} J (≥ 0)"
        );
        let (dissipated, _, off) = cycle(wall, false);
        assert!(
            dissipated < 0.0 && (dissipated - off).abs() <= 1e-6 * off.abs(),
            "{what}, rescale off: dissipated {dissipated:.6e} J, want {off:.6e} J"
        );
    }
}

#[test]
fn a_checkpoint_keeps_the_contact_radius_history() {
    // Capture mid-unloading and restore into a fresh world: the restored contact must go on
    // rescaling as the original does (a lost radius history would read as a new contact, and
    // the next step would not rescale).
    for wall in [false, true] {
        let mut rig = Rig::new(wall, true);
        let u0 = rig.u_half_slip();
        rig.step(DELTA0, 0.0);
        for _ in 0..100 {
            rig.step(DELTA0, u0 / 100.0);
        }
        rig.step(0.9 * DELTA0, 0.0);
        let saved = Checkpoint::capture(&rig.w, "k".into());
        let mut copy = Rig::new(wall, true);
        saved.restore(&mut copy.w).expect("restores");
        copy.u = rig.u;
        for k in 1..=10 {
            let delta = (0.9 - 0.02 * k as f64) * DELTA0;
            let (a, b) = (rig.step(delta, 0.0), copy.step(delta, 0.0));
            assert_eq!(
                a.1.to_bits(),
                b.1.to_bits(),
                "wall {wall}: step {k} after the restore"
            );
        }
    }
}
