//! A plan request validated once, in its own terms (mm, JSON pointers), into an
//! [`Request`]: the ranges every field must keep and the conversion to SI.

use super::*;

/// The server's limits on requests.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub max_obstacles: usize,
    pub default_time_budget_ms: u64,
    pub max_time_budget_ms: u64,
}

impl Limits {
    /// The time budget of a request: its own (1 ..= the maximum) or the default.
    pub fn budget_ms(&self, requested: Option<u64>) -> Result<u64, FieldError> {
        let budget = requested.unwrap_or(self.default_time_budget_ms);
        if budget == 0 || budget > self.max_time_budget_ms {
            return Err(invalid(
                "/time_budget_ms",
                format!("must be 1 ..= {} ms, got {budget}", self.max_time_budget_ms),
            ));
        }
        Ok(budget)
    }
}

/// Fastest obstacle a request may describe (10 m/s: faster than anything an arm could avoid).
pub const MAX_OBSTACLE_SPEED_MM_S: f64 = 10_000.0;

/// The error of the field at `pointer`, a JSON pointer made of the request's own field names.
fn invalid(pointer: &str, reason: impl Into<String>) -> FieldError {
    FieldError::new(FieldPath::parse_pointer(pointer), reason)
}

/// Largest magnitude of a coordinate, length or other number a request gives in an array
/// (mm for positions: 10 km, far beyond any cell, small enough that no square or sum of
/// them overflows).
pub const MAX_COORDINATE_MM: f64 = 1e7;

/// Largest safety margin a request may ask for (mm).
pub const MAX_SAFETY_MARGIN_MM: f64 = 1_000.0;

/// Every number of `v` finite and of magnitude at most [`MAX_COORDINATE_MM`].
fn finite(pointer: &str, v: &[f64]) -> Result<(), FieldError> {
    match v
        .iter()
        .position(|x| !(x.is_finite() && x.abs() <= MAX_COORDINATE_MM))
    {
        Some(i) => Err(invalid(
            &format!("{pointer}/{i}"),
            format!(
                "must be a finite number within ±{MAX_COORDINATE_MM:e}, got {:e}",
                v[i]
            ),
        )),
        None => Ok(()),
    }
}

/// Every number of `v` finite (what is bounded is a norm of them, checked by the caller).
fn finite_only(pointer: &str, v: &[f64]) -> Result<(), FieldError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(invalid(
            &format!("{pointer}/{i}"),
            "must be a finite number",
        )),
        None => Ok(()),
    }
}

/// A length of the request (mm): finite, above 0 and at most [`MAX_COORDINATE_MM`].
fn length_mm(pointer: &str, v: f64) -> Result<f64, FieldError> {
    if v.is_finite() && v > 0.0 && v <= MAX_COORDINATE_MM {
        Ok(v)
    } else {
        Err(invalid(
            pointer,
            format!(
                "must be a finite number above 0 and at most {MAX_COORDINATE_MM:e} mm, got {v:e}"
            ),
        ))
    }
}

impl ObstacleSpec {
    /// The obstacle in SI, validated in the request's terms (mm, pointers under `at`).
    fn to_obstacle(&self, at: &str) -> Result<crate::geometry::Obstacle, FieldError> {
        use crate::geometry::Motion;
        use crate::validate;
        finite(&format!("{at}/center_mm"), &self.center_mm)?;
        let center = Point3::from(self.center_mm) * 1e-3;
        for (field, v) in [("radius_mm", self.radius_mm), ("length_mm", self.length_mm)] {
            if let Some(v) = v {
                length_mm(&format!("{at}/{field}"), v)?;
            }
        }
        if let Some(size) = &self.size_mm {
            for (i, v) in size.iter().enumerate() {
                length_mm(&format!("{at}/size_mm/{i}"), *v)?;
            }
        }
        let speed = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 && v <= MAX_OBSTACLE_SPEED_MM_S {
                Ok(v * 1e-3)
            } else {
                Err(invalid(
                    &format!("{at}/motion/{field}"),
                    format!(
                        "{v} mm/s: give a speed above 0 and at most {MAX_OBSTACLE_SPEED_MM_S} mm/s"
                    ),
                ))
            }
        };
        let motion = match &self.motion {
            None => Motion::Static { center },
            Some(MotionSpec::Velocity { velocity_mm_s }) => {
                let pointer = format!("{at}/motion/velocity_mm_s");
                finite_only(&pointer, velocity_mm_s)?;
                let v = nalgebra::Vector3::from(*velocity_mm_s);
                if v.norm() > MAX_OBSTACLE_SPEED_MM_S {
                    return Err(invalid(
                        &pointer,
                        format!("{} mm/s: at most {MAX_OBSTACLE_SPEED_MM_S} mm/s", v.norm()),
                    ));
                }
                Motion::ConstantVelocity {
                    start: center,
                    velocity_m_s: v * 1e-3,
                }
            }
            Some(MotionSpec::Waypoints { times_s, points_mm }) => {
                for (i, p) in points_mm.iter().enumerate() {
                    finite(&format!("{at}/motion/points_mm/{i}"), p)?;
                }
                let points = points_mm.iter().map(|p| Point3::from(*p) * 1e-3).collect();
                let motion = crate::scenario::waypoints(center, times_s, points).map_err(|e| {
                    // The file's names of the motion's fields, as the request names them.
                    let key = match e.path.first_key() {
                        Some("points") => "points_mm",
                        Some("times") => "times_s",
                        _ => "",
                    };
                    let motion = FieldPath::parse_pointer(&format!("{at}/motion"));
                    let path = if key.is_empty() {
                        e.path.within(motion)
                    } else {
                        e.path.tail().within(motion.and(key))
                    };
                    FieldError::new(path, e.reason)
                })?;
                if motion.max_speed_m_s() * 1e3 > MAX_OBSTACLE_SPEED_MM_S {
                    return Err(invalid(
                        &format!("{at}/motion"),
                        format!(
                            "{} mm/s between waypoints: at most {MAX_OBSTACLE_SPEED_MM_S} mm/s",
                            motion.max_speed_m_s() * 1e3
                        ),
                    ));
                }
                motion
            }
            Some(MotionSpec::Shuttle {
                speed_mm_s,
                to_mm,
                axis,
                amplitude_mm,
            }) => {
                let speed_m_s = speed("speed_mm_s", *speed_mm_s)?;
                match (axis, amplitude_mm, to_mm) {
                    (Some(axis), Some(amplitude), None) => {
                        let axis = validate::direction("", *axis)
                            .map_err(|e| invalid(&format!("{at}/motion/axis"), e.reason))?;
                        length_mm(&format!("{at}/motion/amplitude_mm"), *amplitude)?;
                        Motion::shuttle_about(
                            center,
                            axis.into_inner(),
                            amplitude * 1e-3,
                            speed_m_s,
                        )
                    }
                    (None, None, Some(to)) => {
                        let pointer = format!("{at}/motion/to_mm");
                        finite(&pointer, to)?;
                        if *to == self.center_mm {
                            return Err(invalid(&pointer, "must differ from center_mm"));
                        }
                        Motion::Shuttle {
                            from: center,
                            to: Point3::from(*to) * 1e-3,
                            speed_m_s,
                            phase_m: 0.0,
                        }
                    }
                    _ => {
                        return Err(invalid(
                            &format!("{at}/motion"),
                            "a shuttle needs either `axis` and `amplitude_mm`, or `to_mm` (not both)",
                        ));
                    }
                }
            }
        };
        shaped_mm(&self.shape_fields(), motion, at)
    }
}

/// [`crate::scenario::shaped`] of a request's shape fields (lengths in mm), its errors under
/// `at` with the request's names (`radius_mm`, `size_mm`, ...): plan obstacles and the
/// obstacles a session step observes.
pub(crate) fn shaped_mm(
    fields: &crate::scenario::ShapeFields,
    motion: crate::geometry::Motion,
    at: &str,
) -> Result<crate::geometry::Obstacle, FieldError> {
    crate::scenario::shaped(fields, motion, 1e-3).map_err(|e| {
        let field = match e.path.first_key() {
            Some("radius") => "radius_mm",
            Some("length") => "length_mm",
            Some(k) if k.starts_with("vertices") => "vertices_mm",
            Some(k) if k.starts_with("size") => "size_mm",
            Some(k) => k,
            None => "",
        };
        // The indices after the field (`size_mm/1`, `vertices_mm/3/1`, `triangles/7`).
        let tail = e.path.tail().pointer();
        invalid(&format!("{at}/{field}{tail}"), e.reason)
    })
}

impl PlanRequest {
    /// This request for `robot` validated into the SI [`Request`] it poses and the
    /// [`Attempt`] (seed, time budget) its plan is made with.
    ///
    /// # Errors
    /// The first field that is wrong, with its path in the request and the reason.
    pub fn validate(
        &self,
        robot: &Arc<Robot>,
        limits: &Limits,
    ) -> Result<(Request, Attempt), FieldError> {
        self.problem.check_count(limits)?;
        let budget = limits.budget_ms(self.plan.time_budget_ms)?;
        if let Some(p) = self.plan.sample_period_s {
            crate::validate::sample_period(FieldPath::key("sample_period_s"), p)?;
        }
        let request = self.problem.validate(robot, limits)?;
        Ok((
            request,
            Attempt {
                seed: self.plan.seed.unwrap_or(0),
                time_budget_ms: budget,
            },
        ))
    }
}

impl ProblemSpec {
    /// At most the server's number of obstacles.
    fn check_count(&self, limits: &Limits) -> Result<(), FieldError> {
        if self.obstacles.len() > limits.max_obstacles {
            return Err(invalid(
                "/obstacles",
                format!(
                    "{} obstacles; at most {} are accepted",
                    self.obstacles.len(),
                    limits.max_obstacles
                ),
            ));
        }
        Ok(())
    }

    /// This problem for `robot` validated into the SI [`Request`] it poses (its `planner` the
    /// one asked for, else the default).
    ///
    /// # Errors
    /// The first field that is wrong, with its path in the request and the reason.
    pub fn validate(&self, robot: &Arc<Robot>, limits: &Limits) -> Result<Request, FieldError> {
        self.check_count(limits)?;
        let planner = match &self.planner {
            None => PlannerKind::DEFAULT,
            Some(name) => name
                .parse()
                .map_err(|e: crate::plan::UnknownPlanner| invalid("/planner", e.to_string()))?,
        };
        let configuration = |pointer: &str, q: &Joints| -> Result<[f64; 3], FieldError> {
            if q.len() != robot.dof() {
                return Err(invalid(
                    pointer,
                    format!(
                        "must have {} numbers, one per joint of robot `{}`, got {}",
                        robot.dof(),
                        robot.name,
                        q.len()
                    ),
                ));
            }
            finite(pointer, q)?;
            for (j, joint) in robot.joints.iter().enumerate() {
                if !joint.contains(q[j]) {
                    return Err(invalid(
                        &format!("{pointer}/{j}"),
                        format!(
                            "{} = {} rad is outside its limits {} ..= {} rad",
                            joint.name, q[j], joint.lower_rad, joint.upper_rad
                        ),
                    ));
                }
            }
            let p = robot.tcp_pose(q).translation.vector * 1e3;
            Ok([p.x, p.y, p.z])
        };
        let (start_mm, start_joints) = match (&self.start.tcp_mm, &self.start.joints_rad) {
            (Some(p), None) => {
                finite("/start/tcp_mm", p)?;
                (*p, None)
            }
            (None, Some(q)) => (configuration("/start/joints_rad", q)?, Some(*q)),
            _ => {
                return Err(invalid(
                    "/start",
                    "give exactly one of `tcp_mm` and `joints_rad`",
                ));
            }
        };
        // The goal: a TCP position, a configuration or a pose (its orientation the kept one).
        let (goal_mm, goal_joints, goal_orientation, goal_pointer) =
            match (&self.goal_mm, &self.goal) {
                (Some(g), None) => {
                    finite("/goal_mm", g)?;
                    (*g, None, None, "/goal_mm")
                }
                (
                    None,
                    Some(GoalSpec {
                        joints_rad: Some(q),
                        pose: None,
                    }),
                ) => {
                    let p = configuration("/goal/joints_rad", q)?;
                    // A TCP planner plans the tool to the configuration's pose.
                    let at_goal = robot.tcp_pose(q).rotation;
                    (p, Some(*q), Some(at_goal), "/goal/joints_rad")
                }
                (
                    None,
                    Some(GoalSpec {
                        joints_rad: None,
                        pose: Some(pose),
                    }),
                ) => {
                    finite("/goal/pose/position_mm", &pose.position_mm)?;
                    let q = crate::validate::unit_quaternion("", pose.quaternion_xyzw)
                        .map_err(|e| invalid("/goal/pose/quaternion_xyzw", e.reason))?;
                    if self.orientation.is_some() {
                        return Err(invalid(
                            "/orientation",
                            "a pose goal gives the orientation: leave `orientation` out",
                        ));
                    }
                    (pose.position_mm, None, Some(q), "/goal/pose/position_mm")
                }
                (None, Some(_)) => {
                    return Err(invalid(
                        "/goal",
                        "give exactly one of `joints_rad` and `pose`",
                    ));
                }
                _ => {
                    return Err(invalid(
                        "/goal_mm",
                        "give exactly one of `goal_mm` and `goal`",
                    ));
                }
            };
        // A joint-space goal is planned in joint space by default (`rrt-connect`); a TCP
        // planner asked for by name plans the tool to the goal's pose, turning it there, and
        // ends at the goal's joints.
        let planner = match (&self.planner, goal_joints) {
            (None, Some(_)) => PlannerKind::RrtConnect,
            _ => planner,
        };
        let orientation = match &self.orientation {
            None => None,
            Some(OrientationSpec::Keyword(k)) if k == "keep" => None,
            Some(OrientationSpec::Keyword(k)) => {
                return Err(invalid(
                    "/orientation",
                    format!(
                        "`{k}` is not an orientation: use \"keep\" or {{\"quaternion_xyzw\": [x, y, z, w]}}"
                    ),
                ));
            }
            Some(OrientationSpec::Quaternion { quaternion_xyzw: q }) => {
                // Any finite components: the rotation they denote, normalised without overflow.
                finite_only("/orientation/quaternion_xyzw", q)?;
                Some(
                    crate::validate::unit_quaternion("", *q)
                        .map_err(|e| invalid("/orientation/quaternion_xyzw", e.reason))?,
                )
            }
        };
        let scaling = |field: &str, v: Option<f64>| match v {
            None => Ok(1.0),
            Some(f) => {
                crate::validate::scaling("", f).map_err(|e| invalid(&format!("/{field}"), e.reason))
            }
        };
        let velocity_scaling = scaling("velocity_scaling", self.velocity_scaling)?;
        let acceleration_scaling = scaling("acceleration_scaling", self.acceleration_scaling)?;
        let margin_m = match self.safety_margin_mm {
            None => robot.safety_margin_m,
            Some(v) if v.is_finite() && (0.0..=MAX_SAFETY_MARGIN_MM).contains(&v) => v * 1e-3,
            Some(v) => {
                return Err(invalid(
                    "/safety_margin_mm",
                    format!("must be 0 … {MAX_SAFETY_MARGIN_MM} mm, got {v}"),
                ));
            }
        };
        let (min, max) = match &self.workspace {
            Some(w) => {
                finite("/workspace/min_mm", &w.min_mm)?;
                finite("/workspace/max_mm", &w.max_mm)?;
                for k in 0..3 {
                    if w.min_mm[k] >= w.max_mm[k] {
                        return Err(invalid(
                            &format!("/workspace/max_mm/{k}"),
                            format!(
                                "must be greater than min_mm[{k}] ({} mm <= {} mm)",
                                w.max_mm[k], w.min_mm[k]
                            ),
                        ));
                    }
                }
                (w.min_mm, w.max_mm)
            }
            None => reach_box_mm(robot),
        };
        let obstacles = self
            .obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| o.to_obstacle(&format!("/obstacles/{i}")))
            .collect::<Result<Vec<_>, _>>()?;
        // The arm's agent (design §7: the TCP speed and acceleration the joint limits allow,
        // scaled; `motion::arm_agent`), the request's `params` over it, in mm.
        let base_agent = crate::motion::arm_agent(robot, velocity_scaling, acceleration_scaling);
        let mut agent = json!({});
        let params = self.params.clone().unwrap_or_default();
        if let Some(overrides) = &params.agent {
            if overrides.contains_key("radius") {
                return Err(invalid(
                    "/params/agent/radius",
                    "is the robot's tool radius and cannot be overridden",
                ));
            }
            for (k, v) in overrides {
                agent[k] = v.clone();
            }
        }
        let mut tables = json!({"units": "mm", "agent": agent});
        for (key, table) in [
            ("sds", &params.sds),
            ("dwa", &params.dwa),
            ("apf", &params.apf),
            ("rrt", &params.rrt),
        ] {
            if let Some(t) = table {
                tables[key] = Value::Object(t.clone());
            }
        }
        // The tables' own paths (`sds.temperature`) under `params`.
        let (agent, planner_params) = crate::scenario::Overrides::from_json(tables)
            .map_err(|e| e.within(FieldPath::key("params")))?
            .over(&base_agent, &crate::plan::PlannerParams::arm());
        let mm_to_m = |p: [f64; 3]| Point3::from(p) * 1e-3;
        let scene = crate::geometry::Scene {
            workspace: crate::geometry::Workspace::new(mm_to_m(min), mm_to_m(max)),
            obstacles: obstacles.into(),
        };
        let start_pointer = if start_joints.is_some() {
            "/start/joints_rad"
        } else {
            "/start/tcp_mm"
        };
        // Everything the request says was checked above in its own terms; what the problem's
        // own validation still finds is named here: the endpoints and the parameter tables.
        let problem = crate::plan::Problem::new(
            scene,
            mm_to_m(start_mm),
            mm_to_m(goal_mm),
            agent,
            planner_params,
        )
        .map_err(|e| match e.path.first_key() {
            // The problem's names of the request's own fields.
            Some("start") => invalid(start_pointer, e.reason),
            Some("goal") => invalid(goal_pointer, e.reason),
            Some("agent" | "sds" | "dwa" | "apf" | "rrt") => e.within(FieldPath::key("params")),
            _ => e,
        })?;
        Ok(Request {
            units: crate::scenario::Units::Millimetres,
            problem,
            planner,
            robot: Some(robot.clone()),
            hidden: Vec::new(),
            arm: ArmOptions {
                safety_margin_m: margin_m,
                // From a TCP start the tool starts at the goal's orientation (kept); from
                // start joints at theirs, turned to the goal's along the path.
                orientation: if start_joints.is_some() {
                    orientation
                } else {
                    orientation.or(goal_orientation)
                },
                goal_orientation,
                start_joints_rad: start_joints,
                goal_joints_rad: goal_joints,
                fallback: self.fallback.unwrap_or(true),
                velocity_scaling,
                acceleration_scaling,
            },
        })
    }
}

/// The default workspace: the robot's reach about its first joint (the bound `R_1` of
/// [`Robot::sweep_radius_m`] on every point's distance from that joint's frame origin, which
/// stands with the base), above the floor (mm). A robot on a pedestal (MotionBenchMaker's
/// UR5 stands 0.91 m up) reaches about its shoulder, not about the root's origin.
pub(super) fn reach_box_mm(robot: &Robot) -> ([f64; 3], [f64; 3]) {
    let (o, reach_mm) = reach_about_first_joint_mm(robot);
    (
        [o[0] - reach_mm, o[1] - reach_mm, 0.0],
        [
            o[0] + reach_mm,
            o[1] + reach_mm,
            (o[2] + reach_mm).max(reach_mm),
        ],
    )
}

/// The first joint's frame origin (it stands with the base) and the robot's reach about it
/// (mm): no point of the arm is farther from it.
pub(crate) fn reach_about_first_joint_mm(robot: &Robot) -> ([f64; 3], f64) {
    let n = robot.frame_count().min(crate::robot::MAX_FRAMES);
    let mut frames = [nalgebra::Isometry3::identity(); crate::robot::MAX_FRAMES];
    robot.frames(&robot.home(), &mut frames[..n]);
    // The first joint's axis passes through the origin of the frame after it, about which
    // `sweep_radius_m[0]` bounds every point.
    let o = frames[(robot.base_rigid_frame() + 1).min(n.saturating_sub(1))]
        .translation
        .vector
        * 1e3;
    ([o.x, o.y, o.z], robot.sweep_radius_m[0] * 1e3)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every field is validated in the request's own terms: the pointer and the reason come
    /// straight from the check, no mapping back from a scenario file's names.
    #[test]
    fn invalid_fields_are_named_by_their_request_pointer() {
        let robot = Arc::new(Robot::bundled().expect("bundled"));
        let limits = Limits {
            max_obstacles: 16,
            default_time_budget_ms: 1000,
            max_time_budget_ms: 1000,
        };
        let base = json!({"start": {"tcp_mm": [110, -155, 230]}, "goal_mm": [405, 185, 325]});
        let pointer_of = |patch: Value| {
            let mut body = base.clone();
            for (k, v) in patch.as_object().expect("patch") {
                body[k] = v.clone();
            }
            let request = PlanRequest::from_value(body).expect("shape");
            match request.validate(&robot, &limits) {
                Ok(_) => panic!("accepted"),
                Err(e) => (e.pointer(), e.reason),
            }
        };
        let sphere = |extra: Value| {
            let mut o = json!({"center_mm": [0, 0, 500], "radius_mm": 10});
            for (k, v) in extra.as_object().expect("extra") {
                o[k] = v.clone();
            }
            json!({"obstacles": [{"center_mm": [0, 0, 900], "radius_mm": 5}, o]})
        };
        assert_eq!(
            pointer_of(sphere(json!({"radius_mm": -3}))).0,
            "/obstacles/1/radius_mm"
        );
        let (p, detail) = pointer_of(sphere(
            json!({"motion": {"kind": "shuttle", "to_mm": [0, 0, 600], "speed_mm_s": 0}}),
        ));
        assert_eq!(p, "/obstacles/1/motion/speed_mm_s");
        assert!(detail.contains("mm/s"), "{detail}");
        assert_eq!(
            pointer_of(sphere(
                json!({"motion": {"kind": "shuttle", "axis": [0, 0, 0], "amplitude_mm": 5, "speed_mm_s": 9}})
            ))
            .0,
            "/obstacles/1/motion/axis"
        );
        assert_eq!(
            pointer_of(json!({"workspace": {"min_mm": [0, 0, 0], "max_mm": [500, 500, 500]}})).0,
            "/start/tcp_mm",
            "the start is outside the given workspace"
        );
        assert_eq!(pointer_of(json!({"goal_mm": [405, 185, -5]})).0, "/goal_mm");
        assert_eq!(
            pointer_of(json!({"params": {"dwa": {"nope": 1}}})).0,
            "/params/dwa/nope"
        );
        assert_eq!(
            pointer_of(json!({"params": {"agent": {"v_max": -5}}})).0,
            "/params/agent/v_max"
        );
    }
}
