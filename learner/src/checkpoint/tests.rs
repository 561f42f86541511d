//! The checkpoint file: round trip, generations, damage, foreign formats, invariants.

use super::*;

const SPEC: RamSpec = RamSpec::new(2, 2, 2);

/// A checkpoint path in a fresh scratch directory `name`.
pub(super) fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ckpt-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir.join("learner.ckpt")
}

fn checkpoint(version: u64) -> Checkpoint {
    Checkpoint {
        fleet: "f".into(),
        env_hash: 3,
        agent_config: None,
        epoch: 5,
        log_generation: 0,
        version,
        ingest: IngestState::new(SPEC),
        agent: None,
    }
}

fn version_loaded(path: &Path) -> u64 {
    Checkpoint::load(path, SPEC).unwrap().unwrap().version
}

#[test]
fn save_then_load_round_trips_and_keeps_the_previous_generation() {
    let path = scratch("round-trip");
    assert!(Checkpoint::load(&path, SPEC).unwrap().is_none());
    checkpoint(1).save(&path).unwrap();
    checkpoint(2).save(&path).unwrap();
    assert_eq!(Checkpoint::load(&path, SPEC).unwrap(), Some(checkpoint(2)));
    let prev = previous_generation(&path);
    assert_eq!(read(&prev, SPEC).unwrap(), Some(checkpoint(1)));
    // Nothing else is left beside them (no temp files).
    let files = fs::read_dir(path.parent().unwrap()).unwrap().count();
    assert_eq!(files, 2);
    fs::remove_dir_all(path.parent().unwrap()).unwrap();
}

#[test]
fn a_damaged_or_missing_newest_falls_back_to_the_previous_generation() {
    let path = scratch("fallback");
    checkpoint(1).save(&path).unwrap();
    checkpoint(2).save(&path).unwrap();
    let good = fs::read(&path).unwrap();
    // One flipped bit in the body: the CRC catches it.
    let mut flipped = good.clone();
    let last = flipped.len() - 1;
    flipped[last] ^= 0x01;
    fs::write(&path, &flipped).unwrap();
    assert_eq!(version_loaded(&path), 1);
    // Junk, a truncated file, a missing one: the same.
    for bytes in [&b"junk"[..], &good[..good.len() / 2]] {
        fs::write(&path, bytes).unwrap();
        assert_eq!(version_loaded(&path), 1);
    }
    fs::remove_file(&path).unwrap();
    assert_eq!(version_loaded(&path), 1);
    // Both damaged: an error that names both files.
    fs::write(&path, b"junk").unwrap();
    fs::write(previous_generation(&path), b"junk").unwrap();
    let err = Checkpoint::load(&path, SPEC).unwrap_err().to_string();
    assert!(
        err.contains("learner.ckpt is not") && err.contains("previous generation"),
        "{err}"
    );
    fs::remove_dir_all(path.parent().unwrap()).unwrap();
}

#[test]
fn a_resumed_learner_sets_a_damaged_newest_aside_and_keeps_a_usable_fallback() {
    let path = scratch("set-aside");
    checkpoint(1).save(&path).unwrap();
    checkpoint(2).save(&path).unwrap();
    fs::write(&path, b"junk").unwrap();
    assert_eq!(version_loaded(&path), 1);
    Checkpoint::set_aside_damaged(&path, SPEC).unwrap();
    let mut corrupt = path.as_os_str().to_owned();
    corrupt.push(".corrupt");
    assert_eq!(fs::read(PathBuf::from(corrupt)).unwrap(), b"junk");
    // The next save rotates the usable generation 1 into `.prev`, not the junk: damage
    // to the newest again still falls back to a usable one.
    checkpoint(3).save(&path).unwrap();
    fs::write(&path, b"junk again").unwrap();
    assert_eq!(version_loaded(&path), 1);
    // A usable newest is left where it is.
    checkpoint(4).save(&path).unwrap();
    Checkpoint::set_aside_damaged(&path, SPEC).unwrap();
    assert_eq!(version_loaded(&path), 4);
    fs::remove_dir_all(path.parent().unwrap()).unwrap();
}

#[test]
fn an_inconsistent_state_is_damage() {
    let path = scratch("inconsistent");
    checkpoint(1).save(&path).unwrap();
    let mut bad = checkpoint(2);
    // Transitions counted that no ledger holds.
    bad.ingest.sim_transitions = 5;
    bad.save(&path).unwrap();
    assert_eq!(version_loaded(&path), 1);
    fs::remove_file(previous_generation(&path)).unwrap();
    let err = Checkpoint::load(&path, SPEC).unwrap_err().to_string();
    assert!(
        err.contains("inconsistent") && err.contains("5 sim"),
        "{err}"
    );
    // Another RAM shape is refused too.
    checkpoint(3).save(&path).unwrap();
    let other = RamSpec {
        n_states: 3,
        ..SPEC
    };
    assert!(Checkpoint::load(&path, other).is_err());
    fs::remove_dir_all(path.parent().unwrap()).unwrap();
}

#[test]
fn another_format_is_refused_and_named_without_a_fallback() {
    let path = scratch("format");
    checkpoint(1).save(&path).unwrap();
    checkpoint(2).save(&path).unwrap();
    let mut bytes = fs::read(&path).unwrap();
    bytes[4..8].copy_from_slice(&(CHECKPOINT_FORMAT - 1).to_le_bytes());
    fs::write(&path, bytes).unwrap();
    let err = Checkpoint::load(&path, SPEC).unwrap_err().to_string();
    assert!(
        err.contains(&format!("has format {}", CHECKPOINT_FORMAT - 1)),
        "{err}"
    );
    fs::remove_dir_all(path.parent().unwrap()).unwrap();
}

#[test]
fn an_agent_configuration_admits_only_itself() {
    let ours = AgentConfig {
        agent: "sc_rmax_auto".into(),
        n_types: 1,
        m: 46.0,
        exploration: "model-bonus".into(),
        seed: 0,
        real_weight: 2.0,
        sim_prior_strength: 20.0,
    };
    assert!(ours.admits(&ours.clone()).is_ok());
    let theirs = AgentConfig {
        agent: "rmax".into(),
        m: 10.0,
        ..ours.clone()
    };
    let err = ours.admits(&theirs).unwrap_err();
    assert!(
        err.contains("agent: checkpoint rmax, this learner sc_rmax_auto"),
        "{err}"
    );
    assert!(err.contains("m: checkpoint 10, this learner 46"), "{err}");
}
