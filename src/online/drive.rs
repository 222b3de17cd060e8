//! Driving: the window's candidates made into joint motions for one period (IK, the
//! Hermite segment within the limits), scored, checked and executed; the protective stop
//! when none passes (module docs, 2–3).

use super::*;

impl Session {
    /// Nothing to say of an ordinary step: the reason is cleared, unless it is this step's
    /// news from the plans it adopted (a re-plan made or given up), which it reports.
    fn moving_on(&mut self) {
        if !self.planning_news {
            self.reason.clear();
        }
    }

    /// At rest (arrived or stopped): brake to rest if still moving, then stay — unless
    /// something is coming at the arm: it evades as a holding arm does (`Session::evade`).
    /// An arrived arm then holds until it is clear and goes back to its goal; a stopped one
    /// stays stopped, the evasion in its reason.
    pub(super) fn rest(&mut self, t: f64, keep: f64) -> StepOutput {
        let (seg, _) = segment::braking(
            &self.q,
            &self.v,
            &self.limits.acceleration_rad_s2,
            self.options.period_s,
        );
        let hazard = match self.check_stop(&seg, t, keep) {
            Ok(c) => {
                if self.status == Status::Stopped {
                    self.reason.clone_from(&self.stop_reason);
                }
                return self.execute(seg, t, c, None);
            }
            // The robot's own (its kinematics, itself): moving does not help.
            Err(h) if h.own => return self.execute(seg, t, h.clearance_m, None),
            Err(h) => h,
        };
        if self.status == Status::Arrived {
            self.status = Status::Holding;
            self.stats.holds += 1;
            self.say(&hazard.what);
            // Back to the goal from wherever the evasion ends, on fresh clocks.
            self.best_goal_m = f64::INFINITY;
            self.progress_s = t;
            self.progressed_s = t;
            self.futile_replans = 0;
        } else {
            self.say(&hazard.what);
            let stop = self.stop_reason.as_deref().unwrap_or("");
            let text = self.reason.write_more(hazard.what.code());
            text.push_str("; stopped: ");
            text.push_str(stop);
        }
        let stop_c = self.score(&seg, t).clearance_m;
        let out = self.evade(t, keep, seg, stop_c, None);
        self.follow_joints();
        out
    }

    /// Moving or holding: the window's command if it is safe, else the protective stop.
    pub(super) fn drive(&mut self, t: f64, keep: f64) -> StepOutput {
        if self.joint_path.is_some() || self.joint_pending {
            return self.drive_joint(t, keep);
        }
        let period = self.options.period_s;
        let pitch_limit = self.problem.params.dwa.pitch_limit_rad;
        let goal = self.problem.goal;
        let at_goal = (self.state.position - goal).norm() <= self.agent.goal_tolerance_m;
        if at_goal && self.approach.is_empty() {
            if let Ok(points) = local::final_approach(
                &self.state,
                0.0,
                &goal,
                &self.agent,
                &self.agent_scene.frozen_at(t),
            ) {
                self.approach = points.into_iter().map(|(p, _)| p).rev().collect();
            }
            if self.approach.is_empty() && self.v.iter().all(|x| *x == 0.0) {
                self.status = Status::Arrived;
                self.reason.clear();
                return self.rest(t, keep);
            }
        }
        let mut weights = None;
        let mut hazard: Option<Hazard> = None;
        if let Some(&next_point) = self.approach.last() {
            // The final approach: to the goal, at rest (`local::final_approach`).
            let after = self
                .approach
                .get(self.approach.len().wrapping_sub(2))
                .copied();
            let velocity = after.map_or(Vector3::zeros(), |p| {
                (p - self.state.position) / (2.0 * period)
            });
            match self.propose(&next_point, &velocity, t, keep) {
                Ok((seg, c)) => {
                    self.approach.pop();
                    let mut s = self.state;
                    s.position = next_point;
                    s.v_m_s = velocity.norm();
                    self.state = s;
                    if self.approach.is_empty() {
                        self.status = Status::Arrived;
                        self.reason.clear();
                    } else {
                        self.status = Status::Moving;
                    }
                    return self.execute(seg, t, c, None);
                }
                Err(h) => {
                    self.approach.clear();
                    hazard = Some(h);
                }
            }
        } else {
            self.targets
                .advance(&self.state.position, self.subgoal_tolerance());
            let target = self.targets.current();
            let w = match self.options.planner.weighting() {
                Weighting::Fixed => self.problem.params.dwa.weights,
                _ => {
                    let clearance = self
                        .agent_scene
                        .clearance_at(&self.state.position, t)
                        .distance_m;
                    let d_sense = self
                        .problem
                        .params
                        .dwa
                        .d_sense_m
                        .unwrap_or(self.dwa.dist_cap_m());
                    fuzzy::weights(
                        self.targets.dist_goal(&self.state.position),
                        clearance / d_sense,
                    )
                }
            };
            weights = Some(w);
            let aim = match self.problem.params.dwa.aim {
                Aim::Target => target,
                Aim::Lookahead => self.targets.ahead(
                    &self.state.position,
                    self.agent.v_max_m_s * self.agent.predict_time_s,
                ),
            };
            let decision = self.dwa.step(&self.state, t, &aim, &w);
            self.executed.trace.push(local::StepRecord {
                t_s: t,
                state: self.state,
                weights: w,
                clearance_m: self
                    .agent_scene
                    .clearance_at(&self.state.position, t)
                    .distance_m,
                target: self.targets.index(),
                admissible: decision.admissible,
            });
            let tip = self.state.position;
            self.guard.placed(&tip, ArmBody::posture(&self.q));
            let first = match decision.command {
                Some(c) => {
                    self.guard
                        .screen(&self.dwa, &self.state, t, c, &self.agent, pitch_limit)
                }
                None => self.dwa.fallback(&self.state),
            };
            let mut tried: [usize; MAX_ALTERNATIVES] = [usize::MAX; MAX_ALTERNATIVES];
            let mut command = Some(first);
            let mut n = 0;
            while let Some(c) = command {
                match self.try_command(c, t, keep) {
                    Ok((seg, c_min, next)) => {
                        self.state = next;
                        self.status = Status::Moving;
                        self.moving_on();
                        self.note_progress(t);
                        return self.execute(seg, t, c_min, weights);
                    }
                    Err(h) => {
                        hazard.get_or_insert(h);
                    }
                }
                // The window's next best, not yet tried.
                if n >= MAX_ALTERNATIVES {
                    break;
                }
                let candidates = self.dwa.candidates();
                command = self
                    .dwa
                    .best_excluding(&tried[..n])
                    .filter(|i| candidates[*i].command != c)
                    .map(|i| {
                        tried[n] = i;
                        candidates[i].command
                    })
                    .or_else(|| {
                        // The best was `c` itself: skip it.
                        tried[n] = self.dwa.best_excluding(&tried[..n]).unwrap_or(usize::MAX);
                        self.dwa
                            .best_excluding(&tried[..=n])
                            .map(|i| candidates[i].command)
                    });
                n += 1;
            }
        }
        self.hold(t, keep, hazard, weights)
    }

    /// Nothing the planner prefers is safe (`hazard` says why): the protective stop if it is
    /// safe, else the clearest evasion (module docs, 4).
    pub(super) fn hold(
        &mut self,
        t: f64,
        keep: f64,
        hazard: Option<Hazard>,
        weights: Option<Weights>,
    ) -> StepOutput {
        let period = self.options.period_s;
        let (stop, _) =
            segment::braking(&self.q, &self.v, &self.limits.acceleration_rad_s2, period);
        let stopped = self.check_stop(&stop, t, keep);
        if self.status != Status::Holding {
            self.stats.holds += 1;
        }
        self.status = Status::Holding;
        // Held by the robot itself (its reach, limits or links) while following the TCP
        // plan: the window does not see those, and waiting will not help — a joint-space path
        // (module docs, 6).
        if hazard.as_ref().is_some_and(|h| h.own) && self.joint_path.is_none() && self.arm.fallback
        {
            self.joint_pending = true;
        }
        match &hazard {
            Some(h) => self.say(&h.what),
            None => self.moving_on(),
        }
        let stop_c = match stopped {
            Ok(c) => {
                let out = self.execute(stop, t, c, weights);
                self.follow_joints();
                return out;
            }
            // Its least clearance over the whole check, to compare the evasions with.
            Err(_) => self.score(&stop, t).clearance_m,
        };
        self.evade(t, keep, stop, stop_c, weights)
    }

    pub(super) fn subgoal_tolerance(&self) -> f64 {
        self.problem
            .params
            .dwa
            .subgoal_tolerance_m
            .unwrap_or(2.0 * self.agent.goal_tolerance_m)
    }

    /// The TCP's state one period after `c` (eqs. 7–11 for the heading and speed) and its
    /// velocity then. The position moves by the mean of the velocities at both ends — the
    /// constant acceleration the window's speed change stands for — not by the end one as in
    /// the window's own prediction: so the arm's curve through the two commands does not
    /// accelerate one way and then the other within the period.
    pub(super) fn advance(&self, c: Command) -> (AgentState, Vector3<f64>) {
        let pitch_limit = self.problem.params.dwa.pitch_limit_rad;
        let period = self.options.period_s;
        let mut next = self.state.advance(c, period, pitch_limit);
        let (v0, v1) = (self.state.velocity(), next.velocity());
        next.position = self.state.position + (v0 + v1) * (period / 2.0);
        (next, v1)
    }

    /// The window's command `c` for one period: the TCP's next state, followed by the arm
    /// within its limits (shortened if need be) and checked.
    pub(super) fn try_command(
        &mut self,
        c: Command,
        t: f64,
        keep: f64,
    ) -> Result<(Segment, f64, AgentState), Hazard> {
        let mut first_err = None;
        for k in SHORTENINGS {
            let cmd = Command {
                v_m_s: c.v_m_s * k,
                ..c
            };
            // The window's admissible speeds start at the current speed's reach: a shortened
            // step slows the TCP by more than the window allows only for the arm's sake.
            let (next, velocity) = self.advance(cmd);
            match self.propose(&next.position, &velocity, t, keep) {
                Ok((seg, c_min)) => return Ok((seg, c_min, next)),
                Err(h) => {
                    let kinematic = h.is_kinematic();
                    first_err.get_or_insert(h);
                    if !kinematic {
                        break;
                    }
                }
            }
        }
        Err(first_err.unwrap_or(Hazard::kinematic(What::NoCommand)))
    }

    /// The arm's segment to the TCP at `tip` moving at `velocity`, within the joint limits
    /// and checked (module docs, 3–4).
    pub(super) fn propose(
        &mut self,
        tip: &Point3<f64>,
        velocity: &Vector3<f64>,
        t: f64,
        keep: f64,
    ) -> Result<(Segment, f64), Hazard> {
        let seg = self.follow(tip, velocity)?;
        let c = self.check_stop(&seg, t, keep)?;
        Ok((seg, c))
    }

    /// The arm's segment to the TCP at `tip` moving at `velocity` (IK warm-started from the
    /// arm now, the joint velocity by the Jacobian's inverse), if the joints can make it
    /// within their limits (module docs, 3).
    pub(super) fn follow(
        &self,
        tip: &Point3<f64>,
        velocity: &Vector3<f64>,
    ) -> Result<Segment, Hazard> {
        // The kept orientation; off the TCP plan (a joint-space path, which holds it only at
        // its ends), the tool's orientation now.
        let orientation = if self.joint_path.is_some() || self.joint_pending {
            self.robot.tcp_pose(&self.q).rotation
        } else {
            self.orientation
        };
        let target = Isometry3::from_parts(Translation3::from(tip.coords), orientation);
        let q1 = self
            .robot
            .solve_ik(&target, &self.q, &self.ik)
            .map_err(|_| Hazard::kinematic(What::NoIk { tip_m: *tip }))?
            .q;
        if largest_step(&self.q, &q1).1 > crate::motion::body::MAX_PLACE_STEP_RAD {
            return Err(Hazard::kinematic(What::IkJump));
        }
        let (_, jac) = self.robot.jacobian(&q1);
        let twist = Vector6::new(velocity.x, velocity.y, velocity.z, 0.0, 0.0, 0.0);
        let v1 = JointRates::new(&jac, self.robot.dof())
            .ok_or(Hazard::kinematic(What::Singular))?
            .solve(&twist);
        let seg = Segment {
            q0: self.q,
            v0: self.v,
            q1,
            v1,
            period_s: self.options.period_s,
        };
        let (rv, ra) = seg.limit_ratios(
            &self.limits.velocity_rad_s,
            &self.limits.acceleration_rad_s2,
        );
        if rv > 1.0 + 1e-9 || ra > 1.0 + 1e-9 {
            return Err(Hazard::limits(What::StepLimits {
                velocity: rv,
                acceleration: ra,
            }));
        }
        let (excess, j) = seg.position_excess(&self.lower, &self.upper);
        if excess > 0.0 {
            return Err(Hazard::kinematic(What::PastLimit {
                joint: j,
                excess_rad: excess,
            }));
        }
        Ok(seg)
    }

    /// How clear the checked motion of `seg` stays, for comparing evasions: the least
    /// clearance (m) over the poses of [`Session::check_stop`] (a self-collision counts as
    /// its pair's distance) and at rest against the dwell, without stopping at the first
    /// that fails, and whether every pose keeps the margin from what is certain — the static
    /// obstacles and the floor: the safety margin, or where the arm is nearer now, no less
    /// than now ([`Scored::keeps_fixed`]). A pose within [`FIXED_FLOOR_M`] of them (or, where
    /// the arm is nearer now, nearer than now), or within the self margin, scores −∞: no
    /// evasion goes there, whatever is coming.
    ///
    /// Ours: an evasion into a static obstacle's margin (never to [`FIXED_FLOOR_M`]) is the
    /// clearest of last resort only (`choose_evasion`). Refusing every such pose — as this did
    /// before — froze an arm that had come 4 mm from a static sphere while a hidden one came
    /// at its forearm from the other side: every way out went nearer the static sphere, so
    /// the arm held still and was hit (online suite seed 2, case 15).
    pub(super) fn score(&mut self, seg: &Segment, t: f64) -> Scored {
        let mut poses = std::mem::take(&mut self.poses);
        self.stop_poses(seg, t, &mut poses);
        let margin = self.self_margin_m();
        let mut least = f64::INFINITY;
        // The arm's clearance from itself at the last pose (m), and whether it is exact.
        let mut own_prev: Option<(f64, bool)> = None;
        // The clearance from what is certain (the static obstacles, the floor) every pose
        // keeps to keep its margin (the safety margin, or where the arm is nearer now, no
        // less than now), and the least it may come to at all.
        let (mut keep_fixed, mut floor_fixed) = (0.0, 0.0);
        let mut keeps_fixed = true;
        for (k, (q, tq)) in poses.iter().enumerate() {
            // A static obstacle, or the floor, is certain: never an evasion into it, nor
            // into its margin.
            let fixed = self
                .robot
                .collision
                .min_clearance(&self.robot, q, &self.fixed, *tq);
            let c = if k == 0 {
                keep_fixed = self.arm.safety_margin_m.min(fixed).max(0.0);
                floor_fixed = FIXED_FLOOR_M.min(keep_fixed);
                f64::INFINITY
            } else {
                if fixed <= 0.0 || fixed < floor_fixed - 1e-9 {
                    least = f64::NEG_INFINITY;
                    break;
                }
                keeps_fixed &= fixed >= keep_fixed - 1e-9;
                self.robot
                    .collision
                    .min_clearance(&self.robot, q, &self.scene, *tq)
            };
            // So is the arm into itself. Its clearance may be a lower bound wherever that is
            // above the margin and the least clearance so far (it then changes neither the
            // score nor the test below); otherwise it is exact.
            let floor = margin + if k == 0 { 0.0 } else { least.min(c).max(0.0) } + 1e-9;
            let anchored = self.robot.collision.self_clearance_near(
                &self.robot,
                q,
                &mut self.self_anchor,
                floor,
            );
            let exact_here = self.self_anchor.as_ref().is_some_and(|a| a.is_at(q));
            let own = anchored.map_or(f64::INFINITY, |s| s.distance_m);
            let clear_from_prev = own_prev.is_none_or(|prev| {
                self.self_clear_between_bounds(&poses[k - 1].0, prev, q, (own, exact_here))
            });
            if own <= margin || !clear_from_prev {
                least = f64::NEG_INFINITY;
                break;
            }
            own_prev = Some((own, exact_here));
            if k > 0 {
                least = least.min(c).min(own - margin);
            }
        }
        let rest = poses.last().map_or(seg.q1, |p| p.0);
        least = least.min(
            self.robot
                .collision
                .min_clearance(&self.robot, &rest, &self.dwell, t),
        );
        self.poses = poses;
        Scored {
            clearance_m: least,
            keeps_fixed: keeps_fixed && least > f64::NEG_INFINITY,
        }
    }

    /// Commits `seg` as the command.
    pub(super) fn execute(
        &mut self,
        seg: Segment,
        t: f64,
        clearance_m: f64,
        weights: Option<Weights>,
    ) -> StepOutput {
        let (_, _, a1) = seg.at(1.0);
        self.q = seg.q1;
        self.v = seg.v1;
        self.a = a1;
        self.t_s = t + seg.period_s;
        let tcp = Point3::from(self.robot.tcp_pose(&self.q).translation.vector);
        self.record(self.t_s, tcp, clearance_m);
        StepOutput {
            t_s: self.t_s,
            positions_rad: self.q,
            velocities_rad_s: self.v,
            accelerations_rad_s2: self.a,
            tcp_m: tcp,
            status: self.status,
            // The session's reason is copied into the caller's output by the step.
            reason: ReasonText::default(),
            weights,
            clearance_m,
            replanned: false,
            tracked: 0,
        }
    }

    pub(super) fn record(&mut self, t: f64, tcp: Point3<f64>, clearance_m: f64) {
        // Bounded memory: beyond [`MAX_EXECUTED_POINTS`] the older half is dropped.
        if self.executed.status.len() >= MAX_EXECUTED_POINTS {
            let n = MAX_EXECUTED_POINTS / 2;
            let tr = &mut self.executed.trajectory;
            tr.t_s.drain(..n);
            tr.positions_rad.drain(..n);
            tr.velocities_rad_s.drain(..n);
            tr.accelerations_rad_s2.drain(..n);
            tr.tcp_m.drain(..n);
            tr.clearance_m.drain(..n);
            self.executed.status.drain(..n);
            self.executed.dropped += n;
        }
        if self.executed.trace.len() >= MAX_EXECUTED_POINTS {
            self.executed.trace.drain(..MAX_EXECUTED_POINTS / 2);
        }
        if self.executed.events.len() >= MAX_EVENTS {
            self.executed.events.drain(..MAX_EVENTS / 2);
        }
        let tr = &mut self.executed.trajectory;
        tr.t_s.push(t);
        tr.positions_rad.push(self.q);
        tr.velocities_rad_s.push(self.v);
        tr.accelerations_rad_s2.push(self.a);
        tr.tcp_m.push(tcp);
        tr.clearance_m.push(clearance_m);
        self.executed.status.push(self.status);
        let changed = self
            .executed
            .events
            .last()
            .is_none_or(|(_, s, _)| *s != self.status);
        if changed {
            self.executed
                .events
                .push((t, self.status, self.reason.as_deref().map(str::to_owned)));
        }
    }

    /// After a protective stop's period: the TCP's state follows the joints.
    pub(super) fn follow_joints(&mut self) {
        self.state = self.tcp_state(&self.q, &self.v);
    }

    /// The TCP's state with the arm at `q` moving at `v`.
    pub(super) fn tcp_state(&self, q: &Joints, v: &Joints) -> AgentState {
        let pose = self.robot.tcp_pose(q);
        let (_, jac) = self.robot.jacobian(q);
        let qd = nalgebra::SVector::<f64, { crate::robot::MAX_DOF }>::from_column_slice(v.padded());
        let twist = jac * qd;
        let lin = Vector3::new(twist[0], twist[1], twist[2]);
        let limit = self.problem.params.dwa.pitch_limit_rad;
        self.state
            .moving_along(Point3::from(pose.translation.vector), &lin, limit)
    }

    /// A new best distance to the goal (by more than [`PROGRESS_M`]) restarts the stall and
    /// give-up clocks.
    pub(super) fn note_progress(&mut self, t: f64) {
        let d = (self.state.position - self.problem.goal).norm();
        if d < self.best_goal_m - PROGRESS_M {
            self.best_goal_m = d;
            self.progress_s = t;
            self.progressed_s = t;
            self.futile_replans = 0;
        }
    }
}
