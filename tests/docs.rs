//! The reference tables of the docs against the code: `docs/scenes.md` (every scene key, its
//! default and its range) and the metrics columns of `docs/outputs.md` (the fields of
//! `StageMetrics`, in the order the CSV writes them).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use psdem::report::StageMetrics;
use psdem::scene::Scene;
use toml::Value;

fn doc(name: &str) -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(name)).unwrap()
}

/// The cells of every table row whose first cell is a backticked key.
fn rows(markdown: &str) -> Vec<Vec<String>> {
    markdown
        .lines()
        .filter(|l| l.starts_with("| `"))
        .map(|l| {
            // `\|` inside a cell is an escaped bar.
            let l = l.replace("\\|", "\u{1}");
            l.trim_matches('|')
                .split('|')
                .map(|c| c.trim().replace('\u{1}', "|"))
                .collect()
        })
        .collect()
}

fn unquote(cell: &str) -> Option<&str> {
    cell.strip_prefix('`')?.strip_suffix('`')
}

#[derive(Debug)]
struct Row {
    key: String,
    default: String,
    allowed: String,
}

fn scene_rows() -> Vec<Row> {
    let rows: Vec<Row> = rows(&doc("docs/scenes.md"))
        .into_iter()
        .map(|c| {
            assert_eq!(c.len(), 5, "a scene row has 5 cells: {c:?}");
            Row {
                key: unquote(&c[0]).unwrap().to_owned(),
                default: c[2].clone(),
                allowed: c[3].clone(),
            }
        })
        .collect();
    assert!(rows.len() > 60, "only {} rows", rows.len());
    rows
}

/// Every leaf of a TOML tree as `a.b.c`; an array of tables is a leaf and is also entered
/// through its first element as `a[].b`.
fn flatten(v: &Value, prefix: &str, out: &mut BTreeMap<String, Value>) {
    let join = |k: &str| {
        if prefix.is_empty() {
            k.to_owned()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        Value::Table(t) => {
            for (k, v) in t {
                flatten(v, &join(k), out);
            }
        }
        Value::Array(a) if a.first().is_some_and(Value::is_table) => {
            out.insert(prefix.to_owned(), v.clone());
            flatten(&a[0], &format!("{prefix}[]"), out)
        }
        _ => {
            out.insert(prefix.to_owned(), v.clone());
        }
    }
}

/// Minimal scenes, one per variant, holding only required keys (and the variant's choice).
fn variants(dir: &Path) -> Vec<(String, PathBuf)> {
    let csv = dir.join("g.csv");
    std::fs::write(
        &csv,
        "x,y,z,r\n0.005,0.005,0.005,0.001\n0.01,0.005,0.005,0.001\n",
    )
    .unwrap();
    let texts = [
        r#"dim = 2
[grains]
source = "generate"
count = 50
r_min = 0.4e-3
r_max = 0.6e-3
[material.law]
style = "linear"
kn = 1e8
ks = 1e8
[box]
size = [0.02, 0.02]
"#
        .to_owned(),
        r#"dim = 3
[grains]
source = "csv"
path = "g.csv"
[material.law]
style = "hertz_mindlin"
shear_modulus = 2.9e9
poisson = 0.3
[box]
size = [0.02, 0.02, 0.02]
[protocol]
kind = "free_run"
duration = 1e-3
"#
        .to_owned(),
        r#"dim = 2
[grains]
source = "list"
[[grains.list]]
pos = [0.005, 0.005]
r = 1e-3
[material.law]
style = "linear"
kn = 1e8
ks = 1e8
[box]
size = [0.02, 0.02]
[[box.moving]]
wall = "top"
velocity = -0.01
"#
        .to_owned(),
    ];
    texts
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let p = dir.join(format!("v{k}.toml"));
            std::fs::write(&p, t).unwrap();
            (t.clone(), p)
        })
        .collect()
}

fn load(path: &Path, sets: &[String]) -> Result<Scene, String> {
    Scene::load(path, sets).map_err(|e| e.to_string())
}

/// The defaulted keys of a scene (what `psdem check --print` writes, less the name it fills).
fn defaulted(path: &Path) -> BTreeMap<String, Value> {
    let s = load(path, &[]).unwrap();
    let mut out = BTreeMap::new();
    flatten(&Value::try_from(&s.file).unwrap(), "", &mut out);
    out
}

fn same(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Integer(_) | Value::Float(_), Value::Integer(_) | Value::Float(_)) => {
            let f = |v: &Value| v.as_float().or(v.as_integer().map(|i| i as f64)).unwrap();
            f(a) == f(b)
        }
        _ => a == b,
    }
}

fn literal(text: &str) -> Value {
    let mut t: toml::Table = toml::from_str(&format!("v = {text}")).unwrap();
    t.remove("v").unwrap()
}

struct Scratch(PathBuf);
impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn the_scene_table_lists_every_key_with_its_default() {
    let dir = std::env::temp_dir().join(format!("psdem-docs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let _scratch = Scratch(dir.clone());
    let variants = variants(&dir);
    let given: Vec<BTreeMap<String, Value>> = variants
        .iter()
        .map(|(t, _)| {
            let mut m = BTreeMap::new();
            flatten(&toml::from_str(t).unwrap(), "", &mut m);
            m
        })
        .collect();
    let filled: Vec<BTreeMap<String, Value>> = variants.iter().map(|(_, p)| defaulted(p)).collect();
    let rows = scene_rows();
    let mut documented: Vec<&str> = rows.iter().map(|r| r.key.as_str()).collect();
    documented.sort();
    let n = documented.len();
    documented.dedup();
    assert_eq!(n, documented.len(), "a key is listed twice");

    let mut in_code: Vec<String> = filled.iter().flat_map(|m| m.keys().cloned()).collect();
    for r in rows.iter().filter(|r| r.default == "unset") {
        // An unset key is absent from every defaulted scene, and known: setting it works.
        assert!(
            !in_code.contains(&r.key),
            "{} is documented unset but has a default",
            r.key
        );
        let (_, path) = variants
            .iter()
            .find(|(_, p)| inside_value(&r.allowed, p).is_some())
            .unwrap_or(&variants[0]);
        let v = inside_value(&r.allowed, path).unwrap_or_else(|| "\"x\"".into());
        let s = load(path, &[format!("{}={v}", r.key)])
            .unwrap_or_else(|e| panic!("--set {}={v}: {e}", r.key));
        let mut m = BTreeMap::new();
        flatten(&Value::try_from(&s.file).unwrap(), "", &mut m);
        assert!(m.contains_key(&r.key), "--set {}={v} did not set it", r.key);
        in_code.push(r.key.clone());
    }
    in_code.sort();
    in_code.dedup();
    assert_eq!(
        documented, in_code,
        "docs/scenes.md and the scene's keys differ"
    );

    for r in &rows {
        let at = filled
            .iter()
            .zip(&given)
            .find(|(f, _)| f.contains_key(&r.key));
        match r.default.as_str() {
            "unset" => {}
            "required" => {
                let (k, _) = given
                    .iter()
                    .enumerate()
                    .find(|(_, g)| g.contains_key(&r.key))
                    .unwrap_or_else(|| panic!("no variant gives the required {}", r.key));
                let mut v: Value = toml::from_str(&variants[k].0).unwrap();
                remove(&mut v, &r.key);
                let p = dir.join("without.toml");
                std::fs::write(&p, toml::to_string(&v).unwrap()).unwrap();
                let e = load(&p, &[]).expect_err(&format!("{} is required", r.key));
                let leaf = r.key.rsplit(['.', ']']).next().unwrap();
                assert!(e.contains(leaf), "without {}: {e}", r.key);
            }
            d => {
                let text = unquote(d).unwrap_or_else(|| panic!("{}: default {d:?}", r.key));
                let (f, g) = at.unwrap();
                assert!(!g.contains_key(&r.key), "{} is given, not defaulted", r.key);
                assert!(
                    same(&literal(text), &f[&r.key]),
                    "{}: documented {text}, the code's {}",
                    r.key,
                    f[&r.key]
                );
            }
        }
    }
}

/// Remove `a.b[].c` from a tree.
fn remove(v: &mut Value, key: &str) {
    let (head, rest) = match key.split_once('.') {
        Some((h, r)) => (h, Some(r)),
        None => (key, None),
    };
    let (name, into_array) = match head.strip_suffix("[]") {
        Some(n) => (n, true),
        None => (head, false),
    };
    let t = v.as_table_mut().unwrap();
    match rest {
        None => {
            t.remove(name).unwrap();
        }
        Some(rest) => {
            let child = t.get_mut(name).unwrap();
            let child = if into_array {
                &mut child.as_array_mut().unwrap()[0]
            } else {
                child
            };
            remove(child, rest);
        }
    }
}

/// A numeric range of the "allowed" column: (low, low closed, high, high closed).
fn range(allowed: &str) -> Option<(f64, bool, f64, bool)> {
    let num = |s: &str| s.trim().replace(',', "").parse::<f64>().ok();
    if let Some(x) = allowed.strip_prefix("> ") {
        return Some((num(x)?, false, f64::INFINITY, true));
    }
    if let Some(x) = allowed.strip_prefix("≥ ") {
        return Some((num(x)?, true, f64::INFINITY, true));
    }
    if let Some(x) = allowed.strip_prefix("≤ ") {
        return Some((f64::NEG_INFINITY, true, num(x)?, true));
    }
    let lo_closed = allowed.starts_with('[');
    if !(lo_closed || allowed.starts_with('(')) {
        return None;
    }
    let hi_closed = allowed.ends_with(']');
    if !(hi_closed || allowed.ends_with(')')) {
        return None;
    }
    let (a, b) = allowed[1..allowed.len() - 1].split_once(',')?;
    Some((num(a)?, lo_closed, num(b)?, hi_closed))
}

/// A value inside the range of `allowed`, as `--set` text (for a key of `path`'s variant).
fn inside_value(allowed: &str, _path: &Path) -> Option<String> {
    let (lo, _, hi, _) = range(allowed)?;
    let v = if hi.is_finite() && lo.is_finite() {
        (lo + hi) / 2.0
    } else if lo.is_finite() {
        lo + 1.0
    } else {
        hi
    };
    Some(format!("{v:e}"))
}

#[test]
fn every_documented_range_is_what_validation_enforces() {
    let dir = std::env::temp_dir().join(format!("psdem-docs-range-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let _scratch = Scratch(dir.clone());
    let variants = variants(&dir);
    let filled: Vec<BTreeMap<String, Value>> = variants.iter().map(|(_, p)| defaulted(p)).collect();
    let mut checked = 0;
    for r in scene_rows() {
        let Some((lo, lo_closed, hi, hi_closed)) = range(&r.allowed) else {
            continue;
        };
        if r.key.contains("[]") || r.key == "grains.count" && !hi.is_finite() {
            continue;
        }
        // The variant holding the key, or (an unset key) the first.
        let k = filled
            .iter()
            .position(|f| f.contains_key(&r.key))
            .unwrap_or(0);
        let integer = filled[k].get(&r.key).is_some_and(Value::is_integer);
        let text = |x: f64| {
            if integer {
                format!("{}", x as i64)
            } else {
                format!("{x:e}")
            }
        };
        let leaf = r.key.rsplit('.').next().unwrap();
        let refused = |x: f64| {
            let set = format!("{}={}", r.key, text(x));
            let e = load(&variants[k].1, std::slice::from_ref(&set))
                .err()
                .unwrap_or_else(|| panic!("--set {set} is outside {} but accepted", r.allowed));
            assert!(
                e.contains(leaf),
                "--set {set}: the error does not name the key: {e}"
            );
        };
        let accepted = |x: f64| {
            let set = format!("{}={}", r.key, text(x));
            load(&variants[k].1, std::slice::from_ref(&set))
                .unwrap_or_else(|e| panic!("--set {set} is inside {} but refused: {e}", r.allowed));
        };
        let step = |x: f64| {
            if integer {
                1.0
            } else {
                (x.abs() * 1e-6).max(1e-15)
            }
        };
        if hi.is_finite() && r.key != "grains.count" {
            if hi_closed {
                accepted(hi);
                refused(hi + step(hi));
            } else {
                refused(hi);
            }
        }
        if r.key == "grains.count" {
            refused(hi + 1.0);
        }
        // A lower bound of zero on an unsigned integer is the type's own.
        if lo.is_finite() && !(integer && lo == 0.0) {
            if lo_closed {
                accepted(lo);
                refused(lo - step(lo));
            } else {
                refused(lo);
            }
        }
        checked += 1;
    }
    assert!(checked > 35, "only {checked} ranges checked");
}

#[test]
fn the_metrics_table_lists_the_csv_columns_in_order() {
    let outputs = doc("docs/outputs.md");
    let section = outputs
        .split("## Metrics columns")
        .nth(1)
        .expect("docs/outputs.md has a Metrics columns section");
    let section = section.split("\n#").next().unwrap();
    let documented: Vec<String> = rows(section)
        .into_iter()
        .map(|c| unquote(&c[0]).unwrap().to_owned())
        .collect();
    let mut w = csv::Writer::from_writer(vec![]);
    w.serialize(StageMetrics::default()).unwrap();
    let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
    let fields: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    assert_eq!(
        documented, fields,
        "the metrics table of docs/outputs.md and StageMetrics differ"
    );
    assert_eq!(StageMetrics::HEADER.split(',').collect::<Vec<_>>(), fields);
}
