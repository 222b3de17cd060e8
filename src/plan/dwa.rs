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
use crate::geometry::{Motion, Scene};

pub use super::params::{
    Aim, DistMode, DwaParams, MAX_PATH_POINTS, MAX_STEPS, ObstaclePrediction, TRADITIONAL_WEIGHTS,
    YawHeading,
};

/// The agent's kinematic state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentState {
    pub position: Point3<f64>,
    pub yaw_rad: f64,
    pub pitch_rad: f64,
    pub v_m_s: f64,
    pub r_rad_s: f64,
    pub q_rad_s: f64,
}

/// A velocity command `(v, r, q)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    pub v_m_s: f64,
    pub r_rad_s: f64,
    pub q_rad_s: f64,
}

impl AgentState {
    /// At rest at `position`, facing `target`.
    pub fn at_rest_facing(position: Point3<f64>, target: &Point3<f64>, pitch_limit: f64) -> Self {
        let (yaw, pitch) = bearing(&position, target);
        Self {
            position,
            yaw_rad: yaw,
            pitch_rad: pitch.clamp(-pitch_limit, pitch_limit),
            v_m_s: 0.0,
            r_rad_s: 0.0,
            q_rad_s: 0.0,
        }
    }

    /// The velocity vector (m/s): the speed along the heading of eqs. 7–9.
    pub fn velocity(&self) -> Vector3<f64> {
        let (sp, cp) = self.pitch_rad.sin_cos();
        let (sy, cy) = self.yaw_rad.sin_cos();
        Vector3::new(cp * cy, cp * sy, sp) * self.v_m_s
    }

    /// At `position` moving at `velocity` (turn rates 0): its heading, the pitch within
    /// `pitch_limit`; at rest, this state's heading kept.
    pub fn moving_along(
        &self,
        position: Point3<f64>,
        velocity: &Vector3<f64>,
        pitch_limit: f64,
    ) -> AgentState {
        let speed = velocity.norm();
        let (yaw_rad, pitch_rad) = if speed > 1e-12 {
            (
                velocity.y.atan2(velocity.x),
                (velocity.z / speed).asin().clamp(-pitch_limit, pitch_limit),
            )
        } else {
            (self.yaw_rad, self.pitch_rad)
        };
        AgentState {
            position,
            yaw_rad,
            pitch_rad,
            v_m_s: speed,
            r_rad_s: 0.0,
            q_rad_s: 0.0,
        }
    }

    /// One step of `dt` under `cmd` (eqs. 7–11 with roll 0). At the pitch limit the pitch rate
    /// becomes 0 (the agent cannot keep pitching), so the next window is centred on 0.
    pub fn advance(&self, cmd: Command, dt: f64, pitch_limit: f64) -> AgentState {
        let yaw = wrap(self.yaw_rad + cmd.r_rad_s * dt);
        let unclamped = self.pitch_rad + cmd.q_rad_s * dt;
        let pitch = unclamped.clamp(-pitch_limit, pitch_limit);
        let q_rad_s = if pitch == unclamped { cmd.q_rad_s } else { 0.0 };
        let dir = Vector3::new(
            pitch.cos() * yaw.cos(),
            pitch.cos() * yaw.sin(),
            pitch.sin(),
        );
        AgentState {
            position: self.position + dir * (cmd.v_m_s * dt),
            yaw_rad: yaw,
            pitch_rad: pitch,
            v_m_s: cmd.v_m_s,
            r_rad_s: cmd.r_rad_s,
            q_rad_s,
        }
    }
}

/// Yaw and pitch of the direction from `from` to `to` (yaw 0, pitch 0 for a zero vector).
pub fn bearing(from: &Point3<f64>, to: &Point3<f64>) -> (f64, f64) {
    let d = to - from;
    let horizontal = d.x.hypot(d.y);
    (d.y.atan2(d.x), d.z.atan2(horizontal))
}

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

/// Angle wrapped into (−π, π].
pub fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w == -PI { PI } else { w }
}

/// Braking distance of eq. 14: `v(t+1) = v(t) − a dt`, `L = Σ_{t=1}^{m} v(t) dt` over the steps
/// while the speed is still positive.
pub fn braking_distance(v: f64, accel: f64, dt: f64) -> f64 {
    if v <= 0.0 {
        return 0.0;
    }
    let dv = accel * dt;
    // v(t) = v − t dv > 0 for t = 1..=m.
    let m = ((v / dv).ceil() - 1.0).max(0.0);
    dt * (m * v - dv * m * (m + 1.0) / 2.0)
}

/// Ours: the largest speed from which the agent at `state` can still reach `goal` on its
/// tightest turn. At speed `v` and turn rate `ω` the tightest circle has radius `v / ω`; the
/// circle tangent to the heading through a goal at distance `d` and bearing error `θ` has radius
/// `d / (2 sin θ)` (`d / 2` once `θ ≥ 90°`). Faster than `ω d / (2 sin θ)` the goal lies inside
/// every reachable circle and the agent orbits it — what the plain window does with Table 3's
/// 20°/s rates (a 5.7 m turn radius at 2 m/s). Taken separately in yaw (horizontal distance)
/// and pitch (the vertical plane), the smaller cap wins. Headed at the goal, there is no cap.
pub fn arrival_speed_cap(state: &AgentState, goal: &Point3<f64>, agent: &AgentParams) -> f64 {
    let d = goal - state.position;
    let horizontal = d.x.hypot(d.y);
    let cap = |distance: f64, error: f64, rate: f64| {
        let s = if error >= std::f64::consts::FRAC_PI_2 {
            1.0
        } else {
            error.sin()
        };
        if s <= 1e-9 {
            f64::INFINITY
        } else {
            rate * distance / (2.0 * s)
        }
    };
    let (yaw, pitch) = bearing(&state.position, goal);
    let yaw_error = wrap(yaw - state.yaw_rad).abs();
    let pitch_error = (pitch - state.pitch_rad).abs();
    // Only while the goal is farther than the tolerance horizontally: a goal almost straight
    // above or below would otherwise pin the speed at its lowest (design §3).
    let by_yaw = if horizontal > agent.goal_tolerance_m.max(1e-12) {
        cap(horizontal, yaw_error, agent.yaw_rate_max_rad_s)
    } else {
        f64::INFINITY
    };
    by_yaw.min(cap(d.norm(), pitch_error, agent.pitch_rate_max_rad_s))
}

/// An inclusive interval `[lo, hi]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

impl Interval {
    /// Samples `lo, lo + res, …` up to `hi` (inclusive, with a tolerance of 1e-9 res).
    pub fn samples(self, res: f64) -> impl Iterator<Item = f64> {
        let n = if self.hi >= self.lo {
            ((self.hi - self.lo) / res + 1e-9).floor() as usize + 1
        } else {
            0
        };
        (0..n).map(move |k| self.lo + k as f64 * res)
    }

    pub fn contains(&self, x: f64) -> bool {
        x >= self.lo - 1e-12 && x <= self.hi + 1e-12
    }
}

/// `V_s ∩ V_d` (eqs. 12–13) for speed, yaw rate and pitch rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    pub v: Interval,
    pub r: Interval,
    pub q: Interval,
}

/// The window reachable from `state` within one `dt`.
pub fn dynamic_window(state: &AgentState, agent: &AgentParams) -> Window {
    let dt = agent.dt_s;
    let clip = |c: f64, acc: f64, lo: f64, hi: f64| Interval {
        lo: (c - acc * dt).max(lo),
        hi: (c + acc * dt).min(hi),
    };
    Window {
        v: clip(
            state.v_m_s,
            agent.accel_m_s2,
            agent.v_min_m_s,
            agent.v_max_m_s,
        ),
        r: clip(
            state.r_rad_s,
            agent.yaw_accel_rad_s2,
            -agent.yaw_rate_max_rad_s,
            agent.yaw_rate_max_rad_s,
        ),
        q: clip(
            state.q_rad_s,
            agent.pitch_accel_rad_s2,
            -agent.pitch_rate_max_rad_s,
            agent.pitch_rate_max_rad_s,
        ),
    }
}

/// `(sin, cos)` of the start headings and of the per-step increments of one candidate.
#[derive(Debug, Clone, Copy)]
struct Rotations {
    yaw: (f64, f64),
    pitch: (f64, f64),
    dyaw: (f64, f64),
    dpitch: (f64, f64),
}

/// A heading advanced by rotation recurrences: `(sin, cos)` of yaw and pitch, the pitch
/// itself, and the per-step increments. At the pitch limit the pitch stops (as in
/// [`AgentState::advance`]). Four multiplications per angle and step, no trigonometry.
#[derive(Debug, Clone, Copy)]
struct Heading {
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
    near_capsules: bool,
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
            near_capsules: false,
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
            for (a, (gap, moves)) in self.gaps.iter().zip(&self.moves).enumerate() {
                if gap - v * horizon_s - moves <= relevant {
                    self.nearby.push(a);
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
                    .map(|&a| self.scene.obstacles[self.active[a]].axis_m),
            );
            self.near_capsules = self.near_axes.iter().any(|a| *a != Vector3::zeros());
            self.near_speed_m_s = match self.params.obstacle_prediction {
                ObstaclePrediction::Predicted => self
                    .nearby
                    .iter()
                    .map(|&a| self.scene.obstacles[self.active[a]].motion.max_speed_m_s())
                    .fold(0.0, f64::max),
                ObstaclePrediction::None => 0.0,
            };
            self.near_axis_inv.clear();
            self.near_axis_inv.extend(self.near_axes.iter().map(|a| {
                let l2 = a.norm_squared();
                if l2 > 0.0 { 1.0 / l2 } else { 0.0 }
            }));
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

    /// The clearance along the path of `command` from `state` (design §3, Fox et al. 1997): the
    /// curve traced by arc length every `ds` up to `dist_length` (no farther than the final
    /// goal), yaw and pitch advancing by `(r / v̂) ds` and `(q / v̂) ds` with
    /// `v̂ = max(v, v_resolution)` (the curvature of the command), the pitch limit applied, obstacles where they are now; a
    /// point outside the workspace counts as clearance 0. Capped at the dist cap (nothing
    /// beyond it changes the score). Allocation-free; at most [`MAX_PATH_POINTS`] points.
    fn path_dist(&self, state: &AgentState, command: Command, pitch_limit: f64) -> f64 {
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
            for ((c, r), axis) in self
                .path_centres
                .iter()
                .zip(&self.path_radii)
                .zip(&self.path_axes)
            {
                let w = p - c;
                let l2 = axis.norm_squared();
                let s = if l2 > 0.0 {
                    (w.dot(axis) / l2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let d = (w - axis * s).norm() - r;
                if d < best {
                    best = d;
                }
            }
            if best <= 0.0 {
                return best.max(0.0);
            }
        }
        best
    }

    /// Finds the obstacles in reach and tabulates their centres at every predicted time.
    fn prepare_obstacles(&mut self, state: &AgentState, t_s: f64) {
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
            // For a capsule, a lower bound: the centre's distance less the axis length.
            let gap = (o.center_at(t_s) - state.position).norm() - o.radius_m - o.axis_m.norm();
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
        if self.params.dist_mode == DistMode::Path {
            for &j in &self.active {
                let o = &self.scene.obstacles[j];
                let gap = (o.center_at(t_s) - state.position).norm() - o.radius_m - o.axis_m.norm();
                if gap - self.dist_length_m <= self.dist_cap_m {
                    self.path_centres.push(o.center_at(t_s));
                    self.path_radii.push(o.radius_m);
                    self.path_axes.push(o.axis_m);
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

    /// Simulates one candidate over the horizon (monomorphised for sphere-only neighbourhoods,
    /// the common case, and for ones with capsules).
    fn predict(
        &self,
        state: &AgentState,
        command: Command,
        rotations: Rotations,
        braking: f64,
        pitch_limit: f64,
    ) -> Candidate {
        if !self.near_capsules {
            self.predict_with::<false>(state, command, rotations, braking, pitch_limit)
        } else {
            self.predict_with::<true>(state, command, rotations, braking, pitch_limit)
        }
    }

    fn predict_with<const CAPSULES: bool>(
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
                // Squared compare against the threshold; a square root only when this sphere
                // is nearer than everything seen so far (rare). Capsules measure to their axis.
                let w = p - c;
                let d_sq = if CAPSULES {
                    // Branch-free: a sphere's axis is zero, so its s is 0.
                    let axis = &self.near_axes[i];
                    let s = (w.dot(axis) * self.near_axis_inv[i]).clamp(0.0, 1.0);
                    (w - axis * s).norm_squared()
                } else {
                    w.norm_squared()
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

    /// The first predicted step (1..=horizon; `horizon + 1` for none) at which `command` —
    /// held, or with `braking` re-applied as [`Dwa::brake`] every step — touches an obstacle
    /// or leaves the workspace, and the smallest clearance before it.
    fn contact(&self, state: &AgentState, command: Command, braking: bool) -> (usize, f64) {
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
                let axis = self.scene.obstacles[self.active[a]].axis_m;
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
mod tests {
    use super::*;
    use crate::geometry::{Motion, Obstacle, Workspace};

    fn rest(p: [f64; 3]) -> AgentState {
        AgentState {
            position: Point3::from(p),
            yaw_rad: 0.0,
            pitch_rad: 0.0,
            v_m_s: 0.0,
            r_rad_s: 0.0,
            q_rad_s: 0.0,
        }
    }

    fn empty() -> Scene {
        Scene {
            workspace: Workspace::new(Point3::origin(), Point3::new(10.0, 10.0, 10.0)),
            obstacles: vec![],
        }
    }

    #[test]
    fn along_the_path_dist_does_not_penalise_speed_and_the_rollout_reading_does() {
        // A sphere (radius 1, dist cap 2 m) beside the way: the straight line passes 0.3 m from
        // it 1.5 m ahead.
        let scene = Scene {
            obstacles: vec![Obstacle::fixed(Point3::new(6.5, 6.3, 5.0), 1.0)],
            ..empty()
        };
        let state = AgentState {
            v_m_s: 0.5,
            ..rest([5.0, 5.0, 5.0])
        };
        let straight = |mode: DistMode| {
            let params = DwaParams {
                dist_mode: mode,
                ..DwaParams::default()
            };
            let mut dwa = Dwa::new(scene.clone(), AgentParams::default(), params);
            dwa.step(
                &state,
                0.0,
                &Point3::new(9.0, 5.0, 5.0),
                &TRADITIONAL_WEIGHTS,
            );
            dwa.candidates()
                .iter()
                .filter(|c| c.admissible && c.command.r_rad_s == 0.0 && c.command.q_rad_s == 0.0)
                .map(|c| (c.command.v_m_s, c.dist_m))
                .collect::<Vec<_>>()
        };
        let path = straight(DistMode::Path);
        assert!(path.len() >= 2, "{path:?}");
        // Along the straight path the closest approach, 0.3 m, at every speed.
        for (_, d) in &path {
            assert!((d - 0.3).abs() < 1e-9, "{path:?}");
        }
        // Over the timed rollout, faster is nearer: the speed penalty design §3 removed.
        let rollout = straight(DistMode::Rollout);
        let (slow, fast) = (rollout[0], rollout[rollout.len() - 1]);
        assert!(fast.0 > slow.0 && fast.1 < slow.1, "{rollout:?}");
    }

    #[test]
    fn table_3_gives_36_candidates_in_mid_flight() {
        let agent = AgentParams::default();
        let state = AgentState {
            v_m_s: 1.0,
            ..rest([5.0, 5.0, 5.0])
        };
        let mut dwa = Dwa::new(empty(), agent, DwaParams::default());
        let d = dwa.step(
            &state,
            0.0,
            &Point3::new(9.0, 5.0, 5.0),
            &TRADITIONAL_WEIGHTS,
        );
        assert_eq!(d.candidates, 36);
        assert_eq!(d.admissible, 36);
        // From rest the speed window is [0, 0.08]: speeds 0 and 0.05.
        let d = dwa.step(
            &rest([5.0, 5.0, 5.0]),
            0.0,
            &Point3::new(9.0, 5.0, 5.0),
            &TRADITIONAL_WEIGHTS,
        );
        assert_eq!(d.candidates, 18);
    }

    #[test]
    fn braking_distance_follows_eq_14() {
        // v = 0.2, a dt = 0.08: v(1) = 0.12, v(2) = 0.04, then stopped.
        assert!((braking_distance(0.2, 0.8, 0.1) - 0.016).abs() < 1e-12);
        assert_eq!(braking_distance(0.0, 0.8, 0.1), 0.0);
        // At 2 m/s: 24 positive steps, L = 0.1 (24·2 − 0.08·300) = 2.4 m.
        assert!((braking_distance(2.0, 0.8, 0.1) - 2.4).abs() < 1e-9);
    }

    #[test]
    fn advancing_moves_along_the_heading_with_z_up() {
        let s = AgentState {
            pitch_rad: 1.3,
            ..rest([0.0, 0.0, 0.0])
        };
        let n = s.advance(
            Command {
                v_m_s: 1.0,
                r_rad_s: 0.0,
                q_rad_s: 0.5,
            },
            1.0,
            80f64.to_radians(),
        );
        assert!(
            (n.pitch_rad - 80f64.to_radians()).abs() < 1e-12,
            "pitch clamped"
        );
        assert_eq!(n.q_rad_s, 0.0, "no pitch rate left at the limit");
        assert!(n.position.z > 0.98 && n.position.x > 0.0 && n.position.y.abs() < 1e-12);
        let level = rest([0.0, 0.0, 0.0]).advance(
            Command {
                v_m_s: 2.0,
                r_rad_s: 0.0,
                q_rad_s: 0.0,
            },
            0.5,
            1.0,
        );
        assert!((level.position - Point3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn a_blocked_way_ahead_excludes_the_fast_candidates() {
        let mut scene = empty();
        scene
            .obstacles
            .push(Obstacle::fixed(Point3::new(5.4, 5.0, 5.0), 1.0));
        let agent = AgentParams::default();
        let mut dwa = Dwa::new(scene, agent, DwaParams::default());
        let state = AgentState {
            v_m_s: 0.5,
            ..rest([3.0, 5.0, 5.0])
        };
        let d = dwa.step(
            &state,
            0.0,
            &Point3::new(9.0, 5.0, 5.0),
            &TRADITIONAL_WEIGHTS,
        );
        let cmd = d
            .command
            .expect("the slowest candidates stop short of the sphere");
        // Within 3 s, anything at 0.47 m/s or more reaches the sphere's surface at x = 4.4.
        for c in dwa.candidates() {
            if c.command.v_m_s >= 0.47 {
                assert!(!c.admissible, "{c:?}");
            }
        }
        assert!(cmd.v_m_s < 0.47, "it slows down: {cmd:?}");
        assert!(d.admissible > 0 && d.admissible < d.candidates);
    }

    #[test]
    fn a_sphere_running_into_the_braking_agent_makes_it_evade() {
        // From the side at 1 m/s, aimed at where braking would stop the agent.
        let scene = Scene {
            obstacles: vec![Obstacle::sphere(
                0.5,
                Motion::ConstantVelocity {
                    start: Point3::new(5.05, 7.5, 5.0),
                    velocity_m_s: Vector3::new(0.0, -1.0, 0.0),
                },
            )],
            ..empty()
        };
        let state = AgentState {
            v_m_s: 0.3,
            ..rest([5.0, 5.0, 5.0])
        };
        let mut dwa = Dwa::new(scene, AgentParams::default(), DwaParams::default());
        dwa.step(
            &state,
            0.0,
            &Point3::new(9.0, 5.0, 5.0),
            &TRADITIONAL_WEIGHTS,
        );
        let brake = dwa.brake(&state);
        let braking = dwa.contact(&state, brake, true);
        assert!(braking.0 <= dwa.horizon, "braking is hit: {braking:?}");
        let evade = dwa.fallback(&state);
        assert_ne!(evade, brake);
        let evading = dwa.contact(&state, evade, false);
        assert!(evading.0 > braking.0, "{evading:?} vs {braking:?}");
        // Where braking stops short of everything, the fallback is braking (design §3).
        let mut calm = Dwa::new(empty(), AgentParams::default(), DwaParams::default());
        calm.step(
            &state,
            0.0,
            &Point3::new(9.0, 5.0, 5.0),
            &TRADITIONAL_WEIGHTS,
        );
        assert_eq!(calm.fallback(&state), calm.brake(&state));
    }

    #[test]
    fn the_yaw_heading_fades_for_a_target_straight_above() {
        let c = Candidate {
            command: Command {
                v_m_s: 0.0,
                r_rad_s: 0.0,
                q_rad_s: 0.0,
            },
            clearance_m: f64::INFINITY,
            dist_m: 1.0,
            admissible: true,
            arrives: false,
            end: Point3::new(5.0, 5.0, 5.0),
            end_yaw_sin_cos: 2.0f64.sin_cos(),
            end_pitch_rad: 0.3,
            end_pitch_sin_cos: 0.3f64.sin_cos(),
        };
        let above = Point3::new(5.001, 5.0, 9.0);
        assert!((yaw_heading_error(&c, &above, YawHeading::Paper) - 2.0).abs() < 1e-3);
        for mode in [YawHeading::CosPitch, YawHeading::Spherical] {
            assert!(yaw_heading_error(&c, &above, mode) < 1e-3, "{mode:?}");
        }
        // Level with the agent, every reading is the paper's.
        let level = Candidate {
            end_pitch_rad: 0.0,
            end_pitch_sin_cos: (0.0, 1.0),
            ..c
        };
        let ahead = Point3::new(9.0, 5.0, 5.0);
        for mode in [YawHeading::CosPitch, YawHeading::Spherical] {
            let e = yaw_heading_error(&level, &ahead, mode);
            assert!((e - 2.0).abs() < 1e-9, "{mode:?}: {e}");
        }
    }

    #[test]
    fn near_a_goal_by_an_obstacle_clearance_beyond_the_goals_own_is_not_rewarded() {
        // The goal 0.5 m from a sphere's surface, 1.5 m ahead: every candidate's `dist` is
        // capped at 0.5, so the heading decides and the agent keeps straight on.
        let scene = Scene {
            obstacles: vec![Obstacle::fixed(Point3::new(7.0, 5.0, 5.0), 1.0)],
            ..empty()
        };
        let goal = Point3::new(5.5, 5.0, 5.0);
        let state = AgentState {
            v_m_s: 0.3,
            ..rest([4.0, 5.0, 5.0])
        };
        let mut dwa = Dwa::new(scene, AgentParams::default(), DwaParams::default());
        dwa.set_goal(goal);
        let d = dwa.step(&state, 0.0, &goal, &TRADITIONAL_WEIGHTS);
        assert!(
            dwa.candidates()
                .iter()
                .filter(|c| c.admissible)
                .all(|c| c.dist_m.min(dwa.score_cap_m) == 0.5)
        );
        let cmd = d.command.expect("admissible");
        assert_eq!((cmd.r_rad_s, cmd.q_rad_s), (0.0, 0.0), "{cmd:?}");
    }

    #[test]
    fn a_sphere_that_passes_between_two_predicted_points_makes_them_inadmissible() {
        // Radius 0.1 at 3 m/s along x: 0.05 m clear of the resting agent at t = 0 and at
        // t = dt, right through it at dt / 2.
        let scene = Scene {
            obstacles: vec![Obstacle::sphere(
                0.1,
                Motion::ConstantVelocity {
                    start: Point3::new(4.85, 5.0, 5.0),
                    velocity_m_s: Vector3::new(3.0, 0.0, 0.0),
                },
            )],
            ..empty()
        };
        let mut dwa = Dwa::new(scene, AgentParams::default(), DwaParams::default());
        dwa.step(
            &rest([5.0, 5.0, 5.0]),
            0.0,
            &Point3::new(9.0, 5.0, 5.0),
            &TRADITIONAL_WEIGHTS,
        );
        let resting: Vec<_> = dwa
            .candidates()
            .iter()
            .filter(|c| c.command.v_m_s == 0.0)
            .collect();
        assert!(!resting.is_empty());
        assert!(resting.iter().all(|c| !c.admissible), "{resting:?}");
    }
}
