//! The relocation action model and what is counted on it.
//!
//! `P(s' | s, a) = sum over o with eta(s, o) = s' of sum_k beta_sk T_k(a)[o]` (Leffler et al.
//! 2007): [`Ram`] holds `eta` and `zeta`, [`CountTable`] the sufficient statistics
//! `n[s][a][o]` with the displacement [`Moments`] of every state-action, [`Transition`] one observed `(s, a, o, r)` with the body's continuous [`Displacement`]
//! where the environment measures one, [`Sites`] which states share a latent type, [`Task`] and [`EnvSpec`] the
//! rewards and the spec whose fingerprint is the environment hash on the wire, and
//! [`SimToReal`] the rule that merges simulated and real counts.

mod counts;
mod displacement;
mod error;
mod moments;
mod ram;
mod sim_to_real;
mod sites;
mod task;
mod transition;

pub use counts::{check_weight, CountTable};
pub use displacement::Displacement;
pub use error::RamError;
pub use moments::{MomentTable, Moments, RELOCATION_DIM};
pub use ram::{ActionId, OutcomeId, Ram, RamSpec, StateId};
pub use sim_to_real::SimToReal;
pub use sites::Sites;
pub use task::{EnvSpec, Task};
pub use transition::Transition;
