//! `shearjam._shearjam`: the compiled half of the Python package `shearjam`.
//!
//! It holds what needs the host crate: a run of one state point through the
//! code of `shearjam run` ([`run_point`]) and of `shearjam run --resume`
//! ([`resume_point`]), the whole command line for the package's `shearjam`
//! command ([`cli_main`], the host's `cli::main_with_args`), the kernel for
//! a loop of one's own ([`PySystem`]), and exact readers of the files a run
//! writes ([`read_csv`], [`read_xyz`]). The Python half (`shearjam/`)
//! builds the result objects, reads sweeps and is the command's entry point
//! (`shearjam/_cli.py`).
//!
//! Configuration keys arrive as a dict and become a TOML table that goes
//! through [`shearjam::config::resolve`], the function the CLI's file and
//! `--set` go through: the same checks, the same one-line messages
//! (raised as `ValueError`).

use numpy::ndarray::{Array2, ArrayView1};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::exceptions::{PyKeyboardInterrupt, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyString};
use shearjam::config::{self, ConfigError, EnsembleKind, RunConfig};
use shearjam::error::{one_line, RunError};
use shearjam::neighbours::HostList;
use shearjam::run::{self, RunOptions, Status};
use shearjam::signals::StopFlag;
use shearjam_kernel::{Integrator, System};
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

/// How often a running `run` looks for Ctrl-C (Python's pending signals).
const SIGNAL_POLL: Duration = Duration::from_millis(50);
/// Steps between two looks for Ctrl-C in `System.step(k)`.
const STEP_SIGNAL_POLL: u64 = 256;

/// A host error as a Python exception: bad input (a [`RunError::Input`]) is
/// a `ValueError` with the CLI's one-line message (what follows its
/// `error: `), anything else a `RuntimeError` with the error's chain on one
/// line.
fn py_err(e: anyhow::Error) -> PyErr {
    match e.downcast_ref::<RunError>() {
        Some(input) => PyValueError::new_err(input.to_string()),
        None => PyRuntimeError::new_err(one_line(&e)),
    }
}

/// A configuration error as a `ValueError`.
fn config_err(e: ConfigError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A keyword argument as a TOML value: `bool`, `int` (64-bit), `float` and
/// `str` are what the configuration keys take (numpy scalars included);
/// anything else is a `TypeError`.
fn toml_value(key: &str, v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return match v.extract::<i64>() {
            Ok(i) => Ok(toml::Value::Integer(i)),
            Err(_) => Err(PyValueError::new_err(format!(
                "{key} = {} is out of range: not a 64-bit integer",
                v.str()?
            ))),
        };
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    // numpy scalars: np.int64 has __index__, np.float32 __float__.
    let type_name = v.get_type().name()?.to_string();
    if type_name.starts_with("bool") {
        return Ok(toml::Value::Boolean(v.is_truthy()?));
    }
    if v.hasattr("__index__")? {
        if let Ok(i) = v.extract::<i64>() {
            return Ok(toml::Value::Integer(i));
        }
    }
    if type_name.starts_with("float") {
        if let Ok(x) = v.extract::<f64>() {
            return Ok(toml::Value::Float(x));
        }
    }
    Err(PyTypeError::new_err(format!(
        "{key} = {}: a configuration value is a bool, an int, a float or a str, not {type_name}",
        v.repr()?
    )))
}

/// The validated configuration of the keyword arguments `kw` (a `None`
/// value means the key is not given: its default, or unset).
fn resolve(kw: Option<&Bound<'_, PyDict>>) -> PyResult<RunConfig> {
    let mut table = toml::Table::new();
    if let Some(kw) = kw {
        for (k, v) in kw.iter() {
            let key: String = k.extract()?;
            if !config::key_names().any(|name| name == key) {
                return Err(config_err(ConfigError::UnknownKey { key }));
            }
            if v.is_none() {
                continue;
            }
            let value = toml_value(&key, &v)?;
            table.insert(key, value);
        }
    }
    Ok(config::resolve(&table).map_err(config_err)?.config)
}

/// The configuration the keyword arguments resolve to, as the
/// `config.toml` a run would write (checked exactly as `run` checks it).
#[pyfunction]
#[pyo3(signature = (**config))]
fn resolve_config(config: Option<&Bound<'_, PyDict>>) -> PyResult<String> {
    Ok(resolve(config)?.to_toml())
}

/// The options of a run from Python: the CLI's flags of the same names
/// (`progress` is the inverse of `--quiet`).
fn run_options(allow_unstable: bool, allow_long: bool, progress: bool) -> RunOptions {
    RunOptions {
        allow_unstable,
        quiet: !progress,
        allow_long,
        threads: None,
        locked: false,
    }
}

/// Runs `work` (a run of `shearjam run`'s code) on a thread of its own with
/// the GIL released, and looks for Ctrl-C (Python's pending signals) every
/// [`SIGNAL_POLL`]: a `KeyboardInterrupt` there makes the run checkpoint
/// and stop, and gives `"interrupted"`; a signal handler of the user's that
/// raises another exception stops the run too, and that exception is
/// raised. Ctrl-C pressed again while the checkpoint is written is taken
/// in (the checkpoint is finished first; the caller's `KeyboardInterrupt`
/// then says where it is).
fn drive<F>(py: Python<'_>, work: F) -> PyResult<&'static str>
where
    F: FnOnce(&StopFlag) -> anyhow::Result<Status> + Send + 'static,
{
    let stop = StopFlag::new();
    let (tx, rx) = mpsc::channel::<()>();
    let worker = {
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("shearjam-run".into())
            .spawn(move || {
                let result = work(&stop);
                drop(tx);
                result
            })
            .map_err(|e| PyRuntimeError::new_err(format!("cannot start the run's thread: {e}")))?
    };
    // A Mutex only so that the waiting closure is Send (pyo3's `detach`).
    let rx = std::sync::Mutex::new(rx);
    let mut interrupted = false;
    let mut other: Option<PyErr> = None;
    loop {
        let finished = py.detach(|| {
            let rx = rx.lock().unwrap_or_else(|e| e.into_inner());
            matches!(
                rx.recv_timeout(SIGNAL_POLL),
                Err(mpsc::RecvTimeoutError::Disconnected) | Ok(())
            )
        });
        if finished {
            break;
        }
        if let Err(e) = py.check_signals() {
            // The run sees the request at its next step, checkpoints and
            // returns.
            stop.request();
            if e.is_instance_of::<PyKeyboardInterrupt>(py) {
                interrupted = true;
            } else if other.is_none() {
                other = Some(e);
            }
        }
    }
    let joined = py.detach(|| worker.join());
    let result = joined.map_err(|_| {
        PyRuntimeError::new_err("the run failed with a panic (a bug; its message is on stderr)")
    })?;
    let status = result.map_err(py_err)?;
    if let Some(e) = other {
        return Err(e);
    }
    Ok(match status {
        Status::Interrupted => "interrupted",
        // Finished before it saw the request: a complete run.
        Status::Done if !interrupted => "done",
        Status::Jammed if !interrupted => "jammed",
        Status::Done | Status::Jammed => "interrupted after it finished",
    })
}

/// Runs one state point into the new or empty folder `out`, as `shearjam
/// run --out OUT` with these keys, and returns its status: "done",
/// "jammed", or after Ctrl-C "interrupted" (checkpointed in `out`) or
/// "interrupted after it finished" (complete all the same). The GIL is
/// released while it runs.
#[pyfunction]
#[pyo3(signature = (out, allow_unstable=false, allow_long=false, progress=false, **config))]
fn run_point(
    py: Python<'_>,
    out: PathBuf,
    allow_unstable: bool,
    allow_long: bool,
    progress: bool,
    config: Option<&Bound<'_, PyDict>>,
) -> PyResult<&'static str> {
    let cfg = resolve(config)?;
    let opts = run_options(allow_unstable, allow_long, progress);
    drive(py, move |stop| run::start(&cfg, &out, &opts, stop))
}

/// Continues the interrupted run in `dir`, as `shearjam run --resume DIR`
/// (the same code: its checks, its one-line refusals as `ValueError`);
/// returns as [`run_point`].
#[pyfunction]
#[pyo3(signature = (dir, allow_unstable=false, allow_long=false, progress=false))]
fn resume_point(
    py: Python<'_>,
    dir: PathBuf,
    allow_unstable: bool,
    allow_long: bool,
    progress: bool,
) -> PyResult<&'static str> {
    let opts = run_options(allow_unstable, allow_long, progress);
    drive(py, move |stop| run::resume(&dir, &opts, stop))
}

/// The `shearjam` command line, run in this process: `argv` as the
/// binary's (the first is the program's name), the exit code returned (the
/// binary's codes; help and errors printed as the binary prints them).
/// `program` is the file that runs this command (the package's console
/// script), named in the job scripts `sweep slurm` writes. The GIL is
/// released while it runs. Call it with SIGINT at its default (the
/// package's `shearjam` command does): `run`, `sweep run` and `reproduce`
/// install the binary's handlers, so that Ctrl-C checkpoints and exits 3,
/// and a second Ctrl-C exits 130 at once.
#[pyfunction]
#[pyo3(signature = (argv, program=None))]
fn cli_main(py: Python<'_>, argv: Vec<std::ffi::OsString>, program: Option<PathBuf>) -> u8 {
    if let Some(p) = program {
        shearjam::cli::set_program(p);
    }
    py.detach(move || shearjam::cli::main_with_args(argv))
}

/// Reads a CSV file of numbers with a header line (`timeseries.csv`,
/// `gx.csv`) exactly (Rust's correctly rounded parse of the shortest
/// round-trip text shearjam writes): the column names and a 2-D float64
/// array, rows by columns; an empty cell is NaN.
#[pyfunction]
fn read_csv<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<(Vec<String>, Bound<'py, PyArray2<f64>>)> {
    let text = std::fs::read_to_string(&path)
        .map_err(|e| pyo3::exceptions::PyOSError::new_err(format!("{}: {e}", path.display())))?;
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .ok_or_else(|| PyValueError::new_err(format!("{}: empty file", path.display())))?
        .split(',')
        .map(str::to_owned)
        .collect();
    let cols = header.len();
    let mut values = Vec::new();
    let mut rows = 0usize;
    for (i, line) in lines.enumerate() {
        if line.is_empty() {
            continue;
        }
        let before = values.len();
        for cell in line.split(',') {
            let v = if cell.is_empty() {
                f64::NAN
            } else {
                cell.parse::<f64>().map_err(|_| {
                    PyValueError::new_err(format!(
                        "{} line {}: {cell:?} is not a number",
                        path.display(),
                        i + 2
                    ))
                })?
            };
            values.push(v);
        }
        if values.len() - before != cols {
            return Err(PyValueError::new_err(format!(
                "{} line {}: {} cells, the header has {cols}",
                path.display(),
                i + 2,
                values.len() - before
            )));
        }
        rows += 1;
    }
    let array = Array2::from_shape_vec((rows, cols), values)
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    Ok((header, array.into_pyarray(py)))
}

/// Reads an extended XYZ file (`final.xyz`) with shearjam's reader: a dict
/// of `x`, `y`, `radius` (float64 arrays), `lx`, `ly`, `gamma`, `strain`,
/// `time` and `step`.
#[pyfunction]
fn read_xyz<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let snap =
        shearjam::io::xyz::read_xyz(&path).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let d = PyDict::new(py);
    d.set_item("lx", snap.lx)?;
    d.set_item("ly", snap.ly)?;
    d.set_item("gamma", snap.gamma)?;
    d.set_item("strain", snap.strain)?;
    d.set_item("time", snap.time)?;
    d.set_item("step", snap.step)?;
    d.set_item("x", PyArray1::from_vec(py, snap.x))?;
    d.set_item("y", PyArray1::from_vec(py, snap.y))?;
    d.set_item("radius", PyArray1::from_vec(py, snap.radius))?;
    Ok(d)
}

/// The kernel for a loop of your own: the state `shearjam run` starts from
/// with these keys (the same random packing, neighbour list and time step),
/// stepped by `step(k)` with the configuration's integrator at the fixed
/// `dt`, measured by `measure()`.
///
/// Only `scalar = "f64"`. Unlike a run, the system never changes its dt (a
/// run's automatic dt follows the flow step by step, and its time series
/// records it in the `dt` column): with a fixed `dt`, `step` reproduces a
/// run's bits; with an automatic one, until the run first changed it.
///
/// `x`, `y` and `radius` are read-only numpy views of the kernel's own
/// arrays (no copy): they show the current state after every `step`, and
/// hold the System alive. `positions` is an (n, 2) copy.
#[pyclass(name = "System", module = "shearjam")]
struct PySystem {
    sys: System<f64, Vec<f64>>,
    cells: HostList<f64>,
    dt: f64,
    integrator: Integrator,
    ensemble: EnsembleKind,
    steps: u64,
    time: f64,
    lambda_max: f64,
    unstable: bool,
}

/// A read-only numpy view of `data`, which lives inside `owner`.
///
/// # Safety
/// `data` must stay allocated, and never be reallocated, while `owner` is
/// alive (the kernel's arrays have a fixed length).
unsafe fn view<'py>(data: &[f64], owner: Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let a = PyArray1::borrow_from_array(&ArrayView1::from(data), owner);
    a.getattr("flags")?.setattr("writeable", false)?;
    Ok(a)
}

/// The energy and the contacts of a report: per particle under
/// `timeseries.csv`'s names, with its arithmetic (the same bits), and as
/// totals.
fn set_energy_and_contacts(
    d: &Bound<'_, PyDict>,
    energy: f64,
    contacts: u32,
    n: usize,
) -> PyResult<()> {
    let inv_n = 1.0 / n as f64;
    d.set_item("energy_per_particle", energy * inv_n)?;
    d.set_item("energy_total", energy)?;
    d.set_item("contact_number", 2.0 * f64::from(contacts) * inv_n)?;
    d.set_item("contact_pairs", contacts)?;
    Ok(())
}

/// A report as `shearjam._Report`: a dict whose retired keys (`energy`,
/// `contacts`) raise a KeyError that names their successors.
fn report(d: Bound<'_, PyDict>) -> PyResult<Bound<'_, PyAny>> {
    let py = d.py();
    py.import("shearjam")?.getattr("_Report")?.call1((d,))
}

#[pymethods]
impl PySystem {
    /// `System(**config)`: any `shearjam run` key (`n`, `rho`, `seed`,
    /// `ensemble`, `sigma` or `rate`, `dt`, `integrator`, ...), checked as
    /// a run checks them; `allow_unstable=True` accepts a `dt` above the
    /// stability limit.
    #[new]
    #[pyo3(signature = (allow_unstable=false, **config))]
    fn new(allow_unstable: bool, config: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let cfg = resolve(config)?;
        let opts = RunOptions {
            allow_unstable,
            quiet: true,
            allow_long: true,
            threads: None,
            locked: false,
        };
        let own = run::own_loop(&cfg, &opts).map_err(py_err)?;
        Ok(PySystem {
            sys: own.system,
            cells: own.cells,
            dt: own.dt,
            integrator: own.integrator,
            ensemble: cfg.ensemble,
            steps: 0,
            time: 0.0,
            lambda_max: own.lambda_max,
            unstable: own.unstable,
        })
    }

    /// Takes `k` steps; returns the last step's report, a dict with the
    /// quantities of a `timeseries.csv` row under its column names:
    /// `gamma_dot` (the strain the step advanced, over dt), and at the
    /// step's start `energy_per_particle` (U/N), `pressure`, `p_xy`,
    /// `contact_number` (z = 2 pairs / N), `max_speed`; and
    /// `gamma_dot_start`, `energy_total` (U), `contact_pairs` (overlapping
    /// pairs). The GIL is released while it steps (do not read the views
    /// from another thread meanwhile); Ctrl-C stops it between steps
    /// (KeyboardInterrupt), the steps taken kept.
    #[pyo3(signature = (k=1))]
    fn step<'py>(&mut self, py: Python<'py>, k: u64) -> PyResult<Bound<'py, PyAny>> {
        if k == 0 {
            return Err(PyValueError::new_err("k = 0: step takes k >= 1 steps"));
        }
        let (sys, cells, dt, method) = (&mut self.sys, &mut self.cells, self.dt, self.integrator);
        let (steps, time) = (&mut self.steps, &mut self.time);
        let mut last = None;
        let mut left = k;
        while left > 0 {
            // A chunk of steps with the GIL released, then a look for Ctrl-C.
            let chunk = left.min(STEP_SIGNAL_POLL);
            let rep = py.detach(|| {
                let mut rep = None;
                for _ in 0..chunk {
                    let r = shearjam::dispatch::step(sys, cells, dt, method)
                        .map_err(|e| format!("step {}: {e}", *steps + 1))?;
                    *steps += 1;
                    *time += dt;
                    rep = Some(r);
                }
                Ok::<_, String>(rep)
            });
            last = rep.map_err(PyRuntimeError::new_err)?;
            left -= chunk;
            if left > 0 {
                py.check_signals()?;
            }
        }
        let rep = last.expect("k >= 1 steps were taken");
        let n = self.sys.len();
        let d = PyDict::new(py);
        d.set_item("gamma_dot", rep.gamma_dot)?;
        d.set_item("gamma_dot_start", rep.gamma_dot_start)?;
        set_energy_and_contacts(&d, rep.energy, rep.contacts, n)?;
        d.set_item("pressure", rep.pressure)?;
        d.set_item("p_xy", rep.p_xy)?;
        d.set_item("max_speed", rep.max_speed)?;
        report(d)
    }

    /// One force evaluation of the current state: a dict of
    /// `energy_per_particle` (U/N), `energy_total` (U), `pressure`, `p_xy`,
    /// `contact_number` (z = 2 pairs / N), `contact_pairs`, `strain`
    /// (total), `gamma_dot` (dgamma/dt of this state in its ensemble) and
    /// `max_speed`: the names of `timeseries.csv`'s columns, and the same
    /// bits as the row of a step that starts from this state.
    fn measure<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let m = shearjam::dispatch::measure(&mut self.sys, &mut self.cells)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let geom = self.sys.geometry();
        let d = PyDict::new(py);
        set_energy_and_contacts(&d, m.energy, m.contacts, self.sys.len())?;
        d.set_item("pressure", m.pressure(geom))?;
        d.set_item("p_xy", m.p_xy(geom))?;
        d.set_item("strain", geom.total_strain())?;
        d.set_item("gamma_dot", m.gamma_dot)?;
        d.set_item("max_speed", m.max_speed)?;
        report(d)
    }

    /// Number of particles.
    #[getter]
    fn n(&self) -> usize {
        self.sys.len()
    }

    /// The time step (settable; a new value is not checked against the
    /// stability limit).
    #[getter]
    fn dt(&self) -> f64 {
        self.dt
    }

    #[setter(dt)]
    fn set_dt(&mut self, dt: f64) -> PyResult<()> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(PyValueError::new_err(format!(
                "dt = {dt} is out of range: accepted (0, inf)"
            )));
        }
        self.dt = dt;
        Ok(())
    }

    /// Steps taken.
    #[getter]
    fn steps(&self) -> u64 {
        self.steps
    }

    /// Time: steps times dt, summed step by step as a run does.
    #[getter]
    fn time(&self) -> f64 {
        self.time
    }

    /// Total strain (remaps Lx/Ly + gamma).
    #[getter]
    fn strain(&self) -> f64 {
        self.sys.geometry().total_strain()
    }

    /// The working strain, the box tilt in [-Lx/(2Ly), Lx/(2Ly)).
    #[getter]
    fn gamma(&self) -> f64 {
        self.sys.geometry().gamma()
    }

    /// `numpy.array([Lx, Ly, gamma])` (a copy).
    #[getter]
    fn r#box<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let g = self.sys.geometry();
        PyArray1::from_vec(py, vec![g.lx(), g.ly(), g.gamma()])
    }

    /// `lambda_max` of the start's stiffness estimate (the stability limit
    /// is 2 / lambda_max).
    #[getter]
    fn lambda_max(&self) -> f64 {
        self.lambda_max
    }

    /// Whether the `dt` is above the stability limit (allow_unstable=True).
    #[getter]
    fn unstable(&self) -> bool {
        self.unstable
    }

    /// `"stress"` or `"rate"`.
    #[getter]
    fn ensemble(&self) -> &'static str {
        self.ensemble.as_str()
    }

    /// `"ros2"` or `"heun"`.
    #[getter]
    fn integrator(&self) -> &'static str {
        self.integrator.name()
    }

    /// Reduced x coordinates, in [0, Lx): a read-only view (no copy).
    #[getter]
    fn x<'py>(slf: Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let this = slf.borrow();
        // SAFETY: the coordinates are a Vec of fixed length inside the
        // System object, which the view keeps alive.
        unsafe { view(this.sys.x(), slf.clone().into_any()) }
    }

    /// Reduced y coordinates, in [0, Ly): a read-only view (no copy).
    #[getter]
    fn y<'py>(slf: Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let this = slf.borrow();
        // SAFETY: as for `x`.
        unsafe { view(this.sys.y(), slf.clone().into_any()) }
    }

    /// Radii: a read-only view (no copy).
    #[getter]
    fn radius<'py>(slf: Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let this = slf.borrow();
        // SAFETY: as for `x`.
        unsafe { view(this.sys.radius(), slf.clone().into_any()) }
    }

    /// The positions as an (n, 2) array: a copy (the kernel stores x and y
    /// apart; `x` and `y` are the views).
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let n = self.sys.len();
        let mut a = Array2::<f64>::zeros((n, 2));
        for (i, (&x, &y)) in self.sys.x().iter().zip(self.sys.y()).enumerate() {
            a[[i, 0]] = x;
            a[[i, 1]] = y;
        }
        a.into_pyarray(py)
    }

    fn __len__(&self) -> usize {
        self.sys.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "shearjam.System(n={}, ensemble={:?}, integrator={:?}, dt={:e}, steps={}, strain={:e})",
            self.sys.len(),
            self.ensemble.as_str(),
            self.integrator.name(),
            self.dt,
            self.steps,
            self.sys.geometry().total_strain()
        )
    }
}

/// The compiled module.
#[pymodule]
fn _shearjam(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(run_point, m)?)?;
    m.add_function(wrap_pyfunction!(resume_point, m)?)?;
    m.add_function(wrap_pyfunction!(cli_main, m)?)?;
    m.add_function(wrap_pyfunction!(resolve_config, m)?)?;
    m.add_function(wrap_pyfunction!(read_csv, m)?)?;
    m.add_function(wrap_pyfunction!(read_xyz, m)?)?;
    m.add_class::<PySystem>()?;
    m.add("VERSION", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
