//! fig3's runs: one job per (learner, seed), spread over `--threads` threads with a progress
//! bar.

use super::Args;
use agents::envs::GridConfig;
use agents::experiment::{run_grid, RunConfig, RunTrace};
use agents::learners::{LearnerKind, LearnerParams};
use indicatif::{ProgressBar, ProgressStyle};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// One run: a learner on a grid.
pub struct Job {
    /// Which learner.
    pub kind: LearnerKind,
    /// Which grid (its seed fixes the layout and the noise).
    pub grid: GridConfig,
    /// How long and how to measure.
    pub run: RunConfig,
}

/// The run configuration of `args` for learner parameters `params`.
pub fn run_config(args: &Args, params: LearnerParams) -> RunConfig {
    RunConfig {
        steps: args.steps,
        eval_every: args.eval_every,
        epsilon_model: args.epsilon_model,
        epsilon_policy: args.epsilon_policy,
        params,
    }
}

/// Runs every job on `--threads` threads with a progress bar; traces come back in job order.
pub fn run_jobs(
    jobs: &[Job],
    args: &Args,
    message: &str,
) -> Result<Vec<RunTrace>, Box<dyn std::error::Error>> {
    let steps: usize = jobs.iter().map(|j| j.run.steps).sum();
    run_parallel(jobs.len(), steps, args, message, |i, progress| {
        let job = &jobs[i];
        run_grid(job.kind, job.grid, &job.run, progress)
            .map_err(|e| format!("{} seed {}: {e}", job.kind.name(), job.grid.seed))
    })
}

/// Runs `job(i, progress)` for `i < n` on `--threads` threads with a progress bar over
/// `steps` steps in all; results come back in order, or the first failure.
pub fn run_parallel<T: Send>(
    n: usize,
    steps: usize,
    args: &Args,
    message: &str,
    job: impl Fn(usize, &(dyn Fn(u64) + Sync)) -> Result<T, String> + Sync,
) -> Result<Vec<T>, Box<dyn std::error::Error>> {
    let bar = ProgressBar::new(steps as u64);
    bar.set_style(ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {percent}% {msg} eta {eta}",
    )?);
    bar.set_message(message.to_string());
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<T>>> = Mutex::new((0..n).map(|_| None).collect());
    let failure: Mutex<Option<String>> = Mutex::new(None);
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= n {
                    break;
                }
                match job(i, &|k| bar.inc(k)) {
                    Ok(out) => results.lock().expect("results lock")[i] = Some(out),
                    Err(e) => *failure.lock().expect("failure lock") = Some(e),
                }
            });
        }
    });
    bar.finish();
    if let Some(e) = failure.into_inner()? {
        return Err(e.into());
    }
    let results = results.into_inner().map_err(|_| "a job panicked")?;
    Ok(results.into_iter().flatten().collect())
}
