//! The reality gap: how the virtual robot's physics differs from the pretraining sim's.
//!
//! The gap is three physical shifts, each a factor on the pretraining config:
//! every Coulomb friction coefficient and drag of every surface (`friction_scale`), the
//! chamber pressure time constant `tau` of `tau dp/dt = mu - p` (`pressure_tau_scale`),
//! and the curvature sensors' noise (`sensor_noise_std_per_m`, absolute). The virtual
//! robot (cargo feature `virtual`) applies it.

use serde::{Deserialize, Serialize};

/// How the virtual robot differs from the pretraining sim.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RealityGap {
    /// Factor on every friction coefficient and drag rate. Default 1.6.
    pub friction_scale: f64,
    /// Factor on the chamber pressure time constant. Default 2.5 (slower chambers).
    pub pressure_tau_scale: f64,
    /// The sensors' noise, 1/m. Default 0.6 (twice the sim's default).
    pub sensor_noise_std_per_m: f64,
}

impl Default for RealityGap {
    fn default() -> Self {
        RealityGap {
            friction_scale: 1.6,
            pressure_tau_scale: 2.5,
            sensor_noise_std_per_m: 0.6,
        }
    }
}

impl RealityGap {
    /// No gap: the virtual robot is the pretraining sim.
    pub const NONE: RealityGap = RealityGap {
        friction_scale: 1.0,
        pressure_tau_scale: 1.0,
        sensor_noise_std_per_m: 0.3,
    };

    /// Rejects non-positive or non-finite factors.
    pub fn validate(&self) -> Result<(), String> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if ok(self.friction_scale)
            && ok(self.pressure_tau_scale)
            && self.sensor_noise_std_per_m.is_finite()
            && self.sensor_noise_std_per_m >= 0.0
        {
            Ok(())
        } else {
            Err(format!(
                "reality gap {self:?}: factors must be finite and > 0"
            ))
        }
    }
}
