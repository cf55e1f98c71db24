//! Who may talk to the server. Any web page the user opens can send requests to 127.0.0.1, so:
//! - a request whose `Host` is not an address the server answers to (DNS rebinding: a foreign
//!   name resolving to 127.0.0.1) is refused with 421;
//! - a state-changing request (anything but GET and HEAD) must carry `Content-Type:
//!   application/json` (415 otherwise: a cross-origin "simple" request cannot), an `Origin` that
//!   is the server's own or none (403), and the server's token in [`TOKEN_HEADER`] (403), which
//!   only pages served by the server itself can read.
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::json;
use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;

/// The request header that carries the server's token.
pub const TOKEN_HEADER: &str = "x-planeforge-token";

/// The addresses the server answers to and its token.
#[derive(Clone, Debug)]
pub struct Guard {
    /// `host:port` forms accepted in `Host` (lower case).
    hosts: Vec<String>,
    port: u16,
    /// Bound to every interface: any IP literal with the right port is accepted (a rebinding
    /// attack needs a name).
    any_ip: bool,
    token: String,
}

impl Guard {
    /// The guard of a server bound to `addr` with `token`.
    pub fn new(addr: SocketAddr, token: &str) -> Guard {
        let port = addr.port();
        let mut hosts = vec![format!("127.0.0.1:{port}"), format!("localhost:{port}"), format!("[::1]:{port}")];
        let ip = addr.ip();
        if !ip.is_unspecified() {
            hosts.push(host_port(ip, port));
        }
        Guard { hosts, port, any_ip: ip.is_unspecified(), token: token.to_string() }
    }

    /// Whether `host` (a `Host` header value) names this server.
    pub fn host_allowed(&self, host: &str) -> bool {
        let host = host.trim().to_ascii_lowercase();
        if self.hosts.contains(&host) {
            return true;
        }
        if self.any_ip {
            if let Some((h, p)) = host.rsplit_once(':') {
                let h = h.trim_start_matches('[').trim_end_matches(']');
                return p.parse() == Ok(self.port) && h.parse::<IpAddr>().is_ok();
            }
        }
        false
    }

    /// Whether `origin` (an `Origin` header value) is a page of this server.
    pub fn origin_allowed(&self, origin: &str) -> bool {
        origin.trim().to_ascii_lowercase().strip_prefix("http://").is_some_and(|h| self.host_allowed(h))
    }

    pub fn token(&self) -> &str {
        &self.token
    }

    /// The refusal for a request, None when it may go on.
    pub fn check(&self, method: &Method, headers: &HeaderMap, authority: Option<&str>) -> Option<Response> {
        let host = headers.get(header::HOST).and_then(|v| v.to_str().ok()).or(authority);
        match host {
            Some(h) if self.host_allowed(h) => {}
            Some(h) => {
                return Some(refuse(
                    StatusCode::MISDIRECTED_REQUEST,
                    format!("this server does not answer to Host {h:?}; open it as http://127.0.0.1:{}/", self.port),
                ))
            }
            None => return Some(refuse(StatusCode::MISDIRECTED_REQUEST, "the request names no Host")),
        }
        if *method == Method::GET || *method == Method::HEAD {
            return None;
        }
        if let Some(origin) = headers.get(header::ORIGIN) {
            let o = origin.to_str().unwrap_or("");
            if !self.origin_allowed(o) {
                return Some(refuse(
                    StatusCode::FORBIDDEN,
                    format!("requests from {o:?} may not change this project; use the UI this server serves"),
                ));
            }
        }
        let json = headers
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.split(';').next())
            .is_some_and(|t| t.trim().eq_ignore_ascii_case("application/json"));
        if !json {
            return Some(refuse(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "requests that change the project must be sent as Content-Type: application/json",
            ));
        }
        let token = headers.get(TOKEN_HEADER).map(|v| v.as_bytes()).unwrap_or(b"");
        if !same(token, self.token.as_bytes()) {
            return Some(refuse(
                StatusCode::FORBIDDEN,
                format!(
                    "missing or wrong {TOKEN_HEADER} header: the UI sends the token of the page it was served in \
                     (<meta name=\"planeforge-token\">)"
                ),
            ));
        }
        None
    }
}

fn host_port(ip: IpAddr, port: u16) -> String {
    match ip {
        IpAddr::V4(v4) => format!("{v4}:{port}"),
        IpAddr::V6(v6) => format!("[{v6}]:{port}"),
    }
}

/// Comparison whose time does not depend on where the first difference is.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

fn refuse(status: StatusCode, message: impl Into<String>) -> Response {
    (status, Json(json!({ "error": message.into() }))).into_response()
}

/// The middleware: every request passes [`Guard::check`] before any route sees it.
pub async fn layer(State(guard): State<Arc<Guard>>, request: Request, next: Next) -> Response {
    let authority = request.uri().authority().map(|a| a.as_str().to_string());
    if let Some(refusal) = guard.check(request.method(), request.headers(), authority.as_deref()) {
        return refusal;
    }
    next.run(request).await
}

/// A fresh random token (128 bits from the operating system's generator, hex).
pub fn new_token() -> String {
    use rand::Rng;
    let bytes: [u8; 16] = rand::rng().random();
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hosts_and_origins() {
        let g = Guard::new("127.0.0.1:8080".parse().unwrap(), "t");
        assert!(g.host_allowed("127.0.0.1:8080") && g.host_allowed("LOCALHOST:8080") && g.host_allowed("[::1]:8080"));
        assert!(!g.host_allowed("evil.example:8080") && !g.host_allowed("127.0.0.1:8081"));
        assert!(!g.host_allowed("192.168.1.2:8080") && !g.host_allowed("127.0.0.1"));
        assert!(g.origin_allowed("http://localhost:8080") && !g.origin_allowed("http://evil.example"));
        assert!(!g.origin_allowed("null") && !g.origin_allowed("https://127.0.0.1:8080"));
        let any = Guard::new("0.0.0.0:9000".parse().unwrap(), "t");
        assert!(any.host_allowed("192.168.1.2:9000") && any.host_allowed("[fe80::1]:9000"));
        assert!(!any.host_allowed("evil.example:9000") && !any.host_allowed("192.168.1.2:80"));
        assert!(same(b"abc", b"abc") && !same(b"abc", b"abd") && !same(b"abc", b"ab"));
    }
}
