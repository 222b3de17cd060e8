use super::*;
use crate::geometry::{Motion, Obstacle, Workspace};

fn rest(p: [f64; 3]) -> AgentState {
    AgentState {
        position: Point3::from(p),
        yaw_rad: 0.0,
        pitch_rad: 0.0,
        v_m_s: 0.0,
        r_rad_s: 0.0,
        q_rad_s: 0.0,
    }
}

fn empty() -> Scene {
    Scene {
        workspace: Workspace::new(Point3::origin(), Point3::new(10.0, 10.0, 10.0)),
        obstacles: vec![].into(),
    }
}

#[test]
fn along_the_path_dist_does_not_penalise_speed_and_the_rollout_reading_does() {
    // A sphere (radius 1, dist cap 2 m) beside the way: the straight line passes 0.3 m from
    // it 1.5 m ahead.
    let scene = Scene {
        obstacles: vec![Obstacle::fixed(Point3::new(6.5, 6.3, 5.0), 1.0)].into(),
        ..empty()
    };
    let state = AgentState {
        v_m_s: 0.5,
        ..rest([5.0, 5.0, 5.0])
    };
    let straight = |mode: DistMode| {
        let params = DwaParams {
            dist_mode: mode,
            ..DwaParams::default()
        };
        let mut dwa = Dwa::new(scene.clone(), AgentParams::default(), params);
        dwa.step(
            &state,
            0.0,
            &Point3::new(9.0, 5.0, 5.0),
            &TRADITIONAL_WEIGHTS,
        );
        dwa.candidates()
            .iter()
            .filter(|c| c.admissible && c.command.r_rad_s == 0.0 && c.command.q_rad_s == 0.0)
            .map(|c| (c.command.v_m_s, c.dist_m))
            .collect::<Vec<_>>()
    };
    let path = straight(DistMode::Path);
    assert!(path.len() >= 2, "{path:?}");
    // Along the straight path the closest approach, 0.3 m, at every speed.
    for (_, d) in &path {
        assert!((d - 0.3).abs() < 1e-9, "{path:?}");
    }
    // Over the timed rollout, faster is nearer: the speed penalty design §3 removed.
    let rollout = straight(DistMode::Rollout);
    let (slow, fast) = (rollout[0], rollout[rollout.len() - 1]);
    assert!(fast.0 > slow.0 && fast.1 < slow.1, "{rollout:?}");
}

#[test]
fn table_3_gives_36_candidates_in_mid_flight() {
    let agent = AgentParams::default();
    let state = AgentState {
        v_m_s: 1.0,
        ..rest([5.0, 5.0, 5.0])
    };
    let mut dwa = Dwa::new(empty(), agent, DwaParams::default());
    let d = dwa.step(
        &state,
        0.0,
        &Point3::new(9.0, 5.0, 5.0),
        &TRADITIONAL_WEIGHTS,
    );
    assert_eq!(d.candidates, 36);
    assert_eq!(d.admissible, 36);
    // From rest the speed window is [0, 0.08]: speeds 0 and 0.05.
    let d = dwa.step(
        &rest([5.0, 5.0, 5.0]),
        0.0,
        &Point3::new(9.0, 5.0, 5.0),
        &TRADITIONAL_WEIGHTS,
    );
    assert_eq!(d.candidates, 18);
}

#[test]
fn braking_distance_follows_eq_14() {
    // v = 0.2, a dt = 0.08: v(1) = 0.12, v(2) = 0.04, then stopped.
    assert!((braking_distance(0.2, 0.8, 0.1) - 0.016).abs() < 1e-12);
    assert_eq!(braking_distance(0.0, 0.8, 0.1), 0.0);
    // At 2 m/s: 24 positive steps, L = 0.1 (24·2 − 0.08·300) = 2.4 m.
    assert!((braking_distance(2.0, 0.8, 0.1) - 2.4).abs() < 1e-9);
}

#[test]
fn advancing_moves_along_the_heading_with_z_up() {
    let s = AgentState {
        pitch_rad: 1.3,
        ..rest([0.0, 0.0, 0.0])
    };
    let n = s.advance(
        Command {
            v_m_s: 1.0,
            r_rad_s: 0.0,
            q_rad_s: 0.5,
        },
        1.0,
        80f64.to_radians(),
    );
    assert!(
        (n.pitch_rad - 80f64.to_radians()).abs() < 1e-12,
        "pitch clamped"
    );
    assert_eq!(n.q_rad_s, 0.0, "no pitch rate left at the limit");
    assert!(n.position.z > 0.98 && n.position.x > 0.0 && n.position.y.abs() < 1e-12);
    let level = rest([0.0, 0.0, 0.0]).advance(
        Command {
            v_m_s: 2.0,
            r_rad_s: 0.0,
            q_rad_s: 0.0,
        },
        0.5,
        1.0,
    );
    assert!((level.position - Point3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
}

#[test]
fn a_blocked_way_ahead_excludes_the_fast_candidates() {
    let mut scene = empty();
    scene
        .obstacles
        .push(Obstacle::fixed(Point3::new(5.4, 5.0, 5.0), 1.0));
    let agent = AgentParams::default();
    let mut dwa = Dwa::new(scene, agent, DwaParams::default());
    let state = AgentState {
        v_m_s: 0.5,
        ..rest([3.0, 5.0, 5.0])
    };
    let d = dwa.step(
        &state,
        0.0,
        &Point3::new(9.0, 5.0, 5.0),
        &TRADITIONAL_WEIGHTS,
    );
    let cmd = d
        .command
        .expect("the slowest candidates stop short of the sphere");
    // Within 3 s, anything at 0.47 m/s or more reaches the sphere's surface at x = 4.4.
    for c in dwa.candidates() {
        if c.command.v_m_s >= 0.47 {
            assert!(!c.admissible, "{c:?}");
        }
    }
    assert!(cmd.v_m_s < 0.47, "it slows down: {cmd:?}");
    assert!(d.admissible > 0 && d.admissible < d.candidates);
}

#[test]
fn a_sphere_running_into_the_braking_agent_makes_it_evade() {
    // From the side at 1 m/s, aimed at where braking would stop the agent.
    let scene = Scene {
        obstacles: vec![Obstacle::sphere(
            0.5,
            Motion::ConstantVelocity {
                start: Point3::new(5.05, 7.5, 5.0),
                velocity_m_s: Vector3::new(0.0, -1.0, 0.0),
            },
        )]
        .into(),
        ..empty()
    };
    let state = AgentState {
        v_m_s: 0.3,
        ..rest([5.0, 5.0, 5.0])
    };
    let mut dwa = Dwa::new(scene, AgentParams::default(), DwaParams::default());
    dwa.step(
        &state,
        0.0,
        &Point3::new(9.0, 5.0, 5.0),
        &TRADITIONAL_WEIGHTS,
    );
    let brake = dwa.brake(&state);
    let braking = dwa.contact(&state, brake, true);
    assert!(braking.0 <= dwa.horizon, "braking is hit: {braking:?}");
    let evade = dwa.fallback(&state);
    assert_ne!(evade, brake);
    let evading = dwa.contact(&state, evade, false);
    assert!(evading.0 > braking.0, "{evading:?} vs {braking:?}");
    // Where braking stops short of everything, the fallback is braking (design §3).
    let mut calm = Dwa::new(empty(), AgentParams::default(), DwaParams::default());
    calm.step(
        &state,
        0.0,
        &Point3::new(9.0, 5.0, 5.0),
        &TRADITIONAL_WEIGHTS,
    );
    assert_eq!(calm.fallback(&state), calm.brake(&state));
}

#[test]
fn the_yaw_heading_fades_for_a_target_straight_above() {
    let c = Candidate {
        command: Command {
            v_m_s: 0.0,
            r_rad_s: 0.0,
            q_rad_s: 0.0,
        },
        clearance_m: f64::INFINITY,
        dist_m: 1.0,
        admissible: true,
        arrives: false,
        end: Point3::new(5.0, 5.0, 5.0),
        end_yaw_sin_cos: 2.0f64.sin_cos(),
        end_pitch_rad: 0.3,
        end_pitch_sin_cos: 0.3f64.sin_cos(),
    };
    let above = Point3::new(5.001, 5.0, 9.0);
    assert!((yaw_heading_error(&c, &above, YawHeading::Paper) - 2.0).abs() < 1e-3);
    for mode in [YawHeading::CosPitch, YawHeading::Spherical] {
        assert!(yaw_heading_error(&c, &above, mode) < 1e-3, "{mode:?}");
    }
    // Level with the agent, every reading is the paper's.
    let level = Candidate {
        end_pitch_rad: 0.0,
        end_pitch_sin_cos: (0.0, 1.0),
        ..c
    };
    let ahead = Point3::new(9.0, 5.0, 5.0);
    for mode in [YawHeading::CosPitch, YawHeading::Spherical] {
        let e = yaw_heading_error(&level, &ahead, mode);
        assert!((e - 2.0).abs() < 1e-9, "{mode:?}: {e}");
    }
}

#[test]
fn near_a_goal_by_an_obstacle_clearance_beyond_the_goals_own_is_not_rewarded() {
    // The goal 0.5 m from a sphere's surface, 1.5 m ahead: every candidate's `dist` is
    // capped at 0.5, so the heading decides and the agent keeps straight on.
    let scene = Scene {
        obstacles: vec![Obstacle::fixed(Point3::new(7.0, 5.0, 5.0), 1.0)].into(),
        ..empty()
    };
    let goal = Point3::new(5.5, 5.0, 5.0);
    let state = AgentState {
        v_m_s: 0.3,
        ..rest([4.0, 5.0, 5.0])
    };
    let mut dwa = Dwa::new(scene, AgentParams::default(), DwaParams::default());
    dwa.set_goal(goal);
    let d = dwa.step(&state, 0.0, &goal, &TRADITIONAL_WEIGHTS);
    assert!(
        dwa.candidates()
            .iter()
            .filter(|c| c.admissible)
            .all(|c| c.dist_m.min(dwa.score_cap_m) == 0.5)
    );
    let cmd = d.command.expect("admissible");
    assert_eq!((cmd.r_rad_s, cmd.q_rad_s), (0.0, 0.0), "{cmd:?}");
}

#[test]
fn a_sphere_that_passes_between_two_predicted_points_makes_them_inadmissible() {
    // Radius 0.1 at 3 m/s along x: 0.05 m clear of the resting agent at t = 0 and at
    // t = dt, right through it at dt / 2.
    let scene = Scene {
        obstacles: vec![Obstacle::sphere(
            0.1,
            Motion::ConstantVelocity {
                start: Point3::new(4.85, 5.0, 5.0),
                velocity_m_s: Vector3::new(3.0, 0.0, 0.0),
            },
        )]
        .into(),
        ..empty()
    };
    let mut dwa = Dwa::new(scene, AgentParams::default(), DwaParams::default());
    dwa.step(
        &rest([5.0, 5.0, 5.0]),
        0.0,
        &Point3::new(9.0, 5.0, 5.0),
        &TRADITIONAL_WEIGHTS,
    );
    let resting: Vec<_> = dwa
        .candidates()
        .iter()
        .filter(|c| c.command.v_m_s == 0.0)
        .collect();
    assert!(!resting.is_empty());
    assert!(resting.iter().all(|c| !c.admissible), "{resting:?}");
}
