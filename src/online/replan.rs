//! Re-planning (module docs, 5–6): SDS re-plans and joint-space paths asked for by a step,
//! made between steps (here or by a server's planner thread) and adopted by the next.

use std::fmt::Write as _;

use super::*;

impl Session {
    /// Whether a step asked for a plan to be made before the next step
    /// ([`Session::plan_deferred`]).
    pub fn wants_planning(&self) -> bool {
        self.joint_plan_wanted.is_some() || self.sds_wanted.is_some()
    }

    /// Makes the plans the last step asked for (an SDS re-plan, a joint-space path: the
    /// costly part of a session), if any. A caller that steps the session itself may call it
    /// after a step, so that planning is not in the next step's latency; otherwise the next
    /// step makes them first. Either way the commands are the same (the plans are made from
    /// the state the asking step left). Whether it planned.
    pub fn plan_deferred(&mut self) -> bool {
        match self.take_plans() {
            Some(job) => {
                let made = job.run();
                self.adopt_plans(made);
                true
            }
            None => false,
        }
    }

    /// The plans the last step asked for, as a job that owns its inputs (`None` if none), to
    /// be made without holding the session ([`planning::PlanJob::run`]) and handed back with
    /// [`Session::adopt_plans`]. Until then the session asks for no other plan: a step holds
    /// at rest for a joint-space path, or goes on along the old global path.
    pub fn take_plans(&mut self) -> Option<planning::PlanJob> {
        if self.sds_wanted.is_none() && self.joint_plan_wanted.is_none() {
            return None;
        }
        self.plans_taken = Some((self.sds_wanted, self.joint_plan_wanted));
        let sds = self.sds_wanted.take().map(|w| (w, self.sds_job(true)));
        let joint = self
            .joint_plan_wanted
            .take()
            .map(|(t, q)| (q, self.joint_job(t)));
        self.plans_out = true;
        Some(planning::PlanJob {
            epoch: self.plan_epoch,
            sds,
            joint,
        })
    }

    /// Takes back the plans of [`Session::take_plans`], for the next step to adopt; plans
    /// made for a goal the session no longer has are dropped.
    pub fn adopt_plans(&mut self, made: planning::PlansMade) {
        if made.epoch != self.plan_epoch {
            return;
        }
        self.plans_out = false;
        self.plans_taken = None;
        if let Some(sds) = made.sds {
            self.sds_made = Some(sds);
        }
        if let Some(joint) = made.joint {
            self.joint_plan_made = Some(joint);
        }
    }

    /// Whether plans are handed out ([`Session::take_plans`]) and not yet handed back: the
    /// next step adopts them, if they are back by then ([`Session::adopt_plans`]), or makes
    /// them itself.
    pub fn plans_taken(&self) -> bool {
        self.plans_taken.is_some()
    }

    /// Gives up on the plans handed out: asked for again as they were (the session has not
    /// stepped since, so they are made from the same state, the same plans), and whatever is
    /// handed back for them later dropped. The next step calls it when they are not back.
    pub fn reclaim_plans(&mut self) {
        if let Some((sds, joint)) = self.plans_taken.take() {
            self.sds_wanted = sds;
            self.joint_plan_wanted = joint;
            self.plans_out = false;
            self.plan_epoch += 1;
        }
    }

    /// The joint-space path (module docs, 6): replayed while its motion is safe; interrupted,
    /// the arm brakes, and once at rest a new path is planned from there.
    pub(super) fn drive_joint(&mut self, t: f64, keep: f64) -> StepOutput {
        let period = self.options.period_s;
        if let Some(path) = &self.joint_path {
            let end = path.spline.times().last().copied().unwrap_or(0.0);
            let tau = (t + period - path.t0_s).min(end);
            let next = path.spline.at(tau);
            let seg = Segment {
                q0: self.q,
                v0: self.v,
                q1: next.q,
                v1: if tau >= end {
                    self.robot.zeros()
                } else {
                    next.v
                },
                period_s: period,
            };
            let (rv, ra) = seg.limit_ratios(
                &self.limits.velocity_rad_s,
                &self.limits.acceleration_rad_s2,
            );
            let checked = if rv > 1.0 + 1e-6 || ra > 1.0 + 1e-6 {
                Err(Hazard::kinematic(What::JointPathLimits {
                    velocity: rv,
                    acceleration: ra,
                }))
            } else {
                self.check_stop(&seg, t, keep)
            };
            match checked {
                Ok(c) => {
                    self.progress_s = t;
                    self.progressed_s = t;
                    let arrived = tau >= end;
                    self.status = if arrived {
                        Status::Arrived
                    } else {
                        Status::Moving
                    };
                    self.reason.set(
                        ReasonCode::FollowingJointPath,
                        "following a joint-space path",
                    );
                    if arrived {
                        self.joint_path = None;
                        self.reason.clear();
                    }
                    let out = self.execute(seg, t, c, None);
                    self.follow_joints();
                    return out;
                }
                Err(h) => {
                    self.joint_path = None;
                    self.joint_pending = true;
                    return self.hold(t, keep, Some(h), None);
                }
            }
        }
        let at_rest = self.v.iter().all(|x| *x == 0.0);
        if at_rest && t >= self.next_joint_plan_s {
            // The plan is made between the steps (module docs, 6): adopted here when it was
            // made from where the arm still is.
            match self.joint_plan_made.take() {
                Some((from, Ok(spline))) if from == self.q => {
                    self.joint_path = Some(JointPath { spline, t0_s: t });
                    self.joint_pending = false;
                    self.joint_failures = 0;
                    self.stats.replans += 1;
                    return self.drive_joint(t, keep);
                }
                Some((from, Err(failed))) if from == self.q => {
                    // Each failed search in a row doubles the wait (planning is the costly
                    // part of a session: a blocked arm must not spend the server on it); a
                    // goal or an arm blocked now is looked at again soon.
                    self.next_joint_plan_s = t + if failed.searched {
                        self.joint_failures += 1;
                        JOINT_REPLAN_WAIT_S * f64::from(1u32 << (self.joint_failures - 1).min(3))
                    } else {
                        JOINT_RECHECK_S
                    };
                    self.joint_failure_why.clear();
                    self.joint_failure_why.push_str(&failed.why);
                    let h = Hazard::kinematic(What::NoJointPathYet);
                    return self.hold(t, keep, Some(h), None);
                }
                _ => {
                    if !self.plans_out {
                        self.joint_plan_wanted = Some((t, self.q));
                    }
                    let h = Hazard::kinematic(What::PlanningJointPath);
                    return self.hold(t, keep, Some(h), None);
                }
            }
        }
        let h = Hazard::kinematic(What::BrakingForJointPath);
        self.hold(t, keep, Some(h), None)
    }

    /// The joint-space path to plan from the arm at rest now to the goal (module docs, 6):
    /// around everywhere the obstacles are predicted to be for a while; if that leaves no way,
    /// around the static ones and the slow tracks where they are.
    pub(super) fn joint_job(&self, t: f64) -> planning::JointJob {
        planning::JointJob {
            robot: Arc::clone(&self.robot),
            around: self.scene.swept(t, t + JOINT_PATH_AVOID_S, 4),
            frozen: Scene {
                workspace: self.scene.workspace,
                obstacles: self.frozen_obstacles(t).into(),
            },
            t_s: t,
            q: self.q,
            goal: self.problem.goal,
            orientation: self.orientation,
            arm: self.arm,
            budget_ms: self.options.replan_budget_ms,
            tcp_speed_m_s: self.agent.v_max_m_s,
        }
    }

    /// The known static obstacles and, where they are now, the tracks slower than
    /// [`FROZEN_SPEED_M_S`].
    pub(super) fn frozen_obstacles(&self, t: f64) -> Vec<Obstacle> {
        let mut obstacles: Vec<Obstacle> = self
            .known
            .iter()
            .filter(|o| o.is_static())
            .cloned()
            .collect();
        obstacles.extend(
            self.tracker
                .iter()
                .filter(|(_, tr)| tr.velocity_m_s.norm() < FROZEN_SPEED_M_S)
                .map(|(_, tr)| {
                    let grown =
                        tr.obstacle(t, self.options.period_s, self.options.track_speed_bound_m_s);
                    Obstacle {
                        motion: Motion::Static {
                            center: tr.center_at(t),
                        },
                        ..grown
                    }
                }),
        );
        obstacles
    }

    /// Asks for a re-plan when the local planner stalls or a key node ahead is blocked
    /// (module docs, 5), or stops after `give_up_s` without progress.
    pub(super) fn replan_if_needed(&mut self, t: f64) {
        self.note_progress(t);
        if t - self.progressed_s >= self.options.give_up_s {
            self.status = Status::Stopped;
            let _ = write!(
                self.reason.write(ReasonCode::NoProgress),
                "no progress towards the goal for {:.1} s ({} re-plans)",
                self.options.give_up_s,
                self.futile_replans
            );
            self.stop_reason.clone_from(&self.reason);
            return;
        }
        if t - self.progress_s >= self.options.stall_s {
            self.progress_s = t;
            self.futile_replans += 1;
            // First SDS again from here (a joint-space path if it finds none); then, as
            // offline, a joint-space path.
            if self.futile_replans == 1 && self.ask_replan(t, "no progress", true) {
                return;
            }
            self.fall_back_to_joints();
            return;
        }
        // Not while a joint-space path is on (key nodes are not followed then), nor soon
        // after a re-plan found no way round.
        if self.options.planner.guidance() != Guidance::SdsKeyNodes
            || self.global_path.is_empty()
            || self.joint_path.is_some()
            || self.joint_pending
            || t < self.next_key_node_replan_s
        {
            return;
        }
        let margin = self.agent.radius_m + self.arm.safety_margin_m;
        // Only by a track a re-plan plans around (a slow one, frozen where it is): around a
        // fast one it would find the same path, blocked again at the next step — the window
        // steers round those.
        let blocked = self.targets.points()[self.targets.index()..]
            .iter()
            .take(3)
            .any(|p| {
                self.tracker.iter().any(|(_, tr)| {
                    tr.velocity_m_s.norm() < FROZEN_SPEED_M_S
                        && tr.shape_at(t).clearance_at(p, t) < margin
                })
            });
        if blocked {
            self.ask_replan(t, "a key node ahead is blocked", false);
        }
    }

    /// Asks for SDS again from the TCP, made before the next step ([`Session::plan_deferred`])
    /// and adopted by it ([`Session::adopt_replan`]); `fallback`: if it finds no path, a
    /// joint-space path. Whether the planner re-plans at all (SDS guidance).
    pub(super) fn ask_replan(&mut self, t: f64, why: &'static str, fallback: bool) -> bool {
        if self.options.planner.guidance() != Guidance::SdsKeyNodes {
            return false;
        }
        if self.plans_out {
            // One plan at a time: this one is asked again if it is still wanted then.
            return true;
        }
        self.sds_wanted = Some(SdsWanted {
            t_s: t,
            why,
            fallback,
        });
        true
    }

    /// Adopts the SDS re-plan the last step asked for, if one was made: its key nodes become
    /// the targets; one that found no path keeps the old path and, if asked, turns to a
    /// joint-space path, or waits [`KEY_NODE_REPLAN_WAIT_S`] before a blocked key node asks
    /// again. Whether it re-planned.
    pub(super) fn adopt_replan(&mut self, t: f64) -> bool {
        let Some((wanted, made)) = self.sds_made.take() else {
            return false;
        };
        match made {
            Ok(g) => {
                self.adopt_global_path(g);
                self.stats.replans += 1;
                self.planning_news = true;
                let _ = write!(
                    self.reason.write(ReasonCode::Replanned),
                    "re-planned at t = {:.2} s: {}",
                    wanted.t_s,
                    wanted.why
                );
                true
            }
            Err(e) => {
                if let PlanError::TimedOut { after_ms, .. } = e {
                    self.planning_news = true;
                    let _ = write!(
                        self.reason.write(ReasonCode::ReplanAborted),
                        "the re-plan asked for at t = {:.2} s ({}) was given up after its \
                         wall-clock budget ({after_ms:.0} ms)",
                        wanted.t_s,
                        wanted.why
                    );
                }
                if wanted.fallback {
                    self.fall_back_to_joints();
                } else {
                    self.next_key_node_replan_s = t + KEY_NODE_REPLAN_WAIT_S;
                }
                false
            }
        }
    }

    /// A joint-space path to the goal instead of the TCP plan, if the request allows it.
    pub(super) fn fall_back_to_joints(&mut self) {
        if self.arm.fallback {
            self.joint_pending = true;
            self.joint_path = None;
        }
    }

    /// The SDS result's key nodes as the targets from the TCP now, and its path.
    pub(super) fn adopt_global_path(&mut self, g: sds::SdsResult) {
        self.targets = Targets::new(g.key_nodes, &self.state.position);
        self.global_path = g.path;
    }

    /// SDS from the TCP now, over the known static obstacles and, `from_now`, the slow tracks
    /// frozen where they are.
    pub(super) fn sds_job(&self, from_now: bool) -> planning::SdsJob {
        let t = self.t_s;
        let mut problem = self.problem.clone();
        problem.start = self.state.position;
        problem.scene.obstacles = if from_now {
            self.frozen_obstacles(t).into()
        } else {
            self.known
                .iter()
                .filter(|o| o.is_static())
                .cloned()
                .collect()
        };
        planning::SdsJob {
            problem,
            robot: Arc::clone(&self.robot),
            q: self.q,
            orientation: self.orientation,
            margin_m: self.arm.safety_margin_m,
            budget_ms: self.options.replan_budget_ms,
        }
    }
}
