//! A session step's body (HTTP or WebSocket), read as the service reads it and stepped on a
//! session of the bundled arm: a command or a problem, never a panic.
#![no_main]

use std::sync::{Arc, Mutex, OnceLock};

use armplan::online::{Session, SessionOptions, StepInput};
use libfuzzer_sys::fuzz_target;
use nalgebra::Point3;

fn session() -> &'static Mutex<Session> {
    static SESSION: OnceLock<Mutex<Session>> = OnceLock::new();
    SESSION.get_or_init(|| {
        let robot = Arc::new(armplan::robot::Robot::bundled().expect("bundled arm"));
        let scenario = armplan::scenario::Scenario::bundled("arm-paper")
            .expect("a bundled scenario")
            .expect("valid");
        let session = Session::new(
            robot,
            &scenario.request.problem,
            &scenario.request.arm,
            SessionOptions::default(),
        )
        .expect("session");
        Mutex::new(session)
    })
}

fuzz_target!(|data: &[u8]| {
    let Ok(step) = armplan::serve::read_step_request(data) else {
        return;
    };
    let input = StepInput {
        t_s: step.t_s,
        joints_rad: step
            .joints_rad
            .as_deref()
            .and_then(armplan::robot::Joints::from_slice),
        observed: step
            .obstacles
            .iter()
            .map(|o| armplan::online::track::Observation {
                id: o.id.clone(),
                t_s: o.t_s.unwrap_or(step.t_s),
                center: Point3::from(o.center_mm) * 1e-3,
                radius_m: o.radius_mm * 1e-3,
                velocity_m_s: o.velocity_mm_s.map(|v| nalgebra::Vector3::from(v) * 1e-3),
            })
            .collect(),
        goal: step.goal_mm.map(|g| Point3::from(g) * 1e-3),
    };
    let mut session = session().lock().unwrap_or_else(|p| p.into_inner());
    let _ = session.step(&input);
});
