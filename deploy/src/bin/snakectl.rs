//! `snakectl`: run and inspect a snake-rl fleet (the subcommands are in [`deploy::cmd`]).

use clap::Parser;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    keyexprs::runtime::init_logging("warn");
    deploy::cmd::Cli::parse().run().await
}
