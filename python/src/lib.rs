//! `humanflow._humanflow`: the engine's calls for the Python package. The package's
//! `humanflow/__init__.py` checks and converts the arguments (dtype, shape, finiteness, with
//! errors naming the argument) and wraps the results; this module checks the shapes again, so
//! that no input reaches the engine unchecked, and releases the GIL while the GPU works.

use std::sync::{Arc, Mutex};

use humanflow::motion::follow::Follow;
use humanflow::motion::skeleton::J;
use humanflow::motion::window::Frame;
use humanflow::streaming::{Estimate, Tracker, TrackerSettings};
use humanflow::tracking::SceneScan;
use humanflow::Error;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

/// The engine's error as the Python exception a caller expects: bad input or a malformed file
/// is a `ValueError`, a file that cannot be read an `OSError`, the rest (the adapter, the GPU)
/// a `RuntimeError`. The message is the engine's, naming what is wrong.
fn to_py(e: Error) -> PyErr {
    let text = e.to_string();
    match e {
        Error::Io { .. } | Error::Write { .. } => PyOSError::new_err(text),
        Error::Input { .. }
        | Error::Shape { .. }
        | Error::DataLength { .. }
        | Error::Weights { .. }
        | Error::Motion(_)
        | Error::Pcd(_)
        | Error::Mesh(_) => PyValueError::new_err(text),
        _ => PyRuntimeError::new_err(text),
    }
}

/// Navigation's error likewise: a refused argument or MPC problem is a `ValueError`, the
/// engine's and the lab's errors as theirs.
fn nav_to_py(e: humanflow_navigation::Error) -> PyErr {
    use humanflow_navigation::Error as Nav;
    match e {
        Nav::Engine(e) => to_py(e),
        e @ (Nav::Input { .. } | Nav::Mpc(humanflow_navigation::mpc::MpcError::Input(_))) => {
            PyValueError::new_err(e.to_string())
        }
        e => PyRuntimeError::new_err(e.to_string()),
    }
}

fn bad(name: &str, problem: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{name}: {problem}"))
}

/// `[T, 22, 3]` joints: frames, and which joints are seen (every coordinate finite). An
/// infinite coordinate is an error naming the frame and joint.
fn joints_of(
    name: &str,
    a: &PyReadonlyArrayDyn<'_, f32>,
) -> PyResult<(Vec<Frame>, Vec<[bool; J]>)> {
    let shape = a.shape();
    if shape.len() != 3 || shape[1] != J || shape[2] != 3 {
        return Err(bad(name, format!("shape {shape:?}, expected [T, {J}, 3]")));
    }
    if shape[0] == 0 {
        return Err(bad(name, "0 frames"));
    }
    let v = a.as_array();
    let mut frames = Vec::with_capacity(shape[0]);
    let mut seen = Vec::with_capacity(shape[0]);
    for t in 0..shape[0] {
        let mut f = [[f64::NAN; 3]; J];
        let mut s = [false; J];
        for j in 0..J {
            let p = [v[[t, j, 0]], v[[t, j, 1]], v[[t, j, 2]]];
            if p.iter().any(|c| c.is_infinite()) {
                return Err(bad(name, format!("frame {t}, joint {j}: infinite coordinate {p:?} (NaN marks an unobserved joint)")));
            }
            if p.iter().all(|c| c.is_finite()) {
                f[j] = p.map(f64::from);
                s[j] = true;
            }
        }
        frames.push(f);
        seen.push(s);
    }
    Ok((frames, seen))
}

/// Joints at `fps` at the model's 10 fps, resampled as the engine's file loader does
/// (`JointsFile::resampled_with_visibility`).
fn resampled(
    frames: Vec<Frame>,
    visible: Vec<[bool; J]>,
    fps: f64,
) -> PyResult<(Vec<Frame>, Vec<[bool; J]>)> {
    use humanflow::motion::joints_file::{JointsFile, MAX_FPS, MIN_FPS};
    if !(MIN_FPS..=MAX_FPS).contains(&fps) {
        return Err(bad(
            "fps",
            format!("{fps}, must be in [{MIN_FPS}, {MAX_FPS}]"),
        ));
    }
    if (fps - humanflow::motion::window::FPS).abs() < 1e-9 {
        return Ok((frames, visible));
    }
    let (f, v) = JointsFile {
        frames,
        visible,
        fps: Some(fps),
    }
    .resampled_with_visibility(fps);
    if f.is_empty() {
        return Err(bad(
            "joints",
            format!("no frame at 10 fps from this clip at {fps} fps"),
        ));
    }
    Ok((f, v))
}

fn points_of(name: &str, a: &PyReadonlyArrayDyn<'_, f32>) -> PyResult<Vec<[f64; 3]>> {
    let shape = a.shape();
    if shape.len() != 2 || shape[1] != 3 {
        return Err(bad(name, format!("shape {shape:?}, expected [N, 3]")));
    }
    if shape[0] == 0 {
        return Err(bad(name, "0 points"));
    }
    let v = a.as_array();
    (0..shape[0])
        .map(|i| {
            let p = [v[[i, 0]], v[[i, 1]], v[[i, 2]]];
            if p.iter().all(|c| c.is_finite()) {
                Ok(p.map(f64::from))
            } else {
                Err(bad(name, format!("point {i} is not finite: {p:?}")))
            }
        })
        .collect()
}

fn finite3(name: &str, p: [f64; 3]) -> PyResult<[f64; 3]> {
    if p.iter().all(|c| c.is_finite()) {
        Ok(p)
    } else {
        Err(bad(name, format!("{p:?} is not finite")))
    }
}

fn frames_array<'py>(py: Python<'py>, frames: &[Frame]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f32> = frames
        .iter()
        .flat_map(|f| f.iter().flat_map(|p| p.map(|c| c as f32)))
        .collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([frames.len(), J, 3])?
        .into_any())
}

fn rows_array<'py>(py: Python<'py>, rows: &[[f64; J]]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f32> = rows.iter().flat_map(|r| r.map(|v| v as f32)).collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([rows.len(), J])?
        .into_any())
}

/// The following asked for: None where neither value is given (the weights file's own), else
/// each value given over the file's own.
fn follow_of(
    model: &humanflow::Model,
    prior: Option<f64>,
    sigma: Option<f64>,
) -> PyResult<Option<Follow>> {
    if prior.is_none() && sigma.is_none() {
        return Ok(None);
    }
    Ok(Some(
        model.follow().map_err(to_py)?.with_given(prior, sigma),
    ))
}

/// A motion model on its adapter (`humanflow.Model` wraps it).
#[pyclass(module = "humanflow._humanflow", frozen)]
struct NativeModel {
    inner: Arc<humanflow::Model>,
}

#[pymethods]
impl NativeModel {
    /// The file it was loaded from.
    #[getter]
    fn path(&self) -> String {
        self.inner.path().display().to_string()
    }

    /// The adapter's name.
    #[getter]
    fn adapter(&self) -> String {
        self.inner.gpu().adapter_name().to_string()
    }

    /// The weights file's own following: (prior metres, sigma frames).
    #[getter]
    fn follow(&self) -> PyResult<(f64, f64)> {
        let f = self.inner.follow().map_err(to_py)?;
        Ok((f.prior, f.sigma))
    }

    /// Track: returns (samples [S,T,22,3], mean [T,22,3], spread [T,22], observed [T,22],
    /// windows).
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (joints, fps, scene, sensor, samples, forecast, seed, observed, stride, follow_prior, follow_sigma))]
    fn track<'py>(
        &self,
        py: Python<'py>,
        joints: PyReadonlyArrayDyn<'py, f32>,
        fps: f64,
        scene: Option<PyReadonlyArrayDyn<'py, f32>>,
        sensor: [f64; 3],
        samples: usize,
        forecast: usize,
        seed: u64,
        observed: Option<usize>,
        stride: usize,
        follow_prior: Option<f64>,
        follow_sigma: Option<f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let follow = follow_of(&self.inner, follow_prior, follow_sigma)?;
        let (frames, visible) = joints_of("joints", &joints)?;
        let (frames, visible) = resampled(frames, visible, fps)?;
        let scene = match scene {
            Some(s) => Some(SceneScan {
                sensor: finite3("sensor", sensor)?,
                points: points_of("scene", &s)?,
            }),
            None => None,
        };
        let model = self.inner.clone();
        let out = py
            .detach(move || {
                let mut call = model
                    .track(&frames)
                    .visible(&visible)
                    .samples(samples)
                    .forecast(forecast)
                    .seed(seed)
                    .stride(stride);
                if let Some(f) = follow {
                    call = call.follow(f);
                }
                if let Some(n) = observed {
                    call = call.observed(n);
                }
                if let Some(s) = &scene {
                    call = call.scene(s);
                }
                call.run()
            })
            .map_err(to_py)?;
        let s = out.samples.len();
        let t = out.mean.len();
        let flat: Vec<f32> = out
            .samples
            .iter()
            .flatten()
            .flat_map(|f| f.iter().flat_map(|p| p.map(|c| c as f32)))
            .collect();
        let samples = PyArray1::from_vec(py, flat).reshape([s, t, J, 3])?;
        let obs: Vec<bool> = out.observed.iter().flatten().copied().collect();
        let obs = PyArray1::from_vec(py, obs).reshape([t, J])?;
        let windows: Vec<usize> = out.windows.clone();
        (
            samples,
            frames_array(py, &out.mean)?,
            rows_array(py, &out.spread)?,
            obs,
            windows,
        )
            .into_pyobject(py)
            .map(|o| o.into_any())
    }
}

/// Open a motion model: the file at `path`, or the default (`$HUMANFLOW_WEIGHTS`, then
/// `weights/humanflow-default.safetensors.gz` under the working directory, then the engine's
/// source tree).
#[pyfunction]
#[pyo3(signature = (path=None))]
fn load(py: Python<'_>, path: Option<std::path::PathBuf>) -> PyResult<NativeModel> {
    let m = py
        .detach(move || match path {
            Some(p) => humanflow::Model::open(p),
            None => humanflow::Model::open_default(),
        })
        .map_err(to_py)?;
    Ok(NativeModel { inner: Arc::new(m) })
}

/// The streaming tracker on a model (`humanflow.Tracker` wraps it).
#[pyclass(module = "humanflow._humanflow", frozen)]
struct NativeTracker {
    inner: Mutex<Tracker<'static>>,
}

fn estimate<'py>(py: Python<'py>, e: &Estimate) -> PyResult<Bound<'py, PyAny>> {
    let cur: Vec<f32> = e.current.iter().flat_map(|p| p.map(|c| c as f32)).collect();
    let spread: Vec<f32> = e.current_spread.iter().map(|&v| v as f32).collect();
    (
        e.frame,
        PyArray1::from_vec(py, cur).reshape([J, 3])?,
        PyArray1::from_vec(py, spread),
        frames_array(py, &e.forecast)?,
        rows_array(py, &e.forecast_spread)?,
        e.observed,
    )
        .into_pyobject(py)
        .map(|o| o.into_any())
}

#[pymethods]
impl NativeTracker {
    #[new]
    #[pyo3(signature = (model, history, samples, seed, follow_prior, follow_sigma))]
    fn new(
        py: Python<'_>,
        model: &NativeModel,
        history: usize,
        samples: usize,
        seed: u64,
        follow_prior: Option<f64>,
        follow_sigma: Option<f64>,
    ) -> PyResult<Self> {
        let follow = follow_of(&model.inner, follow_prior, follow_sigma)?;
        let m = model.inner.clone();
        let t = py
            .detach(move || {
                Tracker::shared(
                    m.shared_gpu().clone(),
                    m.model().motion()?,
                    TrackerSettings {
                        history,
                        samples,
                        seed,
                        follow,
                    },
                )
            })
            .map_err(to_py)?;
        Ok(NativeTracker {
            inner: Mutex::new(t),
        })
    }

    /// Push one frame `[22, 3]` (NaN = unobserved): returns (frame, current [22,3], spread
    /// [22], forecast [F,22,3], forecast spread [F,22], observed frames).
    fn push<'py>(
        &self,
        py: Python<'py>,
        joints: PyReadonlyArrayDyn<'py, f32>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let shape = joints.shape();
        if shape != [J, 3] {
            return Err(bad("joints", format!("shape {shape:?}, expected [{J}, 3]")));
        }
        let v = joints.as_array();
        let mut f = [[f64::NAN; 3]; J];
        let mut seen = [false; J];
        for j in 0..J {
            let p = [v[[j, 0]], v[[j, 1]], v[[j, 2]]];
            if p.iter().any(|c| c.is_infinite()) {
                return Err(bad(
                    "joints",
                    format!("joint {j}: infinite coordinate {p:?}"),
                ));
            }
            if p.iter().all(|c| c.is_finite()) {
                f[j] = p.map(f64::from);
                seen[j] = true;
            }
        }
        let e = py
            .detach(|| {
                let mut t = self.inner.lock().unwrap_or_else(|e| e.into_inner());
                t.push(&f, &seen)
            })
            .map_err(to_py)?;
        estimate(py, &e)
    }

    /// Forget the stream; the plan is kept.
    fn reset(&self) {
        self.inner.lock().unwrap_or_else(|e| e.into_inner()).reset();
    }

    /// The scene scan (world frame) later windows are cast from, or None.
    #[pyo3(signature = (points, sensor))]
    fn set_scene(
        &self,
        points: Option<PyReadonlyArrayDyn<'_, f32>>,
        sensor: [f64; 3],
    ) -> PyResult<()> {
        let scene = match points {
            Some(p) => Some(SceneScan {
                sensor: finite3("sensor", sensor)?,
                points: points_of("scene", &p)?,
            }),
            None => None,
        };
        self.inner
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .set_scene(scene);
        Ok(())
    }
}

/// The MAV policy with its safety layer (`humanflow.Policy` wraps it).
#[pyclass(module = "humanflow._humanflow", frozen)]
struct NativePolicy {
    inner: Mutex<humanflow_navigation::Policy>,
}

#[pymethods]
impl NativePolicy {
    #[new]
    #[pyo3(signature = (policy, motion, samples))]
    fn new(
        py: Python<'_>,
        policy: Option<std::path::PathBuf>,
        motion: Option<std::path::PathBuf>,
        samples: usize,
    ) -> PyResult<Self> {
        let p = py
            .detach(move || match (policy, motion) {
                (None, None) if samples == 16 => humanflow_navigation::Policy::open_default(),
                (p, m) => {
                    let (dp, dm) = humanflow_navigation::DEFAULT_POLICY_FILES;
                    let pick = |f: Option<std::path::PathBuf>, d: &str| {
                        f.unwrap_or_else(|| humanflow::api::shipped_file(d))
                    };
                    humanflow_navigation::Policy::open(pick(p, dp), pick(m, dm), samples)
                }
            })
            .map_err(nav_to_py)?;
        Ok(NativePolicy {
            inner: Mutex::new(p),
        })
    }

    /// One step: returns (controls [H, 3] float64, fallback, unverified).
    fn act<'py>(
        &self,
        py: Python<'py>,
        state: Vec<f64>,
        goal: [f64; 3],
        observed: PyReadonlyArrayDyn<'py, f32>,
    ) -> PyResult<Bound<'py, PyAny>> {
        use humanflow_navigation::mav::NX;
        let state: [f64; NX] = state
            .try_into()
            .map_err(|s: Vec<f64>| bad("state", format!("{} values, expected {NX}", s.len())))?;
        let (frames, visible) = joints_of("observed", &observed)?;
        // A hidden joint holds its last seen position, as the simulator gives it.
        let mut held = frames.clone();
        for t in 0..held.len() {
            for j in 0..J {
                if !visible[t][j] {
                    match (0..t).rev().find(|&u| visible[u][j]) {
                        Some(u) => held[t][j] = frames[u][j],
                        None => {
                            return Err(bad(
                                "observed",
                                format!("frame {t}, joint {j}: unobserved and never seen before"),
                            ))
                        }
                    }
                }
            }
        }
        let plan = py
            .detach(|| {
                let mut p = self.inner.lock().unwrap_or_else(|e| e.into_inner());
                p.act(&humanflow_navigation::PolicyInput {
                    state,
                    goal,
                    observed: &held,
                    visible: &visible,
                })
            })
            .map_err(nav_to_py)?;
        let h = plan.controls.len();
        let flat: Vec<f64> = plan.controls.iter().flatten().copied().collect();
        (
            PyArray1::from_vec(py, flat).reshape([h, 3])?,
            plan.fallback,
            plan.unverified,
        )
            .into_pyobject(py)
            .map(|o| o.into_any())
    }
}

/// Defaults the Python layer shows in its signatures.
#[pyfunction]
fn defaults() -> (usize, usize) {
    let t = TrackerSettings::default();
    (t.history, humanflow_navigation::mav::NX)
}

/// The engine's checks of a config (JSON text), as it reads an engine file's: every problem,
/// none where the engine accepts it. The exporter (tools/export.py) calls this instead of
/// keeping checks of its own.
#[pyfunction]
fn config_problems(config_json: &str) -> Vec<String> {
    humanflow::weights::Config::from_json_checked(config_json)
        .err()
        .unwrap_or_default()
}

/// The tensor manifest (JSON text) of a config the engine accepts: every tensor's name, shape,
/// whether it stays f32, and whether it is a latent input; and the names' roots. A config the
/// engine refuses is a ValueError listing its problems.
#[pyfunction]
fn tensor_manifest(config_json: &str) -> PyResult<String> {
    let cfg = humanflow::weights::Config::from_json_checked(config_json)
        .map_err(|p| PyValueError::new_err(format!("config: {}", p.join("; "))))?;
    Ok(cfg.manifest().to_json().to_string())
}

/// The first part of every tensor name an engine file may hold.
#[pyfunction]
fn tensor_roots() -> Vec<&'static str> {
    humanflow::weights::manifest::ROOTS.to_vec()
}

#[pymodule]
fn _humanflow(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(load, m)?)?;
    m.add_function(wrap_pyfunction!(defaults, m)?)?;
    m.add_function(wrap_pyfunction!(config_problems, m)?)?;
    m.add_function(wrap_pyfunction!(tensor_manifest, m)?)?;
    m.add_function(wrap_pyfunction!(tensor_roots, m)?)?;
    m.add_class::<NativeModel>()?;
    m.add_class::<NativeTracker>()?;
    m.add_class::<NativePolicy>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
