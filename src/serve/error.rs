//! Errors as `application/problem+json` (RFC 9457) with a stable `code`.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::motion::MotionError;
use crate::plan::{Code, PlanError, Reason};

/// A problem document's `code`: a failed plan's [`Code`], or one of the service's own
/// classes ([`ServiceCode`]); either serialises as its stable `SCREAMING_SNAKE_CASE` name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, ToSchema)]
#[serde(untagged)]
pub enum ProblemCode {
    Plan(Code),
    Service(ServiceCode),
}

/// The service's own classes of a problem, beside a plan's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, ToSchema)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum ServiceCode {
    /// Every planning slot, queue place, session or connection is taken (503).
    Overloaded,
    /// No such plan, robot, scenario, session or route (404).
    NotFound,
    /// The route exists, not with this method (405).
    MethodNotAllowed,
    /// The response would exceed `--max-response-bytes` (422).
    ResponseTooLarge,
    /// A fault of the service's own (500; the details in the log only).
    Internal,
}

impl ProblemCode {
    /// The stable name (`PLANNING_FAILED`, `OVERLOADED`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            ProblemCode::Plan(c) => c.as_str(),
            ProblemCode::Service(ServiceCode::Overloaded) => "OVERLOADED",
            ProblemCode::Service(ServiceCode::NotFound) => "NOT_FOUND",
            ProblemCode::Service(ServiceCode::MethodNotAllowed) => "METHOD_NOT_ALLOWED",
            ProblemCode::Service(ServiceCode::ResponseTooLarge) => "RESPONSE_TOO_LARGE",
            ProblemCode::Service(ServiceCode::Internal) => "INTERNAL",
        }
    }
}

impl From<Code> for ProblemCode {
    fn from(c: Code) -> ProblemCode {
        ProblemCode::Plan(c)
    }
}

impl From<ServiceCode> for ProblemCode {
    fn from(c: ServiceCode) -> ProblemCode {
        ProblemCode::Service(c)
    }
}

impl std::fmt::Display for ProblemCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The stages of a request the service runs itself, around the arm plan's own
/// ([`crate::plan::Stage`]): `TIMED_OUT`'s `stage` when the deadline passes in one of them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestStage {
    /// Waiting for a planning slot.
    Queue,
    /// Writing the response.
    Serialisation,
}

impl RequestStage {
    /// As the message says it (`queue wait`, `serialisation`).
    pub fn name(self) -> &'static str {
        match self {
            RequestStage::Queue => "queue wait",
            RequestStage::Serialisation => "serialisation",
        }
    }

    /// The stable name (`queue`, `serialisation`).
    pub fn code(self) -> &'static str {
        match self {
            RequestStage::Queue => "queue",
            RequestStage::Serialisation => "serialisation",
        }
    }
}

/// The problem document.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Problem {
    /// `urn:armplan:problem:<code>`.
    #[serde(rename = "type")]
    pub kind: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    /// Stable, machine-readable: `INVALID_REQUEST`, `START_IN_COLLISION`, `GOAL_IN_COLLISION`,
    /// `GOAL_UNREACHABLE`, `NO_IK_SOLUTION`, `PLANNING_FAILED`, `TIMED_OUT`, `OVERLOADED`,
    /// `NOT_FOUND`, `INTERNAL`.
    pub code: ProblemCode,
    /// `PLANNING_FAILED`: the planner's finer reason (`STUCK`, `ARM_COLLISION`, ...).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<Reason>,
    /// `TIMED_OUT`: the stage that was running when the deadline passed (`queue`, `planning`,
    /// `ik`, `timing`, `arm_check`, `replan`, `serialisation`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stage: Option<String>,
    /// `INVALID_REQUEST`: the JSON pointer of the bad field.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pointer: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub request_id: Option<String>,
    /// `POST /v1/moveit/plan`: MoveIt's `MoveItErrorCodes` value of the failure.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub moveit_error_code: Option<i32>,
    /// A failed plan for a robot loaded with warnings (geometry not checked, default limits):
    /// the robot's warnings, as a successful plan would carry them.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

/// Longest `detail` (characters): longer ones are cut, saying their length, so that no input
/// is echoed whole.
pub const MAX_DETAIL_CHARS: usize = 2000;

/// An error response.
#[derive(Debug, Clone)]
pub struct ApiError {
    pub status: StatusCode,
    pub problem: Box<Problem>,
    /// `OVERLOADED`: seconds for `Retry-After`.
    pub retry_after_s: Option<u64>,
}

impl ApiError {
    pub fn new(
        status: StatusCode,
        code: impl Into<ProblemCode>,
        detail: impl Into<String>,
    ) -> ApiError {
        let code = code.into();
        let detail = detail.into();
        let detail = crate::validate::truncated(&detail, MAX_DETAIL_CHARS).into_owned();
        ApiError {
            status,
            problem: Box::new(Problem {
                kind: format!("urn:armplan:problem:{}", code.as_str().to_lowercase()),
                title: status.canonical_reason().unwrap_or("error").to_owned(),
                status: status.as_u16(),
                detail,
                code,
                reason: None,
                stage: None,
                pointer: None,
                request_id: None,
                warnings: Vec::new(),
                moveit_error_code: None,
            }),
            retry_after_s: None,
        }
    }

    /// A field of the request is wrong (422), named by its JSON pointer.
    pub fn invalid(pointer: &str, reason: impl Into<String>) -> ApiError {
        let reason = reason.into();
        let mut e = ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            Code::InvalidRequest,
            format!("{pointer}: {reason}"),
        );
        e.problem.pointer = Some(pointer.to_owned());
        e
    }

    pub fn not_found(what: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::NOT_FOUND, ServiceCode::NotFound, what)
    }

    pub fn overloaded(retry_after_s: u64) -> ApiError {
        let mut e = ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            ServiceCode::Overloaded,
            "every planning slot and queue place is taken; retry later",
        );
        e.retry_after_s = Some(retry_after_s);
        e
    }

    /// 500; the details go to the log only.
    pub fn internal() -> ApiError {
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            ServiceCode::Internal,
            "internal error (see the server log for the request id)",
        )
    }

    /// `TIMED_OUT` in one of the service's own stages, for work that arrived at `arrival`.
    pub fn timed_out(arrival: std::time::Instant, stage: RequestStage) -> ApiError {
        let after_ms = arrival.elapsed().as_secs_f64() * 1e3;
        let mut e = ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            Code::TimedOut,
            format!("timed out after {after_ms:.1} ms, during {}", stage.name()),
        );
        e.problem.stage = Some(stage.code().to_owned());
        e
    }

    /// A plan that failed: 422 with the plan error's code (and reason).
    pub fn plan_failed(e: &MotionError) -> ApiError {
        let code = match e.code() {
            Code::Cancelled => Code::TimedOut,
            c => c,
        };
        let mut err = ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, code, e.to_string());
        if matches!(code, Code::PlanningFailed | Code::NoIkSolution) {
            err.problem.reason = Some(e.reason());
        }
        if let Some(PlanError::TimedOut { stage, .. }) = e.stopped() {
            err.problem.stage = Some(stage.code().to_owned());
        }
        err
    }

    pub fn with_request_id(mut self, id: &str) -> ApiError {
        self.problem.request_id = Some(id.to_owned());
        self
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = serde_json::to_vec(&self.problem).unwrap_or_default();
        let mut response = (self.status, body).into_response();
        let headers = response.headers_mut();
        headers.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        if let Some(s) = self.retry_after_s {
            headers.insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        response
    }
}

impl From<crate::validate::FieldError> for ApiError {
    /// A request field that failed validation: 422 with the field's JSON pointer.
    fn from(e: crate::validate::FieldError) -> ApiError {
        ApiError::invalid(&e.pointer(), e.reason)
    }
}
