//! The ingest core as a whole: folding, de-duplication, acknowledgements, rejections, lag.

use super::{
    AckOrigin, IngestConfig, IngestOutcome, Ingestor, Reject, MAX_OPEN_RUNS, MAX_SIM_WORKERS,
};
use agents::model::{Displacement, RamSpec, Transition};
use keyexprs::{
    encode, BatchStamp, PackedTransitions, RejectCounts, RunAck, Source, TransitionBatch,
    SCHEMA_VERSION,
};
use std::borrow::Cow;

const SPEC: RamSpec = RamSpec::new(4, 2, 3);

/// The learner that acknowledges.
const ORIGIN: AckOrigin = AckOrigin {
    learner_id: String::new(),
    epoch: 7,
    durable: true,
};

/// Worker `w0`'s key in fleet `f`: the one [`batch`]es come from.
const W0: &str = "snake/f/v1/transitions/sim/w0";
/// The robot `pi`'s key in fleet `f`.
const PI: &str = "snake/f/v1/transitions/real/pi";

fn ingestor() -> Ingestor {
    Ingestor::new(IngestConfig {
        fleet: "f".into(),
        env_hash: 42,
        spec: SPEC,
    })
}

fn batch(seq: u64, ts: &[Transition]) -> TransitionBatch<'static> {
    let stamp = BatchStamp {
        fleet: "f".into(),
        env_hash: 42,
        source: Source::Sim,
        worker_id: "w0".into(),
        run_id: 1,
    };
    stamp
        .batch(seq, 0, 0, PackedTransitions::from_transitions(ts))
        .into_owned()
}

fn t(state: u32, action: u16, outcome: u16) -> Transition {
    Transition {
        state,
        action,
        outcome,
        reward: 0.0,
        displacement: None,
    }
}

#[test]
fn folds_dedups_and_acks() {
    let mut ing = ingestor();
    let b = encode(&batch(0, &[t(1, 1, 2), t(1, 1, 2), t(3, 0, 0)])).unwrap();
    assert_eq!(
        ing.ingest(W0, &b),
        Ok(IngestOutcome::Folded {
            source: Source::Sim,
            transitions: 3
        })
    );
    assert_eq!(ing.ingest(W0, &b), Ok(IngestOutcome::Duplicate));
    assert_eq!(ing.state().sim.get(1, 1, 2), 2.0);
    assert_eq!(ing.state().sim.total(), 3.0);
    assert_eq!(ing.state().duplicates, 1);
    let acks = ing.take_acks(&ORIGIN);
    assert_eq!(acks.len(), 1);
    assert_eq!(
        acks[0].runs,
        [RunAck {
            run_id: 1,
            highest_contiguous_seq: 0,
            transitions: 3
        }]
    );
    assert!(ing.take_acks(&ORIGIN).is_empty());
}

#[test]
fn each_bad_kind_has_its_counter_and_leaves_counts_alone() {
    let mut ing = ingestor();
    let good = batch(0, &[t(0, 0, 0)]);
    let mut schema = good.clone();
    schema.schema_version = 9;
    let mut hash = good.clone();
    hash.env_hash = 7;
    let mut fleet = good.clone();
    fleet.fleet = Cow::Borrowed("other");
    let bad_state = batch(0, &[t(0, 0, 0), t(4, 0, 0)]);
    let mut nan = batch(0, &[t(0, 0, 0)]);
    nan.transitions = PackedTransitions::from_transitions(&[Transition {
        reward: f32::NAN,
        ..t(0, 0, 0)
    }]);
    let mut flung = batch(0, &[t(0, 0, 0)]);
    flung.transitions = PackedTransitions::from_transitions(&[Transition {
        displacement: Some(Displacement {
            lateral_m: 1e6,
            ..Displacement::default()
        }),
        ..t(0, 0, 0)
    }]);
    let garbage = [&[SCHEMA_VERSION as u8][..], b"garbage"].concat();
    assert!(matches!(
        ing.ingest(W0, &garbage),
        Err(Reject::Malformed(_))
    ));
    assert!(matches!(
        ing.ingest(W0, &encode(&schema).unwrap()),
        Err(Reject::WrongSchema { got: 9 })
    ));
    assert!(matches!(
        ing.ingest(W0, &encode(&hash).unwrap()),
        Err(Reject::WrongEnvHash { got: 7, .. })
    ));
    assert!(matches!(
        ing.ingest(W0, &encode(&fleet).unwrap()),
        Err(Reject::WrongFleet { .. })
    ));
    assert!(matches!(
        ing.ingest(W0, &encode(&bad_state).unwrap()),
        Err(Reject::Invalid { .. })
    ));
    assert!(matches!(
        ing.ingest(W0, &encode(&nan).unwrap()),
        Err(Reject::Invalid { .. })
    ));
    assert!(matches!(
        ing.ingest(W0, &encode(&flung).unwrap()),
        Err(Reject::Invalid { .. })
    ));
    assert_eq!(
        ing.state().rejected,
        RejectCounts {
            malformed: 1,
            wrong_schema: 1,
            wrong_env_hash: 1,
            wrong_fleet: 1,
            invalid: 3,
            key_mismatch: 0,
            worker_cap: 0,
            run_cap: 0,
        }
    );
    assert_eq!(ing.state().sim.total(), 0.0);
    assert!(ing.take_acks(&ORIGIN).is_empty());
    assert!(ing.ingest(W0, &encode(&good).unwrap()).is_ok());
    assert_eq!(ing.state().sim.total(), 1.0);
}

#[test]
fn real_counts_stay_apart_and_merge_weighted() {
    let mut ing = ingestor();
    let mut real = batch(0, &[t(2, 1, 1)]);
    real.source = Source::Real;
    real.worker_id = Cow::Borrowed("pi");
    ing.ingest(PI, &encode(&real).unwrap()).unwrap();
    ing.ingest(W0, &encode(&batch(0, &[t(2, 1, 1)])).unwrap())
        .unwrap();
    assert_eq!(ing.state().real.total(), 1.0);
    assert_eq!(ing.state().sim.total(), 1.0);
    let rule = agents::model::SimToReal {
        prior_strength: f64::INFINITY,
        real_weight: 4.0,
    };
    let st = ing.state();
    assert_eq!(rule.merge(&st.sim, &st.real).unwrap().get(2, 1, 1), 5.0);
}

#[test]
fn lag_is_tracked_per_worker() {
    let mut ing = ingestor();
    for (seq, (published, acted)) in [(5, 5), (9, 5), (9, 8)].into_iter().enumerate() {
        ing.set_published_version(published);
        let mut b = batch(seq as u64, &[t(0, 0, 0)]);
        b.policy_version = acted;
        ing.ingest(W0, &encode(&b).unwrap()).unwrap();
    }
    let lag = &ing.lag()[0];
    assert_eq!((lag.min, lag.max, lag.batches), (0, 4, 3));
    assert!((lag.mean - 5.0 / 3.0).abs() < 1e-12);
}

/// The robot's batch `seq` of run 1 (all below it settled), with one transition.
fn robot_batch(seq: u64) -> TransitionBatch<'static> {
    let mut b = batch(seq, &[t(2, 1, 1)]);
    b.low_water = seq;
    b.source = Source::Real;
    b.worker_id = Cow::Borrowed("pi");
    b
}

#[test]
fn a_batch_speaks_only_for_the_sender_its_key_names() {
    let mut ing = ingestor();
    // A sim worker's batch that says it is real, on the sim worker's own key.
    let mut spoof = batch(0, &[t(1, 0, 0)]);
    spoof.source = Source::Real;
    // A sim worker that names the robot and pushes its low_water far ahead.
    let mut impersonation = robot_batch(999);
    impersonation.source = Source::Sim;
    impersonation.low_water = 999;
    let good = encode(&batch(0, &[t(1, 0, 0)])).unwrap();
    for (key, b) in [
        (W0, encode(&spoof).unwrap()),
        (W0, encode(&impersonation).unwrap()),
        (PI, good.clone()),
        ("snake/other/v1/transitions/sim/w0", good.clone()),
        ("snake/f/v1/ack/w0", good.clone()),
    ] {
        assert!(
            matches!(ing.ingest(key, &b), Err(Reject::KeyMismatch { .. })),
            "{key}"
        );
    }
    assert_eq!(ing.state().rejected.key_mismatch, 5);
    assert_eq!(ing.state().rejected.total(), 5);
    assert_eq!(ing.state().real.total() + ing.state().sim.total(), 0.0);
    assert!(
        ing.state().workers.is_empty(),
        "a rejected batch opened a ledger"
    );
    // The robot's own batch is folded, not taken for a duplicate; a run the learner does
    // not know starts wherever its sender stands (a journal resent to a learner that lost
    // its checkpoint).
    assert_eq!(
        ing.ingest(PI, &encode(&robot_batch(1 << 40)).unwrap()),
        Ok(IngestOutcome::Folded {
            source: Source::Real,
            transitions: 1
        })
    );
}

#[test]
fn sequence_arithmetic_is_checked_not_wrapped() {
    let mut ing = ingestor();
    let mut at_max = batch(u64::MAX, &[t(0, 0, 0)]);
    at_max.low_water = 0;
    let mut low_at_max = batch(5, &[t(0, 0, 0)]);
    low_at_max.low_water = u64::MAX;
    let mut past_itself = batch(5, &[t(0, 0, 0)]);
    past_itself.low_water = 7;
    for b in [at_max, low_at_max, past_itself] {
        assert!(matches!(
            ing.ingest(W0, &encode(&b).unwrap()),
            Err(Reject::Invalid { .. })
        ));
    }
    assert_eq!(ing.state().rejected.invalid, 3);
    // low_water = seq + 1 is the most a batch may settle, and it may.
    let mut settles_itself = batch(5, &[t(0, 0, 0)]);
    settles_itself.low_water = 6;
    assert!(ing.ingest(W0, &encode(&settles_itself).unwrap()).is_ok());
    assert_eq!(ing.state().sim.total(), 1.0);
}

#[test]
fn the_sender_strings_in_a_rejection_are_escaped() {
    let mut ing = ingestor();
    let key = "snake/f/v1/transitions/sim/w0\nforged log line";
    let err = ing
        .ingest(key, &encode(&batch(0, &[t(0, 0, 0)])).unwrap())
        .unwrap_err();
    let mut bad_id = batch(0, &[t(0, 0, 0)]);
    bad_id.worker_id = Cow::Borrowed("w0\u{1b}[2J\nforged");
    let err2 = ing.ingest(W0, &encode(&bad_id).unwrap()).unwrap_err();
    for e in [err.to_string(), err2.to_string()] {
        assert!(!e.contains('\n') && !e.contains('\u{1b}'), "{e}");
    }
}

/// Batch `seq` of the robot's run `run`, as its journal holds it: published while the whole
/// run was held (`low_water` 0), with two transitions.
fn journal_batch(run: u64, seq: u64) -> Vec<u8> {
    let mut b = robot_batch(seq);
    b.run_id = run;
    b.low_water = 0;
    b.transitions = PackedTransitions::from_transitions(&[t(2, 1, 1), t(3, 0, 2)]);
    encode(&b).unwrap()
}

#[test]
fn a_flood_of_sim_worker_ids_is_capped_and_never_crowds_out_the_robot() {
    let mut ing = ingestor();
    let flood = MAX_SIM_WORKERS + 10;
    for i in 0..flood {
        let mut b = batch(0, &[t(0, 0, 0)]);
        let id = format!("flood{i}");
        b.worker_id = Cow::Owned(id.clone());
        let out = ing.ingest(
            &format!("snake/f/v1/transitions/sim/{id}"),
            &encode(&b).unwrap(),
        );
        assert_eq!(out.is_ok(), i < MAX_SIM_WORKERS, "worker {i}: {out:?}");
    }
    assert_eq!(ing.state().rejected.worker_cap, 10);
    assert_eq!(ing.state().sim_transitions, MAX_SIM_WORKERS as u64);
    // The robot is a class of its own: its first batch is folded.
    assert!(ing.ingest(PI, &journal_batch(7, 0)).is_ok());
    assert_eq!(ing.state().real_transitions, 2);
    // A known sim worker goes on.
    let mut next = batch(1, &[t(0, 0, 0)]);
    next.worker_id = Cow::Borrowed("flood3");
    assert!(ing
        .ingest("snake/f/v1/transitions/sim/flood3", &encode(&next).unwrap())
        .is_ok());
    // A sim worker may not take the robot's worker id on its own class's key.
    let mut squat = batch(0, &[t(0, 0, 0)]);
    squat.worker_id = Cow::Borrowed("pi");
    assert!(matches!(
        ing.ingest("snake/f/v1/transitions/sim/pi", &encode(&squat).unwrap()),
        Err(Reject::Invalid { .. })
    ));
}

#[test]
fn a_robot_resending_many_runs_to_a_learner_that_lost_its_checkpoint_loses_nothing() {
    // A journal of three times as many runs as a worker keeps open, five batches each.
    let runs: Vec<u64> = (0..3 * MAX_OPEN_RUNS as u64).map(|r| 1000 + r).collect();
    let journal: Vec<(u64, u64)> = runs
        .iter()
        .flat_map(|&r| (0..5).map(move |s| (r, s)))
        .collect();
    let total = 2 * journal.len() as u64;

    // Resent in journal order, as the bridge does: every batch folds, none is refused.
    let mut ing = ingestor();
    for &(run, seq) in &journal {
        assert!(matches!(
            ing.ingest(PI, &journal_batch(run, seq)),
            Ok(IngestOutcome::Folded { .. })
        ));
    }
    assert_eq!(ing.state().real_transitions, total);
    assert_eq!(ing.state().rejected.total(), 0);
    assert!(ing.state().retired_runs > 0);
    // Every run is acknowledged in full, so the journal frees it, even the retired ones...
    let acks = ing.take_acks(&ORIGIN);
    for &run in &runs {
        let a = acks[0]
            .runs
            .iter()
            .find(|a| a.run_id == run)
            .expect("acked");
        assert_eq!((a.highest_contiguous_seq, a.transitions), (4, 10));
    }
    // ...and a second resend (the acks were lost) is all duplicates.
    for &(run, seq) in &journal {
        assert_eq!(
            ing.ingest(PI, &journal_batch(run, seq)),
            Ok(IngestOutcome::Duplicate)
        );
    }
    assert_eq!(ing.state().real_transitions, total);

    // Resent out of order: what is refused for want of room comes again and gets in, so
    // after a few rounds every batch is folded exactly once.
    let mut ing = ingestor();
    let mut order = journal.clone();
    let mut x = 7u64;
    for i in (1..order.len()).rev() {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        order.swap(i, (x >> 33) as usize % (i + 1));
    }
    for round in 0.. {
        assert!(round < 10, "still refused after {round} rounds");
        let refused = order
            .iter()
            .filter(|&&(run, seq)| ing.ingest(PI, &journal_batch(run, seq)).is_err())
            .count();
        if refused == 0 {
            break;
        }
    }
    assert_eq!(ing.state().real_transitions, total);
    assert!(
        ing.state().rejected.run_cap > 0,
        "the shuffle never hit the bound"
    );
    assert_eq!(ing.state().rejected.total(), ing.state().rejected.run_cap);
}
