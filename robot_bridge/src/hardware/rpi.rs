//! The Raspberry Pi backend (cargo feature `rpi`): eight valves on GPIO software PWM at the
//! control rate, four Hall curvature sensors on an ADS1115 I2C ADC, pin map and
//! calibration from the bridge config (`deploy/pi/bridge.json`).
//!
//! **PWM.** The Pi has two hardware PWM channels and the snake has eight valves, so every
//! valve runs rppal's software PWM (one thread per pin) at `control_hz`, complete
//! antagonism as in [`super`]. A new duty cycle takes effect at the end of the pin's current
//! PWM cycle, so venting (duty 0 on every valve, non-blocking) closes every valve within one
//! period. **ADC.** The ADS1115 converts one channel at a time (single-shot, +-4.096 V,
//! 860 samples/s, about 1.2 ms each): each control tick reads the conversion started on the
//! previous tick and starts the next channel, so the loop never waits on the bus and each
//! link's curvature is refreshed every fourth tick (15 Hz at 60 Hz).

use super::{Actuation, Hardware, HardwareError};
use crate::config::{RpiConfig, SensorCalibration};
use crate::mdp::Pose2;
use agents::envs::snake::N_LINKS;
use rppal::gpio::{Gpio, OutputPin};
use rppal::i2c::I2c;

/// ADS1115 conversion register.
const REG_CONVERSION: u8 = 0x00;
/// ADS1115 config register.
const REG_CONFIG: u8 = 0x01;
/// Full scale of the +-4.096 V gain, V per count.
const VOLTS_PER_COUNT: f64 = 4.096 / 32768.0;

/// The single-shot config word for single-ended input `channel` (AINx against GND):
/// OS=1 start, MUX=0b100+channel, PGA=0b001 (+-4.096 V), MODE=1 single-shot,
/// DR=0b111 (860 SPS), comparator off (COMP_QUE=0b11).
fn ads1115_config(channel: u8) -> u16 {
    (1 << 15)
        | ((0b100 | (channel as u16 & 0b11)) << 12)
        | (0b001 << 9)
        | (1 << 8)
        | (0b111 << 5)
        | 0b11
}

/// The Pi's valves and sensors. Dropping it (a clean exit, a failed start-up, a panic of
/// the control thread) closes every valve and leaves its pin driven at the closed level.
pub struct RpiRobot {
    valves: Vec<[OutputPin; 2]>,
    active_high: bool,
    pwm_hz: f64,
    max_duty: f64,
    i2c: I2c,
    channels: [u8; N_LINKS],
    calibration: [SensorCalibration; N_LINKS],
    converting: usize,
    curvature: [f64; N_LINKS],
    heartbeat: Option<OutputPin>,
}

fn hw<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> HardwareError + '_ {
    move |e| HardwareError(format!("{what}: {e}"))
}

impl RpiRobot {
    /// Claims the pins (valves closed) and the ADC, and starts the first conversion.
    pub fn new(cfg: &RpiConfig, pwm_hz: f64, max_duty: f64) -> Result<Self, HardwareError> {
        let gpio = Gpio::new().map_err(hw("opening GPIO"))?;
        let mut valves = Vec::with_capacity(N_LINKS);
        for pair in cfg.valve_pins {
            let pin = |n: u8| -> Result<OutputPin, HardwareError> {
                let p = gpio.get(n).map_err(hw("claiming a valve pin"))?;
                let mut pin = if cfg.active_high {
                    p.into_output_low()
                } else {
                    p.into_output_high()
                };
                // On exit the pin keeps the closed level the drop drives it to, instead of
                // going back to an input left to float (see deploy/pi/README.md, Safety).
                pin.set_reset_on_drop(false);
                Ok(pin)
            };
            valves.push([pin(pair[0])?, pin(pair[1])?]);
        }
        let heartbeat = match cfg.heartbeat_pin {
            Some(n) => {
                let mut pin = gpio
                    .get(n)
                    .map_err(hw("claiming the heartbeat pin"))?
                    .into_output_low();
                // Low on exit: the relay's driver sees no edges and drops valve power.
                pin.set_reset_on_drop(false);
                Some(pin)
            }
            None => None,
        };
        let mut i2c = I2c::with_bus(cfg.i2c_bus).map_err(hw("opening I2C"))?;
        i2c.set_slave_address(cfg.adc_address)
            .map_err(hw("addressing the ADS1115"))?;
        let mut robot = RpiRobot {
            valves,
            active_high: cfg.active_high,
            pwm_hz,
            max_duty,
            i2c,
            channels: cfg.adc_channels,
            calibration: cfg.calibration,
            converting: 0,
            curvature: [0.0; N_LINKS],
            heartbeat,
        };
        robot.start_conversion()?;
        Ok(robot)
    }

    fn start_conversion(&mut self) -> Result<(), HardwareError> {
        let word = ads1115_config(self.channels[self.converting]);
        self.i2c
            .block_write(REG_CONFIG, &word.to_be_bytes())
            .map_err(hw("starting a conversion"))
    }

    fn set_valves(&mut self, duties: [[f64; 2]; N_LINKS]) -> Result<(), HardwareError> {
        for (pins, d) in self.valves.iter_mut().zip(duties) {
            for (pin, duty) in pins.iter_mut().zip(d) {
                let level = if self.active_high { duty } else { 1.0 - duty };
                pin.set_pwm_frequency(self.pwm_hz, level)
                    .map_err(hw("setting a valve's PWM"))?;
            }
        }
        Ok(())
    }
}

impl Hardware for RpiRobot {
    fn name(&self) -> &'static str {
        "rpi"
    }

    fn actuate(&mut self, act: &Actuation, _period_s: f64) -> Result<(), HardwareError> {
        self.set_valves(act.valve_duties(self.max_duty))
    }

    fn vent(&mut self) -> Result<(), HardwareError> {
        self.set_valves([[0.0; 2]; N_LINKS])
    }

    fn curvature(&mut self) -> Result<[f64; N_LINKS], HardwareError> {
        let mut raw = [0u8; 2];
        self.i2c
            .block_read(REG_CONVERSION, &mut raw)
            .map_err(hw("reading a conversion"))?;
        let volts = i16::from_be_bytes(raw) as f64 * VOLTS_PER_COUNT;
        let link = self.converting;
        let c = self.calibration[link];
        self.curvature[link] = c.gain_per_m_per_v * (volts - c.zero_v);
        self.converting = (self.converting + 1) % N_LINKS;
        self.start_conversion()?;
        Ok(self.curvature)
    }

    fn pose(&self) -> Option<Pose2> {
        None
    }

    fn reset_episode(&mut self) -> bool {
        false
    }

    fn heartbeat(&mut self) -> Result<(), HardwareError> {
        if let Some(pin) = &mut self.heartbeat {
            pin.toggle();
        }
        Ok(())
    }
}

impl Drop for RpiRobot {
    fn drop(&mut self) {
        if let Err(e) = self.vent() {
            tracing::error!("venting on shutdown failed: {e}");
        }
        if let Some(pin) = &mut self.heartbeat {
            pin.set_low();
        }
        for pin in self.valves.iter_mut().flatten() {
            let _ = pin.clear_pwm();
            if self.active_high {
                pin.set_low();
            } else {
                pin.set_high();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ads1115_config_words_match_the_datasheet() {
        // AIN0 single-shot, +-4.096 V, 860 SPS, comparator off: 0xC3E3.
        assert_eq!(ads1115_config(0), 0xC3E3);
        assert_eq!(ads1115_config(3), 0xF3E3);
    }
}
