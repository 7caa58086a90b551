//! How the parts of one problem spread over processes meet
//! (docs/how-it-works.md, "Slabs across machines"): after every
//! sub-iteration each part sends the slices of its own that another part's
//! windows hold (their halo) and receives the slices of others that its
//! windows hold, and every part gathers every part's share of the global
//! sums (the log-likelihood, the counts, the data's and the start's sums),
//! so that each part goes on with the whole problem's figures.
//!
//! [`DirectoryExchange`] does it through a folder every part can reach (a
//! cluster's shared file system, a Kubernetes ReadWriteMany volume): each
//! part writes into a folder of its own, a file at a time (written under a
//! temporary name and renamed, so a reader never sees half of one), and
//! polls for the files it waits for. A part that fails leaves a `failed`
//! file saying why, and the parts waiting on it stop with that error
//! instead of waiting out the timeout.

use anyhow::{bail, ensure, Context, Result};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// One part's link to the other parts of its problem.
pub trait SlabExchange: Send {
    /// This part's index and the parts' count.
    fn part(&self) -> (u32, u32);
    /// Sends `values` (slices of this part's own) to part `to` for `step`.
    fn send(&mut self, step: u64, to: u32, values: &[f32]) -> Result<()>;
    /// Receives what part `from` sent this part for `step` into `into`
    /// (exactly its length).
    fn receive(&mut self, step: u64, from: u32, into: &mut [f32]) -> Result<()>;
    /// Every part's `share` for `step`, in part order (this part's own
    /// among them).
    fn gather(&mut self, step: u64, share: &[f64]) -> Result<Vec<Vec<f64>>>;
    /// Tells the other parts that this one failed, and why.
    fn fail(&mut self, why: &str);
}

/// A [`SlabExchange`] through a folder every part reaches.
pub struct DirectoryExchange {
    root: PathBuf,
    part: u32,
    parts: u32,
    timeout: Duration,
}

impl DirectoryExchange {
    /// Part `part` of `parts` meeting the others in `root` (created where
    /// missing), waiting at most `timeout` for any one file. A folder of
    /// this part's that holds files already (an earlier run's) is refused:
    /// they would be read as this run's.
    pub fn new(root: &Path, part: u32, parts: u32, timeout: Duration) -> Result<Self> {
        ensure!(
            part < parts,
            "part {part} of {parts}: parts count from 0 to {}",
            parts.saturating_sub(1)
        );
        let exchange = DirectoryExchange {
            root: root.to_path_buf(),
            part,
            parts,
            timeout,
        };
        let own = exchange.folder(part);
        if let Ok(mut entries) = std::fs::read_dir(&own) {
            if entries.next().is_some() {
                bail!(
                    "the exchange folder {} holds an earlier run's files: remove it (or give \
                     another --exchange) before the parts start",
                    own.display()
                );
            }
        }
        std::fs::create_dir_all(&own)
            .with_context(|| format!("cannot create the exchange folder {}", own.display()))?;
        Ok(exchange)
    }

    fn folder(&self, part: u32) -> PathBuf {
        self.root.join(format!("part-{part}"))
    }

    /// Writes `bytes` as `name` in this part's folder, whole or not at all.
    fn publish(&self, name: &str, bytes: &[u8]) -> Result<()> {
        let own = self.folder(self.part);
        let path = own.join(name);
        let partial = own.join(format!(".{name}.partial"));
        std::fs::write(&partial, bytes)
            .and_then(|_| std::fs::rename(&partial, &path))
            .with_context(|| format!("cannot write {}", path.display()))
    }

    /// Waits for part `from`'s file `name` and reads it.
    fn wait(&self, from: u32, name: &str) -> Result<Vec<u8>> {
        let folder = self.folder(from);
        let path = folder.join(name);
        let started = Instant::now();
        let mut pause = Duration::from_millis(1);
        loop {
            match std::fs::read(&path) {
                Ok(bytes) => return Ok(bytes),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
            }
            if let Ok(why) = std::fs::read_to_string(folder.join("failed")) {
                bail!("part {from} of {} failed: {}", self.parts, why.trim());
            }
            if crate::interrupt::requested() {
                bail!("interrupted (Ctrl-C) while waiting for part {from}");
            }
            ensure!(
                started.elapsed() < self.timeout,
                "part {from} of {} sent nothing for {:.0} s ({} is missing): is it running? \
                 Every part must run at once (--exchange-timeout sets the wait)",
                self.parts,
                self.timeout.as_secs_f64(),
                path.display()
            );
            std::thread::sleep(pause);
            pause = (pause * 2).min(Duration::from_millis(50));
        }
    }
}

impl SlabExchange for DirectoryExchange {
    fn part(&self) -> (u32, u32) {
        (self.part, self.parts)
    }

    fn send(&mut self, step: u64, to: u32, values: &[f32]) -> Result<()> {
        self.publish(
            &format!("halo-{step}-to-{to}.f32"),
            bytemuck::cast_slice(values),
        )
    }

    fn receive(&mut self, step: u64, from: u32, into: &mut [f32]) -> Result<()> {
        let name = format!("halo-{step}-to-{}.f32", self.part);
        let bytes = self.wait(from, &name)?;
        ensure!(
            bytes.len() == std::mem::size_of_val(into),
            "part {from}'s {name}: {} bytes where {} were expected (parts of another problem?)",
            bytes.len(),
            std::mem::size_of_val(into)
        );
        for (v, b) in into.iter_mut().zip(bytes.chunks_exact(4)) {
            *v = f32::from_le_bytes(b.try_into().expect("four bytes"));
        }
        // Its one reader has it.
        let _ = std::fs::remove_file(self.folder(from).join(&name));
        Ok(())
    }

    fn gather(&mut self, step: u64, share: &[f64]) -> Result<Vec<Vec<f64>>> {
        let name = format!("sums-{step}.f64");
        let bytes: Vec<u8> = share.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.publish(&name, &bytes)?;
        let mut all = Vec::with_capacity(self.parts as usize);
        for from in 0..self.parts {
            let bytes = if from == self.part {
                bytes.clone()
            } else {
                self.wait(from, &name)?
            };
            ensure!(
                bytes.len() % 8 == 0,
                "part {from}'s {name}: {} bytes, not whole f64 values",
                bytes.len()
            );
            all.push(
                bytes
                    .chunks_exact(8)
                    .map(|b| f64::from_le_bytes(b.try_into().expect("eight bytes")))
                    .collect(),
            );
        }
        // Every part has written this step's sums, so every part has read
        // the last step's: this part's can go.
        if step > 0 {
            let _ = std::fs::remove_file(
                self.folder(self.part)
                    .join(format!("sums-{}.f64", step - 1)),
            );
        }
        Ok(all)
    }

    fn fail(&mut self, why: &str) {
        let _ = self.publish("failed", why.as_bytes());
    }
}
