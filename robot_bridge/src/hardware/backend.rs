//! The first thing a bridge does: claim the valves and vent them ([`Backend::claim`]),
//! before it loads the sim config for its MDP, opens the journal or touches the network. A
//! start-up that fails after this drops the backend with the valves vented (the Pi's drop
//! drives the pins to their vented level as well).

use super::Hardware;
#[cfg(feature = "virtual")]
use super::ValveProbe;
use crate::config::{BridgeConfig, HardwareConfig, RpiConfig, VirtualConfig};
#[cfg(feature = "virtual")]
use std::sync::Arc;

/// The claimed, vented hardware and, for the virtual robot, its valve probe (the pin
/// record tests read).
pub struct Backend {
    pub(crate) hardware: Box<dyn Hardware>,
    #[cfg(feature = "virtual")]
    probe: Option<Arc<ValveProbe>>,
}

impl Backend {
    /// Claims the hardware of `cfg.hardware` and vents every chamber. Only the hardware
    /// section is read: the Pi's pins come from it; the virtual robot also builds its
    /// physics from the sim config (for it, that physics is the hardware).
    pub fn claim(cfg: &BridgeConfig) -> anyhow::Result<Backend> {
        let mut backend = match &cfg.hardware {
            HardwareConfig::Virtual(v) => virtual_robot(v, cfg)?,
            HardwareConfig::Rpi(r) => rpi_robot(r, cfg)?,
        };
        backend.hardware.vent()?;
        Ok(backend)
    }

    /// The virtual robot's valve probe (none on the Pi).
    #[cfg(feature = "virtual")]
    pub fn probe(&self) -> Option<&Arc<ValveProbe>> {
        self.probe.as_ref()
    }
}

/// The virtual robot on the physics of the bridge's sim config (its reality gap applied).
#[cfg(feature = "virtual")]
fn virtual_robot(v: &VirtualConfig, cfg: &BridgeConfig) -> anyhow::Result<Backend> {
    let sim = sim::config::SimConfig::load_or_default(cfg.sim_config.as_deref())?;
    let robot = super::VirtualRobot::new(&sim, &v.gap, v.seed)?;
    let probe = robot.probe();
    Ok(Backend {
        hardware: Box::new(robot),
        probe: Some(probe),
    })
}

#[cfg(not(feature = "virtual"))]
fn virtual_robot(_: &VirtualConfig, _: &BridgeConfig) -> anyhow::Result<Backend> {
    anyhow::bail!(
        "this robot-bridge was built without the `virtual` feature: rebuild with --features virtual"
    )
}

/// The Pi: its valve pins are claimed at their vented level.
#[cfg(feature = "rpi")]
fn rpi_robot(r: &RpiConfig, cfg: &BridgeConfig) -> anyhow::Result<Backend> {
    Ok(Backend {
        hardware: Box::new(super::RpiRobot::new(r, cfg.control_hz, cfg.max_duty)?),
        #[cfg(feature = "virtual")]
        probe: None,
    })
}

#[cfg(not(feature = "rpi"))]
fn rpi_robot(_: &RpiConfig, _: &BridgeConfig) -> anyhow::Result<Backend> {
    anyhow::bail!(
        "this robot-bridge was built without the `rpi` feature: rebuild with --features rpi"
    )
}
