//! `vkem batch`: many reconstructions in one process. Here: the scans, the
//! file patterns of a manifest's inputs, the shards, the check that an output
//! is complete, and the summary; the caches in [`cache`]; the job itself in
//! [`crate::job::batch`], which reads the manifest into requests
//! ([`crate::job::manifest`]) and runs each scan through the same
//! `Reconstructor` as `vkem reconstruct`.

pub mod cache;

use anyhow::{anyhow, ensure, Context as _, Result};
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
    /// Its options, every one under its `vkem reconstruct` flag's name,
    /// defaults too ([`crate::job::Request::options`]): what a scan runs
    /// with, records and resumes by.
    pub options: Map<String, Value>,
}

impl Scan {
    /// What the output's sidecar records, and a resumed batch compares:
    /// the input and the options (not the output, which is where it is).
    pub fn request(&self) -> Value {
        json!({"input": self.input.display().to_string(), "options": self.options})
    }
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

/// An environment of `pairs`, for the tests of what reads one.
#[cfg(test)]
pub(crate) fn fake_env(
    pairs: &'static [(&'static str, &'static str)],
) -> impl Fn(&str) -> Option<String> + Copy {
    move |k| {
        pairs
            .iter()
            .find(|(n, _)| *n == k)
            .map(|(_, v)| v.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_split_the_scans_exactly_once() {
        let scans: Vec<Scan> = (0..10)
            .map(|i| Scan {
                index: i,
                input: format!("in{i}").into(),
                output: format!("out{i}").into(),
                options: Map::new(),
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
        let env = fake_env;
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
}
