//! `vkem.read` and `vkem.write`: volumes and projection stacks in every
//! format vkem knows, with their lattice or geometry.

use super::*;
use std::path::Path;

/// Reads a volume or a projection stack in any format vkem knows (its own
/// NAME.raw/.tif/.slices/.exr with NAME.json; NIfTI-1 .nii/.nii.gz,
/// MetaImage .mha/.mhd, Interfile .hv volumes and .hs SPECT projections;
/// a camera's DICOM NM file). Returns the array and a
/// dict: {"kind": "volume", "lattice": Lattice} or {"kind":
/// "projections", "geometry": Geometry, and "radii" where the file gives
/// the orbit's per-view radii}. For DICOM NM the array is the
/// photopeak's counts (`energy_window`: number or name, default the only
/// or the widest window), and the dict adds "camera" (the windows, heads,
/// DICOM detector angles, radii, rescale) and, with `scatter="tew"` or
/// `"tew:L,U"`, "scatter": the triple-energy-window estimate.
#[pyfunction]
#[pyo3(signature = (path, energy_window = None, scatter = None))]
pub(crate) fn read<'py>(
    py: Python<'py>,
    path: PathBuf,
    energy_window: Option<Bound<'py, PyAny>>,
    scatter: Option<String>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
    let meta = PyDict::new(py);
    if vkem::io::dicom::is_dicom(&path) {
        let window = energy_window
            .map(|w| w.str().map(|s| s.to_string()))
            .transpose()?;
        let args = vkem::job::scan::GeometryArgs {
            energy_window: window,
            ..Default::default()
        };
        let (scan, background) = py
            .detach(|| -> anyhow::Result<_> {
                let scan =
                    vkem::job::scan::read_scan(&path, vkem::io::NegativeData::Reject, &args)?;
                let background = match &scatter {
                    Some(spec) => Some(
                        vkem::job::scan::scatter_estimate(
                            spec,
                            scan.camera.as_ref(),
                            &path,
                            &|_| {},
                        )?
                        .unwrap_or_else(|| vec![0.0; scan.data.len()]),
                    ),
                    None => None,
                };
                Ok((scan, background))
            })
            .map_err(py_error)?;
        let shape = projection_shape(&scan.geometry);
        let (nm, peak) = scan.camera.expect("a DICOM file's camera");
        let camera = pythonize_json(py, &vkem::job::scan::camera_record(&nm, peak))?;
        let windows = pythonize_json(
            py,
            &serde_json::json!(nm
                .windows
                .iter()
                .map(|w| serde_json::json!({
                    "name": w.name,
                    "lower_kev": w.lower_kev,
                    "upper_kev": w.upper_kev,
                }))
                .collect::<Vec<_>>()),
        )?;
        camera.cast::<PyDict>()?.set_item("windows", windows)?;
        if let Some(b) = background {
            meta.set_item("scatter", array_of(py, b, &shape)?)?;
        }
        let a = array_of(py, scan.data, &shape)?;
        meta.set_item("kind", "projections")?;
        meta.set_item(
            "geometry",
            Geometry {
                inner: scan.geometry,
                views: None,
            },
        )?;
        meta.set_item("camera", camera)?;
        return Ok((a, meta));
    }
    if energy_window.is_some() || scatter.is_some() {
        return Err(PyValueError::new_err(format!(
            "{}: energy_window and scatter are for a DICOM NM file",
            path.display()
        )));
    }
    let file = py.detach(|| vkem::io::read_any(&path)).map_err(py_error)?;
    let array = match file {
        vkem::io::DataFile::Volume(lattice, data) => {
            let l = Lattice { inner: lattice };
            let a = array_of(py, data, &l.shape_of())?;
            meta.set_item("kind", "volume")?;
            meta.set_item("lattice", l)?;
            a
        }
        vkem::io::DataFile::Projections(geometry, data) => {
            let a = array_of(py, data, &projection_shape(&geometry))?;
            meta.set_item("kind", "projections")?;
            meta.set_item(
                "geometry",
                Geometry {
                    inner: geometry,
                    views: None,
                },
            )?;
            // The orbit's per-view radii, where the file gives them.
            if let Some(radii) = vkem::io::read_orbit_radii(&path).map_err(py_error)? {
                meta.set_item("radii", radii)?;
            }
            a
        }
    };
    Ok((array, meta))
}

/// A JSON value as the Python object `json.loads` would give.
fn pythonize_json<'py>(py: Python<'py>, value: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    let json = py.import("json")?;
    json.call_method1("loads", (value.to_string(),))
}

/// Writes a volume (`meta` a Lattice, or a dict with "lattice") or a
/// projection stack (a Geometry, or a dict with "geometry"); the format
/// follows the path's extension as on the command line (`.hs`: Interfile
/// SPECT projections, evenly spaced angles). An existing file
/// is refused unless `overwrite`. Returns the paths written.
#[pyfunction]
#[pyo3(signature = (path, array, meta, description = "written by vkem's Python bindings", overwrite = false))]
pub(crate) fn write(
    py: Python<'_>,
    path: PathBuf,
    array: &Bound<'_, PyAny>,
    meta: &Bound<'_, PyAny>,
    description: &str,
    overwrite: bool,
) -> PyResult<Vec<PathBuf>> {
    let pick = |key: &str| -> Option<Bound<'_, PyAny>> {
        if let Ok(d) = meta.cast::<PyDict>() {
            d.get_item(key).ok().flatten()
        } else {
            Some(meta.clone())
        }
    };
    let lattice = pick("lattice").and_then(|l| l.extract::<Lattice>().ok());
    let geometry = pick("geometry").and_then(|g| g.extract::<Geometry>().ok());
    let medical = vkem::io::medical::MedicalFormat::of_path(&path).is_some();
    let stir_projections = vkem::io::interfile::is_projection_header(&path);
    let planned: Vec<PathBuf> = if medical {
        vec![path.clone()]
    } else if stir_projections {
        vec![path.clone(), path.with_extension("s")]
    } else {
        let (a, b) = vkem::io::output_paths(&path);
        vec![a, b]
    };
    let paths: Vec<&Path> = planned.iter().map(PathBuf::as_path).collect();
    vkem::io::refuse_existing(&paths, overwrite, "pass overwrite=True").map_err(py_error)?;
    let written = match (lattice, geometry) {
        (Some(l), _) => {
            let values = values_of(py, array, "array", &l.shape_of())?;
            if medical {
                vkem::io::medical::write_viewer_volume(&path, &l.inner, &values, description)
            } else {
                vkem::io::write_volume(&path, &l.inner, &values, description, None)
                    .map(|(a, b)| vec![a, b])
            }
        }
        (None, Some(g)) => {
            if medical {
                return Err(PyValueError::new_err(format!(
                    "{}: viewer formats hold volumes, not projections",
                    path.display()
                )));
            }
            let values = values_of(py, array, "array", &projection_shape(&g.inner))?;
            if stir_projections {
                vkem::io::interfile::write_projections(&path, &g.inner, &values, None, description)
            } else {
                vkem::io::write_projections(&path, &g.inner, &values, description, None)
                    .map(|(a, b)| vec![a, b])
            }
        }
        (None, None) => {
            return Err(PyValueError::new_err(
                "meta: expected a Lattice, a Geometry, or a dict with \"lattice\" or \"geometry\"",
            ))
        }
    };
    written.map_err(py_error)
}
