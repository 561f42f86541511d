//! How SC-Rmax makes exploring pay, and when it calls a state's type identified (issue 12;
//! the argument is in `docs/exploration.md`).
//!
//! Two modes, chosen by [`ExplorationMode`]:
//! - **`rmax-state`** (the paper): a pair is known when its state's confidence passes `tau`
//!   and its type-action model has `m` samples; an unknown pair is valued as the fictitious
//!   `R_max / (1 - gamma)` state ([`crate::planning::Optimism::rmax`]).
//! - **`model-bonus`** (the default): every pair is backed up on the mixture model, and an
//!   unfinished pair earns a per-step bonus `b_sa` ([`crate::planning::Optimism::bonus`]):
//!
//! ```text
//! b_sa = 0                                   if n_sa >= m            (Rmax would know it)
//!      = 0                                   if s is not identified and n_s >= N_id
//!      = B max(floor, 1 - ident_s)           if s is not identified  (Eq. B1)
//!      = B                                   if N_{k* a} < m         (Eq. B2)
//!      = B probe                             if n_sa < N_probe       (Eq. B3)
//!      = 0                                   otherwise
//! ```
//!
//! with `B = bonus * R_max`, `ident_s = min(conf_s, 1 - novelty_s)`, and a state identified
//! when a new type is improbable (`novelty_s <= novelty_threshold`) and either its confidence
//! passes `tau` or its mixture law's predictive spread is at most `spread_threshold`
//! ([`TypeEvidence`]). The first line bounds each pair's bonus visits by `m`, the visits Rmax
//! itself spends on it; the second bounds each state's identification visits by `N_id`
//! (`identification_budget`), so a state the test cannot settle does not keep calling the
//! agent back.
//!
//! Eq. B3 is the **coherence probe**: an identified state whose type already knows action
//! `a` still earns a small bonus until it has tried `a` itself `N_probe` times
//! (`probe_visits`). A type is fitted from the pooled samples of its members, and the route
//! to the goal samples a few actions in a few members over and over; a terrain whose members
//! were identified on other actions than the ones it differs in then hides in a close type
//! for good, since nothing sends the agent back to test it. The probe gives every member a
//! few samples of every action, so that the clustering can see the disagreement. It is small
//! (`probe` of `B`), so Eq. B1 and B2 come first, and it pays for at most `S A N_probe`
//! steps.
//!
//! In `model-bonus` an identified state stays identified while its most likely type stays the
//! same and a new type stays less likely than not (`novelty_s <= 1/2`): the types drift a
//! little with every sample elsewhere, and without this hysteresis a state whose novelty sits
//! at the threshold flickers in and out of identification, and every flicker sends the agent
//! back to it. Known-ness in Rmax only grows; this keeps SC-Rmax's from jittering.

use crate::planning::Optimism;
use serde::{Deserialize, Serialize};
use std::str::FromStr;

/// How unfinished pairs are valued in planning.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum ExplorationMode {
    /// The paper's SC-Rmax: unknown pairs lead to the fictitious `R_max` state.
    RmaxState,
    /// Every pair on the mixture model, with a per-pair bonus (module docs).
    #[default]
    ModelBonus,
}

impl ExplorationMode {
    /// The stable name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            ExplorationMode::RmaxState => "rmax-state",
            ExplorationMode::ModelBonus => "model-bonus",
        }
    }
}

impl FromStr for ExplorationMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "rmax-state" => Ok(ExplorationMode::RmaxState),
            "model-bonus" => Ok(ExplorationMode::ModelBonus),
            other => Err(format!(
                "unknown exploration '{other}' (expected rmax-state or model-bonus)"
            )),
        }
    }
}

impl std::fmt::Display for ExplorationMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What a learner knows about one state's type.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TypeEvidence {
    /// `conf_s`: how sure the learner is which of its types the state has.
    pub confidence: f64,
    /// The posterior probability, at even prior odds, that the state's counts come from a
    /// type the learner does not have (the Dirichlet-multinomial marginal of a fresh type
    /// against the learner's types).
    pub novelty: f64,
    /// `max_a sum_k w_sk |T_k(a) - P(. | s, a)|_1`: how much the types the state might have
    /// disagree about its outcomes (0 when they agree, as duplicate types do).
    pub spread: f64,
}

/// The exploration rule and its thresholds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Exploration {
    /// Which backup.
    pub mode: ExplorationMode,
    /// `B` in units of `R_max`: a fully unexplored pair earns `R_max` a step, the optimism
    /// of Rmax spread over the model instead of a fictitious state.
    pub bonus: f64,
    /// The floor of Eq. B1's factor: an unidentified state is never nearly free to skip.
    pub floor: f64,
    /// A new type is improbable below this posterior.
    pub novelty_threshold: f64,
    /// Predictive spread at or below which the state's type no longer matters (`delta`).
    pub spread_threshold: f64,
    /// Eq. B1 pays only while the state has fewer samples than this, `N_id`: the bound on
    /// each state's identification visits.
    pub identification_budget: f64,
    /// Eq. B3's bonus in units of `B`: the coherence probe (0, the default, turns it off).
    pub probe: f64,
    /// Eq. B3 pays while the pair has fewer own samples than this, `N_probe`.
    pub probe_visits: f64,
}

impl Exploration {
    /// `mode` with the defaults: `B = R_max`, floor 0.2, novelty threshold 0.1 (the
    /// complement of SC-Rmax's `tau = 0.9`), `delta = 0.1` (half of fig3's model precision,
    /// so duplicate types that agree within it cannot hold a state unidentified), and an
    /// identification budget of 8 samples a state (issue 12: about 5 samples identify a
    /// state among the grid's laws; `docs/exploration.md` gives the sweep), and no
    /// coherence probe (Eq. B3; [`Self::probing`] turns it on).
    pub fn new(mode: ExplorationMode) -> Self {
        Exploration {
            mode,
            bonus: 1.0,
            floor: 0.2,
            novelty_threshold: 0.1,
            spread_threshold: 0.1,
            identification_budget: 8.0,
            probe: 0.0,
            probe_visits: PROBE_VISITS,
        }
    }

    /// The same rule with the coherence probe of Eq. B3 at its default, `0.1 B` until a
    /// pair's own `N_probe = 10` visits. 10 is the fewest visits at which the empirical law
    /// of a pair over the grid's `H = 5` outcomes is expected to lie within the known-ness
    /// accuracy `epsilon = 0.5` of the truth in L1, for the least favourable (uniform) law:
    /// `E |p_hat - p|_1 ~ sqrt(2 (H - 1) / (pi N)) = 0.50` at `N = 10`; `m = 46` makes the
    /// same hold with probability 0.9. A probe of 0.1 B ranks below every Eq. B1 and B2
    /// bonus (at least `floor B = 0.2 B`).
    pub fn probing(self) -> Self {
        Exploration {
            probe: PROBE,
            ..self
        }
    }

    /// The same rule without the coherence probe.
    pub fn without_probe(self) -> Self {
        Exploration { probe: 0.0, ..self }
    }

    /// Checks the thresholds.
    pub fn validate(&self) -> Result<(), String> {
        let ok = self.bonus.is_finite()
            && self.bonus >= 0.0
            && (0.0..=1.0).contains(&self.floor)
            && (0.0..=1.0).contains(&self.novelty_threshold)
            && self.spread_threshold.is_finite()
            && self.spread_threshold >= 0.0
            && self.identification_budget >= 0.0
            && (0.0..=1.0).contains(&self.probe)
            && self.probe_visits >= 0.0;
        if ok {
            Ok(())
        } else {
            Err(format!(
                "exploration needs a finite bonus >= 0, floor and novelty threshold in [0, 1] and spread threshold >= 0, a probe in [0, 1] and probe visits >= 0 (got {self:?})"
            ))
        }
    }

    /// Whether the state's type is identified: `conf_s >= tau` in `rmax-state`; in
    /// `model-bonus` also no new type, and `conf_s >= tau` or `spread_s <= delta`.
    pub fn identified(&self, e: &TypeEvidence, tau: f64) -> bool {
        match self.mode {
            ExplorationMode::RmaxState => e.confidence >= tau,
            ExplorationMode::ModelBonus => {
                e.novelty <= self.novelty_threshold
                    && (e.confidence >= tau || e.spread <= self.spread_threshold)
            }
        }
    }

    /// The optimism to plan with: `known` in `rmax-state`, `bonus` in `model-bonus`.
    pub fn optimism<'a>(&self, known: &'a [f64], bonus: &'a [f64]) -> Optimism<'a> {
        match self.mode {
            ExplorationMode::RmaxState => Optimism::rmax(known),
            ExplorationMode::ModelBonus => Optimism::bonus(bonus),
        }
    }

    /// The rule of one learner: these thresholds with its `tau`, `m` and `R_max`.
    pub fn rule(&self, tau: f64, m: f64, r_max: f64) -> ExplorationRule {
        ExplorationRule {
            exploration: *self,
            tau,
            m,
            bonus: self.bonus * r_max,
        }
    }
}

/// Eq. B3's default bonus, in units of `B`.
const PROBE: f64 = 0.1;
/// Eq. B3's default `N_probe`.
const PROBE_VISITS: f64 = 10.0;

/// A state's identification, held between updates for the hysteresis of the module docs.
pub const NOT_IDENTIFIED: u32 = u32::MAX;

/// Above this novelty an identified state loses its identification (hysteresis).
const RELEASE_NOVELTY: f64 = 0.5;

/// [`Exploration`] resolved for one learner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExplorationRule {
    exploration: Exploration,
    tau: f64,
    m: f64,
    /// `B = bonus * R_max`.
    bonus: f64,
}

impl ExplorationRule {
    /// Whether this rule has the coherence probe (Eq. B3). The probe opens only once no
    /// visited state earns an Eq. B1 or B2 bonus: identification and the type-action models
    /// come first, the test of whether each type is one type after them.
    pub fn probes(&self) -> bool {
        self.exploration.mode == ExplorationMode::ModelBonus && self.exploration.probe > 0.0
    }

    /// Whether the state's type is identified ([`Exploration::identified`]).
    pub fn identified(&self, e: &TypeEvidence) -> bool {
        self.exploration.identified(e, self.tau)
    }

    /// Updates `held` (the type `s` was identified as, or [`NOT_IDENTIFIED`]) from the state's
    /// evidence and most likely type `k_map`, with the hysteresis of the module docs; returns
    /// whether the state is identified now.
    pub fn identify(&self, e: &TypeEvidence, k_map: u32, held: &mut u32) -> bool {
        let hold = self.exploration.mode == ExplorationMode::ModelBonus
            && *held == k_map
            && e.novelty <= RELEASE_NOVELTY;
        let now = hold || self.identified(e);
        *held = if now { k_map } else { NOT_IDENTIFIED };
        now
    }

    /// The known-ness `c_sa = [identified] [N_{k* a} >= m]` (in `model-bonus` also
    /// `[n_sa >= m]`, the pairs Rmax would know) and the bonus `b_sa` (module docs; 0 in
    /// `rmax-state`) of one pair, from its state's evidence, `identified` (from
    /// [`Self::identify`]), the state's samples `n_s`, the pair's own visits `n_sa` and its
    /// type's `N_{k* a}`; Eq. B3 only when `probing` (see [`Self::probes`]).
    pub fn pair(
        &self,
        e: &TypeEvidence,
        identified: bool,
        (state_samples, own_visits): (f64, f64),
        type_visits: f64,
        probing: bool,
    ) -> (f64, f64) {
        let rmax_state = self.exploration.mode == ExplorationMode::RmaxState;
        let type_known = type_visits >= self.m;
        let own_known = !rmax_state && own_visits >= self.m;
        let known = if (identified && type_known) || own_known {
            1.0
        } else {
            0.0
        };
        let over_budget = !identified && state_samples >= self.exploration.identification_budget;
        let bonus = if rmax_state || own_known || over_budget {
            0.0
        } else if !identified {
            let factor = 1.0 - e.confidence.min(1.0 - e.novelty);
            self.bonus * self.exploration.floor.max(factor)
        } else if !type_known {
            self.bonus
        } else if probing && own_visits < self.exploration.probe_visits {
            self.bonus * self.exploration.probe
        } else {
            0.0
        };
        (known, bonus)
    }
}

impl Default for Exploration {
    /// [`Exploration::new`] of the default mode, `model-bonus`.
    fn default() -> Self {
        Exploration::new(ExplorationMode::default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn evidence(confidence: f64, novelty: f64, spread: f64) -> TypeEvidence {
        TypeEvidence {
            confidence,
            novelty,
            spread,
        }
    }

    #[test]
    fn identified_needs_no_new_type_and_confidence_or_agreement() {
        let bonus = Exploration::new(ExplorationMode::ModelBonus);
        assert!(bonus.identified(&evidence(0.95, 0.05, 0.5), 0.9));
        // Duplicate types: low confidence, but they agree.
        assert!(bonus.identified(&evidence(0.3, 0.05, 0.05), 0.9));
        // Confident, but the data fit a fresh type better.
        assert!(!bonus.identified(&evidence(0.99, 0.3, 0.0), 0.9));
        assert!(!bonus.identified(&evidence(0.5, 0.05, 0.3), 0.9));
        // The paper's rule looks at the confidence only.
        let paper = Exploration::new(ExplorationMode::RmaxState);
        assert!(paper.identified(&evidence(0.95, 0.9, 0.5), 0.9));
        assert!(!paper.identified(&evidence(0.3, 0.0, 0.0), 0.9));
    }

    #[test]
    fn the_bonus_follows_eq_b_and_stops_where_rmax_would_know_the_pair() {
        let rule = Exploration::new(ExplorationMode::ModelBonus).rule(0.9, 10.0, 2.0);
        // Unidentified (conf 0.4): B max(0.2, 0.6) = 1.2 on every pair under m own visits.
        let e = evidence(0.4, 0.05, 0.5);
        assert_eq!(rule.pair(&e, false, (0.0, 0.0), 50.0, false), (0.0, 1.2));
        assert_eq!(rule.pair(&e, false, (7.0, 7.0), 50.0, false), (0.0, 1.2));
        assert_eq!(rule.pair(&e, false, (10.0, 10.0), 50.0, false), (1.0, 0.0));
        // Past the identification budget (8 samples of the state) Eq. B1 stops paying.
        assert_eq!(rule.pair(&e, false, (8.0, 2.0), 50.0, false), (0.0, 0.0));
        // Nearly identified: the floor, 0.2 B.
        let (_, b) = rule.pair(&evidence(0.89, 0.0, 0.5), false, (0.0, 0.0), 50.0, false);
        assert!((b - 0.4).abs() < 1e-12, "{b}");
        // Identified: B where the type-action model is unfinished, 0 where it is known.
        let e = evidence(0.95, 0.0, 0.0);
        assert_eq!(rule.pair(&e, true, (0.0, 0.0), 50.0, false), (1.0, 0.0));
        assert_eq!(rule.pair(&e, true, (0.0, 0.0), 9.0, false), (0.0, 2.0));
        // The default rule has no probe, even in the probing phase.
        assert!(!rule.probes());
        assert_eq!(rule.pair(&e, true, (0.0, 0.0), 50.0, true), (1.0, 0.0));
        // With the coherence probe (Eq. B3), in the probing phase: 0.1 B on a known
        // type-action model, until the pair's own N_probe = 10 visits.
        let probing = Exploration::new(ExplorationMode::ModelBonus)
            .probing()
            .rule(0.9, 46.0, 2.0);
        assert!(probing.probes());
        let (known, b) = probing.pair(&e, true, (20.0, 9.0), 50.0, true);
        assert!(known == 1.0 && (b - 0.2).abs() < 1e-12, "{b}");
        assert_eq!(probing.pair(&e, true, (20.0, 10.0), 50.0, true), (1.0, 0.0));
        // Outside the probing phase it does not pay, and it never replaces Eq. B2.
        assert_eq!(probing.pair(&e, true, (20.0, 9.0), 50.0, false), (1.0, 0.0));
        assert_eq!(probing.pair(&e, true, (0.0, 0.0), 9.0, true), (0.0, 2.0));
        // The paper's backup never probes.
        let paper = Exploration::new(ExplorationMode::RmaxState).probing();
        assert!(!paper.rule(0.9, 46.0, 2.0).probes());
        // The paper's backup has no bonus at all, and its own counts do not make a pair known.
        let paper = Exploration::new(ExplorationMode::RmaxState).rule(0.9, 10.0, 2.0);
        assert_eq!(paper.pair(&e, false, (50.0, 50.0), 0.0, false), (0.0, 0.0));
        let (known, bonus) = ([0.0; 3], [0.0; 3]);
        let paper_mode = Exploration::new(ExplorationMode::RmaxState);
        assert_eq!(paper_mode.optimism(&known, &bonus).bonus, None);
        let model_mode = Exploration::new(ExplorationMode::ModelBonus);
        assert_eq!(model_mode.optimism(&known, &bonus).known, None);
    }

    #[test]
    fn an_identified_state_holds_its_type_until_a_new_one_is_likely() {
        let rule = Exploration::new(ExplorationMode::ModelBonus).rule(0.9, 10.0, 1.0);
        let mut held = NOT_IDENTIFIED;
        assert!(rule.identify(&evidence(0.95, 0.05, 0.5), 2, &mut held));
        assert_eq!(held, 2);
        // Drifts past the thresholds: held.
        assert!(rule.identify(&evidence(0.8, 0.3, 0.5), 2, &mut held));
        // Its most likely type changed: judged afresh, and not identified.
        assert!(!rule.identify(&evidence(0.8, 0.3, 0.5), 1, &mut held));
        assert_eq!(held, NOT_IDENTIFIED);
        assert!(rule.identify(&evidence(0.95, 0.05, 0.5), 1, &mut held));
        // A new type became more likely than not: released.
        assert!(!rule.identify(&evidence(0.95, 0.6, 0.5), 1, &mut held));
        // The paper's rule has no memory.
        let paper = Exploration::new(ExplorationMode::RmaxState).rule(0.9, 10.0, 1.0);
        let mut held = NOT_IDENTIFIED;
        assert!(paper.identify(&evidence(0.95, 0.0, 0.0), 0, &mut held));
        assert!(!paper.identify(&evidence(0.85, 0.0, 0.0), 0, &mut held));
    }

    #[test]
    fn modes_parse_and_print() {
        for mode in [ExplorationMode::RmaxState, ExplorationMode::ModelBonus] {
            assert_eq!(mode.to_string().parse::<ExplorationMode>(), Ok(mode));
        }
        assert!("greedy".parse::<ExplorationMode>().is_err());
        assert!(Exploration {
            floor: 1.5,
            ..Exploration::default()
        }
        .validate()
        .is_err());
        assert!(Exploration {
            probe: -0.1,
            ..Exploration::default()
        }
        .validate()
        .is_err());
    }
}
