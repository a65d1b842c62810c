//! `MatterSim`: upstream's Python surface over `vln::mattersim`.
//!
//! Both call shapes upstream has had: the batched lists of v0.2+
//! (`initialize()`, `newEpisode([scan], [vp], [h], [e])`, `getState()` as a
//! list of live states) and the scalar v0.1 one (`init()`,
//! `newEpisode(scan, vp, h, e)`, `getState()` as one snapshot,
//! `makeAction(i, h, e)`). Errors are upstream's builtin types and texts.

use numpy::PyArray3;
use pyo3::exceptions::{PyIndexError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyList, PyString};

use vln::mattersim::{AgentState, SimError, SimErrorKind, Simulator, ViewPoint};

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySimulator>()?;
    m.add_class::<PySimState>()?;
    m.add_class::<PyViewPoint>()?;
    Ok(())
}

fn sim_err(e: SimError) -> PyErr {
    match e.kind {
        SimErrorKind::Value => PyValueError::new_err(e.msg),
        SimErrorKind::Index => PyIndexError::new_err(e.msg),
        SimErrorKind::Runtime => PyRuntimeError::new_err(e.msg),
    }
}

/// A navigable location: id, index in the connectivity file (excluded
/// viewpoints counted), position, and direction and distance from the agent.
#[pyclass(module = "MatterSim", name = "ViewPoint", frozen)]
pub struct PyViewPoint {
    #[pyo3(get, name = "viewpointId")]
    viewpoint_id: Py<PyString>,
    #[pyo3(get)]
    ix: u32,
    #[pyo3(get)]
    x: f64,
    #[pyo3(get)]
    y: f64,
    #[pyo3(get)]
    z: f64,
    #[pyo3(get)]
    rel_heading: f64,
    #[pyo3(get)]
    rel_elevation: f64,
    #[pyo3(get)]
    rel_distance: f64,
}

impl PyViewPoint {
    fn new(py: Python<'_>, v: &ViewPoint) -> Self {
        PyViewPoint {
            viewpoint_id: PyString::new(py, &v.viewpoint_id).unbind(),
            ix: v.ix,
            x: v.x as f64,
            y: v.y as f64,
            z: v.z as f64,
            rel_heading: v.rel_heading,
            rel_elevation: v.rel_elevation,
            rel_distance: v.rel_distance,
        }
    }
}

#[pymethods]
impl PyViewPoint {
    /// v0.1's position as a list `[x, y, z]`.
    #[getter]
    fn point(&self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        format!(
            "ViewPoint(viewpointId={:?}, ix={}, x={}, y={}, z={}, rel_heading={}, rel_elevation={}, rel_distance={})",
            self.viewpoint_id.bind(py).to_string(),
            self.ix,
            self.x,
            self.y,
            self.z,
            self.rel_heading,
            self.rel_elevation,
            self.rel_distance
        )
    }
}

/// Where a state's values come from: the simulator's agent (a live state,
/// as upstream's shared pointer) or a copy (v0.1's `getState()`).
enum Source {
    Live(Py<PySimulator>, usize),
    Snapshot(Box<AgentState>, (u32, u32)),
}

/// One agent's state. `rgb` and `depth` are zero images of the camera size:
/// nothing is rendered.
#[pyclass(module = "MatterSim", name = "SimState", frozen)]
pub struct PySimState {
    src: Source,
}

impl PySimState {
    /// Runs `f` on the agent state and the camera size (width, height).
    fn with<R>(&self, py: Python<'_>, f: impl FnOnce(&AgentState, (u32, u32)) -> R) -> PyResult<R> {
        match &self.src {
            Source::Snapshot(s, size) => Ok(f(s, *size)),
            Source::Live(sim, k) => {
                let sim = sim.bind(py).borrow();
                let c = sim.inner.config();
                let size = (c.width, c.height);
                match sim.inner.states().get(*k) {
                    Some(s) => Ok(f(s, size)),
                    None => Err(PyIndexError::new_err(format!(
                        "MatterSim: this state belongs to agent {k}, but the simulator now has {} agents",
                        sim.inner.states().len()
                    ))),
                }
            }
        }
    }
}

#[pymethods]
impl PySimState {
    #[getter(scanId)]
    fn scan_id(&self, py: Python<'_>) -> PyResult<String> {
        self.with(py, |s, _| s.scan_id.clone())
    }
    #[getter]
    fn step(&self, py: Python<'_>) -> PyResult<u32> {
        self.with(py, |s, _| s.step)
    }
    #[getter]
    fn heading(&self, py: Python<'_>) -> PyResult<f64> {
        self.with(py, |s, _| s.heading)
    }
    #[getter]
    fn elevation(&self, py: Python<'_>) -> PyResult<f64> {
        self.with(py, |s, _| s.elevation)
    }
    #[getter(viewIndex)]
    fn view_index(&self, py: Python<'_>) -> PyResult<u32> {
        self.with(py, |s, _| s.view_index)
    }
    #[getter]
    fn location(&self, py: Python<'_>) -> PyResult<PyViewPoint> {
        self.with(py, |s, _| PyViewPoint::new(py, &s.location))
    }
    /// The current location first, then what the agent can move to.
    #[getter(navigableLocations)]
    fn navigable_locations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let items = self.with(py, |s, _| {
            s.navigable
                .iter()
                .map(|v| PyViewPoint::new(py, v))
                .collect::<Vec<_>>()
        })?;
        let objs = items
            .into_iter()
            .map(|v| Bound::new(py, v))
            .collect::<PyResult<Vec<_>>>()?;
        PyList::new(py, objs)
    }
    /// Height x width x 3 uint8 zeros (rendering is off).
    #[getter]
    fn rgb<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let (w, h) = self.with(py, |_, size| size)?;
        Ok(PyArray3::zeros(py, [h as usize, w as usize, 3], false))
    }
    /// Height x width x 1 uint16 zeros (rendering is off).
    #[getter]
    fn depth<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u16>>> {
        let (w, h) = self.with(py, |_, size| size)?;
        Ok(PyArray3::zeros(py, [h as usize, w as usize, 1], false))
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        self.with(py, |s, _| {
            format!(
                "SimState(scanId={:?}, step={}, viewpointId={:?}, heading={}, elevation={}, viewIndex={}, navigable={})",
                s.scan_id,
                s.step,
                s.location.viewpoint_id,
                s.heading,
                s.elevation,
                s.view_index,
                s.navigable.len()
            )
        })
    }
}

/// The Matterport3D simulator, rendering off: agents on the navigation
/// graphs of `setNavGraphPath` (default `./connectivity`), with upstream's
/// defaults, setters, geometry and errors.
#[pyclass(module = "MatterSim", name = "Simulator")]
pub struct PySimulator {
    inner: Simulator,
    /// `init()` was called: the v0.1 API, where `getState()` is one state.
    v01: bool,
}

/// A list of strings or, in the scalar v0.1 shape, one string.
fn strings(arg: &Bound<'_, PyAny>) -> PyResult<Vec<String>> {
    if let Ok(s) = arg.extract::<String>() {
        return Ok(vec![s]);
    }
    arg.extract()
}

/// A list of numbers or one number.
fn numbers(arg: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    if let Ok(v) = arg.extract::<f64>() {
        return Ok(vec![v]);
    }
    arg.extract()
}

fn indices(arg: &Bound<'_, PyAny>) -> PyResult<Vec<i64>> {
    if let Ok(v) = arg.extract::<i64>() {
        return Ok(vec![v]);
    }
    arg.extract()
}

#[pymethods]
impl PySimulator {
    #[new]
    fn new() -> Self {
        PySimulator {
            inner: Simulator::new(),
            v01: false,
        }
    }

    /// Images are never read (nothing is rendered); kept for compatibility.
    #[pyo3(name = "setDatasetPath")]
    fn set_dataset_path(&mut self, path: std::path::PathBuf) {
        self.inner.set_dataset_path(path);
    }
    /// Folder of `<scan>_connectivity.json` files (read at `initialize()`).
    #[pyo3(name = "setNavGraphPath")]
    fn set_nav_graph_path(&mut self, path: std::path::PathBuf) {
        self.inner.set_nav_graph_path(path);
    }
    /// Must be False before `initialize()`: this drop-in renders nothing.
    #[pyo3(name = "setRenderingEnabled")]
    fn set_rendering_enabled(&mut self, value: bool) {
        self.inner.set_rendering_enabled(value);
    }
    #[pyo3(name = "setCameraResolution")]
    fn set_camera_resolution(&mut self, width: u32, height: u32) {
        self.inner.set_camera_resolution(width, height);
    }
    /// Vertical field of view in radians (not validated, as upstream).
    #[pyo3(name = "setCameraVFOV")]
    fn set_camera_vfov(&mut self, vfov: f64) {
        self.inner.set_camera_vfov(vfov);
    }
    /// Applies and returns True only when -pi/2 < min < 0 < max < pi/2.
    #[pyo3(name = "setElevationLimits")]
    fn set_elevation_limits(&mut self, min: f64, max: f64) -> bool {
        self.inner.set_elevation_limits(min, max)
    }
    #[pyo3(name = "setDiscretizedViewingAngles")]
    fn set_discretized_viewing_angles(&mut self, value: bool) {
        self.inner.set_discretized_viewing_angles(value);
    }
    /// True (default): only neighbours within the horizontal field of view
    /// are navigable.
    #[pyo3(name = "setRestrictedNavigation")]
    fn set_restricted_navigation(&mut self, value: bool) {
        self.inner.set_restricted_navigation(value);
    }
    #[pyo3(name = "setPreloadingEnabled")]
    fn set_preloading_enabled(&mut self, value: bool) {
        self.inner.set_preloading_enabled(value);
    }
    #[pyo3(name = "setDepthEnabled")]
    fn set_depth_enabled(&mut self, value: bool) {
        self.inner.set_depth_enabled(value);
    }
    #[pyo3(name = "setBatchSize")]
    fn set_batch_size(&mut self, size: u32) {
        self.inner.set_batch_size(size as usize);
    }
    #[pyo3(name = "setCacheSize")]
    fn set_cache_size(&mut self, size: u32) {
        self.inner.set_cache_size(size);
    }
    /// Seed of `newRandomEpisode`'s draws.
    #[pyo3(name = "setSeed")]
    fn set_seed(&mut self, seed: i64) {
        self.inner.set_seed(seed);
    }

    /// Checks the settings and allocates the agents (scans load lazily).
    fn initialize(&mut self) -> PyResult<()> {
        self.inner.initialize().map_err(sim_err)
    }
    /// v0.1's `initialize()`: afterwards `getState()` returns one state.
    fn init(&mut self) -> PyResult<()> {
        self.v01 = true;
        self.initialize()
    }

    /// Starts episodes: lists (one entry per agent) or, v0.1, one scan,
    /// viewpoint, heading and elevation. An empty viewpoint id is a random
    /// start.
    #[pyo3(name = "newEpisode")]
    fn new_episode(
        &mut self,
        py: Python<'_>,
        #[pyo3(from_py_with = strings)] scan_ids: Vec<String>,
        #[pyo3(from_py_with = strings)] viewpoint_ids: Vec<String>,
        #[pyo3(from_py_with = numbers)] headings: Vec<f64>,
        #[pyo3(from_py_with = numbers)] elevations: Vec<f64>,
    ) -> PyResult<()> {
        let sim = &mut self.inner;
        py.detach(|| {
            let scans: Vec<&str> = scan_ids.iter().map(String::as_str).collect();
            let vps: Vec<&str> = viewpoint_ids.iter().map(String::as_str).collect();
            sim.new_episode(&scans, &vps, &headings, &elevations)
        })
        .map_err(sim_err)
    }

    /// Episodes at random included viewpoints and headings of the scans.
    #[pyo3(name = "newRandomEpisode")]
    fn new_random_episode(
        &mut self,
        py: Python<'_>,
        #[pyo3(from_py_with = strings)] scan_ids: Vec<String>,
    ) -> PyResult<()> {
        let sim = &mut self.inner;
        py.detach(|| {
            let scans: Vec<&str> = scan_ids.iter().map(String::as_str).collect();
            sim.new_random_episode(&scans)
        })
        .map_err(sim_err)
    }

    /// The agents' states, live (they follow later actions), as a list; or,
    /// after v0.1's `init()`, a snapshot of the one agent's state.
    #[pyo3(name = "getState")]
    fn get_state(slf: &Bound<'_, Self>) -> PyResult<Py<PyAny>> {
        let py = slf.py();
        let this = slf.borrow();
        if this.v01 {
            let c = this.inner.config();
            let state = this.inner.states().first().cloned().ok_or_else(|| {
                PyRuntimeError::new_err("MatterSim: newEpisode must be called before getState")
            })?;
            let src = Source::Snapshot(Box::new(state), (c.width, c.height));
            return Ok(Py::new(py, PySimState { src })?.into_any());
        }
        let n = this.inner.states().len();
        drop(this);
        let states = (0..n)
            .map(|k| {
                let src = Source::Live(slf.clone().unbind(), k);
                Bound::new(py, PySimState { src })
            })
            .collect::<PyResult<Vec<_>>>()?;
        Ok(PyList::new(py, states)?.into_any().unbind())
    }

    /// Moves each agent to `navigableLocations[index]` (0 stays) and turns
    /// by `heading` / tilts by `elevation` (radians; discretized: one step
    /// by sign). Lists, one entry per agent, or v0.1's three numbers.
    #[pyo3(name = "makeAction")]
    fn make_action(
        &mut self,
        #[pyo3(from_py_with = indices)] index: Vec<i64>,
        #[pyo3(from_py_with = numbers)] heading: Vec<f64>,
        #[pyo3(from_py_with = numbers)] elevation: Vec<f64>,
    ) -> PyResult<()> {
        self.inner
            .make_action(&index, &heading, &elevation)
            .map_err(sim_err)
    }

    fn close(&mut self) {
        self.inner.close();
    }

    #[pyo3(name = "resetTimers")]
    fn reset_timers(&mut self) {
        self.inner.reset_timers();
    }

    #[pyo3(name = "timingInfo")]
    fn timing_info(&self) -> String {
        self.inner.timing_info()
    }
}
