//! The dashboard's routes: the page (`/`, `/page.css`, `/page.js`, shipped in the binary),
//! `/api/state` (the [`super::Snapshot`] as JSON, which the page fetches on load) and
//! `/events` (server-sent events: a `state` event with the snapshot every push period).

use super::Dashboard;
use axum::extract::State;
use axum::http::header;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use futures_util::stream::{self, Stream};
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;

const PAGE_HTML: &str = include_str!("page.html");
const PAGE_CSS: &str = include_str!("page.css");
const PAGE_JS: &str = include_str!("page.js");

/// What the handlers share: the state, and the latest snapshot's JSON as pushed.
#[derive(Clone)]
struct App {
    dash: Arc<Dashboard>,
    pushed: watch::Receiver<Arc<String>>,
}

/// The router of the dashboard's routes, and the task that pushes a snapshot to every
/// `/events` subscriber each `push` period (it runs until the returned router and every
/// open stream are dropped).
pub fn router(dash: Arc<Dashboard>, push: Duration) -> Router {
    let (tx, pushed) = watch::channel(Arc::new(snapshot_json(&dash)));
    let d = dash.clone();
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(push);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        loop {
            tick.tick().await;
            if tx.send(Arc::new(snapshot_json(&d))).is_err() {
                break;
            }
        }
    });
    Router::new()
        .route("/", get(|| async { Html(PAGE_HTML) }))
        .route("/page.css", get(|| async { text("text/css", PAGE_CSS) }))
        .route(
            "/page.js",
            get(|| async { text("text/javascript", PAGE_JS) }),
        )
        .route("/api/state", get(state))
        .route("/events", get(events))
        .with_state(App { dash, pushed })
}

fn text(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

fn snapshot_json(dash: &Dashboard) -> String {
    serde_json::to_string(&dash.snapshot()).unwrap_or_else(|e| {
        tracing::warn!("dashboard: snapshot not encodable: {e}");
        "{}".to_owned()
    })
}

/// `GET /api/state`: a snapshot made now.
async fn state(State(app): State<App>) -> Response {
    let snap = app.dash.snapshot();
    ([(header::CACHE_CONTROL, "no-cache")], Json(snap)).into_response()
}

/// `GET /events`: the current snapshot at once, then each pushed one.
async fn events(State(app): State<App>) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    let mut rx = app.pushed.clone();
    rx.mark_changed();
    let stream = stream::unfold(rx, |mut rx| async move {
        rx.changed().await.ok()?;
        let json = rx.borrow_and_update().clone();
        Some((Ok(Event::default().event("state").data(json.as_str())), rx))
    });
    Sse::new(stream).keep_alive(KeepAlive::default())
}
