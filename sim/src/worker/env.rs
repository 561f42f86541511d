//! Which environment a fleet runs, built the same way by the learner (for the spec, and the
//! true types the oracle needs) and by every sim worker (for the instances it steps).
//!
//! A fleet learns one model, so every node shares one environment spec: for the grid, the
//! layout seed `--layout-seed` (it names the spec, so it is part of the env-spec hash); for
//! the snake, the sim config (the spec depends only on its grid and task, and every snake
//! of a fleet runs on the config's terrain layout). Each environment instance of a worker
//! has its own copy of that terrain and its own noise stream, seeded by `--seed` and its
//! index.

use crate::{SimConfig, SnakeMdp};
use agents::grid::{GridConfig, GridWorld};
use agents::{EnvSpec, Environment};
use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// The environment kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EnvKind {
    /// The paper's 16x16 grid benchmark (`agents::grid`).
    Grid,
    /// The Rapier snake MDP (`sim::mdp`).
    Snake,
}

impl EnvKind {
    /// The name used in stats.
    pub fn name(self) -> &'static str {
        match self {
            EnvKind::Grid => "grid",
            EnvKind::Snake => "snake",
        }
    }
}

/// The environment options shared by the learner and the sim workers.
#[derive(Debug, Clone, Args)]
pub struct EnvArgs {
    /// Environment: the grid benchmark or the snake physics MDP.
    #[arg(long, value_enum, default_value_t = EnvKind::Grid)]
    pub env: EnvKind,
    /// Grid layout seed (terrain regions and walls); every node of a fleet must agree.
    #[arg(long, default_value_t = 0)]
    pub layout_seed: u64,
    /// Snake sim config (JSON, see `sim::config`) [default: the built-in config].
    #[arg(long, value_name = "FILE")]
    pub sim_config: Option<PathBuf>,
}

impl Default for EnvArgs {
    fn default() -> Self {
        EnvArgs {
            env: EnvKind::Grid,
            layout_seed: 0,
            sim_config: None,
        }
    }
}

impl EnvArgs {
    /// These options as command-line arguments, to hand to a child process.
    pub fn to_cli(&self) -> Vec<String> {
        let mut out = vec![
            "--env".to_owned(),
            self.env.name().to_owned(),
            "--layout-seed".to_owned(),
            self.layout_seed.to_string(),
        ];
        if let Some(p) = &self.sim_config {
            out.extend(["--sim-config".to_owned(), p.display().to_string()]);
        }
        out
    }

    fn grid_config(&self) -> GridConfig {
        GridConfig {
            seed: self.layout_seed,
            ..GridConfig::default()
        }
    }

    fn sim_config(&self) -> anyhow::Result<SimConfig> {
        Ok(SimConfig::load_or_default(self.sim_config.as_deref())?)
    }

    /// The fleet's environment spec.
    pub fn spec(&self) -> anyhow::Result<EnvSpec> {
        Ok(match self.env {
            EnvKind::Grid => GridWorld::new(self.grid_config())?.spec().clone(),
            EnvKind::Snake => crate::mdp::snake_spec(&self.sim_config()?),
        })
    }

    /// The true type of every state, where the environment can tell (the oracle needs it).
    pub fn true_types(&self) -> anyhow::Result<Option<Vec<u32>>> {
        Ok(match self.env {
            EnvKind::Grid => Some(GridWorld::new(self.grid_config())?.true_types().to_vec()),
            EnvKind::Snake => None,
        })
    }

    /// Environment instance `index` with noise seed `seed`.
    pub fn instance(&self, seed: u64) -> anyhow::Result<Box<dyn Environment + Send>> {
        Ok(match self.env {
            // Each instance its own noise: instances of one layout would otherwise draw identical
            // outcome streams.
            EnvKind::Grid => Box::new(GridWorld::new(self.grid_config())?.with_noise_seed(seed)),
            EnvKind::Snake => Box::new(SnakeMdp::new(self.sim_config()?, seed)?),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_instances_share_the_spec_but_not_the_noise() {
        let args = EnvArgs::default();
        let spec = args.spec().unwrap();
        let mut a = args.instance(1).unwrap();
        let mut b = args.instance(2).unwrap();
        assert_eq!(a.spec().fingerprint(), spec.fingerprint());
        assert_eq!(b.spec().fingerprint(), spec.fingerprint());
        let run = |e: &mut Box<dyn Environment + Send>| -> Vec<u16> {
            (0..200)
                .map(|i| e.step((i % 4) as u16).transition.outcome)
                .collect()
        };
        assert_ne!(run(&mut a), run(&mut b));
        let other = EnvArgs {
            layout_seed: 1,
            ..EnvArgs::default()
        };
        assert_ne!(other.spec().unwrap().fingerprint(), spec.fingerprint());
    }

    #[test]
    fn grid_outcomes_follow_the_true_law() {
        let args = EnvArgs::default();
        let world = GridWorld::new(args.grid_config()).unwrap();
        let mut e = world.clone().with_noise_seed(5);
        let s = e.state() as usize;
        let mut hits = [0usize; 5];
        for _ in 0..20_000 {
            let step = e.step(0);
            hits[step.transition.outcome as usize] += 1;
            e.reset();
        }
        let law = &world.true_probs()[s * 20..s * 20 + 5];
        for o in 0..5 {
            assert!((hits[o] as f64 / 20_000.0 - law[o]).abs() < 0.015, "{o}");
        }
    }
}
