//! Where a learner starts from: the newest usable snapshot at its checkpoint path with the
//! ingest logs after it replayed ([`Checkpoint::load_durable`]); or a fresh state and a new
//! epoch. A durable learner then
//! writes a snapshot of what it resumed, which starts the next log generation
//! ([`StateStore::start`]).

use super::args::LearnerArgs;
use crate::checkpoint::{AgentConfig, Checkpoint, StateStore};
use crate::ingest::{IngestConfig, Ingestor};
use agents::learners::{AnyLearner, LearnerParams};
use agents::model::EnvSpec;
use anyhow::Context;
use std::path::Path;

/// What the learner starts with.
pub(super) struct Resumed {
    pub(super) ingestor: Ingestor,
    /// The last published policy version.
    pub(super) version: u64,
    pub(super) agent: AnyLearner,
    pub(super) epoch: u64,
    /// `None` for an `--ephemeral` learner.
    pub(super) store: Option<StateStore>,
}

/// Resumes from `checkpoint` (or starts fresh), replays the logs after the snapshot, and
/// starts the store.
pub(super) fn resume(
    args: &LearnerArgs,
    checkpoint: Option<&Path>,
    cfg: IngestConfig,
    spec: &EnvSpec,
    params: &LearnerParams,
    agent_config: &AgentConfig,
    env_hash: u64,
) -> anyhow::Result<Resumed> {
    let fleet = cfg.fleet.clone();
    let snapshot = match checkpoint {
        Some(p) => Checkpoint::load_durable(p, *spec.ram.spec())?,
        None => None,
    };
    let (ingestor, version, agent, epoch, from_generation) = match snapshot {
        Some(c) => {
            let path = checkpoint.unwrap_or(Path::new("")).display();
            anyhow::ensure!(
                c.fleet == cfg.fleet && c.env_hash == env_hash,
                "checkpoint {path} is of fleet {:?} env hash {:#x}, this learner runs fleet {:?} \
                 env hash {env_hash:#x}: give the checkpoint's fleet and environment, or another \
                 --state-dir",
                c.fleet,
                c.env_hash,
                cfg.fleet
            );
            if let Some(theirs) = &c.agent_config {
                agent_config.admits(theirs).map_err(|diffs| {
                    anyhow::anyhow!(
                        "checkpoint {path} was made by another agent configuration ({diffs}): \
                         give its flags, or another --state-dir"
                    )
                })?;
            }
            let agent = match c.agent {
                Some(a) => a,
                None => new_agent(args, spec, params)?,
            };
            tracing::info!(
                version = c.version,
                sim = c.ingest.sim_transitions,
                real = c.ingest.real_transitions,
                epoch = %format!("{:#x}", c.epoch),
                "resumed from checkpoint {path}"
            );
            let ingestor = Ingestor::resume(cfg, c.ingest)?;
            (ingestor, c.version, agent, c.epoch, Some(c.log_generation))
        }
        None => {
            let epoch = keyexprs::new_epoch();
            match checkpoint {
                Some(p) => tracing::info!(
                    epoch = %format!("{epoch:#x}"),
                    "no checkpoint at {}: a new epoch, checkpointing there",
                    p.display()
                ),
                None => tracing::warn!(
                    "--ephemeral: nothing is checkpointed, and acknowledgements are not durable \
                     (a robot bridge keeps its journal)"
                ),
            }
            let agent = new_agent(args, spec, params)?;
            (Ingestor::new(cfg), 0, agent, epoch, None)
        }
    };
    let Some(path) = checkpoint else {
        return Ok(Resumed {
            ingestor,
            version,
            agent,
            epoch,
            store: None,
        });
    };
    Checkpoint::set_aside_damaged(path, *spec.ram.spec())?;
    let store = StateStore::start(
        path,
        Checkpoint {
            fleet,
            env_hash,
            agent_config: Some(agent_config.clone()),
            epoch,
            log_generation: from_generation.unwrap_or(0),
            version,
            ingest: ingestor.state().clone(),
            agent: Some(agent.clone()),
        },
    )?;
    Ok(Resumed {
        ingestor,
        version,
        agent,
        epoch,
        store: Some(store),
    })
}

fn new_agent(
    args: &LearnerArgs,
    spec: &EnvSpec,
    params: &LearnerParams,
) -> anyhow::Result<AnyLearner> {
    let types = args.env.true_types()?;
    AnyLearner::new(args.agent, spec, params, types.as_deref())
        .with_context(|| format!("building agent {}", args.agent.name()))
}
