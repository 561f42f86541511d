//! A learner scored against the reference model: its model's mean L1 error, and its greedy
//! policy's value against the reference policy's.
//!
//! **The reference policy.** The optimal policy of the per-pair reference is not a fair mark:
//! planning on an estimate exploits its noise (the winner's curse), and on the default layout
//! the optimal policy of one half of the samples, judged on the other half, misses most of
//! the optimal advantage over chance (`snake-fig` prints the figure). The mark is instead
//! `pi°`, optimal on the reference pooled by the true types (every type averages dozens of
//! states' samples, so its noise is small), and `V° = V^{pi°}` solved on the per-pair
//! reference. A learner's policy gap is `V°(start) - V^pi(start)`, and it is judged against
//! `V°(start) - V^rand(start)`, the reference policy's advantage over the uniformly random
//! policy. A learner may beat `pi°` (a negative gap): the physics of a cell is not exactly its
//! type's.

use super::open_states;
use agents::experiment::{mean_l1_error, next_state_l1};
use agents::learners::Learner;
use agents::model::{ActionId, EnvSpec};
use agents::planning::{Backup, Optimism, ValueIteration};

/// The reference's measures of a learner (module docs).
pub struct ReferenceScore<'a> {
    reference: &'a [f64],
    spec: &'a EnvSpec,
    backup: Backup,
    vi: ValueIteration,
    open: Vec<usize>,
    reference_policy: Vec<ActionId>,
    reference_value: f64,
    per_pair_optimum: f64,
    random_value: f64,
}

impl<'a> ReferenceScore<'a> {
    /// Solves the reference `P(o | s, a)` (flat in `(s, a, o)`) once: `pi°` from the laws
    /// pooled by `true_types` (one per state), its value `V°`, the per-pair optimum and the
    /// random policy's value.
    pub fn new(
        reference: &'a [f64],
        spec: &'a EnvSpec,
        vi: ValueIteration,
        true_types: &[u32],
    ) -> Self {
        let mut score = ReferenceScore {
            reference,
            spec,
            backup: Backup::new(&spec.ram, &spec.task),
            vi,
            open: open_states(spec),
            reference_policy: Vec::new(),
            reference_value: 0.0,
            per_pair_optimum: 0.0,
            random_value: 0.0,
        };
        score.reference_policy = score.optimal_policy_on(&score.pooled(true_types));
        score.reference_value = score.value_of(&score.reference_policy);
        score.per_pair_optimum = score.value_of(&score.optimal_policy_on(reference));
        // The random policy: every action's row replaced by the mean row (rewards do not
        // depend on the action), then any one action evaluated.
        let rs = *spec.ram.spec();
        let (na, h) = (rs.n_actions, rs.n_outcomes);
        let mut mixed = reference.to_vec();
        for s in 0..rs.n_states {
            for o in 0..h {
                let m = (0..na).map(|a| reference[rs.sao(s, a, o)]).sum::<f64>() / na as f64;
                (0..na).for_each(|a| mixed[rs.sao(s, a, o)] = m);
            }
        }
        let random = score.backup.evaluate(&vi, &mixed, &vec![0; rs.n_states]);
        score.random_value = random[spec.task.start as usize];
        score
    }

    /// `V°(start)`: the reference policy's value on the reference.
    pub fn reference_value(&self) -> f64 {
        self.reference_value
    }

    /// `V*(start)` of the per-pair reference's own optimal policy, on the same samples (biased
    /// up by the winner's curse; reported, not used as the mark).
    pub fn per_pair_optimum(&self) -> f64 {
        self.per_pair_optimum
    }

    /// `V^rand(start)` of the uniformly random policy on the reference.
    pub fn random_value(&self) -> f64 {
        self.random_value
    }

    /// The reference policy `pi°`.
    pub fn reference_policy(&self) -> &[ActionId] {
        &self.reference_policy
    }

    /// `V^pi(start)` of a policy, solved on the reference.
    pub fn value_of(&self, policy: &[ActionId]) -> f64 {
        let v = self.backup.evaluate(&self.vi, self.reference, policy);
        v[self.spec.task.start as usize]
    }

    /// The optimal policy of `model` (flat in `(s, a, o)`).
    pub fn optimal_policy_on(&self, model: &[f64]) -> Vec<ActionId> {
        let n = self.spec.ram.spec().n_states;
        let (mut v, mut pi) = (vec![0.0; n], vec![0; n]);
        self.backup
            .solve(&self.vi, model, Optimism::NONE, &mut v, &mut pi);
        pi
    }

    /// The least model error a learner that pools by type can reach: the mean L1 error of
    /// the reference's own laws pooled by `types` against the reference. Mixed cells and walls
    /// make a cell's law differ from its type's.
    pub fn type_floor(&self, types: &[u32]) -> f64 {
        let rs = *self.spec.ram.spec();
        let (na, h) = (rs.n_actions, rs.n_outcomes);
        let pooled = self.pooled(types);
        let mut total = 0.0;
        for &s in &self.open {
            for a in 0..na {
                let i = rs.sao(s, a, 0);
                total += next_state_l1(
                    &self.spec.ram,
                    s,
                    &pooled[i..i + h],
                    &self.reference[i..i + h],
                );
            }
        }
        total / (self.open.len() * na).max(1) as f64
    }

    /// The reference's laws pooled by `types` over the non-terminal states (each weighing the
    /// same): `P_k(o | a) = mean_{s : type(s) = k} P_ref(o | s, a)`, given to every state of
    /// type `k`; terminal rows are kept.
    pub fn pooled(&self, types: &[u32]) -> Vec<f64> {
        let rs = *self.spec.ram.spec();
        let (na, h) = (rs.n_actions, rs.n_outcomes);
        let n_types = types.iter().max().map_or(1, |&k| k as usize + 1);
        let mut sum = vec![0.0; n_types * na * h];
        let mut members = vec![0.0; n_types];
        for &s in &self.open {
            let k = types[s] as usize;
            members[k] += 1.0;
            for a in 0..na {
                for o in 0..h {
                    sum[(k * na + a) * h + o] += self.reference[rs.sao(s, a, o)];
                }
            }
        }
        let mut out = self.reference.to_vec();
        for &s in &self.open {
            let k = types[s] as usize;
            for a in 0..na {
                for o in 0..h {
                    out[rs.sao(s, a, o)] = sum[(k * na + a) * h + o] / members[k];
                }
            }
        }
        out
    }

    /// Mean over the non-terminal pairs of `sum_s' |P_hat(s' | s, a) - P_ref(s' | s, a)|`.
    pub fn model_error(&self, learner: &dyn Learner) -> f64 {
        mean_l1_error(learner, &self.spec.ram, self.reference, &self.open)
    }

    /// `V°(start) - V^pi(start)` of the learner's greedy policy `pi`, on the reference.
    pub fn policy_gap(&self, learner: &dyn Learner) -> f64 {
        self.reference_value - self.value_of(learner.policy())
    }
}
