//! `snakectl router`: a Zenoh router that peers and clients on other machines connect to.

use keyexprs::runtime::{Mode, ZenohArgs};

/// The router's default endpoint when `--listen` is not given.
const DEFAULT_ROUTER_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// The router options: `args` with the mode forced to router, listening on
/// [`DEFAULT_ROUTER_ENDPOINT`] unless `--listen` or a config file says otherwise.
fn router_args(args: &ZenohArgs) -> ZenohArgs {
    let mut args = args.clone();
    args.mode = Some(Mode::Router);
    if args.listen.is_empty() && args.zenoh_config.is_none() {
        args.listen = vec![DEFAULT_ROUTER_ENDPOINT.to_owned()];
    }
    args
}

/// Opens a router session (with the listen defaults of `router_args`).
pub async fn open_router(args: &ZenohArgs) -> anyhow::Result<zenoh::Session> {
    router_args(args)
        .open()
        .await
        .map_err(anyhow::Error::from_boxed)
}

/// Runs a router until SIGINT/SIGTERM.
pub(super) async fn run(args: &ZenohArgs) -> anyhow::Result<()> {
    let endpoints = router_args(args)
        .config()
        .and_then(|c| c.get_json("listen/endpoints"))
        .unwrap_or_else(|_| "?".into());
    let session = open_router(args).await?;
    println!("zenoh router {} listening on {endpoints}", session.zid());
    keyexprs::runtime::wait_for_stop(None).await;
    session.close().await.map_err(anyhow::Error::from_boxed)
}
