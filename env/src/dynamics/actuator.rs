//! An actuator stage in front of a motion model: saturation of the commanded acceleration
//! and steering rate, and a pure transport delay of a whole number of steps.

use super::Command;
use crate::state::EgoState;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use thiserror::Error;

/// Longest transport delay [`ActuatorConfig::validate`] accepts, in steps: 5 s at 10 Hz
/// (far beyond any real actuator; the delay line is allocated up front).
pub const MAX_DELAY_STEPS: usize = 50;

/// Why an actuator configuration is invalid.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ActuatorError {
    /// A limit is not a positive finite number (or min >= max).
    #[error("actuator limit `{name}` must be {expected}, got {value}")]
    BadLimit {
        /// Which limit.
        name: &'static str,
        /// What was expected.
        expected: &'static str,
        /// The value given.
        value: f64,
    },
    /// The transport delay exceeds [`MAX_DELAY_STEPS`].
    #[error(
        "actuator `delay_steps` must be at most {} (5 s at 10 Hz), got {steps}",
        MAX_DELAY_STEPS
    )]
    DelayTooLong {
        /// The delay given [steps].
        steps: usize,
    },
}

/// Configuration of the actuator stage. The default does nothing (no delay, no limits).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ActuatorConfig {
    /// Transport delay in simulation steps: the command issued at step k acts at step k + d.
    pub delay_steps: usize,
    /// Minimum commanded acceleration [m/s^2] (negative), if limited.
    pub min_accel: Option<f64>,
    /// Maximum commanded acceleration [m/s^2], if limited.
    pub max_accel: Option<f64>,
    /// Maximum |steering rate| [rad/s], if limited.
    pub max_steering_rate: Option<f64>,
}

impl ActuatorConfig {
    /// Checks the delay (at most [`MAX_DELAY_STEPS`]) and the limits.
    pub fn validate(&self) -> Result<(), ActuatorError> {
        if self.delay_steps > MAX_DELAY_STEPS {
            return Err(ActuatorError::DelayTooLong {
                steps: self.delay_steps,
            });
        }
        let check = |name, v: Option<f64>, ok: fn(f64) -> bool, expected| match v {
            Some(value) if !value.is_finite() || !ok(value) => Err(ActuatorError::BadLimit {
                name,
                expected,
                value,
            }),
            _ => Ok(()),
        };
        check(
            "min_accel",
            self.min_accel,
            |v| v < 0.0,
            "a negative number",
        )?;
        check(
            "max_accel",
            self.max_accel,
            |v| v > 0.0,
            "a positive number",
        )?;
        check(
            "max_steering_rate",
            self.max_steering_rate,
            |v| v > 0.0,
            "a positive number",
        )
    }
}

/// The per-episode actuator: saturates each command, then delays it by `delay_steps`.
/// While the delay line fills after [`Actuator::reset`], the vehicle receives the neutral
/// command (hold the current acceleration, no steering rate).
#[derive(Debug, Clone)]
pub struct Actuator {
    config: ActuatorConfig,
    line: VecDeque<Command>,
}

impl Actuator {
    /// A validated actuator stage.
    pub fn new(config: ActuatorConfig) -> Result<Self, ActuatorError> {
        config.validate()?;
        Ok(Self {
            config,
            line: VecDeque::with_capacity(config.delay_steps + 1),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ActuatorConfig {
        &self.config
    }

    /// Empties the delay line and fills it with the neutral command for `state`.
    pub fn reset(&mut self, state: &EgoState) {
        self.line.clear();
        for _ in 0..self.config.delay_steps {
            self.line.push_back(Command::new(state.ax, 0.0));
        }
    }

    /// Saturates `command`, pushes it into the delay line, and returns the command that acts now.
    pub fn apply(&mut self, command: Command) -> Command {
        let c = &self.config;
        let mut accel = command.accel;
        if let Some(lo) = c.min_accel {
            accel = accel.max(lo);
        }
        if let Some(hi) = c.max_accel {
            accel = accel.min(hi);
        }
        let mut rate = command.steering_rate;
        if let Some(m) = c.max_steering_rate {
            rate = rate.clamp(-m, m);
        }
        let saturated = Command::new(accel, rate);
        if c.delay_steps == 0 {
            return saturated;
        }
        self.line.push_back(saturated);
        self.line.pop_front().unwrap_or(saturated)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_by_whole_steps() {
        let mut a = Actuator::new(ActuatorConfig {
            delay_steps: 2,
            ..Default::default()
        })
        .unwrap();
        a.reset(&EgoState {
            ax: 0.5,
            ..Default::default()
        });
        let out: Vec<f64> = (1..=4)
            .map(|i| a.apply(Command::new(i as f64, 0.0)).accel)
            .collect();
        assert_eq!(out, vec![0.5, 0.5, 1.0, 2.0]);
    }

    #[test]
    fn saturates() {
        let mut a = Actuator::new(ActuatorConfig {
            min_accel: Some(-4.0),
            max_accel: Some(2.0),
            max_steering_rate: Some(0.5),
            ..Default::default()
        })
        .unwrap();
        assert_eq!(a.apply(Command::new(5.0, -3.0)), Command::new(2.0, -0.5));
        assert_eq!(a.apply(Command::new(-9.0, 0.1)), Command::new(-4.0, 0.1));
    }

    #[test]
    fn rejects_bad_limits() {
        let e = Actuator::new(ActuatorConfig {
            max_accel: Some(-1.0),
            ..Default::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("max_accel"));
        assert!(Actuator::new(ActuatorConfig {
            max_steering_rate: Some(f64::NAN),
            ..Default::default()
        })
        .is_err());
    }

    #[test]
    fn bounds_the_delay_before_allocating_the_line() {
        let at = |delay_steps| {
            Actuator::new(ActuatorConfig {
                delay_steps,
                ..Default::default()
            })
        };
        assert!(at(MAX_DELAY_STEPS).is_ok());
        for steps in [MAX_DELAY_STEPS + 1, usize::MAX] {
            let e = at(steps).unwrap_err();
            assert_eq!(e, ActuatorError::DelayTooLong { steps });
            assert!(e.to_string().contains("delay_steps"), "{e}");
        }
    }
}
