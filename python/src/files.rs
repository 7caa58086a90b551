//! `vkem.read` and `vkem.write`: volumes and projection stacks in every
//! format vkem knows, with their lattice or geometry.

use super::*;
use std::path::Path;

/// Reads a volume or a projection stack in any format vkem knows (its own
/// NAME.raw/.tif/.slices/.exr with NAME.json; NIfTI-1 .nii/.nii.gz,
/// MetaImage .mha/.mhd). Returns the array and a dict: {"kind":
/// "volume", "lattice": Lattice} or {"kind": "projections", "geometry":
/// Geometry}.
#[pyfunction]
pub(crate) fn read<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
    let file = py.detach(|| vkem::io::read_any(&path)).map_err(py_error)?;
    let meta = PyDict::new(py);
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
            meta.set_item("geometry", Geometry { inner: geometry })?;
            a
        }
    };
    Ok((array, meta))
}

/// Writes a volume (`meta` a Lattice, or a dict with "lattice") or a
/// projection stack (a Geometry, or a dict with "geometry"); the format
/// follows the path's extension as on the command line. An existing file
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
    let planned: Vec<PathBuf> = if medical {
        vec![path.clone()]
    } else {
        let (a, b) = vkem::io::output_paths(&path);
        vec![a, b]
    };
    let paths: Vec<&Path> = planned.iter().map(PathBuf::as_path).collect();
    vkem::io::refuse_existing(&paths, overwrite, "pass overwrite=True").map_err(py_error)?;
    let written =
        match (lattice, geometry) {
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
                vkem::io::write_projections(&path, &g.inner, &values, description, None)
                    .map(|(a, b)| vec![a, b])
            }
            (None, None) => return Err(PyValueError::new_err(
                "meta: expected a Lattice, a Geometry, or a dict with \"lattice\" or \"geometry\"",
            )),
        };
    written.map_err(py_error)
}
