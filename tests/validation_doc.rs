//! VALIDATION.md's numbers against the runs' records in `docs/results/`.
//!
//! Each case of VALIDATION names its record (`docs/results/CASE.json`): the run's command and
//! the headline values of its `summary.json` (under `summary`, the same keys and nesting), of
//! the last row of its `metrics.csv` (under `metrics_final`) or of a study's `converge.csv`
//! (under `converge_csv`, one object per row). Two table shapes are checked against it:
//! - a table with a `record field` column: the `psdem` cell of each row with a field is the
//!   record's value at that path (`summary.shear_band.angle_deg`);
//! - a table whose first header cell names a part of the record in backticks (`converge_csv`)
//!   and whose other header cells are backticked columns: each row whose first cell is a
//!   backticked row key holds that row's values.
//!
//! A number agrees when it is the record's value rounded to the digits shown; `none` or `—`
//! stands for `null`, `yes`/`no` for a boolean. Every value of a record must be shown by some
//! row, and every key must be a real field of `summary.json`, `metrics.csv` or `converge.csv`.
//!
//! With `PSDEM_RUNS=DIR` the tables are also checked against the runs themselves:
//! `DIR/CASE.summary.json` and `DIR/CASE.metrics.csv` where present (a case rerun with
//! `--out DIR/CASE.rrd`), so a rerun shows at once which numbers of the document moved.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use psdem::report::{StageMetrics, Summary};
use serde_json::Value;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// Every record of `docs/results/`, by case name (the file's stem).
fn records() -> BTreeMap<String, Value> {
    let dir = root().join("docs/results");
    let mut out = BTreeMap::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            let stem = path.file_stem().unwrap().to_str().unwrap().to_owned();
            let text = std::fs::read_to_string(&path).unwrap();
            let v: Value =
                serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            out.insert(stem, v);
        }
    }
    out
}

/// The cells of a table line (`\|` inside a cell is an escaped bar).
fn cells(line: &str) -> Vec<String> {
    let l = line.trim().replace("\\|", "\u{1}");
    l.trim_matches('|')
        .split('|')
        .map(|c| c.trim().replace('\u{1}', "|"))
        .collect()
}

fn unquote(cell: &str) -> Option<&str> {
    cell.strip_prefix('`')?.strip_suffix('`')
}

/// The first backticked word of a cell.
fn backticked(cell: &str) -> Option<&str> {
    let (_, rest) = cell.split_once('`')?;
    Some(rest.split_once('`')?.0)
}

/// A table of the document, with the record named in its section (if any).
struct Table {
    record: Option<String>,
    line: usize,
    header: Vec<String>,
    rows: Vec<(usize, Vec<String>)>,
}

/// The record a line names, as `docs/results/CASE.json`.
fn named_record(line: &str) -> Option<String> {
    let (_, rest) = line.split_once("docs/results/")?;
    let (stem, _) = rest.split_once(".json")?;
    Some(stem.to_owned())
}

/// Every table, each with the record named since the last heading.
fn tables(md: &str) -> Vec<Table> {
    let mut out = Vec::new();
    let mut record = None;
    let lines: Vec<&str> = md.lines().collect();
    let mut i = 0;
    while i < lines.len() {
        let l = lines[i];
        if l.starts_with('#') {
            record = None;
        } else if l.starts_with('|') {
            let start = i;
            let header = cells(l);
            let mut rows = Vec::new();
            i += 2; // the header and its separator
            while i < lines.len() && lines[i].starts_with('|') {
                rows.push((i + 1, cells(lines[i])));
                i += 1;
            }
            out.push(Table {
                record: record.clone(),
                line: start + 1,
                header,
                rows,
            });
            continue;
        } else if let Some(r) = named_record(l) {
            record = Some(r);
        }
        i += 1;
    }
    out
}

/// A number as shown in a cell: its value and half a unit of its last digit.
fn shown_number(cell: &str) -> Option<(f64, f64)> {
    let text = cell.replace(['*', '`'], "").replace('−', "-");
    let b = text.as_bytes();
    let start = (0..b.len()).find(|&k| {
        b[k].is_ascii_digit() && (k == 0 || !(b[k - 1].is_ascii_alphabetic() || b[k - 1] == b'_'))
    })?;
    let negative = start > 0 && b[start - 1] == b'-';
    let mut k = start;
    let mut digits = String::new();
    let mut decimals: Option<i32> = None;
    while k < b.len() {
        let c = b[k];
        if c.is_ascii_digit() {
            digits.push(c as char);
            if let Some(d) = decimals.as_mut() {
                *d += 1;
            }
        } else if c == b'.' && decimals.is_none() && b.get(k + 1).is_some_and(u8::is_ascii_digit) {
            digits.push('.');
            decimals = Some(0);
        } else if c == b','
            && decimals.is_none()
            && b.len() >= k + 4
            && b[k + 1..k + 4].iter().all(u8::is_ascii_digit)
            && !b.get(k + 4).is_some_and(u8::is_ascii_digit)
        {
            // A thousands separator.
        } else {
            break;
        }
        k += 1;
    }
    let mut exponent = 0i32;
    if k < b.len() && b[k] == b'e' {
        let mut j = k + 1;
        let sign = if j < b.len() && (b[j] == b'-' || b[j] == b'+') {
            j += 1;
            if b[j - 1] == b'-' { -1 } else { 1 }
        } else {
            1
        };
        let from = j;
        while j < b.len() && b[j].is_ascii_digit() {
            j += 1;
        }
        if j > from {
            exponent = sign * text[from..j].parse::<i32>().ok()?;
        }
    }
    let mantissa: f64 = digits.parse().ok()?;
    let scale = 10f64.powi(exponent);
    let value = if negative { -mantissa } else { mantissa } * scale;
    let half = 0.5 * 10f64.powi(exponent - decimals.unwrap_or(0));
    Some((value, half))
}

/// Why a cell does not show a value, or `None` when it does.
fn disagreement(cell: &str, v: &Value) -> Option<String> {
    let plain = cell.replace(['*', '`'], "");
    let plain = plain.trim();
    let lower = plain.to_lowercase();
    let word = |w: &str| {
        lower.starts_with(w)
            && !lower[w.len()..]
                .chars()
                .next()
                .is_some_and(char::is_alphabetic)
    };
    match v {
        Value::Null => (!(word("none") || plain.starts_with('—')))
            .then(|| format!("{cell:?} should say none (the value is null)")),
        Value::Bool(b) => (!word(if *b { "yes" } else { "no" }))
            .then(|| format!("{cell:?} should say {}", if *b { "yes" } else { "no" })),
        Value::String(s) => (!plain.contains(s.as_str())).then(|| format!("{cell:?} lacks {s:?}")),
        Value::Number(n) => {
            let x = n.as_f64().unwrap();
            match shown_number(plain) {
                None => Some(format!("{cell:?} shows no number (the value is {x})")),
                Some((shown, half)) => ((x - shown).abs() > half * (1.0 + 1e-9) + 1e-300)
                    .then(|| format!("{cell:?} shows {shown}, the value is {x}")),
            }
        }
        _ => Some(format!("{cell:?}: the value is a table, not a number")),
    }
}

fn lookup<'a>(v: &'a Value, path: &[&str]) -> Option<&'a Value> {
    path.iter().try_fold(v, |v, k| v.get(k))
}

/// One checked cell: its line, the record it names, the path of its value there, its text.
type Claim = (usize, String, Vec<String>, String);

/// What the tables claim.
fn claims(md: &str) -> Result<Vec<Claim>, String> {
    let mut out = Vec::new();
    for t in tables(md) {
        let field_col = t
            .header
            .iter()
            .position(|h| h.eq_ignore_ascii_case("record field"));
        let part = backticked(&t.header[0]).map(str::to_owned);
        let columns: Vec<(usize, &str)> = t
            .header
            .iter()
            .enumerate()
            .skip(1)
            .filter_map(|(k, h)| unquote(h).map(|c| (k, c)))
            .collect();
        let checked = field_col.is_some() || (part.is_some() && !columns.is_empty());
        if !checked {
            continue;
        }
        let record = t.record.clone().ok_or_else(|| {
            format!(
                "VALIDATION.md:{}: a checked table with no record named in its section",
                t.line
            )
        })?;
        if let Some(fc) = field_col {
            let vc = t
                .header
                .iter()
                .position(|h| h == "psdem")
                .ok_or_else(|| format!("VALIDATION.md:{}: no psdem column", t.line))?;
            for (line, row) in &t.rows {
                let Some(field) = row.get(fc).and_then(|c| unquote(c)) else {
                    continue;
                };
                let path = field.split('.').map(str::to_owned).collect();
                out.push((*line, record.clone(), path, row[vc].clone()));
            }
        } else {
            let part = part.unwrap();
            for (line, row) in &t.rows {
                let Some(key) = unquote(&row[0]) else {
                    continue;
                };
                for &(k, col) in &columns {
                    let cell = row.get(k).cloned().unwrap_or_default();
                    if cell.is_empty() {
                        continue;
                    }
                    let path = vec![part.clone(), key.to_owned(), col.to_owned()];
                    out.push((*line, record.clone(), path, cell));
                }
            }
        }
    }
    Ok(out)
}

/// Every disagreement between the document and the records.
fn check(md: &str, records: &BTreeMap<String, Value>) -> Vec<String> {
    let claims = match claims(md) {
        Ok(c) => c,
        Err(e) => return vec![e],
    };
    let mut errors = Vec::new();
    for (line, record, path, cell) in &claims {
        let Some(rec) = records.get(record) else {
            errors.push(format!(
                "VALIDATION.md:{line}: no docs/results/{record}.json"
            ));
            continue;
        };
        let keys: Vec<&str> = path.iter().map(String::as_str).collect();
        match lookup(rec, &keys) {
            None => errors.push(format!(
                "VALIDATION.md:{line}: {record}.json has no {}",
                path.join(".")
            )),
            Some(v) => {
                if let Some(e) = disagreement(cell, v) {
                    errors.push(format!("VALIDATION.md:{line}: {}: {e}", path.join(".")));
                }
            }
        }
    }
    errors
}

/// Every leaf of a JSON tree, as its path.
fn leaves(v: &Value, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    match v {
        Value::Object(m) => {
            for (k, v) in m {
                prefix.push(k.clone());
                leaves(v, prefix, out);
                prefix.pop();
            }
        }
        _ => out.push(prefix.clone()),
    }
}

/// The parts of a record that hold a run's values.
const PARTS: [&str; 3] = ["summary", "metrics_final", "converge_csv"];

#[test]
fn every_number_of_validation_is_its_records() {
    let md = read("VALIDATION.md");
    let records = records();
    let errors = check(&md, &records);
    assert!(errors.is_empty(), "{}", errors.join("\n"));
    let n = claims(&md).unwrap().len();
    assert!(n > 100, "only {n} numbers checked");
}

#[test]
fn a_changed_number_or_record_fails_the_check() {
    let md = read("VALIDATION.md");
    let records = records();
    let claims = claims(&md).unwrap();
    // Change the first checked cell that shows a number (and is the only such text on its
    // line, so that the change lands in it).
    let lines: Vec<&str> = md.lines().collect();
    let (line, _, _, cell) = claims
        .iter()
        .find(|(l, _, _, c)| {
            shown_number(c).is_some() && lines[l - 1].matches(c.as_str()).count() == 1
        })
        .unwrap();
    let changed_line = lines[line - 1].replacen(cell.as_str(), "9876", 1);
    assert_ne!(changed_line, lines[line - 1]);
    let mut changed: Vec<String> = lines.iter().map(|l| (*l).to_owned()).collect();
    changed[line - 1] = changed_line;
    assert!(
        !check(&changed.join("\n"), &records).is_empty(),
        "a changed cell on line {line} passed"
    );
    // Change a record's value instead.
    let mut moved = records.clone();
    let rec = moved.get_mut("paper-2d-confined").unwrap();
    rec["summary"]["porosity_final"] = Value::from(0.2);
    assert!(!check(&md, &moved).is_empty(), "a changed record passed");
    // Rounding, thousands, exponents, null and booleans.
    assert!(disagreement("0.1699", &Value::from(0.16994)).is_none());
    assert!(disagreement("0.1699", &Value::from(0.1701)).is_some());
    assert!(disagreement("1,284,270", &Value::from(1_284_270)).is_none());
    assert!(disagreement("1,284,271", &Value::from(1_284_270)).is_some());
    assert!(disagreement("2.13e10", &Value::from(2.134e10)).is_none());
    assert!(disagreement("2.13e10", &Value::from(2.14e10)).is_some());
    assert!(disagreement("none at the end", &Value::Null).is_none());
    assert!(disagreement("0.5", &Value::Null).is_some());
    assert!(disagreement("no (K0 2.6 ×)", &Value::Bool(false)).is_none());
    assert!(disagreement("none", &Value::Bool(false)).is_some());
}

#[test]
fn every_record_is_shown_whole_and_holds_real_fields() {
    let md = read("VALIDATION.md");
    let records = records();
    assert!(records.len() >= 8, "only {} records", records.len());
    let claims = claims(&md).unwrap();

    let mut summary_keys = Vec::new();
    let summary = serde_json::to_value(Summary::default()).unwrap();
    leaves(&summary, &mut Vec::new(), &mut summary_keys);
    let mut w = csv::Writer::from_writer(vec![]);
    w.serialize(StageMetrics::default()).unwrap();
    let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
    let metrics: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let converge: Vec<&str> = psdem::converge::CSV_HEADER.split(',').collect();

    for (name, rec) in &records {
        assert!(
            md.contains(&format!("docs/results/{name}.json")),
            "VALIDATION.md does not name docs/results/{name}.json"
        );
        let command = rec["command"].as_str().unwrap_or_default();
        assert!(command.starts_with("psdem "), "{name}: command {command:?}");
        assert!(rec["note"].is_string(), "{name}: no note");
        assert_eq!(rec["case"].as_str(), Some(name.as_str()), "{name}: case");
        assert!(
            PARTS.iter().any(|p| rec.get(p).is_some()),
            "{name} holds no values"
        );
        let mut all = Vec::new();
        leaves(rec, &mut Vec::new(), &mut all);
        for path in all.iter().filter(|p| PARTS.contains(&p[0].as_str())) {
            let key = path[1..].join(".");
            match path[0].as_str() {
                "summary" => assert!(
                    summary_keys.iter().any(|k| k.join(".") == key),
                    "{name}: summary.{key} is not a field of summary.json"
                ),
                "metrics_final" => assert!(
                    metrics.contains(&key.as_str()),
                    "{name}: metrics_final.{key} is not a column of metrics.csv"
                ),
                _ => {
                    assert_eq!(path.len(), 3, "{name}: {}", path.join("."));
                    assert!(
                        converge.contains(&path[2].as_str()),
                        "{name}: {} is not a column of converge.csv",
                        path[2]
                    );
                }
            }
            assert!(
                claims.iter().any(|(_, r, p, _)| r == name && p == path),
                "{name}: {} is in the record but no table of VALIDATION.md shows it",
                path.join(".")
            );
        }
    }
}

/// The last row of a metrics file, by column.
fn last_metrics_row(path: &Path) -> BTreeMap<String, f64> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(str::to_owned).collect();
    let last = r.records().map(Result::unwrap).last().unwrap();
    header
        .into_iter()
        .zip(last.iter())
        .filter_map(|(h, v)| v.parse().ok().map(|v| (h, v)))
        .collect()
}

#[test]
fn the_runs_in_psdem_runs_agree_with_validation() {
    let Some(dir) = std::env::var_os("PSDEM_RUNS") else {
        eprintln!("PSDEM_RUNS not set: VALIDATION is checked against its records only");
        return;
    };
    let dir = PathBuf::from(dir);
    let md = read("VALIDATION.md");
    let mut runs = BTreeMap::new();
    for name in records().keys() {
        let summary = dir.join(format!("{name}.summary.json"));
        let metrics = dir.join(format!("{name}.metrics.csv"));
        if !summary.exists() {
            continue;
        }
        let mut run = serde_json::json!({
            "summary": serde_json::from_str::<Value>(&std::fs::read_to_string(&summary).unwrap())
                .unwrap(),
        });
        if metrics.exists() {
            run["metrics_final"] = serde_json::to_value(last_metrics_row(&metrics)).unwrap();
        }
        runs.insert(name.clone(), run);
    }
    assert!(
        !runs.is_empty(),
        "no CASE.summary.json in {}",
        dir.display()
    );
    let claims = claims(&md).unwrap();
    let mut errors = Vec::new();
    for (line, record, path, cell) in &claims {
        let Some(run) = runs.get(record) else {
            continue;
        };
        let keys: Vec<&str> = path.iter().map(String::as_str).collect();
        if let Some(v) = lookup(run, &keys)
            && let Some(e) = disagreement(cell, v)
        {
            errors.push(format!(
                "VALIDATION.md:{line}: the run's {}: {e}",
                path.join(".")
            ));
        }
    }
    assert!(errors.is_empty(), "{}", errors.join("\n"));
}
