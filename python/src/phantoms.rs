//! The built-in phantoms: sampled on a lattice, and their exact
//! projections.

use super::*;

/// A phantom: "shepp-logan" (3D, DESIGN section 7) or a file of one
/// ellipsoid per line, as `vkem simulate --phantom` takes.
fn phantom_named(name: &str) -> PyResult<Phantom> {
    if name == "shepp-logan" {
        return Ok(Phantom::shepp_logan());
    }
    let text = std::fs::read_to_string(name).map_err(|e| {
        PyValueError::new_err(format!(
            "phantom {name:?}: not \"shepp-logan\" and not a readable file: {e}"
        ))
    })?;
    Phantom::parse(&text, name).map_err(py_error)
}

/// The phantom point-sampled on a lattice: a volume array.
#[pyfunction]
#[pyo3(signature = (lattice, phantom = "shepp-logan"))]
pub(crate) fn phantom_volume<'py>(
    py: Python<'py>,
    lattice: &Lattice,
    phantom: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let values = phantom_named(phantom)?
        .sample(&lattice.inner)
        .iter()
        .map(|&v| v as f32)
        .collect();
    array_of(py, values, &lattice.shape_of())
}

/// The phantom's exact line integrals, each datum the mean of r x r rays
/// through its pixel: a projection array.
#[pyfunction]
#[pyo3(signature = (geometry, phantom = "shepp-logan", rays_per_pixel = 1))]
pub(crate) fn phantom_projections<'py>(
    py: Python<'py>,
    geometry: &Geometry,
    phantom: &str,
    rays_per_pixel: u32,
) -> PyResult<Bound<'py, PyAny>> {
    if !(1..=8).contains(&rays_per_pixel) {
        return Err(PyValueError::new_err(format!(
            "rays_per_pixel = {rays_per_pixel}: must be 1 to 8"
        )));
    }
    let p = phantom_named(phantom)?;
    let g = geometry.inner.clone();
    let views = geometry.views.clone();
    let values: Vec<f32> = py
        .detach(|| match &views {
            Some(v) => p.project_views(v, g.nu, g.nv, rays_per_pixel),
            None => p.project_supersampled(&g, rays_per_pixel),
        })
        .iter()
        .map(|&v| v as f32)
        .collect();
    array_of(py, values, &projection_shape(&geometry.inner))
}
