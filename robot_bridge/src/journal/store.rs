//! The journal as the bridge's [`ResendStore`]: a batch is held once it is durably on disk,
//! and a full journal takes nothing (the sender defers the batch in memory, in order).

use super::{Journal, JournalError};
use keyexprs::runtime::{HeldBatch, ResendStore};
use keyexprs::Ack;
use std::time::{Duration, Instant};

impl ResendStore for Journal {
    type Error = JournalError;

    fn hold(&mut self, b: HeldBatch<'_>, _now: Instant) -> Result<bool, JournalError> {
        match self.append(b.run_id, b.seq, b.transitions, b.payload) {
            Ok(()) => Ok(true),
            Err(JournalError::Full { .. }) => Ok(false),
            Err(e) => Err(e),
        }
    }

    fn ack(&mut self, ack: &Ack, _run_id: u64) -> Result<(), JournalError> {
        Journal::ack(self, ack)
    }

    fn due(&mut self, now: Instant, after: Duration) -> Vec<Vec<u8>> {
        Journal::due(self, now, after)
    }

    fn lowest_held(&self, run_id: u64) -> Option<u64> {
        self.lowest_pending(run_id)
    }

    fn held_batches(&self) -> u64 {
        self.unacked_batches()
    }
}
