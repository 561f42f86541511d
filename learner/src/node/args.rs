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
    /// Checkpoint file: resumed from at start, written atomically on the ack cadence and at
    /// shutdown.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Checkpoint (when --checkpoint is given) and acknowledge this often (ms).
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

fn parse_kind(s: &str) -> Result<LearnerKind, String> {
    s.parse()
}
