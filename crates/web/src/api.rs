//! Routes. Frames are addressed by stem and looked up in the scene; anything else is 404. Every
//! request first passes the [`Guard`](crate::guard::Guard) (Host, Origin, Content-Type, token).
use crate::assets::{content_type, Ui};
use crate::assist::{FitAnswer, FitPrompt, PlaneRegions, Stroke};
use crate::guard::Guard;
use crate::project::{Project, PutError, REVIEW_STATES};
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
        .route("/api/frames/{stem}/fits", get(fits))
        .route("/api/frames/{stem}/propose", post(propose))
        .route("/api/frames/{stem}/paint", post(paint))
        .route("/api/frames/{stem}/thumb.jpg", get(thumb))
        .route("/api/frames/{stem}/depth.f32", get(depth_values))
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
        "maps": p.map_availability(),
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
    match blocking(move || p.planes_with_fits()).await {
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
    tokio::task::spawn_blocking(move || warm.warm(i));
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
            let fits = blocking(move || p3.plane_fits(i)).await.map(|f| (*f).clone()).unwrap_or_default();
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

#[derive(Deserialize)]
struct FitRequest {
    /// Image pixel (x, y) to grow a plane from.
    seed: Option<[f64; 2]>,
    /// Further clicks (image pixels) on the seed's plane: grown from or flooded in …
    #[serde(default)]
    positive: Vec<[f64; 2]>,
    /// … and parts to take away.
    #[serde(default)]
    negative: Vec<[f64; 2]>,
    /// Refine the region at image edges (default true).
    refine: Option<bool>,
    #[serde(default)]
    regions: Vec<Vec<[f64; 2]>>,
    #[serde(default)]
    holes: Vec<Vec<[f64; 2]>>,
}

/// Clicks per request, at most.
const MAX_CLICKS: usize = 64;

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
        if let Some(seed) = req.seed {
            if req.positive.len() + req.negative.len() > MAX_CLICKS {
                return Ok(Err(format!("at most {MAX_CLICKS} clicks")));
            }
            let prompt =
                FitPrompt { seed, positive: req.positive, negative: req.negative, refine: req.refine.unwrap_or(true) };
            Ok(p.fit_prompted(i, &prompt)?.ok_or_else(|| "no plane grows from this pixel".to_string()))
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

#[derive(Deserialize, Default)]
struct ProposeRequest {
    max_planes: Option<usize>,
    /// The frame's labelled planes (as drawn, saved or not): proposals skip their pixels and say
    /// which of them they continue.
    #[serde(default)]
    planes: Vec<PlaneRegions>,
    refine: Option<bool>,
}

async fn propose(State(p): State<Shared>, Path(stem): Path<String>, body: Bytes) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    let req: ProposeRequest = if body.is_empty() {
        ProposeRequest::default()
    } else {
        match parse(&body) {
            Ok(r) => r,
            Err(r) => return r,
        }
    };
    let n = req.max_planes.unwrap_or(6).clamp(1, 32);
    let refine = req.refine.unwrap_or(true);
    let regions: Vec<_> = req.planes.iter().flat_map(|q| q.regions.iter().cloned()).collect();
    let holes: Vec<_> = req.planes.iter().flat_map(|q| q.holes.iter().cloned()).collect();
    if let Err(m) = crate::project::check_polygon_limits(&regions, &holes) {
        return error(StatusCode::UNPROCESSABLE_ENTITY, m);
    }
    match blocking(move || p.propose_with(i, n, &req.planes, refine)).await {
        Ok(Ok(list)) => Json(json!({ "planes": list })).into_response(),
        Ok(Err(e)) => error(StatusCode::UNPROCESSABLE_ENTITY, e.to_string()),
        Err(r) => r,
    }
}

async fn fits(State(p): State<Shared>, Path(stem): Path<String>) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    match blocking(move || p.plane_fits(i)).await {
        Ok(list) => Json(json!({ "fits": *list })).into_response(),
        Err(r) => r,
    }
}

#[derive(Deserialize)]
struct PaintRequest {
    #[serde(default)]
    regions: Vec<Vec<[f64; 2]>>,
    #[serde(default)]
    holes: Vec<Vec<[f64; 2]>>,
    strokes: Vec<Stroke>,
}

/// Strokes per request and points per stroke, at most.
const MAX_STROKES: usize = 256;
const MAX_STROKE_POINTS: usize = 4096;

async fn paint(State(p): State<Shared>, Path(stem): Path<String>, body: Bytes) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    let req: PaintRequest = match parse(&body) {
        Ok(r) => r,
        Err(r) => return r,
    };
    if req.strokes.len() > MAX_STROKES || req.strokes.iter().any(|s| s.points.len() > MAX_STROKE_POINTS) {
        return error(StatusCode::BAD_REQUEST, format!("at most {MAX_STROKES} strokes of {MAX_STROKE_POINTS} points"));
    }
    if let Err(m) = crate::project::check_polygon_limits(&req.regions, &req.holes) {
        return error(StatusCode::UNPROCESSABLE_ENTITY, m);
    }
    match blocking(move || p.paint(i, req.regions, req.holes, &req.strokes)).await {
        Ok(out) => Json(out).into_response(),
        Err(r) => r,
    }
}

async fn thumb(State(p): State<Shared>, Path(stem): Path<String>) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    match blocking(move || p.thumbnail(i)).await {
        Ok(Ok(bytes)) => {
            ([(header::CONTENT_TYPE, "image/jpeg"), (header::CACHE_CONTROL, "max-age=3600")], (*bytes).clone())
                .into_response()
        }
        Ok(Err(e)) => error(StatusCode::NOT_FOUND, e.to_string()),
        Err(r) => r,
    }
}

/// The depth (metres, 0 = none) of the maps proposals grow in, as little-endian f32 rows; the
/// size in `X-Width` and `X-Height`. For the value under the cursor.
async fn depth_values(State(p): State<Shared>, Path(stem): Path<String>) -> Response {
    let i = match frame(&p, &stem) {
        Ok(i) => i,
        Err(r) => return r,
    };
    let res = blocking(move || -> anyhow::Result<Option<(usize, usize, Vec<u8>)>> {
        let Some(maps) = p.proposal_maps(i)? else { return Ok(None) };
        let (w, h) = (maps.width(), maps.height());
        let mut out = Vec::with_capacity(4 * w * h);
        for r in 0..h {
            for c in 0..w {
                let z = maps.depth.depth(r, c);
                out.extend_from_slice(&(if z.is_finite() && z > 0.0 { z } else { 0.0 }).to_le_bytes());
            }
        }
        Ok(Some((w, h, out)))
    })
    .await;
    match res {
        Ok(Ok(Some((w, h, bytes)))) => (
            [
                (header::CONTENT_TYPE, "application/octet-stream".to_string()),
                (header::HeaderName::from_static("x-width"), w.to_string()),
                (header::HeaderName::from_static("x-height"), h.to_string()),
            ],
            bytes,
        )
            .into_response(),
        Ok(Ok(None)) => error(StatusCode::NOT_FOUND, "the frame has no depth map"),
        Ok(Err(e)) => internal(e),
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
    let res = blocking(move || -> anyhow::Result<Option<(Vec<u8>, Option<(f32, f32)>)>> {
        let Some(maps) = p.maps(i)? else { return Ok(None) };
        let (img, range) = if normals {
            match &maps.normals {
                Some(n) => (render::normals_overlay(n), None),
                None => return Ok(None),
            }
        } else {
            let (img, lo, hi) = render::depth_overlay(&maps.depth);
            (img, Some((lo, hi)))
        };
        Ok(Some((render::png(&img)?, range)))
    })
    .await;
    match res {
        Ok(Ok(Some((b, range)))) => {
            let mut r = png_response(Ok(b));
            if let Some((lo, hi)) = range {
                if let Ok(v) = header::HeaderValue::from_str(&format!("{lo:.3} {hi:.3}")) {
                    r.headers_mut().insert(header::HeaderName::from_static("x-depth-range"), v);
                }
            }
            r
        }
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
