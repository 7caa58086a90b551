//! `vkem batch`: many reconstructions in one process. Here: the scan list
//! (a manifest or a list of inputs), the shards, the check that an output
//! is complete, and the summary; the caches in [`cache`]; the job itself in
//! [`crate::job::batch`], which runs each scan through the same
//! `Reconstructor` as `vkem reconstruct`.

pub mod cache;

use anyhow::{anyhow, bail, ensure, Context as _, Result};
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};

/// One reconstruction of a batch.
#[derive(Clone, Debug, PartialEq)]
pub struct Scan {
    /// Position in the manifest (or the input list), from 0: what the
    /// shards split.
    pub index: usize,
    pub input: PathBuf,
    pub output: PathBuf,
    /// `vkem reconstruct`'s options for it, as command-line words.
    pub flags: Vec<String>,
}

impl Scan {
    /// What the output's sidecar records, and a resumed batch compares:
    /// the input and the options (not the output, which is where it is).
    pub fn request(&self) -> Value {
        json!({"input": self.input.display().to_string(), "options": self.flags})
    }
}

/// Options a scan may not set: the batch gives them (each scan's log is
/// OUTPUT.log.csv).
const BATCH_OWNED: [&str; 7] = [
    "output",
    "o",
    "projections",
    "device",
    "validate",
    "log",
    "overwrite",
];

/// Refuses command-line words that set what the batch owns.
pub fn check_flags(flags: &[String]) -> Result<()> {
    for f in flags {
        let name = f.trim_start_matches('-').split('=').next().unwrap_or("");
        ensure!(
            !(f.starts_with('-') && BATCH_OWNED.contains(&name)),
            "option {f:?} is set by the batch (outputs come from \"output\" or --out-dir, \
             logs are OUTPUT.log.csv, the device is vkem batch --device, replacing outputs \
             vkem batch --overwrite)"
        );
    }
    Ok(())
}

/// `vkem reconstruct`'s command-line words for a manifest's options
/// object: `"iterations": 20` is `--iterations 20`, `"no-skip-zero":
/// true` is `--no-skip-zero` (false leaves it out), a list is its
/// comma-separated values; underscores may stand for dashes. `what`
/// names the object in errors.
pub fn option_flags(options: &Map<String, Value>, what: &str) -> Result<Vec<String>> {
    let mut flags = Vec::new();
    for (key, value) in options {
        let name = key.replace('_', "-");
        ensure!(
            !BATCH_OWNED.contains(&name.as_str()),
            "{what}: option {key:?} is set by the batch (outputs come from \"output\" or \
             --out-dir, logs are OUTPUT.log.csv, the device is vkem batch --device)"
        );
        let word = |v: &Value| -> Result<String> {
            match v {
                Value::String(s) => Ok(s.clone()),
                Value::Number(n) => Ok(n.to_string()),
                other => bail!("{what}: option {key:?}: {other} is not a string or a number"),
            }
        };
        match value {
            Value::Bool(true) => flags.push(format!("--{name}")),
            Value::Bool(false) => {}
            Value::Array(items) => {
                let words: Vec<String> = items.iter().map(word).collect::<Result<_>>()?;
                flags.push(format!("--{name}"));
                flags.push(words.join(","));
            }
            v => {
                flags.push(format!("--{name}"));
                flags.push(word(v)?);
            }
        }
    }
    Ok(flags)
}

/// The scans of a manifest (JSON):
///
/// ```json
/// { "options": { "lattice": "bcc", "iterations": 20 },
///   "scans": [ { "input": "scan01", "output": "out/scan01",
///                "options": { "iterations": 30 } } ] }
/// ```
///
/// or, instead of `"scans"`, `"inputs"`: a list of inputs or file-name
/// patterns (`*` and `?` in the last component, e.g. `"data/*.json"`)
/// with `"out_dir"`, where each output is named after its input. A scan's
/// options follow the shared ones (a later flag overrides an earlier one).
/// Relative paths are relative to the manifest's folder.
pub fn read_manifest(path: &Path) -> Result<Vec<Scan>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the manifest {}", path.display()))?;
    let root: Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not valid JSON", path.display()))?;
    let base = path.parent().unwrap_or(Path::new(""));
    let name = path.display().to_string();
    let root = root
        .as_object()
        .ok_or_else(|| anyhow!("{name}: the manifest must be a JSON object"))?;
    for key in root.keys() {
        ensure!(
            ["options", "scans", "inputs", "out_dir"].contains(&key.as_str()),
            "{name}: unknown field {key:?} (expected options, scans, or inputs with out_dir)"
        );
    }
    let shared = match root.get("options") {
        Some(Value::Object(o)) => option_flags(o, &format!("{name}: \"options\""))?,
        Some(other) => bail!("{name}: \"options\" must be an object, not {other}"),
        None => Vec::new(),
    };
    let resolve = |p: &str| -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            base.join(p)
        }
    };
    let mut scans = Vec::new();
    match (root.get("scans"), root.get("inputs")) {
        (Some(Value::Array(list)), None) => {
            for (i, item) in list.iter().enumerate() {
                let what = format!("{name}: scan {i}");
                let o = item
                    .as_object()
                    .ok_or_else(|| anyhow!("{what}: must be an object"))?;
                for key in o.keys() {
                    ensure!(
                        ["input", "output", "options"].contains(&key.as_str()),
                        "{what}: unknown field {key:?} (expected input, output, options)"
                    );
                }
                let field = |k: &str| -> Result<&str> {
                    o.get(k)
                        .and_then(Value::as_str)
                        .ok_or_else(|| anyhow!("{what}: field {k:?} must be a path (a string)"))
                };
                let mut flags = shared.clone();
                match o.get("options") {
                    Some(Value::Object(own)) => flags.extend(option_flags(own, &what)?),
                    Some(other) => bail!("{what}: \"options\" must be an object, not {other}"),
                    None => {}
                }
                scans.push(Scan {
                    index: i,
                    input: resolve(field("input")?),
                    output: resolve(field("output")?),
                    flags,
                });
            }
        }
        (None, Some(Value::Array(list))) => {
            let out_dir = root
                .get("out_dir")
                .and_then(Value::as_str)
                .ok_or_else(|| anyhow!("{name}: \"inputs\" needs \"out_dir\" (a path)"))?;
            let mut inputs = Vec::new();
            for item in list {
                let p = item
                    .as_str()
                    .ok_or_else(|| anyhow!("{name}: \"inputs\" must hold paths (strings)"))?;
                inputs.extend(expand(&resolve(p))?);
            }
            scans = scans_of_inputs(&inputs, &resolve(out_dir), &shared)?;
        }
        (None, None) => bail!("{name}: no \"scans\" and no \"inputs\""),
        (Some(_), Some(_)) => bail!("{name}: give \"scans\" or \"inputs\", not both"),
        _ => bail!("{name}: \"scans\" and \"inputs\" must be lists"),
    }
    check_outputs(&scans)?;
    Ok(scans)
}

/// Scans of projection files given as a list, each written to `out_dir`
/// under its input's name; `flags` for all.
pub fn scans_of_inputs(inputs: &[PathBuf], out_dir: &Path, flags: &[String]) -> Result<Vec<Scan>> {
    check_flags(flags)?;
    let scans: Vec<Scan> = inputs
        .iter()
        .enumerate()
        .map(|(index, input)| {
            // The name without a data or sidecar extension (`run-0.5`
            // keeps its dot).
            let named = crate::io::sibling(input, "");
            let stem = named
                .file_name()
                .ok_or_else(|| anyhow!("{}: not a file name", input.display()))?;
            Ok(Scan {
                index,
                input: input.clone(),
                output: out_dir.join(stem),
                flags: flags.to_vec(),
            })
        })
        .collect::<Result<_>>()?;
    check_outputs(&scans)?;
    Ok(scans)
}

/// Two scans writing one output would overwrite each other's work.
fn check_outputs(scans: &[Scan]) -> Result<()> {
    let mut seen = std::collections::HashMap::new();
    for s in scans {
        if let Some(first) = seen.insert(s.output.clone(), s.index) {
            bail!(
                "scans {first} and {} both write {}",
                s.index,
                s.output.display()
            );
        }
    }
    ensure!(!scans.is_empty(), "the batch has no scans");
    Ok(())
}

/// The files a pattern names: itself if it has no `*` or `?`, else the
/// sorted matches of its last component in its folder (a projection's
/// `.json` and `.raw` are one scan: matches are taken by stem).
pub fn expand(pattern: &Path) -> Result<Vec<PathBuf>> {
    let name = pattern
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| anyhow!("{}: not a file name", pattern.display()))?;
    if !name.contains(['*', '?']) {
        return Ok(vec![pattern.to_path_buf()]);
    }
    let dir = pattern.parent().filter(|d| !d.as_os_str().is_empty());
    let dir = dir.unwrap_or(Path::new("."));
    let mut stems: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().to_str().map(str::to_owned))
        .filter(|n| wildcard(name, n))
        .map(|n| crate::io::sibling(&dir.join(n), ""))
        .collect();
    stems.sort();
    stems.dedup();
    ensure!(!stems.is_empty(), "{}: matches no file", pattern.display());
    Ok(stems)
}

/// `*` any run of characters, `?` one; the rest literally.
fn wildcard(pattern: &str, name: &str) -> bool {
    let (p, n): (Vec<char>, Vec<char>) = (pattern.chars().collect(), name.chars().collect());
    // Positions to resume from after the last `*`.
    let (mut i, mut j, mut star, mut mark) = (0, 0, None, 0);
    while j < n.len() {
        if i < p.len() && (p[i] == '?' || p[i] == n[j]) {
            i += 1;
            j += 1;
        } else if i < p.len() && p[i] == '*' {
            star = Some(i);
            mark = j;
            i += 1;
        } else if let Some(s) = star {
            i = s + 1;
            mark += 1;
            j = mark;
        } else {
            return false;
        }
    }
    p[i..].iter().all(|&c| c == '*')
}

/// Which share of the scans this process takes: every `count`-th from
/// `index` (0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Parses `i/n` (0 <= i < n).
    pub fn parse(text: &str) -> Result<Shard> {
        let (i, n) = text
            .split_once('/')
            .ok_or_else(|| anyhow!("--shard {text:?}: expected i/n, e.g. 0/4"))?;
        let parse = |s: &str, what: &str| -> Result<usize> {
            s.trim()
                .parse()
                .map_err(|_| anyhow!("--shard {text:?}: {what} {s:?} is not a whole number"))
        };
        let shard = Shard {
            index: parse(i, "the index")?,
            count: parse(n, "the count")?,
        };
        ensure!(
            shard.count > 0 && shard.index < shard.count,
            "--shard {text:?}: needs 0 <= i < n"
        );
        Ok(shard)
    }

    /// The shard the environment names: a Slurm job array
    /// (`SLURM_ARRAY_TASK_ID`, `_COUNT`, `_MIN`, `_STEP`), or a Kubernetes
    /// Indexed Job (`JOB_COMPLETION_INDEX`, with the count from `count`
    /// or `VKEM_SHARDS`: Kubernetes does not export its completions).
    pub fn from_env(
        env: impl Fn(&str) -> Option<String>,
        count: Option<usize>,
    ) -> Result<Option<Shard>> {
        let number = |k: &str| -> Result<Option<usize>> {
            env(k)
                .map(|v| {
                    v.trim()
                        .parse::<usize>()
                        .map_err(|_| anyhow!("{k}={v:?} is not a whole number"))
                })
                .transpose()
        };
        if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
            let tasks = number("SLURM_ARRAY_TASK_COUNT")?.ok_or_else(|| {
                anyhow!("SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not")
            })?;
            let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let step = number("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1).max(1);
            ensure!(
                id >= min && (id - min) % step == 0,
                "SLURM_ARRAY_TASK_ID={id} is not MIN={min} plus a multiple of STEP={step}"
            );
            let shard = Shard {
                index: (id - min) / step,
                count: tasks,
            };
            ensure!(
                shard.index < shard.count,
                "SLURM_ARRAY_TASK_ID={id} is task {} of only {tasks}",
                shard.index
            );
            return Ok(Some(shard));
        }
        if let Some(index) = number("JOB_COMPLETION_INDEX")? {
            let count = match count {
                Some(c) => c,
                None => number("VKEM_SHARDS")?.ok_or_else(|| {
                    anyhow!(
                        "JOB_COMPLETION_INDEX={index} is set: give the Job's completions as \
                         --shards N or VKEM_SHARDS"
                    )
                })?,
            };
            ensure!(
                index < count,
                "JOB_COMPLETION_INDEX={index} is not below the {count} shards"
            );
            return Ok(Some(Shard { index, count }));
        }
        Ok(None)
    }

    /// This shard's scans, in manifest order.
    pub fn select(self, scans: &[Scan]) -> Vec<Scan> {
        scans
            .iter()
            .filter(|s| s.index % self.count == self.index)
            .cloned()
            .collect()
    }
}

/// Why an output is not complete, or `None` when it is: its sidecar
/// records `request` and the checksum of values the volume file holds.
/// A missing or unreadable file, another request, a missing checksum or
/// other values: the scan is done again.
pub fn incomplete(output: &Path, request: &Value) -> Option<String> {
    let json_path = crate::io::sibling(output, ".json");
    if !json_path.exists() {
        return Some("no output yet".into());
    }
    let header: Value = match std::fs::read_to_string(&json_path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
    {
        Some(h) => h,
        None => return Some(format!("{}: unreadable", json_path.display())),
    };
    let record = &header["vkem"];
    if record["request"] != *request {
        return Some("made for other options or another input".into());
    }
    let Some(expected) = record["values_fnv1a64"].as_str() else {
        return Some("its sidecar has no checksum".into());
    };
    // vkem's own pair: the native lattice the checksum is of (an output
    // named for a viewer holds a BCC volume's resampling).
    match crate::io::read_volume(&json_path) {
        Ok((_, values)) if crate::io::values_checksum(&values) == expected => None,
        Ok(_) => Some("its values do not match their checksum".into()),
        Err(e) => Some(format!("its volume is unreadable: {e:#}")),
    }
}

/// Why the existing files at a scan's output are not this batch's to
/// replace, or `None` when they are (nothing there, or vkem's own output
/// of this very request, complete or damaged): a file that is not vkem's
/// output, or vkem's output of another input or other options. Such a
/// scan is refused unless `vkem batch --overwrite` (the one rule for
/// existing outputs, [`crate::io::refuse_existing`]).
pub fn foreign(output: &Path, request: &Value) -> Option<String> {
    let json_path = crate::io::sibling(output, ".json");
    let (data, _) = crate::io::output_paths(output);
    let log = crate::io::sibling(output, ".log.csv");
    let existing: Vec<&Path> = [data.as_path(), json_path.as_path(), log.as_path()]
        .into_iter()
        .filter(|p| p.exists())
        .collect();
    let first = existing.first()?;
    let header: Option<Value> = std::fs::read_to_string(&json_path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    match header {
        Some(h) if h["vkem"]["request"] == *request => None,
        Some(h) if h["vkem"]["request"].is_object() => Some(format!(
            "{} exists, made for another input or other options",
            json_path.display()
        )),
        _ => Some(format!(
            "{} exists and is not this batch's output",
            first.display()
        )),
    }
}

/// How a scan of the batch ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Status {
    Done,
    /// Its output was already complete.
    Complete,
    Failed(String),
}

/// One row of the summary.
#[derive(Clone, Debug)]
pub struct Row {
    pub scan: Scan,
    pub status: Status,
    pub iterations: Option<u32>,
    /// Device seconds of the iterations.
    pub device_seconds: Option<f64>,
    /// Wall seconds of the whole scan (read, set-up, iterations, write).
    pub wall_seconds: f64,
    pub log_likelihood: Option<f64>,
    /// Where its engine came from (`built`, `cached`, `reused`).
    pub setup: Option<&'static str>,
}

impl Row {
    fn status_name(&self) -> &'static str {
        match self.status {
            Status::Done => "done",
            Status::Complete => "complete",
            Status::Failed(_) => "failed",
        }
    }

    fn error(&self) -> &str {
        match &self.status {
            Status::Failed(e) => e,
            _ => "",
        }
    }
}

/// The summary as CSV (a header and one row per scan, in manifest order).
pub fn summary_csv(rows: &[Row]) -> String {
    let quote = |s: &str| format!("\"{}\"", s.replace('"', "\"\""));
    let opt = |v: Option<String>| v.unwrap_or_default();
    let mut out = String::from(
        "index,input,output,status,setup,iterations,device_seconds,wall_seconds,log_likelihood,error\n",
    );
    for r in rows {
        out.push_str(&format!(
            "{},{},{},{},{},{},{},{:.3},{},{}\n",
            r.scan.index,
            quote(&r.scan.input.display().to_string()),
            quote(&r.scan.output.display().to_string()),
            r.status_name(),
            r.setup.unwrap_or(""),
            opt(r.iterations.map(|i| i.to_string())),
            opt(r.device_seconds.map(|s| format!("{s:.3}"))),
            r.wall_seconds,
            opt(r.log_likelihood.map(|l| format!("{l:.10e}"))),
            quote(r.error()),
        ));
    }
    out
}

/// The summary as JSON: the shard, the counts and one object per scan.
pub fn summary_json(rows: &[Row], shard: Shard) -> Value {
    let count = |name: &str| rows.iter().filter(|r| r.status_name() == name).count();
    json!({
        "shard": {"index": shard.index, "count": shard.count},
        "scans": rows.len(),
        "done": count("done"),
        "complete": count("complete"),
        "failed": count("failed"),
        "rows": rows.iter().map(|r| json!({
            "index": r.scan.index,
            "input": r.scan.input.display().to_string(),
            "output": r.scan.output.display().to_string(),
            "status": r.status_name(),
            "setup": r.setup,
            "iterations": r.iterations,
            "device_seconds": r.device_seconds,
            "wall_seconds": r.wall_seconds,
            "log_likelihood": r.log_likelihood,
            "error": match &r.status { Status::Failed(e) => Some(e.as_str()), _ => None },
        })).collect::<Vec<_>>(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_become_reconstructs_flags() {
        let o: Map<String, Value> = serde_json::from_str(
            r#"{"lattice": "bcc", "iterations": 20, "no_skip_zero": true, "bcc-fewer": false,
                "shape": [8, 16, 16]}"#,
        )
        .unwrap();
        assert_eq!(
            option_flags(&o, "m").unwrap(),
            // Keys in name order (serde_json's map); each is given once.
            [
                "--iterations",
                "20",
                "--lattice",
                "bcc",
                "--no-skip-zero",
                "--shape",
                "8,16,16"
            ]
        );
        let o: Map<String, Value> = serde_json::from_str(r#"{"output": "x"}"#).unwrap();
        let e = option_flags(&o, "m: scan 3").unwrap_err().to_string();
        assert!(e.contains("scan 3") && e.contains("\"output\""), "{e}");
        let o: Map<String, Value> = serde_json::from_str(r#"{"iterations": {"a": 1}}"#).unwrap();
        assert!(option_flags(&o, "m").is_err());
    }

    #[test]
    fn shards_split_the_scans_exactly_once() {
        let scans: Vec<Scan> = (0..10)
            .map(|i| Scan {
                index: i,
                input: format!("in{i}").into(),
                output: format!("out{i}").into(),
                flags: vec![],
            })
            .collect();
        let mut seen: Vec<usize> = (0..3)
            .flat_map(|i| Shard { index: i, count: 3 }.select(&scans))
            .map(|s| s.index)
            .collect();
        seen.sort();
        assert_eq!(seen, (0..10).collect::<Vec<_>>());
        assert_eq!(Shard::parse("2/3").unwrap(), Shard { index: 2, count: 3 });
        for bad in ["3/3", "1", "a/2", "0/0"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_environment_names_slurm_and_kubernetes_shards() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                pairs
                    .iter()
                    .find(|(n, _)| *n == k)
                    .map(|(_, v)| v.to_string())
            }
        };
        // --array=1-7:2 gives the tasks 1, 3, 5, 7.
        let slurm = env(&[
            ("SLURM_ARRAY_TASK_ID", "5"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
        ]);
        assert_eq!(
            Shard::from_env(slurm, None).unwrap(),
            Some(Shard { index: 2, count: 4 })
        );
        let k8s = env(&[("JOB_COMPLETION_INDEX", "3")]);
        assert!(Shard::from_env(k8s, None).is_err(), "no count");
        assert_eq!(
            Shard::from_env(k8s, Some(5)).unwrap(),
            Some(Shard { index: 3, count: 5 })
        );
        let k8s = env(&[("JOB_COMPLETION_INDEX", "1"), ("VKEM_SHARDS", "2")]);
        assert_eq!(
            Shard::from_env(k8s, None).unwrap(),
            Some(Shard { index: 1, count: 2 })
        );
        assert_eq!(Shard::from_env(env(&[]), None).unwrap(), None);
    }

    #[test]
    fn wildcards_match_the_last_component() {
        assert!(wildcard("scan*.json", "scan01.json"));
        assert!(wildcard("scan??.json", "scan01.json"));
        assert!(!wildcard("scan?.json", "scan01.json"));
        assert!(wildcard("*", "anything"));
        assert!(wildcard("a*b*c", "aXXbYYc"));
        assert!(!wildcard("a*b*c", "aXXbYY"));
    }

    #[test]
    fn a_manifest_gives_each_scan_the_shared_options_then_its_own() {
        let dir = std::env::temp_dir().join(format!("vkem-manifest-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.json");
        std::fs::write(
            &path,
            r#"{"options": {"iterations": 5},
                "scans": [{"input": "a", "output": "out/a"},
                          {"input": "/abs/b", "output": "out/b", "options": {"iterations": 7}}]}"#,
        )
        .unwrap();
        let scans = read_manifest(&path).unwrap();
        assert_eq!(scans[0].input, dir.join("a"));
        assert_eq!(scans[1].input, PathBuf::from("/abs/b"));
        assert_eq!(scans[1].flags, ["--iterations", "5", "--iterations", "7"]);
        std::fs::write(
            &path,
            r#"{"scans": [{"input": "a", "output": "o"}, {"input": "b", "output": "o"}]}"#,
        )
        .unwrap();
        let e = read_manifest(&path).unwrap_err().to_string();
        assert!(e.contains("both write"), "{e}");
        std::fs::write(&path, r#"{"scans": [], "extra": 1}"#).unwrap();
        let e = read_manifest(&path).unwrap_err().to_string();
        assert!(e.contains("\"extra\""), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
