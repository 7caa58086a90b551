//! Raw + JSON files: `NAME.raw` (little-endian f32, C order) with `NAME.json`
//! beside it.
//!
//! Projections: `{"kind": "projections", "shape": [M, Nv, Nu], "angles": [...],
//! "pixel_size": [du, dv], "center_offset": [u, v]}` (`center_offset` optional).
//! Volumes: `{"kind": "volume", "lattice": "cc" | "bcc", "shape": [Nz, Ny, Nx],
//! "spacing": h or a, "origin": [x, y, z]}`, where `origin` is the world
//! position of texel (0, 0, 0). Writers add `"description"` and, for
//! reconstructions, the run's settings under `"vkem"`; readers ignore fields
//! they do not know.
//!
//! Every file is written under a temporary name and renamed into place, so
//! an interrupted run never leaves a half-written file under the final name.

use crate::geometry::ParallelBeam;
use crate::lattice::{Lattice, LatticeKind};
use anyhow::{anyhow, bail, ensure, Context as _, Result};
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};

/// Largest number of values one file may declare (2^31 floats, 8 GiB).
const MAX_VALUES: u64 = 1 << 31;

/// `NAME` + `suffix` for a path given as NAME, NAME.raw or NAME.json; other
/// dots in the name are kept (`run-0.5` stays `run-0.5`).
pub fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let base = match path.extension().and_then(|e| e.to_str()) {
        Some("raw") | Some("json") => path.with_extension(""),
        _ => path.to_path_buf(),
    };
    let mut s = base.into_os_string();
    s.push(suffix);
    PathBuf::from(s)
}

/// `(NAME.raw, NAME.json)` for a path given as NAME, NAME.raw or NAME.json.
pub fn pair_paths(path: &Path) -> (PathBuf, PathBuf) {
    (sibling(path, ".raw"), sibling(path, ".json"))
}

fn read_header(json_path: &Path, kind: &str) -> Result<Map<String, Value>> {
    let text = std::fs::read_to_string(json_path)
        .with_context(|| format!("cannot read {}", json_path.display()))?;
    let value: Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not valid JSON", json_path.display()))?;
    let Value::Object(map) = value else {
        bail!("{}: expected a JSON object", json_path.display());
    };
    let found = map.get("kind").and_then(Value::as_str);
    ensure!(
        found == Some(kind),
        "{}: field \"kind\" must be {kind:?}, found {}",
        json_path.display(),
        map.get("kind")
            .map_or("nothing".to_string(), |v| v.to_string())
    );
    Ok(map)
}

struct Fields<'a> {
    file: &'a Path,
    map: &'a Map<String, Value>,
}

impl Fields<'_> {
    fn get(&self, name: &str) -> Result<&Value> {
        self.map
            .get(name)
            .ok_or_else(|| anyhow!("{}: missing field {name:?}", self.file.display()))
    }

    fn number(&self, name: &str, v: &Value) -> Result<f64> {
        let x = v.as_f64().ok_or_else(|| {
            anyhow!(
                "{}: field {name:?}: expected a number, found {v}",
                self.file.display()
            )
        })?;
        ensure!(
            x.is_finite(),
            "{}: field {name:?}: {x} is not finite",
            self.file.display()
        );
        Ok(x)
    }

    fn numbers(&self, name: &str, len: Option<usize>) -> Result<Vec<f64>> {
        let v = self.get(name)?;
        let arr = v.as_array().ok_or_else(|| {
            anyhow!(
                "{}: field {name:?}: expected an array, found {v}",
                self.file.display()
            )
        })?;
        if let Some(n) = len {
            ensure!(
                arr.len() == n,
                "{}: field {name:?}: expected {n} numbers, found {}",
                self.file.display(),
                arr.len()
            );
        }
        arr.iter()
            .enumerate()
            .map(|(i, x)| self.number(&format!("{name}[{i}]"), x))
            .collect()
    }

    fn shape(&self) -> Result<[u32; 3]> {
        let v = self.numbers("shape", Some(3))?;
        let mut out = [0u32; 3];
        for (i, x) in v.iter().enumerate() {
            ensure!(
                *x >= 1.0 && x.fract() == 0.0 && *x <= f64::from(u32::MAX),
                "{}: field \"shape\"[{i}] = {x}: expected a positive integer",
                self.file.display()
            );
            out[i] = *x as u32;
        }
        let count: u64 = out.iter().map(|&n| u64::from(n)).product();
        ensure!(
            count <= MAX_VALUES,
            "{}: field \"shape\" {out:?} declares {count} values (limit {MAX_VALUES})",
            self.file.display()
        );
        Ok(out)
    }
}

/// Reads the f32 data of `raw_path`, which must hold exactly `count` values,
/// all finite.
fn read_data(raw_path: &Path, count: usize) -> Result<Vec<f32>> {
    let meta = std::fs::metadata(raw_path)
        .with_context(|| format!("cannot read {}", raw_path.display()))?;
    let expected = count as u64 * 4;
    ensure!(
        meta.len() == expected,
        "{}: holds {} bytes but the header's shape needs {expected} ({count} f32 values)",
        raw_path.display(),
        meta.len()
    );
    let bytes =
        std::fs::read(raw_path).with_context(|| format!("cannot read {}", raw_path.display()))?;
    let data: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let bad = data.iter().filter(|v| !v.is_finite()).count();
    if bad > 0 {
        let first = data.iter().position(|v| !v.is_finite()).unwrap_or(0);
        bail!(
            "{}: {bad} values are NaN or infinite; the first is {} at index {first}",
            raw_path.display(),
            data[first]
        );
    }
    Ok(data)
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".tmp-{}", std::process::id()));
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| {
        let _ = std::fs::remove_file(&tmp);
        format!("cannot rename {} to {}", tmp.display(), path.display())
    })
}

fn write_pair(path: &Path, header: Value, data: &[f32]) -> Result<(PathBuf, PathBuf)> {
    let (raw, json_path) = pair_paths(path);
    let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
    write_atomic(&raw, &bytes)?;
    let text = serde_json::to_string_pretty(&header)? + "\n";
    write_atomic(&json_path, text.as_bytes())?;
    Ok((raw, json_path))
}

/// Reads a projection stack.
pub fn read_projections(path: &Path) -> Result<(ParallelBeam, Vec<f32>)> {
    let (raw, json_path) = pair_paths(path);
    let map = read_header(&json_path, "projections")?;
    let f = Fields {
        file: &json_path,
        map: &map,
    };
    let [m, nv, nu] = f.shape()?;
    let angles = f.numbers("angles", None)?;
    ensure!(
        !angles.is_empty(),
        "{}: field \"angles\" is empty: at least one angle is needed",
        json_path.display()
    );
    ensure!(
        angles.len() == m as usize,
        "{}: field \"angles\" has {} entries but \"shape\"[0] = {m}",
        json_path.display(),
        angles.len()
    );
    let ps = f.numbers("pixel_size", Some(2))?;
    for (i, v) in ps.iter().enumerate() {
        ensure!(
            *v > 0.0,
            "{}: field \"pixel_size\"[{i}] = {v}: must be positive",
            json_path.display()
        );
    }
    let offset = if map.contains_key("center_offset") {
        let o = f.numbers("center_offset", Some(2))?;
        [o[0], o[1]]
    } else {
        [0.0, 0.0]
    };
    let geometry = ParallelBeam {
        angles,
        nu,
        nv,
        pixel_size: [ps[0], ps[1]],
        center_offset: offset,
    };
    geometry
        .validate()
        .with_context(|| format!("{}", json_path.display()))?;
    let data = read_data(&raw, geometry.len())?;
    if let Some(i) = data.iter().position(|&v| v < 0.0) {
        let n = data.iter().filter(|&&v| v < 0.0).count();
        bail!(
            "{}: {n} values are negative (emission data are counts); the first is {} at index {i}",
            raw.display(),
            data[i]
        );
    }
    Ok((geometry, data))
}

/// Writes a projection stack; returns the paths written.
/// `extra` fields (simulation settings, realised PSNR) go under `"vkem"`.
pub fn write_projections(
    path: &Path,
    geometry: &ParallelBeam,
    data: &[f32],
    description: &str,
    extra: Option<Value>,
) -> Result<(PathBuf, PathBuf)> {
    ensure!(data.len() == geometry.len(), "projection data size");
    let mut header = json!({
        "kind": "projections",
        "shape": [geometry.angles.len(), geometry.nv, geometry.nu],
        "angles": geometry.angles,
        "pixel_size": geometry.pixel_size,
        "center_offset": geometry.center_offset,
        "description": description,
    });
    merge_extra(&mut header, extra);
    write_pair(path, header, data)
}

fn merge_extra(header: &mut Value, extra: Option<Value>) {
    if let (Some(Value::Object(extra)), Value::Object(h)) = (extra, header) {
        h.insert("vkem".into(), Value::Object(extra));
    }
}

/// The `"vkem"` object of a sidecar, if any (simulation or run settings).
pub fn read_extra(path: &Path) -> Result<Option<Value>> {
    let (_, json_path) = pair_paths(path);
    let text = std::fs::read_to_string(&json_path)
        .with_context(|| format!("cannot read {}", json_path.display()))?;
    let value: Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not valid JSON", json_path.display()))?;
    Ok(value.get("vkem").cloned())
}

/// Reads a volume and its lattice.
pub fn read_volume(path: &Path) -> Result<(Lattice, Vec<f32>)> {
    let (raw, json_path) = pair_paths(path);
    let map = read_header(&json_path, "volume")?;
    let f = Fields {
        file: &json_path,
        map: &map,
    };
    let kind = match f.get("lattice")?.as_str() {
        Some(s) => LatticeKind::parse(s)
            .with_context(|| format!("{}: field \"lattice\"", json_path.display()))?,
        None => bail!(
            "{}: field \"lattice\" must be \"cc\" or \"bcc\"",
            json_path.display()
        ),
    };
    let [nz, ny, nx] = f.shape()?;
    let spacing = f.number("spacing", f.get("spacing")?)?;
    ensure!(
        spacing > 0.0,
        "{}: field \"spacing\" = {spacing}: must be positive",
        json_path.display()
    );
    let o = f.numbers("origin", Some(3))?;
    let lattice = Lattice {
        kind,
        dims: [nx, ny, nz],
        spacing,
        origin: [o[0], o[1], o[2]],
    };
    let data = read_data(&raw, lattice.len())?;
    Ok((lattice, data))
}

/// Writes a volume; `extra` fields are merged into the header.
pub fn write_volume(
    path: &Path,
    lattice: &Lattice,
    data: &[f32],
    description: &str,
    extra: Option<Value>,
) -> Result<(PathBuf, PathBuf)> {
    ensure!(data.len() == lattice.len(), "volume data size");
    let [nx, ny, nz] = lattice.dims;
    let mut header = json!({
        "kind": "volume",
        "lattice": lattice.kind.name(),
        "shape": [nz, ny, nx],
        "spacing": lattice.spacing,
        "origin": lattice.origin,
        "description": description,
    });
    merge_extra(&mut header, extra);
    write_pair(path, header, data)
}
