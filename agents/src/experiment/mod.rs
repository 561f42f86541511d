//! Measuring learners: the online loop of the paper's Fig. 3 ([`run_grid`]), the same
//! learner on the generative model ([`run_generative`], its inference floor), model error and
//! clustering agreement, and the summary statistics every benchmark reports.

mod censored;
mod generative;
mod metrics;
#[cfg(feature = "plots")]
mod plot;
mod run;
mod summary;

pub use censored::{censored_measure, paired_ratio};
pub use generative::{
    run_generative, Allocation, GenerativeTrace, AMBIGUOUS_BUDGET, CONFIRM_EVALUATIONS, WARM_ROUNDS,
};
pub use metrics::{adjusted_rand_index, mean_l1_error, next_state_l1};
#[cfg(feature = "plots")]
pub use plot::{draw_legend, labelled_line};
pub use run::{run_grid, settle, RunConfig, RunTrace, TypeStability};
pub use summary::{
    bootstrap_ci, mean, median, percentile, percentile_index, resampled_mean, BOOTSTRAP_RESAMPLES,
};
