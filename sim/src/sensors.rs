//! The Hall-effect curvature sensor on each link: the link's true mean curvature plus
//! Gaussian noise `N(0, sigma^2)`, drawn from a seeded generator (reproducible per seed).

use crate::snake::Snake;
use agents::envs::snake::N_LINKS;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier2d::prelude::PhysicsWorld;
use std::f64::consts::TAU;

/// Noisy curvature readings of the four links.
#[derive(Debug, Clone)]
pub struct CurvatureSensor {
    noise_std_per_m: f64,
    rng: ChaCha8Rng,
}

impl CurvatureSensor {
    /// A sensor with reading noise `sigma` (1/m), its noise stream seeded by `seed`.
    pub fn new(noise_std_per_m: f64, seed: u64) -> Self {
        CurvatureSensor {
            noise_std_per_m,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// One reading per link, 1/m.
    pub fn read(&mut self, snake: &Snake, world: &PhysicsWorld) -> [f64; N_LINKS] {
        let truth = snake.link_curvatures(world);
        truth.map(|k| k + self.noise_std_per_m * self.standard_normal())
    }

    /// A standard normal draw (Box-Muller).
    fn standard_normal(&mut self) -> f64 {
        let u1: f64 = 1.0 - self.rng.random::<f64>();
        let u2: f64 = self.rng.random();
        (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_has_the_configured_spread() {
        let mut s = CurvatureSensor::new(0.5, 3);
        let draws: Vec<f64> = (0..20_000).map(|_| 0.5 * s.standard_normal()).collect();
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        let var = draws.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / draws.len() as f64;
        assert!(mean.abs() < 0.02, "mean {mean}");
        assert!((var.sqrt() - 0.5).abs() < 0.02, "std {}", var.sqrt());
    }
}
