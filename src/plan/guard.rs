//! The whole body in the dynamic window's admissibility: a candidate that would bring a link
//! into a moving obstacle is rejected before it is executed.
//!
//! The window (eqs. 12–16, [`super::dwa`]) scores its candidates for the tip. When the agent
//! has a body ([`super::body`]: an arm's links) and the scene has moving obstacles, the local
//! planner passes each control step's choice through a [`BodyGuard`] ([`BodyGuard::screen`]):
//!
//! 1. **Screen.** At the body's posture now (placed at the tip, warm-started), each probe
//!    capsule's distance to each moving obstacle, less how far the obstacle can move over the
//!    horizon, less how far the probe can move while the tip covers the window's longest
//!    prediction — to first order, the probe's displacement per metre of tip travel (finite
//!    differences along the Jacobian inverse's columns, [`super::body::Body::tip_rates`]),
//!    times [`TRAVEL_SAFETY_FACTOR`] for what first order misses. When every such bound
//!    keeps the margin, nothing can come near the body and the window's choice stands for
//!    [`SCREEN_HOLD_STEPS`] steps (the screen's horizon is extended by as much).
//! 2. **Certify.** Otherwise the body is placed along a candidate's predicted tip positions
//!    (IK warm-started from the posture now, then from the last placement's change of
//!    posture continued: 1.15 iterations a placement where the last posture took 1.87, on
//!    the load generator's cell; at predicted points no more than
//!    [`CERTIFY_SPACING_M`] of relative motion apart and the last,
//!    [`super::body::Body::place`]) and its probes' clearance taken from the moving obstacles
//!    at the time each position is reached. Between two placements (and from the posture now
//!    to the first) the clearance is bounded below by the mean of the two less half the
//!    relative travel between them — the probes' farthest travel between the two placements
//!    times [`ARC_FACTOR`] plus the fastest obstacle's (`between_m`): with the control
//!    step's 0.1 s between placements a tool and a sphere can close in by 2–3 cm, and a
//!    candidate kept at 5 mm at every placement dipped to 3.5 mm between two (the bundled
//!    `arm-paper` scene's first plans, which the whole-arm check then refused and re-planned
//!    at twice the cost). The candidates are taken best score first
//!    ([`super::dwa::Dwa::best_excluding`]), up to [`MAX_CERTIFIED`] of them, then the
//!    window's own fallback (brake, or evade: [`super::dwa::Dwa::fallback`]). The first whose
//!    body keeps `min(margin, clearance now)` — the margin, or, where an obstacle has already
//!    come within it, no less than now — is executed; if none does, the one whose body stays
//!    clearest is (ours: the window must do something, and the clearest motion is the evasive
//!    one; braking is one of the options).
//! 3. **Reuse.** A certificate (the command, when, and its slack: the least clearance less
//!    what it had to keep) covers a later choice within one grid step of the window from its
//!    command while its slack exceeds what can have changed: the fastest obstacle's travel
//!    and the body's first-order travel at full tip speed since then, plus the body's
//!    first-order departure along the first-order difference of the two predictions
//!    (`|Δv| T + v (|Δr| + |Δq|) T² / 2`), both times [`TRAVEL_SAFETY_FACTOR`].
//!
//! Ours, where the issue leaves the choice: the probes (capsules that bound every collision
//! shape, [`super::body::Body::probes`]) stand for the exact geometry — their clearance is a
//! lower bound of it, and fifty times cheaper for a mesh robot. Static obstacles are not
//! screened: SDS's global path is already shaped by the whole body among them ([`super::sds`]),
//! and the window's key-node guidance follows it. The `dist` term of eq. 16 stays the tip's:
//! the body enters as admissibility among the best-scored candidates (its clearance in every
//! candidate's `dist`, exactly or by a first-order model, was measured on the random arm suite
//! and planned no more requests for 2–5 ms more each: module docs of [`super::body`]).
//!
//! None of this is a safety check: every plan is proven by the arm's continuous whole-body
//! check of the final trajectory, with the exact geometry. The guard keeps the window from
//! choosing motions that check would refuse.

use std::sync::Arc;

use nalgebra::Point3;

use super::body::{Body, Posture, Probe};
use super::dwa::{AgentState, Command, Dwa};
use super::problem::AgentParams;
use crate::geometry::Scene;

/// Most window candidates certified in one control step (then the window's fallback).
pub const MAX_CERTIFIED: usize = 4;

/// Certification places the body at predicted points between which the tip and the fastest
/// moving obstacle close in by at most this much (m), and at the last.
pub const CERTIFY_SPACING_M: f64 = 0.03;

/// Control steps a screen that found nothing holds for.
pub const SCREEN_HOLD_STEPS: usize = 5;

/// Factor on the first-order body travel of the screen and of a certificate's decay (ours: a
/// first-order bound is exact only for an infinitesimal motion; doubled, it covers the
/// curvature of the arm's motion over a horizon of the window).
pub const TRAVEL_SAFETY_FACTOR: f64 = 2.0;

/// Factor on the probes' straight travel between two neighbouring placements for their travel
/// along the arcs the links take between them (ours: placements a control step apart turn a
/// joint by a few hundredths of a radian, over which an arc is longer than its chord by well
/// under a per cent; a tenth covers it many times over).
pub const ARC_FACTOR: f64 = 1.1;

/// What the guard did over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GuardStats {
    /// Control steps the guard looked at (not held by an earlier screen).
    pub screened_steps: usize,
    /// Of those, steps at which the screen found a threat.
    pub threatened_steps: usize,
    /// Candidates certified.
    pub certified: usize,
    /// Control steps at which the window's best candidate was replaced.
    pub overruled_steps: usize,
    /// Threatened steps whose choice an earlier certificate covered.
    pub reused: usize,
}

/// A certified command, when, and the slack it had then.
#[derive(Debug, Clone, Copy)]
struct Certificate {
    command: Command,
    t_s: f64,
    slack_m: f64,
    /// The window's grid spacing in speed and in turn rates: a certificate covers commands
    /// at most one grid step from its own.
    resolution: (f64, f64),
}

impl Certificate {
    /// How far (m) the tip's prediction under `other` can depart from this certificate's,
    /// both from one state, over `horizon_s` (first order: `|Δv| T + v (|Δr| + |Δq|) T² / 2`);
    /// ∞ beyond one grid step of the window.
    fn deviation_m(&self, other: &Command, horizon_s: f64) -> f64 {
        let dv = (other.v_m_s - self.command.v_m_s).abs();
        let dr = (other.r_rad_s - self.command.r_rad_s).abs();
        let dq = (other.q_rad_s - self.command.q_rad_s).abs();
        let (v_res, w_res) = self.resolution;
        let within = |d: f64, res: f64| d <= res * (1.0 + 1e-9);
        if !(within(dv, v_res) && within(dr, w_res) && within(dq, w_res)) {
            return f64::INFINITY;
        }
        let v = other.v_m_s.max(self.command.v_m_s);
        dv * horizon_s + v * (dr + dq) * horizon_s * horizon_s / 2.0
    }
}

/// The body's guard over one run of the local planner (module docs).
#[derive(Debug)]
pub struct BodyGuard {
    body: Arc<dyn Body>,
    /// The body's posture with its tip at `placed_at`.
    posture: Posture,
    placed_at: Option<Point3<f64>>,
    /// Where the tip is now ([`BodyGuard::follow`]).
    tip: Option<Point3<f64>>,
    /// Whether the body follows the tip (a placement failed: the guard stands aside and the
    /// arm's check of the trajectory decides).
    following: bool,
    /// Until this time the last screen holds: nothing can come near the body.
    quiet_until_s: f64,
    certificate: Option<Certificate>,
    /// The moving obstacles of the body's scene (true radii) and the fastest one's speed.
    moving: Scene,
    moving_speed_m_s: f64,
    /// The largest first-order probe travel per metre of tip travel at the last screen.
    gain: f64,
    probes: Vec<Probe>,
    /// Probes at postures moved along each tip axis (the screen's finite differences).
    moved: Vec<Probe>,
    /// The probes at the posture now and at the last placement of a certification.
    now: Vec<Probe>,
    before: Vec<Probe>,
    /// Each probe's squared first-order travel per metre of tip travel.
    gains_sq: Vec<f64>,
    points: Vec<(Point3<f64>, f64)>,
    stats: GuardStats,
    /// What the last screen concluded ([`BodyGuard::last_certified`]).
    certified: bool,
}

impl BodyGuard {
    /// A guard for `body`, at its start posture; `None` when its scene has no moving obstacle.
    pub fn new(body: Arc<dyn Body>) -> Option<Self> {
        let moving = body.scene().moving_only();
        if moving.obstacles.is_empty() {
            return None;
        }
        Some(Self::watching(body, moving))
    }

    /// A guard for `body` that watches `moving` (true radii) — obstacles seen live, replaced
    /// as they are observed ([`BodyGuard::observe`]); it may start with none.
    pub fn watching(body: Arc<dyn Body>, moving: Scene) -> Self {
        let posture = body.start();
        let moving_speed_m_s = moving.max_speed_m_s();
        Self {
            body,
            posture,
            placed_at: None,
            tip: None,
            following: true,
            quiet_until_s: f64::NEG_INFINITY,
            certificate: None,
            moving,
            moving_speed_m_s,
            gain: 0.0,
            probes: Vec::new(),
            moved: Vec::new(),
            now: Vec::new(),
            before: Vec::new(),
            gains_sq: Vec::new(),
            points: Vec::new(),
            stats: GuardStats::default(),
            certified: true,
        }
    }

    /// The moving obstacles are now `obstacles` (true radii): what the last screen and
    /// certificate assumed no longer holds, so both are dropped. Reuses the guard's buffer.
    pub fn observe<'a>(
        &mut self,
        obstacles: impl IntoIterator<Item = &'a crate::geometry::Obstacle>,
    ) {
        self.moving.obstacles.clear();
        self.moving.obstacles.extend(obstacles.into_iter().cloned());
        self.moving_speed_m_s = self.moving.max_speed_m_s();
        self.quiet_until_s = f64::NEG_INFINITY;
        self.certificate = None;
    }

    /// The body's posture with its tip at `tip`, placed by the caller (an online session
    /// solves the arm's IK itself): the guard starts from it and follows again.
    pub fn placed(&mut self, tip: &Point3<f64>, posture: Posture) {
        self.posture = posture;
        self.placed_at = Some(*tip);
        self.tip = Some(*tip);
        self.following = true;
    }

    /// Whether the last [`BodyGuard::screen`] found the command it returned safe for the
    /// body over the horizon (the screen found nothing in reach, a certificate covered it or
    /// it was certified); `false` when it returned the clearest of commands none of which
    /// kept the clearance, or could not place the body.
    pub fn last_certified(&self) -> bool {
        self.certified
    }

    pub fn stats(&self) -> GuardStats {
        self.stats
    }

    /// The tip is now at `tip` (the next executed position). The body is placed there when
    /// the guard next needs it.
    pub fn follow(&mut self, tip: &Point3<f64>) {
        self.tip = Some(*tip);
    }

    /// The command to execute at `state` (time `t_s`) when the window `dwa` chose `best` in
    /// its last step (module docs).
    pub fn screen(
        &mut self,
        dwa: &Dwa,
        state: &AgentState,
        t_s: f64,
        best: Command,
        agent: &AgentParams,
        pitch_limit_rad: f64,
    ) -> Command {
        self.certified = true;
        if t_s < self.quiet_until_s {
            return best;
        }
        if !self.sync() {
            self.certified = false;
            return best;
        }
        self.stats.screened_steps += 1;
        let steps = dwa.horizon_steps();
        let horizon_s = steps as f64 * agent.dt_s;
        let hold_s = SCREEN_HOLD_STEPS as f64 * agent.dt_s;
        let tip_speed = agent.v_max_m_s.max(state.v_m_s);
        if !self.threatened(t_s, tip_speed, horizon_s, hold_s) {
            self.quiet_until_s = t_s + hold_s;
            return best;
        }
        self.stats.threatened_steps += 1;
        let decay_m_s = self.moving_speed_m_s + TRAVEL_SAFETY_FACTOR * self.gain * tip_speed;
        if let Some(c) = self.certificate {
            let tube_m = TRAVEL_SAFETY_FACTOR * self.gain * c.deviation_m(&best, horizon_s);
            if tube_m.is_finite() && c.slack_m - decay_m_s * (t_s - c.t_s) - tube_m > 0.0 {
                self.stats.reused += 1;
                return best;
            }
        }
        self.certificate = None;
        let now_m = self.clearance_now(t_s);
        let keep = self.body.margin_m().min(now_m);
        let prediction = (steps, agent.dt_s, pitch_limit_rad);
        let mut tried = [0; MAX_CERTIFIED];
        let mut clearest = (f64::NEG_INFINITY, best);
        let mut fallback = Some(|| dwa.fallback(state));
        for n in 0..=MAX_CERTIFIED {
            let command = match (n < MAX_CERTIFIED)
                .then(|| dwa.best_excluding(&tried[..n]))
                .flatten()
            {
                Some(i) => {
                    tried[n] = i;
                    dwa.candidates()[i].command
                }
                None => match fallback.take() {
                    Some(f) => f(),
                    None => break,
                },
            };
            let least = self.certify(
                state,
                command,
                (t_s, now_m),
                prediction,
                keep.min(clearest.0),
            );
            if least >= keep {
                self.certificate = Some(Certificate {
                    command,
                    t_s,
                    slack_m: least - keep,
                    resolution: (agent.v_resolution_m_s, agent.rate_resolution_rad_s),
                });
                self.stats.overruled_steps += usize::from(command != best);
                return command;
            }
            if least > clearest.0 {
                clearest = (least, command);
            }
            if fallback.is_none() {
                break;
            }
        }
        self.stats.overruled_steps += usize::from(clearest.1 != best);
        self.certified = false;
        clearest.1
    }

    /// Places the body at the tip now; false when it cannot follow.
    fn sync(&mut self) -> bool {
        if !self.following {
            return false;
        }
        if let Some(tip) = self.tip.filter(|t| self.placed_at != Some(*t)) {
            match self.body.place(&tip, &self.posture) {
                Some(p) => {
                    self.posture = p;
                    self.placed_at = Some(tip);
                }
                None => self.following = false,
            }
        }
        self.following
    }

    /// Whether, from `t_s`, a motion of the tip at up to `tip_speed_m_s` for `horizon_s +
    /// hold_s` might bring a probe within the margin of a moving obstacle (module docs).
    fn threatened(&mut self, t_s: f64, tip_speed_m_s: f64, horizon_s: f64, hold_s: f64) -> bool {
        let Some(rates) = self.body.tip_rates(&self.posture) else {
            return true;
        };
        let span_s = horizon_s + hold_s;
        // Each probe's travel per metre of tip travel, to first order: the probes at the
        // postures a tip move of `STEP_M` along x, y and z leads to; the Frobenius norm over
        // the three (≥ the spectral norm).
        const STEP_M: f64 = 1e-3;
        self.body.probes(&self.posture, &mut self.probes);
        self.gains_sq.clear();
        self.gains_sq.resize(self.probes.len(), 0.0);
        for rate in &rates {
            let mut moved = self.posture;
            for (m, r) in moved.0.iter_mut().zip(&rate.0) {
                *m += r * STEP_M;
            }
            self.body.probes(&moved, &mut self.moved);
            for ((g, a), b) in self.gains_sq.iter_mut().zip(&self.probes).zip(&self.moved) {
                let d = (b.0 - a.0).norm().max((b.1 - a.1).norm()) / STEP_M;
                *g += d * d;
            }
        }
        self.gain = self.gains_sq.iter().copied().fold(0.0, f64::max).sqrt();
        let margin = self.body.margin_m();
        let travel_m = TRAVEL_SAFETY_FACTOR * tip_speed_m_s * span_s;
        self.moving.obstacles.iter().any(|o| {
            let reach = margin + o.motion.max_speed_m_s() * span_s;
            self.probes
                .iter()
                .zip(&self.gains_sq)
                .any(|((p, q, r), g)| {
                    o.core_distance_to_segment(p, q, t_s) - r - o.radius_m
                        <= reach + g.sqrt() * travel_m
                })
        })
    }

    /// The clearance of the body's probes now (time `t_s`) from the moving obstacles.
    fn clearance_now(&mut self, t_s: f64) -> f64 {
        self.body.probes(&self.posture, &mut self.now);
        moving_clearance(&self.now, &self.moving, t_s)
    }

    /// The smallest clearance of the body's probes from the moving obstacles along `command`
    /// held from `state` at `t_s` for `steps` control steps of `dt_s` (the window's
    /// prediction), at points [`CERTIFY_SPACING_M`] of relative motion apart and the last,
    /// stopping early
    /// once it is below `stop_below_m`; −∞ when the body cannot follow the tip there.
    fn certify(
        &mut self,
        state: &AgentState,
        command: Command,
        (t_s, now_m): (f64, f64),
        (steps, dt_s, pitch_limit_rad): (usize, f64, f64),
        stop_below_m: f64,
    ) -> f64 {
        self.stats.certified += 1;
        self.points.clear();
        let closing_m = (command.v_m_s.abs() + self.moving_speed_m_s) * dt_s;
        let every = ((CERTIFY_SPACING_M / closing_m).floor() as usize).clamp(1, steps.max(1));
        let mut s = *state;
        for k in 1..=steps {
            s = s.advance(command, dt_s, pitch_limit_rad);
            if k % every == 0 || k == steps {
                self.points.push((s.position, t_s + k as f64 * dt_s));
            }
        }
        let mut posture = self.posture;
        // The last placement, its tip and the posture's change over it: the next placement
        // starts from that change continued in proportion to the tip's next move (the
        // predicted points lie on a smooth curve, so the start is off by second order and
        // the IK converges in fewer iterations than from the last posture).
        let mut last: Option<(Point3<f64>, Posture)> = None;
        let mut tip = state.position;
        let mut least = f64::INFINITY;
        // The clearance and time at the last placement (now, first) and its probes, for the
        // bound between placements.
        let mut before = (now_m, t_s);
        self.before.clone_from(&self.now);
        for &(p, t) in &self.points {
            let seed = match last {
                Some((before, change)) => {
                    let ratio = (p - tip).norm() / (tip - before).norm().max(1e-12);
                    let mut seed = posture;
                    for (s, d) in seed.0.iter_mut().zip(&change.0) {
                        *s += d * ratio.min(1.0);
                    }
                    seed
                }
                None => posture,
            };
            let Some(next) = self.body.place(&p, &seed) else {
                return f64::NEG_INFINITY;
            };
            let mut change = next;
            for (c, q) in change.0.iter_mut().zip(&posture.0) {
                *c -= q;
            }
            last = Some((tip, change));
            tip = p;
            posture = next;
            self.body.probes(&posture, &mut self.probes);
            let here_m = moving_clearance(&self.probes, &self.moving, t);
            let travel_m = ARC_FACTOR * largest_travel_m(&self.before, &self.probes)
                + self.moving_speed_m_s * (t - before.1);
            least = least.min(here_m).min(between_m(before.0, here_m, travel_m));
            before = (here_m, t);
            std::mem::swap(&mut self.before, &mut self.probes);
            if least < stop_below_m {
                break;
            }
        }
        least
    }
}

/// The least clearance (m) a motion can have between two placements of clearance `a_m` and
/// `b_m` over which the body and the obstacles close in by at most `travel_m`: the clearance
/// changes by no more than the relative travel, so it cannot fall below `(a + b − travel) / 2`
/// (the two cones meet there), nor below the lesser end.
fn between_m(a_m: f64, b_m: f64, travel_m: f64) -> f64 {
    a_m.min(b_m).min((a_m + b_m - travel_m) / 2.0)
}

/// The farthest any probe's end moved (m) from `from` to `to` (the same probes at two
/// postures): on a capsule's axis no point moves farther than the farther of its ends under
/// the ends' straight motion, and [`ARC_FACTOR`] covers the links' arcs between.
fn largest_travel_m(from: &[Probe], to: &[Probe]) -> f64 {
    from.iter()
        .zip(to)
        .map(|(a, b)| (b.0 - a.0).norm().max((b.1 - a.1).norm()))
        .fold(0.0, f64::max)
}

/// The smallest surface distance (m) between `probes` and the obstacles of `scene` at `t_s`.
fn moving_clearance(probes: &[Probe], scene: &Scene, t_s: f64) -> f64 {
    probes
        .iter()
        .map(|(p, q, r)| scene.segment_clearance(p, q, t_s).distance_m - r)
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::geometry::{Motion, Obstacle};
    use crate::plan::body::testing::Rod;
    use crate::plan::local::{Guidance, Weighting, simulate};
    use crate::plan::{Plan, PlanContext, Problem};

    /// The rod's least clearance over the executed points of `plan`, at their times.
    fn rod_clearance(rod: &Rod, plan: &Plan) -> f64 {
        let times = plan.times_s.as_deref().expect("timed");
        plan.path
            .iter()
            .zip(times)
            .map(|(p, t)| rod.clearance(&Rod::at(p), &rod.scene, *t))
            .fold(f64::INFINITY, f64::min)
    }

    fn fcdwa(problem: &Problem, body: Option<&Rod>) -> Plan {
        let mut ctx = PlanContext {
            body: body.map(|r| Arc::new(r.clone()) as Arc<dyn Body>),
            ..PlanContext::default()
        };
        simulate(problem, &mut ctx, Weighting::Fuzzy, Guidance::Goal).expect("arrives")
    }

    /// The problem in the paper's cube with an agent that brakes within 0.25 m (Table 3's
    /// needs 2.5 m: within that the tip's own window would react to the sphere).
    fn problem(obstacles: Vec<Obstacle>, start: Point3<f64>, goal: Point3<f64>) -> Problem {
        let mut p = Problem::in_paper_cube(obstacles, start, goal).expect("valid");
        p.agent.v_max_m_s = 1.0;
        p.agent.accel_m_s2 = 2.0;
        p
    }

    #[test]
    fn a_sphere_crossing_under_the_tip_into_the_body_makes_the_window_give_way() {
        let (start, goal) = (Point3::new(1.0, 5.0, 5.0), Point3::new(9.0, 5.0, 5.0));
        let free = problem(vec![], start, goal);
        // When the tip alone passes x = 5, a sphere crossing along y arrives there, 0.8 below
        // the tip's line: clear of the tip, across the rod hanging from it.
        let alone = fcdwa(&free, None);
        let times = alone.times_s.as_deref().expect("timed");
        let k = alone
            .path
            .iter()
            .position(|p| p.x >= 5.0)
            .expect("passes x = 5");
        let velocity = Vector3::new(0.0, 1.0, 0.0);
        let centre = Point3::new(5.0, 5.0, 4.2);
        let sphere = Obstacle::sphere(
            0.25,
            Motion::ConstantVelocity {
                start: centre - velocity * times[k],
                velocity_m_s: velocity,
            },
        );
        let problem = problem(vec![sphere], start, goal);
        let rod = Rod::new(problem.scene.clone(), start);
        let tip_only = fcdwa(&problem, None);
        assert!(
            rod_clearance(&rod, &tip_only) < 0.0,
            "the tip's window alone runs the rod into the sphere"
        );
        let guarded = fcdwa(&problem, Some(&rod));
        let c = rod_clearance(&rod, &guarded);
        assert!(c > 0.0, "guarded: the rod keeps clear ({c} m)");
        assert!(
            guarded
                .path
                .last()
                .is_some_and(|p| (p - goal).norm() < 1e-9)
        );
    }
}
