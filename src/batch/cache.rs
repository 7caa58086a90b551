//! The on-disk caches of a batch: each problem's sensitivities, keyed by
//! everything they depend on, and the device's pipeline cache. Every file
//! carries its key (or the device it is for) and a checksum of its
//! payload; an entry whose key differs (a hash collision or an older
//! vkem), that is truncated or that fails its checksum is rebuilt, never
//! trusted. Files are written under a temporary name and renamed.

use crate::engine::{Engine, EngineOptions, Sensitivities};
use crate::io::{fnv1a64, write_atomic};
use crate::model::geometry::Sampling;
use crate::vk::Device;
use anyhow::{Context as _, Result};
use std::path::{Path, PathBuf};

const SENSITIVITY_MAGIC: &[u8; 10] = b"VKEMSENS1\n";
const PIPELINE_MAGIC: &[u8; 10] = b"VKEMPIPE1\n";

/// The default cache folder: `$VKEM_CACHE_DIR`, else
/// `$XDG_CACHE_HOME/vkem`, else `$HOME/.cache/vkem`.
pub fn default_dir() -> Option<PathBuf> {
    let var = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    var("VKEM_CACHE_DIR")
        .or_else(|| var("XDG_CACHE_HOME").map(|d| d.join("vkem")))
        .or_else(|| var("HOME").map(|d| d.join(".cache").join("vkem")))
}

/// How vkem computes sensitivities, in the key: an entry from another way
/// of computing them holds other roundings of the same values, which would
/// break a batch's bit identity with a single run. 2 (2026-12-17): the
/// whole one summed from the subsets', and the opposite pairs' ones and
/// factors folded.
const SENSITIVITY_REVISION: u32 = 2;

/// Everything a problem's sensitivities depend on, as text: vkem's
/// version and sensitivity revision (`SENSITIVITY_REVISION`), the device
/// and driver, the problem (geometry, lattice, kernel, model, rays per
/// pixel, step: the whole `Sampling`) and the options that
/// change the engine's angle order or gather (back-projector, column
/// gather, subsets, stored subset sensitivities, opposite-angle pairs) or
/// the pair itself (the image-space PSF).
pub fn sensitivity_key(device: &Device, sampling: &Sampling, options: &EngineOptions) -> String {
    let d = &device.info;
    format!(
        "vkem {} sensitivities {SENSITIVITY_REVISION}\ndevice {} vendor {:#x} id {:#x} driver {:#x} cache {:02x?}\n\
         back {:?} column_gather {} subsets {} store_subset_sensitivities {} \
         pair_opposite_angles {} psf {:?}\n{sampling:?}",
        env!("CARGO_PKG_VERSION"),
        d.name,
        d.vendor_id,
        d.device_id,
        d.driver_version,
        d.pipeline_cache_uuid,
        options.back_projector,
        options.column_gather,
        options.subsets,
        options.store_subset_sensitivities,
        options.pair_opposite_angles,
        options.psf,
    )
}

/// What became of a cache entry on lookup.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lookup {
    Hit,
    /// No entry.
    Missing,
    /// An entry for another key, truncated, or failing its checksum.
    Rejected,
}

/// Sensitivities on disk, one file per key.
#[derive(Clone, Debug)]
pub struct SensitivityCache {
    pub dir: PathBuf,
}

impl SensitivityCache {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        SensitivityCache { dir: dir.into() }
    }

    /// The file of `key`.
    pub fn path(&self, key: &str) -> PathBuf {
        self.dir
            .join(format!("sensitivity-{:016x}.bin", fnv1a64(key.as_bytes())))
    }

    /// Gives `engine` the cached sensitivities of `key`: true on a hit.
    /// A rejected entry is reported on stderr and left to be rebuilt.
    pub fn load(&self, key: &str, engine: &mut Engine) -> Result<bool> {
        let path = self.path(key);
        let (lookup, s) = read_sensitivities(&path, key);
        if lookup == Lookup::Rejected {
            eprintln!(
                "sensitivity cache: {} is stale or corrupt; rebuilding it",
                path.display()
            );
        }
        match s {
            Some(s) => match engine.set_sensitivities(&s) {
                Ok(()) => Ok(true),
                Err(e) => {
                    eprintln!(
                        "sensitivity cache: {} does not fit ({e}); rebuilding it",
                        path.display()
                    );
                    Ok(false)
                }
            },
            None => Ok(false),
        }
    }

    /// Stores the sensitivities of `key`.
    pub fn store(&self, key: &str, s: &Sensitivities) -> Result<()> {
        let path = self.path(key);
        write_atomic(&path, &encode_sensitivities(key, s))
            .with_context(|| format!("sensitivity cache {}", self.dir.display()))
    }
}

fn words(values: &[f32]) -> impl Iterator<Item = u8> + '_ {
    values.iter().flat_map(|v| v.to_le_bytes())
}

/// The file: magic, the key's length and bytes, the whole sensitivity's
/// and the stack's value counts (u64::MAX: no stack), the payload's
/// FNV-1a, then the payload (little-endian f32: whole, then stack).
pub fn encode_sensitivities(key: &str, s: &Sensitivities) -> Vec<u8> {
    let payload: Vec<u8> = words(&s.whole)
        .chain(s.subsets.iter().flat_map(|v| words(v)))
        .collect();
    let mut out = SENSITIVITY_MAGIC.to_vec();
    out.extend((key.len() as u64).to_le_bytes());
    out.extend(key.as_bytes());
    out.extend((s.whole.len() as u64).to_le_bytes());
    out.extend(
        s.subsets
            .as_ref()
            .map_or(u64::MAX, |v| v.len() as u64)
            .to_le_bytes(),
    );
    out.extend(fnv1a64(&payload).to_le_bytes());
    out.extend(payload);
    out
}

/// Reads the entry at `path` for `key`.
pub fn read_sensitivities(path: &Path, key: &str) -> (Lookup, Option<Sensitivities>) {
    let Ok(bytes) = std::fs::read(path) else {
        return (Lookup::Missing, None);
    };
    match decode_sensitivities(&bytes, key) {
        Some(s) => (Lookup::Hit, Some(s)),
        None => (Lookup::Rejected, None),
    }
}

fn decode_sensitivities(bytes: &[u8], key: &str) -> Option<Sensitivities> {
    let mut r = Reader { bytes, at: 0 };
    if r.take(SENSITIVITY_MAGIC.len())? != SENSITIVITY_MAGIC {
        return None;
    }
    let key_len = r.u64()? as usize;
    if r.take(key_len)? != key.as_bytes() {
        return None;
    }
    let whole = r.u64()? as usize;
    let stack = r.u64()?;
    let checksum = r.u64()?;
    let stack = (stack != u64::MAX).then_some(stack as usize);
    let payload = &bytes[r.at..];
    let expected = (whole + stack.unwrap_or(0)).checked_mul(4)?;
    if payload.len() != expected || fnv1a64(payload) != checksum {
        return None;
    }
    let values: Vec<f32> = payload
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let (w, s) = values.split_at(whole);
    Some(Sensitivities {
        whole: w.to_vec(),
        subsets: stack.map(|_| s.to_vec()),
    })
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.at.checked_add(n)?;
        let out = self.bytes.get(self.at..end)?;
        self.at = end;
        Some(out)
    }

    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
}

/// The device's pipeline cache file in `dir` (one per device and driver).
pub fn pipeline_cache_path(dir: &Path, device: &Device) -> PathBuf {
    let d = &device.info;
    let uuid: String = d
        .pipeline_cache_uuid
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    dir.join(format!(
        "pipelines-{:04x}-{:04x}-{uuid}.bin",
        d.vendor_id, d.device_id
    ))
}

/// Merges the stored pipeline cache into `device`'s: what became of it.
pub fn load_pipeline_cache(dir: &Path, device: &Device) -> Result<Lookup> {
    let path = pipeline_cache_path(dir, device);
    let Ok(bytes) = std::fs::read(&path) else {
        return Ok(Lookup::Missing);
    };
    let data = bytes
        .strip_prefix(PIPELINE_MAGIC.as_slice())
        .and_then(|rest| {
            let (len, rest) = rest.split_first_chunk::<8>()?;
            let (sum, data) = rest.split_first_chunk::<8>()?;
            (data.len() as u64 == u64::from_le_bytes(*len)
                && fnv1a64(data) == u64::from_le_bytes(*sum))
            .then_some(data)
        });
    match data {
        Some(data) if device.merge_pipeline_cache(data)? => Ok(Lookup::Hit),
        _ => {
            eprintln!(
                "pipeline cache: {} is stale or corrupt; rebuilding it",
                path.display()
            );
            Ok(Lookup::Rejected)
        }
    }
}

/// Stores `device`'s pipeline cache.
pub fn store_pipeline_cache(dir: &Path, device: &Device) -> Result<()> {
    let data = device.pipeline_cache_data()?;
    let mut out = PIPELINE_MAGIC.to_vec();
    out.extend((data.len() as u64).to_le_bytes());
    out.extend(fnv1a64(&data).to_le_bytes());
    out.extend(&data);
    write_atomic(&pipeline_cache_path(dir, device), &out)
        .with_context(|| format!("pipeline cache {}", dir.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Sensitivities {
        Sensitivities {
            whole: vec![1.0, 2.5, 0.0, 7.0],
            subsets: Some(vec![0.5, 1.5, 0.0, 3.0, 0.5, 1.0, 0.0, 4.0]),
        }
    }

    #[test]
    fn an_entry_reads_back_only_for_its_key_whole_and_unchanged() {
        let s = sample();
        let bytes = encode_sensitivities("key a", &s);
        assert_eq!(decode_sensitivities(&bytes, "key a"), Some(s.clone()));
        // Another key (a collision of the file name) is not this entry.
        assert_eq!(decode_sensitivities(&bytes, "key b"), None);
        // Truncated anywhere: rejected.
        for n in [0, 5, 20, bytes.len() - 1] {
            assert_eq!(decode_sensitivities(&bytes[..n], "key a"), None, "{n}");
        }
        // One flipped bit in the payload fails the checksum.
        let mut flipped = bytes.clone();
        *flipped.last_mut().unwrap() ^= 1;
        assert_eq!(decode_sensitivities(&flipped, "key a"), None);
        // Without a stack.
        let s = Sensitivities {
            subsets: None,
            ..sample()
        };
        let bytes = encode_sensitivities("k", &s);
        assert_eq!(decode_sensitivities(&bytes, "k"), Some(s));
    }
}
