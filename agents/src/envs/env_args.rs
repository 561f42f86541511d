//! Which environment a fleet runs, chosen the same way by the learner (for the spec, and the
//! true types the oracle needs), by every sim worker (for the instances it steps) and by the
//! operator tools.
//!
//! A fleet learns one model, so every node shares one environment spec: for the grid, the
//! layout seed `--layout-seed` names the spec (it is part of the env-spec hash); for the
//! snake, the sim config's grid and task do (every snake of a fleet runs on the config's
//! terrain layout, which stays hidden). Building a snake *instance* needs physics, so that
//! part is `sim`'s.

use super::grid::{GridConfig, GridWorld};
use super::snake::SnakeTaskConfig;
use super::Environment;
use crate::learners::OutcomeLikelihood;
use crate::model::{EnvSpec, RamError};
use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// The environment kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EnvKind {
    /// The paper's 16x16 grid benchmark.
    Grid,
    /// The snake MDP, stepped by the Rapier physics of `sim`.
    Snake,
}

impl EnvKind {
    /// The name used on the command line and in stats.
    pub fn name(self) -> &'static str {
        match self {
            EnvKind::Grid => "grid",
            EnvKind::Snake => "snake",
        }
    }

    /// What tells the types apart here: outcome counts on the grid, the continuous
    /// relocations its transitions carry on the snake.
    pub fn outcome_likelihood(self) -> OutcomeLikelihood {
        match self {
            EnvKind::Grid => OutcomeLikelihood::Categorical,
            EnvKind::Snake => OutcomeLikelihood::snake(),
        }
    }
}

/// The environment options shared by the learner, the sim workers and the tools.
#[derive(Debug, Clone, Args)]
pub struct EnvArgs {
    /// Environment: the grid benchmark or the snake physics MDP.
    #[arg(long, value_enum, default_value_t = EnvKind::Grid)]
    pub env: EnvKind,
    /// Grid layout seed (terrain regions and walls); every node of a fleet must agree.
    #[arg(long, default_value_t = 0)]
    pub layout_seed: u64,
    /// Snake sim config (JSON, see `sim/config/snake.default.json`) [default: the built-in
    /// config].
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

/// Why the environment options do not give an environment.
#[derive(Debug, thiserror::Error)]
pub enum EnvArgsError {
    /// The grid benchmark rejected its config.
    #[error("grid: {0}")]
    Grid(#[from] RamError),
    /// The snake's sim config did not load.
    #[error(transparent)]
    SnakeConfig(#[from] super::snake::ConfigError),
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

    /// The grid benchmark's config for these options.
    pub fn grid_config(&self) -> GridConfig {
        GridConfig {
            seed: self.layout_seed,
            ..GridConfig::default()
        }
    }

    /// The snake's task (grid and `mdp` section of `--sim-config`, or the built-in one).
    pub fn snake_task(&self) -> Result<SnakeTaskConfig, EnvArgsError> {
        Ok(SnakeTaskConfig::load_or_default(
            self.sim_config.as_deref(),
        )?)
    }

    /// The fleet's environment spec.
    pub fn spec(&self) -> Result<EnvSpec, EnvArgsError> {
        Ok(match self.env {
            EnvKind::Grid => GridWorld::new(self.grid_config())?.spec().clone(),
            EnvKind::Snake => self.snake_task()?.spec(),
        })
    }

    /// The true type of every state, where the environment can tell (the oracle needs it).
    pub fn true_types(&self) -> Result<Option<Vec<u32>>, EnvArgsError> {
        Ok(match self.env {
            EnvKind::Grid => Some(GridWorld::new(self.grid_config())?.true_types().to_vec()),
            EnvKind::Snake => None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::Environment;

    #[test]
    fn grid_instances_share_the_spec_but_not_the_noise() {
        let args = EnvArgs::default();
        let spec = args.spec().unwrap();
        let world = GridWorld::new(args.grid_config()).unwrap();
        let mut a = world.clone().with_noise_seed(1);
        let mut b = world.with_noise_seed(2);
        assert_eq!(a.spec().fingerprint(), spec.fingerprint());
        assert_eq!(b.spec().fingerprint(), spec.fingerprint());
        let run = |e: &mut GridWorld| -> Vec<u16> {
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

    #[test]
    fn a_missing_sim_config_is_a_clear_error() {
        let args = EnvArgs {
            env: EnvKind::Snake,
            sim_config: Some("/nonexistent/snake.json".into()),
            ..EnvArgs::default()
        };
        let e = args.spec().unwrap_err().to_string();
        assert!(e.contains("/nonexistent/snake.json"), "{e}");
    }
}
