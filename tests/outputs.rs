//! The per-grain and per-contact dumps against psdem's own state, read back with real readers:
//! the `csv` crate, and VTK's XML readers in Python (`tests/read_vtk.py`, in a venv under the
//! target folder; the test is skipped with a message only when `python3` is missing). Grain ids
//! survive removals and checkpoints.

// Test helpers may panic: a panic here is a failed test with its message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

use psdem::dump::Dumper;
use psdem::math::{D2, D3, Dim, VectorOps};
use psdem::runner::Session;
use psdem::scene::Scene;
use psdem::world::World;
use serde::Deserialize;
use serde_json::Value;

/// 200 disks dissolved fast enough that grains are removed from stage 3 on.
pub const REMOVING: &str = r#"
name = "removing"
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
scheme = "staged"
alpha = 1e-3
target_mass_loss = 0.04
max_shrink_fraction = 0.04
max_shrink_overlap = 50.0
removal_fraction = 0.9
[record]
strain_cells = 16
dump = ["csv", "vtk"]
dump_every = 2
"#;

/// A 3D free run: 60 spheres dropped into a box, settled into a loaded pile.
const PILE_3D: &str = r#"
name = "pile"
dim = 3
seed = 3
[grains]
source = "generate"
count = 60
r_min = 0.8e-3
r_max = 1.2e-3
initial_scale = 1.0
[material]
density = 2650.0
friction = 0.5
law = { style = "linear", kn = 1e7, ks = 1e7 }
damping = { restitution = 0.1, local = 0.7 }
[box]
size = [0.01, 0.01, 0.012]
[protocol]
kind = "free_run"
duration = 0.08
[record]
dump = ["csv", "vtk"]
"#;

pub fn scratch(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("outputs-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Run `text` in process with dumps into `dir`; the world at the end (the last dumped stage).
fn run_with_dumps<D: Dim>(text: &str, dir: &Path) -> (World<D>, u64) {
    let scene = Scene::from_str(text, "test", PathBuf::new(), "test", &[]).unwrap();
    let formats = scene.file.record.dump.clone();
    let dumper = Dumper::create(&dir.join("run.dump"), &dir.join("run.pvd"), &formats).unwrap();
    let mut s = Session::<D>::new(scene, None, None, Some(dumper), false).unwrap();
    for _ in 0..10_000 {
        if s.finished() {
            break;
        }
        s.advance(5000).unwrap();
    }
    assert!(s.finished(), "the run did not finish");
    (s.protocol.world.clone(), s.protocol.stage)
}

/// A row of `grains_S.csv`, read by column name.
#[derive(Debug, Deserialize)]
struct Grain {
    id: u32,
    x_m: f64,
    y_m: f64,
    z_m: Option<f64>,
    radius_m: f64,
    r_over_r0: f64,
    sum_fn_n: f64,
    rot_blocked: u8,
}

/// A row of `contacts_S.csv`.
#[derive(Debug, Deserialize)]
struct Contact {
    id_i: u32,
    id_j: u32,
    fn_n: f64,
    ft_x_n: f64,
    ft_y_n: f64,
    ft_z_n: Option<f64>,
    overlap_m: f64,
}

fn read_csv<T: serde::de::DeserializeOwned>(path: &Path) -> Vec<T> {
    csv::Reader::from_path(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .deserialize()
        .map(|r| r.unwrap())
        .collect()
}

fn close(got: f64, want: f64, what: &str) {
    // Dumps print the shortest digits that read back to the same bits; allow for a reader's
    // own decimal conversion.
    assert!(
        (got - want).abs() <= 1e-12 * want.abs().max(1e-300),
        "{what}: read {got}, psdem has {want}"
    );
}

/// The index file's stages and grain counts.
fn index(dir: &Path) -> Vec<(u64, usize)> {
    let text = std::fs::read_to_string(dir.join("run.dump/index.csv")).unwrap();
    let mut r = csv::Reader::from_reader(text.as_bytes());
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            (rec[0].parse().unwrap(), rec[3].parse().unwrap())
        })
        .collect()
}

/// The last dumped stage's CSV files equal the world.
fn csv_equals_world<D: Dim>(dir: &Path, w: &World<D>, stage: u64) {
    let g = &w.grains;
    let grains: Vec<Grain> = read_csv(&dir.join(format!("run.dump/grains_{stage:06}.csv")));
    assert_eq!(grains.len(), g.len());
    for (k, row) in grains.iter().enumerate() {
        let p = D::to_xyz(g.pos[k]);
        assert_eq!(row.id, g.id[k]);
        close(row.x_m, p[0], "x");
        close(row.y_m, p[1], "y");
        assert_eq!(row.z_m.is_some(), D::DIM == 3);
        close(row.z_m.unwrap_or(0.0), p[2], "z");
        close(row.radius_m, g.radius[k], "radius");
        close(row.r_over_r0, g.radius[k] / g.radius0[k], "R/R0");
        close(row.sum_fn_n, g.sum_fn[k], "sum_fn");
        assert_eq!(row.rot_blocked == 1, g.rot_blocked[k]);
    }
    let contacts = w.grain_contacts(0.0);
    let rows: Vec<Contact> = read_csv(&dir.join(format!("run.dump/contacts_{stage:06}.csv")));
    assert_eq!(rows.len(), contacts.len());
    let loaded = contacts.iter().filter(|c| c.fn_ > 0.0).count();
    assert!(loaded >= 20, "only {loaded} loaded contacts");
    for (c, row) in contacts.iter().zip(&rows) {
        let ft = D::to_xyz(c.ft);
        assert_eq!((row.id_i, row.id_j), (g.id[c.i], g.id[c.j]));
        close(row.fn_n, c.fn_, "F_N");
        close(row.ft_x_n, ft[0], "F_T x");
        close(row.ft_y_n, ft[1], "F_T y");
        close(row.ft_z_n.unwrap_or(0.0), ft[2], "F_T z");
        close(row.overlap_m, c.overlap, "overlap");
    }
}

/// The venv's Python with VTK, made on first use; `None` (the test skips) without python3.
fn python_with_vtk() -> Option<PathBuf> {
    static LOCK: Mutex<()> = Mutex::new(());
    let _guard = LOCK
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("SKIPPED: python3 is not installed, so the VTK files are not read back");
        return None;
    }
    let venv = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("pyenv");
    let python = venv.join("bin/python");
    let has_vtk = |py: &Path| {
        Command::new(py)
            .args(["-c", "import vtkmodules.vtkIOXML"])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if !has_vtk(&python) {
        let ok = Command::new("python3")
            .args(["-m", "venv"])
            .arg(&venv)
            .status()
            .unwrap();
        assert!(ok.success(), "python3 -m venv {} failed", venv.display());
        let out = Command::new(venv.join("bin/pip"))
            .args(["install", "--quiet", "vtk"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "pip install vtk failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(has_vtk(&python), "vtk installed but does not import");
    }
    Some(python)
}

/// The collection and its files as VTK reads them.
fn read_vtk(python: &Path, pvd: &Path) -> Vec<Value> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/read_vtk.py");
    let out = Command::new(python).arg(script).arg(pvd).output().unwrap();
    assert!(
        out.status.success(),
        "read_vtk.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice::<Value>(&out.stdout)
        .unwrap()
        .as_array()
        .unwrap()
        .clone()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

fn values<'a>(data: &'a Value, kind: &str, name: &str) -> &'a Vec<Value> {
    data[kind][name]["values"]
        .as_array()
        .unwrap_or_else(|| panic!("no {kind} array {name}"))
}

/// The last stage's two `.vtp` files, as VTK reads them, equal the world.
fn vtk_equals_world<D: Dim>(sets: &[Value], w: &World<D>, stage: u64) {
    let g = &w.grains;
    let part = |name: &str| {
        sets.iter()
            .find(|s| s["timestep"] == stage.to_string().as_str() && s["name"] == name)
            .unwrap_or_else(|| panic!("no {name} at timestep {stage}"))
    };
    let grains = &part("grains")["data"];
    let points = grains["points"].as_array().unwrap();
    assert_eq!(points.len(), g.len());
    assert_eq!(grains["verts"].as_u64(), Some(g.len() as u64));
    let ids = values(grains, "point_data", "id");
    for k in 0..g.len() {
        let p = D::to_xyz(g.pos[k]);
        for a in 0..3 {
            close(f(&points[k][a]), p[a], "VTK point");
        }
        assert_eq!(f(&ids[k]), f64::from(g.id[k]));
        close(
            f(&values(grains, "point_data", "radius")[k]),
            g.radius[k],
            "VTK radius",
        );
        close(
            f(&values(grains, "point_data", "sum_fn")[k]),
            g.sum_fn[k],
            "VTK sum_fn",
        );
        let v = D::to_xyz(g.vel[k]);
        let vel = &values(grains, "point_data", "velocity")[k];
        for a in 0..3 {
            close(f(&vel[a]), v[a], "VTK velocity");
        }
        assert_eq!(grains["cells"][k][0], 1, "VTK_VERTEX");
    }
    let contacts = &part("contacts")["data"];
    let want = w.grain_contacts(0.0);
    assert_eq!(contacts["lines"].as_u64(), Some(want.len() as u64));
    for (n, c) in want.iter().enumerate() {
        let cell = &contacts["cells"][n];
        assert_eq!(cell[0], 3, "VTK_LINE");
        // The line joins the two grains' centres (points are the grains, in slot order).
        assert_eq!(cell[1], serde_json::json!([c.i, c.j]));
        assert_eq!(
            f(&values(contacts, "cell_data", "id_i")[n]),
            f64::from(g.id[c.i])
        );
        close(f(&values(contacts, "cell_data", "fn")[n]), c.fn_, "VTK F_N");
        close(
            f(&values(contacts, "cell_data", "ft_mag")[n]),
            c.ft.length(),
            "VTK |F_T|",
        );
        close(
            f(&values(contacts, "cell_data", "overlap")[n]),
            c.overlap,
            "VTK overlap",
        );
    }
}

#[test]
fn dumps_of_a_2d_run_hold_what_psdem_computed_and_ids_survive_removals() {
    let dir = scratch("2d");
    let (w, last) = run_with_dumps::<D2>(REMOVING, &dir);
    let stages = index(&dir);
    let numbers: Vec<u64> = stages.iter().map(|s| s.0).collect();
    let mut want: Vec<u64> = (0..=last).filter(|s| s % 2 == 0).collect();
    if last % 2 != 0 {
        want.push(last);
    }
    assert_eq!(numbers, want, "every 2nd stage and the last");
    let (first, end) = (stages[0].1, stages[stages.len() - 1].1);
    assert!(end < first, "grains were removed: {first} → {end}");
    csv_equals_world(&dir, &w, last);

    // Every grain keeps its id: each later stage's ids are stage 0's less the removed ones, and
    // the same id has the same R0 (= R / (R/R0)) and has stayed near where it was (grains are
    // ~14 radii apart on average, so a shuffled id would land far away).
    let stage0: BTreeMap<u32, Grain> = read_csv::<Grain>(&dir.join("run.dump/grains_000000.csv"))
        .into_iter()
        .map(|g| (g.id, g))
        .collect();
    for &s in &numbers[1..] {
        let rows: Vec<Grain> = read_csv(&dir.join(format!("run.dump/grains_{s:06}.csv")));
        let ids: BTreeSet<u32> = rows.iter().map(|g| g.id).collect();
        assert_eq!(ids.len(), rows.len(), "ids are unique at stage {s}");
        for g in &rows {
            let g0 = &stage0[&g.id];
            close(g.radius_m / g.r_over_r0, g0.radius_m, "R0 of the same id");
            let moved = (g.x_m - g0.x_m).hypot(g.y_m - g0.y_m);
            assert!(moved < 4.0 * g0.radius_m, "grain {} moved {moved} m", g.id);
        }
    }
    if let Some(python) = python_with_vtk() {
        let sets = read_vtk(&python, &dir.join("run.pvd"));
        let steps: Vec<String> = sets
            .iter()
            .filter(|s| s["part"] == "0")
            .map(|s| s["timestep"].as_str().unwrap().to_owned())
            .collect();
        let want: Vec<String> = numbers.iter().map(u64::to_string).collect();
        assert_eq!(steps, want, "the collection indexes every dumped stage");
        vtk_equals_world(&sets, &w, last);
        let grains = &sets[sets.len() - 2]["data"];
        let stage = f(&values(grains, "field_data", "stage")[0]);
        assert_eq!(stage, last as f64);
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn dumps_of_a_3d_free_run_hold_what_psdem_computed() {
    let dir = scratch("3d");
    let (w, last) = run_with_dumps::<D3>(PILE_3D, &dir);
    assert_eq!(
        index(&dir),
        [(last, w.grains.len())],
        "a free run dumps its end"
    );
    csv_equals_world(&dir, &w, last);
    if let Some(python) = python_with_vtk() {
        let sets = read_vtk(&python, &dir.join("run.pvd"));
        assert_eq!(sets.len(), 2, "one stage, two parts");
        vtk_equals_world(&sets, &w, last);
    }
    std::fs::remove_dir_all(dir).ok();
}
