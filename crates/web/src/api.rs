//! Routes. Frames are addressed by stem and looked up in the scene; anything else is 404. Every
//! request first passes the [`Guard`](crate::guard::Guard) (Host, Origin, Content-Type, token).
use crate::assets::{content_type, Ui};
use crate::guard::Guard;
use crate::project::{FitAnswer, Project, PutError, REVIEW_STATES};
use crate::render;
use axum::body::{Body, Bytes};
use axum::extract::{DefaultBodyLimit, Path, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use axum::{Json, Router};
use serde::Deserialize;
use serde_json::json;
use std::sync::Arc;

type Shared = Arc<Project>;

pub fn router(project: Shared, guard: Guard) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/ui/{file}", get(ui_file))
        .route("/api/project", get(project_info))
        .route("/api/frames", get(frames))
        .route("/api/planes", get(planes))
        .route("/api/frames/{stem}/image", get(image))
        .route("/api/frames/{stem}/labels", get(get_labels).put(put_labels))
        .route("/api/frames/{stem}/fit", post(fit))
        .route("/api/frames/{stem}/propose", post(propose))
        .route("/api/frames/{stem}/propagate", post(propagate))
        .route("/api/frames/{stem}/overlay.png", get(overlay))
        .route("/api/frames/{stem}/quality", get(quality))
        .route("/api/frames/{stem}/propagated-labels", get(propagated_labels))
        .route("/api/frames/{stem}/depth.png", get(depth_png))
        .route("/api/frames/{stem}/normals.png", get(normals_png))
        .route("/api/frames/{stem}/review", put(set_review))
        .fallback(not_found)
        .layer(DefaultBodyLimit::max(crate::MAX_BODY_BYTES))
        .layer(axum::middleware::from_fn_with_state(Arc::new(guard), crate::guard::layer))
        .with_state(project)
}

fn error(status: StatusCode, message: impl Into<String>) -> Response {
    (status, Json(json!({ "error": message.into() }))).into_response()
}

fn internal(e: impl std::fmt::Display) -> Response {
    error(StatusCode::INTERNAL_SERVER_ERROR, e.to_string())
}

async fn not_found() -> Response {
    error(StatusCode::NOT_FOUND, "not found")
}

fn frame(p: &Project, stem: &str) -> Result<usize, Response> {
    p.find(stem).ok_or_else(|| error(StatusCode::NOT_FOUND, format!("no frame named {stem:?}")))
}

/// Runs blocking project work off the async threads.
async fn blocking<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> Result<T, Response> {
    tokio::task::spawn_blocking(f).await.map_err(internal)
}

fn embedded(name: &str) -> Response {
    match Ui::get(name) {
        Some(file) => ([(header::CONTENT_TYPE, content_type(name)), (header::CACHE_CONTROL, "no-cache")], file.data)
            .into_response(),
        None => error(StatusCode::NOT_FOUND, "not found"),
    }
}

/// The UI page with the server's token in `<meta name="planeforge-token">` (only pages of this
/// server can read it: other origins cannot read the response, other Hosts are refused).
async fn index(State(p): State<Shared>) -> Response {
    let Some(file) = Ui::get("index.html") else { return error(StatusCode::NOT_FOUND, "not found") };
    let page = String::from_utf8_lossy(&file.data).replace(
        r#"<meta name="planeforge-token" content="">"#,
        &format!(r#"<meta name="planeforge-token" content="{}">"#, p.token()),
    );
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
            (header::X_FRAME_OPTIONS, "DENY"),
        ],
        page,
    )
        .into_response()
}

async fn ui_file(Path(file): Path<String>) -> Response {
    embedded(&file)
}

async fn project_info(State(p): State<Shared>) -> Response {
    let keys = p.keys();
    let (mpu, scale_source, unresolved) = match &keys.scale {
        planeforge_core::project::ScaleState::Resolved(m) => (Some(m.metres_per_unit), Some(m.source.clone()), None),
        planeforge_core::project::ScaleState::Unresolved(why) => (None, None, Some(why.clone())),
    };
    let review_error = p.read_review().err().map(|e| format!("{e:#}"));
    Json(json!({
        "project": p.settings().project_dir.file_name().map(|n| n.to_string_lossy().into_owned()),
        "frames": p.scene().frames.len(),
        "key_spacing": p.key_spacing(),
        "ahead": p.settings().propagate.ahead,
        "behind": p.settings().propagate.behind,
        "metres_per_unit": mpu,
        "scale_source": scale_source,
        "scale_unresolved": unresolved,
        "review_error": review_error,
        "label_notes": keys.notes.iter().map(|m| m.to_string()).collect::<Vec<_>>(),
    }))
    .into_response()
}

async fn frames(State(p): State<Shared>) -> Response {
    match blocking(move || p.frames()).await {
        Ok(f) => Json(f).into_response(),
        Err(r) => r,
    }
}

async fn planes(State(p): State<Shared>) -> Response {
    match blocking(move || p.planes()).await {
        Ok(list) => Json(list).into_response(),
        Err(r) => r,
    }
}

async fn image(State(p): State<Shared>, Path(stem): Path<String>) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    let path = match p.image_path(i) {
        Ok(path) => path,
        Err(e) => return error(StatusCode::FORBIDDEN, format!("{e:#}")),
    };
    match tokio::fs::read(&path).await {
        Ok(bytes) => {
            let ct = match path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref() {
                Some("png") => "image/png",
                Some("jpg") | Some("jpeg") => "image/jpeg",
                _ => "application/octet-stream",
            };
            ([(header::CONTENT_TYPE, ct)], bytes).into_response()
        }
        Err(_) => error(StatusCode::NOT_FOUND, "image missing"),
    }
}

async fn get_labels(State(p): State<Shared>, Path(stem): Path<String>) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    // The UI loads a frame's labels when the frame is opened: read its maps now, so that the
    // first click-to-fit on it does not wait for them.
    let warm = p.clone();
    tokio::task::spawn_blocking(move || {
        let _ = warm.proposal_maps(i);
    });
    match p.read_labels(i) {
        Ok((Some(bytes), tag)) => {
            ([(header::CONTENT_TYPE, "application/json"), (header::ETAG, tag.as_str())], bytes).into_response()
        }
        Ok((None, tag)) => match serde_json::to_vec(&p.empty_labels(i)) {
            Ok(bytes) => {
                ([(header::CONTENT_TYPE, "application/json"), (header::ETAG, tag.as_str())], bytes).into_response()
            }
            Err(e) => internal(e),
        },
        Err(e) => internal(e),
    }
}

async fn put_labels(State(p): State<Shared>, Path(stem): Path<String>, headers: HeaderMap, body: Bytes) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    let if_match = headers.get(header::IF_MATCH).and_then(|v| v.to_str().ok()).map(str::to_string);
    let p2 = p.clone();
    let res = match blocking(move || p2.put_labels(i, if_match.as_deref(), &body)).await {
        Ok(r) => r,
        Err(r) => return r,
    };
    match res {
        Ok(tag) => {
            // The saved planes' fits, for the UI's plane list.
            let p3 = p.clone();
            let fits = blocking(move || plane_fits(&p3, i)).await.unwrap_or_default();
            ([(header::ETAG, tag.as_str())], Json(json!({ "etag": tag, "fits": fits }))).into_response()
        }
        Err(PutError::Conflict(current)) => (
            StatusCode::CONFLICT,
            [(header::ETAG, current.as_str())],
            Json(json!({ "error": "the label file changed since it was loaded; reload it", "etag": current })),
        )
            .into_response(),
        Err(PutError::Bad(m)) => error(StatusCode::BAD_REQUEST, m),
        Err(PutError::TooLarge(m)) => error(StatusCode::UNPROCESSABLE_ENTITY, m),
        Err(PutError::Io(e)) => internal(e),
    }
}

fn plane_fits(p: &Project, i: usize) -> Vec<serde_json::Value> {
    let Ok((Some(bytes), _)) = p.read_labels(i) else { return Vec::new() };
    let Ok(file) = serde_json::from_slice(&bytes) else { return Vec::new() };
    planeforge_core::labels::raster::labelled_planes(&file)
        .into_iter()
        .map(|lp| match p.fit_polygons(i, lp.regions, lp.holes) {
            Ok(Ok(a)) => json!({ "plane_id": lp.plane_id, "class": lp.class, "fit": a }),
            Ok(Err(m)) => json!({ "plane_id": lp.plane_id, "class": lp.class, "error": m }),
            Err(e) => json!({ "plane_id": lp.plane_id, "class": lp.class, "error": e.to_string() }),
        })
        .collect()
}

#[derive(Deserialize)]
struct FitRequest {
    /// Image pixel (x, y) to grow a plane from.
    seed: Option<[f64; 2]>,
    #[serde(default)]
    regions: Vec<Vec<[f64; 2]>>,
    #[serde(default)]
    holes: Vec<Vec<[f64; 2]>>,
}

fn parse<T: serde::de::DeserializeOwned>(body: &[u8]) -> Result<T, Response> {
    serde_json::from_slice(body).map_err(|e| {
        error(StatusCode::BAD_REQUEST, format!("request body: {e} (line {}, column {})", e.line(), e.column()))
    })
}

async fn fit(State(p): State<Shared>, Path(stem): Path<String>, body: Bytes) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    let req: FitRequest = match parse(&body) {
        Ok(r) => r,
        Err(r) => return r,
    };
    if let Err(m) = crate::project::check_polygon_limits(&req.regions, &req.holes) {
        return error(StatusCode::UNPROCESSABLE_ENTITY, m);
    }
    let res = blocking(move || -> anyhow::Result<Result<FitAnswer, String>> {
        if let Some([x, y]) = req.seed {
            Ok(p.fit_seed(i, x, y)?.ok_or_else(|| "no plane grows from this pixel".to_string()))
        } else if !req.regions.is_empty() {
            p.fit_polygons(i, req.regions, req.holes)
        } else {
            Ok(Err("give a seed pixel or region polygons".to_string()))
        }
    })
    .await;
    match res {
        Ok(Ok(Ok(a))) => Json(a).into_response(),
        Ok(Ok(Err(m))) => error(StatusCode::UNPROCESSABLE_ENTITY, m),
        Ok(Err(e)) => error(StatusCode::UNPROCESSABLE_ENTITY, e.to_string()),
        Err(r) => r,
    }
}

#[derive(Deserialize)]
struct ProposeRequest {
    max_planes: Option<usize>,
}

async fn propose(State(p): State<Shared>, Path(stem): Path<String>, body: Bytes) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    let req: ProposeRequest = if body.is_empty() {
        ProposeRequest { max_planes: None }
    } else {
        match parse(&body) {
            Ok(r) => r,
            Err(r) => return r,
        }
    };
    let n = req.max_planes.unwrap_or(6).clamp(1, 32);
    match blocking(move || p.propose(i, n)).await {
        Ok(Ok(list)) => Json(json!({ "planes": list })).into_response(),
        Ok(Err(e)) => error(StatusCode::UNPROCESSABLE_ENTITY, e.to_string()),
        Err(r) => r,
    }
}

async fn propagate(State(p): State<Shared>, Path(stem): Path<String>) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    match blocking(move || p.propagate_from(i)).await {
        Ok(Ok(v)) => Json(v).into_response(),
        Ok(Err(e)) => error(StatusCode::UNPROCESSABLE_ENTITY, format!("{e:#}")),
        Err(r) => r,
    }
}

fn png_response(bytes: anyhow::Result<Vec<u8>>) -> Response {
    match bytes {
        Ok(b) => {
            ([(header::CONTENT_TYPE, "image/png"), (header::CACHE_CONTROL, "no-cache")], Body::from(b)).into_response()
        }
        Err(e) => internal(e),
    }
}

async fn overlay(State(p): State<Shared>, Path(stem): Path<String>) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    let res = blocking(move || -> Option<anyhow::Result<Vec<u8>>> {
        let img = image::open(p.segmentation_path(i)?).ok()?.to_luma8();
        let mut ids = vec![0u32];
        if let Some(q) = p.quality(i) {
            let mut by_label = vec![0u32; 256];
            for l in &q.labels {
                if (l.label as usize) < by_label.len() {
                    by_label[l.label as usize] = l.plane_id;
                }
            }
            ids = by_label;
        }
        Some(render::png(&render::labels_overlay(&img, &ids)))
    })
    .await;
    match res {
        Ok(Some(b)) => png_response(b),
        Ok(None) => error(StatusCode::NOT_FOUND, "the frame has not been propagated"),
        Err(r) => r,
    }
}

async fn quality(State(p): State<Shared>, Path(stem): Path<String>) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    match p.quality(i) {
        Some(q) => Json(q).into_response(),
        None => error(StatusCode::NOT_FOUND, "the frame has not been propagated"),
    }
}

async fn propagated_labels(State(p): State<Shared>, Path(stem): Path<String>) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    match blocking(move || p.propagated_labels(i)).await {
        Ok(Ok(Some(f))) => Json(f).into_response(),
        Ok(Ok(None)) => error(StatusCode::NOT_FOUND, "the frame has not been propagated"),
        Ok(Err(e)) => internal(e),
        Err(r) => r,
    }
}

async fn map_png(p: Shared, stem: String, normals: bool) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    let res = blocking(move || -> anyhow::Result<Option<Vec<u8>>> {
        let Some(maps) = p.maps(i)? else { return Ok(None) };
        let img = if normals {
            match &maps.normals {
                Some(n) => render::normals_overlay(n),
                None => return Ok(None),
            }
        } else {
            render::depth_overlay(&maps.depth)
        };
        Ok(Some(render::png(&img)?))
    })
    .await;
    match res {
        Ok(Ok(Some(b))) => png_response(Ok(b)),
        Ok(Ok(None)) => error(StatusCode::NOT_FOUND, "the frame has no such map"),
        Ok(Err(e)) => internal(e),
        Err(r) => r,
    }
}

async fn depth_png(State(p): State<Shared>, Path(stem): Path<String>) -> Response {
    map_png(p, stem, false).await
}

async fn normals_png(State(p): State<Shared>, Path(stem): Path<String>) -> Response {
    map_png(p, stem, true).await
}

#[derive(Deserialize)]
struct ReviewRequest {
    /// accepted | rejected | needs_review | null (clear)
    state: Option<String>,
}

async fn set_review(State(p): State<Shared>, Path(stem): Path<String>, body: Bytes) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    let req: ReviewRequest = match parse(&body) {
        Ok(r) => r,
        Err(r) => return r,
    };
    if let Some(s) = &req.state {
        if !REVIEW_STATES.contains(&s.as_str()) {
            return error(StatusCode::BAD_REQUEST, format!("state {s:?}: expected one of {REVIEW_STATES:?} or null"));
        }
    }
    if let Err(e) = p.read_review() {
        return error(StatusCode::CONFLICT, format!("{e:#}"));
    }
    match blocking(move || p.set_review(i, req.state.as_deref())).await {
        Ok(Ok(())) => Json(json!({ "ok": true })).into_response(),
        Ok(Err(e)) => internal(format!("{e:#}")),
        Err(r) => r,
    }
}
