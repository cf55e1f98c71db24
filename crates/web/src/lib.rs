//! The labelling and review server behind `planeforge label PROJECT`: a JSON API over the
//! project's label files, review states and propagation output, plus the browser UI embedded in
//! the binary. Every file it touches is named by a frame of the scene, never by a request path;
//! every request passes the [`guard`] (Host, Origin, Content-Type, token) and the size caps.
pub mod api;
pub mod assets;
pub mod coarse;
pub mod guard;
pub mod project;
pub mod render;

use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use planeforge_core::project::Overrides;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

pub use project::Project;

/// Largest request body accepted (a label file with many polygons fits easily); larger → 413.
pub const MAX_BODY_BYTES: usize = 4 * 1024 * 1024;
/// A client that has not sent a request's whole header within this time is disconnected.
pub const HEADER_READ_TIMEOUT: Duration = Duration::from_secs(10);
/// Largest request head (request line and headers) read; larger → the connection is closed.
pub const MAX_HEAD_BYTES: usize = 64 * 1024;

/// Opens `project_dir` for serving, with the command's `--set` overrides.
pub fn open(project_dir: &Path, overrides: &Overrides) -> anyhow::Result<Arc<Project>> {
    Ok(Arc::new(Project::open(project_dir, overrides)?))
}

/// Serves `project` on `listener` until `shutdown` resolves. Requests must name the listener's
/// address in `Host` (see [`guard`]).
pub async fn serve(
    project: Arc<Project>,
    listener: tokio::net::TcpListener,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let addr = listener.local_addr()?;
    let app = api::router(project.clone(), guard::Guard::new(addr, project.token()));
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let stream = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => stream,
                // Out of file descriptors and the like: wait instead of spinning or stopping.
                Err(_) => {
                    tokio::time::sleep(Duration::from_millis(20)).await;
                    continue;
                }
            },
            () = &mut shutdown => return Ok(()),
        };
        let service = TowerToHyperService::new(app.clone());
        tokio::spawn(async move {
            let mut http = hyper::server::conn::http1::Builder::new();
            http.timer(TokioTimer::new()).header_read_timeout(HEADER_READ_TIMEOUT).max_buf_size(MAX_HEAD_BYTES);
            let _ = http.serve_connection(TokioIo::new(stream), service).await;
        });
    }
}

/// Binds `addr`, calls `ready` with the bound address and the token, and serves until Ctrl-C.
pub fn run_blocking(
    project: Arc<Project>,
    addr: SocketAddr,
    ready: impl FnOnce(SocketAddr, &str),
) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(addr).await.map_err(|e| anyhow::anyhow!("binding {addr}: {e}"))?;
        ready(listener.local_addr()?, project.token());
        serve(project, listener, async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await
    })
}
