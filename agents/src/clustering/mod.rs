//! State clustering: which states share a terrain type.
//!
//! [`CrpClustering`] is a Chinese-restaurant-process mixture of Dirichlet-multinomial types
//! fitted by greedy MAP moves (the number of types is learned); [`farthest_first`] picks
//! initial cluster centres from the counts for EM restarts and split proposals;
//! [`NormalWishart`] is the conjugate prior of a continuous relocation law ([`GaussianLaw`]).

mod crp;
mod dirichlet_multinomial;
mod farthest_first;
mod normal_wishart;
mod pool;
mod split_merge;

pub use crp::{CrpClustering, CrpConfig, UNASSIGNED};
pub use dirichlet_multinomial::{ln_gamma, ln_marginal};
pub use farthest_first::{
    farthest_first, farthest_first_by, law_distance, mean_gap, relocation_distance,
    seeded_centres_by, smoothed_law, state_total,
};
pub use normal_wishart::{GaussianLaw, NormalWishart};
pub use pool::StateCounts;
