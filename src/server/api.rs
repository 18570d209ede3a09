//! The routes: `/api/...` (token required) over the workspace, everything else the static page.
//!
//! | route | what |
//! |---|---|
//! | `GET /api/cases` | the cases, `[{"name", "created", "files": [{"name", "bytes"}]}]` |
//! | `POST /api/cases` `{"name"}` | creates a case folder (201; 409 if it exists) |
//! | `GET /api/cases/NAME` | one case |
//! | `PUT /api/cases/NAME/files/FILE` (raw body) | uploads a file into the case (size-limited, type-checked) |
//! | `POST /api/cases/NAME/check` (scenario JSON) | lays its threads in the case's model: `{"valid", "threads": [{"name", "valid", "error"}], "error", "warnings"}` |
//! | `GET /api/files/PATH` | a file of the workspace |
//! | `GET /api/jobs`, `POST /api/jobs` `{"kind", "case", ...}` | the jobs (`solve`, `train`, `fit`: fields in `jobs::JobSpec`); starts one (202) |
//! | `GET /api/jobs/ID` | a job's status |
//! | `GET /api/jobs/ID/events` | its status as server-sent events (`event: status`) until it ends |
//! | `POST /api/jobs/ID/cancel` | cancels it (202) |
//! | `GET /api/volumes/PATH` | a CT's grid (NIfTI, or a DICOM `.zip`, `.dcm` or folder): `{"dims", "spacing", "affine", "range"}` |
//! | `GET /api/slices/PATH?plane=axial&index=N&window=400&level=40` | one plane, 8-bit grey, top row first; `x-slice-width`, `x-slice-height`, `x-slice-count` headers |
//! | `GET /api/outline/MODEL?volume=CT&plane=axial&index=N` | the model's skin cut by that slice: `{"segments": [[u0, v0, u1, v1], ...]}` in slice pixels (v up) |
//! | `GET /api/surface/PATH` | the 3D skin of a model (`.json`), scan (`.obj`, `.stl`, `.ply`) or CT (`.nii[.gz]` or a DICOM `.zip`, -300 HU) in world mm: `{"source", "vertices", "positions", "triangles", "anterior", "superior"}` (`surface::SkinMesh`) |

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::SystemTime;

use axum::body::Body;
use axum::extract::{DefaultBodyLimit, Path as UrlPath, Query, Request, State};
use axum::http::{header, HeaderValue, Method, StatusCode, Uri};
use axum::middleware::{self, Next};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use axum::{Json, Router};
use futures_util::{Stream, StreamExt};
use serde::Deserialize;
use tokio::io::AsyncWriteExt;

use super::jobs::{JobSpec, JobStatus, Jobs};
use super::security::{is_plain_name, resolve_under, Guard};
use super::site::{mime_type, Site, CONTENT_SECURITY_POLICY};
use super::slices::{slice, SliceQuery, VolumeCache};
use super::uploads::check_type;

/// What every handler sees.
pub struct AppState {
    pub guard: Guard,
    pub site: Option<Site>,
    pub workspace: Option<Workspace>,
}

/// The workspace folder (canonical) and its jobs.
pub struct Workspace {
    pub root: PathBuf,
    pub jobs: Arc<Jobs>,
    /// The largest upload accepted, bytes.
    pub max_upload: u64,
    /// The CT the planning page is looking at.
    pub volumes: VolumeCache,
    /// The skin of the model outlined over it.
    pub skins: super::outline::SkinCache,
    /// The surface the page shows in 3D.
    pub surfaces: super::surface::SurfaceCache,
}

type Shared = Arc<AppState>;

/// An answer other than success: a status and a sentence saying what to do.
pub struct Refusal(StatusCode, String);

impl IntoResponse for Refusal {
    fn into_response(self) -> Response {
        (self.0, Json(serde_json::json!({ "error": self.1 }))).into_response()
    }
}

impl From<(StatusCode, String)> for Refusal {
    fn from((status, text): (StatusCode, String)) -> Self {
        Refusal(status, text)
    }
}

fn bad_request(error: crate::Error) -> Refusal {
    Refusal(StatusCode::BAD_REQUEST, error.to_string())
}

fn internal(error: impl std::fmt::Display) -> Refusal {
    Refusal(StatusCode::INTERNAL_SERVER_ERROR, error.to_string())
}

type Answer<T> = Result<T, Refusal>;

pub fn router(state: Shared) -> Router {
    let max_upload = state
        .workspace
        .as_ref()
        .map_or(0, |w| w.max_upload)
        .try_into()
        .unwrap_or(usize::MAX);
    Router::new()
        .route("/api/cases", get(list_cases).post(create_case))
        .route("/api/cases/{case}", get(show_case))
        .route(
            "/api/cases/{case}/files/{name}",
            put(upload)
                .post(upload)
                .layer(DefaultBodyLimit::max(max_upload)),
        )
        .route("/api/cases/{case}/check", post(check_placement))
        .route("/api/files/{*path}", get(workspace_file))
        .route("/api/volumes/{*path}", get(volume_info))
        .route("/api/slices/{*path}", get(volume_slice))
        .route("/api/outline/{*path}", get(model_outline))
        .route("/api/surface/{*path}", get(skin_surface))
        .route("/api/jobs", get(list_jobs).post(start_job))
        .route("/api/jobs/{id}", get(show_job))
        .route("/api/jobs/{id}/events", get(job_events))
        .route("/api/jobs/{id}/cancel", post(cancel_job))
        .route("/api/{*rest}", get(no_such_route).post(no_such_route))
        .fallback(static_file)
        .layer(middleware::from_fn_with_state(Arc::clone(&state), guard))
        .with_state(state)
}

/// Host and Origin on every request, the token under `/api/`; security headers on every answer.
async fn guard(State(state): State<Shared>, request: Request, next: Next) -> Response {
    let checked = state.guard.check_site(request.headers()).and_then(|()| {
        if request.uri().path().starts_with("/api/") {
            state.guard.check_token(request.headers())
        } else {
            Ok(())
        }
    });
    let is_api = request.uri().path().starts_with("/api/");
    let mut response = match checked {
        Ok(()) => next.run(request).await,
        Err(refusal) => Refusal::from(refusal).into_response(),
    };
    let headers = response.headers_mut();
    let fixed = [
        (header::CONTENT_SECURITY_POLICY, CONTENT_SECURITY_POLICY),
        (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        (header::REFERRER_POLICY, "no-referrer"),
        (
            header::HeaderName::from_static("cross-origin-resource-policy"),
            "same-origin",
        ),
        (
            header::CACHE_CONTROL,
            if is_api { "no-store" } else { "no-cache" },
        ),
    ];
    for (name, value) in fixed {
        headers.insert(name, HeaderValue::from_static(value));
    }
    response
}

fn workspace(state: &AppState) -> Answer<&Workspace> {
    state.workspace.as_ref().ok_or_else(|| {
        Refusal(
            StatusCode::NOT_FOUND,
            "no workspace: start the server with `facetwin serve --workspace DIR`".into(),
        )
    })
}

async fn no_such_route(uri: Uri) -> Refusal {
    Refusal(
        StatusCode::NOT_FOUND,
        format!(
            "{}: no such API route (see `facetwin serve --help`)",
            uri.path()
        ),
    )
}

// ---- cases -------------------------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NewCase {
    name: String,
}

async fn list_cases(State(state): State<Shared>) -> Answer<Json<Vec<serde_json::Value>>> {
    let root = workspace(&state)?.root.clone();
    let cases = tokio::task::spawn_blocking(move || read_cases(&root))
        .await
        .map_err(internal)?;
    Ok(Json(cases))
}

async fn create_case(
    State(state): State<Shared>,
    Json(new): Json<NewCase>,
) -> Answer<(StatusCode, Json<serde_json::Value>)> {
    let root = &workspace(&state)?.root;
    if !is_plain_name(&new.name) {
        return Err(Refusal(
            StatusCode::BAD_REQUEST,
            format!(
                "case name '{}': use 1 to 100 letters, digits, '-', '_' or '.' (not first)",
                new.name
            ),
        ));
    }
    let dir = root.join(&new.name);
    match std::fs::create_dir(&dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            return Err(Refusal(
                StatusCode::CONFLICT,
                format!("a case '{}' exists already", new.name),
            ))
        }
        Err(e) => return Err(internal(format!("{}: {e}", dir.display()))),
    }
    let meta = serde_json::json!({ "name": new.name, "created": unix_seconds() });
    crate::files::write_atomically(&dir.join("case.json"), meta.to_string().as_bytes())
        .map_err(internal)?;
    Ok((StatusCode::CREATED, Json(describe_case(&dir))))
}

async fn show_case(
    State(state): State<Shared>,
    UrlPath(case): UrlPath<String>,
) -> Answer<Json<serde_json::Value>> {
    let dir = case_dir(workspace(&state)?, &case)?;
    Ok(Json(describe_case(&dir)))
}

fn case_dir(workspace: &Workspace, case: &str) -> Answer<PathBuf> {
    let dir = workspace.root.join(case);
    if is_plain_name(case) && dir.join("case.json").is_file() {
        Ok(dir)
    } else {
        Err(Refusal(
            StatusCode::NOT_FOUND,
            format!("no case '{case}'; create it with POST /api/cases"),
        ))
    }
}

fn read_cases(root: &Path) -> Vec<serde_json::Value> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(root)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("case.json").is_file())
        .collect();
    dirs.sort();
    dirs.iter().map(|d| describe_case(d)).collect()
}

/// A case's metadata and its files (the top level of its folder; job results are listed by job).
fn describe_case(dir: &Path) -> serde_json::Value {
    let mut value: serde_json::Value = std::fs::read(dir.join("case.json"))
        .ok()
        .and_then(|t| serde_json::from_slice(&t).ok())
        .unwrap_or_else(|| serde_json::json!({}));
    let mut files: Vec<(String, u64)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let meta = e.metadata().ok()?;
            (meta.is_file() && !name.starts_with('.') && name != "case.json")
                .then_some((name, meta.len()))
        })
        .collect();
    files.sort();
    value["files"] = files
        .into_iter()
        .map(|(name, bytes)| serde_json::json!({ "name": name, "bytes": bytes }))
        .collect();
    value
}

/// `POST /api/cases/NAME/check`: the scenario in the body (its model named relative to the case
/// folder), each thread laid by the scenario stage; 200 with the verdict, 400 when the scenario
/// or its model cannot be read.
async fn check_placement(
    State(state): State<Shared>,
    UrlPath(case): UrlPath<String>,
    body: axum::body::Bytes,
) -> Answer<Json<super::placement::PlacementCheck>> {
    let dir = case_dir(workspace(&state)?, &case)?;
    let text = String::from_utf8(body.to_vec()).map_err(|_| {
        Refusal(
            StatusCode::BAD_REQUEST,
            "the scenario is not UTF-8 text".into(),
        )
    })?;
    let verdict = tokio::task::spawn_blocking(move || super::placement::check(&dir, &text))
        .await
        .map_err(internal)?
        .map_err(bad_request)?;
    Ok(Json(verdict))
}

// ---- files -------------------------------------------------------------------------------------

/// Streams the body to a hidden file in the case, checks size and type, then renames it.
async fn upload(
    State(state): State<Shared>,
    UrlPath((case, name)): UrlPath<(String, String)>,
    body: Body,
) -> Answer<(StatusCode, Json<serde_json::Value>)> {
    let space = workspace(&state)?;
    let dir = case_dir(space, &case)?;
    if !is_plain_name(&name) || name == "case.json" {
        return Err(Refusal(
            StatusCode::BAD_REQUEST,
            format!("file name '{name}': use letters, digits, '-', '_' and '.' (not first)"),
        ));
    }
    let temp = dir.join(format!(
        ".{name}.upload{}",
        super::security::random_suffix(6)
    ));
    let written = receive(body, &temp, space.max_upload).await;
    let checked = written.and_then(|size| {
        check_type(&name, &temp, size)
            .map(|()| size)
            .map_err(|e| Refusal(StatusCode::UNSUPPORTED_MEDIA_TYPE, e))
    });
    let size = match checked {
        Ok(size) => size,
        Err(refusal) => {
            let _ = tokio::fs::remove_file(&temp).await;
            return Err(refusal);
        }
    };
    tokio::fs::rename(&temp, dir.join(&name))
        .await
        .map_err(|e| internal(format!("{}: {e}", dir.join(&name).display())))?;
    Ok((
        StatusCode::CREATED,
        Json(serde_json::json!({ "path": format!("{case}/{name}"), "bytes": size })),
    ))
}

async fn receive(body: Body, temp: &Path, limit: u64) -> Answer<u64> {
    let mut file = tokio::fs::File::create(temp)
        .await
        .map_err(|e| internal(format!("{}: {e}", temp.display())))?;
    let mut stream = body.into_data_stream();
    let mut size = 0u64;
    while let Some(chunk) = stream.next().await {
        let chunk = chunk.map_err(|e| {
            // The body limit layer reports an oversized body here.
            Refusal(
                StatusCode::PAYLOAD_TOO_LARGE,
                format!("upload stopped: {e} (at most {limit} bytes; see --max-upload-mb)"),
            )
        })?;
        size += chunk.len() as u64;
        if size > limit {
            return Err(Refusal(
                StatusCode::PAYLOAD_TOO_LARGE,
                format!("the upload is larger than {limit} bytes; see --max-upload-mb"),
            ));
        }
        file.write_all(&chunk).await.map_err(internal)?;
    }
    file.sync_all().await.map_err(internal)?;
    Ok(size)
}

/// `GET /api/files/PATH`: the raw (still encoded) path is resolved by `resolve_under`, which
/// decodes it once and refuses whatever would leave the workspace.
async fn workspace_file(State(state): State<Shared>, uri: Uri) -> Answer<Response> {
    let file = workspace_path(&workspace(&state)?.root, &uri, "/api/files/")?;
    send_file(&file).await
}

/// The workspace file behind the rest of a route's raw path (e.g. `/api/slices/`).
fn workspace_path(root: &Path, uri: &Uri, prefix: &str) -> Answer<PathBuf> {
    let encoded = uri.path().strip_prefix(prefix).unwrap_or_default();
    resolve_under(root, encoded).map_err(|refusal| {
        Refusal(
            refusal.status(),
            format!("{encoded}: not a file of the workspace"),
        )
    })
}

/// Reads (or takes from the cache) the volume on a blocking thread: a CT takes a while to inflate.
async fn volume_at(
    state: &Shared,
    uri: &Uri,
    prefix: &str,
) -> Answer<Arc<crate::mesh::ImageVolume>> {
    let path = workspace_path(&workspace(state)?.root, uri, prefix)?;
    let state = Arc::clone(state);
    tokio::task::spawn_blocking(move || {
        let space = state.workspace.as_ref().expect("checked above");
        space.volumes.get(&path)
    })
    .await
    .map_err(internal)?
    .map_err(|e| Refusal(StatusCode::UNPROCESSABLE_ENTITY, e.to_string()))
}

async fn volume_info(State(state): State<Shared>, uri: Uri) -> Answer<Json<serde_json::Value>> {
    let volume = volume_at(&state, &uri, "/api/volumes/").await?;
    let (low, high) = volume.value_range();
    Ok(Json(serde_json::json!({
        "dims": volume.dims, "spacing": volume.spacing, "affine": volume.affine,
        "range": [low, high], "units": "mm",
    })))
}

async fn volume_slice(
    State(state): State<Shared>,
    uri: Uri,
    Query(query): Query<SliceQuery>,
) -> Answer<Response> {
    let volume = volume_at(&state, &uri, "/api/slices/").await?;
    let cut = slice(&volume, &query).map_err(bad_request)?;
    let headers = [
        (header::CONTENT_TYPE, "application/octet-stream".to_string()),
        (
            header::HeaderName::from_static("x-slice-width"),
            cut.width.to_string(),
        ),
        (
            header::HeaderName::from_static("x-slice-height"),
            cut.height.to_string(),
        ),
        (
            header::HeaderName::from_static("x-slice-count"),
            cut.count.to_string(),
        ),
    ];
    Ok((headers, cut.grey).into_response())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct OutlineQuery {
    /// The CT, workspace-relative.
    volume: String,
    plane: super::slices::Plane,
    index: usize,
}

/// `GET /api/outline/MODEL?volume=CT&plane=...&index=N`: the model's skin cut by the slice.
async fn model_outline(
    State(state): State<Shared>,
    uri: Uri,
    Query(query): Query<OutlineQuery>,
) -> Answer<Json<serde_json::Value>> {
    let space = workspace(&state)?;
    let model = workspace_path(&space.root, &uri, "/api/outline/")?;
    let volume_path = resolve_under(&space.root, &query.volume).map_err(|refusal| {
        Refusal(
            refusal.status(),
            format!("volume {}: not a file of the workspace", query.volume),
        )
    })?;
    let state = Arc::clone(&state);
    let segments = tokio::task::spawn_blocking(move || {
        let space = state.workspace.as_ref().expect("checked above");
        let volume = space.volumes.get(&volume_path)?;
        let count = volume.dims[super::slices::axes(query.plane)[2]];
        if query.index >= count {
            return Err(crate::Error::Invalid(format!(
                "slice {} is past the volume's {count} {:?} slices",
                query.index, query.plane
            )));
        }
        let skin = space.skins.get(&model)?;
        Ok(super::outline::outline(
            &skin,
            &volume,
            query.plane,
            query.index,
        ))
    })
    .await
    .map_err(internal)?
    .map_err(|e| Refusal(StatusCode::UNPROCESSABLE_ENTITY, e.to_string()))?;
    Ok(Json(serde_json::json!({
        "plane": query.plane, "index": query.index, "segments": segments,
    })))
}

/// `GET /api/surface/PATH`: the file's surface for the 3D view (a CT's takes a few seconds the
/// first time: read, iso-surface, cluster; then it is cached).
async fn skin_surface(State(state): State<Shared>, uri: Uri) -> Answer<Response> {
    let path = workspace_path(&workspace(&state)?.root, &uri, "/api/surface/")?;
    let state = Arc::clone(&state);
    let body = tokio::task::spawn_blocking(move || {
        let space = state.workspace.as_ref().expect("checked above");
        space.surfaces.get(&path)
    })
    .await
    .map_err(internal)?
    .map_err(|e| Refusal(StatusCode::UNPROCESSABLE_ENTITY, e.to_string()))?;
    Ok((
        [(header::CONTENT_TYPE, "application/json")],
        body.as_ref().clone(),
    )
        .into_response())
}

async fn send_file(file: &Path) -> Answer<Response> {
    if !file.is_file() {
        return Err(Refusal(StatusCode::NOT_FOUND, "not a file".into()));
    }
    let bytes = tokio::fs::read(file)
        .await
        .map_err(|_| Refusal(StatusCode::NOT_FOUND, "cannot read the file".into()))?;
    Ok(([(header::CONTENT_TYPE, mime_type(file))], bytes).into_response())
}

async fn static_file(State(state): State<Shared>, method: Method, uri: Uri) -> Answer<Response> {
    if method != Method::GET && method != Method::HEAD {
        return Err(Refusal(
            StatusCode::METHOD_NOT_ALLOWED,
            "the page is read-only".into(),
        ));
    }
    if uri.path() == "/roms.json" {
        let names = state.site.as_ref().map(Site::rom_names).unwrap_or_default();
        return Ok(Json(names).into_response());
    }
    let site = state
        .site
        .as_ref()
        .ok_or_else(|| Refusal(StatusCode::NOT_FOUND, "no page is served".into()))?;
    let file = site
        .resolve(uri.path())
        .map_err(|r| Refusal(r.status(), format!("{}: not found", uri.path())))?;
    send_file(&file).await
}

// ---- jobs --------------------------------------------------------------------------------------

async fn list_jobs(State(state): State<Shared>) -> Answer<Json<Vec<JobStatus>>> {
    Ok(Json(workspace(&state)?.jobs.list()))
}

async fn start_job(
    State(state): State<Shared>,
    body: axum::body::Bytes,
) -> Answer<(StatusCode, Json<JobStatus>)> {
    let jobs = &workspace(&state)?.jobs;
    let spec = parse_spec(&body)?;
    let status = jobs.submit(spec).map_err(bad_request)?;
    Ok((StatusCode::ACCEPTED, Json(status)))
}

/// The job's JSON.
fn parse_spec(body: &[u8]) -> Answer<JobSpec> {
    serde_json::from_slice(body).map_err(|e| {
        Refusal(
            StatusCode::BAD_REQUEST,
            format!("the job: {e} (kinds: \"solve\" {{case, scenario, set}}, \"train\" {{case, scenario, inputs, set, tolerance, budget, held_out}}, \"fit\" {{case, model, skin | ct, landmarks}})"),
        )
    })
}

fn no_job(id: &str) -> Refusal {
    Refusal(StatusCode::NOT_FOUND, format!("no job '{id}'"))
}

async fn show_job(
    State(state): State<Shared>,
    UrlPath(id): UrlPath<String>,
) -> Answer<Json<JobStatus>> {
    let jobs = &workspace(&state)?.jobs;
    jobs.status(&id).map(Json).ok_or_else(|| no_job(&id))
}

async fn cancel_job(
    State(state): State<Shared>,
    UrlPath(id): UrlPath<String>,
) -> Answer<(StatusCode, Json<JobStatus>)> {
    let jobs = &workspace(&state)?.jobs;
    let status = jobs.cancel(&id).ok_or_else(|| no_job(&id))?;
    Ok((StatusCode::ACCEPTED, Json(status)))
}

/// The job's status now and at every change, ending after its final state.
async fn job_events(
    State(state): State<Shared>,
    UrlPath(id): UrlPath<String>,
) -> Answer<Sse<impl Stream<Item = Result<Event, std::convert::Infallible>>>> {
    let jobs = &workspace(&state)?.jobs;
    let receiver = jobs.watch(&id).ok_or_else(|| no_job(&id))?;
    let stream = futures_util::stream::unfold(Some((receiver, true)), |next| async move {
        let (mut receiver, first) = next?;
        if !first && receiver.changed().await.is_err() {
            return None;
        }
        let status = receiver.borrow_and_update().clone();
        let event = Event::default()
            .event("status")
            .json_data(&status)
            .unwrap_or_else(|_| Event::default().event("status"));
        let more = (!status.state.is_final()).then_some((receiver, false));
        Some((Ok(event), more))
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}

fn unix_seconds() -> f64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}
