//! Phase 1, the ingest core: [`Ingestor::ingest`] alone on pre-encoded payloads, in this
//! process (decode, validate, de-duplicate, fold; no transport). It runs twice in one
//! process: on the grid's transitions, and on snake-shaped transitions that carry a
//! continuous relocation, whose moments the fold adds as well (`agents::model::MomentTable`).

use crate::workers::grid_batches;
use crate::{FLEET, POOL_BATCHES};
use agents::envs::{EnvArgs, EnvKind};
use agents::model::{Displacement, EnvSpec, Transition};
use anyhow::{bail, ensure};
use keyexprs::{encode, BatchStamp, FleetKeys, PackedTransitions, Source};
use learner::{IngestConfig, IngestOutcome, Ingestor};
use std::time::{Duration, Instant};

/// The ingest core's two figures, transitions per second of ingest time.
pub struct CoreRates {
    /// On the grid's transitions (no relocation).
    pub grid: f64,
    /// On the snake MDP's shape, every transition with a relocation.
    pub relocations: f64,
}

/// Phase 1: [`Ingestor::ingest`] alone, on the grid and then on relocations.
pub fn ingest_core(batch: usize, seconds: f64) -> anyhow::Result<CoreRates> {
    let grid = EnvArgs::default().spec()?;
    let snake = EnvArgs {
        env: EnvKind::Snake,
        ..EnvArgs::default()
    }
    .spec()?;
    Ok(CoreRates {
        grid: rate(&grid, &grid_batches(99, batch)?, seconds)?,
        relocations: rate(&snake, &relocation_batches(&snake, batch), seconds)?,
    })
}

/// [`POOL_BATCHES`] batches of `n` valid transitions of `spec` that walk every state, action
/// and outcome (strides prime to each count), each with a relocation of a few centimetres
/// and no wall contact.
pub fn relocation_batches(spec: &EnvSpec, n: usize) -> Vec<PackedTransitions<'static>> {
    let ram = *spec.ram.spec();
    let mut i = 0usize;
    (0..POOL_BATCHES)
        .map(|_| {
            let mut p = PackedTransitions::with_capacity(n);
            for _ in 0..n {
                p.push(&Transition {
                    state: (i * 7_919 % ram.n_states) as u32,
                    action: (i * 31 % ram.n_actions) as u16,
                    outcome: (i * 37 % ram.n_outcomes) as u16,
                    reward: -0.01,
                    displacement: Some(Displacement {
                        forward_m: 0.01 * (i % 17) as f32,
                        lateral_m: 0.005 * (i % 11) as f32 - 0.025,
                        turn_rad: 0.05 * (i % 13) as f32 - 0.3,
                        wall_contact: false,
                        off_cell: false,
                    }),
                });
                i += 1;
            }
            p
        })
        .collect()
}

/// Transitions per second of ingest time of `pool`'s batches, made fresh (new run ids).
fn rate(spec: &EnvSpec, pool: &[PackedTransitions<'_>], seconds: f64) -> anyhow::Result<f64> {
    let env_hash = spec.fingerprint();
    let mut ingestor = Ingestor::new(IngestConfig {
        fleet: FLEET.to_owned(),
        env_hash,
        spec: *spec.ram.spec(),
    });
    let key = FleetKeys::new(FLEET)?.transitions(Source::Sim, "core")?;
    let (mut folded, mut busy, mut run_id) = (0u64, Duration::ZERO, 0u64);
    while busy.as_secs_f64() < seconds {
        run_id += 1;
        // 1024 fresh payloads (8 MiB at 680 transitions): more than the caches hold, as
        // payloads fresh off the network are.
        let payloads = (0..1024u64)
            .map(|seq| {
                encode(
                    &BatchStamp {
                        fleet: FLEET.into(),
                        env_hash,
                        source: Source::Sim,
                        worker_id: "core".into(),
                        run_id,
                    }
                    .batch(seq, seq, 0, pool[seq as usize % pool.len()].view()),
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let started = Instant::now();
        for p in &payloads {
            match ingestor.ingest(&key, p)? {
                IngestOutcome::Folded { transitions, .. } => folded += transitions as u64,
                IngestOutcome::Duplicate => bail!("a fresh batch was taken for a duplicate"),
            }
        }
        busy += started.elapsed();
    }
    ensure!(
        ingestor.state().sim.total() == folded as f64,
        "counts disagree"
    );
    Ok(folded as f64 / busy.as_secs_f64())
}
