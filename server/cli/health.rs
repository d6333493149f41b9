//! `tracksight health`: asks a running server `GET /api/health` over plain HTTP/1.1 on a
//! blocking socket (a container's HEALTHCHECK runs it every few seconds: no runtime, no
//! HTTP client library for one request to loopback).

use super::Fail;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

pub fn run(args: &crate::config::HealthArgs) -> Result<(), Fail> {
    if !(args.timeout.is_finite() && args.timeout > 0.0 && args.timeout <= 600.0) {
        return Err(Fail::Usage(format!(
            "--timeout {}: expected seconds between 0 and 600",
            args.timeout
        )));
    }
    let addr = asked(args.bind);
    let timeout = Duration::from_secs_f64(args.timeout);
    let (status, body) =
        get(addr, "/api/health", timeout).map_err(|e| Fail::failed(format!("{addr}: {e}")))?;
    println!("{}", body.trim_end());
    if status == 200 {
        Ok(())
    } else {
        Err(Fail::failed(format!(
            "{addr} answers {status}: not healthy"
        )))
    }
}

/// Where to ask a server listening on `bind`: an all-interfaces address on loopback.
fn asked(bind: SocketAddr) -> SocketAddr {
    let mut a = bind;
    if a.ip().is_unspecified() {
        a.set_ip(match a {
            SocketAddr::V4(_) => std::net::Ipv4Addr::LOCALHOST.into(),
            SocketAddr::V6(_) => std::net::Ipv6Addr::LOCALHOST.into(),
        });
    }
    a
}

/// One GET: the status code and the body.
fn get(addr: SocketAddr, path: &str, timeout: Duration) -> std::io::Result<(u16, String)> {
    let mut s = TcpStream::connect_timeout(&addr, timeout)?;
    s.set_read_timeout(Some(timeout))?;
    s.set_write_timeout(Some(timeout))?;
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nAccept: application/json\r\n\r\n"
    )?;
    let mut reply = Vec::new();
    // Bounded: a health answer is small.
    s.take(1 << 20).read_to_end(&mut reply)?;
    let bad = || std::io::Error::new(std::io::ErrorKind::InvalidData, "not an HTTP answer");
    let split = memchr::memmem::find(&reply, b"\r\n\r\n").ok_or_else(bad)?;
    let head = String::from_utf8_lossy(&reply[..split]);
    let body = &reply[split + 4..];
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .ok_or_else(bad)?;
    let chunked = head.lines().any(|l| {
        let l = l.to_ascii_lowercase();
        l.starts_with("transfer-encoding:") && l.contains("chunked")
    });
    let body = if chunked {
        unchunk(body)
    } else {
        body.to_vec()
    };
    Ok((status, String::from_utf8_lossy(&body).into_owned()))
}

/// The body of a chunked answer (as far as it is well formed).
fn unchunk(mut body: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    while let Some(eol) = memchr::memmem::find(body, b"\r\n") {
        let size = std::str::from_utf8(&body[..eol]).unwrap_or("");
        let Ok(n) = usize::from_str_radix(size.trim(), 16) else {
            break;
        };
        let Some(chunk) = body.get(eol + 2..eol + 2 + n) else {
            break;
        };
        if n == 0 {
            break;
        }
        out.extend_from_slice(chunk);
        body = &body[eol + 2 + n..];
        body = body.strip_prefix(b"\r\n").unwrap_or(body);
    }
    out
}

#[cfg(test)]
mod tests;
