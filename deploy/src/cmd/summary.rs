//! A command's summary written as pretty JSON to the file of `--json` (the JSON line on
//! stdout is `keyexprs::runtime::print_summary`).

use atomic_write_file::AtomicWriteFile;
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;

/// The `--json FILE` option.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct JsonOut {
    /// Also write the summary as one JSON object to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

impl JsonOut {
    /// Writes `summary` (pretty JSON) to the file, if one was given, atomically.
    pub fn write(&self, summary: &impl Serialize) -> anyhow::Result<()> {
        if let Some(path) = &self.json {
            let mut f = AtomicWriteFile::open(path)?;
            f.write_all(&serde_json::to_vec_pretty(summary)?)?;
            f.commit()?;
        }
        Ok(())
    }
}
