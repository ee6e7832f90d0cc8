//! The annotation tool's HTTP server (axum on tokio). It serves the page (compiled into the binary),
//! the recordings' frames as JPEG and signals as JSON, proposals, the check panel and instruction
//! suggestions, and saves every change. Clients address recordings and cameras by index, never by
//! path: nothing outside the given recordings and the annotations file can be reached. Request bodies
//! are bounded.

use super::completion::CompletionProposer;
use super::proposals::{propose, Proposal};
use super::recording::{Camera, Recording, Signals};
use super::session::{Finding, Session};
use super::suggest::Suggester;
use crate::data::annotations::Segment;
use crate::data::lerobot::mapping::LeRobotMapping;
use axum::extract::{DefaultBodyLimit, Query, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The largest request body accepted (a save of many thousand segments fits).
pub const MAX_BODY_BYTES: usize = 4 << 20;
/// The most plot samples sent per recording.
const PLOT_SAMPLES: usize = 2000;

/// A recording given on the command line: opened, or why not.
pub enum Opened {
    Ok(Box<Recording>, Vec<Proposal>),
    Failed { name: String, error: String },
}

pub struct App {
    pub recordings: Vec<Opened>,
    pub session: Mutex<Session>,
    pub suggester: Option<Mutex<Suggester>>,
}

type Shared = Arc<App>;

pub fn router(app: Shared) -> Router {
    Router::new()
        .route("/", get(|| async { page("text/html; charset=utf-8", include_str!("page/index.html")) }))
        .route("/app.js", get(|| async { page("text/javascript; charset=utf-8", include_str!("page/app.js")) }))
        .route("/app.css", get(|| async { page("text/css; charset=utf-8", include_str!("page/app.css")) }))
        .route("/favicon.ico", get(|| async { StatusCode::NO_CONTENT }))
        .route("/api/state", get(state))
        .route("/api/frame", get(frame))
        .route("/api/annotations", put(save))
        .route("/api/suggest", post(suggest))
        .fallback(|| async { (StatusCode::NOT_FOUND, "no such page: the tool serves /, its script and /api/*") })
        .layer(DefaultBodyLimit::max(MAX_BODY_BYTES))
        .with_state(app)
}

fn page(kind: &'static str, body: &'static str) -> Response {
    ([(header::CONTENT_TYPE, kind), (header::CACHE_CONTROL, "no-store")], body).into_response()
}

fn bad(status: StatusCode, msg: impl Into<String>) -> Response {
    (status, msg.into()).into_response()
}

#[derive(Serialize)]
struct RecordingView<'a> {
    name: &'a str,
    duration_s: f64,
    cameras: Vec<CameraView<'a>>,
    signals: Signals,
    proposals: &'a [Proposal],
    error: Option<&'a str>,
}

#[derive(Serialize)]
struct CameraView<'a> {
    topic: &'a str,
    frames: usize,
    times_s: &'a [f64],
}

fn thin(s: &Signals) -> Signals {
    let step = s.times_s.len().div_ceil(PLOT_SAMPLES).max(1);
    let pick = |v: &Vec<f64>| v.iter().step_by(step).copied().collect::<Vec<_>>();
    Signals {
        times_s: pick(&s.times_s),
        joint_names: s.joint_names.clone(),
        positions: s.positions.iter().map(pick).collect(),
        gripper_width: pick(&s.gripper_width),
    }
}

fn view(o: &Opened) -> RecordingView<'_> {
    match o {
        Opened::Ok(r, p) => RecordingView {
            name: &r.name,
            duration_s: r.duration_s,
            cameras: r
                .cameras
                .iter()
                .map(|c: &Camera| CameraView { topic: &c.topic, frames: c.times_s.len(), times_s: &c.times_s })
                .collect(),
            signals: thin(&r.signals),
            proposals: p,
            error: None,
        },
        Opened::Failed { name, error } => {
            RecordingView { name, duration_s: 0.0, cameras: Vec::new(), signals: Signals::default(), proposals: &[], error: Some(error) }
        }
    }
}

async fn state(State(app): State<Shared>) -> Response {
    let session = app.session.lock().expect("session lock");
    Json(serde_json::json!({
        "recordings": app.recordings.iter().map(view).collect::<Vec<_>>(),
        "segments": session.annotations.segments,
        "findings": session.check(),
        "annotations_path": session.path,
        "horizon_s": session.horizon_s,
        "suggestions": app.suggester.is_some(),
    }))
    .into_response()
}

#[derive(Deserialize)]
struct FrameQuery {
    rec: usize,
    cam: usize,
    t: f64,
}

async fn frame(State(app): State<Shared>, Query(q): Query<FrameQuery>) -> Response {
    if !q.t.is_finite() {
        return bad(StatusCode::BAD_REQUEST, "t must be a finite time in seconds");
    }
    let result = tokio::task::spawn_blocking(move || match app.recordings.get(q.rec) {
        Some(Opened::Ok(r, _)) => r.jpeg_at(q.cam, q.t, 85).map_err(|e| (StatusCode::NOT_FOUND, e)),
        Some(Opened::Failed { name, error }) => Err((StatusCode::NOT_FOUND, format!("{name} did not open: {error}"))),
        None => Err((StatusCode::NOT_FOUND, format!("no recording {} ({} are open)", q.rec, app.recordings.len()))),
    })
    .await;
    match result {
        Ok(Ok(jpeg)) => ([(header::CONTENT_TYPE, "image/jpeg"), (header::CACHE_CONTROL, "max-age=3600")], jpeg).into_response(),
        Ok(Err((status, e))) => bad(status, e),
        Err(e) => bad(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()),
    }
}

#[derive(Deserialize)]
struct SaveBody {
    segments: Vec<Segment>,
}

#[derive(Serialize)]
struct Saved {
    findings: Vec<Finding>,
}

async fn save(State(app): State<Shared>, body: Result<Json<SaveBody>, axum::extract::rejection::JsonRejection>) -> Response {
    let Json(body) = match body {
        Ok(b) => b,
        Err(e) => return bad(e.status(), format!("not a segments document ({{\"segments\": [{{bag, start, end, instruction}}]}}): {e}")),
    };
    let mut session = app.session.lock().expect("session lock");
    match session.replace(body.segments) {
        Ok(()) => {
            tracing::info!(target: "annotate", segments = session.annotations.segments.len(), "saved {}", session.path.display());
            Json(Saved { findings: session.check() }).into_response()
        }
        Err(e) => {
            tracing::error!(target: "annotate", "{e}");
            bad(StatusCode::INTERNAL_SERVER_ERROR, e)
        }
    }
}

#[derive(Deserialize)]
struct SuggestBody {
    text: String,
}

async fn suggest(State(app): State<Shared>, Json(body): Json<SuggestBody>) -> Response {
    let Some(_) = &app.suggester else {
        return Json(serde_json::json!({"suggestions": []})).into_response();
    };
    let file: Vec<String> = app.session.lock().expect("session lock").annotations.segments.iter().map(|s| s.instruction.clone()).collect();
    let result = tokio::task::spawn_blocking(move || {
        let s = app.suggester.as_ref().expect("checked above");
        s.lock().expect("suggester lock").nearest(&body.text, &file, 5)
    })
    .await;
    match result {
        Ok(Ok(list)) => Json(serde_json::json!({ "suggestions": list })).into_response(),
        Ok(Err(e)) => bad(StatusCode::BAD_REQUEST, e),
        Err(e) => bad(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()),
    }
}

/// How the LeRobotDatasets among the recordings are opened: the mapping of their features and the
/// scratch folder their imports go to (one sub-folder each).
pub struct LeRobotOpen<'a> {
    pub mapping: &'a LeRobotMapping,
    pub scratch: &'a Path,
}

/// Opens every recording (a failure is kept and shown, not fatal) and proposes boundaries, with the
/// completion detector's too when there is one (its failure on a recording is logged, and that
/// recording keeps its signal proposals). A LeRobotDataset gives one recording per episode. Two
/// recordings of one name cannot both be annotated (segments name them): the second is refused.
pub fn open_recordings(paths: &[PathBuf], lerobot: &LeRobotOpen, mut completion: Option<&mut CompletionProposer>) -> Vec<Opened> {
    let failed = |p: &Path, error: String| {
        tracing::error!(target: "annotate", "{error}");
        Opened::Failed { name: p.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default(), error }
    };
    let mut out: Vec<Opened> = Vec::new();
    for (i, p) in paths.iter().enumerate() {
        let opened = if Recording::is_lerobot(p) {
            Recording::open_lerobot(p, lerobot.mapping, &lerobot.scratch.join(i.to_string()))
        } else {
            Recording::open(p).map(|r| vec![r])
        };
        let recordings = match opened {
            Ok(r) => r,
            Err(e) => {
                out.push(failed(p, e));
                continue;
            }
        };
        for r in recordings {
            if out.iter().any(|o| matches!(o, Opened::Ok(q, _) if q.name == r.name)) {
                out.push(failed(
                    p,
                    format!("{}: a recording named '{}' is already open; annotate them one at a time", p.display(), r.name),
                ));
                continue;
            }
            let done = match completion.as_deref_mut().map(|c| c.propose(&r)) {
                Some(Ok(done)) => done,
                Some(Err(e)) => {
                    tracing::warn!(target: "annotate", "{}: no completion proposals: {e}", r.name);
                    Vec::new()
                }
                None => Vec::new(),
            };
            let completions = done.len();
            let proposals = propose(&r.signals, done);
            tracing::info!(
                target: "annotate",
                "{}: {:.1} s, {} cameras, {} proposals ({completions} from the completion detector)",
                r.name,
                r.duration_s,
                r.cameras.len(),
                proposals.len()
            );
            out.push(Opened::Ok(Box::new(r), proposals));
        }
    }
    out
}
