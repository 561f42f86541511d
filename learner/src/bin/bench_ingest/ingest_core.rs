//! Phase 1, the ingest core: [`Ingestor::ingest`] alone on pre-encoded payloads, in this
//! process (decode, validate, de-duplicate, fold; no transport).

use crate::workers::grid_batches;
use crate::FLEET;
use agents::envs::EnvArgs;
use anyhow::{bail, ensure};
use keyexprs::{encode, BatchStamp, Source};
use learner::{IngestConfig, IngestOutcome, Ingestor};
use std::time::{Duration, Instant};

/// Phase 1: [`Ingestor::ingest`] alone, transitions per second of ingest time.
pub fn ingest_core(batch: usize, env_hash: u64, seconds: f64) -> anyhow::Result<f64> {
    let spec = *EnvArgs::default().spec()?.ram.spec();
    let mut ingestor = Ingestor::new(IngestConfig {
        fleet: FLEET.to_owned(),
        env_hash,
        spec,
    });
    let pool = grid_batches(99, batch)?;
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
            match ingestor.ingest(p)? {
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
