//! The server loop: accepting connections within the connection cap (the longest-waiting
//! slow client evicted for a new one), the send buffers, signals and the graceful stop.

use super::*;

/// Serves `state` on `addr` until SIGINT or SIGTERM; in-flight requests finish first (their
/// plans are bounded by their deadlines; connections still open after
/// [`ServeConfig::shutdown_grace_s`] are dropped). Calls `ready` with the bound address.
///
/// Connections (HTTP/1.1, hyper) are bounded: at most [`ServeConfig::max_connections`] at once
/// (beyond it a new connection gets an immediate `503 OVERLOADED` problem document and is
/// closed); a request head must arrive within [`ServeConfig::header_timeout_s`] of the
/// connection waiting for one — which also closes an idle keep-alive connection after that
/// long — and a body within [`ServeConfig::body_timeout_s`] (`408`); hyper's own replies to
/// unparseable requests (`400`, `431`, ...) are problem documents too ([`wire`]). An accept error (e.g. out
/// of file descriptors) is logged and retried after a short pause instead of spinning.
pub async fn serve(
    addr: SocketAddr,
    state: Arc<AppState>,
    ready: impl FnOnce(SocketAddr),
) -> std::io::Result<()> {
    use hyper_util::rt::{TokioIo, TokioTimer};
    let listener = tokio::net::TcpListener::bind(addr).await?;
    let bound = listener.local_addr()?;
    // The signal handlers are in place before anyone is told where to connect: a SIGTERM
    // right after the first answer is a graceful shutdown, never the default kill.
    let signals = Signals::register();
    ready(bound);
    let config = state.config.clone();
    let metrics_state = state.clone();
    let app = router(state);
    let connections = Arc::new(Semaphore::new(config.max_connections.max(1)));
    let heads = HeadWaiters::default();
    let mut refusals = RefusalLog::default();
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let mut shutdown = std::pin::pin!(signals.shutdown());
    loop {
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(pair) => pair,
                Err(e) => {
                    tracing::warn!("accept error: {e}; retrying in 50 ms");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            _ = &mut shutdown => break,
        };
        // Small request–response messages (a session step is one WebSocket frame each way):
        // Nagle's algorithm would hold a reply back until the previous segment's ACK.
        if let Err(e) = stream.set_nodelay(true) {
            tracing::debug!(%peer, "TCP_NODELAY not set: {e}");
        }
        // A bounded send buffer: writing a large body (a stored plan of megabytes) copies at
        // most this much into the kernel per write before the connection yields its async
        // worker to the others (the kernel's autotuned buffer took up to 4 MB a write, a
        // millisecond of copying with session steps waiting).
        if let Err(e) = socket2::SockRef::from(&stream).set_send_buffer_size(SEND_BUFFER_BYTES) {
            tracing::debug!(%peer, "SO_SNDBUF not set: {e}");
        }
        // At the cap, the connection that has waited longest without sending a whole request
        // head makes room (`heads`): a slow client cannot hold the slots of prompt ones.
        let permit = match connections.clone().try_acquire_owned() {
            Ok(permit) => Some(permit),
            Err(_) if heads.evict_oldest() => {
                refusals.evicted();
                tokio::time::timeout(EVICTION_WAIT, connections.clone().acquire_owned())
                    .await
                    .ok()
                    .and_then(Result::ok)
            }
            Err(_) => None,
        };
        let Some(permit) = permit else {
            metrics_state.metrics.connections_refused.inc();
            refusals.refused(config.max_connections);
            tokio::spawn(refuse_connection(stream));
            continue;
        };
        let (head, evicted) = heads.waiting();
        let service =
            hyper_util::service::TowerToHyperService::new(tower::ServiceExt::map_request(
                app.clone(),
                move |req: axum::http::Request<hyper::body::Incoming>| {
                    head.arrived();
                    req
                },
            ));
        let mut builder = hyper::server::conn::http1::Builder::new();
        builder
            .timer(TokioTimer::new())
            .header_read_timeout(Duration::from_secs_f64(config.header_timeout_s))
            .max_header_size(MAX_HEADER_BYTES)
            .keep_alive(true);
        // With upgrades: a session's WebSocket (`sessions`).
        let connection = builder
            .serve_connection(TokioIo::new(wire::ProblemIo::new(stream)), service)
            .with_upgrades();
        let open = GaugeGuard::new(&metrics_state.metrics.connections_open);
        let mut stop = stop_rx.clone();
        tokio::spawn(async move {
            let _open = open;
            let mut connection = std::pin::pin!(connection);
            let done = tokio::select! {
                done = connection.as_mut() => done,
                // Made room for a newer connection before sending a whole head: dropped.
                () = evicted => Ok(()),
                // Shutdown: the request in flight finishes, then the connection closes (a
                // WebSocket is dropped).
                _ = async { let _ = stop.wait_for(|s| *s).await; } => {
                    connection.as_mut().graceful_shutdown();
                    connection.await
                }
            };
            if let Err(e) = done {
                tracing::debug!(%peer, "connection closed: {e}");
            }
            drop(permit);
        });
    }
    drop(listener);
    let _ = stop_tx.send(true);
    // Every connection's permit back: all closed.
    let all = u32::try_from(config.max_connections.max(1)).unwrap_or(u32::MAX);
    if tokio::time::timeout(
        Duration::from_secs_f64(config.shutdown_grace_s),
        connections.acquire_many(all),
    )
    .await
    .is_err()
    {
        tracing::warn!(
            "shutdown: connections still open after {} s are dropped",
            config.shutdown_grace_s
        );
    }
    Ok(())
}

/// The send buffer of every connection (bytes): 256 KiB, 256 MB/s at a millisecond's round
/// trip (a cell's network), while one write copies at most that much.
pub const SEND_BUFFER_BYTES: usize = 256 * 1024;

/// How long a connection admitted by evicting another waits for the evicted one's slot.
pub(super) const EVICTION_WAIT: Duration = Duration::from_millis(100);

/// The open connections that have not yet sent a whole request head, oldest first, each with
/// the means to drop it. At the connection cap the oldest of them is dropped to make room
/// for a new connection ([`serve`]): a client that sends its request promptly is served
/// while slow clients hold the other connections, and a slow client's connection lives only
/// until the next ones push it out.
#[derive(Clone, Default)]
pub(super) struct HeadWaiters {
    inner: Arc<Mutex<HeadWaitersInner>>,
}

#[derive(Default)]
pub(super) struct HeadWaitersInner {
    next: u64,
    waiting: BTreeMap<u64, tokio::sync::oneshot::Sender<()>>,
}

/// One connection's place among the [`HeadWaiters`], left when its first head arrives.
#[derive(Clone)]
pub(super) struct HeadWaiting {
    id: u64,
    arrived: Arc<AtomicBool>,
    waiters: HeadWaiters,
}

impl HeadWaiting {
    /// A request head arrived: the connection is no longer evictable.
    fn arrived(&self) {
        if !self.arrived.swap(true, Ordering::AcqRel) {
            self.waiters.lock().waiting.remove(&self.id);
        }
    }
}

impl HeadWaiters {
    fn lock(&self) -> std::sync::MutexGuard<'_, HeadWaitersInner> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// A new connection's place, and the future that resolves if it is evicted.
    fn waiting(&self) -> (HeadWaiting, impl std::future::Future<Output = ()> + use<>) {
        let (tx, rx) = tokio::sync::oneshot::channel();
        let id = {
            let mut inner = self.lock();
            inner.next += 1;
            let id = inner.next;
            inner.waiting.insert(id, tx);
            id
        };
        let place = HeadWaiting {
            id,
            arrived: Arc::new(AtomicBool::new(false)),
            waiters: self.clone(),
        };
        // Resolves only when told to go (a dropped sender — the head arrived — never does).
        let evicted = async move {
            if rx.await.is_err() {
                std::future::pending::<()>().await;
            }
        };
        (place, evicted)
    }

    /// Drops the connection that has waited longest for its first head; false if none waits.
    fn evict_oldest(&self) -> bool {
        let oldest = self.lock().waiting.pop_first();
        oldest.is_some_and(|(_, tx)| tx.send(()).is_ok())
    }
}

/// Connection refusals and evictions, logged as a summary at most every
/// [`REFUSAL_LOG_EVERY`] (a flood of refusals must not become a flood of log lines).
pub(super) struct RefusalLog {
    refused: u64,
    evicted: u64,
    since: std::time::Instant,
}

/// How often [`RefusalLog`] writes its summary, at most.
pub(super) const REFUSAL_LOG_EVERY: Duration = Duration::from_secs(10);

impl Default for RefusalLog {
    fn default() -> Self {
        Self {
            refused: 0,
            evicted: 0,
            since: std::time::Instant::now(),
        }
    }
}

impl RefusalLog {
    fn refused(&mut self, max: usize) {
        self.refused += 1;
        self.maybe_log(max);
    }

    fn evicted(&mut self) {
        self.evicted += 1;
        self.maybe_log(0);
    }

    fn maybe_log(&mut self, max: usize) {
        let elapsed = self.since.elapsed();
        if elapsed < REFUSAL_LOG_EVERY && self.refused + self.evicted > 1 {
            return;
        }
        tracing::warn!(
            refused = self.refused,
            evicted_before_their_head = self.evicted,
            seconds = elapsed.as_secs_f64(),
            max,
            "connections at the connection cap"
        );
        self.refused = 0;
        self.evicted = 0;
        self.since = std::time::Instant::now();
    }
}

/// Largest request head (request line and headers): beyond it hyper answers `431`, made a
/// problem document by [`wire::ProblemIo`].
pub const MAX_HEADER_BYTES: usize = 64 * 1024;

/// The answer to a connection over the cap: a short `503 OVERLOADED` problem document, written
/// within a second, then the connection is closed.
pub(super) async fn refuse_connection(mut stream: tokio::net::TcpStream) {
    use tokio::io::AsyncWriteExt;
    let body = serde_json::json!({
        "type": "about:blank",
        "title": "Service Unavailable",
        "status": 503,
        "code": "OVERLOADED",
        "detail": "the server is at its connection cap; retry shortly",
    })
    .to_string();
    let response = format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/problem+json\r\nretry-after: 1\r\nconnection: close\r\ncontent-length: {}\r\n\r\n{body}",
        body.len()
    );
    let _ = tokio::time::timeout(Duration::from_secs(1), async {
        let _ = stream.write_all(response.as_bytes()).await;
        let _ = stream.shutdown().await;
    })
    .await;
}

/// SIGINT and SIGTERM, registered at once (tokio's `ctrl_c()` registers only when first
/// polled, which a busy accept loop may not do before a signal arrives).
pub(super) struct Signals {
    #[cfg(unix)]
    interrupt: Option<tokio::signal::unix::Signal>,
    #[cfg(unix)]
    terminate: Option<tokio::signal::unix::Signal>,
}

impl Signals {
    fn register() -> Self {
        #[cfg(unix)]
        {
            use tokio::signal::unix::{SignalKind, signal};
            Self {
                interrupt: signal(SignalKind::interrupt()).ok(),
                terminate: signal(SignalKind::terminate()).ok(),
            }
        }
        #[cfg(not(unix))]
        Self {}
    }

    /// Resolves at the first of them.
    async fn shutdown(self) {
        #[cfg(unix)]
        {
            let wait = |s: Option<tokio::signal::unix::Signal>| async move {
                match s {
                    Some(mut s) => {
                        s.recv().await;
                    }
                    None => std::future::pending::<()>().await,
                }
            };
            tokio::select! {
                () = wait(self.interrupt) => {},
                () = wait(self.terminate) => {},
            }
        }
        #[cfg(not(unix))]
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
        tracing::info!("shutting down: finishing in-flight requests");
    }
}
