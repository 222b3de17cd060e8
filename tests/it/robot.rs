//! The arm: IK over random reachable poses, warm-started IK along a Cartesian line.

use armplan::robot::Robot;
use armplan::robot::ik::{IkMode, IkOptions};
use nalgebra::{Isometry3, Translation3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use armplan::robot::{HOME_RAD, Joints};

#[test]
fn ik_solves_at_least_99_5_percent_of_10000_random_reachable_poses() {
    let r = Robot::bundled().expect("loads");
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let opts = IkOptions::default();
    let n = 10_000;
    let mut solved = 0;
    for k in 0..n {
        let q = Joints::from_fn(6, |j| {
            let (lo, hi) = (r.joints[j].lower_rad, r.joints[j].upper_rad);
            rng.random_range(lo.max(-3.1)..=hi.min(3.1))
        });
        let target = r.tcp_pose(&q);
        match r.solve_ik(
            &target,
            &Joints::from(HOME_RAD),
            &IkOptions { seed: k, ..opts },
        ) {
            Ok(s) => {
                let got = r.tcp_pose(&s.q);
                let dp = (got.translation.vector - target.translation.vector).norm();
                let dr = (target.rotation * got.rotation.inverse()).angle();
                assert!(
                    dp <= 1e-5 && dr <= 1e-4,
                    "claimed success with {dp} m, {dr} rad"
                );
                assert!(r.within_limits(&s.q));
                solved += 1;
            }
            Err(e) => eprintln!("pose {k}: {e}"),
        }
    }
    let rate = solved as f64 / n as f64;
    assert!(rate >= 0.995, "success rate {rate}");
}

#[test]
fn warm_started_ik_follows_a_millimetre_line_without_jumps() {
    let r = Robot::bundled().expect("loads");
    let start = r.tcp_pose(&Joints::from(HOME_RAD));
    let mut q = Joints::from(HOME_RAD);
    let opts = IkOptions {
        restarts: 0,
        ..IkOptions::default()
    };
    for k in 1..=200 {
        let target = Isometry3::from_parts(
            Translation3::from(
                start.translation.vector + nalgebra::Vector3::new(0.0, 0.001, 0.0005) * k as f64,
            ),
            start.rotation,
        );
        let s = r
            .solve_ik(&target, &q, &opts)
            .expect("warm start converges");
        let jump = q
            .iter()
            .zip(&s.q)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(jump < 0.02, "step {k}: a joint moved {jump} rad for 1 mm");
        assert!(s.iterations <= 5, "step {k}: {} iterations", s.iterations);
        q = s.q;
    }
    let opts = IkOptions {
        mode: IkMode::Position,
        ..opts
    };
    assert!(r.solve_ik(&start, &q, &opts).is_ok());
}

/// The bundled arm-paper scene, the bundled robot, the kept (downward) tool orientation and the
/// start configuration reaching the scene's start with it.
fn arm_paper_setup() -> (
    armplan::scenario::Scenario,
    Robot,
    nalgebra::UnitQuaternion<f64>,
    Joints,
) {
    let s = match armplan::scenario::Scenario::bundled("arm-paper") {
        Some(Ok(s)) => s,
        other => panic!("{other:?}"),
    };
    let r = Robot::bundled().expect("loads");
    let down = r.tcp_pose(&Joints::from(HOME_RAD)).rotation;
    let start = Isometry3::from_parts(Translation3::from(s.request.problem.start.coords), down);
    let q0 = r
        .solve_ik(&start, &Joints::from(HOME_RAD), &IkOptions::default())
        .expect("start pose")
        .q;
    (s, r, down, q0)
}

#[test]
fn the_arm_paper_tcp_plan_becomes_a_smooth_joint_path_with_per_link_clearances() {
    use armplan::plan::{PlanContext, PlannerKind};
    use armplan::robot::trajectory::{self, PathOptions};

    let (s, r, down, q0) = arm_paper_setup();
    let plan = PlannerKind::SdsFcDwa
        .planner()
        .plan(&s.request.problem, &mut PlanContext::default())
        .expect("the TCP plan");
    let times = plan.times_s.as_ref().expect("timed");
    let jp = trajectory::to_joint_path(
        &r,
        &plan.path,
        times,
        &armplan::robot::ToolOrientation::kept(down),
        q0,
        &PathOptions::default(),
    )
    .expect("converts");
    assert!(jp.q.len() >= plan.path.len());
    for (q, p) in jp.q.iter().zip(&jp.tcp) {
        assert!(r.within_limits(q));
        assert!((r.tcp_pose(q).translation.vector - p.coords).norm() < 1e-5);
    }
    for w in jp.q.windows(2) {
        assert!(trajectory::largest_step(&w[0], &w[1]).1 <= 0.1);
    }
}

#[test]
fn on_arm_paper_the_straight_motion_hits_the_tool_and_the_runner_re_plans_around_it() {
    use armplan::plan::PlanContext;
    use armplan::plan::straight::straight_motion;
    use armplan::robot::arm::{self, ArmError};
    use armplan::scenario::runner;

    let (s, r, _, _) = arm_paper_setup();
    // design §7: the moving sphere must really cross the straight-line motion.
    let straight = straight_motion(
        s.request.problem.start,
        s.request.problem.goal,
        &s.request.problem.agent,
    );
    let tip = crate::sampled_min_clearance(
        &s.request.problem.scene,
        &straight.path,
        straight.times_s.as_deref().expect("timed"),
        s.request.problem.agent.radius_m,
    );
    assert!(tip > 0.0, "the tip passes below the sphere: {tip}");
    match arm::arm_plan(&r, &s.request.problem.scene, &straight, &s.request.arm) {
        Err(ArmError::Collision {
            link,
            obstacle,
            t_s,
            clearance_m,
            ..
        }) => {
            assert_eq!(link, "tool");
            assert_eq!(obstacle, Some(2), "the moving sphere");
            assert!(clearance_m < 0.0, "a real contact: {clearance_m}");
            assert!(t_s > 1.0 && t_s < 4.0, "early in the motion: {t_s}");
        }
        other => panic!("the straight motion must hit the arm: {other:?}"),
    }
    // The default planner's run: its first plan gets the tool out of the way (the body's
    // guard keeps the window's choices clear of the moving sphere at and between its
    // placements), every link clear by the margin at every point.
    let run = runner::run(&s, s.request.planner, PlanContext::default());
    let done = run.outcome().expect("a plan");
    let a = done.arm.as_ref().expect("arm plan");
    assert!(!a.replanned);
    assert!(a.min_clearance.distance_m >= s.request.arm.safety_margin_m);
    let jt = &a.trajectory;
    for (q, t) in jt.positions_rad.iter().zip(&jt.t_s) {
        let (c, link) = crate::independent_arm_clearance(q, &s.request.problem.scene, *t);
        assert!(
            c >= s.request.arm.safety_margin_m - 1e-9,
            "{link} at {c} m, t = {t}"
        );
    }
}

#[test]
fn the_forearm_scene_collides_on_the_straight_motion_and_its_plan_does_not() {
    use armplan::plan::straight::straight_motion;
    use armplan::plan::{PlanContext, PlannerKind};
    use armplan::robot::arm::{self, ArmError};
    use armplan::scenario::{Scenario, runner};

    let s = match Scenario::bundled("arm-forearm") {
        Some(Ok(s)) => s,
        other => panic!("{other:?}"),
    };
    let r = s.request.robot.clone().expect("arm scene");
    let straight = straight_motion(
        s.request.problem.start,
        s.request.problem.goal,
        &s.request.problem.agent,
    );
    // The tip and the distal links are clear of the sphere on the straight motion...
    let (derived, _) =
        armplan::robot::distal::with_distal_links(&r, &s.request.problem, &Default::default())
            .expect("derived");
    let distal = crate::sampled_min_clearance(
        &derived.scene,
        &straight.path,
        straight.times_s.as_deref().expect("timed"),
        0.0,
    );
    assert!(
        distal > 0.0,
        "tip, tool, flange and wrist are clear: {distal}"
    );
    // ... the forearm is not.
    match arm::arm_plan(&r, &s.request.problem.scene, &straight, &s.request.arm) {
        Err(ArmError::Collision { link, obstacle, .. }) => {
            assert_eq!(link, "forearm");
            assert_eq!(obstacle, Some(0));
        }
        other => panic!("the forearm must be hit: {other:?}"),
    }
    for planner in [
        PlannerKind::Sds,
        PlannerKind::SdsFcDwa,
        PlannerKind::RrtStar,
    ] {
        let run = runner::run(&s, planner, PlanContext::default());
        let done = run.outcome().unwrap_or_else(|e| panic!("{planner}: {e}"));
        let a = done.arm.as_ref().expect("arm plan");
        assert!(a.fallback.is_none(), "{planner}: a Cartesian plan");
        // SDS has the whole arm in its energy: its first plan keeps the forearm clear. RRT*
        // plans the tip only: its first plan hits the forearm and is re-planned.
        assert_eq!(
            a.replanned,
            planner == PlannerKind::RrtStar,
            "{planner}: re-planned"
        );
        let forearm = r
            .links
            .iter()
            .position(|l| l.name == "forearm")
            .expect("forearm");
        assert!(
            a.per_link[forearm].distance_m >= s.request.arm.safety_margin_m,
            "{planner}"
        );
        let jt = &a.trajectory;
        for (q, t) in jt.positions_rad.iter().zip(&jt.t_s) {
            let (c, link) = crate::independent_arm_clearance(q, &s.request.problem.scene, *t);
            assert!(
                c >= s.request.arm.safety_margin_m - 1e-9,
                "{planner}: {link} at {c} m"
            );
        }
    }
}

#[test]
fn the_wrist_scene_turns_the_wrist_past_90_degrees_without_a_jump() {
    use armplan::plan::{PlanContext, PlannerKind};
    use armplan::scenario::{Scenario, runner};

    let s = match Scenario::bundled("arm-wrist") {
        Some(Ok(s)) => s,
        other => panic!("{other:?}"),
    };
    let run = runner::run(&s, PlannerKind::Sds, PlanContext::default());
    let done = run.outcome().expect("a plan");
    let jt = &done.arm.as_ref().expect("arm plan").trajectory;
    let first = jt.positions_rad.first().expect("points");
    let last = jt.positions_rad.last().expect("points");
    // J6 follows J1 to keep the tool pointing down: both turn by more than 90°.
    assert!(
        (last[5] - first[5]).abs() > 90f64.to_radians(),
        "J6 {first:?} -> {last:?}"
    );
    assert!((last[0] - first[0]).abs() > 90f64.to_radians());
    for w in jt.positions_rad.windows(2) {
        for (j, (b, a)) in w[1].iter().zip(&w[0]).enumerate() {
            assert!((b - a).abs() <= 0.1 + 1e-12, "J{} jumps", j + 1);
        }
    }
    // The tool keeps its orientation at every point.
    let r = s.request.robot.clone().expect("arm");
    let down = r.tcp_pose(first).rotation;
    for q in &jt.positions_rad {
        assert!((r.tcp_pose(q).rotation.inverse() * down).angle() < 1e-3);
    }
}

/// A local planner's arm motion keeps the planner's timing only where something moves: among
/// static obstacles (`arm-wrist`) FC-DWA's path is timed as fast as the joints allow, and the
/// TCP path no longer carries the planner's times; with a moving sphere (`arm-paper`) the
/// trajectory is the planner's timing.
#[test]
fn a_local_plan_among_static_obstacles_is_retimed_and_among_moving_ones_keeps_its_timing() {
    use armplan::plan::{PlanContext, PlannerKind};
    use armplan::scenario::{Scenario, runner};

    let run = |name: &str| {
        let s = match Scenario::bundled(name) {
            Some(Ok(s)) => s,
            other => panic!("{other:?}"),
        };
        let run = runner::run(&s, PlannerKind::FcDwa, PlanContext::default());
        run.outcome().expect("a plan").clone()
    };
    let wrist = run("arm-wrist");
    let planned_s = wrist.plan.trace.last().expect("trace").t_s;
    let arm = wrist.arm.as_ref().expect("arm plan");
    let moved_s = *arm.trajectory.t_s.last().expect("times");
    assert!(wrist.plan.times_s.is_none());
    assert!(
        moved_s < 0.6 * planned_s,
        "timed by the joints: {moved_s} s against the planner's {planned_s} s"
    );
    let paper = run("arm-paper");
    let times = paper.plan.times_s.as_ref().expect("the planner's times");
    let arm = paper.arm.as_ref().expect("arm plan");
    let end = *arm.trajectory.t_s.last().expect("times");
    assert!((end - times.last().expect("times")).abs() < 1e-6, "{end}");
}

#[test]
fn a_static_arm_plan_is_timed_within_the_joint_limits_from_rest_to_rest() {
    use armplan::plan::{PlanContext, PlannerKind};
    use armplan::robot::timing::{self, JointLimits};
    use armplan::robot::trajectory::{self, PathOptions};

    let (s, r, down, q0) = arm_paper_setup();
    let plan = PlannerKind::Sds
        .planner()
        .plan(&s.request.problem, &mut PlanContext::default())
        .expect("SDS path");
    let untimed = vec![0.0; plan.path.len()];
    let jp = trajectory::to_joint_path(
        &r,
        &plan.path,
        &untimed,
        &armplan::robot::ToolOrientation::kept(down),
        q0,
        &PathOptions::default(),
    )
    .expect("joint path");
    let limits = JointLimits {
        velocity_rad_s: Joints::from_fn(6, |j| r.joints[j].velocity_rad_s),
        acceleration_rad_s2: Joints::from_fn(6, |j| {
            r.joints[j].acceleration_rad_s2.expect("side file")
        }),
    };
    let t = timing::time_optimal(&jp.q, &limits).expect("timed");
    assert_eq!(t[0], 0.0);
    assert!(t.windows(2).all(|w| w[1] >= w[0]));
    let (rv, ra) = timing::limit_ratios(&jp.q, &t, &limits);
    assert!(
        rv <= 1.0 + 1e-9 && ra <= 1.0 + 1e-9,
        "velocity {rv}, acceleration {ra}"
    );
    assert!(
        rv > 0.5 || ra > 0.5,
        "as fast as the limits allow: {rv} {ra}"
    );
    let (v, _) = timing::finite_differences(&jp.q, &t);
    let first = v.first().expect("segments");
    assert!(
        first
            .iter()
            .all(|x| x.abs() < 0.5 * limits.velocity_rad_s[0]),
        "starts gently from rest"
    );
}

#[test]
fn a_tool_hit_that_the_tip_misses_is_re_planned_with_the_distal_links() {
    use armplan::plan::{PlanContext, PlannerKind};
    use armplan::robot::arm;
    use armplan::scenario::{Scenario, runner};

    let s = Scenario::load(&crate::fixture("tool-under-sphere.toml")).expect("fixture");
    let r = s.request.robot.clone().expect("an arm scenario");
    // The straight tip path is clear, but the tool above it is not.
    let straight = PlannerKind::Sds
        .planner()
        .plan(&s.request.problem, &mut PlanContext::default())
        .expect("SDS keeps the straight line");
    let straight_length = armplan::plan::metrics::path_length(&straight.path);
    assert!(
        (straight_length - 0.3).abs() < 1e-3,
        "straight: {straight_length}"
    );
    let first = arm::arm_plan(&r, &s.request.problem.scene, &straight, &s.request.arm);
    assert!(
        matches!(&first, Err(arm::ArmError::Collision { link, .. }) if link == "tool" || link == "flange" || link == "wrist"),
        "{first:?}"
    );
    // The distal links: the tool, flange and wrist, all above the tip.
    let distal =
        armplan::robot::distal::distal_shapes(&r, &s.request.problem.start, &s.request.arm)
            .expect("start pose");
    assert!(distal.len() >= 3);
    for d in &distal {
        assert!(d.a.z >= -1e-9 && d.b.z >= -1e-9, "above the tip: {d:?}");
    }
    // A planner of the tip alone (RRT*): the runner re-plans with the distal links and the
    // arm plan clears every link.
    let run = runner::run(&s, PlannerKind::RrtStar, PlanContext::default());
    let done = run.outcome().expect("re-planned");
    let arm_plan = done.arm.as_ref().expect("arm plan");
    assert!(arm_plan.replanned && arm_plan.fallback.is_none());
    assert!(arm_plan.min_clearance.distance_m > 0.0);
    assert!(done.metrics.path_length_m > 0.3 + 1e-3, "the tip detours");
    // SDS, with the whole arm in its energy, detours on its first plan.
    let run = runner::run(&s, PlannerKind::Sds, PlanContext::default());
    let done = run.outcome().expect("planned");
    let arm_plan = done.arm.as_ref().expect("arm plan");
    assert!(!arm_plan.replanned && arm_plan.fallback.is_none());
    assert!(arm_plan.min_clearance.distance_m >= s.request.arm.safety_margin_m);
    assert!(done.metrics.path_length_m > 0.3 + 1e-3, "the tip detours");
}

#[test]
fn a_dynamic_plan_too_fast_for_the_joints_is_slowed_down_and_redone() {
    use armplan::plan::{PlanContext, PlannerKind};
    use armplan::robot::arm;
    use armplan::robot::timing;
    use armplan::scenario::{Scenario, runner};

    // The bundled arm with joints that accelerate at 0.05 rad/s² only.
    let side = "home_rad = [0.0, 0.0, 1.5707963267948966, 0.0, 1.5707963267948966, 0.0]\n\
                [acceleration_limits]\nJ1 = 0.05\nJ2 = 0.05\nJ3 = 0.05\nJ4 = 0.05\nJ5 = 0.05\nJ6 = 0.05\n\
                [tool]\nlink = \"tool\"\nradius = 0.02\n[collision]\nsafety_margin = 0.002\nsrdf = \"melfa-rv4fl.srdf\"\n";
    let slow = Robot::from_urdf_str_with_srdf(
        "slow",
        armplan::robot::BUNDLED_URDF,
        Some(side),
        armplan::robot::BUNDLED_SRDF,
    )
    .expect("loads");
    let mut s = match Scenario::bundled("arm-forearm") {
        Some(Ok(s)) => s,
        other => panic!("{other:?}"),
    };
    let fast = runner::run(&s, PlannerKind::FcDwa, PlanContext::default());
    let fast_s = fast
        .outcome()
        .expect("plans")
        .arm
        .as_ref()
        .expect("arm")
        .trajectory
        .t_s
        .last()
        .copied()
        .expect("points");
    s.request.robot = Some(std::sync::Arc::new(slow.clone()));
    let run = runner::run(&s, PlannerKind::FcDwa, PlanContext::default());
    let done = run.outcome().expect("re-planned slower");
    let a = done.arm.as_ref().expect("arm plan");
    assert!(a.replanned);
    let limits = arm::joint_limits(&slow);
    let (rv, ra) = timing::limit_ratios(&a.trajectory.positions_rad, &a.trajectory.t_s, &limits);
    assert!(
        rv <= 1.0 && ra <= 1.0,
        "within the slow joints' limits: {rv} {ra}"
    );
    let slow_s = a.trajectory.t_s.last().copied().expect("points");
    assert!(slow_s > fast_s, "slower: {slow_s} s against {fast_s} s");
}

/// Seeded random arm scenes: a returned plan is safe at every trajectory point (by the
/// margin) and between points (joint-space interpolation, obstacles moving), by the
/// independent check; a plan that cannot be made safe is a named failure.
#[test]
fn random_arm_scenes_return_safe_plans_or_named_failures() {
    use armplan::plan::{PlanContext, PlannerKind};
    use armplan::robot::arm;
    let done_robot =
        |run: &armplan::scenario::runner::Run| run.robot.clone().expect("an arm scene");
    use armplan::scenario::{Scenario, runner};
    use rand::Rng;

    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let mut successes = 0;
    let mut runs = 0;
    // Scenes 24 … 35: boxes, cylinders and capsules, turned at random, beside spheres.
    for i in 0..36 {
        let mut p = |lo: f64, hi: f64| rng.random_range(lo..hi);
        let start = [p(150.0, 450.0), p(-300.0, 300.0), p(150.0, 400.0)];
        let goal = [p(150.0, 450.0), p(-300.0, 300.0), p(150.0, 400.0)];
        let mut obstacles = String::new();
        for k in 0..(1 + i % 4) {
            let c = [p(100.0, 550.0), p(-350.0, 350.0), p(100.0, 600.0)];
            let r = p(20.0, 50.0);
            let turn = [p(-1.0, 1.0), p(-1.0, 1.0), p(-1.0, 1.0), p(0.2, 1.0)];
            let quaternion = format!(
                "quaternion_xyzw = [{}, {}, {}, {}]\n",
                turn[0], turn[1], turn[2], turn[3]
            );
            let shape = match (i >= 24).then_some(k % 3) {
                Some(0) => format!(
                    "shape = \"box\"\nsize = [{}, {}, {}]\n{quaternion}",
                    p(30.0, 160.0),
                    p(30.0, 160.0),
                    p(20.0, 100.0)
                ),
                Some(1) => format!(
                    "shape = \"cylinder\"\nlength = {}\nradius = {r}\n{quaternion}",
                    p(60.0, 300.0)
                ),
                Some(_) => format!(
                    "shape = \"capsule\"\nlength = {}\nradius = {r}\n{quaternion}",
                    p(40.0, 200.0)
                ),
                None => format!("radius = {r}\n"),
            };
            obstacles += &format!(
                "[[obstacles]]\ncenter = [{}, {}, {}]\n{shape}",
                c[0], c[1], c[2]
            );
            if k == 0 && i % 2 == 0 {
                obstacles += &format!(
                    "motion = {{ kind = \"shuttle\", to = [{}, {}, {}], speed = {} }}\n",
                    c[0] - 200.0,
                    c[1],
                    c[2],
                    p(40.0, 160.0)
                );
            }
        }
        let text = format!(
            "name = \"random-arm-{i}\"\nunits = \"mm\"\nrobot = \"bundled\"\n\
             start = [{}, {}, {}]\ngoal = [{}, {}, {}]\n\
             [workspace]\nmin = [-650, -650, 0]\nmax = [650, 650, 1100]\n{obstacles}\
             [agent]\nradius = 20\ngoal_tolerance = 15\n",
            start[0], start[1], start[2], goal[0], goal[1], goal[2]
        );
        let s = match Scenario::parse("random", &text) {
            Ok(s) => s,
            Err(e) => panic!("scene {i}: {e}\n{text}"),
        };
        // Every planner on a quarter of the scenes, the four arm defaults on more.
        let planners: &[PlannerKind] = if i % 4 == 0 {
            &PlannerKind::ALL
        } else if i % 4 == 2 {
            &[
                PlannerKind::Sds,
                PlannerKind::SdsFcDwa,
                PlannerKind::FcDwa,
                PlannerKind::RrtStar,
            ]
        } else {
            &[PlannerKind::Sds, PlannerKind::RrtStar]
        };
        for &planner in planners {
            runs += 1;
            let run = runner::run(&s, planner, PlanContext::new(0, None));
            let done = match run.outcome() {
                Ok(d) => d,
                Err(e) => {
                    assert!(!e.to_string().is_empty(), "a named failure: {}", e.code());
                    eprintln!("scene {i} {planner}: {}", e);
                    continue;
                }
            };
            successes += 1;
            let jt = &done.arm.as_ref().expect("an arm plan").trajectory;
            let margin = s.request.arm.safety_margin_m;
            let limits = arm::joint_limits(&done_robot(&run));
            let (qs, vs, accs, ts) = (
                &jt.positions_rad,
                &jt.velocities_rad_s,
                &jt.accelerations_rad_s2,
                &jt.t_s,
            );
            // At rest at both ends, times strictly increasing.
            let last = qs.len() - 1;
            assert!(
                vs[0].iter().chain(&vs[last]).all(|v| v.abs() < 1e-9),
                "scene {i} {planner}: rest"
            );
            assert!(
                ts.windows(2).all(|w| w[1] > w[0]),
                "scene {i} {planner}: times increase"
            );
            // Exactly at the goal (0.1 mm), with the start's kept orientation.
            let robot = done_robot(&run);
            let (p_start, p_end) = (robot.tcp_pose(&qs[0]), robot.tcp_pose(&qs[last]));
            let off_mm = (p_end.translation.vector * 1e3 - nalgebra::Vector3::from(goal)).norm();
            assert!(off_mm <= 0.1, "scene {i} {planner}: {off_mm} mm short");
            assert!(
                (p_start.rotation.inverse() * p_end.rotation).angle() < 1e-4,
                "scene {i} {planner}: orientation kept"
            );
            for (k, (q, t)) in qs.iter().zip(ts).enumerate() {
                let (c, link) = crate::independent_arm_clearance(q, &s.request.problem.scene, *t);
                assert!(
                    c >= margin - 1e-9,
                    "scene {i} {planner}: {link} at {c} m, t = {t}"
                );
                if k == 0 {
                    continue;
                }
                // The stated interpolation (README): a cubic per interval whose acceleration
                // is linear between the reported points. Integrating the reported (q, v, a)
                // reproduces the next point, and the motion keeps the limits and the safety
                // margin everywhere on a fine resampling.
                let (q0, v0, a0, t0) = (&qs[k - 1], &vs[k - 1], &accs[k - 1], ts[k - 1]);
                let h = t - t0;
                let jerk = Joints::from_fn(6, |j| (accs[k][j] - a0[j]) / h);
                let at = |s: f64| -> ([f64; 6], [f64; 6], [f64; 6]) {
                    (
                        std::array::from_fn(|j| {
                            q0[j] + v0[j] * s + a0[j] * s * s / 2.0 + jerk[j] * s * s * s / 6.0
                        }),
                        std::array::from_fn(|j| v0[j] + a0[j] * s + jerk[j] * s * s / 2.0),
                        std::array::from_fn(|j| a0[j] + jerk[j] * s),
                    )
                };
                let (q1, v1, _) = at(h);
                for j in 0..6 {
                    assert!(
                        (q1[j] - q[j]).abs() < 1e-7,
                        "scene {i} {planner}: position {k} {j}"
                    );
                    assert!(
                        (v1[j] - vs[k][j]).abs() < 1e-5,
                        "scene {i} {planner}: velocity {k} {j}"
                    );
                }
                for f in 1..8 {
                    let (qm, vm, am) = at(h * f as f64 / 8.0);
                    for j in 0..6 {
                        assert!(vm[j].abs() <= limits.velocity_rad_s[j] * (1.0 + 1e-6));
                        assert!(am[j].abs() <= limits.acceleration_rad_s2[j] * (1.0 + 1e-6));
                    }
                    let tm = t0 + h * f as f64 / 8.0;
                    let (c, link) =
                        crate::independent_arm_clearance(&qm, &s.request.problem.scene, tm);
                    assert!(
                        c >= margin - 1e-6,
                        "scene {i} {planner}: {link} at {c} m between points (margin {margin})"
                    );
                }
            }
            // `min_arm_clearance` is a lower bound over the whole motion, and keeps the margin.
            let a = done.arm.as_ref().expect("arm");
            assert!(a.min_clearance.distance_m >= margin - 1e-9);
            assert!(
                jt.clearance_m
                    .iter()
                    .all(|c| *c >= a.min_clearance.distance_m - 1e-12)
            );
        }
    }
    eprintln!("random arm scenes: {successes} of {runs} runs planned");
    assert!(
        successes * 2 >= runs,
        "most random scenes are planned: {successes}/{runs}"
    );
}
