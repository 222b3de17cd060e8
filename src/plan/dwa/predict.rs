//! Prediction (module docs): each candidate held for the horizon and checked against the
//! obstacles where they will be (culled once per step), the clearance along its path
//! (`dist`, design §3), and the first contact of a command for the brake-or-evade fallback.

use super::*;

/// `(sin, cos)` of the start headings and of the per-step increments of one candidate.
#[derive(Debug, Clone, Copy)]
pub(super) struct Rotations {
    pub(super) yaw: (f64, f64),
    pub(super) pitch: (f64, f64),
    pub(super) dyaw: (f64, f64),
    pub(super) dpitch: (f64, f64),
}

/// A heading advanced by rotation recurrences: `(sin, cos)` of yaw and pitch, the pitch
/// itself, and the per-step increments. At the pitch limit the pitch stops (as in
/// [`AgentState::advance`]). Four multiplications per angle and step, no trigonometry.
#[derive(Debug, Clone, Copy)]
pub(super) struct Heading {
    yaw: (f64, f64),
    pitch: (f64, f64),
    pitch_rad: f64,
    dyaw: (f64, f64),
    dpitch: (f64, f64),
    dpitch_rad: f64,
    pitching: bool,
}

impl Heading {
    fn new(r: Rotations, pitch_rad: f64, dpitch_rad: f64) -> Self {
        Self {
            yaw: r.yaw,
            pitch: r.pitch,
            pitch_rad,
            dyaw: r.dyaw,
            dpitch: r.dpitch,
            dpitch_rad,
            pitching: dpitch_rad != 0.0,
        }
    }

    fn advance(&mut self, pitch_limit: f64) {
        let rotate = |(s, c): (f64, f64), (ds, dc): (f64, f64)| (s * dc + c * ds, c * dc - s * ds);
        self.yaw = rotate(self.yaw, self.dyaw);
        if self.pitching {
            let next = self.pitch_rad + self.dpitch_rad;
            if next.abs() >= pitch_limit {
                self.pitch_rad = next.clamp(-pitch_limit, pitch_limit);
                self.pitch = self.pitch_rad.sin_cos();
                self.pitching = false;
            } else {
                self.pitch_rad = next;
                self.pitch = rotate(self.pitch, self.dpitch);
            }
        }
    }

    /// The unit direction of travel.
    fn direction(&self) -> Vector3<f64> {
        let ((sy, cy), (sp, cp)) = (self.yaw, self.pitch);
        Vector3::new(cp * cy, cp * sy, sp)
    }
}

impl Dwa {
    /// The clearance along the path of `command` from `state` (design §3, Fox et al. 1997): the
    /// curve traced by arc length every `ds` up to `dist_length` (no farther than the final
    /// goal), yaw and pitch advancing by `(r / v̂) ds` and `(q / v̂) ds` with
    /// `v̂ = max(v, v_resolution)` (the curvature of the command), the pitch limit applied, obstacles where they are now; a
    /// point outside the workspace counts as clearance 0. Capped at the dist cap (nothing
    /// beyond it changes the score). Allocation-free; at most [`MAX_PATH_POINTS`] points.
    pub(super) fn path_dist(&self, state: &AgentState, command: Command, pitch_limit: f64) -> f64 {
        let ds = self.ds_m;
        let points = ((self.path_length_m / ds).ceil() as usize).clamp(1, MAX_PATH_POINTS);
        let v_hat = command.v_m_s.max(self.agent.v_resolution_m_s);
        let (dyaw, dpitch) = (command.r_rad_s / v_hat * ds, command.q_rad_s / v_hat * ds);
        // Headings advance by rotation recurrences (as in `predict_with`): no trigonometry
        // per point.
        let mut heading = Heading::new(
            Rotations {
                yaw: state.yaw_rad.sin_cos(),
                pitch: state.pitch_rad.sin_cos(),
                dyaw: dyaw.sin_cos(),
                dpitch: dpitch.sin_cos(),
            },
            state.pitch_rad,
            dpitch,
        );
        let mut p = state.position;
        let mut best = self.dist_cap_m;
        for _ in 0..points {
            heading.advance(pitch_limit);
            p += heading.direction() * ds;
            if !self.scene.workspace.contains(&p) {
                return 0.0;
            }
            for (((c, r), axis), inv) in self
                .path_centres
                .iter()
                .zip(&self.path_radii)
                .zip(&self.path_axes)
                .zip(&self.path_axis_inv)
            {
                // Squared against the best so far (`best + r ≥ 0`: no distance is below
                // `−r`); a square root only for a nearer one.
                let w = p - c;
                let d_sq = if *inv == 0.0 {
                    w.norm_squared()
                } else {
                    let s = (w.dot(axis) * inv).clamp(0.0, 1.0);
                    (w - axis * s).norm_squared()
                };
                let reach = best + r;
                if d_sq < reach * reach {
                    best = d_sq.sqrt() - r;
                }
            }
            for (c, j) in &self.path_solids {
                let o = &self.scene.obstacles[*j];
                if let Core::Solid(solid) = &o.core {
                    let d = solid.distance_to_point_below(c, &p, best + o.radius_m);
                    best = best.min(d - o.radius_m);
                }
            }
            if best <= 0.0 {
                return best.max(0.0);
            }
        }
        best
    }

    /// Finds the obstacles in reach and tabulates their centres at every predicted time.
    pub(super) fn prepare_obstacles(&mut self, state: &AgentState, t_s: f64) {
        let agent = &self.agent;
        let horizon_s = self.horizon as f64 * agent.dt_s;
        let reach = agent.v_max_m_s * horizon_s;
        let matters = self.dist_cap_m.max(braking_distance(
            agent.v_max_m_s,
            agent.accel_m_s2,
            agent.dt_s,
        ));
        self.active.clear();
        self.radii.clear();
        self.gaps.clear();
        self.moves.clear();
        self.centres.clear();
        for (j, o) in self.scene.obstacles.iter().enumerate() {
            let moves = match self.params.obstacle_prediction {
                ObstaclePrediction::Predicted => o.motion.max_speed_m_s() * horizon_s,
                ObstaclePrediction::None => 0.0,
            };
            // A lower bound: the distance to the obstacle's bounding sphere.
            let gap = bound_gap(o, t_s, &state.position);
            let on_path = gap - self.dist_length_m <= self.dist_cap_m;
            if gap - reach - moves <= matters || on_path {
                self.active.push(j);
                self.radii.push(o.radius_m);
                self.gaps.push(gap);
                self.moves.push(moves);
            }
        }
        // The `dist` path sees the obstacles where they are now (design §3).
        self.path_centres.clear();
        self.path_radii.clear();
        self.path_axes.clear();
        self.path_axis_inv.clear();
        self.path_solids.clear();
        if self.params.dist_mode == DistMode::Path {
            for &j in &self.active {
                let o = &self.scene.obstacles[j];
                let gap = bound_gap(o, t_s, &state.position);
                if gap - self.dist_length_m <= self.dist_cap_m {
                    if let Core::Solid(_) = o.core {
                        self.path_solids.push((o.center_at(t_s), j));
                        continue;
                    }
                    let axis = o.axis_m();
                    self.path_centres.push(o.center_at(t_s));
                    self.path_radii.push(o.radius_m);
                    self.path_axes.push(axis);
                    self.path_axis_inv.push(inverse_square(&axis));
                }
            }
        }
        for k in 0..=self.horizon {
            let t = match self.params.obstacle_prediction {
                ObstaclePrediction::Predicted => t_s + k as f64 * agent.dt_s,
                ObstaclePrediction::None => t_s,
            };
            for &j in &self.active {
                let centre = match &self.scene.obstacles[j].motion {
                    Motion::Static { center } => *center,
                    moving => moving.center_at(t),
                };
                self.centres.push(centre);
            }
        }
    }

    /// Simulates one candidate over the horizon.
    pub(super) fn predict(
        &self,
        state: &AgentState,
        command: Command,
        rotations: Rotations,
        braking: f64,
        pitch_limit: f64,
    ) -> Candidate {
        let dt = self.agent.dt_s;
        let step = command.v_m_s * dt;
        let dpitch = command.q_rad_s * dt;
        let mut heading = Heading::new(rotations, state.pitch_rad, dpitch);
        let mut p = state.position;
        let mut clearance = f64::INFINITY;
        let mut admissible = true;
        // Clearances above this change neither the score (capped) nor admissibility: only
        // nearer spheres are measured exactly.
        let relevant = self.dist_cap_m.max(braking);
        // Ours: between two predicted points `dt` apart the agent and an obstacle close in by
        // at most `D = (v + v_obstacle) dt`, so the clearance there is at least
        // `(c_a + c_b − D) / 2`; points that keep more than `D / 2` make the continuous motion
        // contact-free (checking the points alone let a fast sphere pass between them).
        let gap_m = 0.5 * (command.v_m_s + self.near_speed_m_s) * dt;
        let mut arrives = false;
        let mut thresholds = std::mem::take(&mut *self.thresholds.borrow_mut());
        thresholds.clear();
        let m = self.near_radii.len();
        thresholds.extend(
            self.near_radii
                .iter()
                .map(|r| (relevant + r) * (relevant + r)),
        );
        for k in 1..=self.horizon {
            heading.advance(pitch_limit);
            p += heading.direction() * step;
            if !self.scene.workspace.contains(&p) {
                admissible = false;
                break;
            }
            if let Some((goal, tol_sq)) = &self.arrival {
                arrives |= (p - goal).norm_squared() <= *tol_sq;
            }
            let row = &self.near_centres[k * m..(k + 1) * m];
            for (i, c) in row.iter().enumerate() {
                if i >= self.near_round {
                    // A solid (after the spheres and capsules): its exact signed distance.
                    let o = &self.scene.obstacles[self.active[self.nearby[i]]];
                    if let Core::Solid(solid) = &o.core {
                        // Exact only where it may be nearer than what is known.
                        let limit = clearance.min(relevant);
                        let d =
                            solid.distance_to_point_below(c, &p, limit + o.radius_m) - o.radius_m;
                        if d < limit {
                            clearance = d;
                            for (t, r) in thresholds.iter_mut().zip(&self.near_radii) {
                                let reach = (clearance + r).max(0.0);
                                *t = reach * reach;
                            }
                        }
                    }
                    continue;
                }
                // Squared compare against the threshold; a square root only when this sphere
                // is nearer than everything seen so far (rare). Capsules (after the spheres)
                // measure to their axis. The least clearance does not depend on the order.
                let w = p - c;
                let d_sq = if i < self.near_spheres {
                    w.norm_squared()
                } else {
                    let axis = &self.near_axes[i];
                    let s = (w.dot(axis) * self.near_axis_inv[i]).clamp(0.0, 1.0);
                    (w - axis * s).norm_squared()
                };
                if d_sq < thresholds[i] {
                    clearance = d_sq.sqrt() - self.near_radii[i];
                    for (t, r) in thresholds.iter_mut().zip(&self.near_radii) {
                        let reach = (clearance + r).max(0.0);
                        *t = reach * reach;
                    }
                }
            }
            // Clearance only falls along the trajectory: once it is within the braking
            // distance (or within the sample-to-sample bound) the candidate is out.
            if clearance <= gap_m || braking >= clearance {
                admissible = false;
                break;
            }
        }
        *self.thresholds.borrow_mut() = thresholds;
        Candidate {
            command,
            clearance_m: clearance,
            dist_m: clearance,
            admissible,
            arrives,
            end: p,
            end_yaw_sin_cos: heading.yaw,
            end_pitch_rad: heading.pitch_rad,
            end_pitch_sin_cos: heading.pitch,
        }
    }

    /// The first predicted step (1..=horizon; `horizon + 1` for none) at which `command` —
    /// held, or with `braking` re-applied as [`Dwa::brake`] every step — touches an obstacle
    /// or leaves the workspace, and the smallest clearance before it.
    pub(super) fn contact(
        &self,
        state: &AgentState,
        command: Command,
        braking: bool,
    ) -> (usize, f64) {
        let n = self.active.len();
        let pitch_limit = self.params.pitch_limit_rad;
        let (mut s, mut cmd) = (*state, command);
        let mut clearance = f64::INFINITY;
        for k in 1..=self.horizon {
            s = s.advance(cmd, self.agent.dt_s, pitch_limit);
            if braking {
                cmd = self.brake(&s);
            }
            if !self.scene.workspace.contains(&s.position) {
                return (k, clearance);
            }
            let row = &self.centres[k * n..(k + 1) * n];
            for (a, c) in row.iter().enumerate() {
                let o = &self.scene.obstacles[self.active[a]];
                if let Core::Solid(solid) = &o.core {
                    let d = solid.distance_to_point_below(c, &s.position, clearance + o.radius_m);
                    clearance = clearance.min(d - o.radius_m);
                    continue;
                }
                let axis = o.axis_m();
                let w = s.position - c;
                let l2 = axis.norm_squared();
                let t = if l2 > 0.0 {
                    (w.dot(&axis) / l2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                clearance = clearance.min((w - axis * t).norm() - self.radii[a]);
            }
            if clearance <= 0.0 {
                return (k, clearance);
            }
        }
        (self.horizon + 1, clearance)
    }
}

/// The distance from `p` to the sphere that holds obstacle `o` at time `t_s` (a lower bound of
/// its clearance).
fn bound_gap(o: &crate::geometry::Obstacle, t_s: f64, p: &Point3<f64>) -> f64 {
    let (centre, radius) = o.bounding_sphere_at(t_s);
    (centre - p).norm() - radius
}

/// `1 / |axis|²`, or 0 where that is not finite (a sphere's zero axis, or one too short to
/// matter): the projection on the axis is then 0.
pub(super) fn inverse_square(axis: &Vector3<f64>) -> f64 {
    let inv = 1.0 / axis.norm_squared();
    if inv.is_finite() { inv } else { 0.0 }
}
