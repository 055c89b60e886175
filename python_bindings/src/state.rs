//! Ego states, trajectories and commands between Python and Rust: a state is a dict of the
//! [`STATE_FIELDS`] (missing fields are 0), a trajectory a list of such dicts or a
//! `(T, 12)` float64 array with the fields as columns, a command a dict
//! `{"accel", "steering_rate"}` or a pair.

use crate::errors::value_error;
use gapsim_env::dynamics::Command;
use gapsim_env::state::EgoState;
use gapsim_env::trajectory::Trajectory;
use numpy::PyReadonlyArray2;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};

/// The fields of an ego state (rear axle; body-frame velocities and accelerations), in the
/// column order of trajectory arrays.
pub const STATE_FIELDS: [&str; 12] = [
    "time_us",
    "x",
    "y",
    "heading",
    "vx",
    "vy",
    "ax",
    "ay",
    "steering_angle",
    "steering_rate",
    "yaw_rate",
    "yaw_accel",
];

fn values(s: &EgoState) -> [f64; 11] {
    [
        s.x,
        s.y,
        s.heading,
        s.vx,
        s.vy,
        s.ax,
        s.ay,
        s.steering_angle,
        s.steering_rate,
        s.yaw_rate,
        s.yaw_accel,
    ]
}

fn from_values(time_us: i64, v: [f64; 11]) -> EgoState {
    EgoState {
        time_us,
        x: v[0],
        y: v[1],
        heading: v[2],
        vx: v[3],
        vy: v[4],
        ax: v[5],
        ay: v[6],
        steering_angle: v[7],
        steering_rate: v[8],
        yaw_rate: v[9],
        yaw_accel: v[10],
    }
}

/// The state as a dict of [`STATE_FIELDS`] (`time_us` an int).
pub fn state_to_dict<'py>(py: Python<'py>, s: &EgoState) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("time_us", s.time_us)?;
    for (k, v) in STATE_FIELDS[1..].iter().zip(values(s)) {
        d.set_item(*k, v)?;
    }
    Ok(d)
}

/// A state from a dict of [`STATE_FIELDS`] (missing ones 0; unknown keys and non-finite
/// values are a `ValueError`).
pub fn state_from_dict(obj: &Bound<'_, PyAny>) -> PyResult<EgoState> {
    let d = obj
        .cast::<PyDict>()
        .map_err(|_| value_error("an ego state must be a dict of STATE_FIELDS"))?;
    for key in d.keys() {
        let k: String = key.extract()?;
        if !STATE_FIELDS.contains(&k.as_str()) {
            return Err(value_error(format!(
                "unknown ego state field '{k}': expected {}",
                STATE_FIELDS.join(", ")
            )));
        }
    }
    let time_us: i64 = match d.get_item("time_us")? {
        Some(v) => v.extract()?,
        None => 0,
    };
    let mut v = [0.0f64; 11];
    for (slot, k) in v.iter_mut().zip(&STATE_FIELDS[1..]) {
        if let Some(x) = d.get_item(*k)? {
            *slot = x.extract()?;
            if !slot.is_finite() {
                return Err(value_error(format!(
                    "ego state field '{k}' is not finite: {slot}"
                )));
            }
        }
    }
    Ok(from_values(time_us, v))
}

/// A trajectory from a list of state dicts or a `(T, 12)` float64 array.
pub fn trajectory_from_any(obj: &Bound<'_, PyAny>) -> PyResult<Trajectory> {
    let states = if let Ok(a) = obj.extract::<PyReadonlyArray2<f64>>() {
        let a = a.as_array();
        if a.ncols() != STATE_FIELDS.len() {
            return Err(value_error(format!(
                "a trajectory array needs {} columns ({}), got {}",
                STATE_FIELDS.len(),
                STATE_FIELDS.join(", "),
                a.ncols()
            )));
        }
        a.rows()
            .into_iter()
            .map(|r| {
                if r.iter().any(|x| !x.is_finite()) {
                    return Err(value_error("trajectory array values must be finite"));
                }
                let mut v = [0.0; 11];
                v.iter_mut()
                    .zip(r.iter().skip(1))
                    .for_each(|(s, x)| *s = *x);
                Ok(from_values(r[0].round() as i64, v))
            })
            .collect::<PyResult<Vec<_>>>()?
    } else {
        obj.try_iter()
            .map_err(|_| value_error("a trajectory is a list of state dicts or a (T, 12) array"))?
            .map(|item| state_from_dict(&item?))
            .collect::<PyResult<Vec<_>>>()?
    };
    Trajectory::new(states).map_err(value_error)
}

/// A command from a dict `{"accel", "steering_rate"}` or a pair (finite values).
pub fn command_from_any(obj: &Bound<'_, PyAny>) -> PyResult<Command> {
    let (accel, steering_rate): (f64, f64) = if let Ok(d) = obj.cast::<PyDict>() {
        let get = |k: &str| -> PyResult<f64> {
            d.get_item(k)?
                .ok_or_else(|| value_error(format!("command dict needs '{k}'")))?
                .extract()
        };
        (get("accel")?, get("steering_rate")?)
    } else {
        obj.extract().map_err(|_| {
            value_error("a command is a dict {'accel', 'steering_rate'} or a pair of floats")
        })?
    };
    if !(accel.is_finite() && steering_rate.is_finite()) {
        return Err(value_error(format!(
            "command is not finite: accel {accel}, steering_rate {steering_rate}"
        )));
    }
    Ok(Command::new(accel, steering_rate))
}

/// The command as a dict `{"accel", "steering_rate"}`.
pub fn command_to_dict<'py>(py: Python<'py>, c: Command) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("accel", c.accel)?;
    d.set_item("steering_rate", c.steering_rate)?;
    Ok(d)
}
