//! The suite's report: what the learner's final checkpoint, the reference, the
//! acknowledgements and the robot's journal say, and whether every must-be-zero figure is 0.

use super::cluster::{Cluster, Nodes, ROBOT, SENDERS};
use super::tap::{lock, obs_now, read_journal, ObsNow, Observed};
use anyhow::Context;
use learner::{Checkpoint, IngestConfig, Ingestor};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::Mutex;

/// Recovery times of one kind of fault.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Recovery {
    /// Faults injected.
    pub count: u32,
    /// Faults that recovered within the bound.
    pub recovered: u32,
    /// Mean time to recover (s).
    pub mean_s: f64,
    /// Longest time to recover (s).
    pub max_s: f64,
}

impl Recovery {
    /// Counts one fault, recovered after `t` seconds (`None`: not within the bound).
    pub(super) fn add(&mut self, t: Option<f64>) {
        self.count += 1;
        if let Some(t) = t {
            self.mean_s = (self.mean_s * self.recovered as f64 + t) / (self.recovered + 1) as f64;
            self.recovered += 1;
            self.max_s = self.max_s.max(t);
        }
    }
}

/// The fault suite's report.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FaultReport {
    /// Seconds of fault injection.
    pub duration_s: f64,
    /// The schedule's seed.
    pub seed: u64,
    /// Transitions (sim and real) acknowledged but missing from the final counts (must be 0).
    pub acked_lost: u64,
    /// Transitions in the final counts beyond the reference (must be 0).
    pub counted_twice: u64,
    /// Real transitions the robot journaled but missing from the final counts (must be 0).
    pub real_lost: u64,
    /// Learner panics or unclean exits (must be 0).
    pub learner_panics: u64,
    /// Faults that did not recover within the bound (must be 0).
    pub unrecovered: u32,
    /// Recovery by fault kind ([`crate::faults::Fault::name`]).
    pub recovery: BTreeMap<String, Recovery>,
    /// Transitions acknowledged over the run.
    pub acked_transitions: u64,
    /// Transitions in the learner's final counts.
    pub final_transitions: u64,
    /// Real transitions the robot journaled (seen on the wire, or left in its journal).
    pub real_journaled: u64,
    /// The robot's transitions in the final counts.
    pub real_final: u64,
    /// Real transitions in the journal's files after the drain: acknowledged records stay
    /// on disk until their segment is closed (a restart would resend them, the learner
    /// drops them as duplicates), unacknowledged ones until acknowledged.
    pub real_on_disk: u64,
    /// Real transitions the last bridge still had unacknowledged when it exited (from its
    /// summary; none if it printed none).
    pub real_unacked_at_exit: Option<u64>,
    /// Robot bridge processes run (restarts + 1).
    pub bridge_runs: u32,
    /// Real transitions the learner first got from a restarted bridge's journal: made by a
    /// process killed before they got out (kill_bridge_cut).
    pub real_from_journal: u64,
    /// Transitions the tap saw that the learner never folded: batches of killed sim
    /// workers that were never acknowledged (allowed to be lost).
    pub unacked_lost: u64,
    /// Hostile payloads sent.
    pub hostile_sent: u64,
    /// Exact replays of earlier batches sent.
    pub replays_sent: u64,
    /// Transitions of the hostile senders in the final counts (must be 0).
    pub hostile_folded: u64,
    /// Rejections in the final checkpoint (counters since its last write survive only if
    /// checkpointed).
    pub rejected_in_checkpoint: u64,
    /// Whether every must-be-zero figure is zero.
    pub pass: bool,
}

impl FaultReport {
    /// Fills in everything from the drained cluster: the learner's final checkpoint against
    /// the acknowledgements and the reference, the robot's journal, the learner's logs
    /// (`learner_clean`: whether its last process exited cleanly), and the verdict.
    pub(super) fn finish(
        &mut self,
        cluster: &Cluster,
        nodes: &Nodes,
        obs: &Mutex<Observed>,
        learner_clean: bool,
    ) -> anyhow::Result<()> {
        self.learner_panics = (1..=cluster.runs("learner"))
            .filter(|n| {
                std::fs::read_to_string(cluster.dir.join(format!("learner-{n}.log")))
                    .is_ok_and(|l| l.contains("panicked"))
            })
            .count() as u64
            + u64::from(!learner_clean);
        self.bridge_runs = cluster.runs(ROBOT);
        self.real_from_journal = lock(obs).real_from_journal;
        let spec = *super::cluster::env().spec()?.ram.spec();
        let fin = Checkpoint::load_durable(&cluster.checkpoint(), spec)?
            .context("the learner left no checkpoint")?;
        let final_per_worker = tally(self, &fin, &obs_now(obs));
        compare_with_reference(self, &fin, obs);
        self.real_on_disk = read_journal(obs, &cluster.journal())?;
        let journaled: u64 = lock(obs).journaled.values().sum();
        self.real_journaled = journaled;
        self.real_unacked_at_exit = nodes.senders.get(ROBOT).and_then(unacked_at_exit);
        self.real_final = final_per_worker.get(ROBOT).copied().unwrap_or(0);
        self.real_lost = journaled.saturating_sub(self.real_final);
        self.unrecovered = self.recovery.values().map(|r| r.count - r.recovered).sum();
        self.pass = self.acked_lost == 0
            && self.counted_twice == 0
            && self.real_lost == 0
            && self.learner_panics == 0
            && self.hostile_folded == 0
            && self.unrecovered == 0;
        Ok(())
    }
}

/// Unacknowledged transitions in the summary the bridge printed at its exit (its last line).
fn unacked_at_exit(bridge: &keyexprs::runtime::ChildProc) -> Option<u64> {
    let last = bridge.stdout_lines().pop()?;
    let summary: serde_json::Value = serde_json::from_str(&last).ok()?;
    summary["journal"]["unacked_transitions"].as_u64()
}

/// Compares the final checkpoint with every acknowledgement seen; returns the final
/// transitions per sender.
fn tally(report: &mut FaultReport, fin: &Checkpoint, now: &ObsNow) -> HashMap<String, u64> {
    let final_per_worker: HashMap<String, u64> = {
        let ing = Ingestor::resume(
            IngestConfig {
                fleet: fin.fleet.clone(),
                env_hash: fin.env_hash,
                spec: *fin.ingest.sim.spec(),
            },
            fin.ingest.clone(),
        );
        ing.map(|i| i.worker_transitions().into_iter().collect())
            .unwrap_or_default()
    };
    let mut acked_per_worker: HashMap<&str, u64> = HashMap::new();
    for ((w, _), t) in &now.acked {
        *acked_per_worker.entry(w).or_default() += t;
    }
    report.acked_transitions = acked_per_worker.values().sum();
    report.acked_lost = acked_per_worker
        .iter()
        .map(|(w, &a)| a.saturating_sub(final_per_worker.get(*w).copied().unwrap_or(0)))
        .sum();
    report.final_transitions = fin.ingest.sim_transitions + fin.ingest.real_transitions;
    report.hostile_folded = final_per_worker
        .iter()
        .filter(|(w, _)| !SENDERS.contains(&w.as_str()))
        .map(|(_, &t)| t)
        .sum();
    report.rejected_in_checkpoint = fin.ingest.rejected.total();
    final_per_worker
}

/// Cell-wise excess of the final counts over the reference, and what the tap saw that the
/// learner never folded.
fn compare_with_reference(report: &mut FaultReport, fin: &Checkpoint, obs: &Mutex<Observed>) {
    let o = lock(obs);
    let r = o.reference.state();
    let excess = |a: &agents::model::CountTable, b: &agents::model::CountTable| -> f64 {
        a.as_slice()
            .iter()
            .zip(b.as_slice())
            .map(|(x, y)| (x - y).max(0.0))
            .sum()
    };
    report.counted_twice =
        (excess(&fin.ingest.sim, &r.sim) + excess(&fin.ingest.real, &r.real)).round() as u64;
    report.unacked_lost = (r.sim_transitions + r.real_transitions)
        .saturating_sub(fin.ingest.sim_transitions + fin.ingest.real_transitions);
}

/// Prints the report (`dir`: where the nodes' logs are).
pub(super) fn print_report(r: &FaultReport, dir: &Path) {
    println!(
        "fault suite: {:.0} s of faults, seed {} (logs: {})",
        r.duration_s,
        r.seed,
        dir.display()
    );
    println!("  acknowledged data lost     {}", r.acked_lost);
    println!("  transitions counted twice  {}", r.counted_twice);
    println!(
        "  real transitions lost      {}  (journaled {}, in the final counts {}, {} bridge runs, {} delivered from a killed run's journal)",
        r.real_lost, r.real_journaled, r.real_final, r.bridge_runs, r.real_from_journal
    );
    println!(
        "  real: unacknowledged at the last bridge's exit {}, still in the journal's files {}",
        r.real_unacked_at_exit
            .map_or_else(|| "? (no summary)".to_owned(), |n| n.to_string()),
        r.real_on_disk
    );
    println!("  learner panics             {}", r.learner_panics);
    println!("  hostile transitions folded {}", r.hostile_folded);
    println!("  unrecovered faults         {}", r.unrecovered);
    for (kind, rec) in &r.recovery {
        println!(
            "  {kind:<15} x{:<3} recovered {:<3} mean {:.2} s  max {:.2} s",
            rec.count, rec.recovered, rec.mean_s, rec.max_s
        );
    }
    println!(
        "  acked {}  final {}  unacked lost with killed workers {}  hostile {}  replays {}  rejected (checkpointed) {}",
        r.acked_transitions, r.final_transitions, r.unacked_lost, r.hostile_sent, r.replays_sent, r.rejected_in_checkpoint
    );
    println!("  {}", if r.pass { "PASS" } else { "FAIL" });
}
