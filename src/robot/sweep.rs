//! The whole-arm check of a timed joint path: the joint spline through it within the joint
//! limits, every trajectory point against every obstacle at the time it is reached, the floor
//! and the robot itself, and the motion between two points certified contact-free (`Sweep`).

use nalgebra::Point3;

use super::arm::{ArmError, ArmOptions, ArmPlan};
use super::body_sweep::BodySweep;
use super::collision::{ArmClearance, ArmShapes, Nearest, SELF_EXACT_M, SelfClearance};
use super::spline::Spline;
use super::timing::JointTrajectory;
use super::{Joints, Robot};
use crate::geometry::Scene;
use crate::plan::{PlanContext, Stage};

/// Bisection depth of the continuous check between two trajectory points (a segment is split
/// into at most 2¹² pieces before the check gives up and reports the bound as a collision).
const SWEEP_DEPTH: u32 = 12;

/// Beyond the safety margin, a trajectory point's clearances are measured link by link up to
/// this (m) at least, and are lower bounds at the point's cap above it; the point's least
/// clearance (what the trajectory reports) is exact. Each link's is exact below the least
/// found before it, and a lower bound at or above that (a link of several pieces bounded by
/// their hull, a body of several links by theirs; a robot of single shapes has every link's
/// least over the motion exact below this cap). A point's cap is also above the nearest the arm can be
/// there (the last point's least plus how far the arm and the obstacles can have come since),
/// so the capped query finds the least itself. Between two points a few tens of millimetres
/// of travel apart, the link-by-link bounds certify a link this far from everything without
/// its exact distance. Ours, measured on MotionBenchMaker's UR5 (14 problems): uncapped, the
/// points' exact queries against every obstacle of the cell were 37 % of a plan.
pub const POINT_CAP_M: f64 = 0.05;

/// The checked arm plan of a joint path `q` at times `t` (TCP positions `tcp`): the joint
/// spline through them, within the joint limits — a `dynamic` plan keeps its times and fails
/// with [`ArmError::JointLimits`] beyond them, a static one is stretched uniformly into them —
/// and the whole-arm check of [`super::arm::arm_plan`] on every point and between them.
///
/// # Errors
/// [`ArmError::JointLimits`], [`ArmError::PositionLimits`], [`ArmError::Collision`],
/// [`ArmError::SelfCollision`], [`ArmError::Stopped`].
#[allow(clippy::too_many_arguments)]
pub fn checked_motion(
    robot: &Robot,
    scene: &Scene,
    q: &[Joints],
    t: &[f64],
    tcp: &[Point3<f64>],
    dynamic: bool,
    options: &ArmOptions,
    ctx: &PlanContext,
) -> Result<ArmPlan, ArmError> {
    let limits = options.limits(robot);
    let q0 = q.first().copied().unwrap_or_else(|| robot.home());
    // Strictly increasing times: a point at its predecessor's time is the same pose again
    // (a zero-length step of the path) and is dropped — never a velocity step.
    let mut q_pts = Vec::with_capacity(q.len());
    let mut t_pts = Vec::with_capacity(q.len());
    let mut tcp_pts = Vec::with_capacity(q.len());
    for ((q, t), p) in q.iter().zip(t).zip(tcp) {
        if t_pts.last().is_some_and(|last: &f64| *t <= *last) {
            continue;
        }
        q_pts.push(*q);
        t_pts.push(*t);
        tcp_pts.push(*p);
    }
    // The interpolation a controller replays (`spline`): its limits hold over the whole motion.
    let mut motion = Spline::through(&q_pts, &t_pts);
    let (velocity_ratio, acceleration_ratio) =
        motion.limit_ratios(&limits.velocity_rad_s, &limits.acceleration_rad_s2);
    if velocity_ratio > 1.0 || acceleration_ratio > 1.0 {
        if dynamic {
            // The local planner's timing is kept: the runner re-plans slower.
            return Err(ArmError::JointLimits {
                velocity_ratio,
                acceleration_ratio,
            });
        }
        // A static plan is stretched uniformly into the limits (a little: the time-optimal
        // timing is within them for its finite differences).
        motion = motion.slowed(velocity_ratio.max(acceleration_ratio.sqrt()) * (1.0 + 1e-9));
    }
    let t_pts = motion.times().to_vec();
    let lower = Joints::from_fn(robot.dof(), |j| robot.joints[j].lower_rad);
    let upper = Joints::from_fn(robot.dof(), |j| robot.joints[j].upper_rad);
    let (excess_rad, joint) = motion.position_excess(&lower, &upper);
    if excess_rad > 1e-9 {
        return Err(ArmError::PositionLimits {
            joint: robot.joints[joint].name.clone(),
            excess_rad,
        });
    }
    let path_q = q_pts;
    let t = t_pts;
    let shapes = ArmShapes::new(robot);
    let mut scratch = ArmShapes::scratch(robot);
    let mut per_link = ArmShapes::scratch(robot);
    let links = per_link.len();
    let pairs = &robot.self_collision.checked;
    let mut frames = [nalgebra::Isometry3::identity(); super::MAX_FRAMES];
    let nf = robot.frame_count().min(frames.len());
    let mut clearance = Vec::with_capacity(path_q.len());
    // Each point's clearance link by link and each checked pair's distance (a lower bound at
    // or above `SELF_EXACT_M`), for the link-by-link bounds between the points.
    let mut env = Vec::with_capacity(path_q.len() * links);
    let mut own = Vec::with_capacity(path_q.len() * pairs.len());
    let mut worst: Option<(ArmClearance, f64, Joints)> = None;
    // Each point's bodies' distances from the joints' axes, for the pose-bounded travels
    // between the points (`Sweep`).
    let bodies = &*robot.body_sweep;
    let nb = bodies.len();
    let mut radii = vec![Joints::zeros(robot.dof()); path_q.len() * nb];
    let pair_sweep: Vec<Joints> = pairs
        .iter()
        .map(|&(la, lb)| robot.pair_sweep_m(la, lb))
        .collect();
    // The pairs two joints apart: a point's cell bound where it keeps the self margin
    // ([`super::pair_cells`]).
    let tables: Vec<_> = pairs
        .iter()
        .map(|&(la, lb)| robot.pair_cells.table(la, lb))
        .collect();
    ctx.check_at(Stage::Timing).map_err(ArmError::Stopped)?;
    // Each point's cap: at least the margin plus `POINT_CAP_M`, and above the nearest the
    // arm can be there — the last point's least clearance plus how far the arm and the
    // obstacles can have come nearer since — so that the least is found by the capped query
    // itself, without a second, uncapped one.
    let least_cap_m = options.safety_margin_m.max(0.0) + POINT_CAP_M;
    let obstacle_speed_m_s = scene.max_speed_m_s();
    let mut last: Option<(f64, usize)> = None;
    for (k, (q, t_s)) in path_q.iter().zip(&t).enumerate() {
        ctx.check_at(Stage::ArmCheck).map_err(ArmError::Stopped)?;
        robot.frames(q, &mut frames[..nf]);
        bodies.radii_at(&frames[..nf], &mut radii[k * nb..(k + 1) * nb]);
        let cap_m = last.map_or(least_cap_m, |(c, i)| {
            let came = robot.travel_bound_m(&path_q[i], q) + obstacle_speed_m_s * (t_s - t[i]);
            least_cap_m.max(c + came + 1e-9)
        });
        let c = shapes.clearances_posed_capped(&frames[..nf], scene, *t_s, &mut scratch, cap_m);
        last = Some((c.distance_m, k));
        for (best, now) in per_link.iter_mut().zip(&scratch) {
            if now.distance_m < best.distance_m {
                *best = *now;
            }
        }
        if worst.is_none_or(|(w, _, _)| c.distance_m < w.distance_m) {
            worst = Some((c, *t_s, *q));
        }
        // A pair that the last point's distance, less the most the motion since can have
        // changed it, still keeps the self margin is that far apart here too: the lower bound
        // is kept and no query is made (it keeps the margin, and the check between points
        // needs only a positive bound); so is a pair whose cell's bound keeps it.
        let before = own.len();
        let since = (k > 0).then(|| motion.travel(t[k - 1], *t_s));
        for (p, &(la, lb)) in pairs.iter().enumerate() {
            let chained = since
                .as_ref()
                .map(|travel| own[before - pairs.len() + p] - travel.dot(&pair_sweep[p]));
            own.push(match chained {
                Some(d) if d > 0.0 && d >= robot.self_margin_m => d,
                _ => tables[p]
                    .and_then(|t| t.clear_at(robot, q))
                    .unwrap_or_else(|| {
                        shapes.pair_distance_below(&frames[..nf], la, lb, SELF_EXACT_M)
                    }),
            });
        }
        let nearest_pair = nearest_pair(pairs, &own[before..]);
        if let Some(s) = nearest_pair
            && !self_clear(robot, &s)
        {
            return Err(self_collision(robot, &s, q, *t_s, false));
        }
        clearance.push(c.distance_m);
        env.extend_from_slice(&scratch);
    }
    let collision =
        |c: ArmClearance, t_s: f64, q: Joints| collision_error(robot, options, c, t_s, q);
    let (min_clearance, at, at_q) = worst.unwrap_or((scratch[0], 0.0, q0));
    if !(min_clearance.distance_m >= options.safety_margin_m && min_clearance.distance_m > 0.0) {
        return Err(collision(min_clearance, at, at_q));
    }
    // Between trajectory points: certified contact-free (module docs of `Sweep`).
    let sweep = Sweep {
        robot,
        shapes: &shapes,
        scene,
        motion: &motion,
        margin_m: options.safety_margin_m,
        obstacle_speed_m_s: scene.max_speed_m_s(),
        pair_sweep: &pair_sweep,
        frame_count: nf,
        bodies,
    };
    // The midpoints' tables, one level of the bisection after another.
    let levels = SWEEP_DEPTH as usize + 1;
    let mut mid_radii = vec![Joints::zeros(robot.dof()); levels * nb];
    let mut mid_env = vec![scratch[0]; levels * links];
    let mut mid_own = vec![0.0; levels * pairs.len()];
    let mut query = vec![true; links];
    let mut continuous = min_clearance;
    for i in 1..path_q.len() {
        ctx.check_at(Stage::ArmCheck).map_err(ArmError::Stopped)?;
        let pose = |k: usize| Pose {
            q: path_q[k],
            t_s: t[k],
            env: &env[k * links..(k + 1) * links],
            own: &own[k * pairs.len()..(k + 1) * pairs.len()],
            radii: &radii[k * nb..(k + 1) * nb],
        };
        sweep
            .certify(
                &pose(i - 1),
                &pose(i),
                SWEEP_DEPTH,
                &mut mid_env,
                &mut mid_own,
                &mut mid_radii,
                &mut query,
                &mut continuous,
            )
            .map_err(|hit| match hit {
                Hit::Environment(c, t_s, q) => collision(c, t_s, q),
                Hit::SelfPair(s, t_s, q) => self_collision(robot, &s, &q, t_s, false),
            })?;
    }
    Ok(ArmPlan {
        trajectory: JointTrajectory::from_spline(
            robot.joints.iter().map(|j| j.name.clone()).collect(),
            &motion,
            tcp_pts,
            clearance,
        ),
        min_clearance: continuous,
        per_link,
        replanned: false,
        fallback: None,
        motion,
    })
}

/// Whether a self-clearance keeps the robot's self margin (and is contact-free).
pub(super) fn self_clear(robot: &Robot, s: &SelfClearance) -> bool {
    s.distance_m > 0.0 && s.distance_m >= robot.self_margin_m
}

/// The nearest of the checked `pairs` by their distances `d` (the first of equals; `None`
/// when no pair is checked) — [`ArmShapes::self_clearance`] from distances already known.
fn nearest_pair(pairs: &[(usize, usize)], d: &[f64]) -> Option<SelfClearance> {
    let mut best: Option<SelfClearance> = None;
    for (&(link_a, link_b), &distance_m) in pairs.iter().zip(d) {
        if best.is_none_or(|b| distance_m < b.distance_m) {
            best = Some(SelfClearance {
                distance_m,
                link_a,
                link_b,
            });
        }
    }
    best
}

pub(super) fn self_collision(
    robot: &Robot,
    s: &SelfClearance,
    q: &Joints,
    t_s: f64,
    at_goal: bool,
) -> ArmError {
    ArmError::SelfCollision {
        link_a_index: s.link_a,
        link_b_index: s.link_b,
        q_rad: Box::new(*q),
        link_a: robot.links[s.link_a].name.clone(),
        link_b: robot.links[s.link_b].name.clone(),
        t_s,
        distance_m: s.distance_m,
        margin_m: robot.self_margin_m,
        at_goal,
    }
}

fn collision_error(
    robot: &Robot,
    options: &ArmOptions,
    c: ArmClearance,
    t_s: f64,
    q: Joints,
) -> ArmError {
    ArmError::Collision {
        link: robot.links[c.link].name.clone(),
        nearest: match c.nearest {
            Nearest::Obstacle(j) => format!("obstacle {j}"),
            Nearest::Floor => "the floor".to_owned(),
        },
        t_s,
        clearance_m: c.distance_m,
        margin_m: options.safety_margin_m,
        link_index: c.link,
        obstacle: match c.nearest {
            Nearest::Obstacle(j) => Some(j),
            Nearest::Floor => None,
        },
        q_rad: Box::new(q),
    }
}

/// A trajectory point for the continuous check.
struct Pose<'a> {
    q: Joints,
    t_s: f64,
    /// Link by link ([`ArmShapes::clearances`]' table).
    env: &'a [ArmClearance],
    /// Each checked self pair's distance, in `robot.self_collision.checked`'s order, as a
    /// lower bound: at a trajectory point the last point's bound less the motion since, where
    /// that still keeps the self margin, else queried (exact below [`SELF_EXACT_M`], at least
    /// that above); at a midpoint queried where the piece's pairs were not certified, else
    /// bounded from the piece's ends.
    own: &'a [f64],
    /// Each body's distances from the joints' axes ([`BodySweep::radii_at`]).
    radii: &'a [Joints],
}

/// What the continuous check could not certify.
#[derive(Debug)]
enum Hit {
    Environment(ArmClearance, f64, Joints),
    SelfPair(SelfClearance, f64, Joints),
}

/// The continuous whole-arm check between trajectory points, on the motion a controller
/// replays (the joint spline, [`Spline`]).
///
/// Between two times `t_a` and `t_b`, joint `j` travels at most `T_j` (the spline's largest
/// speed there times the duration, [`Spline::travel`]). So no point of link `l` moves farther
/// than `D_l = Σ_j T_j · R_l,j` ([`Robot::link_sweep_m`]) and no obstacle farther than
/// `D_obs = v_max · Δt`. Link `l`'s clearance anywhere between is at least
/// `max(c_a,l − s·D, c_b,l − (1 − s)·D)` with `D = D_l + D_obs`, whose minimum over `s` is
/// `(c_a,l + c_b,l − D) / 2`; the arm's is at least the least of its links'. A pair of links
/// changes its distance only by the joints that move one of them and not the other, by at
/// most `Σ_j T_j · W_j` ([`Robot::pair_sweep_m`]: the joints that carry both, the base's first
/// among them, change nothing between them), so its distance is bounded the same way.
///
/// Where a link's bound with `R_l,j` does not certify it, its body's pose-bounded rates are
/// tried ([`BodySweep`]: `T_j` bounds each joint's total motion on the spline, which is all
/// they need); whether a midpoint bounds the link from the ends or queries it is still decided
/// by the configuration-free bound, whose halves stay certified.
///
/// Link by link and pair by pair, the bounds are those of the whole arm's (`Σ_j T_j · max_l
/// R_l,j` against the nearest link, twice that between two links) at their tightest: a static
/// plan of the bundled arm over the paper's scene needed 116 midpoint checks between its 26
/// points with those, and needs far fewer with these.
///
/// A piece is certified when its obstacle bound keeps the **safety margin** (the margin holds
/// on the whole motion, not only at the points) and its self bound is positive; otherwise it is
/// split at its midpoint (real queries at the spline's pose there) and both halves are
/// certified, to [`SWEEP_DEPTH`] levels. A piece that cannot be certified is reported as a
/// collision with its bound — conservative, never silently accepted. The smallest certified
/// bound is a lower bound on the clearance over the whole motion (what `min_arm_clearance`
/// reports).
struct Sweep<'a> {
    robot: &'a Robot,
    shapes: &'a ArmShapes,
    scene: &'a Scene,
    motion: &'a Spline,
    margin_m: f64,
    obstacle_speed_m_s: f64,
    /// [`Robot::pair_sweep_m`] of each checked self pair.
    pair_sweep: &'a [Joints],
    frame_count: usize,
    /// The bodies' pose-bounded travels, and each link's body among them.
    bodies: &'a BodySweep,
}

impl Sweep<'_> {
    /// Certifies the motion from `a` to `b`, with `mid_env`, `mid_own` and `mid_radii` the
    /// tables of the midpoints (a level of the bisection each, this one's first) and `query`
    /// the links a midpoint is measured for (scratch, set piece by piece).
    #[allow(clippy::too_many_arguments)]
    fn certify(
        &self,
        a: &Pose,
        b: &Pose,
        depth: u32,
        mid_env: &mut [ArmClearance],
        mid_own: &mut [f64],
        mid_radii: &mut [Joints],
        query: &mut [bool],
        lowest: &mut ArmClearance,
    ) -> Result<(), Hit> {
        let travel = self.motion.travel(a.t_s, b.t_s);
        let moved = |weights: &Joints| travel.dot(weights);
        let obstacles_m = self.obstacle_speed_m_s * (b.t_s - a.t_s).abs();
        // The environment, link by link: the least bound, its link and the nearer end. A link
        // whose bound keeps the margin over the whole piece, and is no lower than the least
        // clearance certified so far (so that it cannot be what the plan reports), is not
        // queried again.
        let mut bound = f64::INFINITY;
        let mut at = (0, a);
        let keeps = |b_l: f64| b_l >= self.margin_m && b_l > 0.0 && b_l >= lowest.distance_m;
        let mut rate = [0.0; super::MAX_DOF];
        for (l, weights) in self.robot.link_sweep_m.iter().enumerate() {
            let (ca, cb) = (a.env[l].distance_m, b.env[l].distance_m);
            let mut b_l = 0.5 * (ca + cb - moved(weights) - obstacles_m);
            // What a midpoint bounds from the ends instead of querying is decided by the
            // configuration-free bound (whose halves it keeps certified); whether the piece
            // is certified as it is, also by the one from where the link's body is at the
            // ends where that is higher (`BodySweep`).
            query[l] = !keeps(b_l);
            if query[l]
                && let Some(i) = self.bodies.body_of_link(l)
                && let (Some(ra), Some(rb)) = (a.radii.get(i), b.radii.get(i))
            {
                let tight = self.bodies.travel_m(weights, &travel, ra, rb, &mut rate);
                b_l = b_l.max(0.5 * (ca + cb - tight - obstacles_m));
            }
            if b_l < bound {
                bound = b_l;
                at = (l, if ca <= cb { a } else { b });
            }
        }
        let nearer_clearance = || at.1.env[at.0];
        // Each self pair.
        let pair_bound = |p: usize| 0.5 * (a.own[p] + b.own[p] - moved(&self.pair_sweep[p]));
        let mut self_bound = f64::INFINITY;
        let mut self_at = 0;
        for p in 0..self.pair_sweep.len() {
            let b_p = pair_bound(p);
            if b_p < self_bound {
                self_bound = b_p;
                self_at = p;
            }
        }
        if bound >= self.margin_m && bound > 0.0 && self_bound > 0.0 {
            if bound < lowest.distance_m {
                *lowest = ArmClearance {
                    distance_m: bound,
                    ..nearer_clearance()
                };
            }
            return Ok(());
        }
        let t_mid = 0.5 * (a.t_s + b.t_s);
        let q = self.motion.position_at(t_mid);
        if depth == 0 {
            if !(bound >= self.margin_m && bound > 0.0) {
                return Err(Hit::Environment(
                    ArmClearance {
                        distance_m: bound,
                        ..nearer_clearance()
                    },
                    t_mid,
                    at.1.q,
                ));
            }
            let (link_a, link_b) = self.robot.self_collision.checked[self_at];
            return Err(Hit::SelfPair(
                SelfClearance {
                    distance_m: self_bound,
                    link_a,
                    link_b,
                },
                t_mid,
                q,
            ));
        }
        let links = a.env.len();
        let pairs = a.own.len();
        let (here_env, deeper_env) = mid_env.split_at_mut(links);
        let (here_own, deeper_own) = mid_own.split_at_mut(pairs);
        let (here_radii, deeper_radii) = mid_radii.split_at_mut(a.radii.len());
        let mut frames = [nalgebra::Isometry3::identity(); super::MAX_FRAMES];
        let frames = &mut frames[..self.frame_count];
        self.robot.frames(&q, frames);
        self.bodies.radii_at(frames, here_radii);
        // What the piece certifies is bounded at the midpoint from the ends, each less the
        // most the motion to or from it can change it: `max(c_a − D_a, c_b − D_b)`. With
        // `D_a + D_b ≤ D` (a half's largest speed is at most the whole's) both halves' bounds
        // are then at least this piece's — certified again, with no query.
        let (to_mid, from_mid) = (
            self.motion.travel(a.t_s, t_mid),
            self.motion.travel(t_mid, b.t_s),
        );
        let (obstacles_to_mid, obstacles_from_mid) = (
            self.obstacle_speed_m_s * (t_mid - a.t_s).abs(),
            self.obstacle_speed_m_s * (b.t_s - t_mid).abs(),
        );
        for (l, weights) in self.robot.link_sweep_m.iter().enumerate() {
            if query[l] {
                continue;
            }
            let da = a.env[l].distance_m - to_mid.dot(weights) - obstacles_to_mid;
            let db = b.env[l].distance_m - from_mid.dot(weights) - obstacles_from_mid;
            here_env[l] = if da >= db {
                ArmClearance {
                    distance_m: da,
                    ..a.env[l]
                }
            } else {
                ArmClearance {
                    distance_m: db,
                    ..b.env[l]
                }
            };
        }
        // The rest is queried at the midpoint (the links the piece leaves uncertified): exact
        // where it would not keep the margin, a lower bound (a link's hull, a body's) beyond,
        // which is all the certification needs.
        if let Some(clearance) = self.shapes.clearances_posed_of(
            frames,
            self.scene,
            t_mid,
            here_env,
            query,
            super::collision::PREDICTION_M,
            self.margin_m,
            f64::NEG_INFINITY,
        ) && !(clearance.distance_m >= self.margin_m && clearance.distance_m > 0.0)
        {
            return Err(Hit::Environment(clearance, t_mid, q));
        }
        for (p, (d, &(la, lb))) in here_own
            .iter_mut()
            .zip(&self.robot.self_collision.checked)
            .enumerate()
        {
            *d = if pair_bound(p) > 0.0 {
                let weights = &self.pair_sweep[p];
                (a.own[p] - to_mid.dot(weights)).max(b.own[p] - from_mid.dot(weights))
            } else {
                self.shapes
                    .pair_distance_below(frames, la, lb, SELF_EXACT_M)
            };
        }
        if let Some(s) = nearest_pair(&self.robot.self_collision.checked, here_own)
            && s.distance_m <= 0.0
        {
            return Err(Hit::SelfPair(s, t_mid, q));
        }
        let mid = Pose {
            q,
            t_s: t_mid,
            env: here_env,
            own: here_own,
            radii: here_radii,
        };
        for (from, to) in [(a, &mid), (&mid, b)] {
            self.certify(
                from,
                to,
                depth - 1,
                deeper_env,
                deeper_own,
                deeper_radii,
                query,
                lowest,
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::collision::tests::scene;
    use super::*;
    use crate::geometry::Obstacle;
    use nalgebra::{Isometry3, Vector3};
    use rand::{Rng, SeedableRng};

    #[test]
    fn no_shape_point_moves_farther_than_the_sweep_bound() {
        let r = Robot::bundled().expect("loads");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut frames_a = [Isometry3::identity(); super::super::MAX_FRAMES];
        let mut frames_b = frames_a;
        let n = r.frame_count();
        for _ in 0..2000 {
            let qa = Joints::from_fn(r.dof(), |_| rng.random_range(-2.0..2.0));
            let qb: Joints = Joints::from_fn(qa.len(), |j| qa[j] + rng.random_range(-0.2..0.2));
            r.frames(&qa, &mut frames_a[..n]);
            r.frames(&qb, &mut frames_b[..n]);
            let bound = r.travel_bound_m(&qa, &qb);
            for link in &r.links {
                for shape in &link.shapes {
                    // The shape's far points: out along the radius in every axis direction,
                    // or a convex piece's vertices.
                    let far: Vec<Point3<f64>> = match shape {
                        super::super::Shape::Capsule { b: p, radius_m, .. }
                        | super::super::Shape::Cylinder { b: p, radius_m, .. }
                        | super::super::Shape::Sphere {
                            center: p,
                            radius_m,
                        } => [Vector3::x(), Vector3::y(), Vector3::z()]
                            .iter()
                            .map(|d| p + d * *radius_m)
                            .collect(),
                        super::super::Shape::Convex { piece, .. } => piece.points.clone(),
                    };
                    for local in far {
                        let moved =
                            (frames_b[link.frame] * local - frames_a[link.frame] * local).norm();
                        assert!(moved <= bound + 1e-12, "{}: {moved} > {bound}", link.name);
                    }
                }
            }
        }
    }

    /// Link by link and pair by pair, on the bundled arm and on two vendors' robots (meshes):
    /// no point of a link moves farther than `Σ_j |Δq_j| R_l,j`, no checked pair's distance
    /// changes by more than `Σ_j |Δq_j| W_j`, and no point of a link is farther from the axis
    /// of a joint beyond it than its reach bound.
    #[test]
    fn links_and_pairs_move_within_their_own_sweep_bounds() {
        let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
        let vendor = |name: &str, urdf: &str| {
            let dir = fixtures.join(name);
            Robot::load_with(
                &dir.join(urdf),
                &crate::robot::LoadOptions::with_package_paths(vec![dir.join("packages")]),
            )
            .expect("the fixture loads")
        };
        let robots = [
            Robot::bundled().expect("loads"),
            vendor("ur5e", "ur5e.urdf"),
            vendor("panda", "panda.urdf"),
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        for r in &robots {
            let n = r.frame_count();
            let mut frames_a = vec![Isometry3::identity(); n];
            let mut frames_b = frames_a.clone();
            let far = |l: usize| -> Vec<Point3<f64>> {
                r.links[l]
                    .shapes
                    .iter()
                    .flat_map(|shape| match shape {
                        super::super::Shape::Capsule { a, b, radius_m }
                        | super::super::Shape::Cylinder { a, b, radius_m } => [a, b]
                            .into_iter()
                            .flat_map(|p| {
                                [Vector3::x(), Vector3::y(), Vector3::z()]
                                    .map(|d| p + d * *radius_m)
                            })
                            .collect::<Vec<_>>(),
                        super::super::Shape::Sphere { center, radius_m } => {
                            [Vector3::x(), Vector3::y(), Vector3::z()]
                                .map(|d| center + d * *radius_m)
                                .to_vec()
                        }
                        super::super::Shape::Convex { piece, .. } => piece.points.clone(),
                    })
                    .collect()
            };
            for _ in 0..300 {
                let qa = Joints::from_fn(r.dof(), |_| rng.random_range(-2.0..2.0));
                let qb = Joints::from_fn(qa.len(), |j| qa[j] + rng.random_range(-0.3..0.3));
                r.frames(&qa, &mut frames_a);
                r.frames(&qb, &mut frames_b);
                let along = |w: &Joints| -> f64 {
                    (0..r.dof()).map(|j| w[j] * (qa[j] - qb[j]).abs()).sum()
                };
                for (l, link) in r.links.iter().enumerate() {
                    let bound = along(&r.link_sweep_m[l]);
                    for p in far(l) {
                        let moved = (frames_b[link.frame] * p - frames_a[link.frame] * p).norm();
                        assert!(moved <= bound + 1e-12, "{}: {moved} > {bound}", link.name);
                    }
                }
                // A pair's distance changes by at most its weights' bound (either link's
                // distance from each joint's axis between them, the smaller).
                let shapes = ArmShapes::new(r);
                for &(la, lb) in &r.self_collision.checked {
                    let bound = along(&r.pair_sweep_m(la, lb));
                    let da = shapes.pair_distance(&frames_a, la, lb);
                    let db = shapes.pair_distance(&frames_b, la, lb);
                    assert!(
                        (da - db).abs() <= bound + 1e-9,
                        "{} – {}: {da} → {db}, bound {bound}",
                        r.links[la].name,
                        r.links[lb].name
                    );
                }
                // The reach bound: no point of a link is farther from the axis of a joint
                // beyond it (through its frame's origin, along its axis turned into the
                // world) than the bound says, in any configuration.
                for (l, link) in r.links.iter().enumerate() {
                    for (k, seg) in r.segments.iter().enumerate() {
                        let Some((axis, j)) = seg.axis else { continue };
                        if k < link.frame {
                            continue;
                        }
                        let o = frames_a[k + 1].translation.vector;
                        let d = frames_a[k + 1].rotation * axis.into_inner();
                        for p in far(l) {
                            let v = (frames_a[link.frame] * p).coords - o;
                            let off = (v - d * v.dot(&d)).norm();
                            assert!(
                                off <= r.link_reach_m[l][j] + 1e-9,
                                "{} from joint {j}'s axis: {off} > {}",
                                link.name,
                                r.link_reach_m[l][j]
                            );
                        }
                    }
                }
            }
        }
    }

    /// The second joint past a link turns with the first only: the link's reach bound from
    /// its axis is the link's farthest distance from it over the first joint's whole turn, to
    /// within the sampling's slack (vendors' meshes) — for two of the Panda's links, less
    /// than half the bound through the first joint's origin plus the offsets between.
    #[test]
    fn a_links_reach_from_the_second_joint_past_it_is_its_farthest_over_the_first_joints_turn() {
        let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
        let mut tighter = Vec::new();
        for (name, urdf) in [("ur5e", "ur5e.urdf"), ("panda", "panda.urdf")] {
            let dir = fixtures.join(name);
            let r = Robot::load_with(
                &dir.join(urdf),
                &crate::robot::LoadOptions::with_package_paths(vec![dir.join("packages")]),
            )
            .expect("the fixture loads");
            let mut frames = vec![Isometry3::identity(); r.frame_count()];
            for (l, link) in r.links.iter().enumerate() {
                let points: Vec<Point3<f64>> = link
                    .shapes
                    .iter()
                    .filter_map(|shape| match shape {
                        super::super::Shape::Convex { piece, .. } => Some(piece.points.clone()),
                        _ => None,
                    })
                    .flatten()
                    .collect();
                let mut joints = r
                    .segments
                    .iter()
                    .enumerate()
                    .skip(link.frame)
                    .filter_map(|(k, s)| s.axis.map(|(axis, j)| (k, axis, j)));
                let (Some((k1, _, j1)), Some((k2, axis2, j2))) = (joints.next(), joints.next())
                else {
                    continue;
                };
                let all_convex = link
                    .shapes
                    .iter()
                    .all(|s| matches!(s, super::super::Shape::Convex { .. }));
                if points.is_empty() || !all_convex {
                    continue;
                }
                let turns = 2000;
                let farthest = (0..turns)
                    .map(|i| {
                        let mut q = Joints::zeros(r.dof());
                        q[j1] = std::f64::consts::TAU * i as f64 / turns as f64;
                        r.frames(&q, &mut frames);
                        let o = frames[k2 + 1].translation.vector;
                        let d = frames[k2 + 1].rotation * axis2.into_inner();
                        points
                            .iter()
                            .map(|p| {
                                let v = (frames[link.frame] * p).coords - o;
                                (v - d * v.dot(&d)).norm()
                            })
                            .fold(0.0, f64::max)
                    })
                    .fold(0.0, f64::max);
                let reach = r.link_reach_m[l][j2];
                let radius = r.link_reach_m[l][j1];
                let slack = radius * std::f64::consts::PI * (1.0 / 360.0 + 1.0 / turns as f64);
                assert!(
                    farthest <= reach + 1e-9 && reach <= farthest + slack + 1e-9,
                    "{name} {}: reach {reach}, farthest {farthest} (slack {slack})",
                    link.name
                );
                // The bound through the first joint's origin and the offsets since.
                r.frames(&Joints::zeros(r.dof()), &mut frames);
                let o1 = Point3::from(frames[k1 + 1].translation.vector);
                let through = points
                    .iter()
                    .map(|p| (frames[link.frame] * p - o1).norm())
                    .fold(0.0, f64::max)
                    + (k1 + 1..=k2)
                        .map(|k| r.segments[k].origin.translation.vector.norm())
                        .sum::<f64>();
                tighter.push((format!("{name} {}", link.name), reach / through));
            }
        }
        // Never looser (the lesser of the two), and on the Panda's first links less than half.
        assert!(
            tighter.iter().all(|(_, ratio)| *ratio <= 1.0 + 1e-9)
                && tighter.iter().filter(|(_, ratio)| *ratio < 0.5).count() >= 2,
            "{tighter:?}"
        );
    }

    /// Whatever the motion and the obstacles, a motion the check accepts keeps its reported
    /// lower bound, the margin and the self margin at every instant (sampled 64 times between
    /// each two points, far finer than the bisection stops), static and moving spheres alike.
    #[test]
    fn an_accepted_motion_keeps_its_bound_everywhere_between_its_points() {
        let r = Robot::bundled().expect("loads");
        let shapes = ArmShapes::new(&r);
        let mut scratch = ArmShapes::scratch(&r);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let options = ArmOptions {
            safety_margin_m: 0.005,
            ..ArmOptions::default()
        };
        let mut accepted = 0;
        for case in 0..300 {
            let home = r.home();
            let knots = rng.random_range(2..6);
            let q: Vec<Joints> = (0..knots)
                .map(|_| Joints::from_fn(r.dof(), |j| home[j] + rng.random_range(-0.6..0.6)))
                .collect();
            let t: Vec<f64> = (0..knots).map(|k| k as f64 * 0.8).collect();
            let tcp = vec![Point3::origin(); knots];
            let obstacles = (0..rng.random_range(2..9))
                .map(|_| {
                    let c = Point3::new(
                        rng.random_range(-0.6..0.6),
                        rng.random_range(-0.6..0.6),
                        rng.random_range(0.1..1.0),
                    );
                    let radius = rng.random_range(0.02..0.08);
                    if rng.random_bool(0.5) {
                        Obstacle::fixed(c, radius)
                    } else {
                        let v = Vector3::new(rng.random_range(-0.3..0.3), 0.0, 0.0);
                        Obstacle::sphere(
                            radius,
                            crate::geometry::Motion::ConstantVelocity {
                                start: c,
                                velocity_m_s: v,
                            },
                        )
                    }
                })
                .collect();
            let s = scene(obstacles);
            let ctx = PlanContext::default();
            let Ok(plan) = checked_motion(&r, &s, &q, &t, &tcp, false, &options, &ctx) else {
                continue;
            };
            accepted += 1;
            let times = plan.motion.times().to_vec();
            // Each point's reported clearance is exact (its links measured only to a cap), and
            // each link's least over the points is exact below the margin plus the cap (the
            // bundled arm's links are single shapes: no hull stands for one).
            let jt = &plan.trajectory;
            let mut exact_link = vec![f64::INFINITY; r.links.len()];
            for ((qk, at), reported) in jt.positions_rad.iter().zip(&jt.t_s).zip(&jt.clearance_m) {
                let c = shapes.clearances(&r, qk, &s, *at, &mut scratch).distance_m;
                assert!(
                    (c - reported).abs() < 1e-12,
                    "case {case}: {reported} for {c}"
                );
                for (e, now) in exact_link.iter_mut().zip(&scratch) {
                    *e = e.min(now.distance_m);
                }
            }
            let cap = options.safety_margin_m + POINT_CAP_M;
            for (l, (got, e)) in plan.per_link.iter().zip(&exact_link).enumerate() {
                assert!(got.distance_m <= e + 1e-12, "case {case}: link {l}");
                if *e < cap {
                    assert!((got.distance_m - e).abs() < 1e-12, "case {case}: link {l}");
                }
            }
            for w in times.windows(2) {
                for k in 0..=64 {
                    let at = w[0] + (w[1] - w[0]) * k as f64 / 64.0;
                    let qk = plan.motion.at(at).q;
                    let c = shapes.clearances(&r, &qk, &s, at, &mut scratch).distance_m;
                    assert!(
                        c >= plan.min_clearance.distance_m - 1e-9 && c >= options.safety_margin_m,
                        "case {case}: {c} m at {at} s under the bound {} m",
                        plan.min_clearance.distance_m
                    );
                    if let Some(own) = shapes.self_clearance(&r, &qk) {
                        assert!(own.distance_m > 0.0, "case {case}: self {own:?} at {at} s");
                    }
                }
            }
        }
        assert!(
            accepted >= 20,
            "only {accepted} of 300 random motions were accepted"
        );
    }

    #[test]
    fn a_collision_between_two_clear_samples_is_caught() {
        let r = Robot::bundled().expect("loads");
        let shapes = ArmShapes::new(&r);
        // Home: the forearm reaches out along +x. Turning J1 from −30° to +30° sweeps it through
        // a sphere at azimuth 0 that neither end pose touches.
        let a_q = Joints::from([
            -std::f64::consts::FRAC_PI_6,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.0,
        ]);
        let b_q = Joints::from([
            std::f64::consts::FRAC_PI_6,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.0,
        ]);
        let s = scene(vec![Obstacle::fixed(Point3::new(0.2, 0.0, 0.66), 0.03)]);
        let a = tables(&r, &shapes, &s, &a_q, 0.0);
        let b = tables(&r, &shapes, &s, &b_q, 1.0);
        assert!(a.2.distance_m > 0.0 && b.2.distance_m > 0.0);
        let mid_q: Joints = Joints::from_fn(a_q.len(), |j| 0.5 * (a_q[j] + b_q[j]));
        assert!(tables(&r, &shapes, &s, &mid_q, 0.5).2.distance_m < 0.0);
        // The replayed motion between the two poses (its midpoint is their mean).
        let motion = Spline::through(&[a_q, b_q], &[0.0, 1.0]);
        let bodies = &*r.body_sweep;
        let radii = |q: &Joints| {
            let mut frames = vec![Isometry3::identity(); r.frame_count()];
            r.frames(q, &mut frames);
            let mut out = vec![Joints::zeros(r.dof()); bodies.len()];
            bodies.radii_at(&frames, &mut out);
            out
        };
        let (radii_a, radii_b) = (radii(&a_q), radii(&b_q));
        type Tables = (Vec<ArmClearance>, Vec<f64>, ArmClearance);
        fn pose<'a>(q: Joints, t_s: f64, tables: &'a Tables, radii: &'a [Joints]) -> Pose<'a> {
            Pose {
                q,
                t_s,
                env: &tables.0,
                own: &tables.1,
                radii,
            }
        }
        let pair_sweep: Vec<Joints> = r
            .self_collision
            .checked
            .iter()
            .map(|&(la, lb)| r.pair_sweep_m(la, lb))
            .collect();
        let sweep = Sweep {
            robot: &r,
            shapes: &shapes,
            scene: &s,
            motion: &motion,
            margin_m: 0.0,
            obstacle_speed_m_s: 0.0,
            pair_sweep: &pair_sweep,
            frame_count: r.frame_count(),
            bodies,
        };
        let levels = SWEEP_DEPTH as usize + 1;
        let mut mid_env = vec![a.0[0]; levels * a.0.len()];
        let mut mid_own = vec![0.0; levels * a.1.len()];
        let mut mid_radii = vec![Joints::zeros(r.dof()); levels * bodies.len()];
        let mut lowest = a.2;
        let hit = sweep.certify(
            &pose(a_q, 0.0, &a, &radii_a),
            &pose(b_q, 1.0, &b, &radii_b),
            SWEEP_DEPTH,
            &mut mid_env,
            &mut mid_own,
            &mut mid_radii,
            &mut vec![true; a.0.len()],
            &mut lowest,
        );
        assert!(
            matches!(hit, Err(Hit::Environment(c, _, _)) if c.distance_m <= 0.0),
            "{hit:?}"
        );
        // Without the sphere the same sweep is certified.
        let free = scene(vec![]);
        let sweep = Sweep {
            scene: &free,
            ..sweep
        };
        let a = tables(&r, &shapes, &free, &a_q, 0.0);
        let b = tables(&r, &shapes, &free, &b_q, 1.0);
        let mut lowest = a.2;
        assert!(
            sweep
                .certify(
                    &pose(a_q, 0.0, &a, &radii_a),
                    &pose(b_q, 1.0, &b, &radii_b),
                    SWEEP_DEPTH,
                    &mut mid_env,
                    &mut mid_own,
                    &mut mid_radii,
                    &mut vec![true; a.0.len()],
                    &mut lowest,
                )
                .is_ok()
        );
        // The certified lower bound is below both end clearances and positive.
        assert!(lowest.distance_m > 0.0 && lowest.distance_m <= a.2.distance_m);
    }

    /// A pose's link-by-link clearances, its self pairs' distances and the arm's clearance.
    fn tables(
        r: &Robot,
        shapes: &ArmShapes,
        s: &Scene,
        q: &Joints,
        t_s: f64,
    ) -> (Vec<ArmClearance>, Vec<f64>, ArmClearance) {
        let mut per_link = ArmShapes::scratch(r);
        let c = shapes.clearances(r, q, s, t_s, &mut per_link);
        let mut frames = vec![nalgebra::Isometry3::identity(); r.frame_count()];
        r.frames(q, &mut frames);
        let own = r
            .self_collision
            .checked
            .iter()
            .map(|&(la, lb)| shapes.pair_distance_below(&frames, la, lb, SELF_EXACT_M))
            .collect();
        (per_link, own, c)
    }
}
