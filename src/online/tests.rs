use std::sync::Arc;

use nalgebra::{Point3, Vector3};

use super::evasion::choose_evasion;
use super::simulate::{self, Ending, SimOptions};
use super::*;
use crate::scenario::Scenario;

fn bundled(name: &str) -> Scenario {
    Scenario::bundled(name)
        .expect("bundled scenario")
        .expect("loads")
}

fn session(s: &Scenario) -> Session {
    let robot = s.request.robot.clone().expect("arm scenario");
    let mut known = s.request.problem.clone();
    known.scene.obstacles.retain(|o| o.is_static());
    Session::new(robot, &known, &s.request.arm, SessionOptions::default()).expect("session starts")
}

fn seen(id: &str, t: f64, c: Point3<f64>, r: f64) -> Observation {
    Observation {
        id: id.to_owned(),
        t_s: t,
        center: c,
        radius_m: r,
        core: crate::geometry::Core::Point,
        velocity_m_s: None,
    }
}

/// The last of `out` says arrived, with the TCP at `goal` (within 0.1 mm).
fn assert_arrived_at(out: &[StepOutput], goal: &Point3<f64>) {
    let last = out.last().expect("steps");
    assert_eq!(last.status, Status::Arrived, "{:?}", last.reason);
    assert!((last.tcp_m - goal).norm() < 1e-4, "{:?}", last.tcp_m);
}

/// Steps `s` with no observations until it arrives or `limit` steps pass; the outputs.
fn run_free(s: &mut Session, t0: f64, limit: usize) -> Vec<StepOutput> {
    let period = s.options().period_s;
    let mut out = Vec::new();
    for k in 0..limit {
        let o = s
            .step(&StepInput {
                t_s: t0 + k as f64 * period,
                ..StepInput::default()
            })
            .expect("step");
        let done = o.status == Status::Arrived && o.velocities_rad_s.iter().all(|v| *v == 0.0);
        out.push(o);
        if done {
            break;
        }
    }
    out
}

#[test]
fn a_session_arrives_at_the_goal_at_rest_within_the_limits_on_the_interpolation_it_states() {
    let s = bundled("arm-wrist");
    let mut session = session(&s);
    let robot = Arc::clone(session.robot());
    let limits = s.request.arm.limits(&robot);
    let (_, mut q, mut v) = session.commanded();
    let out = run_free(&mut session, 0.0, 2_000);
    assert_arrived_at(&out, &s.request.problem.goal);
    for o in &out {
        // Each period's Hermite curve keeps the limits, and what a command reports is the
        // curve's: its end position, velocity and acceleration.
        let seg = segment::Segment {
            q0: q,
            v0: v,
            q1: o.positions_rad,
            v1: o.velocities_rad_s,
            period_s: 0.02,
        };
        let (rv, ra) = seg.limit_ratios(&limits.velocity_rad_s, &limits.acceleration_rad_s2);
        assert!(
            rv <= 1.0 + 1e-6 && ra <= 1.0 + 1e-6,
            "{rv} {ra} at {}",
            o.t_s
        );
        let (_, _, a1) = seg.at(1.0);
        for (a, reported) in a1.iter().zip(&o.accelerations_rad_s2) {
            assert!((a - reported).abs() < 1e-9);
        }
        // The TCP reported is the forward kinematics of the command.
        let tcp = robot.tcp_pose(&o.positions_rad).translation.vector;
        assert!((tcp - o.tcp_m.coords).norm() < 1e-12);
        (q, v) = (o.positions_rad, o.velocities_rad_s);
    }
    // The executed trajectory holds every command, the start first.
    assert_eq!(session.executed().trajectory.t_s.len(), out.len() + 1);
}

#[test]
fn the_same_steps_give_the_same_commands() {
    let s = bundled("arm-hand-crossing");
    // Re-plan budgets no plan here runs out of, even on a loaded machine: a plan cut short by
    // the clock is the one thing that may differ (module docs), not what this test is about.
    let options = SimOptions {
        noise_m: 0.002,
        latency_s: 0.02,
        seed: 7,
        max_duration_s: 6.0,
        session: SessionOptions {
            replan_budget_ms: 5_000,
            ..SessionOptions::default()
        },
        ..SimOptions::default()
    };
    let robot = s.request.robot.clone().expect("arm");
    let run = || {
        simulate::run(
            &robot,
            &s.request.problem,
            &s.request.hidden,
            &s.request.arm,
            &options,
        )
        .expect("runs")
    };
    let (a, b) = (run(), run());
    assert_eq!(a.session.executed(), b.session.executed());
    assert_eq!(a.ending, b.ending);
}

/// Runs `s`'s session against its hidden obstacles without and with noise (2 mm) and latency
/// (20 ms): each run arrives, never touches them and observes every one. Returns the runs.
fn survived(name: &str, s: &Scenario) -> Vec<simulate::SimReport> {
    let robot = s.request.robot.clone().expect("arm");
    [(0.0, 0.0), (0.002, 0.02)]
        .into_iter()
        .map(|(noise_m, latency_s)| {
            let options = SimOptions {
                noise_m,
                latency_s,
                ..SimOptions::default()
            };
            let r = simulate::run(
                &robot,
                &s.request.problem,
                &s.request.hidden,
                &s.request.arm,
                &options,
            )
            .expect("runs");
            assert_eq!(r.ending, Ending::Arrived, "{name}: {:?}", r.reason);
            assert!(r.min_clearance_m > 0.0, "{name}: {}", r.min_clearance_m);
            assert_eq!(r.observed, s.request.hidden.len());
            r
        })
        .collect()
}

#[test]
fn unannounced_crossings_are_survived_with_noise_and_latency_and_the_arm_holds_for_them() {
    for name in ["arm-hand-crossing", "arm-two-crossing", "arm-stops-in-way"] {
        let s = bundled(name);
        assert!(
            !s.request.hidden.is_empty(),
            "{name} hides its moving obstacles"
        );
        survived(name, &s);
    }
    // The hand reaches across the middle of the sweep: the arm had to wait or give way.
    let s = bundled("arm-hand-crossing");
    let robot = s.request.robot.clone().expect("arm");
    let r = simulate::run(
        &robot,
        &s.request.problem,
        &s.request.hidden,
        &s.request.arm,
        &SimOptions::default(),
    )
    .expect("runs");
    assert!(r.stats.holds > 0, "{:?}", r.stats);
    let events = &r.session.executed().events;
    assert!(
        events
            .iter()
            .any(|(_, st, why)| *st == Status::Holding && why.is_some()),
        "{events:?}"
    );
}

#[test]
fn an_unannounced_moving_box_is_tracked_as_a_box_and_survived() {
    // The hand of `arm-hand-crossing` as a turned box of about its size, observed (with noise
    // and latency) as a box: the session arrives, and the truth check — the real box, exact —
    // never finds a contact.
    let mut s = bundled("arm-hand-crossing");
    let turned = nalgebra::UnitQuaternion::from_euler_angles(0.4, 0.2, 0.7);
    for &j in &s.request.hidden {
        let o = &mut s.request.problem.scene.obstacles[j];
        let side = 1.6 * o.radius_m;
        *o = crate::geometry::Obstacle::solid(
            crate::geometry::Solid::cuboid(Vector3::new(side, side, side), turned),
            o.motion.clone(),
        );
    }
    for r in survived("the box crossing", &s) {
        assert!(
            r.session
                .tracker
                .iter()
                .all(|(_, t)| matches!(t.core, crate::geometry::Core::Solid(_))),
            "tracked as boxes"
        );
    }
}

#[test]
fn the_truth_check_sees_a_contact_the_session_could_not_see_coming() {
    // A sphere appears around the tool from nowhere (no observation before it is there):
    // the independent check reports the contact, naming the link.
    let s = bundled("arm-wrist");
    let mut session = session(&s);
    let tcp = session.tcp();
    let out = session
        .step(&StepInput {
            t_s: 0.0,
            observed: vec![seen("surprise", 0.0, tcp, 0.05)],
            ..StepInput::default()
        })
        .expect("step");
    assert!(out.clearance_m < 0.0, "{}", out.clearance_m);
    assert_ne!(out.status, Status::Moving);
}

#[test]
fn an_obstacle_in_the_way_holds_the_arm_and_it_resumes_when_it_is_gone() {
    let s = bundled("arm-wrist");
    let mut session = session(&s);
    let period = session.options().period_s;
    // A few periods of motion first.
    let first = run_free(&mut session, 0.0, 10);
    assert!(first.iter().all(|o| o.status == Status::Moving));
    // A 60 mm sphere just ahead of the tool, still.
    let (t_now, _, _) = session.commanded();
    let ahead = session.tcp() + Vector3::new(0.0, 0.0, 0.0);
    let mut held = None;
    for k in 0..50 {
        let t = t_now + k as f64 * period;
        let o = session
            .step(&StepInput {
                t_s: t,
                observed: vec![seen("box", t, ahead + Vector3::new(0.0, 0.0, 0.09), 0.06)],
                ..StepInput::default()
            })
            .expect("step");
        if o.status == Status::Holding {
            held = Some(o);
            break;
        }
    }
    let held = held.expect("the arm holds for an obstacle on it");
    // Held for the obstacle: its class says so beside the words.
    assert!(
        matches!(
            held.reason.code(),
            Some(
                ReasonCode::ObstacleNear
                    | ReasonCode::ObstacleDwell
                    | ReasonCode::ObstacleUncertified
            )
        ),
        "{:?}",
        held.reason
    );
    assert_eq!(held.tracked, 1);
    // Gone (no longer observed): forgotten after `forget_after_s`, and the arm goes on.
    let (t_now, _, _) = session.commanded();
    let rest = run_free(&mut session, t_now, 2_000);
    assert_eq!(rest.last().map(|o| o.status), Some(Status::Arrived));
    assert!(rest.iter().any(|o| o.tracked == 0));
}

/// A session in `arm-forearm` 20 steps under way, then given a new goal in the step at `t`:
/// the session, `t`, the goal and that step's output.
fn given_a_new_goal() -> (Session, f64, Point3<f64>, StepOutput) {
    let s = bundled("arm-forearm");
    let mut session = session(&s);
    run_free(&mut session, 0.0, 20);
    let (t, _, _) = session.commanded();
    let goal = Point3::new(0.30, 0.25, 0.30);
    let o = session
        .step(&StepInput {
            t_s: t,
            goal: Some(goal),
            ..StepInput::default()
        })
        .expect("step");
    (session, t, goal, o)
}

#[test]
fn a_new_goal_in_a_step_is_planned_for_and_reached() {
    let (mut session, t, goal, o) = given_a_new_goal();
    // Asked for with the new goal, made before the next step, adopted by it.
    assert!(!o.replanned && session.wants_planning(), "{o:?}");
    assert_eq!(session.goal(), goal);
    let out = run_free(&mut session, t + 0.02, 2_000);
    assert!(out[0].replanned, "{:?}", out[0]);
    let last = out.last().expect("steps");
    assert_eq!(last.status, Status::Arrived, "{:?}", last.reason);
    assert!((last.tcp_m - goal).norm() < 1e-4);
}

/// The one way the host's speed may change what a session does: a re-plan given up at its
/// wall-clock budget. It is said (`REPLAN_ABORTED`) by the step that would have adopted it,
/// and the session goes on to the goal.
#[test]
fn a_replan_given_up_at_its_budget_says_so_and_the_session_goes_on() {
    let (mut session, t, goal, _) = given_a_new_goal();
    let period = session.options().period_s;
    let mut job = session.take_plans().expect("a re-plan asked for");
    // No time at all: the search gives up at its first look at the clock, on any host.
    job.sds.as_mut().expect("an SDS re-plan").1.budget_ms = 0;
    let made = job.run();
    assert!(
        matches!(made.sds, Some((_, Err(PlanError::TimedOut { .. })))),
        "given up"
    );
    session.adopt_plans(made);
    let o = session
        .step(&StepInput {
            t_s: t + period,
            ..StepInput::default()
        })
        .expect("step");
    assert_eq!(
        o.reason.code(),
        Some(ReasonCode::ReplanAborted),
        "{:?}",
        o.reason.as_deref()
    );
    assert!(!o.replanned);
    // It goes on for the goal (straight for it, as before any path to it was made).
    let out = run_free(&mut session, t + 2.0 * period, 5_000);
    assert_arrived_at(&out, &goal);
}

#[test]
fn bad_steps_are_refused_with_the_field_and_change_nothing() {
    let s = bundled("arm-wrist");
    let mut session = session(&s);
    run_free(&mut session, 0.0, 3);
    let before = session.executed().clone();
    let (t, q, _) = session.commanded();
    let past = session.step(&StepInput {
        t_s: 0.0,
        ..StepInput::default()
    });
    assert!(matches!(past, Err(StepError::InThePast { .. })), "{past:?}");
    assert_eq!(past.expect_err("refused").path().pointer(), "/t_s");
    let mut far = q;
    far[2] += 0.5;
    let e = session
        .step(&StepInput {
            t_s: t,
            joints_rad: Some(far),
            ..StepInput::default()
        })
        .expect_err("far joints");
    assert_eq!(e.path().pointer(), "/joints_rad/2");
    let nan = session
        .step(&StepInput {
            t_s: f64::NAN,
            ..StepInput::default()
        })
        .expect_err("NaN time");
    assert_eq!(nan.path().pointer(), "/t_s");
    let twice = session
        .step(&StepInput {
            t_s: t,
            observed: vec![
                seen("a", t, Point3::new(1.0, 1.0, 1.0), 0.05),
                seen("a", t, Point3::new(1.0, 1.0, 1.2), 0.05),
            ],
            ..StepInput::default()
        })
        .expect_err("one id twice");
    assert_eq!(twice.path().pointer(), "/obstacles/1/id");
    let bad_radius = session
        .step(&StepInput {
            t_s: t,
            observed: vec![seen("a", t, Point3::new(1.0, 1.0, 1.0), -1.0)],
            ..StepInput::default()
        })
        .expect_err("negative radius");
    assert_eq!(bad_radius.path().pointer(), "/obstacles/0/radius_mm");
    let future = session
        .step(&StepInput {
            t_s: t,
            observed: vec![seen("a", t + 1.0, Point3::new(1.0, 1.0, 1.0), 0.05)],
            ..StepInput::default()
        })
        .expect_err("an observation from the future");
    assert_eq!(future.path().pointer(), "/obstacles/0/t_s");
    let many = session
        .step(&StepInput {
            t_s: t,
            observed: (0..MAX_OBSERVED + 1)
                .map(|i| seen(&format!("o{i}"), t, Point3::new(1.0, 1.0, 1.0), 0.05))
                .collect(),
            ..StepInput::default()
        })
        .expect_err("too many");
    assert_eq!(many.path().pointer(), "/obstacles");
    assert_eq!(session.executed(), &before);
    // And a good step still works.
    assert!(
        session
            .step(&StepInput {
                t_s: t,
                joints_rad: Some(q),
                ..StepInput::default()
            })
            .is_ok()
    );
}

#[test]
fn a_session_is_not_started_where_the_arm_is_in_collision_or_with_a_bad_option() {
    let mut s = bundled("arm-wrist");
    let robot = s.request.robot.clone().expect("arm");
    let bad = SessionOptions {
        period_s: 0.0,
        ..SessionOptions::default()
    };
    match Session::new(Arc::clone(&robot), &s.request.problem, &s.request.arm, bad) {
        Err(CreateError::Invalid(e)) => assert_eq!(e.field(), "period_s"),
        other => panic!("{other:?}"),
    }
    s.request
        .problem
        .scene
        .obstacles
        .push(crate::geometry::Obstacle::fixed(
            s.request.problem.start,
            0.05,
        ));
    match Session::new(
        robot,
        &s.request.problem,
        &s.request.arm,
        SessionOptions::default(),
    ) {
        Err(CreateError::Motion(e)) => {
            assert_eq!(e.code(), crate::plan::Code::StartInCollision, "{e}")
        }
        other => panic!("{other:?}"),
    }
}

/// The bundled arm sweeping its tool across its front while a sphere circles through it
/// (the load generator's cell): joint-space paths are asked for on the way. A session there
/// with `options`, and the step at `t` observing the sphere.
fn orbit_cell(options: SessionOptions) -> Session {
    let robot = Arc::new(crate::robot::Robot::bundled().expect("bundled"));
    let s = bundled("arm-wrist");
    let mut problem = s.request.problem.clone();
    problem.start = Point3::new(0.38, -0.25, 0.22);
    problem.goal = Point3::new(0.38, 0.25, 0.22);
    problem.scene.obstacles.clear();
    Session::new(robot, &problem, &s.request.arm, options).expect("starts")
}

fn orbit_step(t: f64) -> StepInput {
    let (sn, cs) = (t * 1.5 + 2.0).sin_cos();
    StepInput {
        t_s: t,
        observed: vec![seen(
            "orbit",
            t,
            Point3::new(0.45 + 0.15 * cs, 0.3 * sn, 0.45),
            0.04,
        )],
        ..StepInput::default()
    }
}

#[test]
fn plans_made_between_the_steps_give_the_same_commands_as_plans_made_by_the_next_step() {
    // A budget no plan here runs out of, even on a loaded machine: a plan cut short by the
    // clock is the one thing that may differ (module docs), and not what this test is about.
    let options = SessionOptions {
        replan_budget_ms: 5_000,
        ..SessionOptions::default()
    };
    let (mut between, mut inline) = (orbit_cell(options), orbit_cell(options));
    let mut asked = 0;
    for k in 0..600 {
        let t = k as f64 * 0.02;
        let input = orbit_step(t);
        let a = between.step(&input).expect("step");
        if between.wants_planning() {
            asked += 1;
            assert!(between.plan_deferred());
            assert!(!between.wants_planning());
        }
        let b = inline.step(&input).expect("step");
        assert_eq!(a.positions_rad, b.positions_rad, "at {t}");
        assert_eq!(a.status, b.status, "at {t}");
        assert_eq!(a.replanned, b.replanned, "at {t}");
    }
    assert!(asked > 0, "a joint-space plan was asked for");
    assert_eq!(between.executed(), inline.executed());
}

/// Steps `session` from `t0` for at most `steps` periods, until `done` says so of the outputs
/// so far, observing `truth` (its moving obstacles, each as `obstacle-J`) without noise or
/// latency; checks every period against the truth ([`simulate::true_clearance`]). The
/// outputs, or the contact.
fn run_observed(
    session: &mut Session,
    truth: &Scene,
    t0: f64,
    steps: usize,
    done: impl Fn(&[StepOutput]) -> bool,
) -> Result<Vec<StepOutput>, String> {
    let period = session.options().period_s;
    let robot = Arc::clone(session.robot());
    let speed = truth.max_speed_m_s();
    let mut out = Vec::new();
    for k in 0..steps {
        let t = t0 + k as f64 * period;
        let observed = truth
            .obstacles
            .iter()
            .enumerate()
            .filter(|(_, o)| !o.is_static())
            .map(|(j, o)| seen(&format!("obstacle-{j}"), t, o.center_at(t), o.radius_m))
            .collect();
        let (_, q0, v0) = session.commanded();
        let o = session
            .step(&StepInput {
                t_s: t,
                joints_rad: Some(q0),
                observed,
                goal: None,
            })
            .map_err(|e| e.to_string())?;
        let seg = Segment {
            q0,
            v0,
            q1: o.positions_rad,
            v1: o.velocities_rad_s,
            period_s: period,
        };
        simulate::true_clearance(&robot, truth, &seg, t, speed).map_err(|(_, _, what)| what)?;
        out.push(o);
        if done(&out) {
            break;
        }
    }
    Ok(out)
}

#[test]
fn an_arm_at_its_goal_evades_what_comes_at_its_forearm_and_goes_back() {
    // Arrived, the arm is still watched: a 40 mm sphere comes at the middle of its forearm
    // (a link the tool cannot pull away with the orientation kept) at 250 mm/s, across the
    // arm, and goes on. The arm moves out of its way in joint space, touching nothing, and
    // returns to its goal.
    let s = bundled("arm-wrist");
    let mut session = session(&s);
    let arrived = run_free(&mut session, 0.0, 2_000);
    assert_eq!(arrived.last().map(|o| o.status), Some(Status::Arrived));
    let (t0, q, _) = session.commanded();
    let robot = Arc::clone(session.robot());
    let mut frames = vec![nalgebra::Isometry3::identity(); robot.frame_count()];
    robot.frames(&q, &mut frames);
    let frame_of = |name: &str| {
        let link = robot.links.iter().find(|l| l.name == name).expect("link");
        Point3::from(frames[link.frame].translation.vector)
    };
    let aim = nalgebra::center(&frame_of("forearm"), &frame_of("wrist"));
    // Across the forearm, horizontally.
    let along = frame_of("wrist") - frame_of("forearm");
    let across = along
        .cross(&Vector3::z())
        .try_normalize(1e-9)
        .expect("a forearm that is not vertical");
    let speed = 0.25;
    let truth = Scene {
        workspace: s.request.problem.scene.workspace,
        obstacles: s
            .request
            .problem
            .scene
            .obstacles
            .iter()
            .cloned()
            .chain(std::iter::once(Obstacle::sphere(
                0.04,
                Motion::ConstantVelocity {
                    start: aim - across * 0.35 - across * speed * t0,
                    velocity_m_s: across * speed,
                },
            )))
            .collect(),
    };
    let evading = |o: &StepOutput| {
        o.reason
            .as_deref()
            .is_some_and(|r| r.starts_with("evading"))
    };
    // Until it is back at the goal, at rest, after evading.
    let out = run_observed(&mut session, &truth, t0, 3_000, |out| {
        out.iter().any(evading)
            && out.last().is_some_and(|o| {
                o.status == Status::Arrived && o.velocities_rad_s.iter().all(|v| *v == 0.0)
            })
    })
    .expect("no contact");
    assert!(out.iter().any(evading), "the arm evaded");
    // An evasion keeps the class of what held the arm (the words after "evading: ").
    assert!(
        out.iter()
            .filter(|o| evading(o))
            .all(|o| o.reason.code().is_some())
    );
    let moved = out
        .iter()
        .map(|o| largest_step(&q, &o.positions_rad).1)
        .fold(0.0, f64::max);
    assert!(moved > 0.05, "the arm moved out of the way ({moved} rad)");
    assert_arrived_at(&out, &s.request.problem.goal);
}

#[test]
fn the_gentlest_evasion_that_passes_is_chosen_else_the_clearest_escape_better_than_the_stop() {
    let zeros = Joints::from_slice(&[0.0; 6]).expect("6 joints");
    // Its escape as clear as its period and stop, keeping the static margin, unless set.
    let evasion = |clearance_m: f64, speed: f64| Evasion {
        clearance_m,
        keeps_fixed: true,
        escape_m: clearance_m,
        seg: Segment {
            q0: zeros,
            v0: zeros,
            q1: zeros,
            v1: Joints::from_slice(&[speed, 0.0, 0.0, 0.0, 0.0, 0.0]).expect("6 joints"),
            period_s: 0.02,
        },
        next: AgentState::at_rest_facing(Point3::origin(), &Point3::new(1.0, 0.0, 0.0), 1.0),
    };
    let sweep = Joints::from_slice(&[0.5; 6]).expect("6 joints");
    let (lower, upper, accel) = (
        Joints::from_slice(&[-3.0; 6]).expect("6 joints"),
        Joints::from_slice(&[3.0; 6]).expect("6 joints"),
        Joints::from_slice(&[10.0; 6]).expect("6 joints"),
    );
    let range = (&lower, &upper, &accel);
    let choose =
        |e: &[Evasion], keep: f64, stop_m: f64| choose_evasion(e, keep, stop_m, &sweep, range);
    // Two pass (≥ 5 mm): the slower; the fastest is clearest but not needed.
    let some = [
        evasion(0.020, 3.0),
        evasion(0.006, 1.0),
        evasion(0.004, 0.2),
        evasion(0.007, 2.0),
    ];
    assert_eq!(choose(&some, 0.005, -0.01), Some(1));
    // None keeps 5 mm: the clearest, if clearer than the stop.
    let none = [
        evasion(-0.002, 0.5),
        evasion(0.001, 3.0),
        evasion(-0.004, 0.1),
    ];
    assert_eq!(choose(&none, 0.005, -0.01), Some(1));
    assert_eq!(choose(&none, 0.005, 0.002), None);
    // A contact is never "passing", whatever is kept.
    assert_eq!(choose(&[evasion(0.0, 0.1)], 0.0, 0.0), None);
    assert_eq!(choose(&[], 0.005, -1.0), None);
    // At 3 rad/s a joint stops 0.45 rad on at 10 rad/s²: one 0.2 rad from its upper limit
    // cannot be stopped within it, so that evasion is not made, however clear; the slower one
    // (0.05 rad on at 1 rad/s) is.
    let near_limit = |clearance_m: f64, speed: f64| {
        let mut e = evasion(clearance_m, speed);
        e.seg.q1[0] = 2.8;
        e
    };
    let past = [near_limit(0.030, 3.0), near_limit(0.010, 1.0)];
    assert_eq!(choose(&past, 0.005, -0.01), Some(1));
    assert_eq!(choose(&past[..1], 0.005, -0.01), None);
    assert_eq!(choose(&past[..1], 0.05, -0.01), None, "nor as the clearest");
    // None passes: the clearest escape wins over the clearest period-and-stop — unless its
    // own stop goes into what is certain (−∞), or it is no clearer than the stop.
    let escaping = |clearance_m: f64, escape_m: f64| {
        let mut e = evasion(clearance_m, 1.0);
        e.escape_m = escape_m;
        e
    };
    let ways = [
        escaping(0.003, -0.02),
        escaping(-0.001, 0.004),
        escaping(f64::NEG_INFINITY, 0.03),
    ];
    assert_eq!(choose(&ways, 0.005, -0.01), Some(1));
    assert_eq!(
        choose(&ways[..1], 0.005, -0.01),
        None,
        "its escape is worse than the stop"
    );
    // Clear enough, but into a static obstacle's margin: not passing, only a last resort.
    let mut into_static = evasion(0.008, 0.1);
    into_static.keeps_fixed = false;
    let pair = [into_static.clone(), evasion(0.006, 2.0)];
    assert_eq!(
        choose(&pair, 0.005, -0.01),
        Some(1),
        "the one that keeps both passes"
    );
    assert_eq!(
        choose(&pair[..1], 0.005, -0.01),
        Some(0),
        "the clearest escape"
    );
}

#[test]
fn an_obstacle_that_runs_into_the_base_is_found_from_its_motion_alone() {
    let robot = crate::robot::Robot::bundled().expect("bundled arm");
    // The base is a cylinder of radius 110 mm up to z = 190 mm (robots/README.md). A 50 mm sphere
    // shuttling towards its axis at 200 mm/s touches it once its centre is within 160 mm:
    // after (600 − 160) / 200 = 2.2 s.
    let scene = |to_x: f64| crate::geometry::Scene {
        workspace: crate::geometry::Workspace::new(
            Point3::new(-1.0, -1.0, 0.0),
            Point3::new(1.0, 1.0, 1.0),
        ),
        obstacles: vec![
            crate::geometry::Obstacle::fixed(Point3::new(0.0, 0.6, 0.5), 0.05),
            crate::geometry::Obstacle::sphere(
                0.05,
                crate::geometry::Motion::Shuttle {
                    from: Point3::new(0.6, 0.0, 0.1),
                    to: Point3::new(to_x, 0.0, 0.1),
                    speed_m_s: 0.2,
                    phase_m: 0.0,
                },
            ),
        ]
        .into(),
    };
    let hit = simulate::runs_into_the_base(&robot, &scene(0.14), 60.0).expect("runs into it");
    assert_eq!(hit.obstacle, 1);
    assert!((hit.t_s - 2.2).abs() < 0.01, "{hit:?}");
    // The base's link, not the shoulder's.
    assert!(
        robot
            .links
            .iter()
            .any(|l| l.name == hit.link && l.frame == 0),
        "{hit:?}"
    );
    // Not within the time given; and not at all when it turns back 10 mm short.
    assert_eq!(
        simulate::runs_into_the_base(&robot, &scene(0.14), 2.1),
        None
    );
    assert_eq!(
        simulate::runs_into_the_base(&robot, &scene(0.17), 60.0),
        None
    );
}

#[test]
fn plans_made_by_the_steps_or_a_planner_thread_ahead_or_behind_give_the_same_commands() {
    // The orbit cell three times over: its plans made by the steps themselves (the library's
    // way), handed out and back before the next step (a planner thread that keeps up), and
    // handed out and back only after the next step (a thread far behind: that step makes them
    // itself, and what comes back late is dropped). Every command is the same.
    let mut own = orbit_cell(SessionOptions::default());
    let mut ahead = orbit_cell(SessionOptions::default());
    let mut behind = orbit_cell(SessionOptions::default());
    let (mut handed, mut late) = (0, None);
    for k in 0..600 {
        let input = orbit_step(k as f64 * 0.02);
        let a = own.step(&input).expect("step");
        let b = ahead.step(&input).expect("step");
        let c = behind.step(&input).expect("step");
        assert!(!behind.plans_taken(), "the step made the plans itself");
        for (other, name) in [(&b, "ahead"), (&c, "behind")] {
            assert_eq!(a.positions_rad, other.positions_rad, "{name}, step {k}");
            assert_eq!(
                a.velocities_rad_s, other.velocities_rad_s,
                "{name}, step {k}"
            );
            assert_eq!(a.status, other.status, "{name}, step {k}");
        }
        if let Some(job) = ahead.take_plans() {
            assert!(ahead.plans_taken());
            ahead.adopt_plans(job.run());
            assert!(!ahead.plans_taken());
            handed += 1;
        }
        // Handed back a step late (after the step that made them again): dropped.
        if let Some(job) = late.take() {
            behind.adopt_plans(job);
        }
        if let Some(job) = behind.take_plans() {
            late = Some(job.run());
        }
    }
    assert!(handed >= 2, "the orbit asks for plans ({handed})");
    assert_eq!(own.stats().replans, ahead.stats().replans);
    assert_eq!(own.stats().replans, behind.stats().replans);
}

#[test]
fn an_evasion_into_a_static_obstacles_margin_is_marked_and_never_goes_within_a_millimetre() {
    // A static sphere 3 mm from the arm at `q1`, one small joint step from the start `q0`
    // that keeps the 5 mm margin: the motion to `q1` scores its clearance but is marked as
    // not keeping the margin from what is certain (an evasion of last resort); the motion on
    // to within half a millimetre of it scores −∞; the same motion short of the margin scores
    // its clearance, marked as keeping it.
    let s = bundled("arm-paper");
    let robot = s.request.robot.clone().expect("arm");
    let probe = session(&s);
    let (_, q0, _) = probe.commanded();
    let mut q1 = q0;
    q1[1] += 0.05;
    let tcp = |q: &Joints| Point3::from(robot.tcp_pose(q).translation.vector);
    let way = (tcp(&q1) - tcp(&q0)).normalize();
    let radius = 0.02;
    let sphere = |x: f64| Obstacle::fixed(tcp(&q1) + way * x, radius);
    let only = |o: Obstacle| Scene {
        workspace: s.request.problem.scene.workspace,
        obstacles: vec![o].into(),
    };
    let clearance = |q: &Joints, x: f64| {
        robot
            .collision
            .min_clearance(&robot, q, &only(sphere(x)), 0.0)
    };
    // Where along the way the sphere is 3 mm from the arm at q1 (bisection).
    let (mut near, mut far) = (0.0, 0.1);
    for _ in 0..60 {
        let mid = 0.5 * (near + far);
        if clearance(&q1, mid) < 0.003 {
            near = mid;
        } else {
            far = mid;
        }
    }
    let x = far;
    assert!((clearance(&q1, x) - 0.003).abs() < 1e-6);
    let margin = s.request.arm.safety_margin_m;
    assert!(
        margin > 0.003 && clearance(&q0, x) > margin,
        "q0 keeps the margin: {} (x {x})",
        clearance(&q0, x)
    );
    let mut cell = s.request.problem.clone();
    cell.scene.obstacles.retain(|o| o.is_static());
    let mut with = cell.scene.obstacles.to_vec();
    with.push(sphere(x));
    cell.scene.obstacles = with.into();
    let mut session = Session::new(
        Arc::clone(&robot),
        &cell,
        &s.request.arm,
        SessionOptions::default(),
    )
    .expect("starts");
    let period = session.options().period_s;
    let seg = |q1: Joints| Segment {
        q0,
        v0: Joints::zeros(robot.dof()),
        q1,
        v1: Joints::zeros(robot.dof()),
        period_s: period,
    };
    session.rebuild_scene(0.0);
    let into = session.score(&seg(q1), 0.0);
    assert!(
        !into.keeps_fixed && into.clearance_m.is_finite() && into.clearance_m <= 0.003 + 1e-6,
        "{into:?}"
    );
    // On along the way to 0.5 mm of it (bisection of the joint step): never.
    let (mut short, mut long) = (0.05, 0.2);
    let at = |step: f64| {
        let mut q = q0;
        q[1] += step;
        q
    };
    assert!(clearance(&at(long), x) < 0.0005, "the way runs into it");
    for _ in 0..60 {
        let mid = 0.5 * (short + long);
        if clearance(&at(mid), x) > 0.0005 {
            short = mid;
        } else {
            long = mid;
        }
    }
    assert!(clearance(&at(long), x) <= 0.0005 + 1e-6 && FIXED_FLOOR_M > 0.0005);
    let within = session.score(&seg(at(long)), 0.0);
    assert_eq!(within.clearance_m, f64::NEG_INFINITY, "{within:?}");
    assert!(!within.keeps_fixed);
    // Half the step: outside the margin, scored by its clearance.
    let mut half = q0;
    half[1] += 0.025;
    let c = clearance(&half, x);
    assert!(c > margin, "{c}");
    let scored = session.score(&seg(half), 0.0);
    assert!(
        scored.keeps_fixed && scored.clearance_m.is_finite() && scored.clearance_m <= c + 1e-9,
        "{scored:?} vs {c}"
    );
}

#[test]
fn a_track_is_grown_until_the_arm_can_have_reacted_and_be_at_rest() {
    // A sphere at rest far from the arm's way: grown by what the speed bound covers over the
    // next look and the stop after it — more the faster the arm moves.
    let mut session = orbit_cell(SessionOptions::default());
    let (r, bound, period) = (0.03, session.options().track_speed_bound_m_s, 0.02);
    let accel = session.limits.acceleration_rad_s2;
    let mut grown_while_moving = 0.0_f64;
    for k in 0..40 {
        let t = k as f64 * period;
        let input = StepInput {
            t_s: t,
            observed: vec![seen("still", t, Point3::new(-0.4, -0.4, 0.6), r)],
            ..StepInput::default()
        };
        session.step(&input).expect("step");
        // Reported at the command's time, a period after the observation.
        let (now, _, v) = session.commanded();
        let age = now - t;
        let to_rest = (0..v.len())
            .map(|j| v[j].abs() / accel[j])
            .fold(0.0, f64::max);
        let tracks = session.tracks();
        let (_, _, _, radius) = tracks.first().expect("tracked");
        let expected = r + bound * (age + 2.0 * period + to_rest);
        assert!(
            (radius - expected).abs() < 1e-9,
            "at {t}: {radius} against {expected}"
        );
        grown_while_moving = grown_while_moving.max(radius - r - bound * age);
    }
    assert!(
        grown_while_moving > bound * 2.0 * period + 1e-3,
        "the arm moved: {grown_while_moving}"
    );
}

#[test]
fn a_witness_evasion_gets_out_of_the_way_of_a_sphere_that_would_hit_the_arm_at_rest() {
    use crate::geometry::{Core, Motion, Obstacle};
    let s = bundled("arm-wrist");
    let session = session(&s);
    let robot = session.robot();
    let (_, q, v) = session.commanded();
    let tcp = session.tcp();
    // Coming in level from beyond the tool towards the base at 0.5 m/s: at the tool 0.8 s
    // in, and on through where the arm was.
    let inwards = -Vector3::new(tcp.x, tcp.y, 0.0).normalize();
    let incoming = Obstacle {
        radius_m: 0.04,
        motion: Motion::ConstantVelocity {
            start: tcp - inwards * 0.4,
            velocity_m_s: inwards * 0.5,
        },
        core: Core::Point,
    };
    let truth = crate::geometry::Scene {
        obstacles: vec![incoming].into(),
        ..s.request.problem.scene.clone()
    };
    let period = 0.02;
    // Staying at rest is a contact...
    let rest = Segment {
        q0: q,
        v0: v,
        q1: q,
        v1: v,
        period_s: period,
    };
    assert!(simulate::true_clearance(robot, &truth, &rest, 0.8, 0.5).is_err());
    // ...that a witness from rest at 0.3 s avoids, clear until 1.3 s.
    let start = simulate::WitnessStart { q, v, t_s: 0.3 };
    let w = simulate::witness_clearance(robot, &truth, &session.limits, &start, 1.3, period);
    assert!(w > 0.0, "{w}");
    // Too late (from rest at 0.78 s) no witness keeps clear.
    let late = simulate::WitnessStart { t_s: 0.78, ..start };
    let w = simulate::witness_clearance(robot, &truth, &session.limits, &late, 1.3, period);
    assert!(w <= 0.0, "{w}");
}
