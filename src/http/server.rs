//! The HTTP/1.1 accept loop: hyper's connection driver with a header read timeout (a
//! client that opens a connection and never finishes its request head is dropped after
//! [`HttpConfig::header_timeout`]), WebSocket upgrades, and graceful shutdown that lets
//! every accepted request finish. With TLS ([`HttpConfig::tls`]) each connection first
//! completes its handshake, within the same timeout.
//!
//! `axum::serve` gives hyper no timer, so hyper's header read timeout never runs there:
//! a slow-loris client could hold its connection for ever. HTTP/2 is not offered on this
//! port (gRPC has its own); clients speak HTTP/1.1, keep-alive included.
//!
//! [`HttpConfig::header_timeout`]: super::HttpConfig::header_timeout
//! [`HttpConfig::tls`]: super::HttpConfig::tls

use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use std::future::Future;
use std::net::SocketAddr;
use std::pin::pin;
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio_rustls::TlsAcceptor;

/// Pause after an accept error that is not the client's (e.g. out of file descriptors),
/// so that the loop does not spin while the condition lasts.
const ACCEPT_ERROR_PAUSE: Duration = Duration::from_millis(100);

/// Serves `router` on `listener` until `shutdown` resolves, then stops accepting, asks
/// every open connection to close after its request in flight, and returns once all have.
pub(super) async fn run(
    listener: TcpListener,
    router: Router,
    header_timeout: Duration,
    tls: Option<TlsAcceptor>,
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
        let service = TowerToHyperService::new(router.clone());
        let builder = builder.clone();
        let (mut stop, open) = (stop_rx.clone(), open_rx.clone());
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
async fn serve_connection(
    builder: hyper::server::conn::http1::Builder,
    stream: impl AsyncRead + AsyncWrite + Unpin + Send + 'static,
    peer: SocketAddr,
    service: TowerToHyperService<Router>,
    stop: &mut watch::Receiver<bool>,
) {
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
