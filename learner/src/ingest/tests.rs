//! The ingest core as a whole: folding, de-duplication, acknowledgements, rejections, lag.

use super::{IngestConfig, IngestOutcome, Ingestor, Reject};
use agents::model::{Displacement, RamSpec, Transition};
use keyexprs::{
    encode, BatchStamp, PackedTransitions, RejectCounts, RunAck, Source, TransitionBatch,
    SCHEMA_VERSION,
};
use std::borrow::Cow;

const SPEC: RamSpec = RamSpec {
    n_states: 4,
    n_actions: 2,
    n_outcomes: 3,
};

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
        ing.ingest(&b),
        Ok(IngestOutcome::Folded {
            source: Source::Sim,
            transitions: 3
        })
    );
    assert_eq!(ing.ingest(&b), Ok(IngestOutcome::Duplicate));
    assert_eq!(ing.state().sim.get(1, 1, 2), 2.0);
    assert_eq!(ing.state().sim.total(), 3.0);
    assert_eq!(ing.state().duplicates, 1);
    let acks = ing.take_acks();
    assert_eq!(acks.len(), 1);
    assert_eq!(
        acks[0].runs,
        [RunAck {
            run_id: 1,
            highest_contiguous_seq: 0,
            transitions: 3
        }]
    );
    assert!(ing.take_acks().is_empty());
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
    assert!(matches!(ing.ingest(&garbage), Err(Reject::Malformed(_))));
    assert!(matches!(
        ing.ingest(&encode(&schema).unwrap()),
        Err(Reject::WrongSchema { got: 9 })
    ));
    assert!(matches!(
        ing.ingest(&encode(&hash).unwrap()),
        Err(Reject::WrongEnvHash { got: 7, .. })
    ));
    assert!(matches!(
        ing.ingest(&encode(&fleet).unwrap()),
        Err(Reject::WrongFleet { .. })
    ));
    assert!(matches!(
        ing.ingest(&encode(&bad_state).unwrap()),
        Err(Reject::Invalid { .. })
    ));
    assert!(matches!(
        ing.ingest(&encode(&nan).unwrap()),
        Err(Reject::Invalid { .. })
    ));
    assert!(matches!(
        ing.ingest(&encode(&flung).unwrap()),
        Err(Reject::Invalid { .. })
    ));
    assert_eq!(
        ing.state().rejected,
        RejectCounts {
            malformed: 1,
            wrong_schema: 1,
            wrong_env_hash: 1,
            wrong_fleet: 1,
            invalid: 3
        }
    );
    assert_eq!(ing.state().sim.total(), 0.0);
    assert!(ing.take_acks().is_empty());
    assert!(ing.ingest(&encode(&good).unwrap()).is_ok());
    assert_eq!(ing.state().sim.total(), 1.0);
}

#[test]
fn real_counts_stay_apart_and_merge_weighted() {
    let mut ing = ingestor();
    let mut real = batch(0, &[t(2, 1, 1)]);
    real.source = Source::Real;
    real.worker_id = Cow::Borrowed("pi");
    ing.ingest(&encode(&real).unwrap()).unwrap();
    ing.ingest(&encode(&batch(0, &[t(2, 1, 1)])).unwrap())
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
        ing.ingest(&encode(&b).unwrap()).unwrap();
    }
    let lag = &ing.lag()[0];
    assert_eq!((lag.min, lag.max, lag.batches), (0, 4, 3));
    assert!((lag.mean - 5.0 / 3.0).abs() < 1e-12);
}
