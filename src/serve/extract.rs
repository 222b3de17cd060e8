//! Reading requests: JSON bodies (large ones off the async workers) into their types with
//! the JSON pointer of a bad field, path segments, the accepted media type.

use super::*;

/// axum's [`Path`] whose rejection (a segment that is not valid UTF-8 once percent-decoded,
/// `%ff`) is a problem document like every other error.
pub(super) struct ProblemPath<T>(pub(super) T);

impl<S: Send + Sync, T: serde::de::DeserializeOwned + Send> axum::extract::FromRequestParts<S>
    for ProblemPath<T>
{
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        state: &S,
    ) -> Result<Self, ApiError> {
        match Path::<T>::from_request_parts(parts, state).await {
            Ok(Path(v)) => Ok(ProblemPath(v)),
            Err(e) => {
                let err = ApiError::new(
                    StatusCode::BAD_REQUEST,
                    Code::InvalidRequest,
                    format!("the path is not valid: {}", e.body_text()),
                );
                Err(match parts.extensions.get::<RequestId>() {
                    Some(id) => err.with_request_id(&id.0),
                    None => err,
                })
            }
        }
    }
}

pub(super) async fn fallback(Extension(id): Extension<RequestId>, req: Request) -> ApiError {
    ApiError::not_found(format!(
        "no route for {} {}",
        req.method(),
        req.uri().path()
    ))
    .with_request_id(&id.0)
}

/// The body of a JSON request: the content type, the size limit and the syntax checked, and
/// deserialised with the JSON pointer of the first bad field.
pub(super) fn json_body<T: serde::de::DeserializeOwned>(
    headers: &HeaderMap,
    body: Result<Bytes, BytesRejection>,
    optional: bool,
    shape: fn(&serde_json::Value) -> Result<(), ApiError>,
) -> Result<Option<T>, ApiError> {
    json_body_with(headers, body, optional, |bytes| from_json(bytes, shape))
}

/// [`json_body`], the checked bytes read by `read`.
pub(super) fn json_body_with<T>(
    headers: &HeaderMap,
    body: Result<Bytes, BytesRejection>,
    optional: bool,
    read: impl FnOnce(&[u8]) -> Result<T, ApiError>,
) -> Result<Option<T>, ApiError> {
    match checked_body(headers, body, optional)? {
        Some(bytes) => read(&bytes).map(Some),
        None => Ok(None),
    }
}

/// A JSON request's body once its arrival, size and content type are checked (`None`: an
/// optional body left empty).
pub(super) fn checked_body(
    headers: &HeaderMap,
    body: Result<Bytes, BytesRejection>,
    optional: bool,
) -> Result<Option<Bytes>, ApiError> {
    let bytes = body.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                Code::InvalidRequest,
                "the body is over the size limit",
            )
        } else if timed_out(&e) {
            ApiError::new(
                StatusCode::REQUEST_TIMEOUT,
                Code::InvalidRequest,
                "the request body did not arrive within the body timeout",
            )
        } else {
            ApiError::new(StatusCode::BAD_REQUEST, Code::InvalidRequest, e.body_text())
        }
    })?;
    if optional && bytes.iter().all(u8::is_ascii_whitespace) {
        return Ok(None);
    }
    let json = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .map(|v| v.trim().eq_ignore_ascii_case("application/json"));
    if json != Some(true) {
        return Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            Code::InvalidRequest,
            "the body must be JSON (Content-Type: application/json)",
        ));
    }
    Ok(Some(bytes))
}

/// Bodies up to this size are read on the async worker (tens of microseconds); larger ones —
/// up to the body limit, hundreds of obstacles: milliseconds of parsing and validation — on
/// the blocking pool (`read_off_worker`).
pub const INLINE_BODY_BYTES: usize = 16 * 1024;

/// Whether a body is read on the async worker: small ([`INLINE_BODY_BYTES`]) and naming no
/// mesh (`"triangles"`: reading one makes its convex pieces — a hull, perhaps a decomposition,
/// milliseconds — even from a few kilobytes).
pub fn reads_inline(body: &[u8]) -> bool {
    body.len() <= INLINE_BODY_BYTES && !body.windows(11).any(|w| w == b"\"triangles\"")
}

/// `read()` of a body: at once when [`reads_inline`] says so, else on the blocking pool
/// within one of the reading slots (as many as planning slots; `503` when none frees within a
/// second), so that no client's large bodies or meshes hold an async worker.
pub(super) async fn read_off_worker<T: Send + 'static>(
    state: &AppState,
    inline: bool,
    read: impl FnOnce() -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    if inline {
        return read();
    }
    let permit = tokio::time::timeout(
        Duration::from_secs(1),
        state.readers.clone().acquire_owned(),
    )
    .await;
    let Ok(Ok(permit)) = permit else {
        return Err(ApiError::overloaded(1));
    };
    runtime::spawn_heavy(move || {
        let _permit = permit;
        read()
    })
    .await
    .map_err(|_| ApiError::internal())?
}

/// JSON text as `T`: the syntax checked and duplicate keys refused ([`json`]), then `shape`
/// on its tree, then deserialised with the JSON pointer of the first bad field (an unknown
/// one included).
pub(super) fn from_json<T: serde::de::DeserializeOwned>(
    bytes: &[u8],
    shape: fn(&serde_json::Value) -> Result<(), ApiError>,
) -> Result<T, ApiError> {
    from_json_with(bytes, shape, crate::request::read)
}

/// As [`from_json`], with `read` making the `T` from the checked tree (a body of several
/// parts: [`PlanRequest::from_value`]).
pub(super) fn from_json_with<T>(
    bytes: &[u8],
    shape: fn(&serde_json::Value) -> Result<(), ApiError>,
    read: fn(serde_json::Value) -> Result<T, crate::validate::FieldError>,
) -> Result<T, ApiError> {
    let value = json_tree(bytes)?;
    shape(&value)?;
    Ok(read(value)?)
}

/// JSON text as a tree, the syntax checked and duplicate keys refused ([`json`]).
pub(super) fn json_tree(bytes: &[u8]) -> Result<serde_json::Value, ApiError> {
    json::read_unique(bytes).map_err(|e| match e {
        json::ReadError::Syntax(e) => ApiError::new(
            StatusCode::BAD_REQUEST,
            Code::InvalidRequest,
            format!("malformed JSON: {e}"),
        ),
        json::ReadError::Duplicate { pointer } => {
            ApiError::invalid(&pointer, "is given twice: each key at most once per object")
        }
    })
}

/// A plan request's body read as the service reads it (duplicate keys, shape, fields), or
/// its problem document: the entry point of the `plan_request` fuzz target (`fuzz/`).
pub fn read_plan_request(bytes: &[u8]) -> Result<PlanRequest, ApiError> {
    from_json_with(bytes, shape::plan_request, PlanRequest::from_value)
}

/// A session step's body (an HTTP body or a WebSocket message) read as the service reads
/// it: the entry point of the `session_step` fuzz target (`fuzz/`).
pub fn read_step_request(bytes: &[u8]) -> Result<sessions::StepRequest, ApiError> {
    sessions::step_json(bytes)
}

/// Whether the client asked for CSV.
pub(super) fn wants_csv(headers: &HeaderMap) -> bool {
    headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim().starts_with("text/csv")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_bodies_read_inline_unless_they_carry_a_mesh() {
        assert!(reads_inline(br#"{"goal_mm": [1, 2, 3]}"#));
        assert!(!reads_inline(
            br#"{"obstacles": [{"shape": "mesh", "triangles": [[0, 1, 2]]}]}"#
        ));
        // MoveIt's meshes name their triangles too.
        assert!(!reads_inline(
            br#"{"meshes": [{"triangles": [{"vertex_indices": [0, 1, 2]}]}]}"#
        ));
        assert!(!reads_inline(&vec![b' '; INLINE_BODY_BYTES + 1]));
    }
}
