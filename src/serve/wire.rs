//! The connection's byte stream, with hyper's own error replies made problem documents.
//!
//! When hyper cannot parse a request (a malformed request line, a header over the size limit,
//! an unsupported version) it answers by itself — `400`, `431`, `414`, `505` with an empty
//! body — before any handler runs. [`ProblemIo`] sits between hyper and the socket and
//! rewrites exactly those replies (a `4xx`/`5xx` head with `content-length: 0` and no
//! `content-type`, which no handler of ours produces: every error of ours is a problem
//! document) into an `application/problem+json` one with the same status. Everything else
//! passes through untouched.

use std::io;
use std::pin::Pin;
use std::task::{Context, Poll};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// A stream whose bare hyper error replies become problem documents (module docs).
pub struct ProblemIo<T> {
    inner: T,
    /// A replacement being written, how much of it is out, and how many bytes of the caller's
    /// buffer it stands for.
    pending: Option<(Vec<u8>, usize, usize)>,
}

impl<T> ProblemIo<T> {
    pub fn new(inner: T) -> ProblemIo<T> {
        ProblemIo {
            inner,
            pending: None,
        }
    }
}

/// The problem-document reply for `buf` if it starts with a bare error head (module docs), and
/// the length of that head.
pub fn replacement(buf: &[u8]) -> Option<(Vec<u8>, usize)> {
    if !(buf.starts_with(b"HTTP/1.1 4") || buf.starts_with(b"HTTP/1.1 5")) {
        return None;
    }
    let end = buf.windows(4).position(|w| w == b"\r\n\r\n")? + 4;
    let head = std::str::from_utf8(&buf[..end]).ok()?;
    let lower = head.to_ascii_lowercase();
    if lower.contains("\r\ncontent-type:") || !lower.contains("\r\ncontent-length: 0\r\n") {
        return None;
    }
    let status_line = head.lines().next()?;
    let mut parts = status_line.splitn(3, ' ');
    let (_, status, title) = (
        parts.next()?,
        parts.next()?,
        parts.next().unwrap_or("Error"),
    );
    let status: u16 = status.parse().ok()?;
    let detail = match status {
        431 => "the request's headers are over the size limit",
        414 => "the request's URI is too long",
        505 => "only HTTP/1.1 (and 1.0) are supported",
        _ => "the request could not be parsed as HTTP",
    };
    let body = serde_json::json!({
        "type": "urn:armplan:problem:invalid_request",
        "title": title,
        "status": status,
        "detail": detail,
        "code": "INVALID_REQUEST",
    })
    .to_string();
    let reply = format!(
        "{status_line}\r\ncontent-type: application/problem+json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    Some((reply.into_bytes(), end))
}

impl<T: AsyncRead + Unpin> AsyncRead for ProblemIo<T> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for ProblemIo<T> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = &mut *self;
        if this.pending.is_none() {
            match replacement(buf) {
                Some((reply, stands_for)) => this.pending = Some((reply, 0, stands_for)),
                None => return Pin::new(&mut this.inner).poll_write(cx, buf),
            }
        }
        // Write the whole replacement, then report the original head as written.
        while let Some((reply, written, stands_for)) = &mut this.pending {
            if *written == reply.len() {
                let n = *stands_for;
                this.pending = None;
                return Poll::Ready(Ok(n));
            }
            match Pin::new(&mut this.inner).poll_write(cx, &reply[*written..]) {
                Poll::Ready(Ok(0)) => {
                    return Poll::Ready(Err(io::Error::from(io::ErrorKind::WriteZero)));
                }
                Poll::Ready(Ok(n)) => *written += n,
                Poll::Ready(Err(e)) => return Poll::Ready(Err(e)),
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_bare_error_heads_are_replaced() {
        let bare =
            b"HTTP/1.1 431 Request Header Fields Too Large\r\ncontent-length: 0\r\ndate: x\r\n\r\n";
        let (reply, n) = replacement(bare).expect("replaced");
        assert_eq!(n, bare.len());
        let text = String::from_utf8(reply).expect("utf-8");
        assert!(text.starts_with("HTTP/1.1 431 Request Header Fields Too Large\r\n"));
        assert!(text.contains("content-type: application/problem+json"));
        let body = text.split("\r\n\r\n").nth(1).expect("body");
        let v: serde_json::Value = serde_json::from_str(body).expect("JSON");
        assert_eq!(v["status"], 431);
        assert_eq!(v["code"], "INVALID_REQUEST");
        // Ours (a problem document), successes and partial heads pass through.
        assert!(replacement(b"HTTP/1.1 404 Not Found\r\ncontent-type: application/problem+json\r\ncontent-length: 0\r\n\r\n").is_none());
        assert!(replacement(b"HTTP/1.1 200 OK\r\ncontent-length: 0\r\n\r\n").is_none());
        assert!(replacement(b"HTTP/1.1 400 Bad Request\r\ncontent-len").is_none());
        assert!(replacement(b"{\"HTTP/1.1 400\"}").is_none());
    }
}
