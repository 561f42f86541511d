//! Property tests over the large input spaces: the RAM tables, the gait, counts, clustering scores.

use agents::envs::snake::{duty_cycle, duty_cycles, GaitParams, MotionPrimitive};
use agents::envs::Environment;
use agents::envs::{GridConfig, GridWorld};
use agents::experiment::adjusted_rand_index;
use agents::model::{CountTable, RamSpec, Transition};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn eta_and_zeta_round_trip(seed in 0u64..1000) {
        let grid = GridWorld::new(GridConfig { seed, ..GridConfig::default() }).unwrap();
        let ram = &grid.spec().ram;
        for s in 0..ram.spec().n_states as u32 {
            for o in 0..5u16 {
                let next = ram.eta(s, o).unwrap();
                let back = ram.zeta(s, next).unwrap().expect("eta's target has a preimage");
                // zeta gives the canonical preimage: it reaches the same state ...
                prop_assert_eq!(ram.eta(s, back).unwrap(), next);
                // ... and is the outcome itself whenever that target is reached by one outcome only.
                let unique = (0..5u16).filter(|&j| ram.eta(s, j).unwrap() == next).count() == 1;
                if unique {
                    prop_assert_eq!(back, o);
                }
            }
        }
        prop_assert!(ram.eta(256, 0).is_err());
        prop_assert!(ram.eta(0, 5).is_err());
        prop_assert!(ram.zeta(0, 999).is_err());
    }

    #[test]
    fn gait_matches_eq1_and_stays_within_amplitude(
        amp in -0.5f64..1.5, off in -1.5f64..1.5, t in 0.0f64..100.0,
        omega in 0.1f64..5.0, alpha in 0.0f64..3.2,
    ) {
        let gait = GaitParams { omega_hz: omega, alpha };
        let p = MotionPrimitive::new(amp, off);
        let a = amp.clamp(0.0, 1.0);
        let phi = off.clamp(-1.0, 1.0);
        let all = duty_cycles(&gait, &p, t);
        for (i, &mu) in all.iter().enumerate() {
            let want = ((2.0 * std::f64::consts::PI * omega * t + alpha * i as f64).sin() + phi).clamp(-1.0, 1.0) * a;
            prop_assert!((mu - want).abs() < 1e-12);
            prop_assert!(mu.abs() <= a + 1e-12);
            prop_assert_eq!(mu, duty_cycle(&gait, &p, i, t));
        }
    }

    #[test]
    fn weighted_merge_is_the_weighted_sum(
        obs in proptest::collection::vec((0u32..6, 0u16..2, 0u16..3, 0usize..2), 0..60),
        w_sim in 0.0f64..3.0, w_real in 0.0f64..3.0,
    ) {
        let spec = RamSpec::new(6, 2, 3 );
        let mut tables = [CountTable::new(spec), CountTable::new(spec)];
        for &(s, a, o, src) in &obs {
            tables[src].observe(&Transition { state: s, action: a, outcome: o, reward: 0.0, displacement: None }, 1.0).unwrap();
        }
        let merged = CountTable::merge_weighted(spec, &[(&tables[0], w_sim), (&tables[1], w_real)]).unwrap();
        for i in 0..merged.as_slice().len() {
            let want = w_sim * tables[0].as_slice()[i] + w_real * tables[1].as_slice()[i];
            prop_assert!((merged.as_slice()[i] - want).abs() < 1e-9);
        }
        prop_assert!((merged.total() - (w_sim * tables[0].total() + w_real * tables[1].total())).abs() < 1e-9);
    }

    #[test]
    fn ari_is_one_under_relabelling_and_symmetric(labels in proptest::collection::vec(0u32..4, 2..80), other in proptest::collection::vec(0u32..4, 80)) {
        let relabelled: Vec<u32> = labels.iter().map(|&l| 3 - l).collect();
        prop_assert!((adjusted_rand_index(&labels, &relabelled) - 1.0).abs() < 1e-12);
        let b = &other[..labels.len()];
        let (x, y) = (adjusted_rand_index(&labels, b), adjusted_rand_index(b, &labels));
        prop_assert!((x - y).abs() < 1e-12);
        prop_assert!(x <= 1.0 + 1e-12);
    }

    #[test]
    fn the_grid_never_leaves_its_states(seed in 0u64..200, actions in proptest::collection::vec(0u16..8, 1..200)) {
        let mut grid = GridWorld::new(GridConfig { seed, ..GridConfig::default() }).unwrap();
        for a in actions {
            let step = grid.step(a);
            prop_assert!(step.transition.validate(grid.spec().ram.spec()).is_ok());
            prop_assert!(!grid.walls()[step.next as usize]);
        }
    }
}
