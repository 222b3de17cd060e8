//! The local planners (eqs. 7–17): runs on the paper's scenes, the crossing sphere, and
//! properties of the window and the fuzzy weights.

use armplan::geometry::{Motion, Obstacle, Scene, Workspace};
use armplan::plan::dwa::{AgentState, Command, Dwa, DwaParams, dynamic_window};
use armplan::plan::fuzzy;
use armplan::plan::{AgentParams, Plan, PlanContext, PlanError, PlannerKind};
use armplan::scenario::Scenario;

use crate::sampled_min_clearance;
use nalgebra::{Point3, Vector3};
use proptest::prelude::*;

fn bundled(name: &str) -> Scenario {
    match Scenario::bundled(name) {
        Some(Ok(s)) => s,
        other => panic!("{name}: {other:?}"),
    }
}

fn plan(s: &Scenario, planner: PlannerKind) -> Result<Plan, PlanError> {
    planner
        .planner()
        .plan(&s.request.problem, &mut PlanContext::default())
}

fn assert_safe_arrival(s: &Scenario, p: &Plan) {
    let times = p.times_s.as_ref().expect("a dynamic plan is timed");
    assert_eq!(times.len(), p.path.len());
    let last = p.path.last().expect("a path");
    // The final approach ends at the goal itself (not just within the tolerance), at rest: the
    // last step is the shortest of the approach, and no step accelerates beyond the limit.
    assert!(
        (last - s.request.problem.goal).norm()
            <= 1e-12 * s.request.problem.agent.goal_tolerance_m.max(1.0),
        "{}: {}",
        s.name,
        (last - s.request.problem.goal).norm()
    );
    let a = &s.request.problem.agent;
    let n = p.path.len();
    if n >= 3 {
        let (step_in, step_last) = (
            (p.path[n - 2] - p.path[n - 3]).norm(),
            (p.path[n - 1] - p.path[n - 2]).norm(),
        );
        assert!(
            step_last <= step_in + 1e-12,
            "{}: decelerates to rest",
            s.name
        );
        // Arriving at rest: the last step is no longer than braking from a standstill allows.
        assert!(
            step_last <= a.accel_m_s2 * a.dt_s * a.dt_s + 1e-12,
            "{}: {step_last}",
            s.name
        );
    }
    let c = sampled_min_clearance(
        &s.request.problem.scene,
        &p.path,
        times,
        s.request.problem.agent.radius_m,
    );
    assert!(c > 0.0, "{}: clearance {c}", s.name);
    assert!(
        p.trace.iter().all(|r| r.clearance_m > 0.0),
        "{}: every step clear",
        s.name
    );
    assert_eq!(p.trace.len(), p.iterations);
}

#[test]
fn sds_fcdwa_reaches_the_goal_of_the_dynamic_scenes_safely() {
    for name in [
        "paper-dynamic",
        "paper-dynamic-fast",
        "arm-paper",
        "crossing",
    ] {
        let s = bundled(name);
        let p = plan(&s, PlannerKind::SdsFcDwa).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_safe_arrival(&s, &p);
        assert!(
            !p.global_path.is_empty() && !p.key_nodes.is_empty(),
            "{name}: guided"
        );
        assert_eq!(p.key_nodes.last(), Some(&s.request.problem.goal));
        // The weights come from the fuzzy controller and stay in range.
        for r in &p.trace {
            for w in [
                r.weights.alpha,
                r.weights.beta,
                r.weights.gamma,
                r.weights.mu,
            ] {
                assert!((0.0..=1.0).contains(&w));
            }
        }
        assert!(
            p.trace.iter().any(|r| r.weights.gamma > 0.5),
            "{name}: γ rises near obstacles"
        );
    }
}

#[test]
fn fcdwa_and_dwa_succeed_safely_or_fail_with_a_named_reason() {
    for name in ["paper-dynamic", "dense-static"] {
        let s = bundled(name);
        for planner in [PlannerKind::FcDwa, PlannerKind::Dwa] {
            let mut ctx = PlanContext::default();
            match planner.planner().plan(&s.request.problem, &mut ctx) {
                Ok(p) => assert_safe_arrival(&s, &p),
                Err(e) => {
                    assert!(
                        matches!(
                            e,
                            PlanError::StepCap { .. }
                                | PlanError::Stuck { .. }
                                | PlanError::Stalled { .. }
                        ),
                        "{name} · {planner}: {e}"
                    );
                    // What it did before failing is kept, and was safe.
                    let partial = ctx.partial.expect("a failed run keeps its partial plan");
                    let times = partial.times_s.as_ref().expect("timed");
                    let c =
                        sampled_min_clearance(&s.request.problem.scene, &partial.path, times, 0.0);
                    assert!(c > 0.0, "{name} · {planner}: clearance {c}");
                }
            }
        }
    }
}

/// The agent driving the straight line from rest at its limits (full acceleration up to
/// v_max), sampled at dt until it reaches the goal.
fn straight_line_motion(s: &Scenario) -> (Vec<Point3<f64>>, Vec<f64>) {
    let p = &s.request.problem;
    let dir = (p.goal - p.start).normalize();
    let length = (p.goal - p.start).norm();
    let (mut d, mut v, mut t) = (0.0, 0.0, 0.0);
    let (mut path, mut times) = (vec![p.start], vec![0.0]);
    while d < length {
        v = (v + p.agent.accel_m_s2 * p.agent.dt_s).min(p.agent.v_max_m_s);
        d = (d + v * p.agent.dt_s).min(length);
        t += p.agent.dt_s;
        path.push(p.start + dir * d);
        times.push(t);
    }
    (path, times)
}

#[test]
fn the_agent_avoids_a_sphere_that_would_hit_the_straight_line_motion() {
    let s = bundled("crossing");
    let (path, times) = straight_line_motion(&s);
    let straight = sampled_min_clearance(&s.request.problem.scene, &path, &times, 0.0);
    assert!(
        straight < 0.0,
        "the straight-line motion collides ({straight})"
    );
    for planner in [PlannerKind::SdsFcDwa, PlannerKind::FcDwa] {
        let p = plan(&s, planner).unwrap_or_else(|e| panic!("{planner}: {e}"));
        assert_safe_arrival(&s, &p);
    }
}

#[test]
fn the_same_scenario_gives_the_same_run() {
    for name in ["paper-dynamic", "crossing"] {
        let s = bundled(name);
        for planner in [
            PlannerKind::SdsFcDwa,
            PlannerKind::FcDwa,
            PlannerKind::DwaYaw,
        ] {
            let a = plan(&s, planner);
            let b = plan(&s, planner);
            assert_eq!(a, b, "{name} · {planner}");
        }
    }
}

#[test]
fn every_planner_name_runs_end_to_end() {
    let s = bundled("arm-paper");
    for planner in PlannerKind::ALL {
        let mut ctx = PlanContext::default();
        match planner.planner().plan(&s.request.problem, &mut ctx) {
            Ok(p) => assert!(p.path.len() >= 2, "{planner}"),
            Err(e) => assert!(
                matches!(
                    e,
                    PlanError::StepCap { .. } | PlanError::Stuck { .. } | PlanError::Stalled { .. }
                ),
                "{planner}: {e}"
            ),
        }
    }
}

#[test]
fn an_exhausted_budget_stops_a_run_with_timed_out() {
    let s = bundled("paper-dynamic");
    let mut ctx = PlanContext::new(0, Some(std::time::Duration::ZERO));
    let e = PlannerKind::FcDwa
        .planner()
        .plan(&s.request.problem, &mut ctx);
    assert!(matches!(e, Err(PlanError::TimedOut { .. })), "{e:?}");
}

/// Re-simulates `cmd` from `state` with [`AgentState::advance`] and returns the smallest
/// clearance of the predicted points (obstacles at the time each is reached).
fn predicted_clearance(
    scene: &Scene,
    agent: &AgentParams,
    state: &AgentState,
    cmd: Command,
    t0: f64,
) -> f64 {
    let steps = (agent.predict_time_s / agent.dt_s + 1e-9).floor() as usize;
    let mut s = *state;
    let mut min = f64::INFINITY;
    for k in 1..=steps {
        s = s.advance(cmd, agent.dt_s, 80f64.to_radians());
        min = min.min(
            scene
                .clearance_at(&s.position, t0 + k as f64 * agent.dt_s)
                .distance_m,
        );
    }
    min
}

prop_compose! {
    fn random_situation()(
        spheres in prop::collection::vec(
            ((1.0f64..9.0, 1.0f64..9.0, 1.0f64..9.0), 0.3f64..1.2, (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)),
            0..12,
        ),
        at in (2.0f64..8.0, 2.0f64..8.0, 2.0f64..8.0),
        yaw in -3.1f64..3.1,
        pitch in -1.2f64..1.2,
        v in 0.0f64..2.0,
        r in -0.34f64..0.34,
        q in -0.34f64..0.34,
        t in 0.0f64..20.0,
    ) -> (Scene, AgentState, f64) {
        let scene = Scene {
            workspace: Workspace::new(Point3::origin(), Point3::new(10.0, 10.0, 10.0)),
            obstacles: spheres
                .into_iter()
                .map(|((x, y, z), radius_m, (vx, vy, vz))| {
                    Obstacle::sphere(
                        radius_m,
                        Motion::ConstantVelocity {
                            start: Point3::new(x, y, z),
                            velocity_m_s: Vector3::new(vx, vy, vz),
                        },
                    )
                })
                .collect(),
        };
        let state = AgentState {
            position: Point3::new(at.0, at.1, at.2),
            yaw_rad: yaw,
            pitch_rad: pitch,
            v_m_s: v,
            r_rad_s: r,
            q_rad_s: q,
        };
        (scene, state, t)
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// Every sampled candidate lies in V_s ∩ V_d, and the chosen command never leads to a
    /// predicted point inside an obstacle (at the time the point is reached).
    #[test]
    fn the_window_holds_and_the_choice_is_clear((scene, state, t) in random_situation()) {
        let agent = AgentParams::default();
        let mut dwa = Dwa::new(scene.clone(), agent, DwaParams::default());
        let target = Point3::new(9.0, 9.0, 9.0);
        let decision = dwa.step(&state, t, &target, &fuzzy::weights(0.7, 0.4));
        let w = dynamic_window(&state, &agent);
        prop_assert!(decision.candidates > 0);
        for c in dwa.candidates() {
            let cmd = c.command;
            prop_assert!(w.v.contains(cmd.v_m_s) && w.r.contains(cmd.r_rad_s) && w.q.contains(cmd.q_rad_s));
            prop_assert!(cmd.v_m_s >= agent.v_min_m_s - 1e-12 && cmd.v_m_s <= agent.v_max_m_s + 1e-12);
            prop_assert!(cmd.r_rad_s.abs() <= agent.yaw_rate_max_rad_s + 1e-12);
            prop_assert!(cmd.q_rad_s.abs() <= agent.pitch_rate_max_rad_s + 1e-12);
            prop_assert!((cmd.v_m_s - state.v_m_s).abs() <= agent.accel_m_s2 * agent.dt_s + 1e-12);
        }
        if let Some(cmd) = decision.command {
            let c = predicted_clearance(&scene, &agent, &state, cmd, t);
            prop_assert!(c > -1e-9, "chosen {:?} reaches an obstacle ({})", cmd, c);
        }
    }

    /// The fuzzy weights stay in [0, 1] and move continuously with the inputs.
    #[test]
    fn fuzzy_weights_are_bounded_and_continuous(g in 0.0f64..1.0, o in 0.0f64..1.0, dg in -1e-6f64..1e-6, dob in -1e-6f64..1e-6) {
        let a = fuzzy::weights(g, o);
        let b = fuzzy::weights(g + dg, o + dob);
        for (x, y) in [(a.alpha, b.alpha), (a.beta, b.beta), (a.gamma, b.gamma), (a.mu, b.mu)] {
            prop_assert!((0.0..=1.0).contains(&x));
            prop_assert!((x - y).abs() <= 50.0 * (dg.abs() + dob.abs()) + 1e-12, "jump {} -> {}", x, y);
        }
        prop_assert_eq!(a.alpha, a.beta);
    }
}

#[test]
fn the_arrival_limit_turns_the_orbit_of_traditional_dwa_into_an_arrival() {
    // The paper's plain window: traditional DWA arrives off-heading, cannot turn in at speed
    // and circles until the step cap.
    let mut s = bundled("paper-dynamic");
    s.request.problem.params.dwa.arrival_limit = false;
    match plan(&s, PlannerKind::Dwa) {
        Err(PlanError::StepCap { .. }) => {}
        other => panic!("the plain window orbits: {other:?}"),
    }
    // With the limit (the default), the same planner slows down near the goal and arrives.
    let s = bundled("paper-dynamic");
    let p = plan(&s, PlannerKind::Dwa).expect("arrives");
    assert_safe_arrival(&s, &p);
    // ... and, while the goal is farther than the tolerance horizontally (design §3), never
    // chooses a speed above what can still turn into it (or what braking leaves).
    let agent = &s.request.problem.agent;
    for pair in p.trace.windows(2) {
        let (before, after) = (&pair[0].state, &pair[1].state);
        let d = s.request.problem.goal - before.position;
        if d.x.hypot(d.y) <= agent.goal_tolerance_m {
            continue;
        }
        let cap = armplan::plan::dwa::arrival_speed_cap(before, &s.request.problem.goal, agent);
        let floor = (before.v_m_s - agent.accel_m_s2 * agent.dt_s).max(agent.v_resolution_m_s);
        assert!(
            after.v_m_s <= cap.max(floor) + 1e-9,
            "{before:?} -> {after:?} cap {cap}"
        );
    }
}

#[test]
fn the_arrival_cap_is_the_tightest_turn_through_the_goal() {
    let agent = AgentParams::default();
    let at = |yaw_deg: f64| AgentState {
        yaw_rad: yaw_deg.to_radians(),
        ..AgentState::at_rest_facing(Point3::origin(), &Point3::new(1.0, 0.0, 0.0), 1.0)
    };
    let goal = Point3::new(2.0, 0.0, 0.0);
    // Headed straight at it: no cap.
    assert!(armplan::plan::dwa::arrival_speed_cap(&at(0.0), &goal, &agent).is_infinite());
    // 30° off: radius d / (2 sin 30°) = 2 m, so v <= ω · 2 m.
    let cap = armplan::plan::dwa::arrival_speed_cap(&at(30.0), &goal, &agent);
    assert!((cap - agent.yaw_rate_max_rad_s * 2.0).abs() < 1e-9, "{cap}");
    // Facing away: a half turn, radius d / 2.
    let cap = armplan::plan::dwa::arrival_speed_cap(&at(180.0), &goal, &agent);
    assert!((cap - agent.yaw_rate_max_rad_s * 1.0).abs() < 1e-9, "{cap}");
}
