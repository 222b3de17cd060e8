//! Safety certification (module docs, 4): the pose a command reaches and the protective
//! stop from there checked with the robot's exact geometry against the static obstacles,
//! the tracks where they will be, the floor and the arm itself, certified between poses.

use super::*;

/// How far past a position limit a period and its stop may go (rad): rounding, not motion.
pub(super) const STOP_LIMIT_TOLERANCE_RAD: f64 = 1e-9;

impl Session {
    /// The whole-arm clearance at `q` at `t` from the scene and the floor (m); `None` when
    /// the robot itself is in the way (self-collision), with the pair.
    pub(super) fn clearance(&self, q: &Joints, t: f64) -> Option<f64> {
        self.self_hazard(q).is_none().then(|| {
            self.robot
                .collision
                .min_clearance(&self.robot, q, &self.scene, t)
        })
    }

    pub(super) fn self_hazard(&self, q: &Joints) -> Option<SelfClearance> {
        self.robot
            .collision
            .self_clearance(&self.robot, q)
            .filter(|s| !(s.distance_m > 0.0 && s.distance_m >= self.self_margin_m()))
    }

    /// The clearance the arm keeps from itself (m): the robot's self margin, and online at
    /// least [`MIN_SELF_MARGIN_M`] — a stop certified to touch nothing by a hair is not one a
    /// controller tracking the commands within its own error can rely on — or, where the arm
    /// is nearer itself than that now, no nearer.
    pub(super) fn self_margin_m(&self) -> f64 {
        self.self_keep_m
    }

    /// How long an arm at rest after its protective stop must stay clear of the predicted
    /// obstacles (s): the window's prediction horizon (Table 3's, time-scaled for the arm),
    /// at most [`MAX_DWELL_S`] — a constant-velocity prediction says little beyond that, and
    /// the session keeps watching: an obstacle that keeps coming is evaded then.
    pub(super) fn dwell_s(&self) -> f64 {
        self.agent.predict_time_s.min(MAX_DWELL_S)
    }

    /// Whether the arm stays clear of itself between `a` and `b` (self distances `da`, `db`):
    /// their sum exceeds the travel bound, or, bisecting the joint motion up to `depth` times,
    /// each half's does.
    pub(super) fn self_clear_between(
        &self,
        a: &Joints,
        da: f64,
        b: &Joints,
        db: f64,
        depth: u32,
    ) -> bool {
        let travel = self.robot.travel_bound_m(a, b);
        if da + db > travel {
            return true;
        }
        if depth == 0 {
            return false;
        }
        let mid: Joints = Joints::from_fn(a.len(), |j| (a[j] + b[j]) / 2.0);
        let dm = self
            .robot
            .collision
            .self_clearance(&self.robot, &mid)
            .map_or(f64::INFINITY, |s| s.distance_m);
        dm > 0.0
            && self.self_clear_between(a, da, &mid, dm, depth - 1)
            && self.self_clear_between(&mid, dm, b, db, depth - 1)
    }

    /// [`Session::self_clear_between`] on clearances that may be lower bounds (each with
    /// whether it is exact): the test only passes more easily with larger clearances, so one
    /// the bounds fail is tried again with the exact values.
    pub(super) fn self_clear_between_bounds(
        &self,
        a: &Joints,
        (da, a_exact): (f64, bool),
        b: &Joints,
        (db, b_exact): (f64, bool),
    ) -> bool {
        let exact = |q: &Joints, d: f64, is_exact: bool| {
            if is_exact {
                d
            } else {
                self.robot
                    .collision
                    .self_clearance(&self.robot, q)
                    .map_or(f64::INFINITY, |s| s.distance_m)
            }
        };
        self.self_clear_between(a, da, b, db, SELF_BISECTIONS)
            || (!(a_exact && b_exact)
                && self.self_clear_between(
                    a,
                    exact(a, da, a_exact),
                    b,
                    exact(b, db, b_exact),
                    SELF_BISECTIONS,
                ))
    }

    /// The poses [`Session::check_stop`] checks: now, the end of the period, and the
    /// protective stop from there at most [`STOP_SPACING_M`] of arm travel apart.
    pub(super) fn stop_poses(&self, seg: &Segment, t: f64, poses: &mut Vec<(Joints, f64)>) {
        let period = seg.period_s;
        let accel = self.limits.acceleration_rad_s2;
        poses.clear();
        poses.push((seg.q0, t));
        poses.push((seg.q1, t + period));
        let (end, to_rest) =
            segment::stop_position(&seg.q1, &seg.v1, &accel, period, f64::INFINITY);
        let stop_travel = self.robot.travel_bound_m(&end, &seg.q1);
        let n = ((stop_travel / STOP_SPACING_M).ceil() as usize).clamp(1, MAX_STOP_POSES);
        if to_rest > 0.0 {
            for k in 1..=n {
                let tau = to_rest * k as f64 / n as f64;
                let (q, _) = segment::stop_position(&seg.q1, &seg.v1, &accel, period, tau);
                poses.push((q, t + period + tau));
            }
        }
    }

    /// Checks the period's segment and the protective stop after it (module docs, 4); the
    /// least clearance, or what fails.
    pub(super) fn check_stop(&mut self, seg: &Segment, t: f64, keep: f64) -> Result<f64, Hazard> {
        // Within the position limits, the stop included (`Segment::stop_excess`).
        let (excess, joint) =
            seg.stop_excess(&self.lower, &self.upper, &self.limits.acceleration_rad_s2);
        if excess > STOP_LIMIT_TOLERANCE_RAD {
            return Err(Hazard::kinematic(What::PastLimit {
                joint,
                excess_rad: excess,
            }));
        }
        let mut poses = std::mem::take(&mut self.poses);
        self.stop_poses(seg, t, &mut poses);
        let result = self.certify(&poses, seg, keep).and_then(|least| {
            // At rest after the stop, for the dwell time: against everywhere the obstacles
            // are predicted to be.
            let rest = poses.last().map_or(seg.q1, |p| p.0);
            // Contact-free suffices there: the margin is kept by the poses the arm will
            // pass, the dwell is a prediction of where the obstacles may go.
            let c = self
                .robot
                .collision
                .min_clearance(&self.robot, &rest, &self.dwell, t);
            if c <= keep.min(0.0) {
                Err(Hazard::obstacle(
                    What::Dwell {
                        clearance_m: c,
                        dwell_s: self.dwell_s(),
                    },
                    c,
                ))
            } else {
                Ok(least.min(c))
            }
        });
        self.poses = poses;
        result
    }

    /// Every pose after the first keeps `keep`, and between consecutive poses the arm is
    /// contact-free: `c_a + c_b` exceeds how far any point of the arm and of an obstacle can
    /// move between them.
    ///
    /// The arm's clearance from itself may be a lower bound from the last pose where it was
    /// worked out ([`crate::robot::collision::ArmShapes::self_clearance_near`], at least
    /// [`crate::robot::collision::SELF_EXACT_M`] and the self margin), and is worked out
    /// exactly wherever a bound would not decide.
    pub(super) fn certify(
        &mut self,
        poses: &[(Joints, f64)],
        seg: &Segment,
        keep: f64,
    ) -> Result<f64, Hazard> {
        let obstacle_speed = self.scene.max_speed_m_s();
        let seg_travel = seg.travel();
        let mut least = f64::INFINITY;
        let mut prev: Option<(f64, (f64, bool))> = None;
        let self_margin = self.self_margin_m();
        for (k, (q, tq)) in poses.iter().enumerate() {
            let own = self.robot.collision.self_clearance_near(
                &self.robot,
                q,
                &mut self.self_anchor,
                self_margin,
            );
            if let Some(s) = own.filter(|s| !(s.distance_m > 0.0 && s.distance_m >= self_margin)) {
                return Err(Hazard::own(
                    What::SelfNear {
                        link_a: s.link_a,
                        link_b: s.link_b,
                        distance_m: s.distance_m,
                    },
                    s.distance_m,
                ));
            }
            let own_m = own.map_or(f64::INFINITY, |s| s.distance_m);
            let own_exact = self.self_anchor.as_ref().is_some_and(|a| a.is_at(q));
            // The fast minimum; the names only for a failure.
            let c = self
                .robot
                .collision
                .min_clearance(&self.robot, q, &self.scene, *tq);
            if k > 0 {
                least = least.min(c);
                if c < keep {
                    let (_, link, nearest) = self.nearest(q, *tq);
                    return Err(Hazard::obstacle(
                        What::Near {
                            link,
                            clearance_m: c,
                            nearest,
                            t_s: *tq,
                            keep_m: keep,
                        },
                        c,
                    ));
                }
            }
            if let Some((cp, own_p)) = prev {
                let (q_prev, t_prev) = poses[k - 1];
                let travel: f64 = if k == 1 {
                    (0..self.robot.dof())
                        .map(|j| seg_travel[j] * self.robot.sweep_radius_m[j])
                        .sum()
                } else {
                    self.robot.travel_bound_m(q, &q_prev)
                };
                let bound = travel + obstacle_speed * (tq - t_prev);
                if cp + c <= bound {
                    let (_, link, nearest) = self.nearest(q, *tq);
                    return Err(Hazard::obstacle(
                        What::Uncertified {
                            link,
                            nearest,
                            from_s: t_prev,
                            to_s: *tq,
                        },
                        (cp + c - bound) / 2.0,
                    ));
                }
                // Two links of one chain close in on each other only by the joints between
                // them: by no more than the arm's travel bound.
                if !self.self_clear_between_bounds(&q_prev, own_p, q, (own_m, own_exact)) {
                    return Err(Hazard::own(
                        What::SelfUncertified {
                            from_s: t_prev,
                            to_s: *tq,
                        },
                        (own_p.0 + own_m - travel) / 2.0,
                    ));
                }
            }
            prev = Some((c, (own_m, own_exact)));
        }
        Ok(least)
    }

    /// The whole-arm clearance at `q` at `t`, the nearest link and what it is near.
    pub(super) fn nearest(
        &mut self,
        q: &Joints,
        t: f64,
    ) -> (f64, usize, crate::robot::collision::Nearest) {
        let mut per_link = std::mem::take(&mut self.per_link);
        let c = self
            .robot
            .collision
            .clearances(&self.robot, q, &self.scene, t, &mut per_link);
        self.per_link = per_link;
        (c.distance_m, c.link, c.nearest)
    }
}
