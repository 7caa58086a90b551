//! `vkem.reconstruct`: a reconstruction from files, the request of `vkem
//! reconstruct` built from Python's keywords ([`vkem::job::Request`]'s
//! options, the same names and defaults) and run by the same
//! [`vkem::job::Reconstructor`], so that it writes what the CLI writes.

use super::*;
use vkem::job::{Reconstructor, Request};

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
    let options: serde_json::Map<String, serde_json::Value> = serde_json::from_str(options)
        .map_err(|e| PyValueError::new_err(format!("reconstruct(): the options: {e}")))?;
    let mut request = Request::from_options(&options, "reconstruct()").map_err(py_error)?;
    request.projections = projections;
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
