//! `snakectl faults`: the fault suite ([`crate::faults`]) as a command that fails unless the
//! suite passes.

use crate::faults::FaultArgs;

/// Runs the suite (or writes its corpus); an error unless it passed.
pub(super) async fn run(args: &FaultArgs) -> anyhow::Result<()> {
    let report = crate::faults::run(args).await?;
    anyhow::ensure!(report.pass, "the fault suite failed");
    Ok(())
}
