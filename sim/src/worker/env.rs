//! The environment instances a worker steps: the fleet's [`EnvArgs`] choice, each instance
//! with its own noise stream.

use crate::config::SimConfig;
use crate::mdp::SnakeMdp;
use agents::envs::{EnvArgs, EnvKind, Environment, GridWorld};

/// Environment instance with noise seed `seed`: a grid with its own outcome stream, or one
/// physics snake on the sim config's layout with its own start jitter and sensor noise.
pub fn instance(env: &EnvArgs, seed: u64) -> anyhow::Result<Box<dyn Environment + Send>> {
    Ok(match env.env {
        EnvKind::Grid => Box::new(GridWorld::new(env.grid_config())?.with_noise_seed(seed)),
        EnvKind::Snake => Box::new(SnakeMdp::new(
            SimConfig::load_or_default(env.sim_config.as_deref())?,
            seed,
        )?),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instances_have_the_fleet_spec() {
        for kind in [EnvKind::Grid, EnvKind::Snake] {
            let args = EnvArgs {
                env: kind,
                ..EnvArgs::default()
            };
            let e = instance(&args, 3).unwrap();
            assert_eq!(e.spec().fingerprint(), args.spec().unwrap().fingerprint());
        }
    }
}
