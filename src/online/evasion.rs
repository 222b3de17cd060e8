//! Evasion, when not even stopping is safe (module docs, 4): the TCP reflex, the joint
//! reflex and the window's roomiest candidates, and the choice among them.

use super::*;

/// The evasion to make (module docs, 4), of `evasions`: of those whose checked clearance
/// keeps `keep` (m, ≥ 0, and contact-free), the gentlest — the least bound on the speed of any
/// point of the arm at the period's end, by the joints' sweep radii `sweep_m`; the clearer of
/// equals — else the clearest, if clearer than the protective stop's `stop_m`. An evasion is
/// as fast as it must be, not as fast as the arm can go. None whose protective stop would
/// leave a joint's position range (`range`: lower and upper limits and the accelerations the
/// stop brakes at, [`Segment::stop_excess`]) is made: the rule of every step
/// (`Session::check_stop`).
pub(super) fn choose_evasion(
    evasions: &[Evasion],
    keep: f64,
    stop_m: f64,
    sweep_m: &Joints,
    range: (&Joints, &Joints, &Joints),
) -> Option<usize> {
    let (lower, upper, accel) = range;
    let startable =
        |e: &Evasion| e.seg.stop_excess(lower, upper, accel).0 <= safety::STOP_LIMIT_TOLERANCE_RAD;
    let speed = |e: &Evasion| -> f64 {
        e.seg
            .v1
            .iter()
            .zip(sweep_m.iter())
            .map(|(v, r)| v.abs() * r)
            .sum()
    };
    let passing = (0..evasions.len())
        .filter(|&i| startable(&evasions[i]))
        .filter(|&i| evasions[i].clearance_m > 0.0 && evasions[i].clearance_m >= keep)
        .min_by(|&a, &b| {
            let (ea, eb) = (&evasions[a], &evasions[b]);
            speed(ea)
                .total_cmp(&speed(eb))
                .then(eb.clearance_m.total_cmp(&ea.clearance_m))
        });
    passing.or_else(|| {
        (0..evasions.len())
            .filter(|&i| startable(&evasions[i]))
            .filter(|&i| evasions[i].clearance_m > stop_m)
            .max_by(|&a, &b| evasions[a].clearance_m.total_cmp(&evasions[b].clearance_m))
    })
}

impl Session {
    /// Not even the protective stop `stop` (its least checked clearance `stop_c`) is safe:
    /// evade — the reflexes away from where the obstacles are predicted to be (of the TCP,
    /// of the joints), or, with `weights` (the window ran this step), one of the window's
    /// candidates with the most room (its `dist` term); the gentlest that passes the check,
    /// else the clearest, if clearer than the stop; else the stop.
    pub(super) fn evade(
        &mut self,
        t: f64,
        keep: f64,
        stop: Segment,
        stop_c: f64,
        weights: Option<Weights>,
    ) -> StepOutput {
        // The session's scratch, taken for the step and put back (allocation-free once grown).
        let mut evasions = std::mem::take(&mut self.evasion_scratch);
        evasions.clear();
        self.reflex(t, &mut evasions);
        self.joint_reflex(t, &mut evasions);
        let mut candidates = std::mem::take(&mut self.command_scratch);
        candidates.clear();
        if weights.is_some() {
            self.evasive_candidates(&mut candidates);
        }
        for &c in &candidates {
            let (next, velocity) = self.advance(c);
            let Ok(seg) = self.follow(&next.position, &velocity) else {
                continue;
            };
            let clearance_m = self.score(&seg, t);
            evasions.push(Evasion {
                clearance_m,
                seg,
                next,
            });
        }
        self.command_scratch = candidates;
        let range = (&self.lower, &self.upper, &self.limits.acceleration_rad_s2);
        let chosen = choose_evasion(
            &evasions,
            keep.max(0.0),
            stop_c,
            &self.robot.sweep_radius_m,
            range,
        );
        let chosen = chosen.map(|i| evasions.swap_remove(i));
        self.evasion_scratch = evasions;
        match chosen {
            Some(Evasion {
                clearance_m,
                seg,
                next,
            }) => {
                self.state = next;
                let mut was = std::mem::take(&mut self.reason_scratch);
                was.clear();
                was.push_str(self.reason.as_deref().unwrap_or("no safe command"));
                let code = self.reason.code().unwrap_or(ReasonCode::NoCommand);
                let text = self.reason.write(code);
                text.push_str("evading: ");
                text.push_str(&was);
                self.reason_scratch = was;
                self.execute(seg, t, clearance_m, weights)
            }
            None => {
                let out = self.execute(stop, t, stop_c, weights);
                self.follow_joints();
                out
            }
        }
    }

    /// The evasion reflex: the TCP accelerated (at the arm's TCP acceleration, or half or a
    /// quarter of it) along the gradient of the arm's clearance from everywhere the obstacles
    /// are predicted to be over the dwell ([`Session::dwell_s`]) — finite differences of the
    /// exact clearance along the Jacobian inverse's columns. Those that the joints can
    /// follow, with their least checked clearance, into `out`.
    pub(super) fn reflex(&mut self, t: f64, out: &mut Vec<Evasion>) {
        const STEP_M: f64 = 0.005;
        let (_, jac) = self.robot.jacobian(&self.q);
        let Some(rates) = JointRates::new(&jac, self.robot.dof()) else {
            return;
        };
        // The clearance from where the obstacles may be, and from the arm itself.
        let objective = |q: &Joints| {
            let own = self
                .robot
                .collision
                .self_clearance(&self.robot, q)
                .map_or(f64::INFINITY, |s| s.distance_m);
            self.robot
                .collision
                .min_clearance(&self.robot, q, &self.dwell, t)
                .min(own)
        };
        let c0 = objective(&self.q);
        let mut gradient = Vector3::zeros();
        for k in 0..3 {
            let mut e = Vector6::zeros();
            e[k] = STEP_M;
            let dq = rates.solve(&e);
            let q = self.q.zip_map(&dq, |q, d| q + d);
            gradient[k] = (objective(&q) - c0) / STEP_M;
        }
        let Some(direction) = gradient.try_normalize(1e-9) else {
            return;
        };
        let period = self.options.period_s;
        let v_now = self.state.velocity();
        let tcp = self.robot.tcp_limits;
        let speed_max = tcp.speed_m_s * self.arm.velocity_scaling;
        let accel_max = tcp.accel_m_s2 * self.arm.acceleration_scaling;
        for share in EVASION_SHARES {
            let mut v_next = v_now + direction * (accel_max * share * period);
            if v_next.norm() > speed_max {
                v_next *= speed_max / v_next.norm();
            }
            let p_next = self.state.position + (v_now + v_next) * (period / 2.0);
            let Ok(seg) = self.follow(&p_next, &v_next) else {
                continue;
            };
            let clearance_m = self.score(&seg, t);
            let limit = self.problem.params.dwa.pitch_limit_rad;
            let next = self.state.moving_along(p_next, &v_next, limit);
            out.push(Evasion {
                clearance_m,
                seg,
                next,
            });
        }
    }

    /// The evasion reflex in joint space, for what the TCP cannot move away (a link far from
    /// the tool, an arm at the reach's edge): the joints accelerated (at their limits, or half
    /// or a quarter of them) along the gradient of a penalty on every link within
    /// [`EVASION_REACH_M`] of where the obstacles are predicted to be over the dwell, or of
    /// the arm itself — `Σ (EVASION_REACH_M − c)²`, so that a link is pushed from all that is
    /// near it at once, the nearest most — by finite differences of the exact clearances. The
    /// tool's orientation is free; the TCP plan turns it back afterwards
    /// ([`Session::follow`]). Those within the joint limits, with their least checked
    /// clearance, into `out`.
    pub(super) fn joint_reflex(&mut self, t: f64, out: &mut Vec<Evasion>) {
        const STEP_RAD: f64 = 0.002;
        let dof = self.robot.dof();
        let mut per_link = std::mem::take(&mut self.per_link);
        let p0 = self.crowding(&self.q, &self.dwell, t, &mut per_link);
        let mut gradient = self.robot.zeros();
        for j in 0..dof {
            let mut q = self.q;
            q[j] += STEP_RAD;
            // Downhill: away from what is near.
            gradient[j] = -(self.crowding(&q, &self.dwell, t, &mut per_link) - p0) / STEP_RAD;
        }
        self.per_link = per_link;
        if p0 == 0.0 {
            return;
        }
        let period = self.options.period_s;
        let accel = self.limits.acceleration_rad_s2;
        let speed = self.limits.velocity_rad_s;
        let (lower, upper) = (self.lower, self.upper);
        for share in EVASION_SHARES {
            let mut direction = gradient;
            // Up to one pass per joint: a joint that would pass a position limit (by the
            // period or the stop after it) keeps out of the evasion.
            for _ in 0..dof {
                let scale = (0..dof)
                    .filter(|&j| direction[j] != 0.0)
                    .map(|j| accel[j] / direction[j].abs())
                    .fold(f64::INFINITY, f64::min);
                if !scale.is_finite() {
                    break;
                }
                // A joint kept out of the evasion brakes (rather than coasting on).
                let mut v1 = Joints::from_fn(dof, |j| {
                    if direction[j] == 0.0 {
                        let reach = accel[j] * period;
                        self.v[j] - self.v[j].clamp(-reach, reach)
                    } else {
                        self.v[j] + direction[j] * scale * share * period
                    }
                });
                // Within the joints' speed limits (a slower speed reached within the
                // acceleration limits).
                let over = (0..dof).map(|j| v1[j].abs() / speed[j]).fold(0.0, f64::max);
                if over > 1.0 {
                    v1 = Joints::from_fn(dof, |j| {
                        let reach = accel[j] * period;
                        (v1[j] / over).clamp(self.v[j] - reach, self.v[j] + reach)
                    });
                }
                let seg = Segment {
                    q0: self.q,
                    v0: self.v,
                    q1: Joints::from_fn(dof, |j| self.q[j] + (self.v[j] + v1[j]) * period / 2.0),
                    v1,
                    period_s: period,
                };
                let (end, _) = segment::stop_position(&seg.q1, &seg.v1, &accel, f64::INFINITY);
                let outside = (0..dof)
                    .find(|&j| direction[j] != 0.0 && (end[j] < lower[j] || end[j] > upper[j]));
                if let Some(j) = outside {
                    direction[j] = 0.0;
                    continue;
                }
                let (rv, ra) = seg.limit_ratios(&speed, &accel);
                if rv > 1.0 + 1e-9 || ra > 1.0 + 1e-9 || seg.position_excess(&lower, &upper).0 > 0.0
                {
                    break;
                }
                let clearance_m = self.score(&seg, t);
                let next = self.tcp_state(&seg.q1, &seg.v1);
                out.push(Evasion {
                    clearance_m,
                    seg,
                    next,
                });
                break;
            }
        }
    }

    /// Up to [`MAX_EVASIVE`] admissible candidates of the window's last step, most room
    /// (`dist` term) first.
    pub(super) fn evasive_candidates(&mut self, out: &mut Vec<Command>) {
        let (terms, scores) = self.dwa.terms();
        let order = &mut self.order_scratch;
        order.clear();
        order.extend((0..scores.len()).filter(|&i| scores[i] > f64::NEG_INFINITY));
        order.sort_by(|&a, &b| terms[b][2].total_cmp(&terms[a][2]).then(a.cmp(&b)));
        let candidates = self.dwa.candidates();
        out.extend(
            order
                .iter()
                .take(MAX_EVASIVE)
                .map(|&i| candidates[i].command),
        );
    }

    /// How crowded the arm at `q` is by `scene` at `t` and by itself: `Σ (EVASION_REACH_M −
    /// c)²` over every link's clearance `c` within [`EVASION_REACH_M`], and the arm's from
    /// itself (m²). `per_link` is scratch.
    pub(super) fn crowding(
        &self,
        q: &Joints,
        scene: &Scene,
        t: f64,
        per_link: &mut [crate::robot::collision::ArmClearance],
    ) -> f64 {
        self.robot
            .collision
            .clearances(&self.robot, q, scene, t, per_link);
        let own = self
            .robot
            .collision
            .self_clearance(&self.robot, q)
            .map_or(f64::INFINITY, |s| s.distance_m);
        per_link
            .iter()
            .map(|c| c.distance_m)
            .chain(std::iter::once(own))
            .map(|c| (EVASION_REACH_M - c).max(0.0).powi(2))
            .sum()
    }
}
