//! The joint-space fallback: RRT-Connect (Kuffner & LaValle 2000) in the arm's configuration
//! space, every pose and every edge checked whole-arm (obstacles, floor, self) with the robot's
//! real geometry.
//!
//! Not in the paper: its planners plan the tool tip, and the arm follows by IK with the tool
//! orientation kept. When that cannot work — a forearm in the way of every tip path, an
//! orientation that cannot be kept between start and goal — the arm can still move in joint
//! space. The orientation then holds at the start and the goal only, which the response says
//! (`fallback`).
//!
//! **Metric.** The distance between two configurations is the bound on how far any point of
//! the arm moves between them along the joint-space segment, `D = Σ_j R_j |Δq_j|` with `R_j`
//! the farthest collision geometry from joint `j`'s axis ([`Robot::sweep_radius_m`]), in
//! metres. Trees grow by at most [`JointSpaceParams::step_m`] of it.
//!
//! **Edges** are certified, not sampled: body by body (the links of one frame), with
//! clearances `c_a`, `c_b` at the ends and the body's own travel bound
//! `D_f = Σ_j R_f,j |Δq_j|` ([`Robot::link_sweep_m`]: the shoulder moves far less than the
//! gripper), the body's clearance anywhere on the segment is at least `(c_a + c_b − D_f) / 2`.
//! Where that does not certify the body, `R_f,j` is bounded by where the body is at the
//! segment's ends ([`BodySweep`]: a folded arm's gripper is much nearer the shoulder's axes
//! than the arm's reach) and the bound tried again.
//! Self pair by self pair, with distances `s_a`, `s_b` at the ends, the pair's distance is at
//! least `(s_a + s_b − D_p) / 2` with `D_p = Σ_j W_p,j |Δq_j|` ([`Robot::pair_sweep_m`]: only
//! the joints that move one link of the pair and not the other change its distance; the
//! whole arm's `(min s_a + min s_b − 2D) / 2` is tried first, and where `D_p` fails, each
//! `W_p,j` at most the moved link's body's pose-bounded rate). A segment whose bounds do not
//! keep the margin for every body and a positive distance for every pair is split at its
//! midpoint, to [`EDGE_DEPTH`] levels, and refused beyond. At a midpoint only what the piece's
//! bounds leave uncertified is queried — the obstacles, or one pair — and the rest bounded
//! from the ends (`max(c_a, c_b) − D / 2`, which keeps it certified on both halves). A pose's
//! clearances are lower bounds: exact where below what the pose must keep (the margin, plus
//! the extra margin at a node, [`EXACT_BAND_M`] beyond), at most [`CLEARANCE_CAP_M`] beyond the
//! margin (obstacles beyond it are never measured exactly, most of a cluttered cell's), and in
//! between a link of several convex pieces may be bounded by the hull of all of them — one
//! query instead of one per piece (a gripper's fingers are thirteen each), while whether a
//! pose is accepted is still decided exactly.
//!
//! Ours, measured on MotionBenchMaker (3 problems per family, 21 per robot, callgrind): the
//! pose-bounded rates took a quarter to a third of the midpoints away (Panda 49,000 → 36,400)
//! and 3.6 % of the UR5's plan instructions (the radii cost a distance per body and joint at
//! every pose; the Panda, whose queries are cheaper, broke even). Worked out only where the
//! configuration-free bound fails and from one sphere per body: with every piece's bounds
//! and every link's sphere, both robots were slower (UR5 +2 %, Panda +8 %).
//!
//! Ours, measured on MotionBenchMaker's UR5 (3 problems per family, 21): the hulls cut the
//! median plan from 79 to 69 ms, with the same pose checks to within 1 %; the links of the
//! gripper had taken 80 % of the exact piece queries. The same hull bound between two links'
//! self pairs made it slower (the near pairs are near as hulls too), so pairs keep their
//! pieces' bounds.
//!
//! Ours, measured on MotionBenchMaker's UR5 cage: with the whole arm's self bound, 91 % of the
//! splits were asked for by one pair — the base and the upper arm, 6 mm apart in every pose,
//! whose distance only the first two joints change while the whole arm's bound charged it
//! twice the gripper's travel — and a plan took 92,000 pose checks; pair by pair it takes
//! 13,000, and a midpoint queries only that pair.
//!
//! **Pairs two joints apart** (the base and the upper arm across the shoulder's two joints,
//! the forearm and the second wrist link) are bounded by cells of those two joints' angles
//! ([`crate::robot::pair_cells`]): a pose by its cell's bound, a piece by the bounds of every
//! cell its line crosses in those two joints, however far the others move — tried after the
//! travel bounds fail, and queried exactly only where a cell's bound is not above zero and the
//! self margin. Ours, measured on MotionBenchMaker's UR5 (21 problems, callgrind): the pairs'
//! exact queries 1.79 → 0.65 G instructions, the plans 5.05 → 4.46 G with the cells worked out
//! as the plans first ask for them (32 a turn; 24 gave 4.41 G but queried the pairs more,
//! 0.83 G, which no warm table takes back; 64 gave 5.40 G, the cells' first computation
//! eating the gain).
//!
//! Ours: the whole-arm bound `(min c_a + min c_b − D) / 2` with one `D` for the whole arm, as
//! before, certified the same edges only after many more splits in a cluttered cell (a
//! MotionBenchMaker shelf: seconds instead of tens of milliseconds).
//!
//! **Caps.** At most [`JointSpaceParams::max_samples`] samples, [`JointSpaceParams::shortcuts`]
//! shortcut attempts; the context's deadline is checked before every pose check — one edge may
//! take up to 2¹¹ of them, and with meshes and a 7-joint self-collision matrix one pose check
//! can take a tenth of a millisecond, so checking between samples only let a 50 ms search run
//! for seconds. Deterministic: samples come from `ChaCha8Rng` seeded with the context's seed
//! (a search cut by its deadline fails, whatever it had found).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::geometry::Scene;
use crate::plan::{PlanContext, PlanError};
use std::rc::Rc;

use nalgebra::Isometry3;

use crate::robot::body_sweep::BodySweep;
use crate::robot::collision::{ArmClearance, ArmShapes, PREDICTION_M, SELF_EXACT_M};
use crate::robot::pair_cells::PairTable;
use crate::robot::{Joints, MAX_DOF, MAX_FRAMES, Robot};

/// Bisection depth of an edge check (a segment is split into at most 2¹⁰ pieces).
pub const EDGE_DEPTH: u32 = 10;

/// Beyond the margin, a pose's clearances are exact up to this (m) and reported as it above.
pub const CLEARANCE_CAP_M: f64 = 0.05;

/// How far beyond what a pose must keep its clearances are still exact (m); beyond that a
/// link of several convex pieces may be answered by the hull of them all
/// ([`ArmShapes::clearances_capped_unless`]).
pub const EXACT_BAND_M: f64 = 0.0;

/// Parameters of the joint-space planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointSpaceParams {
    /// Most random samples. Default 4000.
    pub max_samples: usize,
    /// Largest extension of a tree, as the arm-travel bound `D` (m). Default 0.8. On
    /// MotionBenchMaker's UR5, 21 problems, before the pose checks stopped early: median plan
    /// 619 ms at 0.1, 503 at 0.2, 534 at 0.4, the slowest 2,325 / 1,984 / 796 ms. With them and
    /// the links' hulls: median 70 / 61 / 43 / 37 ms at 0.2 / 0.4 / 0.8 / 1.6, p95 723 / 193 /
    /// 133 / 142 ms, the slowest 862 / 207 / 287 / 691 ms (the same 21 solved; pose checks
    /// 121k / 67k / 49k / 60k in all). A refused long step does not try a shorter one: that
    /// made both robots slower (UR5 median 43 → 49 ms, Panda's box family 13 → 16 ms).
    pub step_m: f64,
    /// Shortcut attempts on the found path. Default 200.
    pub shortcuts: usize,
    /// Clearance the trees' nodes keep beyond the safety margin (m), so that the timed motion
    /// through the path's points — checked again exactly — has room; the ends and the points
    /// between nodes keep the margin. Default 0.002.
    pub extra_margin_m: f64,
}

impl Default for JointSpaceParams {
    fn default() -> Self {
        Self {
            max_samples: 4000,
            step_m: 0.8,
            shortcuts: 200,
            extra_margin_m: 0.002,
        }
    }
}

/// Why no joint-space path was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JointSpaceError {
    #[error(
        "the {which} configuration is not clear of the obstacles, the floor or the robot itself"
    )]
    Blocked { which: &'static str },
    #[error("no joint-space path after {samples} samples")]
    NoPath { samples: usize },
    #[error(transparent)]
    Stopped(PlanError),
}

/// A pose's clearances: to the obstacles and floor (the least, and each body's: the links of
/// one frame), and to the robot itself (the least, and each checked pair's).
#[derive(Debug, Clone)]
struct Clear {
    env_m: f64,
    by_frame: [f64; MAX_FRAMES],
    self_m: f64,
    /// Each checked self pair's distance, in `robot.self_collision.checked`'s order: exact
    /// below [`SELF_EXACT_M`], a lower bound of at least that above. Shared by the tree node
    /// and the pieces that end at it.
    own: Rc<[f64]>,
    /// Each body's distances from the joints' axes ([`BodySweep::radii_at`], in its order):
    /// upper bounds, for the pose-dependent travel bounds of the pieces that end here.
    radii: Rc<[Joints]>,
}

/// A piece of a segment being certified: its joints' travels and the arm-travel bound (body
/// by body, [`Checker::piece`] leaves the rest in the checker's tables).
struct Piece {
    a: Joints,
    b: Joints,
    travel: Joints,
    d: f64,
}

/// The whole-arm validity checks of a static scene.
struct Checker<'a> {
    robot: &'a Robot,
    shapes: &'a ArmShapes,
    scene: &'a Scene,
    margin_m: f64,
    /// Kept beyond the margin by tree nodes (not by the ends, which the caller checked at the
    /// margin, nor by the points between nodes).
    extra_margin_m: f64,
    scratch: Vec<ArmClearance>,
    /// The bodies (the links with shapes on one frame) and their travel bounds.
    bodies: &'a BodySweep,
    /// [`Robot::pair_sweep_m`] of each checked self pair (`robot.self_collision.checked`).
    pair_sweep: Vec<Joints>,
    /// For each checked self pair, the body of the link its joints move (the one farther
    /// along the chain: every joint that moves one link of the pair and not the other moves
    /// that one), whose rates bound the pair's; `None` where the joints move different ones.
    pair_moved: Vec<Option<usize>>,
    /// For each checked self pair two joints apart, its cells ([`PairTable`]).
    pair_tables: Vec<Option<&'a PairTable>>,
    /// Scratch for a pose's radii.
    radii: Vec<Joints>,
    /// On the piece being certified ([`Checker::piece`]): each checked pair's change bound,
    /// each body's travel bound and its joints' rates ([`BodySweep::travel_m`]).
    pair_change: Vec<f64>,
    body_m: Vec<f64>,
    rates: Vec<[f64; MAX_DOF]>,
    /// The pieces of the segment [`Checker::edge`] is certifying (kept for its buffer).
    pieces: std::collections::VecDeque<(Joints, Clear, Joints, Clear, u32)>,
    /// Whose deadline (or cancellation) stops the checks.
    ctx: Option<&'a PlanContext>,
    /// Obstacle queries made (a pose's clearances from the scene and the floor, whole or for
    /// the bodies a midpoint leaves uncertified).
    env_queries: usize,
    /// Which links a midpoint queries (scratch, one entry per link).
    query: Vec<bool>,
    /// Why the checks stopped: from then on every pose is refused.
    stopped: Option<PlanError>,
    /// The link that refused the last refused pose: the next pose's query starts there.
    refusing_link: usize,
}

impl<'a> Checker<'a> {
    fn new(
        robot: &'a Robot,
        scene: &'a Scene,
        margin_m: f64,
        extra_margin_m: f64,
        ctx: Option<&'a PlanContext>,
    ) -> Self {
        let bodies = &*robot.body_sweep;
        let n_bodies = bodies.len();
        let pair_moved = robot
            .self_collision
            .checked
            .iter()
            .map(|&(la, lb)| {
                let moved = (0..robot.dof()).filter_map(|j| {
                    match (
                        robot.link_sweep_m[la][j] > 0.0,
                        robot.link_sweep_m[lb][j] > 0.0,
                    ) {
                        (true, false) => Some(la),
                        (false, true) => Some(lb),
                        _ => None,
                    }
                });
                let mut moved = moved.map(|l| bodies.body_of_link(l));
                let first = moved.next().flatten();
                moved.all(|b| b == first).then_some(first).flatten()
            })
            .collect();
        let pair_sweep: Vec<Joints> = robot
            .self_collision
            .checked
            .iter()
            .map(|&(la, lb)| robot.pair_sweep_m(la, lb))
            .collect();
        let pair_tables = robot
            .self_collision
            .checked
            .iter()
            .map(|&(la, lb)| robot.pair_cells.table(la, lb))
            .collect();
        Checker {
            robot,
            shapes: &robot.collision,
            scene,
            margin_m,
            extra_margin_m,
            scratch: ArmShapes::scratch(robot),
            bodies,
            pair_change: vec![0.0; pair_sweep.len()],
            body_m: vec![0.0; n_bodies],
            rates: vec![[0.0; MAX_DOF]; n_bodies],
            radii: vec![Joints::zeros(robot.dof()); n_bodies],
            pair_sweep,
            pair_moved,
            pair_tables,
            pieces: std::collections::VecDeque::new(),
            ctx,
            env_queries: 0,
            query: vec![false; robot.links.len()],
            stopped: None,
            refusing_link: 0,
        }
    }

    /// The pose's clearances if it keeps the margin plus the extra margin (a tree node).
    fn node(&mut self, q: &Joints) -> Option<Clear> {
        self.pose(q)
            .filter(|c| c.env_m >= self.margin_m + self.extra_margin_m)
    }

    /// The pose's clearances if it keeps the margin (and the robot's self margin).
    /// Whether the checks have stopped (the context's deadline passed or it was cancelled,
    /// now or before): from then on every pose is refused.
    fn halted(&mut self) -> bool {
        if self.stopped.is_none()
            && let Some(Err(e)) = self.ctx.map(PlanContext::check)
        {
            self.stopped = Some(e);
        }
        self.stopped.is_some()
    }

    fn pose(&mut self, q: &Joints) -> Option<Clear> {
        if self.halted() {
            return None;
        }
        if !self.robot.within_limits(q) {
            return None;
        }
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        let n = self.robot.frame_count().min(MAX_FRAMES);
        self.robot.frames(q, &mut frames[..n]);
        let (env_m, by_frame) = self.env_at(&frames[..n])?;
        let own: Rc<[f64]> = self
            .robot
            .self_collision
            .checked
            .iter()
            .zip(&self.pair_tables)
            .map(|(&(la, lb), table)| {
                table
                    .and_then(|t| t.clear_at(self.robot, q))
                    .unwrap_or_else(|| {
                        self.shapes
                            .pair_distance_below(&frames[..n], la, lb, SELF_EXACT_M)
                    })
            })
            .collect();
        let self_m = own.iter().copied().fold(PREDICTION_M, f64::min);
        if !(self_m > 0.0 && self_m >= self.robot.self_margin_m) {
            return None;
        }
        Some(Clear {
            env_m,
            by_frame,
            self_m,
            own,
            radii: self.radii_at(&frames[..n]),
        })
    }

    /// Each body's radii at the pose of `frames` ([`BodySweep::radii_at`]).
    fn radii_at(&mut self, frames: &[Isometry3<f64>]) -> Rc<[Joints]> {
        self.bodies.radii_at(frames, &mut self.radii);
        Rc::from(&self.radii[..])
    }

    /// The piece from `a` to `b`: its travels and arm-travel bound. The bodies' and the
    /// pairs' bounds on it are worked out when first asked for ([`Checker::body_travel_m`],
    /// [`Checker::pair_change_m`]).
    fn piece(&mut self, a: &Joints, b: &Joints) -> Piece {
        self.body_m.fill(f64::NAN);
        self.pair_change.fill(f64::NAN);
        Piece {
            a: *a,
            b: *b,
            travel: a.zip_map(b, |x, y| (y - x).abs()),
            d: self.robot.travel_bound_m(a, b),
        }
    }

    /// Body `i`'s travel bound on the piece ([`BodySweep::travel_m`], from the radii at its
    /// ends), and its joints' rates into `rates[i]`.
    fn body_travel_m(&mut self, i: usize, piece: &Piece, ca: &Clear, cb: &Clear) -> f64 {
        if self.body_m[i].is_nan() {
            let bodies = &self.bodies;
            self.body_m[i] = bodies.travel_m(
                bodies.sweep(i),
                &piece.travel,
                &ca.radii[i],
                &cb.radii[i],
                &mut self.rates[i],
            );
        }
        self.body_m[i]
    }

    /// How much self pair `p`'s distance can change along the piece: each joint that moves
    /// one of its links and not the other at the pair's weight ([`Robot::pair_sweep_m`]), or
    /// at the moved link's body's rate where that is less ([`BodySweep`]).
    fn pair_change_m(&mut self, p: usize, piece: &Piece, ca: &Clear, cb: &Clear) -> f64 {
        if self.pair_change[p].is_nan() {
            self.pair_change[p] = match self.pair_moved[p] {
                Some(i) => {
                    self.body_travel_m(i, piece, ca, cb);
                    // Zipped slices, not indices: no bounds checks (a midpoint asks every pair).
                    piece
                        .travel
                        .iter()
                        .zip(self.pair_sweep[p].iter())
                        .zip(self.rates[i].iter())
                        .map(|((t, w), r)| t * w.min(*r))
                        .sum()
                }
                None => piece.travel.dot(&self.pair_sweep[p]),
            };
        }
        self.pair_change[p]
    }

    /// Whether the joint-space segment between two checked poses is certified clear (module
    /// docs). The pieces are taken coarsest first (breadth first: the midpoint, then the
    /// quarter points, ...), so that a segment through an obstacle is refused after a few
    /// pose checks instead of after certifying everything on one side of it first (shortcut
    /// attempts across a cluttered cell are mostly such segments: 18 times fewer pose checks
    /// on a MotionBenchMaker box problem). The same segments are certified either way.
    fn edge(&mut self, a: &Joints, ca: &Clear, b: &Joints, cb: &Clear, depth: u32) -> bool {
        let mut pieces = std::mem::take(&mut self.pieces);
        pieces.clear();
        pieces.push_back((*a, ca.clone(), *b, cb.clone(), depth));
        let certified = loop {
            let Some((a, ca, b, cb, depth)) = pieces.pop_front() else {
                break true;
            };
            // The piece's joint travels and travel bounds, for its bounds and its midpoint's.
            let piece = self.piece(&a, &b);
            if self.piece_clear(&piece, &ca, &cb) {
                continue;
            }
            if depth == 0 {
                break false;
            }
            let mid: Joints = Joints::from_fn(a.len(), |j| 0.5 * (a[j] + b[j]));
            match self.midpoint(&piece, &ca, &cb, &mid) {
                Some(cm) => {
                    pieces.push_back((a, ca, mid, cm.clone(), depth - 1));
                    pieces.push_back((mid, cm, b, cb, depth - 1));
                }
                None => break false,
            }
        };
        self.pieces = pieces;
        certified
    }

    /// Whether the bounds of the module docs certify a piece as it is: its ends' clearances
    /// `ca`, `cb`, its joints' travels and its arm-travel bound.
    fn piece_clear(&mut self, piece: &Piece, ca: &Clear, cb: &Clear) -> bool {
        // The whole arm's self bound first (both links moving by `d`), then pair by pair.
        let self_ok = (ca.self_m + cb.self_m - 2.0 * piece.d) / 2.0 > 0.0
            || (0..self.pair_sweep.len()).all(|p| self.pair_certified(p, piece, ca, cb));
        self_ok && self.env_certified(piece, ca, cb)
    }

    /// Whether the obstacle bound keeps the margin on the piece between ends of clearances
    /// `ca` and `cb`: the whole arm's, or body by body (each body's configuration-free bound
    /// first, then its pose-dependent one).
    fn env_certified(&mut self, piece: &Piece, ca: &Clear, cb: &Clear) -> bool {
        if (ca.env_m + cb.env_m - piece.d) / 2.0 >= self.margin_m {
            return true;
        }
        (0..self.bodies.len()).all(|i| {
            let f = self.bodies.frame(i);
            let ends = ca.by_frame[f] + cb.by_frame[f];
            (ends - piece.travel.dot(self.bodies.sweep(i))) / 2.0 >= self.margin_m
                || (ends - self.body_travel_m(i, piece, ca, cb)) / 2.0 >= self.margin_m
        })
    }

    /// Whether self pair `p`'s bound stays positive on the piece (its configuration-free
    /// bound first, then [`Checker::pair_change_m`]).
    fn pair_certified(&mut self, p: usize, piece: &Piece, ca: &Clear, cb: &Clear) -> bool {
        let ends = ca.own[p] + cb.own[p];
        (ends - piece.travel.dot(&self.pair_sweep[p])) / 2.0 > 0.0
            || (ends - self.pair_change_m(p, piece, ca, cb)) / 2.0 > 0.0
            || self.pair_tables[p].is_some_and(|t| t.clear_along(self.robot, &piece.a, &piece.b))
    }

    /// The clearances at `mid`, the midpoint of a piece (joint travels `travel`, arm-travel
    /// bound `d`, ends' clearances `ca`, `cb`) that [`Checker::piece_clear`] did not certify: what the piece's bounds do certify — the obstacles, a self pair — is
    /// bounded from the ends instead of queried (`max(c_a, c_b) − D / 2`: the midpoint is at
    /// most half the piece's travel `D` from either end), which keeps it certified on both
    /// halves (`c_a + (c_b − D/2) − D/2 ≥ c_a + c_b − D`); the rest is queried as
    /// [`Checker::pose`] does — body by body for the obstacles: where the whole arm's bound
    /// fails, a body (the links of one frame) whose own bound holds is bounded too, and only
    /// the other bodies' links are queried. `None` when a queried part does not keep the margin (the
    /// obstacles') or the self margin. The midpoint of two configurations within the limits is
    /// within them.
    fn midpoint(&mut self, piece: &Piece, ca: &Clear, cb: &Clear, mid: &Joints) -> Option<Clear> {
        if self.halted() {
            return None;
        }
        let cap = self.margin_m + CLEARANCE_CAP_M;
        // Every midpoint queries something (what certified everything was not split).
        let n = self.robot.frame_count().min(MAX_FRAMES);
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        self.robot.frames(mid, &mut frames[..n]);
        let frames = &frames[..n];
        // Body by body: a body the piece certifies is bounded from the ends; only the others'
        // links are queried (none where the whole arm's bound certifies the piece).
        let whole = self.env_certified(piece, ca, cb);
        let mut by_frame = [cap; MAX_FRAMES];
        let mut certified = [false; MAX_FRAMES];
        for i in 0..self.bodies.len() {
            let (f, moved) = (self.bodies.frame(i), self.body_travel_m(i, piece, ca, cb));
            if whole || (ca.by_frame[f] + cb.by_frame[f] - moved) / 2.0 >= self.margin_m {
                certified[f] = true;
                by_frame[f] = ca.by_frame[f].max(cb.by_frame[f]) - moved / 2.0;
            }
        }
        let env_m = if whole {
            let least = (0..self.bodies.len())
                .map(|i| by_frame[self.bodies.frame(i)])
                .fold(f64::INFINITY, f64::min);
            least.max(ca.env_m.max(cb.env_m) - piece.d / 2.0)
        } else {
            for (q, link) in self.query.iter_mut().zip(&self.robot.links) {
                *q = certified.get(link.frame).is_none_or(|c| !c);
            }
            self.env_queries += 1;
            let exact_below_m = self.exact_below_m();
            if let Some(c) = self.shapes.clearances_posed_of(
                frames,
                self.scene,
                0.0,
                &mut self.scratch,
                &self.query,
                cap,
                exact_below_m,
                self.margin_m,
            ) && c.distance_m < self.margin_m
            {
                return None;
            }
            for ((c, q), link) in self.scratch.iter().zip(&self.query).zip(&self.robot.links) {
                if *q && let Some(f) = by_frame.get_mut(link.frame) {
                    *f = f.min(c.distance_m);
                }
            }
            (0..self.bodies.len())
                .map(|i| by_frame[self.bodies.frame(i)])
                .fold(cap, f64::min)
        };
        let mut own = Vec::with_capacity(self.pair_sweep.len());
        for (p, &(la, lb)) in self.robot.self_collision.checked.iter().enumerate() {
            let change = self.pair_change_m(p, piece, ca, cb);
            if (ca.own[p] + cb.own[p] - change) / 2.0 > 0.0 {
                own.push(ca.own[p].max(cb.own[p]) - change / 2.0);
                continue;
            }
            if let Some(m) = self.pair_tables[p].and_then(|t| t.clear_at(self.robot, mid)) {
                own.push(m);
                continue;
            }
            let s = self
                .shapes
                .pair_distance_below(frames, la, lb, SELF_EXACT_M);
            if s <= 0.0 || s < self.robot.self_margin_m {
                return None;
            }
            own.push(s);
        }
        Some(Clear {
            env_m,
            by_frame,
            self_m: own.iter().copied().fold(PREDICTION_M, f64::min),
            own: own.into(),
            radii: self.radii_at(frames),
        })
    }

    /// Below this, a pose's clearances are exact; at or above it they may be lower bounds (a
    /// link of several pieces bounded by their hull): what a node or a midpoint is accepted
    /// at is decided exactly, and the edges are certified with lower bounds, as the module
    /// docs' bounds allow.
    fn exact_below_m(&self) -> f64 {
        self.margin_m + self.extra_margin_m + EXACT_BAND_M
    }

    /// The obstacle clearances at `q` (the least, and body by body) if it keeps the margin:
    /// the query stops at the first link that does not ([`ArmShapes::clearances_capped_unless`],
    /// starting from the link that refused the last pose).
    fn env_at(&mut self, frames: &[Isometry3<f64>]) -> Option<(f64, [f64; MAX_FRAMES])> {
        self.env_queries += 1;
        let cap = self.margin_m + CLEARANCE_CAP_M;
        let exact_below_m = self.exact_below_m();
        let env_m = match self.shapes.clearances_capped_unless(
            frames,
            self.scene,
            cap,
            self.margin_m,
            exact_below_m,
            self.refusing_link,
            &mut self.scratch,
        ) {
            Ok(c) => c.distance_m,
            Err(link) => {
                self.refusing_link = link;
                return None;
            }
        };
        let mut by_frame = [cap; MAX_FRAMES];
        for (c, link) in self.scratch.iter().zip(&self.robot.links) {
            if let Some(f) = by_frame.get_mut(link.frame) {
                *f = f.min(c.distance_m);
            }
        }
        Some((env_m, by_frame))
    }
}

/// One tree of RRT-Connect.
struct Tree {
    q: Vec<Joints>,
    clear: Vec<Clear>,
    parent: Vec<usize>,
}

impl Tree {
    fn rooted(q: Joints, c: Clear) -> Self {
        Self {
            q: vec![q],
            clear: vec![c],
            parent: vec![0],
        }
    }

    fn nearest(&self, robot: &Robot, q: &Joints) -> usize {
        let mut best = (0, f64::INFINITY);
        for (i, n) in self.q.iter().enumerate() {
            let d = robot.travel_bound_m(n, q);
            if d < best.1 {
                best = (i, d);
            }
        }
        best.0
    }

    /// The root-to-node path of node `i`.
    fn branch(&self, mut i: usize) -> Vec<(Joints, Clear)> {
        let mut out = vec![(self.q[i], self.clear[i].clone())];
        while i != 0 {
            i = self.parent[i];
            out.push((self.q[i], self.clear[i].clone()));
        }
        out.reverse();
        out
    }
}

enum Extend {
    Reached(usize),
    Advanced(usize),
    Trapped,
}

/// Grows `tree` by one step from its nearest node towards `target`.
fn extend(checker: &mut Checker<'_>, tree: &mut Tree, target: &Joints, step_m: f64) -> Extend {
    let near = tree.nearest(checker.robot, target);
    let from = tree.q[near];
    let d = checker.robot.travel_bound_m(&from, target);
    let (q, reached) = if d <= step_m {
        (*target, true)
    } else {
        let s = step_m / d;
        (
            Joints::from_fn(from.len(), |j| from[j] + (target[j] - from[j]) * s),
            false,
        )
    };
    let node = if reached {
        checker.pose(&q)
    } else {
        checker.node(&q)
    };
    let Some(c) = node else {
        return Extend::Trapped;
    };
    if !checker.edge(&from, &tree.clear[near], &q, &c, EDGE_DEPTH) {
        return Extend::Trapped;
    }
    tree.q.push(q);
    tree.clear.push(c);
    tree.parent.push(near);
    let i = tree.q.len() - 1;
    if reached {
        Extend::Reached(i)
    } else {
        Extend::Advanced(i)
    }
}

/// A joint-space path from `start` to `goal` clear of `scene` (static: pass moving obstacles
/// swept, [`Scene::swept`]) by `margin_m` plus the extra margin, as a sequence of
/// configurations joined by certified straight segments, shortcut.
///
/// # Errors
/// [`JointSpaceError::Blocked`] when an end is not clear, [`JointSpaceError::NoPath`] after the
/// sample cap, [`JointSpaceError::Stopped`] at the deadline.
pub fn rrt_connect(
    robot: &Robot,
    scene: &Scene,
    start: &Joints,
    goal: &Joints,
    margin_m: f64,
    params: &JointSpaceParams,
    ctx: &PlanContext,
) -> Result<Vec<Joints>, JointSpaceError> {
    let mut checker = Checker::new(robot, scene, margin_m, params.extra_margin_m, Some(ctx));
    let stopped = |c: &mut Checker<'_>| c.stopped.take().map(JointSpaceError::Stopped);
    let cs = checker.pose(start);
    let cg = checker.pose(goal);
    if let Some(e) = stopped(&mut checker) {
        return Err(e);
    }
    let cs = cs.ok_or(JointSpaceError::Blocked { which: "start" })?;
    let cg = cg.ok_or(JointSpaceError::Blocked { which: "goal" })?;
    let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed);
    let direct = checker.edge(start, &cs, goal, &cg, EDGE_DEPTH);
    if let Some(e) = stopped(&mut checker) {
        return Err(e);
    }
    let mut path = if direct {
        vec![(*start, cs), (*goal, cg)]
    } else {
        connect(
            &mut checker,
            (*start, cs),
            (*goal, cg),
            params,
            &mut rng,
            ctx,
        )?
    };
    merge_collinear(&mut path);
    shortcut(&mut checker, &mut path, params.shortcuts, &mut rng);
    if let Some(e) = stopped(&mut checker) {
        return Err(e);
    }
    Ok(path.into_iter().map(|(q, _)| q).collect())
}

/// The RRT-Connect loop: two trees, from the start and from the goal, take turns to extend
/// towards a random sample and to connect the other to the new node.
fn connect(
    checker: &mut Checker<'_>,
    start: (Joints, Clear),
    goal: (Joints, Clear),
    params: &JointSpaceParams,
    rng: &mut ChaCha8Rng,
    ctx: &PlanContext,
) -> Result<Vec<(Joints, Clear)>, JointSpaceError> {
    let robot = checker.robot;
    let mut a = Tree::rooted(start.0, start.1);
    let mut b = Tree::rooted(goal.0, goal.1);
    let mut a_is_start = true;
    for _ in 0..params.max_samples {
        ctx.check().map_err(JointSpaceError::Stopped)?;
        // Over each joint's range; an unbounded (continuous) joint over one turn about 0.
        let sample: Joints = Joints::from_fn(robot.dof(), |j| {
            let joint = &robot.joints[j];
            let (lo, hi) = if joint.lower_rad.is_finite() && joint.upper_rad.is_finite() {
                (joint.lower_rad, joint.upper_rad)
            } else {
                (-std::f64::consts::PI, std::f64::consts::PI)
            };
            rng.random_range(lo..=hi)
        });
        if let Extend::Reached(i) | Extend::Advanced(i) =
            extend(checker, &mut a, &sample, params.step_m)
        {
            let target = a.q[i];
            let met = loop {
                match extend(checker, &mut b, &target, params.step_m) {
                    Extend::Advanced(_) => {}
                    Extend::Reached(j) => break Some(j),
                    Extend::Trapped => break None,
                }
            };
            if let Some(j) = met {
                let mut path = a.branch(i);
                let mut rest = b.branch(j);
                rest.pop(); // the meeting configuration ends both branches
                rest.reverse();
                path.extend(rest);
                if !a_is_start {
                    path.reverse();
                }
                return Ok(path);
            }
        }
        std::mem::swap(&mut a, &mut b);
        a_is_start = !a_is_start;
    }
    Err(JointSpaceError::NoPath {
        samples: params.max_samples,
    })
}

/// Drops the path's points that lie on the straight segment between their neighbours (a
/// tree's connect steps towards one target, a run of extensions): the segment between the
/// neighbours is the two certified segments end to end, so it needs no check, and the
/// shortcut pass that follows has fewer points to pair (on MotionBenchMaker's UR5 the trees'
/// paths are 30–180 points, mostly such runs).
fn merge_collinear(path: &mut Vec<(Joints, Clear)>) {
    let mut kept: Vec<(Joints, Clear)> = Vec::with_capacity(path.len());
    for (q, c) in path.drain(..) {
        if kept.len() >= 2 {
            let (a, b) = (&kept[kept.len() - 2].0, &kept[kept.len() - 1].0);
            if between(a, b, &q) {
                kept.pop();
            }
        }
        kept.push((q, c));
    }
    *path = kept;
}

/// Whether `b` lies on the segment from `a` to `c`, strictly between them (the two steps
/// along it, and off it by at most 1e-8 of its distance from `a`: rounding, not a turn).
fn between(a: &Joints, b: &Joints, c: &Joints) -> bool {
    let (u, d) = (b.zip_map(a, |x, y| x - y), c.zip_map(a, |x, y| x - y));
    let dd = d.dot(&d);
    if dd <= 0.0 {
        return false;
    }
    let along = u.dot(&d) / dd;
    let off = u.zip_map(&d, |x, y| x - along * y);
    along > 0.0 && along < 1.0 && off.dot(&off) <= 1e-16 * u.dot(&u)
}

/// Random shortcuts, `attempts` of them: a pair of path points whose straight segment is
/// certified clear replaces the points between them. A pair refused on the path as it stands
/// is not tried again (it would be refused again: the same segment), and the pass ends once
/// every pair of the path's points has been refused.
///
/// Ours, measured on MotionBenchMaker's UR5 (14 problems): the shortcut pass took as long as
/// the search (22–295 ms, 600–12,800 obstacle queries), most of it the same refused pair of a
/// three-point path tried again and again.
fn shortcut(
    checker: &mut Checker<'_>,
    path: &mut Vec<(Joints, Clear)>,
    attempts: usize,
    rng: &mut ChaCha8Rng,
) {
    // The pairs `(i, j)` refused on the path as it stands: at most `attempts` of them.
    let mut refused: Vec<(usize, usize)> = Vec::new();
    for _ in 0..attempts {
        let n = path.len();
        if n < 3 || checker.stopped.is_some() {
            return;
        }
        // Pairs (i, j) with j ≥ i + 2.
        let pairs = (n - 1) * (n - 2) / 2;
        if refused.len() >= pairs {
            // Every pair of the path's points refused: the path is as short as these
            // shortcuts make it.
            return;
        }
        let i = rng.random_range(0..n - 2);
        let j = rng.random_range(i + 2..n);
        // A refused draw takes the next pair not refused yet (in the order (0, 2), (0, 3),
        // ..., (1, 3), ..., cyclically), so that every attempt checks a new segment.
        let all = (0..n - 2).flat_map(|a| (a + 2..n).map(move |b| (a, b)));
        let Some((i, j)) = all
            .clone()
            .chain(all)
            .skip_while(|p| *p != (i, j))
            .take(pairs)
            .find(|p| !refused.contains(p))
        else {
            return;
        };
        let ((qa, ca), (qb, cb)) = (&path[i], &path[j]);
        if checker.edge(qa, ca, qb, cb, EDGE_DEPTH) {
            path.drain(i + 1..j);
            refused.clear();
        } else {
            refused.push((i, j));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Obstacle, Workspace};
    use nalgebra::Point3;

    fn scene(obstacles: Vec<Obstacle>) -> Scene {
        Scene {
            workspace: Workspace::new(Point3::new(-2.0, -2.0, 0.0), Point3::new(2.0, 2.0, 2.0)),
            obstacles: obstacles.into(),
        }
    }

    /// The bundled arm turning J1 by 90°, and a sphere where the straight turn's arm passes.
    fn blocked_turn() -> (Robot, Joints, Joints, Scene) {
        let r = Robot::bundled().expect("loads");
        let a = r.home();
        let mut b = a;
        b[0] += std::f64::consts::FRAC_PI_2;
        let mut mid = a;
        mid[0] += std::f64::consts::FRAC_PI_4;
        let wrist = r.link_pose(&mid, r.tcp_link).translation.vector;
        let s = scene(vec![Obstacle::fixed(Point3::from(wrist), 0.05)]);
        (r, a, b, s)
    }

    #[test]
    fn the_path_goes_round_what_blocks_the_straight_motion_and_every_edge_is_clear() {
        let (r, a, b, s) = blocked_turn();
        let ctx = PlanContext::new(3, None);
        let params = JointSpaceParams::default();
        let mut checker = Checker::new(&r, &s, 0.005, 0.0, None);
        let (ca, cb) = (
            checker.pose(&a).expect("a clear"),
            checker.pose(&b).expect("b clear"),
        );
        assert!(
            !checker.edge(&a, &ca, &b, &cb, EDGE_DEPTH),
            "the straight turn is blocked"
        );
        let path = rrt_connect(&r, &s, &a, &b, 0.005, &params, &ctx).expect("a path");
        assert_eq!(path.first(), Some(&a));
        assert_eq!(path.last(), Some(&b));
        assert!(path.len() > 2);
        // Sampled finely, every pose on every segment keeps the margin.
        let mut scratch = ArmShapes::scratch(&r);
        for w in path.windows(2) {
            for k in 0..=200 {
                let u = k as f64 / 200.0;
                let q: Joints = w[0].zip_map(&w[1], |a, b| a + (b - a) * u);
                let c = r.collision.clearances(&r, &q, &s, 0.0, &mut scratch);
                assert!(c.distance_m >= 0.005, "{} at {u}", c.distance_m);
            }
        }
        // Deterministic: the same seed gives the same path.
        let again = rrt_connect(&r, &s, &a, &b, 0.005, &params, &ctx).expect("a path");
        assert_eq!(path, again);
    }

    /// Random clear configurations of the bundled arm among spheres: every edge the checker
    /// certifies — its midpoints partly bounded from the ends, self pairs one by one — keeps
    /// the margin from the obstacles and stays contact-free with itself when sampled finely;
    /// and an edge whose obstacle bound holds at its ends queries no obstacle in between.
    #[test]
    fn every_certified_edge_is_clear_when_sampled_and_what_its_ends_certify_is_not_queried() {
        let r = Robot::bundled().expect("loads");
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let spheres: Vec<Obstacle> = (0..12)
            .map(|_| {
                let c = Point3::new(
                    rng.random_range(-0.6..0.6),
                    rng.random_range(-0.6..0.6),
                    rng.random_range(0.1..0.9),
                );
                Obstacle::fixed(c, rng.random_range(0.03..0.08))
            })
            .collect();
        let s = scene(spheres);
        let margin = 0.005;
        let mut checker = Checker::new(&r, &s, margin, 0.0, None);
        let mut clear = Vec::new();
        while clear.len() < 40 {
            let q = Joints::from_fn(r.dof(), |j| {
                let joint = &r.joints[j];
                rng.random_range(joint.lower_rad.max(-3.0)..=joint.upper_rad.min(3.0))
            });
            if let Some(c) = checker.pose(&q) {
                clear.push((q, c));
            }
        }
        let mut scratch = ArmShapes::scratch(&r);
        let (mut certified, mut refused) = (0, 0);
        for w in clear.windows(2) {
            let ((a, ca), (b, _)) = (&w[0], &w[1]);
            // Short edges, like the trees' and the shortcuts' that certify.
            let near = Joints::from_fn(r.dof(), |j| a[j] + 0.15 * (b[j] - a[j]));
            let Some(cn) = checker.pose(&near) else {
                continue;
            };
            if !checker.edge(a, ca, &near, &cn, EDGE_DEPTH) {
                refused += 1;
                continue;
            }
            certified += 1;
            for k in 0..=100 {
                let u = k as f64 / 100.0;
                let q: Joints = a.zip_map(&near, |x, y| x + (y - x) * u);
                let c = r.collision.clearances(&r, &q, &s, 0.0, &mut scratch);
                assert!(c.distance_m >= margin - 1e-12, "{} at {u}", c.distance_m);
                let own = r
                    .collision
                    .self_clearance(&r, &q)
                    .map_or(1.0, |c| c.distance_m);
                assert!(own > 0.0, "self {own} at {u}");
            }
        }
        assert!(certified >= 10 && refused >= 1, "{certified} / {refused}");

        // A midpoint of a piece whose obstacle bound holds: its clearances are bounded from
        // the ends, not queried, and they are lower bounds of the exact ones; with the ends
        // said to be at the margin, the obstacles are queried.
        let a = r.home();
        let b = Joints::from_fn(r.dof(), |j| a[j] + 0.005 * (j as f64 + 1.0));
        let mid = a.zip_map(&b, |x, y| 0.5 * (x + y));
        let s = scene(vec![Obstacle::fixed(Point3::new(0.6, 0.0, 0.3), 0.1)]);
        let mut checker = Checker::new(&r, &s, margin, 0.0, None);
        let (ca, cb) = (
            checker.pose(&a).expect("clear"),
            checker.pose(&b).expect("clear"),
        );
        assert_eq!(checker.env_queries, 2);
        let piece = checker.piece(&a, &b);
        let travel = piece.travel;
        let cm = checker.midpoint(&piece, &ca, &cb, &mid).expect("clear");
        assert_eq!(checker.env_queries, 2, "certified: not queried");
        let exact = r.collision.clearances(&r, &mid, &s, 0.0, &mut scratch);
        assert!(cm.env_m >= margin && cm.env_m <= exact.distance_m + 1e-12);
        for (c, link) in scratch.iter().zip(&r.links) {
            assert!(
                cm.by_frame[link.frame] <= c.distance_m + 1e-12,
                "{}",
                link.name
            );
        }
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        let n = r.frame_count();
        r.frames(&mid, &mut frames[..n]);
        for (p, &(la, lb)) in r.self_collision.checked.iter().enumerate() {
            let d = r
                .collision
                .pair_distance_below(&frames[..n], la, lb, PREDICTION_M);
            assert!(cm.own[p] > 0.0 && cm.own[p] <= d + 1e-12, "pair {p}");
        }
        let at_margin = |c: &Clear| Clear {
            env_m: margin,
            by_frame: [margin; MAX_FRAMES],
            ..c.clone()
        };
        let piece = checker.piece(&a, &b);
        let queried = checker
            .midpoint(&piece, &at_margin(&ca), &at_margin(&cb), &mid)
            .expect("clear");
        assert_eq!(checker.env_queries, 3, "not certified: queried");
        // Body by body: each body the piece moves is queried (exactly, up to the cap); one it
        // does not move (the base) keeps what both ends certify, the margin.
        let cap = margin + CLEARANCE_CAP_M;
        let mut queried_frames = 0;
        for i in 0..checker.bodies.len() {
            let (f, weights) = (checker.bodies.frame(i), checker.bodies.sweep(i));
            let exact_f = scratch
                .iter()
                .zip(&r.links)
                .filter(|(_, link)| link.frame == f)
                .map(|(c, _)| c.distance_m.min(cap))
                .fold(cap, f64::min);
            if travel.dot(weights) > 0.0 {
                queried_frames += 1;
                assert!((queried.by_frame[f] - exact_f).abs() < 1e-12, "frame {f}");
            } else {
                assert!((queried.by_frame[f] - margin).abs() < 1e-12, "frame {f}");
            }
        }
        assert!(queried_frames >= 5, "{queried_frames} bodies queried");
        assert!(queried.env_m >= margin && queried.env_m <= exact.distance_m + 1e-12);
    }

    #[test]
    fn points_on_the_segment_between_their_neighbours_are_merged_and_turns_are_kept() {
        let c = || Clear {
            env_m: 0.0,
            by_frame: [0.0; MAX_FRAMES],
            self_m: 0.0,
            own: Rc::from(Vec::new()),
            radii: Rc::from(Vec::new()),
        };
        let q = |x: f64, y: f64| Joints::from([x, y, 0.5 * x]);
        // A run of steps along one line, a turn, a step back along the new line (a reversal,
        // not between its neighbours), and a repeated point.
        let points = [
            q(0.0, 0.0),
            q(0.1, 0.1),
            q(0.3, 0.3),
            q(0.6, 0.6),
            q(0.6, 1.0),
            q(0.6, 0.8),
            q(0.6, 0.8),
            q(1.0, 0.8),
        ];
        let mut path: Vec<(Joints, Clear)> = points.iter().map(|p| (*p, c())).collect();
        merge_collinear(&mut path);
        let kept: Vec<Joints> = path.iter().map(|(q, _)| *q).collect();
        assert_eq!(
            kept,
            vec![
                q(0.0, 0.0),
                q(0.6, 0.6),
                q(0.6, 1.0),
                q(0.6, 0.8),
                q(0.6, 0.8),
                q(1.0, 0.8)
            ]
        );
        // Off the line by more than rounding: kept.
        let mut bent: Vec<(Joints, Clear)> = [q(0.0, 0.0), q(0.5, 0.5 + 1e-6), q(1.0, 1.0)]
            .iter()
            .map(|p| (*p, c()))
            .collect();
        merge_collinear(&mut bent);
        assert_eq!(bent.len(), 3);
    }

    #[test]
    fn an_end_inside_an_obstacle_is_refused_by_name() {
        let (r, a, b, _) = blocked_turn();
        let tcp = r.tcp_pose(&a).translation.vector;
        let s = scene(vec![Obstacle::fixed(Point3::from(tcp), 0.05)]);
        let ctx = PlanContext::new(0, None);
        let e = rrt_connect(&r, &s, &a, &b, 0.005, &JointSpaceParams::default(), &ctx)
            .expect_err("blocked");
        assert_eq!(e, JointSpaceError::Blocked { which: "start" });
    }

    #[test]
    fn a_search_past_its_deadline_checks_no_pose_and_finds_nothing() {
        // A free, direct turn: without a deadline the straight segment is the path.
        let (r, a, b, _) = blocked_turn();
        let free = scene(Vec::new());
        let params = JointSpaceParams::default();
        let unbounded = PlanContext::new(0, None);
        let path = rrt_connect(&r, &free, &a, &b, 0.005, &params, &unbounded).expect("a path");
        assert_eq!(path, vec![a, b]);
        // Its budget spent before it starts, the same search stops at its first pose check —
        // not after the end checks and the edge, as when the deadline was only looked at
        // between samples (a direct edge then came back as a path, however long it took).
        let spent = PlanContext::new(0, Some(std::time::Duration::ZERO));
        match rrt_connect(&r, &free, &a, &b, 0.005, &params, &spent) {
            Err(JointSpaceError::Stopped(PlanError::TimedOut { .. })) => {}
            other => panic!("expected a time-out, got {other:?}"),
        }
        // And the checker refuses every pose once stopped.
        let mut checker = Checker::new(&r, &free, 0.005, 0.0, Some(&spent));
        assert!(checker.pose(&a).is_none());
        assert!(matches!(checker.stopped, Some(PlanError::TimedOut { .. })));
        let mut unchecked = Checker::new(&r, &free, 0.005, 0.0, None);
        assert!(unchecked.pose(&a).is_some());
    }

    #[test]
    fn a_shortcut_pass_tries_each_refused_pair_once_and_ends_when_all_are_refused() {
        let (r, a, b, s) = blocked_turn();
        let ctx = PlanContext::new(3, None);
        let params = JointSpaceParams::default();
        let path = rrt_connect(&r, &s, &a, &b, 0.005, &params, &ctx).expect("a path");
        assert!(path.len() > 2, "the straight turn is blocked");
        // The returned path is shortcut: shortcutting it again changes nothing, and what it
        // costs does not depend on the attempts allowed (each pair is refused once, then the
        // pass ends) — before, every attempt re-checked a refused pair.
        let mut cost = Vec::new();
        for attempts in [200, 2000] {
            let mut checker = Checker::new(&r, &s, 0.005, 0.0, None);
            let mut with_clear: Vec<(Joints, Clear)> = path
                .iter()
                .map(|q| (*q, checker.pose(q).expect("a path point is clear")))
                .collect();
            let before = checker.env_queries;
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            shortcut(&mut checker, &mut with_clear, attempts, &mut rng);
            let after: Vec<Joints> = with_clear.iter().map(|(q, _)| *q).collect();
            assert_eq!(after, path, "{attempts} attempts");
            cost.push(checker.env_queries - before);
        }
        assert!(cost[0] > 0, "the pairs were checked");
        assert_eq!(cost[0], cost[1], "the same work whatever the budget");
    }
}
