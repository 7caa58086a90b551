//! `vkem.reconstruct`: a reconstruction from files, the request of `vkem
//! reconstruct` built from Python's keywords ([`vkem::job::Request`]'s
//! options, the same names and defaults) and run by the same
//! [`vkem::job::Reconstructor`], so that it writes what the CLI writes;
//! and `vkem.plan`, the same request's memory plan.

use super::*;
use vkem::job::{Reconstructor, Request};

/// The request for `projections` from the keyword options' JSON text;
/// `what` names the caller in errors.
fn request_of(projections: PathBuf, options: &str, what: &str) -> PyResult<Request> {
    let options: serde_json::Map<String, serde_json::Value> = serde_json::from_str(options)
        .map_err(|e| PyValueError::new_err(format!("{what}: the options: {e}")))?;
    let mut request = Request::from_options(&options, what).map_err(py_error)?;
    request.projections = projections;
    Ok(request)
}

/// Reconstructs `projections` into `output` as `vkem reconstruct` does;
/// `options` is the JSON text of the keyword options (the CLI's flag names
/// with `_`). Returns a dict: iterations, device_seconds, log_likelihood.
#[pyfunction]
#[pyo3(signature = (projections, output, options, overwrite = false, log = None, device = None))]
pub(crate) fn reconstruct_file<'py>(
    py: Python<'py>,
    projections: PathBuf,
    output: PathBuf,
    options: &str,
    overwrite: bool,
    log: Option<PathBuf>,
    device: Option<String>,
) -> PyResult<Bound<'py, PyDict>> {
    let mut request = request_of(projections, options, "reconstruct()")?;
    request.output = output;
    request.overwrite = overwrite;
    request.log = log;
    let device = open_device(device)?;
    let mut reconstructor = Reconstructor::new(device, None, true);
    reconstructor.overwrite_hint = "pass overwrite=True";
    // Ctrl-C stops the run at the next submit; raised once it has stopped.
    let stop = Stop::default();
    let mut watch = |_: u32, _: u32| stop.check(|_| None);
    let outcome = py.detach(|| reconstructor.run_watched(&request, None, &mut watch));
    if let Some(e) = stop.take() {
        return Err(e);
    }
    let outcome = outcome.map_err(py_error)?;
    let result = PyDict::new(py);
    result.set_item("iterations", outcome.iterations)?;
    result.set_item("device_seconds", outcome.device_seconds)?;
    result.set_item("log_likelihood", outcome.log_likelihood)?;
    Ok(result)
}

/// The memory plan of `vkem reconstruct PROJECTIONS --plan` with the
/// keyword options (JSON text): nothing allocated or written. Returns a
/// dict: fits, error (the refusal's message, or None), total_bytes,
/// usable_bytes, heap_bytes, device, markdown, slabs (None for the whole
/// problem; else slabs, window_slices, window_rows, owned_slices, slices:
/// the resources are then one window's), and resources (per resource:
/// name, holds, kind, extent, bytes, device_bytes, used, exceeds).
#[pyfunction]
#[pyo3(signature = (projections, options, device = None))]
pub(crate) fn plan_file<'py>(
    py: Python<'py>,
    projections: PathBuf,
    options: &str,
    device: Option<String>,
) -> PyResult<Bound<'py, PyDict>> {
    let mut request = request_of(projections, options, "plan()")?;
    request.output = PathBuf::from("-");
    request.plan = true;
    let device = open_device(device)?;
    let mut reconstructor = Reconstructor::new(device, None, true);
    let outcome = py
        .detach(|| reconstructor.run(&request, None))
        .map_err(py_error)?;
    let plan = outcome
        .plan
        .ok_or_else(|| PyRuntimeError::new_err("plan(): the run gave no plan"))?;
    let resources = PyList::empty(py);
    for r in &plan.resources {
        let d = PyDict::new(py);
        d.set_item("name", r.name)?;
        d.set_item("holds", r.label)?;
        d.set_item("kind", r.kind_name())?;
        match r.extent {
            vkem::engine::resources::Extent::Image(dims) => d.set_item("extent", dims.to_vec())?,
            vkem::engine::resources::Extent::Buffer(b) => d.set_item("extent", b)?,
        }
        d.set_item("bytes", r.bytes)?;
        d.set_item("device_bytes", r.device_bytes)?;
        d.set_item("used", r.used)?;
        d.set_item("exceeds", r.exceeds.as_deref())?;
        resources.append(d)?;
    }
    let result = PyDict::new(py);
    let check = plan.check();
    result.set_item("fits", check.is_ok())?;
    result.set_item("error", check.err().map(|e| e.to_string()))?;
    result.set_item("total_bytes", plan.total_bytes())?;
    result.set_item("usable_bytes", plan.limits.usable_bytes())?;
    result.set_item("heap_bytes", plan.limits.heap_bytes)?;
    result.set_item("device", &plan.limits.device)?;
    result.set_item("markdown", plan.to_markdown())?;
    match &plan.split {
        Some(w) => {
            let d = PyDict::new(py);
            d.set_item("slabs", w.slabs)?;
            d.set_item("devices", w.devices)?;
            d.set_item("window_slices", w.window_slices)?;
            d.set_item("window_rows", w.window_rows)?;
            d.set_item("owned_slices", w.owned_slices)?;
            d.set_item("slices", w.slices)?;
            result.set_item("slabs", d)?;
        }
        None => result.set_item("slabs", py.None())?,
    }
    result.set_item("resources", resources)?;
    Ok(result)
}
