//! The 3D dynamic window of §3.1–3.2 (eqs. 7–16), as design §3 reads it.
//!
//! **State**: position, yaw φ, pitch θ, speed v, yaw rate r, pitch rate q; z is up and roll is
//! held at 0. One step of `dt` (eq. 7 with eq. 8 reduced to roll 0, eqs. 9–11):
//! `φ += r dt`, `θ += q dt`, `p += v dt (cos θ cos φ, cos θ sin φ, sin θ)`. Pitch is kept
//! within ±[`DwaParams::pitch_limit_rad`] (ours: the agent never loops over the vertical).
//!
//! **Window**: the velocity space `V_s` (eq. 12) ∩ the dynamic window `V_d` (eq. 13), sampled
//! inclusively on a grid from each lower bound at the configured resolutions (with Table 3:
//! 4 speeds × 3 yaw rates × 3 pitch rates = 36 candidates).
//!
//! **Prediction**: each candidate is held for `predict_time` and simulated at `dt`; every
//! predicted point is checked against the obstacles at the time it is reached (moving ones at
//! their predicted positions), or at their current positions with
//! [`ObstaclePrediction::None`] (the paper's reading).
//!
//! **Admissible** (`V_a`, eqs. 14–15): no predicted point inside an (agent-inflated) obstacle,
//! and the braking distance `L` of eq. 14 is less than the clearance along the trajectory.
//! Ours: no predicted point outside the workspace either (the paper's agent stays in its map).
//!
//! **Score** (eq. 16, maximised): `heading_yaw = π − |wrap(bearing_yaw − φ_end)|`,
//! `heading_pitch = π − |bearing_pitch − θ_end|` (bearings from the trajectory's end to the
//! target), `dist` = clearance along the trajectory capped at `dist_cap`, `speed = v`; each term
//! is divided by its sum over the admissible candidates before weighting.
//!
//! # Performance
//!
//! [`Dwa`] owns every buffer (candidates, the obstacle centres at each predicted time) and
//! reuses them: a control step allocates nothing. Obstacles that cannot come within reach of
//! any predicted point during the horizon — farther than the agent can travel plus the distance
//! the obstacle can travel plus the largest clearance that can still matter — are culled once
//! per step; the result is identical to checking them. The predicted headings advance by
//! rotation recurrences, so a candidate costs four trigonometric calls, not four per point.

use std::f64::consts::PI;

use nalgebra::{Point3, Vector3};

use super::fuzzy::Weights;
use super::problem::AgentParams;
use crate::geometry::{Core, Motion, Scene};

mod predict;
mod window;

use self::predict::Rotations;

pub use self::window::*;
pub use super::params::{
    Aim, DistMode, DwaParams, MAX_PATH_POINTS, MAX_STEPS, ObstaclePrediction, TRADITIONAL_WEIGHTS,
    YawHeading,
};

/// `|wrap(bearing_yaw − φ_end)|` from the candidate's end to `target`, as the angle between the
/// two horizontal directions (one `atan2` rather than three).
fn yaw_error(c: &Candidate, target: &Point3<f64>) -> f64 {
    let d = target - c.end;
    let (s, co) = (c.end_yaw_sin_cos.0, c.end_yaw_sin_cos.1);
    if d.x == 0.0 && d.y == 0.0 {
        // Straight above or below: bearing yaw 0, as `bearing` has it.
        return wrap(-c.end_yaw_rad()).abs();
    }
    (co * d.y - s * d.x).abs().atan2(co * d.x + s * d.y)
}

/// The yaw heading error of the score from the candidate's end to `target`, as `mode` reads it.
fn yaw_heading_error(c: &Candidate, target: &Point3<f64>, mode: YawHeading) -> f64 {
    match mode {
        YawHeading::Paper => yaw_error(c, target),
        YawHeading::CosPitch => {
            let d = target - c.end;
            let norm = d.norm();
            if norm == 0.0 {
                0.0
            } else {
                yaw_error(c, target) * d.x.hypot(d.y) / norm
            }
        }
        YawHeading::Spherical => {
            let d = target - c.end;
            let (sy, cy) = c.end_yaw_sin_cos;
            let (sp, cp) = c.end_pitch_sin_cos;
            let h = Vector3::new(cp * cy, cp * sy, sp);
            let psi = h.cross(&d).norm().atan2(h.dot(&d));
            (psi - pitch_error(c, target)).max(0.0)
        }
    }
}

/// `|bearing_pitch − θ_end|` from the candidate's end to `target`.
fn pitch_error(c: &Candidate, target: &Point3<f64>) -> f64 {
    let d = target - c.end;
    let h = (d.x * d.x + d.y * d.y).sqrt();
    let (s, co) = c.end_pitch_sin_cos;
    (d.z * co - h * s).atan2(h * co + d.z * s).abs()
}

/// One evaluated candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub command: Command,
    /// Minimum clearance along the predicted trajectory where it is below the dist cap or the
    /// braking distance (the values that can matter), exact; ∞ when it stays above both. For
    /// an inadmissible candidate, up to the point where it failed.
    pub clearance_m: f64,
    /// The score's `dist` term before the cap: the clearance along the candidate's path
    /// ([`DistMode::Path`]) or `clearance_m` ([`DistMode::Rollout`]).
    pub dist_m: f64,
    pub admissible: bool,
    /// Whether the prediction passes within the goal tolerance of the final goal (computed
    /// under [`Aim::Lookahead`] only: see [`Dwa::step`]).
    pub arrives: bool,
    pub end: Point3<f64>,
    /// `(sin, cos)` of the yaw at the end (see [`Candidate::end_yaw_rad`]).
    pub end_yaw_sin_cos: (f64, f64),
    pub end_pitch_rad: f64,
    /// `(sin, cos)` of the pitch at the end.
    pub end_pitch_sin_cos: (f64, f64),
}

impl Candidate {
    /// Yaw at the end of the predicted trajectory.
    pub fn end_yaw_rad(&self) -> f64 {
        self.end_yaw_sin_cos.0.atan2(self.end_yaw_sin_cos.1)
    }
}

/// The outcome of one control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The chosen command, or `None` when no candidate was admissible.
    pub command: Option<Command>,
    pub candidates: usize,
    pub admissible: usize,
}

/// The dynamic-window evaluator, with its reusable buffers. One per run (or per thread).
#[derive(Debug, Clone)]
pub struct Dwa {
    scene: Scene,
    agent: AgentParams,
    params: DwaParams,
    dist_cap_m: f64,
    /// The `dist` path's length and spacing ([`DwaParams::dist_path_for`]).
    dist_length_m: f64,
    ds_m: f64,
    /// Active obstacles that can lower the capped `dist` of a path from here (their centres
    /// now, radii and axes).
    path_centres: Vec<Point3<f64>>,
    path_radii: Vec<f64>,
    path_axes: Vec<Vector3<f64>>,
    /// `1 / |axis|²` of each (0 for a sphere).
    path_axis_inv: Vec<f64>,
    /// Active solids (boxes, cylinders) that can lower it: their centres now and indices.
    path_solids: Vec<(Point3<f64>, usize)>,
    horizon: usize,
    /// Obstacle indices in reach this step.
    active: Vec<usize>,
    /// `centres[k * active.len() + a]`: centre of active obstacle `a` at predicted step `k`.
    centres: Vec<Point3<f64>>,
    radii: Vec<f64>,
    /// Clearance of each active obstacle from the agent now, and how far it can move within
    /// the horizon.
    gaps: Vec<f64>,
    moves: Vec<f64>,
    /// Active obstacles that matter at the speed being sampled, their centres at every
    /// predicted step (`near_centres[k * nearby.len() + i]`) and their radii.
    nearby: Vec<usize>,
    near_centres: Vec<Point3<f64>>,
    near_radii: Vec<f64>,
    /// The fastest of them (m/s), for the sample-to-sample bound of admissibility.
    near_speed_m_s: f64,
    near_axes: Vec<Vector3<f64>>,
    /// `1 / |axis|²` of each nearby capsule (0 for a sphere: its axis is the zero vector).
    near_axis_inv: Vec<f64>,
    /// How many of the nearby obstacles are spheres: they come first ([`Dwa::predict`]);
    /// then capsules, up to `near_round`; then solids, measured exactly ([`Solid`]).
    near_spheres: usize,
    near_round: usize,
    /// Per-candidate scratch: squared centre distance below which each active obstacle is
    /// nearer than the clearance found so far.
    thresholds: std::cell::RefCell<Vec<f64>>,
    candidates: Vec<Candidate>,
    /// Unnormalised score terms of each candidate (heading yaw, heading pitch, dist, speed).
    terms: Vec<[f64; 4]>,
    /// Each candidate's score (eq. 16; −∞ when inadmissible).
    scores: Vec<f64>,
    /// The final goal ([`Dwa::set_goal`]).
    goal: Option<Point3<f64>>,
    /// Arc length of this step's `dist` paths: `dist_length_m`, or less towards the final goal
    /// ([`Dwa::step`]).
    path_length_m: f64,
    /// This step's cap of the `dist` term: `dist_cap_m`, or less at the final goal.
    score_cap_m: f64,
    /// Under [`Aim::Lookahead`], while the final goal is the target: it and the squared goal
    /// tolerance ([`Dwa::step`]).
    arrival: Option<(Point3<f64>, f64)>,
}

impl Dwa {
    /// An evaluator for `scene` (pass it agent-inflated: clearances are surface to surface).
    pub fn new(scene: Scene, agent: AgentParams, params: DwaParams) -> Self {
        let horizon = ((agent.predict_time_s / agent.dt_s) + 1e-9)
            .floor()
            .max(1.0) as usize;
        let n = scene.obstacles.len();
        // Bounded by validation ([`AgentParams::validate`]: at most
        // `MAX_WINDOW_CANDIDATES`); capped here too, so that an unvalidated agent reserves
        // no more (the buffers still grow if it has more).
        let max_candidates = (agent.window_samples().iter().product::<f64>())
            .min(super::problem::MAX_WINDOW_CANDIDATES as f64)
            as usize;
        let dist_cap_m = params.dist_cap_for(&scene);
        let (dist_length_m, ds_m) = params.dist_path_for(&scene);
        Self {
            scene,
            agent,
            params,
            dist_cap_m,
            dist_length_m,
            ds_m,
            path_centres: Vec::with_capacity(n),
            path_radii: Vec::with_capacity(n),
            path_axes: Vec::with_capacity(n),
            path_axis_inv: Vec::with_capacity(n),
            path_solids: Vec::new(),
            horizon,
            active: Vec::with_capacity(n),
            centres: Vec::with_capacity(n * (horizon + 1)),
            radii: Vec::with_capacity(n),
            gaps: Vec::with_capacity(n),
            moves: Vec::with_capacity(n),
            nearby: Vec::with_capacity(n),
            near_centres: Vec::with_capacity(n * (horizon + 1)),
            near_radii: Vec::with_capacity(n),
            near_speed_m_s: 0.0,
            near_axes: Vec::with_capacity(n),
            near_axis_inv: Vec::with_capacity(n),
            near_spheres: 0,
            near_round: 0,
            thresholds: std::cell::RefCell::new(Vec::with_capacity(n)),
            candidates: Vec::with_capacity(max_candidates),
            terms: Vec::with_capacity(max_candidates),
            scores: Vec::with_capacity(max_candidates),
            goal: None,
            path_length_m: dist_length_m,
            score_cap_m: dist_cap_m,
            arrival: None,
        }
    }

    /// The obstacles are now those of `scene` (agent-inflated, as for [`Dwa::new`]): an
    /// online session's scene changes as obstacles are observed. The `dist` cap and path
    /// follow the new scene as they would for a new evaluator; the buffers are reused.
    pub fn set_scene(&mut self, scene: &Scene) {
        self.scene.workspace = scene.workspace;
        self.scene.obstacles.clear();
        self.scene.obstacles.extend_from_slice(&scene.obstacles);
        self.dist_cap_m = self.params.dist_cap_for(&self.scene);
        (self.dist_length_m, self.ds_m) = self.params.dist_path_for(&self.scene);
        self.path_length_m = self.dist_length_m;
        self.score_cap_m = self.dist_cap_m;
    }

    /// The final goal. While it is the target, the speed is capped by [`arrival_speed_cap`]
    /// (when [`DwaParams::arrival_limit`] is on), and the `dist` path ends at the goal's
    /// distance ([`Dwa::step`]).
    pub fn set_goal(&mut self, goal: Point3<f64>) {
        self.goal = Some(goal);
    }

    pub fn dist_cap_m(&self) -> f64 {
        self.dist_cap_m
    }

    /// The candidates of the last step, in sampling order.
    pub fn candidates(&self) -> &[Candidate] {
        &self.candidates
    }

    /// The unnormalised score terms of the last step's candidates (heading yaw, heading
    /// pitch, dist, speed), in sampling order, and their scores (eq. 16; −∞ when
    /// inadmissible).
    pub fn terms(&self) -> (&[[f64; 4]], &[f64]) {
        (&self.terms, &self.scores)
    }

    /// The admissible candidate of the last step with the highest score (eq. 16) that is not
    /// in `excluded` (indices into [`Dwa::candidates`]); ties go to the earlier one. With
    /// nothing excluded, the command [`Dwa::step`] returned.
    pub fn best_excluding(&self, excluded: &[usize]) -> Option<usize> {
        let mut best: Option<(f64, usize)> = None;
        for (i, &g) in self.scores.iter().enumerate() {
            if g > f64::NEG_INFINITY && !excluded.contains(&i) && best.is_none_or(|(b, _)| g > b) {
                best = Some((g, i));
            }
        }
        best.map(|(_, i)| i)
    }

    /// Predicted steps per candidate (`predict_time / dt`).
    pub fn horizon_steps(&self) -> usize {
        self.horizon
    }

    /// Evaluates the window at `state` (time `t_s`) towards `target` with `weights` and
    /// returns the best admissible command. Allocation-free once warmed up.
    pub fn step(
        &mut self,
        state: &AgentState,
        t_s: f64,
        target: &Point3<f64>,
        weights: &Weights,
    ) -> Decision {
        let agent = self.agent;
        let dt = agent.dt_s;
        let pitch_limit = self.params.pitch_limit_rad;
        self.prepare_obstacles(state, t_s);
        let mut window = dynamic_window(state, &agent);
        let towards_goal = self.goal.filter(|g| g == target);
        // Ours (design §3 leaves it open): the `dist` path is traced no farther than the current
        // target — there the agent stops (the goal) or turns to the next target (a key node),
        // so what lies straight beyond it is not its path. Without this, near a goal by an
        // obstacle every candidate heading at the goal scores a low `dist` from what lies behind
        // it, and traditional DWA's large clearance weight keeps the agent circling the goal
        // until the step cap.
        self.path_length_m = self
            .dist_length_m
            .min((target - state.position).norm())
            .max(self.ds_m);
        // Ours, likewise: once the final goal is within the `dist` path's length, the term is
        // capped at the goal's own clearance — no path that arrives keeps more, so more is not
        // rewarded (otherwise a goal near an obstacle repels the fixed-weight agent, which then
        // circles it). Admissibility is unchanged.
        self.score_cap_m = match towards_goal {
            Some(goal) if (goal - state.position).norm() <= self.dist_length_m => self
                .dist_cap_m
                .min(self.scene.clearance_at(&goal, t_s).distance_m.max(0.0)),
            _ => self.dist_cap_m,
        };
        if let Some(goal) = towards_goal.filter(|_| self.params.arrival_limit) {
            // Never below what full braking leaves (the window's lower bound).
            let cap = arrival_speed_cap(state, &goal, &agent).max(agent.v_resolution_m_s);
            window.v.hi = window.v.hi.min(cap).max(window.v.lo);
        }
        // Ours, with `Aim::Lookahead`: the heading is measured from a candidate's predicted
        // end, and a goal nearer than the prediction reaches lies behind the end of every fast
        // candidate, so the agent would close in on it exponentially (time constant
        // `predict_time`). Instead, a candidate whose prediction passes within the goal
        // tolerance of the goal scores perfect headings, and the speed is capped at what can
        // still stop at the goal (`√(2 a d)`): the approach is as fast as braking allows, and
        // the final approach (`local::final_approach`) takes over within the tolerance.
        self.arrival = match (self.params.aim, towards_goal) {
            (Aim::Lookahead, Some(goal)) => {
                let d = (goal - state.position).norm();
                let stop = (2.0 * agent.accel_m_s2 * d)
                    .sqrt()
                    .max(agent.v_resolution_m_s);
                window.v.hi = window.v.hi.min(stop).max(window.v.lo);
                Some((goal, agent.goal_tolerance_m * agent.goal_tolerance_m))
            }
            _ => None,
        };
        self.candidates.clear();
        let heading0 = Rotations {
            yaw: state.yaw_rad.sin_cos(),
            pitch: state.pitch_rad.sin_cos(),
            dyaw: (0.0, 1.0),
            dpitch: (0.0, 1.0),
        };
        let horizon_s = self.horizon as f64 * dt;
        for v in window.v.samples(agent.v_resolution_m_s) {
            let braking = braking_distance(v, agent.accel_m_s2, dt);
            // Spheres that stay farther than what can matter from every point reachable at
            // this speed are left out of this speed's candidates (exact: see `predict`).
            let relevant = self.dist_cap_m.max(braking);
            self.nearby.clear();
            // Spheres first (their distance needs no projection on an axis), then capsules,
            // then solids.
            let (scene, active) = (&self.scene, &self.active);
            let class = |a: usize| match scene.obstacles[active[a]].core {
                Core::Point => 0,
                Core::Segment(_) => 1,
                Core::Solid(_) => 2,
            };
            for kind in 0..3 {
                for (a, (gap, moves)) in self.gaps.iter().zip(&self.moves).enumerate() {
                    if class(a) == kind && gap - v * horizon_s - moves <= relevant {
                        self.nearby.push(a);
                    }
                }
                match kind {
                    0 => self.near_spheres = self.nearby.len(),
                    1 => self.near_round = self.nearby.len(),
                    _ => {}
                }
            }
            // Their centres at every predicted step, contiguous, and their radii.
            let n = self.active.len();
            self.near_centres.clear();
            for k in 0..=self.horizon {
                let row = &self.centres[k * n..(k + 1) * n];
                self.near_centres
                    .extend(self.nearby.iter().map(|&a| row[a]));
            }
            self.near_radii.clear();
            self.near_radii
                .extend(self.nearby.iter().map(|&a| self.radii[a]));
            self.near_axes.clear();
            self.near_axes.extend(
                self.nearby
                    .iter()
                    .map(|&a| self.scene.obstacles[self.active[a]].axis_m()),
            );
            self.near_speed_m_s = match self.params.obstacle_prediction {
                ObstaclePrediction::Predicted => self
                    .nearby
                    .iter()
                    .map(|&a| self.scene.obstacles[self.active[a]].motion.max_speed_m_s())
                    .fold(0.0, f64::max),
                ObstaclePrediction::None => 0.0,
            };
            self.near_axis_inv.clear();
            self.near_axis_inv
                .extend(self.near_axes.iter().map(predict::inverse_square));
            for r in window.r.samples(agent.rate_resolution_rad_s) {
                let dyaw = (r * dt).sin_cos();
                for q in window.q.samples(agent.rate_resolution_rad_s) {
                    let command = Command {
                        v_m_s: v,
                        r_rad_s: r,
                        q_rad_s: q,
                    };
                    let rotations = Rotations {
                        dyaw,
                        dpitch: (q * dt).sin_cos(),
                        ..heading0
                    };
                    let mut c = self.predict(state, command, rotations, braking, pitch_limit);
                    if self.params.dist_mode == DistMode::Path && c.admissible {
                        c.dist_m = self.path_dist(state, command, pitch_limit);
                    }
                    self.candidates.push(c);
                }
            }
        }
        self.choose(target, weights)
    }

    /// Normalised evaluation (eq. 16) and maximisation over the admissible candidates; ties go
    /// to the earlier candidate in sampling order.
    fn choose(&mut self, target: &Point3<f64>, w: &Weights) -> Decision {
        let cap = self.score_cap_m;
        let mut sums = [0.0; 4];
        let mut admissible = 0;
        self.terms.clear();
        for c in &self.candidates {
            if !c.admissible {
                self.terms.push([0.0; 4]);
                continue;
            }
            let t = [
                if c.arrives {
                    PI
                } else {
                    PI - yaw_heading_error(c, target, self.params.yaw_heading)
                },
                if c.arrives {
                    PI
                } else {
                    PI - pitch_error(c, target)
                },
                c.dist_m.min(cap),
                c.command.v_m_s,
            ];
            admissible += 1;
            for (s, x) in sums.iter_mut().zip(t) {
                *s += x;
            }
            self.terms.push(t);
        }
        let scale = sums.map(|s| if s > 0.0 { 1.0 / s } else { 0.0 });
        let mut best: Option<(f64, Command)> = None;
        self.scores.clear();
        for (c, t) in self.candidates.iter().zip(&self.terms) {
            if !c.admissible {
                self.scores.push(f64::NEG_INFINITY);
                continue;
            }
            let g = w.alpha * t[0] * scale[0]
                + w.beta * t[1] * scale[1]
                + w.gamma * t[2] * scale[2]
                + w.mu * t[3] * scale[3];
            self.scores.push(g);
            if best.is_none_or(|(b, _)| g > b) {
                best = Some((g, c.command));
            }
        }
        Decision {
            command: best.map(|(_, c)| c),
            candidates: self.candidates.len(),
            admissible,
        }
    }

    /// The command when the last [`Dwa::step`] (at this `state`) found nothing admissible.
    ///
    /// design §3: brake at full deceleration and keep heading ([`Dwa::brake`]). Ours: that is
    /// right whenever braking is itself safe — but a moving obstacle may be predicted to run
    /// into the braking agent, which would then wait for it at rest. So the braking motion is
    /// predicted over the horizon first (obstacles at the times they are reached, as for
    /// admissibility); only when it makes contact (an obstacle or the workspace's boundary)
    /// within the horizon does the agent **evade**: it takes the window's command (held over
    /// the horizon) whose first contact comes latest, ties broken by the larger clearance,
    /// braking included as a candidate. Nothing changes for static scenes in which braking
    /// stops in time. Uses the obstacle tables of the last step: allocation-free.
    pub fn fallback(&self, state: &AgentState) -> Command {
        let brake = self.brake(state);
        let braking = self.contact(state, brake, true);
        if braking.0 > self.horizon {
            return brake;
        }
        let agent = &self.agent;
        let window = dynamic_window(state, agent);
        let mut best = (braking, brake);
        for v in window.v.samples(agent.v_resolution_m_s) {
            for r in window.r.samples(agent.rate_resolution_rad_s) {
                for q in window.q.samples(agent.rate_resolution_rad_s) {
                    let command = Command {
                        v_m_s: v,
                        r_rad_s: r,
                        q_rad_s: q,
                    };
                    let c = self.contact(state, command, false);
                    if c.0 > best.0.0 || (c.0 == best.0.0 && c.1 > best.0.1) {
                        best = (c, command);
                    }
                }
            }
        }
        best.1
    }

    /// Full deceleration, angular rates brought towards zero within their acceleration limits
    /// (design §3: brake and keep heading).
    pub fn brake(&self, state: &AgentState) -> Command {
        let dt = self.agent.dt_s;
        let towards_zero = |x: f64, acc: f64| x.signum() * (x.abs() - acc * dt).max(0.0);
        Command {
            v_m_s: (state.v_m_s - self.agent.accel_m_s2 * dt).max(self.agent.v_min_m_s),
            r_rad_s: towards_zero(state.r_rad_s, self.agent.yaw_accel_rad_s2),
            q_rad_s: towards_zero(state.q_rad_s, self.agent.pitch_accel_rad_s2),
        }
    }
}

#[cfg(test)]
mod tests;
