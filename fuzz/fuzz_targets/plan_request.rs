//! A plan request's body, read and validated as `POST /v1/plans` does (for the bundled arm):
//! a request or a problem document, never a panic.
#![no_main]

use std::sync::{Arc, OnceLock};

use libfuzzer_sys::fuzz_target;

fn robot() -> &'static Arc<armplan::robot::Robot> {
    static ROBOT: OnceLock<Arc<armplan::robot::Robot>> = OnceLock::new();
    ROBOT.get_or_init(|| Arc::new(armplan::robot::Robot::bundled().expect("bundled arm")))
}

fuzz_target!(|data: &[u8]| {
    let limits = armplan::serve::api::Limits {
        max_obstacles: 256,
        default_time_budget_ms: 100,
        max_time_budget_ms: 100,
    };
    if let Ok(request) = armplan::serve::read_plan_request(data) {
        let _ = request.validate(robot(), &limits);
    }
});
