//! The batch job (`vkem batch`): the scans of a manifest (or a list of
//! inputs), one after the other through one `Reconstructor` per device
//! worker, so that scans of the same problem and options share an engine
//! (pipelines, resources, sensitivities); the caches on disk, the shard,
//! the resume check and the summary come from [`crate::batch`].

use super::options::{device_selectors, open_device, DeviceArgs};
use crate::batch::{self, cache, Row, Shard, Status};
use crate::job::{Reconstructor, Request};
use anyhow::{anyhow, bail, ensure, Result};
use clap::Args;
use std::collections::VecDeque;
use std::io::{IsTerminal, Write as _};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// A batch, as `vkem batch`'s command line gives it.
#[derive(Args)]
pub struct BatchArgs {
    /// The manifest (JSON; see docs/commands.md): shared options, and per scan
    /// an input, an output and its own options. Or leave it out and give
    /// --out-dir and the inputs after `--inputs`.
    pub manifest: Option<PathBuf>,
    /// Projection files to reconstruct, each into --out-dir under its own
    /// name (a shell glob gives them: --inputs scans/*.json).
    #[arg(long, num_args = 1.., requires = "out_dir")]
    pub inputs: Vec<PathBuf>,
    /// Where --inputs' outputs go.
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// `vkem reconstruct` options for every scan of --inputs, after `--`:
    /// `vkem batch --out-dir out --inputs a b -- --lattice bcc`.
    #[arg(last = true, value_name = "RECONSTRUCT_OPTIONS")]
    pub options: Vec<String>,
    /// Take every n-th scan from the i-th (0-based): `--shard 2/8`.
    /// Default: from a Slurm job array's or a Kubernetes Indexed Job's
    /// environment (SLURM_ARRAY_TASK_ID and _COUNT; JOB_COMPLETION_INDEX
    /// with --shards), else every scan.
    #[arg(long)]
    pub shard: Option<String>,
    /// The number of shards when JOB_COMPLETION_INDEX names this one (the
    /// Indexed Job's completions; or set VKEM_SHARDS).
    #[arg(long)]
    pub shards: Option<usize>,
    /// The summary, SUMMARY.csv and SUMMARY.json. Default: next to the
    /// manifest (or in --out-dir), batch-summary, with -shard-i-of-n for
    /// a shard.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// The sensitivity and pipeline caches. Default: $VKEM_CACHE_DIR, else
    /// $XDG_CACHE_HOME/vkem, else ~/.cache/vkem.
    #[arg(long)]
    pub cache_dir: Option<PathBuf>,
    /// Neither read nor write the caches.
    #[arg(long)]
    pub no_cache: bool,
    /// Reconstruct every scan, also those whose output is complete.
    #[arg(long)]
    pub redo: bool,
    /// Replace outputs that are not this batch's own (another input's or
    /// other options', or not vkem's): without it such a scan is refused.
    /// A damaged output of the same request is always redone.
    #[arg(long)]
    pub overwrite: bool,
    /// One worker per device, each with its own engines, taking scans
    /// from one queue: `all` (every Vulkan device but CPU ones, or the
    /// CPU one where there is no other), or a comma-separated list of
    /// device indices or names (`vkem info`; a device may be named twice
    /// for two workers on it).
    #[arg(long, conflicts_with = "device")]
    pub devices: Option<String>,
    #[command(flatten)]
    pub device: DeviceArgs,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `vkem batch`.
pub fn run(args: &BatchArgs) -> Result<()> {
    let (scans, summary_base) = match (&args.manifest, args.inputs.is_empty()) {
        (Some(m), true) => {
            ensure!(
                args.options.is_empty(),
                "options after `--` go with --inputs; a manifest gives them in \"options\""
            );
            let dir = m.parent().unwrap_or(Path::new("")).to_path_buf();
            (
                super::manifest::read_manifest(m)?,
                dir.join("batch-summary"),
            )
        }
        (None, false) => {
            let out = args.out_dir.as_ref().expect("clap requires --out-dir");
            let request = Request::from_words(PathBuf::new(), PathBuf::new(), &args.options)?;
            (
                super::manifest::scans_of_inputs(&args.inputs, out, &request)?,
                out.join("batch-summary"),
            )
        }
        (Some(_), false) => bail!("give a manifest or --inputs, not both"),
        (None, true) => bail!("give a manifest, or --out-dir and --inputs"),
    };
    let shard = match &args.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::from_env(|k| std::env::var(k).ok(), args.shards)?.unwrap_or(Shard::WHOLE),
    };
    let mine = shard.select(&scans);
    let summary = args.summary.clone().unwrap_or_else(|| {
        if shard == Shard::WHOLE {
            summary_base
        } else {
            let mut s = summary_base.into_os_string();
            s.push(format!("-shard-{}-of-{}", shard.index, shard.count));
            PathBuf::from(s)
        }
    });
    println!(
        "batch: {} of {} scans (shard {}/{})",
        mine.len(),
        scans.len(),
        shard.index,
        shard.count
    );
    let cache_dir = if args.no_cache {
        None
    } else {
        args.cache_dir.clone().or_else(cache::default_dir)
    };
    let devices: Vec<DeviceArgs> = match &args.devices {
        None => vec![args.device.clone()],
        Some(list) => device_selectors(list)?
            .into_iter()
            .map(|device| DeviceArgs {
                device: Some(device),
                validate: args.device.validate,
            })
            .collect(),
    };
    // Scans with the same options next to each other, so that they share
    // an engine; the workers take them from one queue in that order; the
    // summary keeps the manifest's order.
    let keys: Vec<String> = mine
        .iter()
        .map(|s| serde_json::to_string(&s.options).expect("JSON values serialise"))
        .collect();
    let mut order: Vec<usize> = (0..mine.len()).collect();
    order.sort_by(|&a, &b| keys[a].cmp(&keys[b]).then(a.cmp(&b)));
    let queue = Mutex::new(order.into_iter().collect::<VecDeque<usize>>());
    let rows: Mutex<Vec<Option<Row>>> = Mutex::new(vec![None; mine.len()]);
    let done = AtomicUsize::new(0);
    let tty = std::io::stderr().is_terminal();
    let work = |device_args: &DeviceArgs| -> Result<()> {
        let device = open_device(device_args)?;
        if let Some(dir) = &cache_dir {
            cache::load_pipeline_cache(dir, &device)?;
        }
        let sensitivities = cache_dir.as_ref().map(cache::SensitivityCache::new);
        let mut reconstructor = Reconstructor::new(device.clone(), sensitivities, true);
        loop {
            if crate::interrupt::requested() {
                break;
            }
            let Some(k) = lock(&queue).pop_front() else {
                break;
            };
            let scan = &mine[k];
            reconstructor.label = format!(
                "batch: scan {}/{} {}",
                done.load(Ordering::SeqCst) + 1,
                mine.len(),
                scan.input.display()
            );
            let started = Instant::now();
            let request = scan.request();
            let row = |status, outcome: Option<&crate::job::Outcome>| Row {
                scan: scan.clone(),
                status,
                iterations: outcome.map(|o| o.iterations),
                device_seconds: outcome.map(|o| o.device_seconds),
                wall_seconds: started.elapsed().as_secs_f64(),
                log_likelihood: outcome.map(|o| o.log_likelihood),
                setup: outcome.map(|o| o.setup.name()),
            };
            let result = if !args.redo && batch::incomplete(&scan.output, &request).is_none() {
                row(Status::Complete, None)
            } else {
                let refused = (!args.overwrite)
                    .then(|| batch::foreign(&scan.output, &request))
                    .flatten();
                // Only its own output, or with --overwrite, is replaced.
                let run = |mut a: Request| {
                    if let Some(why) = &refused {
                        bail!("{why}; pass vkem batch --overwrite to replace it");
                    }
                    a.overwrite = true;
                    reconstructor.run(&a, Some(request.clone()))
                };
                match super::manifest::scan_request(scan).and_then(run) {
                    Ok(outcome) => row(Status::Done, Some(&outcome)),
                    Err(e) => {
                        if tty {
                            eprintln!();
                        }
                        eprintln!(
                            "batch: scan {} ({}) failed: {e:#}",
                            scan.index,
                            scan.input.display()
                        );
                        row(Status::Failed(format!("{e:#}")), None)
                    }
                }
            };
            lock(&rows)[k] = Some(result);
            let n = done.fetch_add(1, Ordering::SeqCst) + 1;
            if tty {
                eprint!("\rbatch: {n}/{} scans done", mine.len());
                let _ = std::io::stderr().flush();
            }
        }
        reconstructor.finish()?;
        if let Some(dir) = &cache_dir {
            if let Err(e) = cache::store_pipeline_cache(dir, &device) {
                eprintln!("batch: warning: {e:#}");
            }
        }
        Ok(())
    };
    // One worker per device, each with its own engines; a worker whose
    // device fails leaves the queue to the others.
    let outcomes: Vec<Result<()>> = std::thread::scope(|s| {
        let handles: Vec<_> = devices.iter().map(|d| s.spawn(|| work(d))).collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow!("a batch worker panicked")))
            })
            .collect()
    });
    if tty {
        eprintln!();
    }
    let rows = rows.into_inner().unwrap_or_else(|e| e.into_inner());
    let interrupted = rows.iter().any(Option::is_none);
    let rows: Vec<Row> = rows.into_iter().flatten().collect();
    let csv = crate::io::sibling(&summary, ".csv");
    let json = crate::io::sibling(&summary, ".json");
    crate::io::write_atomic(&csv, batch::summary_csv(&rows).as_bytes())?;
    let text = serde_json::to_string_pretty(&batch::summary_json(&rows, shard))?;
    crate::io::write_atomic(&json, text.as_bytes())?;
    let failed = rows
        .iter()
        .filter(|r| matches!(r.status, Status::Failed(_)))
        .count();
    let complete = rows.iter().filter(|r| r.status == Status::Complete).count();
    println!(
        "batch: {} reconstructed, {complete} already complete, {failed} failed; summary {} and {}",
        rows.len() - failed - complete,
        csv.display(),
        json.display()
    );
    for (d, outcome) in devices.iter().zip(outcomes) {
        outcome.map_err(|e| {
            anyhow!(
                "the worker on device {}: {e:#}",
                d.device.as_deref().unwrap_or("(default)")
            )
        })?;
    }
    if interrupted {
        return Err(crate::error::Interrupted(format!(
            "interrupted (Ctrl-C) after {} of {} scans; the summary lists those done",
            rows.len(),
            mine.len()
        ))
        .into());
    }
    if failed > 0 {
        return Err(ScansFailed(format!(
            "{failed} of {} scans failed; see {}",
            rows.len(),
            csv.display()
        ))
        .into());
    }
    Ok(())
}

/// Some scans of a batch failed (each reported in the summary): the exit
/// status is 1, whatever their causes.
#[derive(Debug)]
pub struct ScansFailed(String);

crate::error::message_error!(ScansFailed);
