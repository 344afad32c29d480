//! The HTTP/1.1 accept loop: hyper's connection driver with a header read timeout (a
//! client that opens a connection and never finishes its request head is dropped after
//! [`HttpConfig::header_timeout`]), WebSocket upgrades, and graceful shutdown that lets
//! every accepted request finish. With TLS ([`HttpConfig::tls`]) each connection first
//! completes its handshake, within the same timeout.
//!
//! A refusal answered before its body is read (401, 403, 413, 404 on a POST) closes
//! the connection with the body still arriving; closing a socket with unread bytes
//! resets it, and a client that sends its whole body before reading (Python
//! `requests`, most embedded stacks) then loses the answer it had been sent. So such a
//! connection closes the way nginx's lingering close does: the answer and a FIN go out,
//! then the rest of the body is read and discarded ([`Linger`]: at most the body limit,
//! while bytes keep coming, for a bounded time) before the socket closes.
//!
//! `axum::serve` gives hyper no timer, so hyper's header read timeout never runs there:
//! a slow-loris client could hold its connection for ever. HTTP/2 is not offered on this
//! port (gRPC has its own); clients speak HTTP/1.1, keep-alive included.
//!
//! [`HttpConfig::header_timeout`]: super::HttpConfig::header_timeout
//! [`HttpConfig::tls`]: super::HttpConfig::tls

use axum::Router;
use axum::body::Bytes;
use axum::http::Request;
use hyper::body::{Body, Frame, Incoming, SizeHint};
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use std::future::Future;
use std::io;
use std::net::SocketAddr;
use std::pin::{Pin, pin};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;
use tokio_rustls::TlsAcceptor;
use tower::ServiceExt;

/// Pause after an accept error that is not the client's (e.g. out of file descriptors),
/// so that the loop does not spin while the condition lasts.
const ACCEPT_ERROR_PAUSE: Duration = Duration::from_millis(100);

/// The longest gap between a refused body's bytes that [`Linger`] waits out (less when
/// the body timeout is shorter).
const LINGER_IDLE: Duration = Duration::from_secs(2);
/// [`Linger::total`] in [`Linger::idle`]s.
const LINGER_IDLES: u32 = 5;

/// How a connection that left a request body unread reads the rest before it closes.
#[derive(Debug, Clone, Copy)]
pub(super) struct Linger {
    /// Discard at most this many bytes (the body limit).
    pub bytes: usize,
    /// Stop when no byte came for this long.
    pub idle: Duration,
    /// Stop after this long in all.
    pub total: Duration,
}

impl Linger {
    /// Up to `body_limit` bytes, while they keep coming within `body_timeout` (2 s at
    /// most), for five such waits at most (10 s by default).
    pub(super) fn new(body_limit: usize, body_timeout: Duration) -> Self {
        let idle = body_timeout.min(LINGER_IDLE);
        Linger {
            bytes: body_limit,
            idle,
            total: idle * LINGER_IDLES,
        }
    }
}

/// Serves `router` on `listener` until `shutdown` resolves, then stops accepting, asks
/// every open connection to close after its request in flight, and returns once all have.
pub(super) async fn run(
    listener: TcpListener,
    router: Router,
    header_timeout: Duration,
    tls: Option<TlsAcceptor>,
    linger: Linger,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(header_timeout)
        .keep_alive(true);
    // Connections watch `stop` to close gracefully; the loop waits until every
    // connection has dropped its `open` receiver.
    let (stop_tx, stop_rx) = watch::channel(false);
    let (open_tx, open_rx) = watch::channel(());
    let mut shutdown = pin!(shutdown);
    loop {
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(accepted) => accepted,
                Err(e) if is_connection_error(&e) => continue,
                Err(e) => {
                    tracing::error!(error = %e, "HTTP accept failed");
                    tokio::time::sleep(ACCEPT_ERROR_PAUSE).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        if let Err(e) = stream.set_nodelay(true) {
            tracing::debug!(%peer, error = %e, "cannot set TCP_NODELAY");
        }
        // Set while the connection's latest request body was dropped unread.
        let unread = Arc::new(AtomicBool::new(false));
        let service = TowerToHyperService::new(router.clone().map_request({
            let unread = unread.clone();
            move |req: Request<Incoming>| {
                unread.store(false, Ordering::Relaxed);
                req.map(|body| Watched::new(body, unread.clone()))
            }
        }));
        let builder = builder.clone();
        let (mut stop, open) = (stop_rx.clone(), open_rx.clone());
        let stream = Lingering::new(stream, unread, linger, open.clone());
        let tls = tls.clone();
        tokio::spawn(async move {
            match tls {
                None => serve_connection(builder, stream, peer, service, &mut stop).await,
                Some(tls) => match tokio::time::timeout(header_timeout, tls.accept(stream)).await {
                    Ok(Ok(stream)) => {
                        serve_connection(builder, stream, peer, service, &mut stop).await
                    }
                    Ok(Err(e)) => tracing::debug!(%peer, error = %e, "TLS handshake failed"),
                    Err(_) => tracing::debug!(%peer, "TLS handshake not finished in time"),
                },
            }
            drop(open);
        });
    }
    drop(listener);
    drop(open_rx);
    let _ = stop_tx.send(true);
    // Resolves once every connection task has dropped its receiver.
    open_tx.closed().await;
    Ok(())
}

/// Drives one connection to its end; on `stop` it finishes the request in flight, then
/// closes.
async fn serve_connection<S>(
    builder: hyper::server::conn::http1::Builder,
    stream: impl AsyncRead + AsyncWrite + Unpin + Send + 'static,
    peer: SocketAddr,
    service: TowerToHyperService<S>,
    stop: &mut watch::Receiver<bool>,
) where
    S: tower::Service<Request<Incoming>, Response = axum::response::Response> + Clone,
    S: Send + 'static,
    S::Future: Send + 'static,
    S::Error: Into<Box<dyn std::error::Error + Send + Sync>>,
{
    let conn = builder
        .serve_connection(TokioIo::new(stream), service)
        .with_upgrades();
    let mut conn = pin!(conn);
    let mut stopping = false;
    loop {
        tokio::select! {
            result = conn.as_mut() => {
                if let Err(e) = result {
                    connection_error(peer, &e);
                }
                return;
            }
            changed = stop.changed(), if !stopping => {
                // A closed sender also means the server is going away.
                let _ = changed;
                stopping = true;
                conn.as_mut().graceful_shutdown();
            }
        }
    }
}

/// Logs how a connection ended badly: at debug level, since clients cause all of these
/// (timeouts, resets, malformed heads).
fn connection_error(peer: SocketAddr, e: &hyper::Error) {
    if e.is_timeout() {
        tracing::debug!(%peer, "HTTP connection dropped: request head not received in time");
    } else {
        tracing::debug!(%peer, error = %e, "HTTP connection ended with an error");
    }
}

/// Accept errors that concern one connection only (the client gave up before it was
/// accepted): the listener itself is fine.
fn is_connection_error(e: &std::io::Error) -> bool {
    use std::io::ErrorKind;
    matches!(
        e.kind(),
        ErrorKind::ConnectionRefused | ErrorKind::ConnectionAborted | ErrorKind::ConnectionReset
    )
}

/// A request body that marks its connection when it is dropped before its end (the
/// handler refused the request without reading it all).
struct Watched {
    body: Incoming,
    ended: bool,
    unread: Arc<AtomicBool>,
}

impl Watched {
    fn new(body: Incoming, unread: Arc<AtomicBool>) -> Self {
        Watched {
            body,
            ended: false,
            unread,
        }
    }
}

impl Body for Watched {
    type Data = Bytes;
    type Error = hyper::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, hyper::Error>>> {
        let polled = Pin::new(&mut self.body).poll_frame(cx);
        if matches!(polled, Poll::Ready(None)) {
            self.ended = true;
        }
        polled
    }

    fn is_end_stream(&self) -> bool {
        self.body.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.body.size_hint()
    }
}

impl Drop for Watched {
    fn drop(&mut self) {
        if !self.ended && !self.body.is_end_stream() {
            self.unread.store(true, Ordering::Relaxed);
        }
    }
}

/// A connection's socket that, dropped while its latest request body is unread, lingers
/// ([`linger`]) in a task of its own before it closes; graceful shutdown waits for it
/// (it holds the connection's `open` receiver).
struct Lingering {
    /// `None` only once dropped.
    tcp: Option<TcpStream>,
    unread: Arc<AtomicBool>,
    linger: Linger,
    open: Option<watch::Receiver<()>>,
}

impl Lingering {
    fn new(
        tcp: TcpStream,
        unread: Arc<AtomicBool>,
        linger: Linger,
        open: watch::Receiver<()>,
    ) -> Self {
        Lingering {
            tcp: Some(tcp),
            unread,
            linger,
            open: Some(open),
        }
    }

    fn tcp(&mut self) -> Pin<&mut TcpStream> {
        Pin::new(
            self.tcp
                .as_mut()
                .expect("the socket is there until dropped"),
        )
    }
}

impl AsyncRead for Lingering {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        self.get_mut().tcp().poll_read(cx, buf)
    }
}

impl AsyncWrite for Lingering {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        self.get_mut().tcp().poll_write(cx, buf)
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        self.get_mut().tcp().poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        self.get_mut().tcp().poll_shutdown(cx)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        self.get_mut().tcp().poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.tcp.as_ref().is_some_and(|t| t.is_write_vectored())
    }
}

impl Drop for Lingering {
    fn drop(&mut self) {
        let (Some(tcp), open) = (self.tcp.take(), self.open.take()) else {
            return;
        };
        if !self.unread.load(Ordering::Relaxed) {
            return;
        }
        // Outside a runtime (it is shutting down) the socket just closes.
        if let Ok(runtime) = tokio::runtime::Handle::try_current() {
            let linger = self.linger;
            runtime.spawn(async move {
                linger_close(tcp, linger).await;
                drop(open);
            });
        }
    }
}

/// Sends a FIN after what was written, then reads and discards what the client still
/// sends, within `linger`'s bounds, so that closing the socket does not reset it while
/// the client has not read its answer yet.
async fn linger_close(mut tcp: TcpStream, linger: Linger) {
    let _ = tcp.shutdown().await;
    let deadline = tokio::time::Instant::now() + linger.total;
    let mut buf = vec![0; 16 << 10];
    let mut discarded = 0;
    let end = loop {
        if discarded >= linger.bytes {
            break "the body limit";
        }
        let now = tokio::time::Instant::now();
        if now >= deadline {
            break "the time limit";
        }
        let wait = linger.idle.min(deadline - now);
        match tokio::time::timeout(wait, tcp.read(&mut buf)).await {
            Ok(Ok(0)) => break "the client's end",
            Ok(Ok(n)) => discarded += n,
            Ok(Err(_)) => break "an error",
            Err(_) => break "a pause",
        }
    };
    tracing::debug!(discarded, end, "closed a connection after its refused body");
}
