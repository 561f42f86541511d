//! Every physical and task parameter of the simulation, loaded from JSON with documented
//! defaults (`sim/config/snake.default.json` is `SimConfig::default()` written out).
//!
//! Units are SI throughout: metres, kilograms, seconds, radians (angles named `_deg` are in
//! degrees). A missing field takes its default, an unknown field is an error, and
//! [`SimConfig::validate`] rejects non-finite or out-of-range numbers before any physics runs.

use agents::envs::snake::{read_config_file, ConfigError, MdpConfig, SnakeGrid, SnakeTaskConfig};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The whole simulation: integrator, body, actuation, terrain, sensors and the MDP.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Physics time step, s. Default 1/240 s (four steps per 60 Hz PWM period).
    pub dt_s: f64,
    /// Rapier solver iterations per step. Default 2.
    pub solver_iterations: usize,
    /// Standard gravity, m/s^2 (loads the wheels and drives slopes).
    pub gravity: f64,
    /// Link geometry and mass.
    pub body: BodyConfig,
    /// Valves, chambers and bending stiffness.
    pub actuation: ActuationConfig,
    /// The cell grid and its surfaces.
    pub terrain: TerrainConfig,
    /// The per-link curvature sensors.
    pub sensor: SensorConfig,
    /// States, rewards and the action set of the snake MDP.
    pub mdp: MdpConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            dt_s: 1.0 / 240.0,
            solver_iterations: 2,
            gravity: 9.81,
            body: BodyConfig::default(),
            actuation: ActuationConfig::default(),
            terrain: TerrainConfig::default(),
            sensor: SensorConfig::default(),
            mdp: MdpConfig::default(),
        }
    }
}

/// The four soft links, each discretised into rigid segments joined by revolute joints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BodyConfig {
    /// Length of one link along its (inextensible) centre line, m. Default 0.12.
    pub link_length_m: f64,
    /// Rigid segments per link. Default 2 (eight bodies, seven joints).
    pub segments_per_link: usize,
    /// Mass of one link including its wheels and caps, m. Default 0.1 kg.
    pub link_mass_kg: f64,
    /// Body width, m (segment rotational inertia and drawing). Default 0.04.
    pub width_m: f64,
}

impl Default for BodyConfig {
    fn default() -> Self {
        BodyConfig {
            link_length_m: 0.12,
            segments_per_link: 2,
            link_mass_kg: 0.1,
            width_m: 0.04,
        }
    }
}

/// Valve PWM, chamber pressure and the bending it produces.
///
/// The signed duty cycle `mu_i` (Eq. 1) is sampled by the 60 Hz PWM (zero-order hold), the
/// normalised pressure difference follows `tau dp/dt = mu - p`, and the link's rest curvature
/// is `kappa_i = p_i * max_bend_rad / link_length_m`. The link bends toward its rest shape
/// through a joint spring of the given stiffness and damping (the soft link's elasticity).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActuationConfig {
    /// Valve PWM frequency, Hz. Default 60 (the robot's).
    pub pwm_hz: f64,
    /// Chamber pressure time constant `tau`, s. Default 0.1.
    pub pressure_tau_s: f64,
    /// Bend of one link at full pressure difference, rad. Default 1.0.
    pub max_bend_rad: f64,
    /// Bending stiffness per joint, N m / rad. Default 3: stiff enough that the friction
    /// torque on a link (about 0.3 N m on carpet) bends it by only ~0.1 rad.
    pub joint_stiffness_nm_per_rad: f64,
    /// Bending damping per joint, N m s / rad. Default 0.02.
    pub joint_damping_nms_per_rad: f64,
}

impl Default for ActuationConfig {
    fn default() -> Self {
        ActuationConfig {
            pwm_hz: 60.0,
            pressure_tau_s: 0.1,
            max_bend_rad: 1.0,
            joint_stiffness_nm_per_rad: 3.0,
            joint_damping_nms_per_rad: 0.02,
        }
    }
}

/// One surface: the anisotropic Coulomb coefficients of Hu et al. (2009), a viscous drag and
/// an incline.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SurfaceParams {
    /// Coulomb coefficient for sliding toward the head, `mu_f`.
    pub mu_forward: f64,
    /// Coulomb coefficient for sliding toward the tail, `mu_b`.
    pub mu_backward: f64,
    /// Coulomb coefficient for sliding sideways, `mu_n` (the wheels resist it).
    pub mu_normal: f64,
    /// Viscous drag rate, 1/s (force `-drag * m * v`), for granular media.
    pub drag_per_s: f64,
    /// Incline angle, degrees: adds `g sin(slope)` downhill in the plane.
    pub slope_deg: f64,
    /// Downhill direction in the plane, degrees from +x.
    pub downhill_deg: f64,
}

impl Default for SurfaceParams {
    fn default() -> Self {
        Surfaces::default().carpet
    }
}

/// The parameters of the four terrain types.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Surfaces {
    /// Carpet: wheels roll along the body and grip sideways.
    pub carpet: SurfaceParams,
    /// Sand: high rolling resistance and drag.
    pub sand: SurfaceParams,
    /// Smooth floor: wheels skid sideways, so little anisotropy.
    pub smooth: SurfaceParams,
    /// Slope: carpet on an incline (in-plane gravity toward -y).
    pub slope: SurfaceParams,
}

impl Default for Surfaces {
    fn default() -> Self {
        let carpet = SurfaceParams {
            mu_forward: 0.05,
            mu_backward: 0.07,
            mu_normal: 0.8,
            drag_per_s: 0.0,
            slope_deg: 0.0,
            downhill_deg: 0.0,
        };
        Surfaces {
            carpet,
            sand: SurfaceParams {
                mu_forward: 0.25,
                mu_backward: 0.3,
                mu_normal: 0.9,
                drag_per_s: 2.0,
                ..carpet
            },
            smooth: SurfaceParams {
                mu_forward: 0.03,
                mu_backward: 0.04,
                mu_normal: 0.1,
                ..carpet
            },
            // 2.5 degrees: tan(2.5) = 0.044 < mu_f, so friction holds a resting snake in
            // any orientation; the slope still slows uphill and speeds downhill motion.
            slope: SurfaceParams {
                slope_deg: 2.5,
                downhill_deg: -90.0,
                ..carpet
            },
        }
    }
}

/// Where the cell types come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum LayoutSource {
    /// Random patches: `patches` seed points with random types, each cell takes the type of
    /// the nearest (a Voronoi map, so types form contiguous regions).
    Seeded {
        /// The layout seed.
        seed: u64,
        /// Number of patches.
        patches: usize,
    },
    /// Rows of characters, top row first (`c` carpet, `s` sand, `f` smooth floor, `r` slope).
    Rows(Vec<String>),
    /// A text file in the `Rows` format, one row a line.
    MapFile(String),
}

/// The workspace: a grid of `nx x ny` square cells with the origin at the lower-left corner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerrainConfig {
    /// Cells along x. Default 8.
    pub nx: usize,
    /// Cells along y. Default 8.
    pub ny: usize,
    /// Cell side, m. Default 1.0: twice the body's 0.48 m, so that a relocation starting
    /// in a cell is mostly made on that cell's terrain (`agents::envs::snake::OnCellRule`
    /// keeps the rest out of the type likelihood). With 0.5 m cells the body straddles two
    /// cells in most relocations, and `snake-types` recovered no map (ARI 0.45 to 0.62,
    /// `docs/snake_types.md`). The fastest primitive still covers at most about half a cell
    /// per hold on carpet, so every relocation stays within one cell of its start.
    pub cell_m: f64,
    /// The layout. Default a seeded map with 6 patches.
    pub layout: LayoutSource,
    /// The surface of each type.
    pub surfaces: Surfaces,
}

impl Default for TerrainConfig {
    fn default() -> Self {
        TerrainConfig {
            nx: 8,
            ny: 8,
            cell_m: 1.0,
            layout: LayoutSource::Seeded {
                seed: 7,
                patches: 6,
            },
            surfaces: Surfaces::default(),
        }
    }
}

/// The Hall-effect curvature sensor on each link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Standard deviation of the Gaussian reading noise, 1/m. Default 0.3.
    pub noise_std_per_m: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            noise_std_per_m: 0.3,
        }
    }
}

impl SimConfig {
    /// Parses and validates JSON; missing fields take their defaults.
    pub fn from_json(text: &str) -> Result<Self, ConfigError> {
        let c: SimConfig = serde_json::from_str(text)?;
        c.validate()?;
        Ok(c)
    }

    /// Reads, parses and validates a JSON file; every error names the file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        read_config_file(path, Self::from_json)
    }

    /// [`Self::load`] of `path`, or the built-in defaults without one.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self, ConfigError> {
        path.map_or_else(|| Ok(Self::default()), Self::load)
    }

    /// Rejects non-finite or out-of-range physics and everything
    /// [`SnakeTaskConfig::validate`] rejects.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            ("dt_s", self.dt_s),
            ("gravity", self.gravity),
            ("body.link_length_m", self.body.link_length_m),
            ("body.link_mass_kg", self.body.link_mass_kg),
            ("body.width_m", self.body.width_m),
            ("actuation.pwm_hz", self.actuation.pwm_hz),
            ("actuation.pressure_tau_s", self.actuation.pressure_tau_s),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(format!("{name} = {v} must be finite and > 0")));
            }
        }
        let non_negative = [
            ("actuation.max_bend_rad", self.actuation.max_bend_rad),
            (
                "actuation.joint_stiffness_nm_per_rad",
                self.actuation.joint_stiffness_nm_per_rad,
            ),
            (
                "actuation.joint_damping_nms_per_rad",
                self.actuation.joint_damping_nms_per_rad,
            ),
            ("sensor.noise_std_per_m", self.sensor.noise_std_per_m),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(format!("{name} = {v} must be finite and >= 0")));
            }
        }
        let s = &self.terrain.surfaces;
        for (name, p) in [
            ("carpet", s.carpet),
            ("sand", s.sand),
            ("smooth", s.smooth),
            ("slope", s.slope),
        ] {
            let mus = [p.mu_forward, p.mu_backward, p.mu_normal, p.drag_per_s];
            if mus.iter().any(|m| !(m.is_finite() && *m >= 0.0)) {
                return Err(invalid(format!(
                    "surface {name}: coefficients must be >= 0"
                )));
            }
            if !(p.slope_deg.is_finite() && p.slope_deg.abs() < 60.0 && p.downhill_deg.is_finite())
            {
                return Err(invalid(format!("surface {name}: slope out of range")));
            }
        }
        if self.solver_iterations == 0 || self.body.segments_per_link == 0 {
            return Err(invalid(
                "solver_iterations and segments_per_link must be >= 1",
            ));
        }
        self.task().validate()?;
        let m = &self.mdp;
        let steps = m.primitives.duration_s / self.dt_s;
        if steps < 1.0 {
            return Err(invalid("a primitive is shorter than one time step"));
        }
        Ok(())
    }

    /// The task part of this config (grid and `mdp` section), as the learner reads it.
    pub fn task(&self) -> SnakeTaskConfig {
        SnakeTaskConfig {
            grid: SnakeGrid {
                nx: self.terrain.nx,
                ny: self.terrain.ny,
            },
            cell_m: self.terrain.cell_m,
            mdp: self.mdp.clone(),
        }
    }

    /// Physics steps in one held primitive.
    pub fn steps_per_primitive(&self) -> usize {
        (self.mdp.primitives.duration_s / self.dt_s).round() as usize
    }

    /// Physics steps of the settle before each primitive (`mdp.primitives.settle_s`).
    pub fn steps_per_settle(&self) -> usize {
        (self.mdp.primitives.settle_s / self.dt_s).round() as usize
    }
}

fn invalid(msg: impl Into<String>) -> ConfigError {
    ConfigError::Invalid(msg.into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_default_file_is_the_default() {
        let text = include_str!("../config/snake.default.json");
        assert_eq!(SimConfig::from_json(text).unwrap(), SimConfig::default());
    }

    #[test]
    fn missing_fields_default_and_unknown_fields_fail() {
        let c = SimConfig::from_json(r#"{"dt_s": 0.002}"#).unwrap();
        assert_eq!(c.dt_s, 0.002);
        assert_eq!(c.body, BodyConfig::default());
        assert!(SimConfig::from_json(r#"{"dt": 0.002}"#).is_err());
    }

    #[test]
    fn the_task_view_of_a_file_is_the_task_of_its_config() {
        let text = include_str!("../config/snake.default.json");
        assert_eq!(
            SnakeTaskConfig::from_json(text).unwrap(),
            SimConfig::default().task()
        );
    }

    #[test]
    fn a_settle_outside_zero_to_the_hold_is_rejected() {
        let with = |settle_s: f64| {
            let mut c = SimConfig::default();
            c.mdp.primitives.settle_s = settle_s;
            c.validate()
        };
        assert!(with(0.0).is_ok());
        assert!(with(2.0).is_ok());
        for bad in [-0.1, 2.5, f64::NAN, f64::INFINITY] {
            assert!(with(bad).is_err(), "settle_s = {bad} accepted");
        }
    }

    #[test]
    fn bad_values_are_rejected() {
        for bad in [
            r#"{"dt_s": -1}"#,
            r#"{"terrain": {"nx": 0}}"#,
            r#"{"mdp": {"goals": [[99, 0]]}}"#,
            r#"{"terrain": {"surfaces": {"sand": {"mu_normal": -0.1}}}}"#,
            r#"{"body": {"segments_per_link": 0}}"#,
        ] {
            assert!(
                matches!(SimConfig::from_json(bad), Err(ConfigError::Invalid(_))),
                "{bad}"
            );
        }
    }
}
