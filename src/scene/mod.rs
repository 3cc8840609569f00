//! Scene files: parse (TOML → [`SceneFile`]), override (`--set key=value`), then validate into
//! a [`Scene`] that the rest of psdem can trust.
//!
//! Every failure is a [`SceneError`] naming the file, the key and what is allowed.

pub mod build;
mod file;
mod generate;
mod presets;
mod validate;

pub use build::build_world;
pub use build::default_fraction;
pub use file::*;
pub use generate::{COINCIDENT, GrainInit, Rng, coincident, read_csv};
pub use presets::{BUILT_IN, PRESETS, Preset, SceneArg, open_scene, preset_names};

use std::path::{Path, PathBuf};

use crate::math::Dimension;

/// What was wrong with a scene, and where.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {key}: {message}")]
pub struct SceneError {
    /// The scene file (or `--set`).
    pub file: String,
    /// The offending key, dotted (`dissolution.beta`), or `-` for the whole file.
    pub key: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

/// A parsed and validated scene.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The scene's name (outputs go to `recordings/<name>.*`).
    pub name: String,
    /// Where it came from (for messages).
    pub origin: String,
    /// Folder that relative paths in the scene are resolved against.
    pub base_dir: PathBuf,
    /// The validated contents.
    pub file: SceneFile,
}

impl Scene {
    /// Read, override and validate a scene file.
    pub fn load(path: &Path, sets: &[String]) -> Result<Scene, SceneError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| SceneError {
            file: origin.clone(),
            key: "-".into(),
            message: format!("cannot read the scene file: {e}"),
        })?;
        let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("scene")
            .to_owned();
        Self::from_str(&text, &origin, base_dir, &stem, sets)
    }

    /// Parse, override and validate scene text.
    pub fn from_str(
        text: &str,
        origin: &str,
        base_dir: PathBuf,
        default_name: &str,
        sets: &[String],
    ) -> Result<Scene, SceneError> {
        let err = |key: &str, message: String| SceneError {
            file: origin.to_owned(),
            key: key.to_owned(),
            message,
        };
        // Parse straight from the text first: its errors carry line and column.
        let mut file: SceneFile = toml::from_str(text).map_err(|e| {
            err(
                "-",
                format!("not a valid scene: {}", e.to_string().trim_end()),
            )
        })?;
        if !sets.is_empty() {
            let mut value: toml::Value =
                toml::from_str(text).map_err(|e| err("-", e.to_string()))?;
            for s in sets {
                apply_set(&mut value, s).map_err(|m| err(&format!("--set {s}"), m))?;
            }
            // A [protocol] table made by --set takes the default kind, the paper's protocol.
            if let Some(p) = value
                .get_mut("protocol")
                .and_then(toml::Value::as_table_mut)
            {
                p.entry("kind")
                    .or_insert_with(|| toml::Value::String("paper".into()));
            }
            file = value.try_into().map_err(|e: toml::de::Error| {
                // Name the override the message is about when one matches.
                let msg = e.message().trim_end().to_owned();
                let key = sets
                    .iter()
                    .filter_map(|s| s.split_once('=').map(|(k, _)| k.trim()))
                    .find(|k| k.rsplit('.').next().is_some_and(|leaf| msg.contains(leaf)))
                    .or_else(|| {
                        // A type error quotes the value instead ("invalid type: string …").
                        sets.iter()
                            .filter_map(|s| s.split_once('='))
                            .find(|(_, v)| {
                                let v = v.trim().trim_matches('"');
                                !v.is_empty() && msg.contains(&format!("\"{v}\""))
                            })
                            .map(|(k, _)| k.trim())
                    })
                    .map_or_else(|| "--set".to_owned(), |k| k.to_owned());
                err(
                    &key,
                    format!("{msg} (after applying --set {})", sets.join(", --set ")),
                )
            })?;
        }
        let name = file.name.clone().unwrap_or_else(|| default_name.to_owned());
        let scene = Scene {
            name,
            origin: origin.to_owned(),
            base_dir,
            file,
        };
        scene.validate()?;
        Ok(scene)
    }

    /// The scene's dimension ([`Scene::validate`] admits only 2 and 3).
    pub fn dimension(&self) -> Dimension {
        Dimension::from_number(self.file.dim).unwrap_or(Dimension::Three)
    }

    /// Resolve a path written in the scene relative to the scene's folder.
    pub fn resolve(&self, p: &str) -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }

    /// The paper protocol's parameters, if the scene runs it.
    pub fn paper(&self) -> Option<&PaperProtocol> {
        match &self.file.protocol {
            ProtocolSpec::Paper(p) => Some(p),
            ProtocolSpec::FreeRun { .. } => None,
        }
    }
}

/// The most grains a scene may hold (any source).
pub const MAX_GRAINS: usize = 10_000_000;

/// The most cells of a strain grid (4096², `record.strain_cells`' largest value on a square
/// box).
pub const MAX_STRAIN_CELLS: usize = 4096 * 4096;

/// Wall indices (2 per axis: lower then upper, axis by axis) that a name refers to.
pub fn wall_indices(name: &str, dim: usize) -> Option<Vec<usize>> {
    let v = dim - 1;
    let one = |axis: usize, upper: bool| Some(vec![2 * axis + upper as usize]);
    match (name, dim) {
        ("left", _) => one(0, false),
        ("right", _) => one(0, true),
        ("bottom", _) => one(v, false),
        ("top", _) => one(v, true),
        ("front", 3) => one(1, false),
        ("back", 3) => one(1, true),
        ("x", _) => Some(vec![0, 1]),
        ("y", _) => Some(vec![2, 3]),
        ("z", 3) => Some(vec![4, 5]),
        ("all", _) => Some((0..2 * dim).collect()),
        _ => None,
    }
}

fn wall_names(dim: usize) -> &'static str {
    if dim == 2 {
        "left, right, bottom, top, x, y or all"
    } else {
        "left, right, front, back, bottom, top, x, y, z or all"
    }
}

/// Apply one `key=value` override to a TOML tree. The value is read as TOML (numbers,
/// booleans, arrays, inline tables) and otherwise taken as a string.
pub fn apply_set(root: &mut toml::Value, set: &str) -> Result<(), String> {
    let (key, raw) = set
        .split_once('=')
        .ok_or_else(|| "expected key=value, e.g. --set dissolution.beta=2".to_owned())?;
    let key = key.trim();
    if key.is_empty() {
        return Err("the key is empty".into());
    }
    let value = match toml::from_str::<toml::Table>(&format!("v = {}", raw.trim())) {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or(toml::Value::String(raw.trim().to_owned())),
        Err(_) => toml::Value::String(raw.trim().to_owned()),
    };
    let parts: Vec<&str> = key.split('.').collect();
    let mut node = root;
    for (n, part) in parts.iter().enumerate() {
        let table = node.as_table_mut().ok_or_else(|| {
            format!(
                "`{}` is not a table, so it has no key `{part}`",
                parts[..n].join(".")
            )
        })?;
        if n + 1 == parts.len() {
            table.insert((*part).to_owned(), value);
            return Ok(());
        }
        node = table
            .entry((*part).to_owned())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIN: &str = r#"
dim = 2
[grains]
source = "generate"
count = 50
r_min = 0.4e-3
r_max = 0.6e-3
[material]
law = { style = "linear", kn = 1e8, ks = 1e8 }
[box]
size = [0.02, 0.02]
"#;

    fn load(text: &str, sets: &[&str]) -> Result<Scene, SceneError> {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Scene::from_str(text, "t.toml", PathBuf::new(), "t", &sets)
    }

    #[test]
    fn a_minimal_scene_takes_the_paper_defaults() {
        let s = load(MIN, &[]).expect("valid");
        let p = s.paper().expect("paper protocol by default");
        assert_eq!(p.stress, 1e5);
        assert_eq!(s.file.material.friction, 0.5);
        assert_eq!(s.file.dissolution.beta, 1.0);
    }

    #[test]
    fn set_overrides_values_and_rejects_unknown_keys() {
        let s = load(MIN, &["dissolution.beta=2", "protocol.hr=0.8"]).expect("valid");
        assert_eq!(s.file.dissolution.beta, 2.0);
        assert_eq!(s.paper().map(|p| p.hr), Some(0.8));
        let e = load(MIN, &["dissolution.betta=2"]).expect_err("unknown key");
        assert!(e.to_string().contains("betta"), "{e}");
    }

    #[test]
    fn bad_values_name_their_key() {
        for (set, key) in [
            ("dissolution.alpha=-1", "dissolution.alpha"),
            ("dissolution.beta=3", "dissolution.beta"),
            ("protocol.hr=1.5", "protocol.hr"),
            ("grains.r_min=1e-3", "grains.r_max"),
            ("grains.count=100000", "grains.count"),
            ("grains.count=0", "grains.count"),
            ("dim=4", "dim"),
            ("box.open=[\"roof\"]", "box.open"),
        ] {
            let e = load(MIN, &[set]).expect_err(set);
            assert_eq!(e.key, key, "{set}: {e}");
        }
        let e = load("dim = 2\n[grains\n", &[]).expect_err("not toml");
        assert!(e.to_string().contains("not a valid scene"), "{e}");
        let e = load(&format!("{MIN}\nbogus = 1\n"), &[]).expect_err("unknown key");
        assert!(e.to_string().contains("bogus"), "{e}");
        // A type error quotes the value, not the key: the key comes from the value.
        let e = load(MIN, &["protocol.hr=yes"]).expect_err("wrong type");
        assert_eq!(e.key, "protocol.hr", "{e}");
        // Coincident grains of a list name the later one and the earlier one.
        let list = MIN.replace(
            "source = \"generate\"\ncount = 50\nr_min = 0.4e-3\nr_max = 0.6e-3",
            "source = \"list\"\nlist = [{ pos = [0.01, 0.01], r = 1e-3 }, { pos = [0.004, 0.01], r = 1e-3 }, { pos = [0.01, 0.01], r = 1e-3 }]",
        );
        let e = load(&list, &[]).expect_err("coincident");
        assert_eq!(e.key, "grains.list[2].pos", "{e}");
        assert!(e.message.contains("grains.list[0]"), "{e}");
        let e = load(MIN, &["dissolution.beta=\"two\""]).expect_err("wrong type");
        assert!(
            e.to_string().contains("beta") || e.to_string().contains("float"),
            "{e}"
        );
    }

    #[test]
    fn a_scene_that_cannot_run_names_its_key() {
        let list = |grains: &str| {
            MIN.replace(
                "source = \"generate\"\ncount = 50\nr_min = 0.4e-3\nr_max = 0.6e-3",
                &format!("source = \"list\"\nlist = [{grains}]"),
            )
        };
        let e = load(&list(""), &[]).expect_err("no grains");
        assert_eq!(e.key, "grains.list", "{e}");
        assert!(e.message.contains("no grains"), "{e}");
        let outside = "{ pos = [0.03, 0.01], r = 1e-3 }, { pos = [0.01, -0.01], r = 1e-3 }";
        let e = load(&list(outside), &[]).expect_err("none inside");
        assert_eq!(e.key, "grains.list", "{e}");
        assert!(e.message.contains("none of its 2 grain(s)"), "{e}");
        // One grain inside is enough; so is a grain above an open top.
        load(
            &list(&format!("{outside}, {{ pos = [0.01, 0.01], r = 1e-3 }}")),
            &[],
        )
        .expect("one grain inside");
        load(
            &list("{ pos = [0.01, 0.03], r = 1e-3 }"),
            &["box.open=[\"top\"]"],
        )
        .expect("above an open top");
        let e = load(&list("{ pos = [0.01, 0.03], r = 1e-3 }"), &[]).expect_err("above the lid");
        assert_eq!(e.key, "grains.list", "{e}");
    }
}
