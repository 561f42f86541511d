//! The bridge's configuration file (JSON; `deploy/pi/bridge.json` is the Pi's example).
//! A missing field takes its default, an unknown one is an error, and
//! [`BridgeConfig::validate`] rejects out-of-range numbers before anything moves.

use crate::hardware::RealityGap;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Everything the bridge needs besides the Zenoh options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BridgeConfig {
    /// Robot id: the last segment of its keys (`transitions/real/<id>`, `pose/<id>` ...).
    pub id: String,
    /// The sim config that defines the MDP (grid, primitives, task): it must be the
    /// learner's `--sim-config` (the env-spec hash is checked) [default: the built-in one].
    pub sim_config: Option<PathBuf>,
    /// Control rate, Hz (the valves' PWM rate). Default 60.
    pub control_hz: f64,
    /// Upper bound of |duty cycle| commanded to any valve, in (0, 1]. Default 0.9.
    pub max_duty: f64,
    /// The dead-man permit: a policy issued longer ago than this (s, by the learner's stamp,
    /// and never less than since it arrived) brings a safe stop. A live learner re-issues
    /// its policy every `--permit-interval-ms` (1 s), so this is how long the robot goes on
    /// after the learner, or the link to it, stops. The learner's and the robot's clocks
    /// must agree to well within it (run chrony or systemd-timesyncd on both). Default 5.
    pub policy_max_age_s: f64,
    /// `SCHED_FIFO` priority (1-99) of the control thread alone; none: normal scheduling.
    /// The Pi's config sets 50, and its unit allows it (`LimitRTPRIO=50`). Default none.
    pub control_priority: Option<u8>,
    /// A pose older than this (s) brings a safe stop. Default 0.25.
    pub pose_timeout_s: f64,
    /// A primitive during which the body's centre of mass came closer than this to the
    /// arena's edge is flagged as wall contact (the learner keeps it out of the type
    /// likelihood), m. Default 0.24, half the body's length.
    pub wall_margin_m: f64,
    /// While this file exists the bridge is e-stopped (checked every 2 ms).
    pub estop_file: Option<PathBuf>,
    /// The e-stop latch, which holds an e-stop across restarts until it is released
    /// [default: `estop.latch` in the journal's directory].
    pub estop_latch: Option<PathBuf>,
    /// The journal of real transitions.
    pub journal: JournalConfig,
    /// Transitions per batch (real samples are rare: 1 sends each at once). Default 1.
    pub batch: usize,
    /// Resend a journaled batch unacknowledged for this long, ms. Default 2000.
    pub resend_after_ms: u64,
    /// Stats period, ms. Default 500.
    pub stats_interval_ms: u64,
    /// Where the pose comes from.
    pub pose: PoseSourceKind,
    pub hardware: HardwareConfig,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            id: "pi".into(),
            sim_config: None,
            control_hz: 60.0,
            max_duty: 0.9,
            policy_max_age_s: 5.0,
            control_priority: None,
            pose_timeout_s: 0.25,
            wall_margin_m: 0.24,
            estop_file: None,
            estop_latch: None,
            journal: JournalConfig::default(),
            batch: 1,
            resend_after_ms: 2000,
            stats_interval_ms: 500,
            pose: PoseSourceKind::Hardware,
            hardware: HardwareConfig::Virtual(VirtualConfig::default()),
        }
    }
}

/// The journal's place and bound.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JournalConfig {
    /// Its directory (created if missing). Default `journal`.
    pub dir: PathBuf,
    /// Disk bound, bytes: at the bound the robot stops taking samples (never drops one).
    /// Default 64 MiB (about 500 000 one-transition records).
    pub max_bytes: u64,
    /// A segment file is closed past this size and deleted once fully acknowledged.
    /// Default 64 KiB.
    pub segment_bytes: u64,
    /// fsync after every record (off only for benchmarks on tmpfs). Default true.
    pub fsync: bool,
    /// The node id of the learner whose durable acknowledgements delete records (see
    /// `journal::trust`). Default `learner`.
    pub trusted_learner: String,
}

impl Default for JournalConfig {
    fn default() -> Self {
        JournalConfig {
            dir: PathBuf::from("journal"),
            max_bytes: 64 << 20,
            segment_bytes: 64 << 10,
            fsync: true,
            trusted_learner: crate::journal::trust::DEFAULT_TRUSTED_LEARNER.to_owned(),
        }
    }
}

/// Where the pose comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseSourceKind {
    /// The hardware backend knows it (the virtual robot).
    Hardware,
    /// `snake/<fleet>/v1/pose/<id>` from external localisation (motion capture).
    Zenoh,
}

/// The hardware backend.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum HardwareConfig {
    /// The sim crate's snake with shifted parameters (cargo feature `virtual`).
    Virtual(VirtualConfig),
    /// The Raspberry Pi (cargo feature `rpi`).
    Rpi(RpiConfig),
}

/// The virtual robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VirtualConfig {
    /// How the virtual robot differs from the pretraining sim.
    pub gap: RealityGap,
    /// Seed of its start jitter and sensor noise.
    pub seed: u64,
    /// Wall-clock speed-up: the loop runs `speedup` times faster than real time (simulated
    /// time still advances one control period per tick). 1 = real time. For tests only.
    pub speedup: f64,
}

impl Default for VirtualConfig {
    fn default() -> Self {
        VirtualConfig {
            gap: RealityGap::default(),
            seed: 1,
            speedup: 1.0,
        }
    }
}

/// The Pi's pin map and sensor calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RpiConfig {
    /// Per link (tail to head): the BCM GPIO numbers of its two valves `[a, b]`. A positive
    /// duty cycle opens valve `a` (inflates chamber a), a negative one valve `b`.
    pub valve_pins: [[u8; 2]; 4],
    /// Valve logic: `true` if a high pin opens the valve.
    #[serde(default = "yes")]
    pub active_high: bool,
    /// I2C bus number (1 on a Pi's header).
    #[serde(default = "one")]
    pub i2c_bus: u8,
    /// The ADS1115 address (0x48 with ADDR to GND).
    #[serde(default = "ads_addr")]
    pub adc_address: u16,
    /// Per link: the ADC channel (0..4) of its Hall sensor.
    pub adc_channels: [u8; 4],
    /// Per link: curvature = `gain_per_m_per_v * (volts - zero_v)`, 1/m.
    pub calibration: [SensorCalibration; 4],
    /// The BCM GPIO of the hardware dead-man's heartbeat: toggled every control tick while
    /// the loop runs and is not e-stopped; its edges hold the relay on valve power
    /// (`deploy/pi/README.md`, Safety). None: no relay fitted.
    #[serde(default)]
    pub heartbeat_pin: Option<u8>,
}

/// The first BCM GPIO that the Pi pulls down at boot (0..=8 are pulled up).
const BOOT_PULL_DOWN_FROM: u8 = 9;
/// SDA and SCL of I2C bus 1, the ADC's.
const I2C1_PINS: [u8; 2] = [2, 3];

fn yes() -> bool {
    true
}
fn one() -> u8 {
    1
}
fn ads_addr() -> u16 {
    0x48
}

/// A linear Hall-sensor calibration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorCalibration {
    /// The reading of the straight link, V.
    pub zero_v: f64,
    /// Curvature per volt away from `zero_v`, 1/(m V).
    pub gain_per_m_per_v: f64,
}

/// Why a bridge config was refused.
#[derive(Debug, thiserror::Error)]
pub enum BridgeConfigError {
    /// Unreadable file.
    #[error("reading {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    /// Bad JSON or schema.
    #[error("parsing bridge config: {0}")]
    Parse(#[from] serde_json::Error),
    /// A value out of range.
    #[error("invalid bridge config: {0}")]
    Invalid(String),
}

impl BridgeConfig {
    /// Reads, parses and validates a JSON file.
    pub fn load(path: &Path) -> Result<Self, BridgeConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| BridgeConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let c: BridgeConfig = serde_json::from_str(&text)?;
        c.validate()?;
        Ok(c)
    }

    /// Where the e-stop latch is: `estop_latch`, or `estop.latch` in the journal directory.
    pub fn estop_latch_path(&self) -> PathBuf {
        self.estop_latch
            .clone()
            .unwrap_or_else(|| self.journal.dir.join("estop.latch"))
    }

    /// Rejects non-finite or out-of-range values.
    pub fn validate(&self) -> Result<(), BridgeConfigError> {
        let bad = |m: String| Err(BridgeConfigError::Invalid(m));
        keyexprs::check_segment("robot id", &self.id)
            .map_err(|e| BridgeConfigError::Invalid(e.to_string()))?;
        if !(self.control_hz.is_finite() && (1.0..=1000.0).contains(&self.control_hz)) {
            return bad(format!(
                "control_hz = {} must be in [1, 1000]",
                self.control_hz
            ));
        }
        if !(self.max_duty.is_finite() && self.max_duty > 0.0 && self.max_duty <= 1.0) {
            return bad(format!("max_duty = {} must be in (0, 1]", self.max_duty));
        }
        for (name, v) in [
            ("policy_max_age_s", self.policy_max_age_s),
            ("pose_timeout_s", self.pose_timeout_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} = {v} must be finite and > 0"));
            }
        }
        if let Some(p) = self.control_priority {
            if !(1..=99).contains(&p) {
                return bad(format!("control_priority = {p} must be in [1, 99]"));
            }
        }
        if !(self.wall_margin_m.is_finite() && (0.0..=10.0).contains(&self.wall_margin_m)) {
            return bad(format!(
                "wall_margin_m = {} must be in [0, 10]",
                self.wall_margin_m
            ));
        }
        if self.batch == 0 {
            return bad("batch must be >= 1".into());
        }
        let j = &self.journal;
        // Below twice the room the courier keeps free for the next record, the robot would
        // stop at once, or after a handful of samples.
        let min_bytes = (2 * j.segment_bytes).max(2 * crate::courier::RECORD_RESERVE);
        if j.segment_bytes < 1024 || j.max_bytes < min_bytes {
            return bad(format!(
                "journal: segment_bytes >= 1024 and max_bytes >= 2 segments and >= {} bytes",
                2 * crate::courier::RECORD_RESERVE
            ));
        }
        keyexprs::check_segment("journal.trusted_learner", &j.trusted_learner)
            .map_err(|e| BridgeConfigError::Invalid(e.to_string()))?;
        match &self.hardware {
            HardwareConfig::Virtual(v) => {
                if !(v.speedup.is_finite() && v.speedup >= 1.0 && v.speedup <= 100.0) {
                    return bad(format!("speedup = {} must be in [1, 100]", v.speedup));
                }
                v.gap.validate().map_err(BridgeConfigError::Invalid)?;
            }
            HardwareConfig::Rpi(r) => {
                if r.adc_channels.iter().any(|&c| c >= 4) {
                    return bad("adc_channels must be 0..4".into());
                }
                let mut pins: Vec<u8> = r.valve_pins.iter().flatten().copied().collect();
                pins.sort_unstable();
                pins.dedup();
                if pins.len() != 8 || pins.iter().any(|&p| p > 27) {
                    return bad("valve_pins must be 8 distinct BCM GPIOs 0..=27".into());
                }
                if r.active_high && pins.iter().any(|&p| p < BOOT_PULL_DOWN_FROM) {
                    return bad(format!(
                        "valve_pins {pins:?}: BCM GPIOs below {BOOT_PULL_DOWN_FROM} are pulled up \
                         at boot, which opens an active-high valve before the bridge runs: \
                         use BCM {BOOT_PULL_DOWN_FROM}..=27"
                    ));
                }
                if let Some(h) = r.heartbeat_pin {
                    if h > 27 || pins.contains(&h) || I2C1_PINS.contains(&h) {
                        return bad(format!(
                            "heartbeat_pin = {h} must be a BCM GPIO 0..=27 that is neither a \
                             valve pin nor I2C (2, 3)"
                        ));
                    }
                }
                if r.calibration
                    .iter()
                    .any(|c| !(c.zero_v.is_finite() && c.gain_per_m_per_v.is_finite()))
                {
                    return bad("calibration must be finite".into());
                }
                if self.pose == PoseSourceKind::Hardware {
                    return bad("the rpi backend has no pose: set \"pose\": \"zenoh\"".into());
                }
            }
        }
        Ok(())
    }

    /// The control period, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.control_hz
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_pi_config_parses_and_bad_values_are_refused() {
        let text = include_str!("../../deploy/pi/bridge.json");
        let c: BridgeConfig = serde_json::from_str(text).unwrap();
        c.validate().unwrap();
        assert!(matches!(c.hardware, HardwareConfig::Rpi(_)));
        for bad in [
            r#"{"max_duty": 1.5}"#,
            r#"{"control_hz": 0}"#,
            r#"{"id": "a/b"}"#,
            r#"{"pose_timeout_s": -1}"#,
            r#"{"wall_margin_m": -0.1}"#,
        ] {
            let c: BridgeConfig = serde_json::from_str(bad).unwrap();
            assert!(c.validate().is_err(), "{bad}");
        }
        assert!(serde_json::from_str::<BridgeConfig>(r#"{"nope": 1}"#).is_err());
    }

    #[test]
    fn pi_pins_that_could_open_a_valve_or_clash_are_refused() {
        let text = include_str!("../../deploy/pi/bridge.json");
        let shipped: BridgeConfig = serde_json::from_str(text).unwrap();
        let with = |edit: &dyn Fn(&mut RpiConfig)| {
            let mut c = shipped.clone();
            let HardwareConfig::Rpi(r) = &mut c.hardware else {
                unreachable!("the shipped config is the Pi's")
            };
            edit(r);
            c.validate()
        };
        assert!(with(&|_| {}).is_ok());
        // BCM 5 is pulled up at boot: an active-high valve on it opens before we run.
        let err = with(&|r| r.valve_pins[0] = [5, 27])
            .unwrap_err()
            .to_string();
        assert!(err.contains("pulled up at boot"), "{err}");
        for h in [13, 2, 28] {
            assert!(
                with(&|r| r.heartbeat_pin = Some(h)).is_err(),
                "heartbeat {h}"
            );
        }
        assert!(with(&|r| r.heartbeat_pin = None).is_ok());
    }
}
