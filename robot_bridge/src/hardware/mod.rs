//! The robot's hardware behind one trait, with two backends: the virtual robot (the sim's
//! snake with shifted parameters, [`RealityGap`]; cargo feature `virtual`, on by default)
//! and the Raspberry Pi (GPIO PWM valves and an I2C ADC; cargo feature `rpi`).
//!
//! **Complete antagonism.** Each link has two 3-port/2-state valves, `a` and `b`. The signed
//! duty cycle `mu` of Eq. 1 opens valve `a` for the fraction `mu` of each PWM period when
//! `mu > 0` (valve `b` stays closed, its chamber vented) and valve `b` for `-mu` when
//! `mu < 0`. Venting every chamber is `mu = 0` on every link: both valves closed, both
//! chambers open to the exhaust.

mod backend;
mod reality_gap;
#[cfg(feature = "rpi")]
mod rpi;
#[cfg(feature = "virtual")]
mod virtual_robot;

pub use backend::Backend;
pub use reality_gap::RealityGap;
#[cfg(feature = "rpi")]
pub use rpi::RpiRobot;
#[cfg(feature = "virtual")]
pub use virtual_robot::{ValveProbe, VirtualRobot};

use crate::mdp::Pose2;
use agents::envs::snake::{duty_cycles, GaitParams, MotionPrimitive, N_LINKS};

/// What the valves do during the next control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Actuation {
    /// Eq. 1 at time `t` (s since the primitive started) with a primitive whose amplitude the
    /// controller has already capped at the duty bound.
    Gait {
        /// Frequency and phase delay.
        gait: GaitParams,
        /// Amplitude and offset.
        primitive: MotionPrimitive,
        /// Time since the primitive started, s (a whole number of control periods).
        t: f64,
    },
    /// The primitive's opening shape: Eq. 1 at `t = 0`, held while the chambers settle
    /// before the primitive runs (`mdp.primitives.settle_s`), the amplitude capped as for
    /// [`Actuation::Gait`].
    Settle {
        /// Frequency and phase delay.
        gait: GaitParams,
        /// Amplitude and offset.
        primitive: MotionPrimitive,
    },
    /// Both chambers of every link vented.
    Vent,
}

impl Actuation {
    /// The signed duty cycle of each link (Eq. 1, or 0 when venting).
    pub fn duty(&self) -> [f64; N_LINKS] {
        match self {
            Actuation::Gait { gait, primitive, t } => duty_cycles(gait, primitive, *t),
            Actuation::Settle { gait, primitive } => duty_cycles(gait, primitive, 0.0),
            Actuation::Vent => [0.0; N_LINKS],
        }
    }

    /// The largest |duty| of any link.
    pub fn peak_duty(&self) -> f64 {
        self.duty().iter().fold(0.0f64, |m, d| m.max(d.abs()))
    }

    /// The duty cycle of each valve `[a, b]` per link under complete antagonism, each
    /// clamped to `[0, max_duty]`.
    pub fn valve_duties(&self, max_duty: f64) -> [[f64; 2]; N_LINKS] {
        self.duty()
            .map(|mu| [mu.clamp(0.0, max_duty), (-mu).clamp(0.0, max_duty)])
    }
}

/// A hardware failure (an I2C read, a GPIO write).
#[derive(Debug, thiserror::Error)]
#[error("hardware: {0}")]
pub struct HardwareError(pub String);

/// The robot as the control loop sees it: write the valves for one period, read the
/// sensors, and (on the virtual robot) know the pose.
pub trait Hardware: Send {
    /// The backend's name (`virtual`, `rpi`).
    fn name(&self) -> &'static str;
    /// Applies `act` for the coming control period of `period_s` seconds. The virtual robot
    /// also advances its physics by that period.
    fn actuate(&mut self, act: &Actuation, period_s: f64) -> Result<(), HardwareError>;
    /// Vents every chamber now (the e-stop path: must not block).
    fn vent(&mut self) -> Result<(), HardwareError>;
    /// The four links' curvatures, 1/m.
    fn curvature(&mut self) -> Result<[f64; N_LINKS], HardwareError>;
    /// The pose, if the backend knows it (the virtual robot does; the Pi does not).
    fn pose(&self) -> Option<Pose2>;
    /// Puts the robot back at the start after a goal; `false` if it cannot (a real robot
    /// waits for a person to carry it back).
    fn reset_episode(&mut self) -> bool;
    /// One beat of the hardware dead-man, once per control tick while the loop runs and is
    /// not e-stopped: the Pi toggles its heartbeat pin, which holds the relay on valve power
    /// (`deploy/pi/README.md`, Safety); the virtual robot counts the beats.
    fn heartbeat(&mut self) -> Result<(), HardwareError>;
}
