//! The suite's report: what the learner's final checkpoint, the reference, the
//! acknowledgements and the robot's journal say, and whether every must-be-zero figure is 0.

use super::cluster::{Cluster, Nodes, ROBOT, SENDERS};
use super::tap::{lock, read_journal, Observed};
use keyexprs::Source;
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
    /// Transitions (sim and real) of the batches a durable ack promised (those it was the
    /// first to cover, read from the tally by identity) missing from the sender's
    /// transitions in the final counts (must be 0).
    pub acked_lost: u64,
    /// Transitions in the final counts beyond the tally of distinct batches on the wire,
    /// per cell or per sender, whichever is more (must be 0).
    pub counted_twice: u64,
    /// Real transitions the robot journaled but missing from the final counts (must be 0).
    pub real_lost: u64,
    /// New robot transitions made while an e-stop was latched (must be 0).
    pub estop_violations: u64,
    /// Learner panics or unclean exits (must be 0).
    pub learner_panics: u64,
    /// Faults that did not recover within the bound (must be 0).
    pub unrecovered: u32,
    /// Recovery by fault kind ([`crate::faults::Fault::name`]).
    pub recovery: BTreeMap<String, Recovery>,
    /// Transitions durably acknowledged over the run.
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
    /// workers that were never acknowledged, and sim batches that only an `--ephemeral`
    /// learner acknowledged (allowed to be lost: neither was promised).
    pub unacked_lost: u64,
    /// Acknowledgements that were not durable (from the `--ephemeral` learner of the
    /// learner_without_checkpoint fault): they promise nothing and count toward nothing.
    pub acks_not_durable: u64,
    /// Records in the robot's journal files that the suite's reader could not read (a
    /// damaged record, a foreign segment).
    pub journal_unreadable: u64,
    /// Hostile payloads sent.
    pub hostile_sent: u64,
    /// Exact replays of earlier batches sent.
    pub replays_sent: u64,
    /// Transitions of the hostile senders in the final counts (must be 0).
    pub hostile_folded: u64,
    /// Rejections in the final checkpoint (counters since its last write survive only if
    /// checkpointed).
    pub rejected_in_checkpoint: u64,
    /// Why the learner's final checkpoint could not be read (then nothing is checked, and
    /// the suite fails).
    pub final_checkpoint_error: Option<String>,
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
        let panicked = |label: &str| {
            (1..=cluster.runs(label))
                .filter(|n| {
                    std::fs::read_to_string(cluster.dir.join(format!("{label}-{n}.log")))
                        .is_ok_and(|l| l.contains("panicked"))
                })
                .count() as u64
        };
        self.learner_panics =
            panicked("learner") + panicked("learner-ephemeral") + u64::from(!learner_clean);
        self.bridge_runs = cluster.runs(ROBOT);
        self.real_from_journal = lock(obs).real_from_journal;
        let spec = *super::cluster::env().spec()?.ram.spec();
        let fin = match Checkpoint::load_durable(&cluster.checkpoint(), spec) {
            Ok(Some(c)) => c,
            Ok(None) => {
                self.cannot_check("the learner left no checkpoint".into());
                return Ok(());
            }
            Err(e) => {
                self.cannot_check(format!("{e:#}"));
                return Ok(());
            }
        };
        let final_per_worker = compare_with_acks(self, &fin, &lock(obs));
        compare_with_tally(self, &fin, &final_per_worker, obs);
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
            && self.estop_violations == 0
            && self.unrecovered == 0;
        Ok(())
    }
}

impl FaultReport {
    /// Without a readable final checkpoint nothing can be checked: FAIL, saying why.
    fn cannot_check(&mut self, why: String) {
        tracing::error!("the final checkpoint cannot be read: {why}");
        self.final_checkpoint_error = Some(why);
        self.pass = false;
    }
}

/// Unacknowledged transitions in the summary the bridge printed at its exit (its last line).
fn unacked_at_exit(bridge: &keyexprs::runtime::ChildProc) -> Option<u64> {
    let last = bridge.stdout_lines().pop()?;
    let summary: serde_json::Value = serde_json::from_str(&last).ok()?;
    summary["journal"]["unacked_transitions"].as_u64()
}

/// Compares the final checkpoint with every durable acknowledgement seen; returns the
/// final transitions per sender (from the learner's own ledger: the count tables do not
/// say whose a transition was).
fn compare_with_acks(
    report: &mut FaultReport,
    fin: &Checkpoint,
    obs: &Observed,
) -> HashMap<String, u64> {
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
    let acked_per_worker: HashMap<&str, u64> = obs
        .promised_senders()
        .into_iter()
        .map(|w| (w, obs.acked_of(w)))
        .collect();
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

/// The final counts against the tally: the excess per cell of both count tables and per
/// sender (each transition adds one to one cell and one sender), and what the tap saw that
/// the learner never folded.
fn compare_with_tally(
    report: &mut FaultReport,
    fin: &Checkpoint,
    final_per_worker: &HashMap<String, u64>,
    obs: &Mutex<Observed>,
) {
    let o = lock(obs);
    let spec = *fin.ingest.sim.spec();
    let mut cells = 0.0;
    for (source, table) in [
        (Source::Sim, &fin.ingest.sim),
        (Source::Real, &fin.ingest.real),
    ] {
        for s in 0..spec.n_states {
            for a in 0..spec.n_actions {
                for (out, &n) in table.row(s, a).iter().enumerate() {
                    let cell = (source, s as u32, a as u16, out as u16);
                    cells += (n - o.tally.cell(&cell) as f64).max(0.0);
                }
            }
        }
    }
    let senders: u64 = final_per_worker
        .iter()
        .map(|(w, &n)| n.saturating_sub(o.tally.of(w)))
        .sum();
    report.counted_twice = (cells.round() as u64).max(senders);
    report.unacked_lost = o.tally.total().saturating_sub(report.final_transitions);
    report.acks_not_durable = o.acks_not_durable;
    report.estop_violations = o.estop_violations;
    report.journal_unreadable = o.journal_unreadable;
}

/// Prints the report (`dir`: where the nodes' logs are).
pub(super) fn print_report(r: &FaultReport, dir: &Path) {
    println!(
        "fault suite: {:.0} s of faults, seed {} (logs: {})",
        r.duration_s,
        r.seed,
        dir.display()
    );
    if let Some(why) = &r.final_checkpoint_error {
        println!("  the final checkpoint cannot be read: {why}");
    }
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
    println!("  moves while e-stop latched {}", r.estop_violations);
    println!("  unrecovered faults         {}", r.unrecovered);
    for (kind, rec) in &r.recovery {
        println!(
            "  {kind:<15} x{:<3} recovered {:<3} mean {:.2} s  max {:.2} s",
            rec.count, rec.recovered, rec.mean_s, rec.max_s
        );
    }
    println!(
        "  acked {}  final {}  never promised, lost (killed workers, ephemeral acks) {}  hostile {}  replays {}  rejected (checkpointed) {}",
        r.acked_transitions, r.final_transitions, r.unacked_lost, r.hostile_sent, r.replays_sent, r.rejected_in_checkpoint
    );
    println!("  {}", if r.pass { "PASS" } else { "FAIL" });
}
