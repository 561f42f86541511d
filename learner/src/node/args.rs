//! The learner's command-line options.

use agents::envs::EnvArgs;
use agents::learners::LearnerKind;
use clap::Args;
use keyexprs::runtime::ZenohArgs;
use std::path::PathBuf;

/// Options of the `learner` binary.
#[derive(Debug, Clone, Args)]
pub struct LearnerArgs {
    /// Zenoh connection.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Environment (must match the workers').
    #[command(flatten)]
    pub env: EnvArgs,
    /// Node id (`stats/learner/<id>`, `alive/learner/<id>`).
    #[arg(long, default_value = "learner")]
    pub id: String,
    /// Agent: sc_rmax, rmax, or oracle (RAM-Rmax given the true types; grid only).
    #[arg(long, default_value = "sc_rmax", value_parser = parse_kind)]
    pub agent: LearnerKind,
    /// Known-ness threshold m (samples per state-action, or per type-action for SC-Rmax).
    /// Default: the L1 bound for the environment's outcome count with epsilon 0.5 and delta
    /// 0.1 (`agents::learners::default_known_threshold`): 46 on the grid (5 outcomes), 169 on
    /// the snake (27).
    #[arg(long)]
    pub m: Option<f64>,
    /// SC-Rmax's number of types: `auto` learns it (a Chinese-restaurant prior over types,
    /// `sc_rmax_auto`); a number K fixes it. Only read with `--agent sc_rmax`. `auto` is the
    /// default because nobody knows how many terrains a site has.
    #[arg(long, default_value = "auto")]
    pub clusters: agents::learners::Clusters,
    /// How SC-Rmax explores: `model-bonus` backs every pair up on the learned mixture model
    /// with a bonus for unidentified states and unfinished type-actions; `rmax-state` is the
    /// paper's version, unknown pairs lead to a fictitious R_max state.
    #[arg(long, default_value_t = agents::learners::ExplorationMode::ModelBonus)]
    pub exploration: agents::learners::ExplorationMode,
    /// SC-Rmax's initialisation seed.
    #[arg(long, default_value_t = 0)]
    pub agent_seed: u64,
    /// Value-iteration tolerance.
    #[arg(long, default_value_t = 1e-4)]
    pub vi_tolerance: f64,
    /// Weight w of one real transition in the agent's counts (see `agents::model::SimToReal`):
    /// n = min(1, c / N_sim) n_sim + w n_real per state-action.
    #[arg(long, default_value_t = 2.0)]
    pub real_weight: f64,
    /// c: once a state-action has real samples, the most pseudo-counts its sim data still
    /// contributes, so that c / w real samples weigh as much as all the sim ones (pairs without
    /// real data keep all their sim counts). `inf` pools sim and real as n_sim + w n_real.
    #[arg(long, default_value_t = 20.0)]
    pub sim_prior_strength: f64,
    /// Publish a new policy after this many new transitions...
    #[arg(long, default_value_t = 2000)]
    pub publish_every: u64,
    /// ...or after this long (ms), whichever comes first (only when something changed).
    #[arg(long, default_value_t = 250)]
    pub publish_interval_ms: u64,
    /// Re-issue the latest policy, unchanged but freshly stamped, after this long (ms)
    /// without a new one: the robot's permit to keep acting while no new transitions arrive.
    /// A robot bridge stops when its policy was issued more than its `policy_max_age_s` ago,
    /// so keep this well below that (30 s by default).
    #[arg(long, default_value_t = 1000)]
    pub permit_interval_ms: u64,
    /// Where the learner keeps its state.
    #[command(flatten)]
    pub state: StateArgs,
    /// Checkpoint (unless --ephemeral) and acknowledge this often (ms).
    #[arg(long, default_value_t = 500)]
    pub ack_interval_ms: u64,
    /// Stats period (ms).
    #[arg(long, default_value_t = 500)]
    pub stats_interval_ms: u64,
    /// Stop after this many seconds [default: run until SIGINT/SIGTERM].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Write the learning curve here (curve.csv each stats period, curve.svg).
    #[arg(long, value_name = "DIR")]
    pub curve: Option<PathBuf>,
}

/// The checkpoint's file name in the state directory.
pub const CHECKPOINT_FILE: &str = "learner.ckpt";

/// Where a learner keeps its checkpoint, shared by `learner` and `snakectl up`.
#[derive(Debug, Clone, Default, Args)]
pub struct StateArgs {
    /// Where the learner keeps its state: its checkpoint `learner.ckpt` (resumed from at
    /// start, written atomically before each round of acknowledgements and at shutdown), the
    /// previous generation `learner.ckpt.prev`, and the lock `learner.ckpt.lock` that keeps a
    /// second learner out [default: $XDG_STATE_HOME/snake-rl/FLEET/ID, else
    /// ~/.local/state/snake-rl/FLEET/ID].
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
    /// The checkpoint file itself, wherever it is [default: STATE_DIR/learner.ckpt].
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Keep no state: nothing is resumed or written, and acknowledgements say they are not
    /// durable, so a robot bridge keeps its journal until a durable learner holds it. For
    /// tests and throw-away runs.
    #[arg(long, conflicts_with_all = ["state_dir", "checkpoint"])]
    pub ephemeral: bool,
}

impl StateArgs {
    /// Where the checkpoint of learner `id` of `fleet` is: `None` when `--ephemeral`; else
    /// `--checkpoint`, or `learner.ckpt` in `--state-dir` or its default.
    pub fn checkpoint_path(&self, fleet: &str, id: &str) -> anyhow::Result<Option<PathBuf>> {
        if self.ephemeral {
            return Ok(None);
        }
        if let Some(file) = &self.checkpoint {
            return Ok(Some(file.clone()));
        }
        let dir = match &self.state_dir {
            Some(d) => d.clone(),
            None => default_state_dir(fleet, id)?,
        };
        Ok(Some(dir.join(CHECKPOINT_FILE)))
    }

    /// The same options as command-line arguments (for a child learner).
    pub fn to_cli(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(d) = &self.state_dir {
            out.extend(["--state-dir".to_owned(), d.display().to_string()]);
        }
        if let Some(f) = &self.checkpoint {
            out.extend(["--checkpoint".to_owned(), f.display().to_string()]);
        }
        if self.ephemeral {
            out.push("--ephemeral".to_owned());
        }
        out
    }
}

/// `$XDG_STATE_HOME/snake-rl/FLEET/ID`, else `$HOME/.local/state/snake-rl/FLEET/ID`.
fn default_state_dir(fleet: &str, id: &str) -> anyhow::Result<PathBuf> {
    let base = match (std::env::var_os("XDG_STATE_HOME"), std::env::var_os("HOME")) {
        (Some(x), _) if !x.is_empty() => PathBuf::from(x),
        (_, Some(h)) if !h.is_empty() => PathBuf::from(h).join(".local/state"),
        _ => anyhow::bail!(
            "neither XDG_STATE_HOME nor HOME is set: give --state-dir DIR, or --ephemeral to keep \
             no state"
        ),
    };
    Ok(base.join("snake-rl").join(fleet).join(id))
}

fn parse_kind(s: &str) -> Result<LearnerKind, String> {
    s.parse()
}
