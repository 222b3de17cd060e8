//! Evasion, when not even stopping is safe (module docs, 4): the TCP reflex, the joint
//! reflex and the window's roomiest candidates, and the choice among them.

use super::*;

/// The evasion to make (module docs, 4), of `evasions`: of those whose checked clearance
/// keeps `keep` (m, ≥ 0, and contact-free) and the margin from the static obstacles and the
/// floor ([`Scored::keeps_fixed`]), the gentlest — the least bound on the speed of any
/// point of the arm at the period's end, by the joints' sweep radii `sweep_m`; the clearer of
/// equals — else the one whose escape stays clearest over the escape horizon
/// ([`Evasion::escape_m`], [`ESCAPE_HORIZON_S`]), if clearer than the protective stop's
/// `stop_m` and its own stop not into what is certain (a finite `clearance_m`). An evasion is
/// as fast as it must be, not as fast as the arm can go; when none is safe, the one that
/// gets furthest out of the way.
///
/// Ours: an evasion is made one period at a time, each followed, when checked, by the
/// protective stop. Compared that way — one period's motion and a stop — every evasion moves
/// the arm a millimetre or two and the clearest was often the one that had folded the arm
/// into itself or against a static obstacle; compared by the escape each one begins, kept
/// up for [`ESCAPE_HORIZON_S`], the choice is the way out. None whose protective stop would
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
        .filter(|&i| {
            let e = &evasions[i];
            e.keeps_fixed && e.clearance_m > 0.0 && e.clearance_m >= keep
        })
        .min_by(|&a, &b| {
            let (ea, eb) = (&evasions[a], &evasions[b]);
            speed(ea)
                .total_cmp(&speed(eb))
                .then(eb.clearance_m.total_cmp(&ea.clearance_m))
        });
    passing.or_else(|| {
        (0..evasions.len())
            .filter(|&i| startable(&evasions[i]))
            .filter(|&i| {
                let e = &evasions[i];
                e.clearance_m > f64::NEG_INFINITY && e.escape_m > stop_m
            })
            .max_by(|&a, &b| {
                let (ea, eb) = (&evasions[a], &evasions[b]);
                ea.escape_m
                    .total_cmp(&eb.escape_m)
                    .then(ea.clearance_m.total_cmp(&eb.clearance_m))
            })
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
            let Scored {
                clearance_m,
                keeps_fixed,
            } = self.score(&seg, t);
            evasions.push(Evasion {
                clearance_m,
                keeps_fixed,
                escape_m: f64::NEG_INFINITY,
                seg,
                next,
            });
        }
        self.command_scratch = candidates;
        // The escape each one begins, then the searched ones (bounded by the best so far).
        let mut best = stop_c;
        let start = self.escape_start(t);
        for e in evasions.iter_mut() {
            e.escape_m = self.escape_score(&e.seg, t, start, f64::NEG_INFINITY);
            if e.clearance_m > f64::NEG_INFINITY {
                best = best.max(e.escape_m);
            }
        }
        // The search only when none of those gets out of the way with the margin to spare.
        if best < self.arm.safety_margin_m {
            self.searched_escapes(t, start, best, &mut evasions);
        }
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
                ..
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
            let Scored {
                clearance_m,
                keeps_fixed,
            } = self.score(&seg, t);
            let limit = self.problem.params.dwa.pitch_limit_rad;
            let next = self.state.moving_along(p_next, &v_next, limit);
            out.push(Evasion {
                clearance_m,
                keeps_fixed,
                escape_m: f64::NEG_INFINITY,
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
                let seg = Segment::reaching(&self.q, &self.v, v1, period);
                let (end, _) =
                    segment::stop_position(&seg.q1, &seg.v1, &accel, period, f64::INFINITY);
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
                let Scored {
                    clearance_m,
                    keeps_fixed,
                } = self.score(&seg, t);
                let next = self.tcp_state(&seg.q1, &seg.v1);
                out.push(Evasion {
                    clearance_m,
                    keeps_fixed,
                    escape_m: f64::NEG_INFINITY,
                    seg,
                    next,
                });
                break;
            }
        }
    }

    /// The escape search (module docs, 4): the first [`ESCAPE_JOINTS`] joints accelerated
    /// at their limits in every combination of directions (each joint forwards, backwards or
    /// braking; the others brake), each scored by the escape it begins
    /// ([`Session::escape_score`]) — bounded by `best`, the clearest escape so far, so that
    /// one that cannot beat it is given up at its first pose that shows it; one that beats
    /// it is scored as an evasion too ([`Session::score`]) and added to `out`. Those whose
    /// period leaves the joints' limits are not made.
    pub(super) fn searched_escapes(
        &mut self,
        t: f64,
        start: EscapeStart,
        mut best: f64,
        out: &mut Vec<Evasion>,
    ) {
        let dof = self.robot.dof();
        let n = ESCAPE_JOINTS.min(dof);
        let period = self.options.period_s;
        let accel = self.limits.acceleration_rad_s2;
        let speed = self.limits.velocity_rad_s;
        let (lower, upper) = (self.lower, self.upper);
        let combinations = 3usize.pow(n as u32);
        // Directions in a fixed order (deterministic): digit k of `c` in base 3 is joint k's
        // 0 (brake), 1 (forwards) or 2 (backwards).
        for c in 1..combinations {
            let mut digits = c;
            let v1 = Joints::from_fn(dof, |j| {
                let reach = accel[j] * period;
                let brake = self.v[j] - self.v[j].clamp(-reach, reach);
                if j >= n {
                    return brake;
                }
                let d = digits % 3;
                digits /= 3;
                match d {
                    1 => (self.v[j] + reach).min(speed[j]),
                    2 => (self.v[j] - reach).max(-speed[j]),
                    _ => brake,
                }
            });
            let seg = Segment::reaching(&self.q, &self.v, v1, period);
            let (rv, ra) = seg.limit_ratios(&speed, &accel);
            if rv > 1.0 + 1e-9
                || ra > 1.0 + 1e-9
                || seg.position_excess(&lower, &upper).0 > 0.0
                || seg.stop_excess(&lower, &upper, &accel).0 > safety::STOP_LIMIT_TOLERANCE_RAD
            {
                continue;
            }
            let escape_m = self.escape_score(&seg, t, start, best);
            if escape_m <= best {
                continue;
            }
            let Scored {
                clearance_m,
                keeps_fixed,
            } = self.score(&seg, t);
            if clearance_m == f64::NEG_INFINITY {
                continue;
            }
            best = escape_m;
            let next = self.tcp_state(&seg.q1, &seg.v1);
            out.push(Evasion {
                clearance_m,
                keeps_fixed,
                escape_m,
                seg,
                next,
            });
        }
    }

    /// The least clearance of the escape `seg` begins (m): its acceleration kept up, each
    /// joint's speed held at its limit once reached, for [`ESCAPE_HORIZON_S`] (less where a
    /// joint's protective stop would leave its position range), then the protective stop as
    /// [`segment::braking`] makes it — scored every [`ESCAPE_STRIDE`] periods and along the
    /// stop against the obstacles where they are predicted to be then (the tracks grown only
    /// until the next look, not by a stop after it: the escape is scored again then), the arm itself less
    /// its margin, and at rest against the dwell, as [`Session::score`] does. A pose within
    /// [`FIXED_FLOOR_M`] of a static obstacle or the floor (or nearer than now where the arm
    /// is nearer), or within the self margin, makes it −∞. Given up, with the least so far,
    /// once that is no more than `bound`.
    pub(super) fn escape_score(
        &mut self,
        seg: &Segment,
        t: f64,
        start: EscapeStart,
        bound: f64,
    ) -> f64 {
        let period = seg.period_s;
        if period.is_nan() || period <= 0.0 {
            return f64::NEG_INFINITY;
        }
        let dof = self.robot.dof();
        let accel = self.limits.acceleration_rad_s2;
        let speed = self.limits.velocity_rad_s;
        let (lower, upper) = (self.lower, self.upper);
        let a = Joints::from_fn(dof, |j| (seg.v1[j] - seg.v0[j]) / period);
        let floor_fixed = start.floor_fixed_m;
        let margin = self.self_margin_m();
        // The arm's distance from itself at the last scored pose, and that pose: a pose the
        // travel from there could bring within the margin ends the escape (−∞) before it is
        // queried — so no pose queried is one where the arm may be into itself.
        let mut own_at = (seg.q0, start.own_m);
        let mut least = f64::INFINITY;
        let periods = (ESCAPE_HORIZON_S / period).ceil().max(1.0) as usize;
        let (mut q, mut v) = (seg.q1, seg.v1);
        let mut tq = t + period;
        let mut k = 1;
        loop {
            if k % ESCAPE_STRIDE == 1 || k == periods {
                least = self.escape_pose(&q, tq, floor_fixed, margin, least, &mut own_at);
                if least <= bound {
                    return least;
                }
            }
            if k >= periods {
                break;
            }
            let v_next =
                Joints::from_fn(dof, |j| (v[j] + a[j] * period).clamp(-speed[j], speed[j]));
            let next = Segment::reaching(&q, &v, v_next, period);
            if next.stop_excess(&lower, &upper, &accel).0 > safety::STOP_LIMIT_TOLERANCE_RAD {
                break;
            }
            (q, v) = (next.q1, next.v1);
            tq += period;
            k += 1;
        }
        let (end, duration) = segment::stop_position(&q, &v, &accel, period, f64::INFINITY);
        if duration > 0.0 {
            for s in 1..=3 {
                let tau = duration * f64::from(s) / 3.0;
                let (qs, _) = segment::stop_position(&q, &v, &accel, period, tau);
                least = self.escape_pose(&qs, tq + tau, floor_fixed, margin, least, &mut own_at);
                if least <= bound {
                    return least;
                }
            }
        }
        least.min(
            self.robot
                .collision
                .min_clearance(&self.robot, &end, &self.dwell, t),
        )
    }

    /// What every escape of this step starts from (the arm now, `self.q`), worked out once:
    /// the nearest it may come to a static obstacle or the floor, and its distance from
    /// itself.
    pub(super) fn escape_start(&self, t: f64) -> EscapeStart {
        let fixed_now = self
            .robot
            .collision
            .min_clearance(&self.robot, &self.q, &self.fixed, t);
        EscapeStart {
            floor_fixed_m: FIXED_FLOOR_M.min(self.arm.safety_margin_m.min(fixed_now).max(0.0)),
            own_m: self
                .robot
                .collision
                .self_clearance(&self.robot, &self.q)
                .map_or(f64::INFINITY, |s| s.distance_m),
        }
    }

    /// [`Session::escape_score`]'s pose `q` at `tq`: `least` lowered by its clearance from
    /// the scene and from the arm itself less `margin`, or −∞ within `floor_fixed` of what
    /// is static or within the self margin. `own_at` is the last scored pose and its exact
    /// distance from the arm itself (updated here): the distance at `q` is queried only
    /// where the travel from there cannot have brought the arm into itself
    /// ([`Session::escape_self`]).
    fn escape_pose(
        &mut self,
        q: &Joints,
        tq: f64,
        floor_fixed: f64,
        margin: f64,
        least: f64,
        own_at: &mut (Joints, f64),
    ) -> f64 {
        let c = self
            .robot
            .collision
            .min_clearance(&self.robot, q, &self.escape_scene, tq);
        if c < floor_fixed {
            let fixed = self
                .robot
                .collision
                .min_clearance(&self.robot, q, &self.fixed, tq);
            if fixed <= 0.0 || fixed < floor_fixed - 1e-9 {
                return f64::NEG_INFINITY;
            }
        }
        let (from, own_from) = *own_at;
        let Some(own) = self.escape_self(&from, own_from, q, margin, ESCAPE_SELF_SPLITS) else {
            return f64::NEG_INFINITY;
        };
        *own_at = (*q, own);
        least.min(c).min(own - margin)
    }

    /// The arm's exact distance from itself at `b`, reached from `a` (distance `own_a`), if
    /// it keeps more than `margin` there and at the poses between that it takes to tell:
    /// `b` is queried once the travel bound from `a` leaves a positive distance — so no pose
    /// queried has the arm into itself, where the distance would be a penetration depth by
    /// EPA, which allocates — else the way is halved, up to `splits` times (then `None`).
    fn escape_self(
        &self,
        a: &Joints,
        own_a: f64,
        b: &Joints,
        margin: f64,
        splits: u32,
    ) -> Option<f64> {
        if own_a - self.robot.travel_bound_m(a, b) > 0.0 {
            let own = self
                .robot
                .collision
                .self_clearance(&self.robot, b)
                .map_or(f64::INFINITY, |s| s.distance_m);
            return (own > margin).then_some(own);
        }
        if splits == 0 {
            return None;
        }
        let mid = Joints::from_fn(a.len(), |j| 0.5 * (a[j] + b[j]));
        let own_mid = self.escape_self(a, own_a, &mid, margin, splits - 1)?;
        self.escape_self(&mid, own_mid, b, margin, splits - 1)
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
