//! The agent's state and its motion (eqs. 7–11), the dynamic window (eqs. 12–13), the
//! braking distance (eq. 14) and the arrival limit (ours).

use std::f64::consts::PI;

use nalgebra::{Point3, Vector3};

use super::super::problem::AgentParams;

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
