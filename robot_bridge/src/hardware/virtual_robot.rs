//! The virtual robot: the `sim` crate's snake with parameters shifted away from the
//! pretraining sim (the [`RealityGap`]), so the whole bridge runs without a robot.
//!
//! The valves go through the sim's own 60 Hz PWM and chamber model: an [`Actuation::Gait`]
//! starts the sim's Eq. 1 drive at `t = 0` (same gait, same capped primitive, same PWM
//! sampling instants as the controller's), an [`Actuation::Settle`] holds the sim's
//! opening-shape drive, [`Actuation::Vent`] a zero-amplitude drive.

use super::{Actuation, Hardware, HardwareError, RealityGap};
use agents::envs::snake::Pose2;
use agents::envs::snake::{GaitParams, MotionPrimitive, N_LINKS};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim::config::SimConfig;
use sim::config::SurfaceParams;
use sim::sensors::CurvatureSensor;
use sim::snake::Drive;
use sim::terrain::Terrain;
use sim::world::SnakeWorld;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

impl RealityGap {
    /// The virtual robot's physics: `sim` with the shifts applied.
    pub fn apply(&self, sim: &SimConfig) -> SimConfig {
        let mut c = sim.clone();
        let f = self.friction_scale;
        let scale = |p: &mut SurfaceParams| {
            p.mu_forward *= f;
            p.mu_backward *= f;
            p.mu_normal *= f;
            p.drag_per_s *= f;
        };
        let s = &mut c.terrain.surfaces;
        for p in [&mut s.carpet, &mut s.sand, &mut s.smooth, &mut s.slope] {
            scale(p);
        }
        c.actuation.pressure_tau_s *= self.pressure_tau_scale;
        c.sensor.noise_std_per_m = self.sensor_noise_std_per_m;
        c
    }
}

/// What the valves of a virtual robot did, for tests and benchmarks to check.
#[derive(Debug, Default)]
pub struct ValveProbe {
    vented_since: Mutex<Option<Instant>>,
    max_duty_bits: AtomicU64,
    heartbeats: AtomicU64,
}

impl ValveProbe {
    /// When every chamber was last vented, if they are vented now.
    pub fn vented_since(&self) -> Option<Instant> {
        *self.vented_since.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Heartbeats so far ([`Hardware::heartbeat`]).
    pub fn heartbeats(&self) -> u64 {
        self.heartbeats.load(Ordering::Acquire)
    }

    /// The largest |duty| any valve was commanded.
    pub fn max_duty(&self) -> f64 {
        f64::from_bits(self.max_duty_bits.load(Ordering::Acquire))
    }

    fn record(&self, act: &Actuation) {
        let mut v = self.vented_since.lock().unwrap_or_else(|e| e.into_inner());
        let peak = act.peak_duty();
        if peak == 0.0 {
            v.get_or_insert_with(Instant::now);
        } else {
            *v = None;
        }
        if peak > self.max_duty() {
            self.max_duty_bits.store(peak.to_bits(), Ordering::Release);
        }
    }
}

/// The sim's snake on the config's terrain, with the gap applied.
pub struct VirtualRobot {
    world: SnakeWorld,
    sensor: CurvatureSensor,
    rng: ChaCha8Rng,
    /// The sim drive the valves are on, `None` when vented.
    driving: Option<Drive>,
    probe: Arc<ValveProbe>,
}

impl VirtualRobot {
    /// A virtual robot for the pretraining config `sim`, shifted by `gap`, at the start.
    pub fn new(sim: &SimConfig, gap: &RealityGap, seed: u64) -> Result<Self, HardwareError> {
        gap.validate().map_err(HardwareError)?;
        let cfg = gap.apply(sim);
        cfg.validate().map_err(|e| HardwareError(e.to_string()))?;
        let terrain =
            Arc::new(Terrain::from_config(&cfg.terrain).map_err(|e| HardwareError(e.to_string()))?);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut world = SnakeWorld::new(&cfg);
        let pose = sim::mdp::start_pose(&cfg, cfg.terrain.cell_m, &mut rng);
        world.add_snake(terrain, pose);
        Ok(VirtualRobot {
            sensor: CurvatureSensor::new(cfg.sensor.noise_std_per_m, seed ^ 0x5EED),
            world,
            rng,
            driving: None,
            probe: Arc::new(ValveProbe::default()),
        })
    }

    /// The valve probe.
    pub fn probe(&self) -> Arc<ValveProbe> {
        self.probe.clone()
    }

    /// Puts the sim on `drive` unless it is on it already; `restart` starts it again anyway.
    fn drive(&mut self, drive: Drive, restart: bool) {
        if restart || self.driving != Some(drive) {
            self.world.set_drive(0, drive);
            self.driving = Some(drive);
        }
    }

    fn steps(&self, period_s: f64) -> usize {
        (period_s / self.world.config().dt_s).round().max(1.0) as usize
    }
}

impl Hardware for VirtualRobot {
    fn name(&self) -> &'static str {
        "virtual"
    }

    fn actuate(&mut self, act: &Actuation, period_s: f64) -> Result<(), HardwareError> {
        self.probe.record(act);
        match *act {
            // A hold restarts the sim's Eq. 1 clock at its t = 0; a settle has no clock.
            Actuation::Gait { gait, primitive, t } => {
                self.drive(Drive::Gait { gait, primitive }, t == 0.0)
            }
            Actuation::Settle { gait, primitive } => {
                self.drive(Drive::Settle { gait, primitive }, false)
            }
            Actuation::Vent => {
                if self.driving.is_some() {
                    self.vent()?;
                }
            }
        }
        self.world.run(self.steps(period_s));
        Ok(())
    }

    fn heartbeat(&mut self) -> Result<(), HardwareError> {
        self.probe.heartbeats.fetch_add(1, Ordering::AcqRel);
        Ok(())
    }

    fn vent(&mut self) -> Result<(), HardwareError> {
        self.probe.record(&Actuation::Vent);
        self.world.set_drive(
            0,
            Drive::Gait {
                gait: GaitParams::default(),
                primitive: MotionPrimitive::new(0.0, 0.0),
            },
        );
        self.driving = None;
        Ok(())
    }

    fn curvature(&mut self) -> Result<[f64; N_LINKS], HardwareError> {
        Ok(self.sensor.read(self.world.snake(0), self.world.physics()))
    }

    fn pose(&self) -> Option<Pose2> {
        Some(self.world.snake(0).pose(self.world.physics()))
    }

    fn reset_episode(&mut self) -> bool {
        let cfg = self.world.config().clone();
        let pose = sim::mdp::start_pose(&cfg, cfg.terrain.cell_m, &mut self.rng);
        self.world.reset_snake(0, pose);
        self.driving = None;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn peak_pressure(r: &VirtualRobot) -> f64 {
        r.world
            .snake(0)
            .pressures()
            .iter()
            .fold(0.0f64, |m, p| m.max(p.abs()))
    }

    #[test]
    fn gap_shifts_friction_tau_and_noise() {
        let base = SimConfig::default();
        let gap = RealityGap::default();
        let c = gap.apply(&base);
        assert_eq!(
            c.terrain.surfaces.sand.mu_normal,
            base.terrain.surfaces.sand.mu_normal * gap.friction_scale
        );
        assert_eq!(
            c.actuation.pressure_tau_s,
            base.actuation.pressure_tau_s * gap.pressure_tau_scale
        );
        assert_eq!(c.sensor.noise_std_per_m, gap.sensor_noise_std_per_m);
        assert!(RealityGap {
            friction_scale: f64::NAN,
            ..gap
        }
        .validate()
        .is_err());
    }

    #[test]
    fn the_gait_bends_the_links_and_venting_relaxes_them() {
        let mut r = VirtualRobot::new(&SimConfig::default(), &RealityGap::NONE, 3).unwrap();
        let p = agents::envs::snake::PrimitiveSet::standard();
        let period = 1.0 / 60.0;
        for k in 0..30 {
            let act = Actuation::Gait {
                gait: p.gait,
                primitive: p.primitives[8],
                t: k as f64 * period,
            };
            r.actuate(&act, period).unwrap();
        }
        let bent = peak_pressure(&r);
        assert!(bent > 0.3, "pressure {bent}");
        assert!(r.probe().vented_since().is_none());
        for _ in 0..60 {
            r.actuate(&Actuation::Vent, period).unwrap();
        }
        let rest = peak_pressure(&r);
        assert!(rest < 0.01, "pressure after venting {rest}");
        assert!(r.probe().vented_since().is_some());
    }
}
