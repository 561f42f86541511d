//! `snakectl render --recording FILE`: the newest policy of a recording, drawn against the sim
//! config stored in the recording's metadata.

use super::{report, RenderArgs, Rendered, SnakeTruth};
use crate::recording::{ChannelKind, RecordingReader};
use agents::envs::EnvKind;
use anyhow::bail;
use keyexprs::{decode, Policy};
use std::path::Path;

/// Draws the recording's newest decodable policy; errors when the recording is not of the
/// snake, holds no policy, or its policy does not fit its environment.
pub(super) fn run(args: &RenderArgs, path: &Path) -> anyhow::Result<Rendered> {
    let mut rec = RecordingReader::open(path)?;
    rec.meta.spec(path)?;
    if rec.meta.env != EnvKind::Snake {
        bail!(
            "{}: a recording of env {}; render draws the snake's type map only",
            path.display(),
            rec.meta.env.name()
        );
    }
    let Some(cfg) = rec.meta.sim_config()? else {
        bail!(
            "{}: a snake recording without its sim config",
            path.display()
        );
    };
    let truth = SnakeTruth::from_config(cfg)?;
    let (mut newest, mut undecodable) = (None::<Policy>, 0u64);
    while let Some(m) = rec.next_message()? {
        if m.kind != ChannelKind::Policy {
            continue;
        }
        match decode::<Policy>(&m.data) {
            Ok(p) if newest.as_ref().is_none_or(|n| p.version > n.version) => newest = Some(p),
            Ok(_) => {}
            Err(e) => {
                undecodable += 1;
                if undecodable == 1 {
                    tracing::warn!("{}: undecodable policy on {}: {e}", path.display(), m.topic);
                }
            }
        }
    }
    if undecodable > 0 {
        tracing::warn!(
            "{}: {undecodable} undecodable policies skipped",
            path.display()
        );
    }
    if rec.torn {
        tracing::warn!(
            "{}: no footer (the recorder was killed): read up to its last complete chunk",
            path.display()
        );
    }
    let Some(p) = newest else {
        bail!("{}: the recording holds no policy", path.display());
    };
    truth.check(&p, &rec.meta.fleet)?;
    let drawn = truth.draw(&p, &args.out)?;
    report(&drawn, args.json)?;
    Ok(drawn)
}
