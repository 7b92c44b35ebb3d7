//! Bounds on what clients can make the learner hold: connections ([`limited_incoming`]) and
//! trajectory chunks being received at once ([`IngestLimit`]). With the wire check of
//! chunks (`mantm_proto::wire_limits`) and the queue's byte budget they bound the learner's
//! memory whatever clients send.

use mantm_proto::refusal::Refusal;
use std::convert::Infallible;
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tokio_stream::wrappers::ReceiverStream;
use tonic::body::Body;
use tonic::server::NamedService;
use tonic::transport::server::{Connected, TcpConnectInfo};

/// An accepted connection that holds one of the connection permits while it is open.
#[derive(Debug)]
pub struct CountedConnection {
    stream: TcpStream,
    _permit: OwnedSemaphorePermit,
}

impl Connected for CountedConnection {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> TcpConnectInfo {
        self.stream.connect_info()
    }
}

impl AsyncRead for CountedConnection {
    fn poll_read(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.stream).poll_read(cx, buf)
    }
}

impl AsyncWrite for CountedConnection {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.stream).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.stream).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.stream).poll_shutdown(cx)
    }

    fn poll_write_vectored(mut self: Pin<&mut Self>, cx: &mut Context<'_>, bufs: &[std::io::IoSlice<'_>]) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.stream).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.stream.is_write_vectored()
    }
}

/// Connections from `listener`, at most `max` open at once: one more is closed as soon as it is
/// accepted (counted in `mantm_connections_refused_total`), so the client fails fast instead
/// of waiting in the kernel's backlog.
pub fn limited_incoming(listener: TcpListener, max: usize) -> ReceiverStream<std::io::Result<CountedConnection>> {
    let permits = Arc::new(Semaphore::new(max.max(1)));
    let (tx, rx) = tokio::sync::mpsc::channel(16);
    tokio::spawn(async move {
        loop {
            let accepted = listener.accept().await;
            let item = match accepted {
                Ok((stream, peer)) => match permits.clone().try_acquire_owned() {
                    Ok(permit) => {
                        let _ = stream.set_nodelay(true);
                        Ok(CountedConnection { stream, _permit: permit })
                    }
                    Err(_) => {
                        metrics::counter!("mantm_connections_refused_total").increment(1);
                        tracing::debug!(%peer, max, "connection limit reached; closing the new connection");
                        continue;
                    }
                },
                Err(e) if is_per_connection(&e) => continue,
                Err(e) => {
                    // Out of file descriptors, say: wait rather than spin.
                    tracing::warn!(error = %e, "accept failed");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
            };
            if tx.send(item).await.is_err() {
                return; // The server has stopped.
            }
        }
    });
    ReceiverStream::new(rx)
}

/// A connection closed when it makes no progress for `idle` or has lived for `lifetime`
/// (the HTTP port's: plain HTTP/1 has no keepalive pings, so idle or dripping clients would
/// otherwise hold its few connection permits for ever).
pub struct TimedConnection<T> {
    inner: T,
    idle: Duration,
    idle_timer: Pin<Box<tokio::time::Sleep>>,
    end: Pin<Box<tokio::time::Sleep>>,
}

impl<T> TimedConnection<T> {
    /// Wraps `inner`.
    pub fn new(inner: T, idle: Duration, lifetime: Duration) -> Self {
        Self { inner, idle, idle_timer: Box::pin(tokio::time::sleep(idle)), end: Box::pin(tokio::time::sleep(lifetime)) }
    }

    /// Resets the idle timer on progress, or fails the call once a timer has run out.
    fn check<R>(&mut self, cx: &mut Context<'_>, polled: Poll<std::io::Result<R>>) -> Poll<std::io::Result<R>> {
        if polled.is_ready() {
            let next = tokio::time::Instant::now() + self.idle;
            self.idle_timer.as_mut().reset(next);
            return polled;
        }
        if self.idle_timer.as_mut().poll(cx).is_ready() || self.end.as_mut().poll(cx).is_ready() {
            return Poll::Ready(Err(std::io::Error::new(std::io::ErrorKind::TimedOut, "connection idle or too old")));
        }
        Poll::Pending
    }
}

impl<T: AsyncRead + Unpin> AsyncRead for TimedConnection<T> {
    fn poll_read(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<std::io::Result<()>> {
        let polled = Pin::new(&mut self.inner).poll_read(cx, buf);
        self.check(cx, polled)
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for TimedConnection<T> {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<std::io::Result<usize>> {
        let polled = Pin::new(&mut self.inner).poll_write(cx, buf);
        self.check(cx, polled)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        let polled = Pin::new(&mut self.inner).poll_flush(cx);
        self.check(cx, polled)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// Accept errors that concern only the one connection.
fn is_per_connection(e: &std::io::Error) -> bool {
    use std::io::ErrorKind::{ConnectionAborted, ConnectionRefused, ConnectionReset};
    matches!(e.kind(), ConnectionAborted | ConnectionRefused | ConnectionReset)
}

/// Path of the unary ingest RPC.
const PUSH_CHUNK: &str = "/mantm.v1.Learner/PushChunk";
/// Path of the streaming ingest RPC.
const STREAM_CHUNKS: &str = "/mantm.v1.Learner/StreamChunks";

/// Wraps the `Learner` service: a `PushChunk` waits (up to `wait`) for one of `pushes` permits
/// before its body is read and decoded, and must then arrive whole and be answered within
/// `deadline` (`DEADLINE_EXCEEDED` otherwise: a client sending its body slowly cannot hold a
/// permit); a `StreamChunks` call holds one of `streams` permits for its life (none free:
/// refused at once). Either way a refusal is `RESOURCE_EXHAUSTED` with reason `INGEST_BUSY`,
/// and the actor retries.
#[derive(Clone)]
pub struct IngestLimit<S> {
    inner: S,
    pushes: Arc<Semaphore>,
    streams: Arc<Semaphore>,
    wait: Duration,
    deadline: Duration,
}

impl<S> IngestLimit<S> {
    /// `pushes` unary and `streams` streaming ingest calls at once around `inner`.
    pub fn new(inner: S, (pushes, streams): (usize, usize), wait: Duration, deadline: Duration) -> Self {
        Self { inner, pushes: Arc::new(Semaphore::new(pushes.max(1))), streams: Arc::new(Semaphore::new(streams.max(1))), wait, deadline }
    }
}

impl<S: NamedService> NamedService for IngestLimit<S> {
    const NAME: &'static str = S::NAME;
}

/// The refusal of an ingest call for which no permit came.
fn busy(what: &str) -> http::Response<Body> {
    metrics::counter!("mantm_chunks_rejected_total", "reason" => "ingest_busy").increment(1);
    tracing::warn!(what, "ingest at capacity; call refused");
    Refusal::Busy.status(format!("the learner is receiving as many {what} as it takes at once: retry in a moment")).into_http()
}

impl<S> tower_service::Service<http::Request<Body>> for IngestLimit<S>
where
    S: tower_service::Service<http::Request<Body>, Response = http::Response<Body>, Error = Infallible> + Clone + Send + 'static,
    S::Future: Send + 'static,
{
    type Response = http::Response<Body>;
    type Error = Infallible;
    type Future = Pin<Box<dyn Future<Output = Result<http::Response<Body>, Infallible>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Infallible>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: http::Request<Body>) -> Self::Future {
        // The inner service was made ready for this call; a clone takes its place.
        let clone = self.inner.clone();
        let mut inner = std::mem::replace(&mut self.inner, clone);
        let path = request.uri().path();
        let (pushes, streams, wait, deadline) = (self.pushes.clone(), self.streams.clone(), self.wait, self.deadline);
        let kind = if path == PUSH_CHUNK { Some(true) } else if path == STREAM_CHUNKS { Some(false) } else { None };
        Box::pin(async move {
            let permit = match kind {
                None => None,
                Some(true) => match tokio::time::timeout(wait, pushes.acquire_owned()).await {
                    Ok(Ok(p)) => Some(p),
                    _ => return Ok(busy("pushes")),
                },
                Some(false) => match streams.try_acquire_owned() {
                    Ok(p) => Some(p),
                    Err(_) => return Ok(busy("chunk streams")),
                },
            };
            let response = if kind == Some(true) {
                // Dropping the call on time-out releases its sequence reservation too.
                match tokio::time::timeout(deadline, inner.call(request)).await {
                    Ok(r) => r,
                    Err(_) => {
                        metrics::counter!("mantm_chunks_rejected_total", "reason" => "push_deadline").increment(1);
                        Ok(tonic::Status::deadline_exceeded(format!("the chunk did not arrive whole within {} ms", deadline.as_millis())).into_http())
                    }
                }
            } else {
                inner.call(request).await
            };
            drop(permit);
            response
        })
    }
}
