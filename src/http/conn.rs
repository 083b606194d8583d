//! The connection's byte stream, with one rewrite: hyper answers a request it cannot parse (a bad
//! request line or header, a URI over 64 KiB, a header section over its buffer) by itself, with an
//! empty body, before any handler runs. Those answers are given the service's JSON error shape
//! here, so every error a client can get has it. A head is recognised as hyper's own by its status
//! (400, 414 or 431) together with `content-length: 0` — the service's own error answers always
//! carry a JSON body.

use crate::error::ErrorCode;
use std::io;
use std::pin::Pin;
use std::task::{Context, Poll};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// A TCP stream whose hyper-made error heads get JSON bodies.
pub(super) struct JsonErrors<S> {
    inner: S,
    /// A rewritten head being written: (bytes, written so far, length of the caller's buffer).
    pending: Option<(Vec<u8>, usize, usize)>,
}

impl<S> JsonErrors<S> {
    pub(super) fn new(inner: S) -> Self {
        JsonErrors { inner, pending: None }
    }
}

/// The code of a hyper-made error head, if `buf` is one.
fn hyper_error(buf: &[u8]) -> Option<(ErrorCode, &'static str)> {
    let head_end = buf.windows(4).position(|w| w == b"\r\n\r\n")?;
    // Only a head with nothing after it.
    if head_end + 4 != buf.len() || !buf.starts_with(b"HTTP/1.") {
        return None;
    }
    let head = std::str::from_utf8(&buf[..head_end]).ok()?.to_ascii_lowercase();
    if !head.lines().any(|l| l.trim() == "content-length: 0") {
        return None;
    }
    Some(match head.get(9..12)? {
        "400" => (
            ErrorCode::MalformedRequest,
            "the request could not be parsed as HTTP/1.1 (request line or header)",
        ),
        "414" => (ErrorCode::UriTooLong, "the request target is too long"),
        "431" => (
            ErrorCode::HeadersTooLarge,
            "the request's header section is too large (or has too many fields)",
        ),
        _ => return None,
    })
}

/// `buf`'s head with a JSON body for `code`.
fn with_body(buf: &[u8], code: ErrorCode, message: &str) -> Vec<u8> {
    let body = super::error::error_body(code, message, serde_json::Value::Null).to_string();
    let head = String::from_utf8_lossy(&buf[..buf.len() - 4]);
    let mut out = String::new();
    for line in head.split("\r\n") {
        if line.to_ascii_lowercase().starts_with("content-length:") {
            out += &format!(
                "content-length: {}\r\ncontent-type: application/json\r\n",
                body.len()
            );
        } else {
            out += line;
            out += "\r\n";
        }
    }
    out += "\r\n";
    out += &body;
    out.into_bytes()
}

impl<S: AsyncRead + Unpin> AsyncRead for JsonErrors<S> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl<S: AsyncWrite + Unpin> AsyncWrite for JsonErrors<S> {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        let this = &mut *self;
        if this.pending.is_none() {
            match hyper_error(buf) {
                Some((code, message)) => this.pending = Some((with_body(buf, code, message), 0, buf.len())),
                None => return Pin::new(&mut this.inner).poll_write(cx, buf),
            }
        }
        // Write the whole rewritten head before telling hyper its buffer went out.
        while let Some((bytes, done, orig)) = this.pending.as_mut() {
            if *done == bytes.len() {
                let n = *orig;
                this.pending = None;
                return Poll::Ready(Ok(n));
            }
            match Pin::new(&mut this.inner).poll_write(cx, &bytes[*done..]) {
                Poll::Ready(Ok(0)) => {
                    this.pending = None;
                    return Poll::Ready(Err(io::ErrorKind::WriteZero.into()));
                }
                Poll::Ready(Ok(n)) => *done += n,
                Poll::Ready(Err(e)) => {
                    this.pending = None;
                    return Poll::Ready(Err(e));
                }
                Poll::Pending => return Poll::Pending,
            }
        }
        Poll::Ready(Ok(0))
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }

    // Not vectored: hyper then hands each head over in one buffer, where it can be recognised.
    fn is_write_vectored(&self) -> bool {
        false
    }
}

/// A request's client address (put into its extensions by the connection).
#[derive(Debug, Clone, Copy)]
pub(super) struct Peer(pub std::net::IpAddr);
