//! A loopback TCP proxy the fault suite controls: it forwards every connection to a target
//! until [`Proxy::cut`], which drops every open connection and refuses new ones until
//! [`Proxy::restore`]. Both ends see their connection close at the cut; the node behind the
//! proxy then keeps retrying its connection until the proxy forwards again.

use std::sync::Arc;
use tokio::io::copy_bidirectional;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;

/// The proxy's switch: `true` while the link is cut.
pub struct Proxy {
    /// The address clients connect to (`127.0.0.1:PORT`).
    pub listen: std::net::SocketAddr,
    cut: watch::Sender<bool>,
    task: tokio::task::JoinHandle<()>,
}

impl Proxy {
    /// Listens on a free loopback port and forwards to `target`.
    pub async fn start(target: std::net::SocketAddr) -> std::io::Result<Proxy> {
        let listener = TcpListener::bind("127.0.0.1:0").await?;
        let listen = listener.local_addr()?;
        let (cut, _) = watch::channel(false);
        let cut_rx = Arc::new(cut.subscribe());
        let task = tokio::spawn(async move {
            while let Ok((client, _)) = listener.accept().await {
                let mut rx = (*cut_rx).clone();
                if *rx.borrow() {
                    drop(client);
                    continue;
                }
                tokio::spawn(async move {
                    let Ok(mut server) = TcpStream::connect(target).await else {
                        return;
                    };
                    let mut client = client;
                    tokio::select! {
                        _ = copy_bidirectional(&mut client, &mut server) => {}
                        _ = rx.wait_for(|&c| c) => {}
                    }
                });
            }
        });
        Ok(Proxy { listen, cut, task })
    }

    /// Drops every connection and refuses new ones.
    pub fn cut(&self) {
        self.cut.send_replace(true);
    }

    /// Forwards again.
    pub fn restore(&self) {
        self.cut.send_replace(false);
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.cut();
        self.task.abort();
    }
}
