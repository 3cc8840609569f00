//! The physics core against analytic solutions, for D2 and D3 where it
//! applies: binary impacts (linear and Hertz), restitution, friction, energy conservation, and
//! bitwise determinism across thread counts.

// Test helpers may panic: a panic here is a failed test with its message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use psdem::math::{D2, D3, Dim, VectorOps};
use psdem::scene::{Scene, build_world};
use psdem::world::{Side, WallMode, World};

/// A scene with an explicit grain list, no gravity, walls as given, a free run.
fn scene(dim: u8, law: &str, damping: &str, friction: f64, grains: &str, extra: &str) -> Scene {
    let size = if dim == 2 {
        "[1.0, 1.0]"
    } else {
        "[1.0, 1.0, 1.0]"
    };
    let text = format!(
        r#"
dim = {dim}
[grains]
source = "list"
{grains}
[material]
density = 2650.0
friction = {friction}
law = {law}
damping = {damping}
[box]
size = {size}
gravity = 0.0
{extra}
[protocol]
kind = "free_run"
duration = 1.0
"#
    );
    Scene::from_str(&text, "test", PathBuf::new(), "test", &[]).expect("test scene is valid")
}

fn world<D: Dim>(s: &Scene) -> World<D> {
    build_world::<D>(s, None).expect("world builds")
}

/// Run a two-grain head-on collision; returns (contact time, max overlap, max force, speed ratio).
fn binary_impact<D: Dim>(w: &mut World<D>, max_steps: usize) -> (f64, f64, f64, f64) {
    let v0 = (w.grains.vel[1] - w.grains.vel[0]).length();
    let (mut t_in, mut t_out, mut dmax, mut fmax) = (None, None, 0.0f64, 0.0f64);
    for _ in 0..max_steps {
        w.step();
        let d = (w.grains.pos[1] - w.grains.pos[0]).length();
        let overlap = w.grains.radius[0] + w.grains.radius[1] - d;
        if overlap > 0.0 {
            t_in.get_or_insert(w.time - 0.5 * w.dt);
            dmax = dmax.max(overlap);
            fmax = fmax.max(w.grains.force[0].length());
        } else if t_in.is_some() && t_out.is_none() {
            t_out = Some(w.time - 0.5 * w.dt);
            break;
        }
    }
    let tc = t_out.expect("the grains separate") - t_in.expect("the grains touch");
    let v1 = (w.grains.vel[1] - w.grains.vel[0]).length();
    (tc, dmax, fmax, v1 / v0)
}

fn within(got: f64, want: f64, tol: f64, what: &str) {
    assert!(
        ((got - want) / want).abs() <= tol,
        "{what}: got {got:.6e}, want {want:.6e} (±{:.1} %)",
        tol * 100.0
    );
}

fn pair_list(dim: u8, r: f64, v: f64) -> String {
    let z = if dim == 3 { ", 0.5" } else { "" };
    let vz = if dim == 3 { ", 0.0" } else { "" };
    format!(
        "list = [{{ pos = [{:.6}, 0.5{z}], r = {r}, vel = [{v}, 0.0{vz}] }}, {{ pos = [{:.6}, 0.5{z}], r = {r}, vel = [{}, 0.0{vz}] }}]",
        0.5 - r - 1e-9,
        0.5 + r + 1e-9,
        -v
    )
}

fn linear_impact<D: Dim>() {
    let (r, v, kn) = (1e-3, 0.1, 1e6);
    let s = scene(
        D::DIM as u8,
        &format!("{{ style = \"linear\", kn = {kn}, ks = {kn} }}"),
        "{}",
        0.5,
        &pair_list(D::DIM as u8, r, v),
        "[time]\nfraction = 0.005",
    );
    let mut w = world::<D>(&s);
    let m = w.grains.mass[0];
    let mstar = m / 2.0;
    let (tc, dmax, fmax, ratio) = binary_impact(&mut w, 200_000);
    within(
        tc,
        std::f64::consts::PI * (mstar / kn).sqrt(),
        0.01,
        "linear contact time",
    );
    within(
        dmax,
        2.0 * v * (mstar / kn).sqrt(),
        0.01,
        "linear max overlap",
    );
    within(
        fmax,
        kn * 2.0 * v * (mstar / kn).sqrt(),
        0.01,
        "linear max force",
    );
    within(ratio, 1.0, 1e-3, "elastic rebound");
}

#[test]
fn linear_spring_impact_matches_analytic_2d() {
    linear_impact::<D2>();
}

#[test]
fn linear_spring_impact_matches_analytic_3d() {
    linear_impact::<D3>();
}

fn restitution<D: Dim>(e: f64) {
    let s = scene(
        D::DIM as u8,
        "{ style = \"linear\", kn = 1e6, ks = 1e6 }",
        &format!("{{ restitution = {e} }}"),
        0.5,
        &pair_list(D::DIM as u8, 1e-3, 0.1),
        "[time]\nfraction = 0.005",
    );
    let mut w = world::<D>(&s);
    let (_, _, _, ratio) = binary_impact(&mut w, 200_000);
    within(ratio, e, 0.02, &format!("restitution {e}"));
}

#[test]
fn viscous_damping_gives_the_requested_restitution() {
    for e in [0.3, 0.5, 0.9] {
        restitution::<D2>(e);
        restitution::<D3>(e);
    }
}

/// Chung & Ooi (2011) benchmark tests 1–3: Hertz impacts.
#[test]
fn hertz_impacts_match_chung_and_ooi() {
    // Test 1: two glass spheres head-on, ±10 m/s.
    let (e, nu, rho, r, v) = (48e9, 0.2, 2800.0, 0.01, 10.0);
    let g = e / (2.0 * (1.0 + nu));
    let text = format!(
        "dim = 3\n[grains]\nsource = \"list\"\nlist = [{{ pos = [0.3, 0.5, 0.5], r = {r}, vel = [{v}, 0, 0] }}, {{ pos = [{}, 0.5, 0.5], r = {r}, vel = [{}, 0, 0] }}]\n[material]\ndensity = {rho}\nfriction = 0.0\nlaw = {{ style = \"hertz_mindlin\", shear_modulus = {g}, poisson = {nu} }}\n[box]\nsize = [1.0, 1.0, 1.0]\ngravity = 0.0\n[time]\nfraction = 0.05\n[protocol]\nkind = \"free_run\"\nduration = 1.0\n",
        0.3 + 2.0 * r + 1e-9,
        -v
    );
    let s = Scene::from_str(&text, "t", PathBuf::new(), "t", &[]).expect("valid");
    let mut w = world::<D3>(&s);
    let (tc, dmax, fmax, ratio) = binary_impact(&mut w, 2_000_000);
    within(fmax, 10.70e3, 0.01, "test 1 Fmax");
    within(dmax, 274.1e-6, 0.01, "test 1 δmax");
    within(tc, 40.3e-6, 0.01, "test 1 contact time");
    within(ratio, 1.0, 2e-3, "test 1 elastic");
    // Tests 2 and 3: a sphere on a rigid plane (the floor wall).
    for (e, nu, rho, r, v, fwant, dwant, twant) in [
        (70e9, 0.3, 2699.0, 0.1, 0.2, 11.37e3, 49.7e-6, 732e-6),
        (380e9, 0.23, 4000.0, 2.5e-3, 3.9, 615.0, 8.09e-6, 6.10e-6),
    ] {
        let g = e / (2.0 * (1.0 + nu));
        let text = format!(
            "dim = 3\n[grains]\nsource = \"list\"\nlist = [{{ pos = [0.5, 0.5, {}], r = {r}, vel = [0, 0, {}] }}]\n[material]\ndensity = {rho}\nfriction = 0.0\nlaw = {{ style = \"hertz_mindlin\", shear_modulus = {g}, poisson = {nu} }}\n[box]\nsize = [1.0, 1.0, 1.0]\ngravity = 0.0\n[time]\nfraction = 0.05\n[protocol]\nkind = \"free_run\"\nduration = 1.0\n",
            r + 1e-9,
            -v
        );
        let s = Scene::from_str(&text, "t", PathBuf::new(), "t", &[]).expect("valid");
        let mut w = world::<D3>(&s);
        let (mut t_in, mut t_out, mut dmax, mut fmax) = (None, None, 0.0f64, 0.0f64);
        for _ in 0..5_000_000 {
            w.step();
            let overlap = r - w.grains.pos[0].z;
            if overlap > 0.0 {
                t_in.get_or_insert(w.time - 0.5 * w.dt);
                dmax = dmax.max(overlap);
                fmax = fmax.max(w.walls[4].force);
            } else if t_in.is_some() {
                t_out = Some(w.time - 0.5 * w.dt);
                break;
            }
        }
        let tc = t_out.expect("rebounds") - t_in.expect("touches");
        within(fmax, fwant, 0.01, "plane Fmax");
        within(dmax, dwant, 0.01, "plane δmax");
        within(tc, twant, 0.01, "plane contact time");
        within(w.grains.vel[0].z, v, 2e-3, "plane elastic rebound");
    }
}

/// A grain sliding on a frictional floor decelerates at μg while it slides.
fn sliding<D: Dim>() {
    let (mu, g, r, kn) = (0.3, 9.81, 1e-3, 1e7);
    // In 3D the middle coordinate is the depth; the last is the height above the floor.
    let z = if D::DIM == 3 { ", 0.5" } else { "" };
    let vz = if D::DIM == 3 { ", 0.0" } else { "" };
    let rho = 2650.0;
    let m = rho * D::grain_volume(r);
    let y = r - m * g / kn; // resting overlap
    let text = format!(
        "dim = {}\n[grains]\nsource = \"list\"\nlist = [{{ pos = [0.2{z}, {y}], r = {r}, vel = [0.5{vz}, 0.0], blocked = true }}]\n[material]\ndensity = {rho}\nfriction = 0.0\nlaw = {{ style = \"linear\", kn = {kn}, ks = {kn} }}\ndamping = {{ restitution = 0.2 }}\n[box]\nsize = {}\nwall_friction = {mu}\ngravity = {g}\n[time]\nfraction = 0.02\n[protocol]\nkind = \"free_run\"\nduration = 1.0\n",
        D::DIM,
        if D::DIM == 2 {
            "[1.0, 1.0]"
        } else {
            "[1.0, 1.0, 1.0]"
        }
    );
    let s = Scene::from_str(&text, "t", PathBuf::new(), "t", &[]).expect("valid");
    let mut w = world::<D>(&s);
    // Let the tangential spring reach the Coulomb limit, then measure the deceleration.
    while w.time < 0.01 {
        w.step();
    }
    let (t1, v1) = (w.time, D::get(w.grains.vel[0], 0));
    while w.time < 0.05 {
        w.step();
    }
    let (t2, v2) = (w.time, D::get(w.grains.vel[0], 0));
    let decel = (v1 - v2) / (t2 - t1);
    within(
        decel,
        mu * g,
        0.01,
        &format!("{}D sliding deceleration", D::DIM),
    );
}

#[test]
fn sliding_on_a_frictional_wall_decelerates_at_mu_g() {
    sliding::<D2>();
    sliding::<D3>();
}

/// An oblique impact that slides throughout: tangential impulse = μ × normal impulse.
fn oblique<D: Dim>() {
    let (mu, r) = (0.3, 1e-3);
    // In 3D the middle coordinate is the depth; the last is the height above the floor.
    let z = if D::DIM == 3 { ", 0.5" } else { "" };
    let vz = if D::DIM == 3 { ", 0.0" } else { "" };
    let text = format!(
        "dim = {}\n[grains]\nsource = \"list\"\nlist = [{{ pos = [0.2{z}, {}], r = {r}, vel = [1.0{vz}, -0.2] }}]\n[material]\ndensity = 2650.0\nfriction = 0.0\nlaw = {{ style = \"linear\", kn = 1e6, ks = 1e6 }}\n[box]\nsize = {}\nwall_friction = {mu}\ngravity = 0.0\n[time]\nfraction = 0.005\n[protocol]\nkind = \"free_run\"\nduration = 1.0\n",
        D::DIM,
        r + 1e-7,
        if D::DIM == 2 {
            "[1.0, 1.0]"
        } else {
            "[1.0, 1.0, 1.0]"
        }
    );
    let s = Scene::from_str(&text, "t", PathBuf::new(), "t", &[]).expect("valid");
    let mut w = world::<D>(&s);
    let v0 = w.grains.vel[0];
    let mut touched = false;
    for _ in 0..1_000_000 {
        w.step();
        let overlap = r - D::get(w.grains.pos[0], D::VERTICAL);
        if overlap > 0.0 {
            touched = true;
        } else if touched {
            break;
        }
    }
    let dv = w.grains.vel[0] - v0;
    let ratio = -D::get(dv, 0) / D::get(dv, D::VERTICAL);
    within(
        ratio,
        mu,
        0.01,
        &format!("{}D Coulomb impulse ratio", D::DIM),
    );
}

#[test]
fn oblique_sliding_impact_gives_the_coulomb_impulse_ratio() {
    oblique::<D2>();
    oblique::<D3>();
}

/// A lattice-free random gas of grains in a closed box: total energy is conserved.
fn energy<D: Dim>(law: &str, fraction: f64) -> f64 {
    let dim = D::DIM as u8;
    let size = if dim == 2 {
        "[0.03, 0.03]"
    } else {
        "[0.012, 0.012, 0.012]"
    };
    let text = format!(
        "dim = {dim}\nseed = 5\n[grains]\nsource = \"generate\"\ncount = 300\nr_min = 0.4e-3\nr_max = 0.6e-3\ninitial_scale = 1.0\n[material]\ndensity = 2650.0\nfriction = 0.0\nlaw = {law}\n[box]\nsize = {size}\ngravity = 0.0\n[time]\nfraction = {fraction}\n[protocol]\nkind = \"free_run\"\nduration = 1.0\n"
    );
    let s = Scene::from_str(&text, "t", PathBuf::new(), "t", &[]).expect("valid");
    let mut w = world::<D>(&s);
    // Random velocities from a fixed generator.
    let mut state = 12345u64;
    for k in 0..w.grains.len() {
        let mut v = D::Vector::ZERO;
        for a in 0..D::DIM {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            D::set(
                &mut v,
                a,
                ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.4,
            );
        }
        w.grains.vel[k] = v;
    }
    w.refresh_forces();
    let e0 = w.grains.kinetic_energy() + w.elastic_energy();
    let mut worst = 0.0f64;
    for n in 0..100_000 {
        w.step();
        if n % 1000 == 999 {
            let e = w.grains.kinetic_energy() + w.elastic_energy();
            worst = worst.max(((e - e0) / e0).abs());
        }
    }
    assert!(
        w.rebuilds > 10,
        "the grains moved enough to rebuild the neighbour list ({})",
        w.rebuilds
    );
    eprintln!("{}D {law} fraction {fraction}: drift {worst:.3e}", D::DIM);
    worst
}

#[test]
fn energy_is_conserved_without_damping_or_friction() {
    // Δt = 0.03 √(m_min/k): the error is integration error (at 0.05 the 2D drift is 1.4e-4, at
    // 0.025 it is 1.2e-5), so the bound holds with a step fine enough for it.
    for (name, drift) in [
        (
            "2D linear",
            energy::<D2>("{ style = \"linear\", kn = 1e6, ks = 1e6 }", 0.03),
        ),
        (
            "3D linear",
            energy::<D3>("{ style = \"linear\", kn = 1e6, ks = 1e6 }", 0.03),
        ),
        (
            "3D Hertz",
            energy::<D3>(
                "{ style = \"hertz_mindlin\", shear_modulus = 1e8, poisson = 0.3 }",
                0.03,
            ),
        ),
    ] {
        assert!(
            drift <= 1e-4,
            "{name}: relative energy drift {drift:.2e} > 1e-4 over 1e5 steps"
        );
    }
}

/// State after `steps` steps of a dense, frictional, damped box on `threads` threads: every
/// grain's position, velocity, angular velocity and last force, torque and ΣF_N, and the walls'
/// positions, as bits.
fn state_after<D: Dim>(threads: usize, steps: usize) -> Vec<u64> {
    state_in_chunks::<D>(threads, steps, &[1], false)
}

/// As [`state_after`], the steps taken by `World::steps` in chunks cycling through `chunks`,
/// with the top wall a servo wall at 10 kPa when `servo`.
fn state_in_chunks<D: Dim>(threads: usize, steps: usize, chunks: &[u64], servo: bool) -> Vec<u64> {
    state_of::<D>(threads, steps, chunks, servo, true, false)
}

/// As [`state_in_chunks`], the AVX2 copies of the contact kernel and of the per-grain pass
/// allowed (`wide`) or not; with `free_fall`, local damping on grains in contact only, and
/// 4,999 grains instead of 5,000 (so that the AVX2 pass, four grains at a time, has a tail).
fn state_of<D: Dim>(
    threads: usize,
    steps: usize,
    chunks: &[u64],
    servo: bool,
    wide: bool,
    free_fall: bool,
) -> Vec<u64> {
    let dim = D::DIM as u8;
    let (size, law) = if dim == 2 {
        ("[0.06, 0.06]", "{ style = \"linear\", kn = 1e8, ks = 1e8 }")
    } else {
        (
            "[0.02, 0.02, 0.02]",
            "{ style = \"hertz_mindlin\", shear_modulus = 2.9e9, poisson = 0.3 }",
        )
    };
    let count = if free_fall { 4999 } else { 5000 };
    let text = format!(
        "dim = {dim}\nseed = 9\n[grains]\nsource = \"generate\"\ncount = {count}\nr_min = 0.2e-3\nr_max = 0.3e-3\ninitial_scale = 1.0\n[material]\ndensity = 2650.0\nfriction = 0.5\nlaw = {law}\ndamping = {{ restitution = 0.5, local = 0.3 }}\n[box]\nsize = {size}\ngravity = 9.81\n[time]\nthreads = {threads}\n[protocol]\nkind = \"free_run\"\nduration = 1.0\n"
    );
    let s = Scene::from_str(&text, "t", PathBuf::new(), "t", &[]).expect("valid");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| {
        let mut w = world::<D>(&s);
        w.parallel = threads > 1;
        w.wide_kernel = wide;
        w.free_fall = free_fall;
        if servo {
            for wall in &mut w.walls {
                if wall.axis == D::VERTICAL && wall.side == Side::Upper {
                    wall.mode = WallMode::Servo { stress: 1e4 };
                }
            }
        }
        let mut done = 0;
        for &k in chunks.iter().cycle() {
            let k = k.min((steps - done) as u64);
            if k == 0 {
                break;
            }
            if k == 1 {
                w.step();
            } else {
                w.steps(k);
            }
            done += k as usize;
        }
        let g = &w.grains;
        let mut out = Vec::new();
        for k in 0..g.len() {
            out.extend(D::to_xyz(g.pos[k]).map(f64::to_bits));
            out.extend(D::to_xyz(g.vel[k]).map(f64::to_bits));
            out.extend(D::ang_to_xyz(g.omega[k]).map(f64::to_bits));
            // The last step's sums too: ΣF_N drives dissolution but moves no grain.
            out.extend(D::to_xyz(g.force[k]).map(f64::to_bits));
            out.extend(D::ang_to_xyz(g.torque[k]).map(f64::to_bits));
            out.push(g.sum_fn[k].to_bits());
        }
        out.extend(w.walls.iter().map(|wall| wall.position.to_bits()));
        out
    })
}

#[test]
fn steps_in_chunks_give_the_bits_of_single_steps() {
    // The fused pass (closing kick of one step, opening kick and drift of the next) must not
    // change a bit, with local damping, a servo wall, one or two threads.
    for servo in [false, true] {
        let a = state_in_chunks::<D2>(1, 700, &[1], servo);
        let b = state_in_chunks::<D2>(1, 700, &[7, 50, 1, 93], servo);
        assert!(
            a == b,
            "2D (servo {servo}): chunked steps differ from single steps"
        );
        let c = state_in_chunks::<D2>(2, 700, &[50], servo);
        assert!(
            a == c,
            "2D (servo {servo}): chunked steps on 2 threads differ"
        );
        let a = state_in_chunks::<D3>(1, 300, &[1], servo);
        let b = state_in_chunks::<D3>(2, 300, &[13, 50], servo);
        assert!(
            a == b,
            "3D (servo {servo}): chunked steps differ from single steps"
        );
    }
}

#[test]
fn one_two_and_three_threads_give_bitwise_identical_states() {
    let a = state_after::<D2>(1, 1500);
    let b = state_after::<D2>(2, 1500);
    assert!(a == b, "2D: 1 and 2 threads differ");
    let c = state_after::<D2>(3, 1500);
    assert!(a == c, "2D: 1 and 3 threads differ");
    let a = state_after::<D3>(1, 600);
    let b = state_after::<D3>(2, 600);
    assert!(a == b, "3D: 1 and 2 threads differ");
}

#[test]
fn the_avx2_kernel_gives_the_bits_of_the_baseline_kernel() {
    // The contact kernel's copy compiled for AVX2 runs the same IEEE operations lane by lane;
    // on a CPU without AVX2 both runs take the baseline copy (and the test says so).
    if !psdem::world::wide_kernel_available() {
        eprintln!("this CPU has no AVX2: both runs use the baseline kernel");
    }
    let a = state_of::<D2>(1, 1500, &[1], true, false, false);
    let b = state_of::<D2>(1, 1500, &[1], true, true, false);
    assert!(
        a == b,
        "2D linear: the AVX2 kernel differs from the baseline"
    );
    let a = state_of::<D3>(1, 600, &[1], true, false, false);
    let b = state_of::<D3>(2, 600, &[1], true, true, false);
    assert!(
        a == b,
        "3D Hertz–Mindlin: the AVX2 kernel differs from the baseline"
    );
    // The per-grain pass's AVX2 copy with damping on grains in contact only, its fused pass
    // (chunks of several steps) and a share whose grain count is not a multiple of four.
    let a = state_of::<D2>(1, 1000, &[1, 7, 50], false, false, true);
    let b = state_of::<D2>(2, 1000, &[1, 7, 50], false, true, true);
    assert!(
        a == b,
        "2D, damping in contact only: the AVX2 passes differ from the baseline"
    );
    let a = state_of::<D3>(1, 400, &[1, 7, 50], false, false, true);
    let b = state_of::<D3>(1, 400, &[1, 7, 50], false, true, true);
    assert!(
        a == b,
        "3D, damping in contact only: the AVX2 passes differ from the baseline"
    );
}

/// Regression: removing grains compacted the pair list's springs but not its normal forces, so
/// the measurements of that stage read other pairs' forces.
fn contact_forces_after_removal<D: Dim>() {
    let dim = D::DIM;
    // A lattice of slightly different grains, each overlapping its lattice neighbours.
    let (n, r, spacing): (usize, f64, f64) = (if dim == 2 { 20 } else { 8 }, 1e-3, 1.9e-3);
    let mut list = Vec::new();
    for k in 0..n.pow(dim as u32) {
        let (x, y, z) = (k % n, (k / n) % n, k / (n * n));
        let c = |i: usize| (i as f64 + 1.0) * spacing;
        let rk = r * (1.0 + 0.01 * ((k * 37) % 11) as f64);
        let pos = if dim == 2 {
            format!("[{}, {}]", c(x), c(y))
        } else {
            format!("[{}, {}, {}]", c(x), c(y), c(z))
        };
        list.push(format!("{{ pos = {pos}, r = {rk} }}"));
    }
    let side = (n as f64 + 1.0) * spacing;
    let size = vec![side.to_string(); dim].join(", ");
    let text = format!(
        "dim = {dim}\n[grains]\nsource = \"list\"\nlist = [{}]\n[material]\ndensity = 2650.0\nfriction = 0.5\nlaw = {{ style = \"linear\", kn = 1e7, ks = 1e7 }}\ndamping = {{ local = 0.7 }}\n[box]\nsize = [{size}]\ngravity = 0.0\n[protocol]\nkind = \"free_run\"\nduration = 1.0\n",
        list.join(", ")
    );
    let s = Scene::from_str(&text, "t", PathBuf::new(), "t", &[]).expect("valid");
    let mut w = world::<D>(&s);
    w.steps(5);
    let keep: Vec<bool> = (0..w.grains.len()).map(|k| k % 7 != 3).collect();
    assert!(w.remove_grains(&keep) > 0);
    let kept = w.grain_contacts(0.0);
    let mut fresh = w.clone();
    fresh.refresh_forces();
    let want: std::collections::HashMap<(u32, u32), f64> = fresh
        .grain_contacts(0.0)
        .iter()
        .map(|c| ((fresh.grains.id[c.i], fresh.grains.id[c.j]), c.fn_))
        .collect();
    let loaded = kept.iter().filter(|c| c.fn_ > 0.0).count();
    assert!(loaded > 100, "{dim}D: only {loaded} loaded contacts");
    for c in &kept {
        let key = (w.grains.id[c.i], w.grains.id[c.j]);
        let f = want.get(&key).copied().unwrap_or(0.0);
        assert!(
            (c.fn_ - f).abs() <= 1e-9 * f.abs().max(1e-12),
            "{dim}D: pair {key:?} reads F_n = {} after the removal, a fresh computation gives {f}",
            c.fn_
        );
    }
}

#[test]
fn removing_grains_keeps_each_contacts_own_normal_force() {
    contact_forces_after_removal::<D2>();
    contact_forces_after_removal::<D3>();
}
