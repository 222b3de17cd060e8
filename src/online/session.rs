//! Creating a session, reading its state, and the step: the input checked, the tracks
//! updated, the scene rebuilt, then the drive, the hold or the evasion (module docs, 1–7).

use super::*;

impl Session {
    /// A session for `robot` at `problem`'s start (its TCP; the start joints and the kept
    /// orientation are `arm`'s when given) towards its goal, among its obstacles (static, or
    /// with a known motion in session time).
    ///
    /// # Errors
    /// A field of the options ([`CreateError::Invalid`]), or the arm's endpoint checks (start
    /// in collision, goal out of reach...) and SDS's failure ([`CreateError::Motion`]).
    pub fn new(
        robot: Arc<Robot>,
        problem: &Problem,
        arm: &ArmOptions,
        options: SessionOptions,
    ) -> Result<Session, CreateError> {
        options.validate().map_err(CreateError::Invalid)?;
        // The arm pipeline's own first stage: the same endpoints, the same start.
        let crate::motion::Prepared {
            ends,
            options: prepared,
        } = crate::motion::prepare(problem, &robot, arm).map_err(CreateError::Motion)?;
        // A session steers the tool tip with its orientation held (its evasions and guard
        // model the arm so): a goal that turns the tool is planned offline.
        if ends.orientation.turns() {
            return Err(CreateError::Invalid(FieldError::new(
                "goal.pose.quaternion_xyzw",
                format!(
                    "a session holds the tool's orientation: the goal's is {:.4} rad from the \
                     start's (plan it with POST /v1/plans, or give a start at the goal's \
                     orientation)",
                    ends.orientation.turn_rad()
                ),
            )));
        }
        let mut agent = problem.agent;
        let ratio = options.period_s / agent.dt_s;
        agent.dt_s = options.period_s;
        agent.v_resolution_m_s *= ratio;
        agent.rate_resolution_rad_s *= ratio;
        let mut problem = problem.clone();
        problem.agent = agent;
        let limits = arm.limits(&robot);
        let known = problem.scene.obstacles.to_vec();
        let agent_scene = problem.agent_scene();
        let mut dwa = Dwa::new(agent_scene.clone(), agent, problem.params.dwa);
        dwa.set_goal(problem.goal);
        let body = Arc::new(ArmBody::new(
            Arc::clone(&robot),
            ends.start_rad,
            ends.orientation,
            arm.safety_margin_m,
            problem.scene.clone(),
        ));
        let guard = BodyGuard::watching(body, problem.scene.moving_only());
        let mut session = Session {
            lower: Joints::from_fn(robot.dof(), |j| robot.joints[j].lower_rad),
            upper: Joints::from_fn(robot.dof(), |j| robot.joints[j].upper_rad),
            orientation: ends.orientation.start,
            ik: IkOptions::warm_step(),
            limits,
            arm: prepared,
            options,
            agent,
            known,
            tracker: Tracker::default(),
            scene: problem.scene.clone(),
            dwell: problem.scene.clone(),
            fixed: problem.scene.static_only(),
            escape_scene: problem.scene.clone(),
            agent_scene,
            dwa,
            guard,
            targets: Targets::new(vec![problem.goal], &problem.start),
            global_path: Vec::new(),
            approach: Vec::new(),
            joint_path: None,
            joint_pending: false,
            next_joint_plan_s: 0.0,
            joint_failures: 0,
            joint_plan_wanted: None,
            joint_plan_made: None,
            sds_wanted: None,
            sds_made: None,
            next_key_node_replan_s: 0.0,
            plans_out: false,
            plan_epoch: 0,
            plans_taken: None,
            state: AgentState::at_rest_facing(
                problem.start,
                &problem.goal,
                problem.params.dwa.pitch_limit_rad,
            ),
            q: ends.start_rad,
            v: robot.zeros(),
            a: robot.zeros(),
            t_s: 0.0,
            last_step_s: None,
            status: Status::Moving,
            reason: ReasonText::default(),
            planning_news: false,
            best_goal_m: (problem.goal - problem.start).norm(),
            progress_s: 0.0,
            progressed_s: 0.0,
            futile_replans: 0,
            stats: SessionStats::default(),
            executed: Executed {
                trajectory: JointTrajectory {
                    joint_names: robot.joints.iter().map(|j| j.name.clone()).collect(),
                    t_s: Vec::new(),
                    positions_rad: Vec::new(),
                    velocities_rad_s: Vec::new(),
                    accelerations_rad_s2: Vec::new(),
                    tcp_m: Vec::new(),
                    clearance_m: Vec::new(),
                },
                status: Vec::new(),
                events: Vec::new(),
                trace: Vec::new(),
                dropped: 0,
            },
            poses: Vec::with_capacity(MAX_STOP_POSES + 2),
            self_anchor: None,
            self_keep_m: robot.self_margin_m.max(MIN_SELF_MARGIN_M),
            per_link: crate::robot::collision::ArmShapes::scratch(&robot),
            stop_reason: ReasonText::default(),
            joint_failure_why: String::new(),
            reason_scratch: String::new(),
            evasion_scratch: Vec::new(),
            command_scratch: Vec::new(),
            order_scratch: Vec::new(),
            problem,
            robot,
        };
        if options.planner.guidance() == Guidance::SdsKeyNodes
            && let Err(e) = session
                .sds_job(false)
                .run()
                .map(|g| session.adopt_global_path(g))
        {
            // As offline: no global path in Cartesian space — a joint-space path, if the
            // request allows one (`ArmOptions::fallback`).
            if !session.arm.fallback
                || matches!(
                    e,
                    PlanError::StartInCollision { .. } | PlanError::GoalInCollision { .. }
                )
            {
                return Err(CreateError::Motion(crate::motion::MotionError::from(e)));
            }
            session.joint_pending = true;
        }
        session.state = AgentState::at_rest_facing(
            session.problem.start,
            &session.targets.current(),
            session.problem.params.dwa.pitch_limit_rad,
        );
        let c = session.clearance(&session.q.clone(), 0.0);
        session.record(0.0, session.problem.start, c.unwrap_or(f64::INFINITY));
        Ok(session)
    }

    pub fn robot(&self) -> &Arc<Robot> {
        &self.robot
    }

    pub fn options(&self) -> &SessionOptions {
        &self.options
    }

    pub fn status(&self) -> Status {
        self.status
    }

    pub fn reason(&self) -> Option<&str> {
        self.reason.as_deref()
    }

    /// The reason's class ([`ReasonCode`]).
    pub fn reason_code(&self) -> Option<ReasonCode> {
        self.reason.code()
    }

    pub fn stats(&self) -> SessionStats {
        self.stats
    }

    /// The commanded state now: its time, joints and velocities.
    pub fn commanded(&self) -> (f64, Joints, Joints) {
        (self.t_s, self.q, self.v)
    }

    /// The TCP now (m).
    pub fn tcp(&self) -> Point3<f64> {
        self.state.position
    }

    pub fn goal(&self) -> Point3<f64> {
        self.problem.goal
    }

    /// The SDS global path and its key nodes (empty without SDS guidance).
    pub fn global_path(&self) -> (&[Point3<f64>], &[Point3<f64>]) {
        let nodes = if self.global_path.is_empty() {
            &[][..]
        } else {
            self.targets.points()
        };
        (&self.global_path, nodes)
    }

    /// Every command so far (the first point is the start).
    pub fn executed(&self) -> &Executed {
        &self.executed
    }

    /// What was executed as a TCP plan (path and times by forward kinematics of the
    /// commands, the global path and key nodes, the window's trace), for reports and plots.
    pub fn plan(&self) -> crate::plan::Plan {
        let (global, nodes) = self.global_path();
        crate::plan::Plan {
            path: self.executed.trajectory.tcp_m.clone(),
            times_s: Some(self.executed.trajectory.t_s.clone()),
            iterations: self.stats.steps,
            converged: self.status == Status::Arrived,
            energy: Vec::new(),
            key_nodes: nodes.to_vec(),
            global_path: global.to_vec(),
            global_iterations: 0,
            trace: self.executed.trace.clone(),
            postures: Vec::new(),
        }
    }

    /// Obstacles tracked now (at most [`track::MAX_TRACKS`]).
    pub fn tracked(&self) -> usize {
        self.tracker.len()
    }

    /// What the tracks cost a step's queries, in spheres' worth
    /// ([`crate::geometry::Core::query_cost`]: a mesh's by its pieces' vertices).
    pub fn tracked_cost(&self) -> usize {
        self.tracker.iter().map(|(_, t)| t.core.query_cost()).sum()
    }

    /// The tracks now, by id: centre and velocity (m, m/s) at their last observation, and
    /// their radius grown by their uncertainty now, as the step's checks take it.
    pub fn tracks(&self) -> Vec<(String, Point3<f64>, Vector3<f64>, f64)> {
        self.tracker
            .iter()
            .map(|(id, t)| {
                (
                    id.clone(),
                    t.center_at(self.t_s),
                    t.velocity_m_s,
                    t.obstacle(
                        self.t_s,
                        self.reaction_s(),
                        self.options.track_speed_bound_m_s,
                    )
                    .radius_m,
                )
            })
            .collect()
    }

    /// One control period (module docs): [`Session::step_into`] with a fresh output.
    ///
    /// # Errors
    /// As [`Session::step_into`].
    pub fn step(&mut self, input: &StepInput) -> Result<StepOutput, StepError> {
        let mut out = StepOutput::default();
        self.step_into(input, &mut out)?;
        Ok(out)
    }

    /// One control period (module docs), its command written into the caller's `out`: a
    /// controller that keeps one output (and its input) from step to step makes a steady-state
    /// step allocate nothing (`tests/step_allocations.rs`).
    ///
    /// # Errors
    /// A step at or before the last one's time, measured joints far from the last command,
    /// or an invalid field; the session (and `out`) are then unchanged.
    pub fn step_into(&mut self, input: &StepInput, out: &mut StepOutput) -> Result<(), StepError> {
        self.validate(input)?;
        let replans_before = self.stats.replans;
        // A plan the last step asked for and nobody made since (or handed out and not back):
        // made now, before anything of this step is known, so the commands are the same
        // whether it was made between the steps, by a planner thread, or here.
        if self.plans_taken.is_some() {
            self.reclaim_plans();
        }
        self.plan_deferred();
        let t = input.t_s;
        self.last_step_s = Some(t);
        self.tracker.begin_step();
        for o in &input.observed {
            self.tracker.observe(o);
            crate::preempt::point();
        }
        self.tracker.forget(
            t,
            self.options.forget_after_s,
            self.options.forget_after_steps(),
        );
        self.rebuild_scene(t);
        self.planning_news = false;
        let replanned = self.adopt_replan(t);
        if let Some(goal) = input.goal
            && goal != self.problem.goal
        {
            self.problem.goal = goal;
            self.joint_plan_wanted = None;
            self.joint_plan_made = None;
            self.sds_wanted = None;
            self.sds_made = None;
            self.plan_epoch += 1;
            self.plans_out = false;
            self.plans_taken = None;
            self.next_key_node_replan_s = 0.0;
            self.dwa.set_goal(goal);
            self.approach.clear();
            self.best_goal_m = (goal - self.state.position).norm();
            self.progress_s = t;
            self.progressed_s = t;
            self.futile_replans = 0;
            self.status = Status::Moving;
            self.reason.clear();
            // Straight for the goal until the path to it is made (before the next step).
            self.targets = Targets::new(vec![goal], &self.state.position);
            self.ask_replan(t, "the goal changed", false);
        }
        self.t_s = t;
        let now_q = input.joints_rad.unwrap_or(self.q);
        let now_c = self
            .robot
            .collision
            .min_clearance(&self.robot, &now_q, &self.scene, t);
        // The safety margin, at least MIN_SAFETY_MARGIN_M (the tracks are estimates), or no
        // closer than the arm is now.
        let keep = self.arm.safety_margin_m.max(MIN_SAFETY_MARGIN_M).min(now_c);
        // Likewise from the arm itself: its margin, or no closer than it is. A lower bound
        // of at least the margin decides as the exact value would.
        let self_margin = self.robot.self_margin_m.max(MIN_SELF_MARGIN_M);
        let own_now = self
            .robot
            .collision
            .self_clearance_near(&self.robot, &now_q, &mut self.self_anchor, self_margin)
            .map_or(f64::INFINITY, |s| s.distance_m);
        self.self_keep_m = self_margin.min(own_now);
        let made = match self.status {
            Status::Arrived | Status::Stopped => self.rest(t, keep),
            Status::Moving | Status::Holding => {
                self.replan_if_needed(t);
                if self.status == Status::Stopped {
                    self.rest(t, keep)
                } else {
                    self.drive(t, keep)
                }
            }
        };
        self.stats.steps += 1;
        if self.status == Status::Holding {
            self.stats.holding_steps += 1;
        }
        out.t_s = made.t_s;
        out.positions_rad = made.positions_rad;
        out.velocities_rad_s = made.velocities_rad_s;
        out.accelerations_rad_s2 = made.accelerations_rad_s2;
        out.tcp_m = made.tcp_m;
        out.status = made.status;
        out.reason.clone_from(&self.reason);
        out.weights = made.weights;
        out.clearance_m = made.clearance_m;
        out.replanned = replanned || self.stats.replans > replans_before;
        out.tracked = self.tracker.len();
        Ok(())
    }

    pub(super) fn validate(&self, input: &StepInput) -> Result<(), StepError> {
        use crate::validate::FieldPath;
        let invalid =
            |field: FieldPath, reason: String| StepError::Invalid(FieldError::new(field, reason));
        if !input.t_s.is_finite() {
            return Err(invalid(
                FieldPath::key("t_s"),
                "must be a finite number".into(),
            ));
        }
        let last = self.last_step_s.unwrap_or(self.t_s - f64::EPSILON);
        if input.t_s <= last {
            return Err(StepError::InThePast {
                t_s: input.t_s,
                last_s: last,
            });
        }
        if input.t_s - last > 3600.0 {
            return Err(invalid(
                FieldPath::key("t_s"),
                format!(
                    "{} s after the last step: at most an hour",
                    input.t_s - last
                ),
            ));
        }
        if let Some(q) = &input.joints_rad {
            for (j, x) in q.iter().enumerate() {
                if !x.is_finite() {
                    return Err(invalid(
                        FieldPath::key("joints_rad").at(j),
                        "must be a finite number".into(),
                    ));
                }
                let d = (x - self.q[j]).abs();
                if d > self.options.max_joint_deviation_rad {
                    return Err(StepError::JointsFar {
                        joint: j,
                        deviation_rad: d,
                        limit_rad: self.options.max_joint_deviation_rad,
                    });
                }
            }
        }
        if input.observed.len() > MAX_OBSERVED {
            return Err(invalid(
                FieldPath::key("obstacles"),
                format!(
                    "{} obstacles; at most {MAX_OBSERVED} per step",
                    input.observed.len()
                ),
            ));
        }
        for (i, o) in input.observed.iter().enumerate() {
            let at = |f: &str| FieldPath::key("obstacles").at(i).and(f);
            if o.id.is_empty() || o.id.chars().count() > 64 {
                return Err(invalid(at("id"), "must be 1 … 64 characters".into()));
            }
            if input.observed[..i].iter().any(|p| p.id == o.id) {
                return Err(invalid(
                    at("id"),
                    format!("`{}` is observed twice in one step", o.id),
                ));
            }
            if !o
                .center
                .coords
                .iter()
                .all(|x| x.is_finite() && x.abs() < 1e3)
            {
                return Err(invalid(
                    at("center_mm"),
                    "must be finite and within 1000 km".into(),
                ));
            }
            // A sphere's or capsule's radius is above 0; a solid's growth may be 0.
            let solid = matches!(o.core, crate::geometry::Core::Solid(_));
            if !(o.radius_m.is_finite() && (o.radius_m > 0.0 || solid) && o.radius_m < 10.0) {
                return Err(invalid(
                    at("radius_mm"),
                    format!("must be above 0 and below 10 m, got {} m", o.radius_m),
                ));
            }
            let (_, bound) = match &o.core {
                crate::geometry::Core::Solid(s) => s.bounding_sphere(),
                crate::geometry::Core::Segment(axis) => (*axis, axis.norm()),
                crate::geometry::Core::Point => (nalgebra::Vector3::zeros(), 0.0),
            };
            if !(bound.is_finite() && bound < 10.0) {
                return Err(invalid(
                    at("shape"),
                    format!("must fit within a 10 m sphere, got {bound} m"),
                ));
            }
            if let Some(v) = o.velocity_m_s
                && !(v.iter().all(|x| x.is_finite()) && v.norm() <= 10.0)
            {
                return Err(invalid(
                    at("velocity_mm_s"),
                    "must be finite and at most 10000 mm/s".into(),
                ));
            }
            if !o.t_s.is_finite() || o.t_s > input.t_s + 1e-9 {
                return Err(invalid(
                    at("t_s"),
                    "an observation cannot be from after the step".into(),
                ));
            }
        }
        if let Some(g) = input.goal {
            if !g.coords.iter().all(|x| x.is_finite()) {
                return Err(invalid(FieldPath::key("goal_mm"), "must be finite".into()));
            }
            if !self.problem.scene.workspace.contains(&g) {
                return Err(invalid(
                    FieldPath::key("goal_mm"),
                    "is outside the session's workspace".into(),
                ));
            }
        }
        Ok(())
    }

    /// How long from now (s) until the arm can have reacted to what a track does next and be
    /// at rest: its next look (a period), then the stop that may follow this step's command —
    /// one period of speed-up at most, then to rest at the joints' acceleration limits from
    /// the speed now. The tracks are grown by what they may do unseen over it
    /// ([`track::Track::obstacle`]).
    pub(super) fn reaction_s(&self) -> f64 {
        2.0 * self.options.period_s
            + segment::time_to_rest(&self.v, &self.limits.acceleration_rad_s2)
    }

    /// This step's scenes: the known obstacles and the tracks as obstacles from now.
    pub(super) fn rebuild_scene(&mut self, t: f64) {
        self.scene.obstacles.truncate(0);
        self.scene.obstacles.extend_from_slice(&self.known);
        let period = self.options.period_s;
        let reaction = self.reaction_s();
        self.scene.obstacles.extend(
            self.tracker
                .iter()
                .map(|(_, tr)| tr.obstacle(t, reaction, self.options.track_speed_bound_m_s)),
        );
        self.escape_scene.obstacles.truncate(0);
        self.escape_scene.obstacles.extend_from_slice(&self.known);
        self.escape_scene.obstacles.extend(
            self.tracker
                .iter()
                .map(|(_, tr)| tr.obstacle(t, period, self.options.track_speed_bound_m_s)),
        );
        self.agent_scene.obstacles.clear();
        let r = self.agent.radius_m;
        self.agent_scene
            .obstacles
            .extend(self.scene.obstacles.iter().map(|o| Obstacle {
                radius_m: o.radius_m + r,
                ..o.clone()
            }));
        self.dwa.set_scene(&self.agent_scene);
        let from = t + period;
        self.scene
            .swept_into(from, from + reaction + self.dwell_s(), 4, &mut self.dwell);
        self.guard
            .observe(self.scene.obstacles.iter().filter(|o| !o.is_static()));
    }
}
