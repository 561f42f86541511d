//! The robot's part of the wire contract: the e-stop command, the pose fed by external
//! localisation, and the robot bridge's stats.
//!
//! ```text
//! snake/<fleet>/v1/cmd/estop/<op>     EStop (JSON): engage or release; the key names the operator
//! snake/<fleet>/v1/pose/<robot>       PoseMsg (JSON): the robot's pose from localisation
//! snake/<fleet>/v1/stats/robot/<id>   BridgeStats (JSON)
//! ```
//!
//! Both inputs are JSON so that a motion-capture relay or an operator's script in any
//! language can send them (`{"schema_version":2,"engage":true,"reason":"operator"}`).

use crate::stats::WorkerStats;
use serde::{Deserialize, Serialize};

/// Encoding string of [`EStop`] payloads.
pub const ESTOP_ENCODING: &str = "application/json;snake-rl/EStop/v1";
/// Encoding string of [`PoseMsg`] payloads.
pub const POSE_ENCODING: &str = "application/json;snake-rl/Pose/v1";

/// An e-stop command for every robot of the fleet.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EStop {
    /// The wire schema version ([`crate::SCHEMA_VERSION`]).
    pub schema_version: u16,
    /// `true` engages the e-stop (vent every chamber); `false` releases a remote e-stop.
    pub engage: bool,
    /// Why, for the log.
    #[serde(default)]
    pub reason: String,
    /// The robot it is for (`None`: every robot of the fleet). A robot ignores a
    /// well-formed e-stop for another robot.
    #[serde(default)]
    pub robot: Option<String>,
    /// Who sent it (the operator), for the log and the robot's latch. It must be the
    /// operator its key names (`cmd/estop/<operator>`): a release that claims another is
    /// refused.
    #[serde(default)]
    pub by: String,
}

impl EStop {
    /// An e-stop command of today's schema from operator `by`, for every robot of the fleet
    /// (set `robot` to address one): `engage` engages, `false` releases.
    pub fn command(engage: bool, by: &str, reason: &str) -> Self {
        EStop {
            schema_version: crate::SCHEMA_VERSION,
            engage,
            reason: reason.into(),
            robot: None,
            by: by.into(),
        }
    }
}

/// A planar pose from external localisation, in the arena frame of the sim config
/// (origin at the lower-left corner of the cell grid, metres and radians from +x).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseMsg {
    /// The wire schema version ([`crate::SCHEMA_VERSION`]).
    pub schema_version: u16,
    /// Centre of mass x, m.
    pub x: f64,
    /// Centre of mass y, m.
    pub y: f64,
    /// Heading (tail-to-head chord), rad.
    pub theta: f64,
}

impl PoseMsg {
    /// Whether every number is finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }
}

/// Why the bridge is not acting, or `Acting`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafetyState {
    /// Running primitives on the policy.
    Acting,
    /// E-stop from the `cmd/estop` key (latched until released there).
    EstopRemote,
    /// E-stop from a local signal (SIGUSR1, released by SIGUSR2) or the e-stop file.
    EstopLocal,
    /// An e-stop engaged earlier, by this process or one before it, still latched (the
    /// latch file): only an explicit release moves the robot again.
    EstopLatched,
    /// No policy received yet.
    NoPolicy,
    /// The policy is older than the configured age.
    StalePolicy,
    /// The pose is older than the configured timeout.
    LostPose,
    /// The journal is at its disk bound: no new sample is taken until acks free space.
    JournalFull,
    /// A goal was reached and the hardware cannot put itself back: waiting for the pose to
    /// leave the terminal cell.
    AwaitingReset,
    /// The hardware reported an error.
    HardwareFault,
    /// Shutting down.
    Stopped,
}

impl SafetyState {
    /// Whether it is one of the e-stop states.
    pub fn is_estop(self) -> bool {
        matches!(
            self,
            SafetyState::EstopRemote | SafetyState::EstopLocal | SafetyState::EstopLatched
        )
    }
}

/// Control-loop period statistics over the recent window, microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct JitterStats {
    /// The nominal period, us.
    pub period_us: f64,
    /// Periods in the window.
    pub samples: u64,
    /// Median of |period - nominal|, us.
    pub p50_us: f64,
    /// 99th percentile of |period - nominal|, us.
    pub p99_us: f64,
    /// Largest |period - nominal|, us.
    pub max_us: f64,
    /// Ticks that started more than a whole period late (skipped ticks), since start.
    pub overruns: u64,
}

/// The on-disk journal of real transitions.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct JournalStats {
    /// Bytes on disk.
    pub bytes: u64,
    /// The bound, bytes.
    pub max_bytes: u64,
    /// Batches held (not yet acknowledged).
    pub unacked_batches: u64,
    /// Transitions held (not yet acknowledged).
    pub unacked_transitions: u64,
    /// Batches recovered from disk at start.
    pub recovered_batches: u64,
    /// Bytes of torn tails (a write the crash interrupted) cut off at start.
    pub torn_bytes: u64,
    /// Records skipped at start for a bad CRC or a payload that does not decode, and any
    /// unreadable rest of a segment: what was lost (a copy is kept in `quarantine/`).
    #[serde(default)]
    pub corrupt_records: u64,
    /// Bytes of those records.
    #[serde(default)]
    pub corrupt_bytes: u64,
    /// Segments of an unknown format or with a bad header, moved to `quarantine/` unread.
    #[serde(default)]
    pub quarantined_segments: u64,
    /// Recovered batches of an earlier wire schema, upgraded to the current one at start.
    pub upgraded_batches: u64,
    /// Times the bound stopped the robot from taking a new sample.
    pub full_stops: u64,
    /// Acknowledgements that deleted nothing: not durable, or from another learner than
    /// the trusted one.
    #[serde(default)]
    pub untrusted_acks: u64,
    /// Acknowledgements of an epoch older than the trusted learner's newest.
    #[serde(default)]
    pub stale_epoch_acks: u64,
    /// Times the trusted learner came back with a new epoch.
    #[serde(default)]
    pub epoch_changes: u64,
}

/// The robot bridge's stats on `stats/robot/<id>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BridgeStats {
    /// The counters it shares with a sim worker.
    #[serde(flatten)]
    pub worker: WorkerStats,
    /// The hardware backend (`virtual`, `rpi`).
    pub hardware: String,
    /// The current safety state.
    pub safety: SafetyState,
    /// Safe stops entered since start (transitions from `Acting` to any other state).
    pub safe_stops: u64,
    /// E-stops engaged since start.
    pub estops: u64,
    /// Primitives cut short by a safe stop (no transition is made of them).
    pub aborted_primitives: u64,
    /// Age of the held policy since the learner issued it, s (-1: none): the dead-man permit.
    pub policy_age_s: f64,
    /// Age of the last pose, s (-1: none).
    pub pose_age_s: f64,
    /// The largest duty cycle commanded since start, in `[0, max_duty]`.
    pub max_duty_commanded: f64,
    /// Control-loop period jitter.
    pub jitter: JitterStats,
    /// The journal.
    pub journal: JournalStats,
    /// Malformed or out-of-range e-stop, pose, ack and policy payloads ignored.
    pub bad_inputs: u64,
    /// The latest pose the bridge acts on (from its hardware or the `pose` key; `None`:
    /// none yet), for a map of the robot; its age is `pose_age_s`.
    #[serde(default)]
    pub pose: Option<PoseMsg>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::FleetKeys;

    #[test]
    fn robot_keys_follow_the_contract() {
        let k = FleetKeys::new("lab").unwrap();
        assert_eq!(k.estop("alice").unwrap(), "snake/lab/v1/cmd/estop/alice");
        assert_eq!(k.all_estops(), "snake/lab/v1/cmd/estop/*");
        assert_eq!(
            FleetKeys::estop_sender("snake/lab/v1/cmd/estop/alice"),
            Some("alice")
        );
        for bad in [
            "snake/lab/v1/cmd/estop",
            "snake/lab/v1/cmd/estop/a/b",
            "snake/lab/v1/cmd/pose/alice",
            "snake/lab/v2/cmd/estop/alice",
        ] {
            assert_eq!(FleetKeys::estop_sender(bad), None, "{bad}");
        }
        assert!(k.estop("a/b").is_err());
        assert_eq!(k.pose("pi-1").unwrap(), "snake/lab/v1/pose/pi-1");
        assert!(k.pose("a/b").is_err());
    }

    #[test]
    fn estop_json_is_what_a_script_sends() {
        let e: EStop =
            serde_json::from_str(r#"{"schema_version":2,"engage":true,"reason":"op"}"#).unwrap();
        assert!(e.engage);
        let p: PoseMsg =
            serde_json::from_str(r#"{"schema_version":2,"x":1.0,"y":2.0,"theta":0.5}"#).unwrap();
        assert!(p.is_finite());
    }
}
