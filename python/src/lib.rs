//! The native half of the `vkem` Python package: the geometry, the
//! lattice, the projector pair and MLEM of the `vkem` crate on NumPy
//! arrays. The Python half (`vkem/__init__.py`) adds what is easier said
//! in Python: the per-iteration log as a dict of arrays, SciPy's
//! `LinearOperator`.
//!
//! Conventions are those of the crate (DESIGN section 1): volumes are
//! `(nz, ny, nx)` arrays, x fastest (a BCC volume in its interleaved
//! storage, nz counting both sub-lattices' slices); projections are
//! `(angles, rows, columns)`; angles are in radians.
//!
//! Errors: the exception follows the failure's kind (`vkem::error`): bad
//! input raises `ValueError` with the CLI's message, the file system
//! `OSError` or its subclass, a device fault `RuntimeError`; nothing panics across the boundary (PyO3 turns a
//! Rust panic into `PanicException`, and none is expected). The GIL is
//! released while the device works, and Ctrl-C stops a reconstruction
//! between submits with `KeyboardInterrupt`.

use numpy::{PyArray1, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{
    PyFileExistsError, PyFileNotFoundError, PyKeyboardInterrupt, PyOSError, PyPermissionError,
    PyRuntimeError, PyUserWarning, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use vkem::engine::{Engine, EngineOptions, LikelihoodSchedule, MlemSettings};
use vkem::error::ErrorKind;
use vkem::mlem::IterationRecord;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::kernel::{BackProjector, Kernel};
use vkem::model::lattice::{Lattice as LatticeDef, LatticeKind};
use vkem::model::phantom::Phantom;
use vkem::vk::{Device, DeviceOptions};

/// A library error as the Python exception its kind calls for
/// ([`vkem::error::kind`], from the causes' types): bad input `ValueError`,
/// the file system `OSError` (`FileNotFoundError`, `FileExistsError`,
/// `PermissionError` where it says so), the device and vkem's own faults
/// `RuntimeError`, a stop `KeyboardInterrupt`; the message as the CLI's.
fn py_error(e: anyhow::Error) -> PyErr {
    use std::io::ErrorKind as Io;
    let text = format!("{e:#}");
    match vkem::error::kind(&e) {
        ErrorKind::Input => PyValueError::new_err(text),
        ErrorKind::Io => match vkem::error::io_error(&e).map(std::io::Error::kind) {
            Some(Io::NotFound) => PyFileNotFoundError::new_err(text),
            Some(Io::AlreadyExists) => PyFileExistsError::new_err(text),
            Some(Io::PermissionDenied) => PyPermissionError::new_err(text),
            _ => PyOSError::new_err(text),
        },
        ErrorKind::Device | ErrorKind::Internal => PyRuntimeError::new_err(text),
        ErrorKind::Interrupted => PyKeyboardInterrupt::new_err(text),
    }
}

/// A stop asked for from Python while the device works (Ctrl-C, or an
/// exception of a callback), kept to be raised once the engine has stopped
/// at its next submit.
#[derive(Default)]
struct Stop(Mutex<Option<PyErr>>);

impl Stop {
    /// After a submit: checks for Ctrl-C, then `more` (a callback); a
    /// failure asks the engine to stop.
    fn check(&self, more: impl FnOnce(Python<'_>) -> Option<PyErr>) {
        Python::attach(|py| {
            if let Some(e) = py.check_signals().err().or_else(|| more(py)) {
                *self.0.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                vkem::interrupt::request();
            }
        })
    }

    /// The error to raise, if a stop was asked for (the engine's stop
    /// request then cleared, for the next run).
    fn take(&self) -> Option<PyErr> {
        let e = self.0.lock().unwrap_or_else(|p| p.into_inner()).take();
        if e.is_some() {
            vkem::interrupt::clear();
        }
        e
    }
}

// ---------------------------------------------------------------- devices

/// Devices opened so far, by selector: one Vulkan device per selector and
/// process, kept for the process's life (projectors share it, and its
/// validation log outlives them for the tests to read).
static DEVICES: Mutex<Vec<(String, Arc<Device>)>> = Mutex::new(Vec::new());

/// The validation layer is on when `VKEM_VALIDATION` is set to 1 (the
/// tests do; its errors are read with `validation_errors()`).
fn validation_requested() -> bool {
    std::env::var("VKEM_VALIDATION").is_ok_and(|v| v == "1")
}

fn open_device(selector: Option<String>) -> PyResult<Arc<Device>> {
    let key = selector.clone().unwrap_or_default();
    let mut devices = DEVICES.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, d)) = devices.iter().find(|(k, _)| *k == key) {
        return Ok(d.clone());
    }
    let device = Device::new(&DeviceOptions {
        selector,
        validation: validation_requested(),
        ..Default::default()
    })
    .map_err(py_error)?;
    devices.push((key, device.clone()));
    Ok(device)
}

/// The Vulkan devices, as `vkem info` lists them: index, name, type,
/// Vulkan version, device-local heap, and whether vkem picks it by default.
#[pyfunction]
fn devices(py: Python<'_>) -> PyResult<Vec<Py<PyDict>>> {
    let list = vkem::vk::list_adapters().map_err(py_error)?;
    let chosen = vkem::vk::choose_adapter(&list, None).ok();
    list.iter()
        .map(|a| {
            let d = PyDict::new(py);
            d.set_item("index", a.index)?;
            d.set_item("name", &a.name)?;
            d.set_item("type", a.type_name())?;
            d.set_item("vulkan", a.vulkan_version())?;
            d.set_item("heap_bytes", a.heap_bytes)?;
            d.set_item("max_allocation_bytes", a.max_allocation_bytes)?;
            d.set_item("default", Some(a.index) == chosen)?;
            Ok(d.unbind())
        })
        .collect()
}

/// Every error the validation layer reported on the devices opened so far
/// (empty unless `VKEM_VALIDATION=1` was set before the first device).
#[pyfunction]
fn validation_errors() -> Vec<String> {
    let devices = DEVICES.lock().unwrap_or_else(|e| e.into_inner());
    devices
        .iter()
        .flat_map(|(_, d)| d.validation_errors())
        .collect()
}

// ---------------------------------------------------------------- arrays

/// An argument's float32 values: a float32 array's own buffer (borrowed,
/// not copied: while vkem reads it with the GIL released, as NumPy's own
/// functions do, the caller must not write it from another thread), or a
/// converted copy.
enum Values<'py> {
    Borrowed(numpy::PyReadonlyArrayDyn<'py, f32>),
    Owned(Vec<f32>),
}

impl std::ops::Deref for Values<'_> {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        match self {
            Values::Borrowed(a) => a.as_slice().expect("checked C-contiguous"),
            Values::Owned(v) => v,
        }
    }
}

/// `obj` as finite float32 values of `shape`, C order: a float32 array is
/// read in place, a float64 one converted with a warning; anything else,
/// a wrong shape, a strided view, NaN or an infinity is refused. `what`
/// names the argument.
fn values_of<'py>(
    py: Python<'py>,
    obj: &Bound<'py, PyAny>,
    what: &str,
    shape: &[usize],
) -> PyResult<Values<'py>> {
    let values = array_values(py, obj, what, shape)?;
    vkem::io::check_finite_values(what, &values).map_err(py_error)?;
    Ok(values)
}

/// [`values_of`] but for the values' finiteness.
fn array_values<'py>(
    py: Python<'py>,
    obj: &Bound<'py, PyAny>,
    what: &str,
    shape: &[usize],
) -> PyResult<Values<'py>> {
    let array = obj.cast::<PyUntypedArray>().map_err(|_| {
        PyValueError::new_err(format!(
            "{what}: expected a NumPy array of shape {}, got {}",
            tuple_text(shape),
            obj.get_type()
                .name()
                .map_or("an object".to_string(), |n| n.to_string())
        ))
    })?;
    if array.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "{what}: shape {}, expected {}",
            tuple_text(array.shape()),
            tuple_text(shape)
        )));
    }
    if !array.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "{what}: the array is not C-contiguous (a strided view or a transpose); \
             pass numpy.ascontiguousarray({what})"
        )));
    }
    let dtype = array.dtype();
    if dtype.is_equiv_to(&numpy::dtype::<f32>(py)) {
        let a = array.cast::<numpy::PyArrayDyn<f32>>()?.readonly();
        // Checked here, so that the Deref above cannot fail.
        a.as_slice()?;
        return Ok(Values::Borrowed(a));
    }
    if dtype.is_equiv_to(&numpy::dtype::<f64>(py)) {
        PyErr::warn(
            py,
            &py.get_type::<PyUserWarning>(),
            &std::ffi::CString::new(format!(
                "{what}: float64 converted to float32, the precision vkem computes in"
            ))
            .expect("no NUL in the message"),
            1,
        )?;
        let a = array.cast::<numpy::PyArrayDyn<f64>>()?.readonly();
        return Ok(Values::Owned(
            a.as_slice()?.iter().map(|&v| v as f32).collect(),
        ));
    }
    Err(PyValueError::new_err(format!(
        "{what}: dtype {}, expected float32 (float64 is converted); use {what}.astype(numpy.float32)",
        dtype
    )))
}

/// A shape as Python writes it: `(8, 10, 10)`, `(5,)`.
fn tuple_text(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(usize::to_string).collect();
    match parts.len() {
        1 => format!("({},)", parts[0]),
        _ => format!("({})", parts.join(", ")),
    }
}

/// A NumPy array of `shape` holding `values`.
fn array_of<'py>(
    py: Python<'py>,
    values: Vec<f32>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, values)
        .reshape(shape.to_vec())?
        .into_any())
}

// ---------------------------------------------------------------- geometry

/// A parallel-beam acquisition: angles (radians, or a count evenly over
/// 360 degrees), a detector of (columns, rows) pixels of `pixel_size`
/// (default: the detector spans [-1, 1] in u, square pixels) and the
/// rotation axis's offset from the detector's centre, as `vkem simulate`.
#[pyclass(module = "vkem", frozen, from_py_object)]
#[derive(Clone)]
struct Geometry {
    inner: ParallelBeam,
    /// A per-view set beyond a circular orbit: `inner` is its nominal
    /// orbit, and the projector runs the views' frames.
    views: Option<vkem::model::vectors::ViewVectors>,
}

#[pymethods]
impl Geometry {
    #[new]
    #[pyo3(signature = (angles, detector = (128, 128), pixel_size = None, center_offset = (0.0, 0.0)))]
    fn new(
        angles: &Bound<'_, PyAny>,
        detector: (u32, u32),
        pixel_size: Option<(f64, f64)>,
        center_offset: (f64, f64),
    ) -> PyResult<Self> {
        let angles = if let Ok(n) = angles.extract::<i64>() {
            if n < 1 || n > i64::from(u32::MAX) {
                return Err(PyValueError::new_err(format!(
                    "angles = {n}: a count must be at least 1"
                )));
            }
            ParallelBeam::full_circle(n as u32)
        } else {
            angles.extract::<Vec<f64>>().map_err(|_| {
                PyValueError::new_err("angles: expected a count or a sequence of angles in radians")
            })?
        };
        let (nu, nv) = detector;
        if nu == 0 || nv == 0 {
            return Err(PyValueError::new_err(format!(
                "detector = ({nu}, {nv}): both must be positive"
            )));
        }
        let pixel_size = pixel_size.map_or([2.0 / f64::from(nu); 2], |(u, v)| [u, v]);
        let inner = ParallelBeam {
            angles,
            nu,
            nv,
            pixel_size,
            center_offset: [center_offset.0, center_offset.1],
        };
        inner.validate().map_err(py_error)?;
        Ok(Geometry { inner, views: None })
    }

    /// A geometry from per-view vectors, an (M, 12) array in the order of
    /// ASTRA's parallel3d_vec (ray direction, detector centre, pixel step
    /// along u, along v), on a detector of (columns, rows). A circular
    /// orbit about z with one centre offset (rays along vkem's e_d or,
    /// ASTRA's convention, against it) becomes that orbit; any other set
    /// (per-view shifts, a tilted axis, free vectors) keeps its views, which
    /// the Projector runs as they are (without attenuation and the
    /// collimator response).
    #[staticmethod]
    #[pyo3(signature = (vectors, detector))]
    fn from_vectors(vectors: Vec<Vec<f64>>, detector: (u32, u32)) -> PyResult<Self> {
        let mut views = Vec::with_capacity(vectors.len());
        for (k, row) in vectors.iter().enumerate() {
            let row: [f64; 12] = row.as_slice().try_into().map_err(|_| {
                PyValueError::new_err(format!(
                    "vectors[{k}]: {} numbers; a view is 12 (ray, detector centre, u, v)",
                    row.len()
                ))
            })?;
            if let Some(v) = row.iter().find(|v| !v.is_finite()) {
                return Err(PyValueError::new_err(format!(
                    "vectors[{k}]: {v} is not a finite number"
                )));
            }
            views.push(vkem::model::vectors::View::from_row(&row));
        }
        if views.is_empty() {
            return Err(PyValueError::new_err(
                "vectors: at least one view is needed",
            ));
        }
        let set = vkem::model::vectors::ViewVectors { views };
        let resolved = set
            .resolve(detector.0, detector.1)
            .map_err(|e| PyValueError::new_err(format!("vectors: {e:#}")))?;
        Ok(match resolved {
            vkem::model::vectors::Resolved::Circular(found) => Geometry {
                inner: found.geometry,
                views: None,
            },
            vkem::model::vectors::Resolved::PerView { geometry, .. } => Geometry {
                inner: geometry,
                views: Some(set),
            },
        })
    }

    /// The per-view vectors of this geometry, an (M, 12) array in ASTRA's
    /// parallel3d_vec order with vkem's rays (along e_d, towards the
    /// detector).
    fn vectors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let rows: Vec<Vec<f64>> = self
            .views
            .clone()
            .unwrap_or_else(|| vkem::model::vectors::ViewVectors::of(&self.inner))
            .views
            .iter()
            .map(|v| v.to_row().to_vec())
            .collect();
        Ok(numpy::PyArray2::from_vec2(py, &rows)?.into_any())
    }

    /// The angles in radians.
    #[getter]
    fn angles<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.angles)
    }

    /// (columns, rows).
    #[getter]
    fn detector(&self) -> (u32, u32) {
        (self.inner.nu, self.inner.nv)
    }

    #[getter]
    fn pixel_size(&self) -> (f64, f64) {
        (self.inner.pixel_size[0], self.inner.pixel_size[1])
    }

    #[getter]
    fn center_offset(&self) -> (f64, f64) {
        (self.inner.center_offset[0], self.inner.center_offset[1])
    }

    /// The shape of a projection array: (angles, rows, columns).
    #[getter]
    fn shape(&self) -> (usize, usize, usize) {
        let [m, nv, nu] = projection_shape(&self.inner);
        (m, nv, nu)
    }

    fn __repr__(&self) -> String {
        let g = &self.inner;
        if self.views.is_some() {
            return format!(
                "Geometry({} per-view vectors, detector=({}, {}))",
                g.angles.len(),
                g.nu,
                g.nv
            );
        }
        format!(
            "Geometry({} angles, detector=({}, {}), pixel_size=({}, {}), center_offset=({}, {}))",
            g.angles.len(),
            g.nu,
            g.nv,
            g.pixel_size[0],
            g.pixel_size[1],
            g.center_offset[0],
            g.center_offset[1]
        )
    }
}

/// The shape of a projection array of `g`: [angles, rows, columns].
fn projection_shape(g: &ParallelBeam) -> [usize; 3] {
    [g.angles.len(), g.nv as usize, g.nu as usize]
}

// ---------------------------------------------------------------- lattice

/// A sampling lattice: `Lattice.cc(...)` or `Lattice.bcc(...)`.
#[pyclass(module = "vkem", frozen, from_py_object)]
#[derive(Clone)]
struct Lattice {
    inner: LatticeDef,
}

impl Lattice {
    /// As the CLI chooses it: the spacing given, or comparable to the
    /// geometry's pixel pitch (BCC at equal density, or 29% fewer points);
    /// the storage shape (nz, ny, nx) given and centred, or the box the
    /// detector sees.
    fn make(
        kind: LatticeKind,
        fewer: bool,
        shape: Option<(u32, u32, u32)>,
        spacing: Option<f64>,
        geometry: Option<&Geometry>,
    ) -> PyResult<Self> {
        let name = format!("Lattice.{}", kind.name());
        let spacing = match (spacing, geometry) {
            (Some(s), _) if s.is_finite() && s > 0.0 => s,
            (Some(s), _) => {
                return Err(PyValueError::new_err(format!(
                    "{name}: spacing = {s}: must be positive"
                )))
            }
            (None, Some(g)) => kind.comparable_spacing(g.inner.pixel_size[0], fewer),
            (None, None) => {
                return Err(PyValueError::new_err(format!(
                    "{name}: give spacing=, or geometry= whose pixel pitch sets it as the CLI does"
                )))
            }
        };
        let inner = match (shape, geometry) {
            (Some((nz, ny, nx)), _) => LatticeDef::centred(kind, [nx, ny, nz], spacing),
            (None, Some(g)) => {
                let (w, h) = g.inner.extent();
                LatticeDef::for_box(kind, w, h, spacing)
            }
            (None, None) => {
                return Err(PyValueError::new_err(format!(
                    "{name}: give shape=(nz, ny, nx), or geometry= whose box it fills"
                )))
            }
        }
        .map_err(py_error)?;
        Ok(Lattice { inner })
    }

    fn shape_of(&self) -> [usize; 3] {
        let [nx, ny, nz] = self.inner.dims;
        [nz as usize, ny as usize, nx as usize]
    }
}

#[pymethods]
impl Lattice {
    /// The Cartesian lattice: spacing h (default the geometry's pixel
    /// pitch), storage shape (nz, ny, nx) (default the detector's box).
    #[staticmethod]
    #[pyo3(signature = (shape = None, spacing = None, geometry = None))]
    fn cc(
        shape: Option<(u32, u32, u32)>,
        spacing: Option<f64>,
        geometry: Option<Geometry>,
    ) -> PyResult<Self> {
        Self::make(LatticeKind::Cc, false, shape, spacing, geometry.as_ref())
    }

    /// The body-centred cubic lattice, interleaved: cubic cell side a
    /// (default: equal density with CC at the pixel pitch, a = 2^(1/3) h;
    /// `fewer=True`: 29% fewer points, a = sqrt(2) h); storage shape
    /// (nz, ny, nx) with nz counting both sub-lattices' slices.
    #[staticmethod]
    #[pyo3(signature = (shape = None, spacing = None, fewer = false, geometry = None))]
    fn bcc(
        shape: Option<(u32, u32, u32)>,
        spacing: Option<f64>,
        fewer: bool,
        geometry: Option<Geometry>,
    ) -> PyResult<Self> {
        Self::make(LatticeKind::Bcc, fewer, shape, spacing, geometry.as_ref())
    }

    /// "cc" or "bcc".
    #[getter]
    fn kind(&self) -> &'static str {
        self.inner.kind.name()
    }

    /// Storage shape (nz, ny, nx): the shape of a volume array.
    #[getter]
    fn shape(&self) -> (usize, usize, usize) {
        let [a, b, c] = self.shape_of();
        (a, b, c)
    }

    #[getter]
    fn spacing(&self) -> f64 {
        self.inner.spacing
    }

    /// World position (x, y, z) of the first stored point.
    #[getter]
    fn origin(&self) -> (f64, f64, f64) {
        let o = self.inner.origin;
        (o[0], o[1], o[2])
    }

    /// The world position (x, y, z) of every point: shape (nz, ny, nx, 3).
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let l = &self.inner;
        let xyz: Vec<f64> = (0..l.len()).flat_map(|j| l.position(l.texel(j))).collect();
        let [a, b, c] = self.shape_of();
        Ok(PyArray1::from_vec(py, xyz)
            .reshape(vec![a, b, c, 3])?
            .into_any())
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        let (nz, ny, nx) = self.shape();
        format!(
            "Lattice.{}(shape=({nz}, {ny}, {nx}), spacing={})",
            self.inner.kind.name(),
            self.inner.spacing
        )
    }
}

// ---------------------------------------------------------------- phantoms

mod phantoms;
use phantoms::{phantom_projections, phantom_volume};

// ---------------------------------------------------------------- projector

/// The start of a reconstruction, as `initial` gives it.
enum Start<V> {
    Constant(f32),
    CountMatched,
    Volume(V),
}

impl<V: std::ops::Deref<Target = [f32]>> Start<V> {
    /// The start with its volume borrowed, for the device thread.
    fn as_slices(&self) -> Start<&[f32]> {
        match self {
            Start::Constant(x) => Start::Constant(*x),
            Start::CountMatched => Start::CountMatched,
            Start::Volume(v) => Start::Volume(v),
        }
    }
}

/// `Projector`'s `attenuation`: a volume array on `lattice`, or a pair
/// (array, Lattice) of a CC grid of its own, resampled onto `lattice`;
/// finite and non-negative.
fn attenuation_on(
    py: Python<'_>,
    mu: &Bound<'_, PyAny>,
    lattice: &LatticeDef,
) -> PyResult<Vec<f32>> {
    let (array, grid) = match mu.extract::<(Bound<'_, PyAny>, Lattice)>() {
        Ok((a, g)) => (a, g.inner),
        Err(_) => (mu.clone(), lattice.clone()),
    };
    let [nx, ny, nz] = grid.dims;
    let shape = [nz as usize, ny as usize, nx as usize];
    let values = values_of(py, &array, "attenuation", &shape)?.to_vec();
    vkem::io::check_non_negative("attenuation", &values).map_err(py_error)?;
    vkem::model::attenuation::resample_onto(&grid, &values, lattice)
        .map_err(|e| PyValueError::new_err(format!("attenuation: {e:#}")))
}

/// What `Projector._mlem` returns: the volume, the log's column names and
/// its rows.
type MlemOutput<'py> = (Bound<'py, PyAny>, Vec<String>, Vec<Vec<f64>>);

/// The engine of one problem and options, with what it was built for.
struct Built {
    options: EngineOptions,
    engine: Engine,
}

/// A projector pair on one device: `forward(x)` = A x, `back(y)` = B y
/// (B = A^T for back="matched"), `sensitivity()` = B 1.
#[pyclass(module = "vkem", subclass)]
struct Projector {
    /// The geometry, lattice, kernel and forward model.
    sampling: Sampling,
    /// The per-view vectors the sampling's frames came from, if any.
    views: Option<vkem::model::vectors::ViewVectors>,
    back: BackProjector,
    device: Arc<Device>,
    /// The engine: of the last reconstruction (rebuilt when the next one
    /// needs other options), which the projections also use.
    built: Option<Built>,
    /// Per-ray factors n of MLEM's data model n (A x) + b (acquisition
    /// order); the sensitivity is then A^T n.
    factors: Option<Vec<f32>>,
    /// Attenuation mu on the lattice (storage order): the pair is then
    /// A_mu and its transpose.
    attenuation: Option<Vec<f32>>,
    /// An image-space PSF in the pair: A C and C A^T.
    psf: Option<vkem::model::psf::Psf>,
    /// The collimator response and the orbit's radii (one, or per view).
    collimator: Option<(vkem::model::collimator::CollimatorOrbit, Vec<f64>)>,
}

impl Projector {
    /// The engine for `options`, reusing the last one when it has them.
    fn engine(&mut self, options: EngineOptions) -> anyhow::Result<&mut Engine> {
        if !matches!(&self.built, Some(b) if b.options == options) {
            // The old engine's memory goes back before the new one's is taken.
            self.built = None;
            let mut engine = match &self.collimator {
                Some((_, radii)) => {
                    Engine::with_orbit(&self.device, self.sampling.clone(), options, radii)?
                }
                None => Engine::with_options(&self.device, self.sampling.clone(), options)?,
            };
            if let Some(n) = &self.factors {
                engine.set_ray_factors(n)?;
            }
            if let Some(mu) = &self.attenuation {
                engine.set_attenuation(mu)?;
            }
            self.built = Some(Built { options, engine });
        }
        Ok(&mut self.built.as_mut().expect("set above").engine)
    }

    fn projection_options(&self) -> EngineOptions {
        EngineOptions {
            back_projector: self.back,
            ray_factors: self.factors.is_some(),
            attenuation: self.attenuation.is_some(),
            psf: self.psf,
            collimator: self.collimator.as_ref().map(|c| c.0),
            ..Default::default()
        }
    }

    fn lattice_def(&self) -> &LatticeDef {
        &self.sampling.lattice
    }

    fn vol_shape(&self) -> [usize; 3] {
        let [nx, ny, nz] = self.lattice_def().dims;
        [nz as usize, ny as usize, nx as usize]
    }

    fn proj_shape(&self) -> [usize; 3] {
        projection_shape(&self.sampling.geometry)
    }

    /// Runs a projection on the engine with the GIL released: the last
    /// MLEM run's engine where there is one (its submits and figures of
    /// merit change how MLEM runs, not the sums), else one without subsets
    /// (whose angle order would change the sums' rounding), so that a
    /// projection gives the same bits whatever ran before.
    fn project<T: Send>(
        &mut self,
        py: Python<'_>,
        work: impl FnOnce(&mut Engine) -> anyhow::Result<T> + Send,
    ) -> PyResult<T> {
        let options = match &self.built {
            Some(b) if b.options.subsets == 1 => b.options,
            _ => self.projection_options(),
        };
        py.detach(|| {
            let engine = self.engine(options)?;
            work(engine)
        })
        .map_err(py_error)
    }
}

#[pymethods]
impl Projector {
    /// `kernel`: the forward projector's kernel ("nn", the discrete EM
    /// model; on CC also "trilinear", "cubic", "cubic-prefiltered"; on
    /// BCC "linear-box", "quintic-box", "quintic-box-prefiltered").
    /// `back`: "matched" (the exact transpose, by gather) or "voxel"
    /// (unmatched, voxel-driven). `model`: "chord" or "sampled" (default,
    /// as the CLI: the chord model for "nn" without a step); `step`: the
    /// sampled model's step (default half the pixel pitch). `device`: an
    /// index or part of a name from `vkem.devices()`. `factors`: per-ray
    /// factors n, a projection array (finite, non-negative; 0 where a ray
    /// is not measured), of MLEM's data model n (A x) + b; `sensitivity()`
    /// is then A^T n, `forward` and `back` stay A and its transpose.
    /// `attenuation`: mu (inverse world length units, finite,
    /// non-negative) as a volume array on `lattice`, or a pair (array,
    /// Lattice) of a CC grid of its own, resampled trilinearly onto
    /// `lattice`; `forward` and `back` are then A_mu and its transpose
    /// (each point weighed in each view by its transmission to the
    /// detector, DESIGN section 12). `psf`: the FWHM (world units) of an
    /// image-space Gaussian PSF in the pair: `forward` is then A C and
    /// `back` C A^T, C symmetric and sum-keeping (not with a prefiltered
    /// kernel). `collimator`: `(sigma0, slope)` of the collimator-detector
    /// response sigma(d) = sqrt(sigma0^2 + (slope d)^2) (world units, d the
    /// distance to the detector face) with `radius` the face's distance
    /// from the axis, one number or one per view (as the CLI's
    /// `--collimator`, `--radius`).
    #[new]
    #[pyo3(signature = (geometry, lattice, kernel = "nn", back = "matched", rays_per_pixel = 1, device = None, model = None, step = None, factors = None, attenuation = None, psf = None, collimator = None, radius = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        geometry: Geometry,
        lattice: Lattice,
        kernel: &str,
        back: &str,
        rays_per_pixel: u32,
        device: Option<&Bound<'_, PyAny>>,
        model: Option<&str>,
        step: Option<f64>,
        factors: Option<&Bound<'_, PyAny>>,
        attenuation: Option<&Bound<'_, PyAny>>,
        psf: Option<f64>,
        collimator: Option<(f64, f64)>,
        radius: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let kernel =
            Kernel::parse(kernel, lattice.inner.kind).map_err(|e| py_error(e.context("kernel")))?;
        let model = vkem::job::reconstruct::choose_model_on(
            model,
            kernel,
            step.is_some(),
            geometry.views.is_some(),
        )
        .map_err(py_error)?;
        let back = BackProjector::parse(back).map_err(|e| py_error(e.context("back")))?;
        let dt = step.unwrap_or(geometry.inner.pixel_size[0] / 2.0);
        if !(dt.is_finite() && dt > 0.0) {
            return Err(PyValueError::new_err(format!(
                "step = {dt}: must be positive"
            )));
        }
        let sampling =
            Sampling::with_kernel(geometry.inner.clone(), lattice.inner.clone(), dt, kernel)
                .and_then(|s| s.with_model(model))
                .and_then(|s| s.with_rays_per_pixel(rays_per_pixel))
                .and_then(|s| match &geometry.views {
                    Some(views) => s.with_views(views),
                    None => Ok(s),
                })
                .map_err(py_error)?;
        let selector = match device {
            None => None,
            Some(d) => Some(d.str()?.to_string()),
        };
        let device = open_device(selector)?;
        let factors = match factors {
            Some(n) => {
                let shape = projection_shape(&sampling.geometry);
                let values = values_of(py, n, "factors", &shape)?.to_vec();
                vkem::io::check_non_negative("factors", &values).map_err(py_error)?;
                Some(values)
            }
            None => None,
        };
        let attenuation = match attenuation {
            Some(mu) => Some(attenuation_on(py, mu, &sampling.lattice)?),
            None => None,
        };
        // 0 blurs nothing: the plain pair, as the CLI's.
        let psf = match psf.filter(|&f| f != 0.0) {
            Some(fwhm) => {
                let psf =
                    vkem::model::psf::Psf::new(fwhm).map_err(|e| py_error(e.context("psf")))?;
                psf.weights_for(&sampling)
                    .map_err(|e| py_error(e.context("psf")))?;
                Some(psf)
            }
            None => None,
        };
        let collimator = match (collimator.filter(|&c| c != (0.0, 0.0)), radius) {
            (None, None) => None,
            (None, Some(_)) => {
                return Err(PyValueError::new_err(
                    "radius: the orbit's radius is for collimator, which is not given",
                ))
            }
            (Some(_), None) => {
                return Err(PyValueError::new_err(
                    "collimator: needs radius (the detector face's distance from the axis)",
                ))
            }
            (Some((sigma0, slope)), Some(r)) => {
                let radii: Vec<f64> = match r.extract::<f64>() {
                    Ok(one) => vec![one],
                    Err(_) => r.extract::<Vec<f64>>().map_err(|_| {
                        PyValueError::new_err("radius: a number or a sequence of one per view")
                    })?,
                };
                let c = vkem::model::collimator::Collimator::new(sigma0, slope)
                    .map_err(|e| py_error(e.context("collimator")))?;
                vkem::model::collimator::DetectorResponse::new(&sampling, c, &radii)
                    .map_err(|e| py_error(e.context("collimator")))?;
                let orbit = vkem::model::collimator::CollimatorOrbit {
                    collimator: c,
                    radius: radii[0],
                };
                Some((orbit, radii))
            }
        };
        Ok(Projector {
            sampling,
            views: geometry.views.clone(),
            back,
            device,
            built: None,
            factors,
            attenuation,
            psf,
            collimator,
        })
    }

    #[getter]
    fn geometry(&self) -> Geometry {
        Geometry {
            inner: self.sampling.geometry.clone(),
            views: self.views.clone(),
        }
    }

    #[getter]
    fn lattice(&self) -> Lattice {
        Lattice {
            inner: self.sampling.lattice.clone(),
        }
    }

    /// The shape of a volume array, (nz, ny, nx).
    #[getter]
    fn volume_shape(&self) -> (usize, usize, usize) {
        let [a, b, c] = self.vol_shape();
        (a, b, c)
    }

    /// The shape of a projection array, (angles, rows, columns).
    #[getter]
    fn projection_shape(&self) -> (usize, usize, usize) {
        let [m, nv, nu] = self.proj_shape();
        (m, nv, nu)
    }

    /// The device's name.
    #[getter]
    fn device(&self) -> String {
        self.device.info.name.clone()
    }

    /// The forward projection A x of a volume array.
    fn forward<'py>(
        &mut self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let values = values_of(py, x, "x", &self.vol_shape())?;
        let volume: &[f32] = &values;
        let p = self.project(py, |e| e.forward(volume))?;
        array_of(py, p, &self.proj_shape())
    }

    /// The back-projection B y of a projection array.
    fn back<'py>(&mut self, py: Python<'py>, y: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let values = values_of(py, y, "y", &self.proj_shape())?;
        let projections: &[f32] = &values;
        let b = self.project(py, |e| e.back(projections))?;
        array_of(py, b, &self.vol_shape())
    }

    /// The sensitivity B 1: a volume array.
    fn sensitivity<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = self.project(py, |e| e.sensitivity())?;
        array_of(py, s, &self.vol_shape())
    }

    /// A prior's value R(x) and gradient grad R(x) at a volume array, on
    /// the device (the pass MAP reconstruction runs; unscaled by beta):
    /// `kind` "rdp" (the relative difference prior, `gamma`, `epsilon`) or
    /// "quadratic", on CC's 26- or BCC's 14-neighbourhood with weights
    /// d_min / d. Returns (value, gradient array).
    #[pyo3(signature = (x, kind = "rdp", gamma = 2.0, epsilon = 0.0))]
    fn prior<'py>(
        &mut self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        kind: &str,
        gamma: f64,
        epsilon: f64,
    ) -> PyResult<(f64, Bound<'py, PyAny>)> {
        use vkem::model::prior::{Prior, PriorKind};
        let values = values_of(py, x, "x", &self.vol_shape())?;
        let kind = match kind {
            "quadratic" => PriorKind::Quadratic,
            "rdp" => PriorKind::RelativeDifference { gamma, epsilon },
            other => {
                return Err(PyValueError::new_err(format!(
                    "prior kind {other:?}: expected \"rdp\" or \"quadratic\""
                )))
            }
        };
        let prior = Prior::new(kind, 1.0).map_err(|e| py_error(e.context("prior")))?;
        let options = EngineOptions {
            prior: Some(prior),
            ..self.projection_options()
        };
        let volume: &[f32] = &values;
        let (value, gradient) = py
            .detach(|| self.engine(options)?.prior_gradient(volume))
            .map_err(py_error)?;
        Ok((value, array_of(py, gradient, &self.vol_shape())?))
    }

    /// MLEM (OSEM with `subsets` > 1) as `vkem reconstruct` runs it; the
    /// Python `vkem.mlem` wraps it. Returns the volume, the log's column
    /// names and its rows (one per sub-iteration, empty fields as NaN).
    #[pyo3(signature = (y, iterations, subsets, initial, truth, region, callback, iterations_per_submit, background = None, log_likelihood = "final"))]
    #[allow(clippy::too_many_arguments)]
    fn _mlem<'py>(
        &mut self,
        py: Python<'py>,
        y: &Bound<'py, PyAny>,
        iterations: u32,
        subsets: u32,
        initial: &Bound<'py, PyAny>,
        truth: Option<&Bound<'py, PyAny>>,
        region: Option<&Bound<'py, PyAny>>,
        callback: Option<Py<PyAny>>,
        iterations_per_submit: u32,
        background: Option<&Bound<'py, PyAny>>,
        log_likelihood: &str,
    ) -> PyResult<MlemOutput<'py>> {
        if iterations == 0 {
            return Err(PyValueError::new_err("iterations must be at least 1"));
        }
        let angles = self.sampling.geometry.angles.len();
        if subsets == 0 || subsets as usize > angles {
            return Err(PyValueError::new_err(format!(
                "subsets = {subsets}: must be 1 to the number of angles ({angles})"
            )));
        }
        let vshape = self.vol_shape();
        let data_values = values_of(py, y, "y", &self.proj_shape())?;
        let data: &[f32] = &data_values;
        let (nu, nv) = (self.sampling.geometry.nu, self.sampling.geometry.nv);
        vkem::io::check_no_negative_counts("y", data, nu, nv).map_err(|e| {
            py_error(anyhow::anyhow!(
                "{e}; numpy.clip(y, 0, None) sets them to 0"
            ))
        })?;
        let truth = match truth {
            Some(t) => Some(values_of(py, t, "truth", &vshape)?),
            None => None,
        };
        let region = match region {
            None => None,
            Some(_) if truth.is_none() => {
                return Err(PyValueError::new_err("region: needs truth"));
            }
            Some(r)
                if r.extract::<String>()
                    .is_ok_and(|s| s == "shepp-logan-brain") =>
            {
                let lattice = self.lattice_def();
                Some(Values::Owned(Phantom::shepp_logan_brain(
                    lattice,
                    3.0 * lattice.spacing,
                )))
            }
            // A mask: non-zero inside (NaN counts as outside, as the engine reads it).
            Some(r) => Some(array_values(py, r, "region", &vshape)?),
        };
        use vkem::job::StartSpec;
        let start: Start<Values> = if let Ok(text) = initial.extract::<String>() {
            match StartSpec::parse(&text).map_err(py_error)? {
                StartSpec::Constant(x) => Start::Constant(x),
                StartSpec::CountMatched => Start::CountMatched,
                StartSpec::Volume(path) => Start::Volume(Values::Owned(
                    vkem::io::read_volume_on(&path, self.lattice_def(), "initial")
                        .map_err(py_error)?,
                )),
            }
        } else if let Ok(x) = initial.extract::<f64>() {
            if !(x.is_finite() && x > 0.0) {
                return Err(PyValueError::new_err(format!(
                    "initial = {x}: a start value must be positive and finite"
                )));
            }
            Start::Constant(x as f32)
        } else {
            Start::Volume(array_values(py, initial, "initial", &vshape)?)
        };
        if let Start::Volume(v) = &start {
            vkem::engine::check_start(self.lattice_def(), v)
                .map_err(|e| py_error(e.context("initial")))?;
        }
        if matches!(start, Start::CountMatched) && data.iter().all(|&v| v == 0.0) {
            return Err(PyValueError::new_err(
                "initial = \"matched\": y is zero everywhere, so no count-matched start exists",
            ));
        }
        let log_likelihood = LikelihoodSchedule::from_name(log_likelihood, "log_likelihood =")
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let settings = MlemSettings {
            iterations,
            iterations_per_submit: iterations_per_submit.max(1),
            log_likelihood,
            ..Default::default()
        };
        // The options `vkem reconstruct` uses.
        let options = EngineOptions {
            iterations_per_submit: settings.iterations_per_submit,
            figures_of_merit: truth.is_some(),
            back_projector: self.back,
            subsets,
            ray_factors: self.factors.is_some(),
            background: background.is_some(),
            attenuation: self.attenuation.is_some(),
            psf: self.psf,
            collimator: self.collimator.as_ref().map(|c| c.0),
            ..Default::default()
        };
        // Ctrl-C and the callback's exceptions stop the run at the next
        // submit; the error is raised once the engine has stopped.
        let stop = Stop::default();
        let progress = |done: u32, total: u32| {
            stop.check(|py| {
                callback
                    .as_ref()
                    .and_then(|cb| cb.call1(py, (done, total)).err())
            })
        };
        // What the device thread reads: slices (the arrays stay here).
        let truth: Option<&[f32]> = truth.as_deref();
        let region: Option<&[f32]> = region.as_deref();
        let start = start.as_slices();
        let background = match background {
            Some(b) => Some(values_of(py, b, "background", &self.proj_shape())?),
            None => None,
        };
        let background: Option<&[f32]> = background.as_deref();
        let result = py.detach(|| -> anyhow::Result<_> {
            let engine = self.engine(options)?;
            if let Some(b) = background {
                engine.set_background(b)?;
            }
            if let Some(t) = truth {
                engine.set_truth(t, region)?;
            }
            let initial = match start {
                Start::Volume(v) => return engine.reconstruct_from(data, v, &settings, progress),
                Start::Constant(x) => x,
                Start::CountMatched => engine.count_matched_start(data)?,
            };
            let settings = MlemSettings {
                initial,
                ..settings
            };
            engine.reconstruct(data, &settings, progress)
        });
        if let Some(e) = stop.take() {
            return Err(e);
        }
        let result = result.map_err(py_error)?;
        let columns: Vec<String> = IterationRecord::CSV_HEADER
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = result
            .records
            .iter()
            .map(|r| {
                r.csv_row()
                    .split(',')
                    .map(|f| f.parse::<f64>().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect();
        Ok((array_of(py, result.volume, &vshape)?, columns, rows))
    }

    fn __repr__(&self) -> String {
        format!(
            "Projector({}, {}, kernel={:?}, back={:?}, model={:?}, rays_per_pixel={}, device={:?})",
            self.geometry().__repr__(),
            self.lattice().__repr__(),
            self.sampling.kernel.name(),
            self.back.name(),
            self.sampling.model.name(),
            self.sampling.constants.rays,
            self.device.info.name
        )
    }
}

// ---------------------------------------------------------------- files

mod files;
mod jobs;
use files::{read, write};
use jobs::{plan_file, reconstruct_file};

/// The native module `vkem._vkem`.
#[pymodule]
fn _vkem(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Geometry>()?;
    m.add_class::<Lattice>()?;
    m.add_class::<Projector>()?;
    m.add_function(wrap_pyfunction!(devices, m)?)?;
    m.add_function(wrap_pyfunction!(validation_errors, m)?)?;
    m.add_function(wrap_pyfunction!(phantom_volume, m)?)?;
    m.add_function(wrap_pyfunction!(phantom_projections, m)?)?;
    m.add_function(wrap_pyfunction!(read, m)?)?;
    m.add_function(wrap_pyfunction!(write, m)?)?;
    m.add_function(wrap_pyfunction!(reconstruct_file, m)?)?;
    m.add_function(wrap_pyfunction!(plan_file, m)?)?;
    Ok(())
}
