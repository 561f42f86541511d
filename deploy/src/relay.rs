//! A TCP relay that stands in for a network link: it forwards every connection to a target
//! and shapes the bytes on their way, in both directions, the way a long or flaky link
//! would. This kernel has no `netem` qdisc, so delay, jitter and stalls are made here; rates
//! are limited with `tbf` on the interfaces ([`crate::lab`]).
//!
//! - **Delay and jitter** ([`LinkShape::delay`], [`LinkShape::jitter`]): each chunk read is
//!   written `delay ± jitter` (uniform) later, never before the chunk read ahead of it, so a
//!   stream keeps its order: `due_i = max(due_{i-1}, read_i + delay + U(-jitter, jitter))`.
//! - **Stalls** ([`LinkShape::stall_every`], [`LinkShape::stall_for`]): from the relay's
//!   start, the window `[k·every, k·every + for)` of every period delivers nothing; what is
//!   due in it waits for the window's end. Connections stay open, as over a Wi-Fi fade.
//! - **Cut** ([`Relay::cut`]): every open connection is dropped and new ones are refused until
//!   [`Relay::restore`]. Both ends see their connection close; the node behind the relay
//!   keeps retrying until it forwards again (the fault suite's cuts).
//!
//! At most [`IN_FLIGHT_CHUNKS`] chunks wait in each direction, so a stalled link pushes back
//! on its sender over TCP instead of growing the relay's memory.

use rand::{Rng, SeedableRng};
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

/// The chunks (of at most [`CHUNK_BYTES`]) that wait in one direction of one connection.
pub const IN_FLIGHT_CHUNKS: usize = 256;

/// The most bytes read at once.
const CHUNK_BYTES: usize = 16 << 10;

/// How the relay shapes a link. The default forwards at once.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LinkShape {
    /// One-way delay.
    pub delay: Duration,
    /// The one-way delay varies uniformly by up to this much either way (at most `delay`).
    pub jitter: Duration,
    /// A stall begins every this long (zero: never).
    pub stall_every: Duration,
    /// Each stall lasts this long (less than `stall_every`).
    pub stall_for: Duration,
}

impl LinkShape {
    /// Refuses a jitter above the delay, or a stall that lasts its whole period.
    pub fn check(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.jitter <= self.delay,
            "the jitter ({:?}) must not exceed the delay ({:?})",
            self.jitter,
            self.delay
        );
        anyhow::ensure!(
            self.stall_every.is_zero() || self.stall_for < self.stall_every,
            "a stall ({:?}) must be shorter than its period ({:?})",
            self.stall_for,
            self.stall_every
        );
        Ok(())
    }

    /// When a chunk due at `due` is delivered: at the end of the stall window `due` falls
    /// in, or `due` itself (`start`: the relay's start).
    fn after_stalls(&self, start: Instant, due: Instant) -> Instant {
        if self.stall_every.is_zero() || self.stall_for.is_zero() {
            return due;
        }
        let every = self.stall_every.as_nanos();
        let since = due.saturating_duration_since(start).as_nanos();
        let into = since % every;
        if into < self.stall_for.as_nanos() {
            let window_end = since - into + self.stall_for.as_nanos();
            start + Duration::from_nanos(window_end as u64)
        } else {
            due
        }
    }
}

/// A running relay and its switch (`true` while the link is cut).
pub struct Relay {
    /// The address nodes connect to.
    pub listen: std::net::SocketAddr,
    cut: watch::Sender<bool>,
    task: tokio::task::JoinHandle<()>,
}

impl Relay {
    /// Forwards at once from a free loopback port to `target`.
    pub async fn start(target: std::net::SocketAddr) -> std::io::Result<Relay> {
        Relay::shaped(([127, 0, 0, 1], 0).into(), target, LinkShape::default(), 0).await
    }

    /// Listens on `listen` and forwards to `target`, shaped by `shape` (its jitter drawn
    /// from a stream seeded with `seed`).
    pub async fn shaped(
        listen: std::net::SocketAddr,
        target: std::net::SocketAddr,
        shape: LinkShape,
        seed: u64,
    ) -> std::io::Result<Relay> {
        let listener = TcpListener::bind(listen).await?;
        let listen = listener.local_addr()?;
        let (cut, _) = watch::channel(false);
        let cut_rx = Arc::new(cut.subscribe());
        let start = Instant::now();
        let task = tokio::spawn(async move {
            let mut connection = 0u64;
            while let Ok((client, _)) = listener.accept().await {
                let mut rx = (*cut_rx).clone();
                if *rx.borrow() {
                    drop(client);
                    continue;
                }
                connection += 1;
                let seed = seed ^ connection.wrapping_mul(0x9E37_79B9_7F4A_7C15);
                tokio::spawn(async move {
                    let Ok(server) = TcpStream::connect(target).await else {
                        return;
                    };
                    let _ = client.set_nodelay(true);
                    let _ = server.set_nodelay(true);
                    let (client_rx, client_tx) = client.into_split();
                    let (server_rx, server_tx) = server.into_split();
                    tokio::select! {
                        _ = pipe(client_rx, server_tx, shape, start, seed) => {}
                        _ = pipe(server_rx, client_tx, shape, start, seed ^ 1) => {}
                        _ = rx.wait_for(|&c| c) => {}
                    }
                });
            }
        });
        Ok(Relay { listen, cut, task })
    }

    /// Drops every connection and refuses new ones.
    pub fn cut(&self) {
        self.cut.send_replace(true);
    }

    /// Forwards again.
    pub fn restore(&self) {
        self.cut.send_replace(false);
    }

    /// Runs until the listener fails (for a relay that is its own process).
    pub async fn serve(self) {
        let mut relay = self;
        let _ = (&mut relay.task).await;
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.cut();
        self.task.abort();
    }
}

/// One direction of a connection: reads chunks, stamps each with its due time, writes each
/// when due. Ends when either side closes.
async fn pipe(
    mut from: tokio::net::tcp::OwnedReadHalf,
    mut to: tokio::net::tcp::OwnedWriteHalf,
    shape: LinkShape,
    start: Instant,
    seed: u64,
) {
    let (tx, mut rx) = mpsc::channel::<(Instant, Vec<u8>)>(IN_FLIGHT_CHUNKS);
    let reading = async move {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut last_due = start;
        let mut buf = vec![0u8; CHUNK_BYTES];
        loop {
            let n = match from.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            };
            let jitter = shape.jitter.as_secs_f64();
            let delay = shape.delay.as_secs_f64() + rng.random_range(-jitter..=jitter);
            let due = (Instant::now() + Duration::from_secs_f64(delay.max(0.0))).max(last_due);
            last_due = due;
            if tx.send((due, buf[..n].to_vec())).await.is_err() {
                return;
            }
        }
    };
    let writing = async move {
        while let Some((due, chunk)) = rx.recv().await {
            tokio::time::sleep_until(shape.after_stalls(start, due)).await;
            if to.write_all(&chunk).await.is_err() {
                return;
            }
        }
    };
    tokio::select! {
        _ = reading => {}
        _ = writing => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chunk_due_in_a_stall_waits_for_its_end_and_no_other_moves() {
        let shape = LinkShape {
            stall_every: Duration::from_secs(5),
            stall_for: Duration::from_secs(1),
            ..LinkShape::default()
        };
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        assert_eq!(shape.after_stalls(t0, at(0)), at(1000));
        assert_eq!(shape.after_stalls(t0, at(999)), at(1000));
        assert_eq!(shape.after_stalls(t0, at(1000)), at(1000));
        assert_eq!(shape.after_stalls(t0, at(4999)), at(4999));
        assert_eq!(shape.after_stalls(t0, at(5300)), at(6000));
        assert_eq!(LinkShape::default().after_stalls(t0, at(0)), at(0));
    }

    #[test]
    fn a_jitter_past_the_delay_or_a_stall_as_long_as_its_period_is_refused() {
        let ms = Duration::from_millis;
        let bad_jitter = LinkShape {
            delay: ms(5),
            jitter: ms(6),
            ..LinkShape::default()
        };
        assert!(bad_jitter.check().is_err());
        let bad_stall = LinkShape {
            stall_every: ms(100),
            stall_for: ms(100),
            ..LinkShape::default()
        };
        assert!(bad_stall.check().is_err());
        assert!(LinkShape::default().check().is_ok());
    }

    #[tokio::test]
    async fn bytes_arrive_in_order_and_no_sooner_than_the_delay() {
        let echo = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let target = echo.local_addr().unwrap();
        tokio::spawn(async move {
            let (mut s, _) = echo.accept().await.unwrap();
            let mut buf = vec![0u8; 1 << 16];
            loop {
                let n = s.read(&mut buf).await.unwrap();
                if n == 0 {
                    return;
                }
                s.write_all(&buf[..n]).await.unwrap();
            }
        });
        let shape = LinkShape {
            delay: Duration::from_millis(40),
            jitter: Duration::from_millis(10),
            ..LinkShape::default()
        };
        let relay = Relay::shaped(([127, 0, 0, 1], 0).into(), target, shape, 7)
            .await
            .unwrap();
        let mut c = TcpStream::connect(relay.listen).await.unwrap();
        let sent: Vec<u8> = (0..200_000u32).map(|i| (i % 251) as u8).collect();
        let t0 = std::time::Instant::now();
        let (mut r, mut w) = c.split();
        let (_, got) = tokio::join!(w.write_all(&sent), async {
            let mut got = vec![0u8; sent.len()];
            r.read_exact(&mut got).await.unwrap();
            got
        });
        // There and back: at least twice the shortest one-way delay.
        assert!(
            t0.elapsed() >= Duration::from_millis(60),
            "{:?}",
            t0.elapsed()
        );
        assert_eq!(got, sent);
    }
}
