//! A plan's response body (`PlanResponse`) and its one conversion from a run, in the
//! request's units (mm).

use super::*;

/// A plan (200 of `POST /v1/plans`, `POST /v1/scenarios/{name}/plan`, `GET /v1/plans/{id}`).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PlanResponse {
    pub plan_id: String,
    pub request_id: String,
    pub scenario: String,
    pub planner: String,
    pub seed: u64,
    pub success: bool,
    pub metrics: PlanMetrics,
    pub tcp_path_mm: Vec<[f64; 3]>,
    /// When each `tcp_path_mm` point is reached (local planners among moving obstacles; among
    /// static ones the arm is timed by its joints and `joint_trajectory` says when).
    pub tcp_times_s: Option<Vec<f64>>,
    /// `sds-fcdwa`: the SDS global path; SDS and `sds-fcdwa`: its key nodes.
    pub global_path_mm: Vec<[f64; 3]>,
    pub key_nodes_mm: Vec<[f64; 3]>,
    /// SDS: the total energy before the first iteration and after each.
    pub energy: Vec<f64>,
    /// Local planners: one entry per control step.
    pub steps: Vec<StepReport>,
    /// Arm plans: whether the TCP plan was redone with the links taken into account.
    pub arm_replanned: Option<bool>,
    /// Set when the joint-space fallback made the plan because the requested planner's could
    /// not be used: then `planner` above is the requested one, this names the one that planned
    /// and why. The tool orientation holds at the start and the goal only.
    pub fallback: Option<FallbackBody>,
    pub joint_trajectory: Option<JointTrajectoryBody>,
    /// What the robot's loading could not check or had to assume (geometry not loaded under
    /// `--allow-missing-geometry`, default acceleration limits): repeated with every plan.
    pub warnings: Vec<String>,
    /// Arm plans: the robot's id (`GET /v1/robots/{id}` has its shapes and chain).
    pub robot: Option<String>,
    /// The obstacles over the plan: each one's centre at every time of `obstacle_times_s`
    /// (the joint trajectory's, else the TCP path's, else t = 0; at most 241 of them, uniform
    /// over the motion when it has more points).
    pub obstacle_times_s: Vec<f64>,
    pub obstacles: Vec<ObstacleTrack>,
    /// The box the TCP stayed in.
    pub workspace_mm: WorkspaceBody,
}

/// The joint-space fallback's plan: which planner made it and why the requested planner's
/// could not be used.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct FallbackBody {
    /// `rrt-connect`.
    pub planner: String,
    /// The requested planner's failure, in words.
    pub cause: String,
    /// Its class and finer reason (the problem documents' `code` and `reason` names).
    #[schema(value_type = String)]
    pub cause_code: crate::plan::Code,
    #[schema(value_type = String)]
    pub cause_reason: crate::plan::Reason,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct WorkspaceBody {
    pub min_mm: [f64; 3],
    pub max_mm: [f64; 3],
}

/// An obstacle as the plan saw it: its shape, growth and centre over time.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ObstacleTrack {
    /// `sphere`, `capsule`, `box` or `cylinder`.
    pub shape: &'static str,
    /// A sphere's or capsule's radius; a box's or cylinder's growth (0 as described).
    pub radius_mm: f64,
    pub moving: bool,
    pub centers_mm: Vec<[f64; 3]>,
    /// A capsule's segment, from the centre (the segment's first end).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub axis_mm: Option<[f64; 3]>,
    /// A box's full sizes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub size_mm: Option<[f64; 3]>,
    /// A cylinder's length along its own z and radius.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub length_mm: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cylinder_radius_mm: Option<f64>,
    /// A solid's orientation.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quaternion_xyzw: Option<[f64; 4]>,
    /// A solid's surface for drawing: vertices from the centre (world axes, a cylinder's side
    /// as 24 facets) and triangles by vertex index.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub vertices_mm: Vec<[f64; 3]>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub triangles: Vec<[u32; 3]>,
}

impl ObstacleTrack {
    /// The track of `o` with its centres `centers_mm`.
    pub fn of(o: &crate::geometry::Obstacle, centers_mm: Vec<[f64; 3]>) -> Self {
        use crate::geometry::{Core, SolidKind};
        let mm3 = |v: nalgebra::Vector3<f64>| [v.x * 1e3, v.y * 1e3, v.z * 1e3];
        let mut track = ObstacleTrack {
            shape: "sphere",
            radius_mm: o.radius_m * 1e3,
            moving: !o.is_static(),
            centers_mm,
            axis_mm: None,
            size_mm: None,
            length_mm: None,
            cylinder_radius_mm: None,
            quaternion_xyzw: None,
            vertices_mm: Vec::new(),
            triangles: Vec::new(),
        };
        match &o.core {
            Core::Point => {}
            Core::Segment(axis) => {
                track.shape = "capsule";
                track.axis_mm = Some(mm3(*axis));
            }
            Core::Solid(solid) => {
                let q = solid.rotation.coords;
                track.quaternion_xyzw = Some([q.x, q.y, q.z, q.w]);
                let (vertices, triangles) = solid.surface(24);
                track.vertices_mm = vertices.into_iter().map(|v| mm3(v.coords)).collect();
                track.triangles = triangles;
                match &solid.kind {
                    SolidKind::Hulls(_) => track.shape = "mesh",
                    SolidKind::Cuboid { half_m } => {
                        track.shape = "box";
                        track.size_mm = Some(mm3(half_m * 2.0));
                    }
                    SolidKind::Cylinder {
                        half_length_m,
                        radius_m,
                    } => {
                        track.shape = "cylinder";
                        track.length_mm = Some(2e3 * *half_length_m);
                        track.cylinder_radius_mm = Some(1e3 * *radius_m);
                    }
                }
            }
        }
        track
    }
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PlanMetrics {
    pub iterations: usize,
    pub path_length_mm: f64,
    /// TCP to the nearest (tool-inflated) obstacle (`null` without obstacles).
    pub min_clearance_mm: Option<f64>,
    /// Whole arm (every link) to the nearest obstacle or the floor.
    pub min_arm_clearance_mm: Option<f64>,
    pub min_arm_clearance_link: Option<String>,
    /// Distance from the plan's last TCP point to `goal_mm` (the local planners finish with a
    /// final approach: ≈ 0).
    pub goal_error_mm: Option<f64>,
    /// Duration of the joint trajectory (arm plans) or of the simulated run.
    pub duration_s: Option<f64>,
    pub plan_time_ms: f64,
}

/// One control step of a local planner: time, speed, the four evaluation weights (α yaw
/// heading, β pitch heading, γ obstacle, μ speed) and the clearance the planner saw — to its
/// own obstacles, which after a re-plan with the links include the tool, flange and wrist
/// (`joint_trajectory.points[].clearance_mm` is the whole arm's).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct StepReport {
    pub t_s: f64,
    pub v_mm_s: f64,
    pub alpha: f64,
    pub beta: f64,
    pub gamma: f64,
    pub mu: f64,
    pub clearance_mm: Option<f64>,
}

/// The joint trajectory. **Interpolation between points**: per joint, the clamped cubic spline
/// through the points — on each interval the cubic whose position, velocity and acceleration at
/// its start are the point's and whose acceleration changes linearly to the next point's
/// (C²: no velocity or acceleration steps). Times strictly increase; it starts and ends at
/// rest; velocities and accelerations stay within every joint's limits, and positions within
/// the position limits, everywhere on that motion (not only at the points), and the whole-arm
/// check certifies that same motion against the obstacles, the floor and self-collision.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct JointTrajectoryBody {
    pub joint_names: Vec<String>,
    pub points: Vec<TrajectoryPointBody>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct TrajectoryPointBody {
    pub t_s: f64,
    #[schema(value_type = Vec<f64>)]
    pub positions_rad: Joints,
    #[schema(value_type = Vec<f64>)]
    pub velocities_rad_s: Joints,
    #[schema(value_type = Vec<f64>)]
    pub accelerations_rad_s2: Joints,
    pub tcp_mm: [f64; 3],
    /// Whole arm, every link, to the nearest obstacle or the floor (`null`: nothing in reach).
    pub clearance_mm: Option<f64>,
}

/// Most times at which moving obstacles' centres are reported (`obstacle_times_s`): one
/// response stays small whatever the number of trajectory points and obstacles (256 moving
/// spheres over a 1000-point trajectory were 15 MB), and a viewer interpolating linearly
/// between 241 samples of a motion is exact to well under a millimetre for the speeds the API
/// accepts over the usual seconds-long plans. The motions themselves are exact in the request.
pub const MAX_TRACK_SAMPLES: usize = 241;

/// The times of `obstacle_times_s`: the motion's own when there are few enough, else
/// [`MAX_TRACK_SAMPLES`] uniform ones over the same span (first and last included).
fn track_times(motion: &[f64]) -> Vec<f64> {
    if motion.len() <= MAX_TRACK_SAMPLES {
        return motion.to_vec();
    }
    let (t0, t1) = (motion[0], motion[motion.len() - 1]);
    let n = MAX_TRACK_SAMPLES - 1;
    (0..=n)
        .map(|k| t0 + (t1 - t0) * k as f64 / n as f64)
        .collect()
}

pub(super) fn mm(p: &Point3<f64>, k: f64) -> [f64; 3] {
    [p.x * k, p.y * k, p.z * k]
}

impl PlanResponse {
    /// The response for a successful `run` (`None` for a failed one).
    pub fn from_run(
        run: &Run,
        scene: &crate::geometry::Scene,
        robot_id: Option<&str>,
        plan_id: String,
        request_id: String,
    ) -> Option<PlanResponse> {
        let done = run.outcome().ok()?;
        let motion_times: &[f64] = match (&done.arm, &done.plan.times_s) {
            (Some(a), _) => &a.trajectory.t_s,
            (None, Some(t)) => t,
            (None, None) => &[0.0],
        };
        let times = track_times(motion_times);
        let obstacles = scene
            .obstacles
            .iter()
            .map(|o| {
                ObstacleTrack::of(
                    o,
                    if o.is_static() {
                        vec![mm(&o.center_at(0.0), 1e3)]
                    } else {
                        // To the micrometre: half the text of full precision, far below what a
                        // viewer shows.
                        let um = |v: f64| (v * 1e3).round() / 1e3;
                        times
                            .iter()
                            .map(|t| mm(&o.center_at(*t), 1e3).map(um))
                            .collect()
                    },
                )
            })
            .collect();
        // Everything in the API is in millimetres, whatever the scenario's units.
        let si_mm = 1e3;
        let plan = &done.plan;
        let arm = done.arm.as_ref();
        Some(PlanResponse {
            plan_id,
            request_id,
            scenario: run.scenario.clone(),
            planner: run.planner.name().to_owned(),
            seed: run.seed,
            success: true,
            metrics: PlanMetrics {
                iterations: plan.iterations,
                path_length_mm: done.metrics.path_length_m * si_mm,
                goal_error_mm: done.metrics.goal_error_m.map(|e| e * si_mm),
                min_clearance_mm: Some(done.metrics.min_clearance.distance_m * si_mm)
                    .filter(|c| c.is_finite()),
                // Nothing within the query reach (no obstacle, no floor-checked link) is not a
                // number: `null`.
                min_arm_clearance_mm: arm
                    .map(|a| a.min_clearance.distance_m)
                    .filter(|d| *d < crate::robot::collision::PREDICTION_M)
                    .map(|d| d * si_mm),
                min_arm_clearance_link: arm
                    .and_then(|a| run.robot_link_name(a.min_clearance.link))
                    .map(str::to_owned),
                duration_s: arm
                    .and_then(|a| a.trajectory.t_s.last().copied())
                    .or_else(|| plan.times_s.as_ref().and_then(|t| t.last().copied())),
                plan_time_ms: run.plan_time.as_secs_f64() * 1e3,
            },
            tcp_path_mm: plan.path.iter().map(|p| mm(p, si_mm)).collect(),
            tcp_times_s: plan.times_s.clone(),
            global_path_mm: plan.global_path.iter().map(|p| mm(p, si_mm)).collect(),
            key_nodes_mm: plan.key_nodes.iter().map(|p| mm(p, si_mm)).collect(),
            energy: plan.energy.clone(),
            steps: plan
                .trace
                .iter()
                .map(|s| StepReport {
                    t_s: s.t_s,
                    v_mm_s: s.state.v_m_s * si_mm,
                    alpha: s.weights.alpha,
                    beta: s.weights.beta,
                    gamma: s.weights.gamma,
                    mu: s.weights.mu,
                    clearance_mm: s.clearance_m.is_finite().then_some(s.clearance_m * si_mm),
                })
                .collect(),
            arm_replanned: arm.map(|a| a.replanned),
            fallback: arm.and_then(|a| a.fallback.as_ref()).map(|f| FallbackBody {
                planner: f.planner.to_owned(),
                cause: f.cause.clone(),
                cause_code: f.code,
                cause_reason: f.reason,
            }),
            joint_trajectory: arm.map(|a| {
                let t = &a.trajectory;
                JointTrajectoryBody {
                    joint_names: t.joint_names.clone(),
                    points: (0..t.t_s.len())
                        .map(|i| TrajectoryPointBody {
                            t_s: t.t_s[i],
                            positions_rad: t.positions_rad[i],
                            velocities_rad_s: t.velocities_rad_s[i],
                            accelerations_rad_s2: t.accelerations_rad_s2[i],
                            tcp_mm: mm(&t.tcp_m[i], si_mm),
                            clearance_mm: t
                                .clearance_m
                                .get(i)
                                .filter(|c| {
                                    c.is_finite() && **c < crate::robot::collision::PREDICTION_M
                                })
                                .map(|c| c * si_mm),
                        })
                        .collect(),
                }
            }),
            robot: arm.and(robot_id).map(str::to_owned),
            warnings: run
                .robot
                .as_ref()
                .map(|r| r.warnings.clone())
                .unwrap_or_default(),
            obstacle_times_s: times,
            obstacles,
            workspace_mm: WorkspaceBody {
                min_mm: mm(&scene.workspace.min, 1e3),
                max_mm: mm(&scene.workspace.max, 1e3),
            },
        })
    }
}
