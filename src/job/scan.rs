//! A scanner's projections as they come: a vkem projection file, whose
//! geometry the command line may override, or a multi-page TIFF or a
//! folder of one TIFF per angle, whose geometry the command line gives
//! (`--angles`, `--pixel-size`, `--center-offset`, with `auto` estimating
//! the rotation axis from opposite projections).

use crate::io::dicom::NmProjections;
use crate::io::NegativeData;
use crate::model::axis::{estimate_center_offset, AxisEstimate};
use crate::model::geometry::ParallelBeam;
use crate::model::vectors::{Resolved, ViewVectors};
use anyhow::{anyhow, bail, ensure, Context as _, Result};
use clap::Args;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The geometry's overrides; in a manifest or Python's keywords the same
/// names, with a number or a list where the command line takes text.
#[derive(Args, Clone, Debug, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", default)]
pub struct GeometryArgs {
    /// The projections' angles, overriding the sidecar's (needed for a
    /// TIFF stack or folder): a count over 360 degrees (`400`), a
    /// comma-separated list of degrees (`0,0.9,1.8`; one angle: `5,`), or
    /// a file of degrees (whitespace, comma or line separated).
    #[arg(long)]
    #[serde(deserialize_with = "super::request::text_of_value", default)]
    pub angles: Option<String>,
    /// Detector pixel size `du[,dv]` (world units), overriding the
    /// sidecar's. Default for TIFF input: 1 (world units are pixels).
    #[arg(long, value_delimiter = ',')]
    #[serde(deserialize_with = "super::request::list_of_value", default)]
    pub pixel_size: Option<Vec<f64>>,
    /// Detector offset `u[,v]` of the rotation axis (world units),
    /// overriding the sidecar's; `auto` (or `auto,v`) estimates u from
    /// projections 180 degrees apart.
    #[arg(long, allow_hyphen_values = true)]
    #[serde(deserialize_with = "super::request::text_of_value", default)]
    pub center_offset: Option<String>,
    /// The photopeak of a DICOM NM file with several energy windows: its
    /// number (1-based, as the file's Energy Window Vector counts) or its
    /// name. Default: the only window, else the widest.
    #[arg(long)]
    #[serde(deserialize_with = "super::request::text_of_value", default)]
    pub energy_window: Option<String>,
    /// Per-view geometry: a text file of one line per view, the 12 numbers
    /// of ASTRA's parallel3d_vec (ray direction, detector centre, pixel
    /// step along u, along v), replacing the angles, pixel size and centre
    /// offset. Today's engine runs the sets that are a circular orbit about
    /// z with one centre offset; others are refused naming the view.
    #[arg(long = "geometry", value_name = "FILE")]
    #[serde(rename = "geometry", default)]
    pub vectors: Option<PathBuf>,
}

/// The angles `--angles` gives, in radians.
pub fn parse_angles(text: &str) -> Result<Vec<f64>> {
    let path = Path::new(text);
    let (words, what): (Vec<String>, String) = if !text.contains(',') && path.is_file() {
        let content = std::fs::read_to_string(path)
            .with_context(|| format!("--angles {text}: cannot read"))?;
        (
            content
                .split(|c: char| c == ',' || c.is_whitespace())
                .filter(|w| !w.is_empty())
                .map(str::to_owned)
                .collect(),
            format!("--angles file {text}"),
        )
    } else if !text.contains(',') {
        let n: u32 = text.trim().parse().map_err(|_| {
            anyhow!(
                "--angles {text:?}: expected a count, a comma-separated list of degrees or a file"
            )
        })?;
        ensure!(n > 0, "--angles 0: at least one angle is needed");
        return Ok(ParallelBeam::full_circle(n));
    } else {
        // A trailing comma is allowed: `5,` is the list of one angle.
        (
            text.split(',')
                .map(|w| w.trim().to_owned())
                .filter(|w| !w.is_empty())
                .collect(),
            format!("--angles {text:?}"),
        )
    };
    let degrees: Vec<f64> = words
        .iter()
        .enumerate()
        .map(|(i, w)| {
            w.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| anyhow!("{what}: entry {i}, {w:?}, is not a number of degrees"))
        })
        .collect::<Result<_>>()?;
    ensure!(!degrees.is_empty(), "{what}: no angles");
    Ok(degrees.iter().map(|d| d.to_radians()).collect())
}

/// What `--center-offset` asks for: offsets, with u to be estimated.
fn parse_offset(text: &str) -> Result<(Option<f64>, Option<f64>)> {
    // A trailing comma is allowed, as in a list of one angle.
    let parts: Vec<&str> = text
        .split(',')
        .map(str::trim)
        .filter(|p| !p.is_empty())
        .collect();
    ensure!(
        (1..=2).contains(&parts.len()),
        "--center-offset {text:?}: expected u, u,v, auto or auto,v"
    );
    let number = |w: &str| -> Result<f64> {
        w.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| anyhow!("--center-offset {text:?}: {w:?} is not a number"))
    };
    let u = if parts[0] == "auto" {
        None
    } else {
        Some(number(parts[0])?)
    };
    let v = parts.get(1).map(|w| number(w)).transpose()?;
    Ok((u, v))
}

/// Projections read for a reconstruction: geometry, values, how many
/// negative values were clamped, the files read, and the axis estimate
/// when `--center-offset auto` made one.
pub struct ScanInput {
    pub geometry: ParallelBeam,
    pub data: Vec<f32>,
    pub clamped: u64,
    pub files: Vec<PathBuf>,
    pub axis: Option<AxisEstimate>,
    /// A DICOM NM file's acquisition (every window's counts, the orbit)
    /// and the photopeak chosen (0-based): what the TEW estimate and the
    /// collimator's orbit read.
    pub camera: Option<(crate::io::dicom::NmProjections, usize)>,
    /// `--geometry`'s rays run against vkem's e_d (ASTRA's convention):
    /// the detector's side is unknown to the attenuation and collimator.
    pub rays_reversed: bool,
    /// `--geometry`'s views where they are not a circular orbit (per-view
    /// shifts, a tilted axis, free vectors): `geometry` is then their
    /// nominal orbit ([`ViewVectors::nominal`]), and the sampling takes
    /// the views ([`crate::model::geometry::Sampling::with_views`]); with
    /// why the circular orbit did not hold them.
    pub views: Option<(ViewVectors, String)>,
}

/// Whether `path` is a scanner's TIFF stack or folder of TIFFs (no
/// vkem sidecar beside it), whose values carry no geometry.
pub fn is_image_stack(path: &Path) -> bool {
    !crate::io::sibling(path, ".json").exists()
        && (path.is_dir() || crate::io::tiff::is_tiff_path(path))
}

/// Reads `path` with `geometry`'s overrides.
pub fn read_scan(path: &Path, negatives: NegativeData, g: &GeometryArgs) -> Result<ScanInput> {
    read_scan_with(path, negatives, g, true)
}

/// As [`read_scan`]; without `values`, the geometry alone for vkem's
/// files (the data file is not read, `data` is empty, and
/// `--center-offset auto`, which needs the data, keeps the sidecar's
/// offset): what a memory plan needs. An image stack is read whole
/// either way (its shape is its pages').
pub fn read_scan_with(
    path: &Path,
    negatives: NegativeData,
    g: &GeometryArgs,
    values: bool,
) -> Result<ScanInput> {
    let images = is_image_stack(path);
    let dicom = crate::io::dicom::is_dicom(path);
    let interfile = crate::io::interfile::is_projection_header(path);
    ensure!(
        dicom || g.energy_window.is_none(),
        "--energy-window chooses among a DICOM NM file's windows; {} is not one",
        path.display()
    );
    let angles = g.angles.as_deref().map(parse_angles).transpose()?;
    let mut camera = None;
    let (mut geometry, mut data, mut clamped, files) = if dicom {
        let nm = crate::io::dicom::read_nm(path, values)?;
        let peak = nm.window(g.energy_window.as_deref())?;
        let geometry = nm.geometry.clone();
        let data = nm.counts.get(peak).cloned().unwrap_or_default();
        camera = Some((nm, peak));
        (geometry, data, 0, vec![path.to_path_buf()])
    } else if interfile {
        let spect = crate::io::interfile::read_projections(path, values)?;
        let files = vec![path.to_path_buf(), spect.data_file];
        (spect.geometry, spect.data, 0, files)
    } else if images {
        let ([nu, nv, m], data) = crate::io::tiff::read_projection_images(path)?;
        ensure!(
            angles.is_some(),
            "{}: TIFF projections carry no geometry: give --angles (and --pixel-size, \
             --center-offset)",
            path.display()
        );
        // The angles are set below; until then one per projection.
        let geometry = ParallelBeam {
            angles: vec![0.0; m as usize],
            nu,
            nv,
            pixel_size: [1.0, 1.0],
            center_offset: [0.0, 0.0],
        };
        (geometry, data, 0, vec![path.to_path_buf()])
    } else {
        let (geometry, data, clamped) = if values {
            crate::io::read_projections_with(path, negatives)?
        } else {
            (crate::io::read_projection_geometry(path)?, Vec::new(), 0)
        };
        let (raw, json) = crate::io::input_paths(path)?;
        (geometry, data, clamped, vec![raw, json])
    };
    if let Some(angles) = angles {
        ensure!(
            angles.len() == geometry.angles.len(),
            "--angles gives {} angles but {} holds {} projections",
            angles.len(),
            path.display(),
            geometry.angles.len()
        );
        geometry.angles = angles;
    }
    if let Some(p) = &g.pixel_size {
        ensure!(
            (1..=2).contains(&p.len()) && p.iter().all(|&v| v.is_finite() && v > 0.0),
            "--pixel-size {p:?}: one or two positive numbers (du or du,dv)"
        );
        geometry.pixel_size = [p[0], *p.get(1).unwrap_or(&p[0])];
    }
    let mut rays_reversed = false;
    let mut views = None;
    if let Some(file) = &g.vectors {
        ensure!(
            g.angles.is_none() && g.pixel_size.is_none() && g.center_offset.is_none(),
            "--geometry {} gives every view's geometry: not with --angles, --pixel-size or \
             --center-offset",
            file.display()
        );
        let vectors = ViewVectors::read(file)?;
        ensure!(
            vectors.views.len() == geometry.angles.len(),
            "--geometry {}: {} views, but {} holds {} projections",
            file.display(),
            vectors.views.len(),
            path.display(),
            geometry.angles.len()
        );
        let resolved = vectors
            .resolve(geometry.nu, geometry.nv)
            .map_err(|e| anyhow!("--geometry {}: {e:#}", file.display()))?;
        match resolved {
            Resolved::Circular(found) => {
                geometry = found.geometry;
                rays_reversed = found.rays_reversed;
            }
            // Not a circular orbit: the engine runs the views as they are.
            Resolved::PerView {
                geometry: nominal,
                why,
            } => {
                geometry = nominal;
                views = Some((vectors, why));
            }
        }
    }
    let mut axis = None;
    if let Some(text) = &g.center_offset {
        let (u, v) = parse_offset(text)?;
        if let Some(v) = v {
            geometry.center_offset[1] = v;
        }
        match u {
            Some(u) => geometry.center_offset[0] = u,
            None if data.is_empty() => {}
            None => {
                let estimate = estimate_center_offset(&geometry, &data)?;
                geometry.center_offset[0] = estimate.offset_u;
                axis = Some(estimate);
            }
        }
    }
    geometry
        .validate()
        .with_context(|| format!("{}: the geometry", path.display()))?;
    if images || dicom || interfile {
        if let Some(i) = data.iter().position(|&v| !v.is_finite()) {
            bail!(
                "{}: value {} at index {i} is not finite",
                path.display(),
                data[i]
            );
        }
        let negative = data.iter().filter(|&&v| v < 0.0).count() as u64;
        if negative > 0 {
            ensure!(
                negatives == NegativeData::Clamp,
                "{}: {negative} values are negative (emission data are counts); \
                 --clamp-negative sets them to 0",
                path.display()
            );
            for v in data.iter_mut().filter(|v| **v < 0.0) {
                *v = 0.0;
            }
            clamped = negative;
        }
    }
    Ok(ScanInput {
        geometry,
        data,
        clamped,
        files,
        axis,
        camera,
        rays_reversed,
        views,
    })
}

/// One line on a camera's file: heads, views, the orbit and the windows.
pub fn describe_camera(nm: &NmProjections, peak: usize) -> String {
    let mut heads = nm.heads.clone();
    heads.dedup();
    let orbit = match &nm.radii {
        Some(r) if r.iter().all(|&x| x == r[0]) => format!("a circular orbit of {} mm", r[0]),
        Some(r) => format!(
            "a non-circular orbit of {:.1} to {:.1} mm",
            r.iter().copied().fold(f64::INFINITY, f64::min),
            r.iter().copied().fold(0.0, f64::max)
        ),
        None => "no Radial Position".into(),
    };
    format!(
        "{}: DICOM NM, {} views from {} head{} ({} x {} pixels of {} x {} mm), {orbit}; \
         photopeak {} of {}",
        nm.file.display(),
        nm.geometry.angles.len(),
        heads.len(),
        if heads.len() == 1 { "" } else { "s" },
        nm.geometry.nu,
        nm.geometry.nv,
        nm.geometry.pixel_size[0],
        nm.geometry.pixel_size[1],
        nm.windows[peak].describe(peak + 1),
        nm.window_list()
    )
}

/// What the output's sidecar records of a camera's file.
pub fn camera_record(nm: &NmProjections, peak: usize) -> serde_json::Value {
    serde_json::json!({
        "format": "dicom-nm",
        "energy_window": peak + 1,
        "energy_window_name": nm.windows[peak].name,
        "detector_angles_deg": nm.detector_angles,
        "heads": nm.heads,
        "radii_mm": nm.radii,
        "rescale": nm.rescale,
        "patient_position": nm.patient_position,
        "convention": "theta = 180 deg - DICOM detector angle; frames turned by 180 deg; \
                       world = patient RAS+ in mm",
    })
}

/// The background `--scatter` asks for (`tew`, `tew:L,U`) from a camera's
/// windows; `None` where the estimate is 0 everywhere (the plain model),
/// said.
pub fn scatter_estimate(
    spec: &str,
    camera: Option<&(NmProjections, usize)>,
    path: &Path,
    say: &dyn Fn(String),
) -> Result<Option<Vec<f32>>> {
    let Some((nm, peak)) = camera else {
        bail!(
            "--scatter {spec}: the scatter windows come from a DICOM NM file; {} is not one \
             (give --background FILE)",
            path.display()
        );
    };
    let peak = *peak;
    let (lower, upper) = match spec.trim() {
        "tew" => nm.scatter_windows(peak),
        s => {
            let Some(list) = s.strip_prefix("tew:") else {
                bail!("--scatter {spec}: expected tew or tew:L,U");
            };
            let parts: Vec<&str> = list.split(',').collect();
            ensure!(
                parts.len() == 2,
                "--scatter {spec}: expected tew:L,U (a side may be empty: tew:L, or tew:,U)"
            );
            let pick = |p: &str| -> Result<Option<usize>> {
                if p.trim().is_empty() {
                    return Ok(None);
                }
                let w = nm
                    .window(Some(p))
                    .map_err(|e| anyhow!("--scatter {spec}: {e:#}"))?;
                ensure!(
                    w != peak,
                    "--scatter {spec}: window {} is the photopeak",
                    w + 1
                );
                Ok(Some(w))
            };
            (pick(parts[0])?, pick(parts[1])?)
        }
    };
    if nm.counts.is_empty() {
        // A memory plan: the pixels were not read.
        return Ok(None);
    }
    let b = nm
        .tew(peak, lower, upper)
        .map_err(|e| anyhow!("--scatter {spec}: {e:#}"))?;
    let name = |w: Option<usize>| w.map_or("none".to_string(), |w| nm.windows[w].describe(w + 1));
    let total: f64 = b.iter().map(|&v| f64::from(v)).sum();
    let counts: f64 = nm.counts[peak].iter().map(|&v| f64::from(v)).sum();
    say(format!(
        "--scatter {spec}: triple-energy-window estimate from {} below and {} above: {:.1}% of \
         the photopeak's counts",
        name(lower),
        name(upper),
        if counts > 0.0 {
            100.0 * total / counts
        } else {
            0.0
        }
    ));
    Ok(b.iter().any(|&v| v != 0.0).then_some(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_are_a_count_a_list_or_a_file_of_degrees() {
        assert_eq!(parse_angles("4").unwrap(), ParallelBeam::full_circle(4));
        let list = parse_angles("0, 90,180").unwrap();
        assert_eq!(list, [0.0, 90f64.to_radians(), 180f64.to_radians()]);
        let dir = std::env::temp_dir().join(format!("vkem-angles-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("angles.txt");
        std::fs::write(&file, "0\n45.5\n  91 \n").unwrap();
        assert_eq!(
            parse_angles(file.to_str().unwrap()).unwrap(),
            [0.0, 45.5f64.to_radians(), 91f64.to_radians()]
        );
        std::fs::write(&file, "0\nforty\n").unwrap();
        let e = parse_angles(file.to_str().unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("entry 1") && e.contains("forty"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(parse_angles("0").is_err());
        assert!(parse_angles("x").is_err());
        assert_eq!(parse_angles("5,").unwrap(), [5f64.to_radians()]);
        assert_eq!(parse_offset("auto").unwrap(), (None, None));
        assert_eq!(parse_offset("auto,0.5").unwrap(), (None, Some(0.5)));
        assert_eq!(parse_offset("-1.5").unwrap(), (Some(-1.5), None));
        assert!(parse_offset("a,b").is_err());
    }
}
