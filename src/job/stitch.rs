//! `vkem stitch`: joins the parts a problem spread over processes wrote
//! (`vkem reconstruct --slab I/N`, OUTPUT.part-I-of-N) into the volume,
//! sidecar and log one process writes (docs/how-it-works.md, "Slabs
//! across machines").

use crate::model::lattice::Lattice;
use anyhow::{bail, ensure, Context, Result};
use clap::Args;
use serde_json::Value;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct StitchArgs {
    /// The output the parts were run for (`-o` of `vkem reconstruct
    /// --slab`): its parts OUTPUT.part-I-of-N.raw/.json/.log.csv are read,
    /// OUTPUT.raw, .json and .log.csv written.
    pub output: PathBuf,
    /// Replace existing outputs.
    #[arg(long)]
    pub overwrite: bool,
    /// Keep the folder the parts met in (OUTPUT.exchange, when it is
    /// there): by default it goes once the volume is written.
    #[arg(long)]
    pub keep_exchange: bool,
}

/// The keys of a part's `vkem` record that are its own, not the run's.
const PART_OWN: [&str; 6] = [
    "part",
    "values_fnv1a64",
    "wall_seconds",
    "device_memory",
    "device",
    "request",
];

/// One part's files, read.
struct PartFiles {
    sidecar: PathBuf,
    description: String,
    record: serde_json::Map<String, Value>,
    lattice: Lattice,
    values: Vec<f32>,
    log: String,
}

/// A part's output and sidecar, refused where the sidecar is missing.
fn part_paths(output: &Path, index: u32, count: u32) -> Result<(PathBuf, PathBuf)> {
    let stem = super::reconstruct::Part { index, count }.output(output);
    let (_, sidecar) = crate::io::output_paths(&stem);
    ensure!(
        sidecar.exists(),
        "part {index} of {count} is missing: {} does not exist (did `vkem reconstruct --slab \
         {index}/{count}` finish?)",
        sidecar.display()
    );
    Ok((stem, sidecar))
}

fn read_part(output: &Path, index: u32, count: u32) -> Result<PartFiles> {
    let (stem, sidecar) = part_paths(output, index, count)?;
    let text = std::fs::read_to_string(&sidecar)
        .with_context(|| format!("cannot read {}", sidecar.display()))?;
    let header: Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", sidecar.display()))?;
    let record = header
        .get("vkem")
        .and_then(Value::as_object)
        .cloned()
        .with_context(|| format!("{}: no \"vkem\" record", sidecar.display()))?;
    let description = header
        .get("description")
        .and_then(Value::as_str)
        .unwrap_or("MLEM reconstruction")
        .to_string();
    let (lattice, values) = crate::io::read_volume(&stem)?;
    let log_path = crate::io::sibling(&stem, ".log.csv");
    let log = std::fs::read_to_string(&log_path)
        .with_context(|| format!("cannot read part {index}'s log {}", log_path.display()))?;
    Ok(PartFiles {
        sidecar,
        description,
        record,
        lattice,
        values,
        log,
    })
}

/// The count of the parts written for `output` (from the first part file
/// found beside it).
fn part_count(output: &Path) -> Result<u32> {
    let name = crate::io::sibling(output, ".part-");
    let dir = match name.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let prefix = name
        .file_name()
        .and_then(|n| n.to_str())
        .context("the output's name is not text")?
        .to_string();
    let entries =
        std::fs::read_dir(&dir).with_context(|| format!("cannot list {}", dir.display()))?;
    for entry in entries.flatten() {
        let file = entry.file_name();
        let Some(file) = file.to_str() else { continue };
        let Some(rest) = file.strip_prefix(&prefix) else {
            continue;
        };
        let Some(rest) = rest.strip_suffix(".json") else {
            continue;
        };
        if let Some((_, n)) = rest.split_once("-of-") {
            if let Ok(n) = n.parse::<u32>() {
                return Ok(n);
            }
        }
    }
    bail!(
        "no part of {} found ({}I-of-N.json): run `vkem reconstruct --slab I/N -o {}` first",
        output.display(),
        name.display(),
        output.display()
    )
}

/// A log's rows without the columns of time (a part's own), to compare.
fn figures_of_log(log: &str) -> Vec<Vec<String>> {
    let header: Vec<&str> = log.lines().next().unwrap_or("").split(',').collect();
    log.lines()
        .skip(1)
        .map(|row| {
            row.split(',')
                .zip(&header)
                .filter(|(_, h)| !h.contains("seconds"))
                .map(|(v, _)| v.to_string())
                .collect()
        })
        .collect()
}

/// Runs `vkem stitch`.
pub fn run(args: &StitchArgs) -> Result<()> {
    let output = &args.output;
    let count = part_count(output)?;
    let (data_path, sidecar_path) = crate::io::output_paths(output);
    let log_path = crate::io::sibling(output, ".log.csv");
    crate::io::refuse_existing(
        &[&data_path, &sidecar_path, &log_path],
        args.overwrite,
        "pass --overwrite",
    )?;
    // Every part is there before any is read; then one at a time, so that
    // the host holds the whole volume and one part, not every part twice.
    for i in 0..count {
        part_paths(output, i, count)?;
    }
    let first = &read_part(output, 0, count)?;
    let whole_of = |p: &PartFiles| -> Result<([u32; 3], [f64; 3], [u32; 2])> {
        let part = p
            .record
            .get("part")
            .with_context(|| format!("{}: not a part (no \"part\" record)", p.sidecar.display()))?;
        let parse = || -> Option<([u32; 3], [f64; 3], [u32; 2])> {
            let d = part.get("lattice_dims")?.as_array()?;
            let o = part.get("lattice_origin")?.as_array()?;
            let s = part.get("slices")?.as_array()?;
            let u = |v: &Value| v.as_u64().map(|x| x as u32);
            Some((
                [u(&d[0])?, u(&d[1])?, u(&d[2])?],
                [o[0].as_f64()?, o[1].as_f64()?, o[2].as_f64()?],
                [u(&s[0])?, u(&s[1])?],
            ))
        };
        parse().with_context(|| {
            format!(
                "{}: the \"part\" record does not parse",
                p.sidecar.display()
            )
        })
    };
    let (dims, origin, _) = whole_of(first)?;
    let run_of = |p: &PartFiles| {
        let mut r = p.record.clone();
        for k in PART_OWN {
            r.remove(k);
        }
        r
    };
    let run = run_of(first);
    let figures = figures_of_log(&first.log);
    let mut values = Vec::with_capacity(dims.iter().map(|&d| d as usize).product());
    let mut next_slice = 0;
    let mut sidecars = Vec::with_capacity(count as usize);
    for i in 0..count {
        let read = match i {
            0 => None,
            _ => Some(read_part(output, i, count)?),
        };
        let p = read.as_ref().unwrap_or(first);
        sidecars.push(Value::String(p.sidecar.display().to_string()));
        let what = p.sidecar.display();
        let (d, o, slices) = whole_of(p)?;
        ensure!(
            d == dims
                && o == origin
                && p.lattice.kind == first.lattice.kind
                && p.lattice.spacing == first.lattice.spacing,
            "{what}: part {i} is of another lattice than part 0's"
        );
        if let Some(k) = run_of(p)
            .iter()
            .find(|(k, v)| run.get(*k) != Some(v))
            .map(|(k, _)| k)
        {
            bail!(
                "{what}: part {i} was run with another {k:?} than part 0 (parts of another run?)"
            );
        }
        ensure!(
            figures_of_log(&p.log) == figures,
            "{what}: part {i}'s log differs from part 0's in its figures (every part's should be \
             the whole run's)"
        );
        ensure!(
            slices[0] == next_slice
                && slices[1] - slices[0] == p.lattice.dims[2]
                && p.values.len() == p.lattice.len(),
            "{what}: part {i} holds slices {}..{} where slice {next_slice} comes next",
            slices[0],
            slices[1]
        );
        next_slice = slices[1];
        values.extend_from_slice(&p.values);
    }
    ensure!(
        next_slice == dims[2],
        "the parts hold slices 0..{next_slice} of the lattice's {}",
        dims[2]
    );
    let lattice = Lattice {
        dims,
        origin,
        ..first.lattice.clone()
    };
    let mut record = first.record.clone();
    record.remove("part");
    record.insert(
        "values_fnv1a64".into(),
        serde_json::json!(crate::io::values_checksum(&values)),
    );
    record.insert("stitched_from".into(), Value::Array(sidecars));
    if let Some(Value::Object(slabs)) = record.get_mut("slabs") {
        slabs.insert("parts".into(), serde_json::json!(count));
    }
    std::fs::write(&log_path, &first.log)
        .with_context(|| format!("cannot write {}", log_path.display()))?;
    let (raw, json) = crate::io::write_volume(
        output,
        &lattice,
        &values,
        &first.description,
        Some(Value::Object(record)),
    )?;
    println!(
        "stitched {count} parts: wrote {}, {} and {}",
        raw.display(),
        json.display(),
        log_path.display()
    );
    let exchange = crate::io::sibling(output, ".exchange");
    if !args.keep_exchange && exchange.is_dir() {
        // Only a folder of the parts' own (part-I folders) goes.
        let own = std::fs::read_dir(&exchange)?.flatten().all(|e| {
            e.file_name()
                .to_str()
                .is_some_and(|n| n.starts_with("part-"))
        });
        if own {
            std::fs::remove_dir_all(&exchange)
                .with_context(|| format!("cannot remove {}", exchange.display()))?;
            println!("removed {}", exchange.display());
        }
    }
    Ok(())
}
