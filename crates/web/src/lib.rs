//! The labelling and review server behind `planeforge label PROJECT`: a JSON API over the
//! project's label files, review states and propagation output, plus the browser UI embedded in
//! the binary. Every file it touches is named by a frame of the scene, never by a request path.
pub mod api;
pub mod assets;
pub mod assist;
pub mod coarse;
pub mod project;
pub mod render;

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;

pub use project::Project;

/// Largest request body accepted (a label file with many polygons fits easily); larger → 413.
pub const MAX_BODY_BYTES: usize = 4 * 1024 * 1024;

/// Opens `project_dir` for serving.
pub fn open(project_dir: &Path) -> anyhow::Result<Arc<Project>> {
    Ok(Arc::new(Project::open(project_dir)?))
}

/// Serves `project` on `listener` until `shutdown` resolves.
pub async fn serve(
    project: Arc<Project>,
    listener: tokio::net::TcpListener,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let app = api::router(project);
    axum::serve(listener, app).with_graceful_shutdown(shutdown).await?;
    Ok(())
}

/// Binds `addr`, calls `ready` with the bound address, and serves until Ctrl-C.
pub fn run_blocking(project: Arc<Project>, addr: SocketAddr, ready: impl FnOnce(SocketAddr)) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(addr).await.map_err(|e| anyhow::anyhow!("binding {addr}: {e}"))?;
        ready(listener.local_addr()?);
        serve(project, listener, async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await
    })
}
