//! What the load examples share: one HTTP/1.1 request on a keep-alive connection.

use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

/// The most one read of a response body takes (bytes).
const READ_CHUNK_BYTES: usize = 64 * 1024;

/// One request on a keep-alive connection: the status and the body.
pub async fn exchange(
    conn: &mut BufReader<TcpStream>,
    method: &str,
    path: &str,
    body: Option<&str>,
) -> std::io::Result<(u16, Vec<u8>)> {
    let request = match body {
        Some(b) => format!(
            "{method} {path} HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{b}",
            b.len()
        ),
        None => format!("{method} {path} HTTP/1.1\r\nHost: x\r\n\r\n"),
    };
    conn.get_mut().write_all(request.as_bytes()).await?;
    let mut line = String::new();
    conn.read_line(&mut line).await?;
    let status = line
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| std::io::Error::other(format!("bad status line `{line}`")))?;
    let mut length = 0usize;
    loop {
        line.clear();
        conn.read_line(&mut line).await?;
        if line == "\r\n" || line.is_empty() {
            break;
        }
        if let Some((k, v)) = line.split_once(':')
            && k.eq_ignore_ascii_case("content-length")
        {
            length = v.trim().parse().map_err(std::io::Error::other)?;
        }
    }
    // Read as a typical client does, a bounded buffer at a time (curl reads 16 KiB, hyper at
    // most 400 KiB): one read of a whole multi-megabyte body is one long copy in the kernel,
    // which on this machine would delay the control loops it is run beside, a cost of the
    // measuring client's own and not of the server.
    let mut out = vec![0; length];
    for chunk in out.chunks_mut(READ_CHUNK_BYTES) {
        conn.read_exact(chunk).await?;
    }
    Ok((status, out))
}
