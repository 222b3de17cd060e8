//! `GET /v1/sessions/{id}/ws`: steps over one WebSocket per session, each text message a
//! step and each answer its response.

use super::*;

/// `GET /v1/sessions/{id}/ws`: each text message a step request, each answer its response or
/// a problem document (with `status`).
#[utoipa::path(
    get,
    path = "/v1/sessions/{session_id}/ws",
    params(("session_id" = String, Path)),
    responses(
        (status = 101, description = "WebSocket: send StepRequest JSON text messages, receive StepResponse JSON (or a problem document)"),
        (status = 404, description = "No such session", body = crate::serve::error::Problem, content_type = "application/problem+json"),
    )
)]
pub(in crate::serve) async fn session_ws(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    ProblemPath(session_id): ProblemPath<String>,
    ws: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> Response {
    let result = (|| {
        // The session first: an unknown one is 404 whatever the request's headers.
        let slot = state.sessions.get(&session_id)?;
        let ws = ws.map_err(|e| {
            ApiError::new(
                e.status(),
                Code::InvalidRequest,
                format!("not a WebSocket upgrade: {}", e.body_text()),
            )
        })?;
        // An upgraded connection leaves the server's connection cap: the sockets have their
        // own, one per session (a new socket replaces the session's last one).
        let Some(ticket) = SocketTicket::take(&state) else {
            let mut e = ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                crate::serve::error::ServiceCode::Overloaded,
                format!(
                    "{} session sockets are open, the most this server keeps",
                    state.sessions.max
                ),
            );
            e.retry_after_s = Some(1);
            return Err(e);
        };
        let mut ended = slot.socket.subscribe();
        let mut mine = ENDED;
        slot.socket.send_if_modified(|n| {
            if *n == ENDED {
                return false;
            }
            *n += 1;
            mine = *n;
            true
        });
        if mine == ENDED {
            return Err(ApiError::not_found(format!("no session `{session_id}`")));
        }
        ended.mark_unchanged();
        drop(slot);
        let limit = state.config.max_body_bytes;
        // A step is a few hundred bytes: tungstenite's default 128 KiB read buffer is zeroed
        // for every frame read (measured: 6 % of the server's CPU with 100 sessions at 50
        // Hz). Larger messages are read in several chunks.
        Ok(ws
            .max_message_size(limit)
            .max_frame_size(limit)
            .read_buffer_size(WS_READ_BUFFER_BYTES)
            .max_write_buffer_size(WS_MAX_WRITE_BUFFER_BYTES)
            .on_upgrade(move |socket| async move {
                let _ticket = ticket;
                stream_steps(state, session_id, socket, ended, mine).await;
            }))
    })();
    result.unwrap_or_else(|e| e.with_request_id(&id.0).into_response())
}

/// The WebSocket read buffer (bytes): what one read takes from the socket.
pub(super) const WS_READ_BUFFER_BYTES: usize = 4096;

/// Most bytes of replies a socket may have waiting to be sent; a client that does not read
/// its replies has its socket closed once they reach it (or once one send waits
/// [`WS_SEND_TIMEOUT`]).
pub(super) const WS_MAX_WRITE_BUFFER_BYTES: usize = 1 << 20;

/// Longest a reply may wait to be written to a session socket.
pub(super) const WS_SEND_TIMEOUT: Duration = Duration::from_secs(2);

/// One open session socket, counted until dropped (at most one per session the server keeps).
pub(super) struct SocketTicket(Arc<AppState>);

impl SocketTicket {
    fn take(state: &Arc<AppState>) -> Option<SocketTicket> {
        let open = &state.sessions.sockets;
        let mut now = open.load(Ordering::Relaxed);
        loop {
            if now >= state.sessions.max {
                return None;
            }
            match open.compare_exchange(now, now + 1, Ordering::AcqRel, Ordering::Relaxed) {
                Ok(_) => return Some(SocketTicket(Arc::clone(state))),
                Err(seen) => now = seen,
            }
        }
    }
}

impl Drop for SocketTicket {
    fn drop(&mut self) {
        self.0.sessions.sockets.fetch_sub(1, Ordering::AcqRel);
    }
}

/// Why a session socket closes (its close frame's reason).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Closing {
    /// The session was deleted or timed out.
    Ended,
    /// A newer socket serves the session.
    Replaced,
    /// No step for the session's idle time (pings do not count).
    Idle,
    /// The client closed it, or it broke.
    Peer,
}

/// Steps read from `socket` until it closes, the session ends, a newer socket takes over, or
/// no step comes for the session's idle time. Every send has a deadline
/// ([`WS_SEND_TIMEOUT`]): a client that does not read its replies loses its socket.
pub(super) async fn stream_steps(
    state: Arc<AppState>,
    session_id: String,
    mut socket: WebSocket,
    mut ended: tokio::sync::watch::Receiver<u64>,
    mine: u64,
) {
    let idle = state.sessions.idle;
    let mut quiet_until = tokio::time::Instant::now() + idle;
    let closing = loop {
        let message = tokio::select! {
            m = socket.recv() => match m {
                Some(Ok(m)) => m,
                _ => break Closing::Peer,
            },
            changed = ended.changed() => {
                let now = *ended.borrow_and_update();
                if changed.is_err() || now == ENDED {
                    break Closing::Ended;
                }
                if now != mine {
                    break Closing::Replaced;
                }
                continue;
            }
            () = tokio::time::sleep_until(quiet_until) => break Closing::Idle,
        };
        let text = match message {
            Message::Text(t) => t,
            Message::Close(_) => break Closing::Peer,
            Message::Ping(_) | Message::Pong(_) => continue,
            Message::Binary(_) => {
                let e = ApiError::new(
                    StatusCode::BAD_REQUEST,
                    Code::InvalidRequest,
                    "send steps as JSON text messages",
                );
                if send_problem(&mut socket, e).await.is_err() {
                    break Closing::Peer;
                }
                continue;
            }
        };
        quiet_until = tokio::time::Instant::now() + idle;
        let answer = async {
            let slot = state.sessions.get(&session_id)?;
            let request = crate::serve::read_off_worker(
                &state,
                crate::serve::reads_inline(text.as_bytes()),
                move || step_json(text.as_bytes()),
            )
            .await?;
            run_step(&state, slot, request).await
        }
        .await;
        let sent = match answer {
            Ok(json) => {
                // serde_json writes UTF-8: taken as it is, not copied.
                let text = String::from_utf8(json)
                    .unwrap_or_else(|e| String::from_utf8_lossy(e.as_bytes()).into_owned());
                send_within(&mut socket, Message::Text(text.into())).await
            }
            Err(e) => {
                let gone = e.status == StatusCode::NOT_FOUND;
                let sent = send_problem(&mut socket, e).await;
                if gone {
                    break Closing::Ended;
                }
                sent
            }
        };
        if sent.is_err() {
            break Closing::Peer;
        }
    };
    let reason = match closing {
        Closing::Peer => return,
        Closing::Ended => "the session has ended",
        Closing::Replaced => "a newer socket serves this session",
        Closing::Idle => "no step for the session's idle time",
    };
    let frame = axum::extract::ws::CloseFrame {
        code: axum::extract::ws::close_code::NORMAL,
        reason: reason.into(),
    };
    let _ = send_within(&mut socket, Message::Close(Some(frame))).await;
}

/// Sends `message` within [`WS_SEND_TIMEOUT`].
pub(super) async fn send_within(
    socket: &mut WebSocket,
    message: Message,
) -> Result<(), axum::Error> {
    match tokio::time::timeout(WS_SEND_TIMEOUT, socket.send(message)).await {
        Ok(sent) => sent,
        Err(_) => Err(axum::Error::new("the client does not read its replies")),
    }
}

pub(super) async fn send_problem(socket: &mut WebSocket, e: ApiError) -> Result<(), axum::Error> {
    let text = serde_json::to_string(&e.problem).unwrap_or_default();
    send_within(socket, Message::Text(text.into())).await
}
