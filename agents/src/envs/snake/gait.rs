//! The gait controller of the paper's Eq. 1 and the motion-primitive action set.
//!
//! ```text
//! mu_i(t) = clamp(sin(2 pi omega t + alpha i) + phi, -1, 1) * A        (link i = 0..3)
//! ```
//!
//! `omega` is in Hz, so the phase is `2 pi omega t` (the paper writes `omega t`). `mu_i` is the
//! signed PWM duty cycle of link `i`: positive inflates one chamber, negative the other
//! (complete antagonism). These are pure functions: the sim and the robot bridge both call them.

use serde::{Deserialize, Serialize};

/// Number of soft bending links on the robot.
pub const N_LINKS: usize = 4;

/// The fixed part of the gait: frequency and phase delay shared by every primitive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GaitParams {
    /// Oscillation frequency `omega`, Hz.
    pub omega_hz: f64,
    /// Phase delay `alpha` between consecutive links, rad.
    pub alpha: f64,
}

impl Default for GaitParams {
    /// 1 Hz and a quarter-wave delay (pi/2): a travelling wave along the four links.
    fn default() -> Self {
        GaitParams {
            omega_hz: 1.0,
            alpha: std::f64::consts::FRAC_PI_2,
        }
    }
}

/// One motion primitive: amplitude `A` in `[0, 1]` (speed) and offset `phi` in `[-1, 1]` (turn).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotionPrimitive {
    /// Amplitude `A`, clamped to `[0, 1]`.
    pub amplitude: f64,
    /// Offset `phi`, clamped to `[-1, 1]`.
    pub offset: f64,
}

impl MotionPrimitive {
    /// A primitive with both parameters clamped to their ranges (NaN becomes 0).
    pub fn new(amplitude: f64, offset: f64) -> Self {
        MotionPrimitive {
            amplitude: clamp_or_zero(amplitude, 0.0, 1.0),
            offset: clamp_or_zero(offset, -1.0, 1.0),
        }
    }
}

fn clamp_or_zero(x: f64, lo: f64, hi: f64) -> f64 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(lo, hi)
    }
}

/// Eq. 1 for one link: the duty cycle `mu_i(t)` in `[-A, A]`.
pub fn duty_cycle(gait: &GaitParams, p: &MotionPrimitive, link: usize, t: f64) -> f64 {
    let phase = 2.0 * std::f64::consts::PI * gait.omega_hz * t + gait.alpha * link as f64;
    let mu = (phase.sin() + p.offset).clamp(-1.0, 1.0) * p.amplitude;
    if mu.is_finite() {
        mu
    } else {
        0.0
    }
}

/// Eq. 1 for all four links at time `t`.
pub fn duty_cycles(gait: &GaitParams, p: &MotionPrimitive, t: f64) -> [f64; N_LINKS] {
    std::array::from_fn(|i| duty_cycle(gait, p, i, t))
}

/// The finite action set: primitives held for `duration_s` each, with `gait` fixed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrimitiveSet {
    /// The shared frequency and phase delay.
    pub gait: GaitParams,
    /// How long each primitive is held, seconds.
    pub duration_s: f64,
    /// How long each primitive's opening shape (Eq. 1 at `t = 0`) is held before the
    /// primitive runs, seconds; 0 for none. The chambers (time constant
    /// `actuation.pressure_tau_s`) then start every primitive from nearly the same pressures,
    /// whatever the previous primitive left, and the body's relocation is measured from the
    /// pose at the end of this settle (the previous-action leak of `docs/separability.md`).
    #[serde(default)]
    pub settle_s: f64,
    /// The primitives; the action index is the position in this list.
    pub primitives: Vec<MotionPrimitive>,
}

impl PrimitiveSet {
    /// The product of amplitudes and offsets, amplitude-major.
    pub fn grid(gait: GaitParams, duration_s: f64, amplitudes: &[f64], offsets: &[f64]) -> Self {
        let primitives = amplitudes
            .iter()
            .flat_map(|&a| offsets.iter().map(move |&o| MotionPrimitive::new(a, o)))
            .collect();
        PrimitiveSet {
            gait,
            duration_s,
            settle_s: 0.0,
            primitives,
        }
    }

    /// The default set of 9 primitives: amplitudes {0.4, 0.7, 1.0} x offsets {-0.5, 0, 0.5},
    /// held for two gait periods each, after a settle of 0.3 s: three chamber time constants
    /// of the default actuation (0.1 s), so the pressures start each primitive within 5% of
    /// its opening values. Measured (`docs/separability.md`, "Settling before the hold"), the
    /// settle shrinks the spread of a (terrain, action)'s relocation 2 to 10 times and raises
    /// the hardest pair's information per random sample 2.4 times, for 15% more simulated
    /// time per transition.
    pub fn standard() -> Self {
        let gait = GaitParams::default();
        PrimitiveSet {
            settle_s: 0.3,
            ..Self::grid(
                gait,
                2.0 / gait.omega_hz,
                &[0.4, 0.7, 1.0],
                &[-0.5, 0.0, 0.5],
            )
        }
    }

    /// Number of actions.
    pub fn len(&self) -> usize {
        self.primitives.len()
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.primitives.is_empty()
    }
}
