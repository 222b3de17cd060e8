//! The six-direction search (SDS) of §2.2–2.3 (eqs. 4–6), as design §2 reads it.
//!
//! The initial path is the straight start–goal segment split into `s` segments (`s + 1`
//! nodes, endpoints fixed). One **iteration** is one Gauss–Seidel sweep over the interior
//! nodes: node `i` (seeing the already moved node `i − 1`) tries the six moves `±δx̂, ±δŷ,
//! ±δẑ` (eq. 4 reduced, design §2) and keeps the best one if it lowers its local energy
//!
//! ```text
//! E_i(p) = ζ q(p) + η (|p − p_{i−1}|² + |p_{i+1} − p|²) / L₀²
//! ```
//!
//! where `q` is the obstacle energy network ([`super::energy`], eqs. 1–3) and the path energy
//! (eq. 5) is divided by the nominal segment length squared `L₀² = (|G − S| / s)²` so that it is
//! dimensionless. Moving one node changes only its own collision term and its two segments, so
//! a lowered local energy is a lowered total energy (eq. 6, index typos fixed):
//!
//! ```text
//! Q = ζ Σ_{i=1}^{s−1} q(p_i) + η Σ_{i=0}^{s−1} |p_{i+1} − p_i|² / L₀²
//! ```
//!
//! which is therefore non-increasing over iterations at a fixed temperature.
//!
//! **Dynamic step length**: the step starts at `δ0` and halves whenever a sweep moves nothing;
//! the search stops when it falls below `δ_min` or at `max_iterations`.
//!
//! **Scale**: lengths are measured in the reference length `ℓ` = the smallest inflated obstacle
//! radius (the straight start–goal distance when there is no obstacle): `δ0 = step0 · ℓ`,
//! `δ_min = step_min · ℓ`, and the automatic segment count gives `L₀ ≈ ℓ / 2`. The search runs in
//! coordinates normalised by `ℓ`, so a scene in millimetres gives the same path as the scene in
//! metres, scaled.
//!
//! The energy alone does not guarantee safety: the final polyline gets an exact
//! segment–sphere check against the inflated radii (agent radius, no margin), and a path that
//! fails it is an error ([`PlanError::PathInCollision`]), never a success.
//!
//! **Key nodes** (§3.3.3 leaves them undefined): greedy line-of-sight pruning of the final
//! path. From the last key node, the next is the farthest node whose straight shortcut is no
//! closer to any obstacle than the SDS path it replaces and no longer than the maximum spacing.
//! The key-node polyline is therefore at least as safe as the SDS path. With a body (below),
//! a shortcut must also keep the body, sampled along it, at least as clear as at the nodes it
//! replaces.
//!
//! **The body behind the tip** ([`super::body`]; an arm's links, when
//! [`PlanContext::body`] is set). Ours, beyond the paper's point agent: each node carries the
//! body's posture with the tip there (solved along the initial path, each from the one before),
//! and its collision energy is the tip's plus the network's output summed over the body's probe
//! capsules at that posture (each first-layer neuron measuring from the capsule's axis, its
//! radius grown by the capsule's: [`EnergyNetwork::energy_grown`]), so the global path is shaped
//! by every link. A candidate's posture is predicted to first order from the node's ([`Body::tip_rates`]), and
//! so are its probes ([`Body::probe_rates`]: priced without posing the body there); a
//! node that moves is solved exactly ([`Body::place`]) and moves only if the exact energy is
//! still lower, so `Q` stays non-increasing from there. Probes no move can bring within a
//! neuron's range contribute a constant and are not evaluated. The search with the body stops
//! at `BODY_STEP_MIN_FACTOR × δ_min` (the finest steps refine the tip against the path energy
//! and cost the most with the body). The body's term shapes the path; the exact check stays the
//! tip's, and the arm's whole-body check comes after the plan.
//!
//! SDS is a static planner: moving obstacles are taken at their position at t = 0.
//!
//! # Caps
//!
//! `max_iterations` sweeps (validated ≤ 1 000 000), `s ≤ 4096` segments; each sweep costs at
//! most `6 (s − 1) n` neuron evaluations. Nodes whose neighbourhood did not change since their
//! last evaluation are skipped (their result would be the same), which makes late sweeps cheap.

use nalgebra::{Point3, Vector3};

use super::body::{Body, Posture, Probe, ProbeRates};
use super::energy::EnergyNetwork;
use super::{Plan, PlanContext, PlanError, Planner, Problem};
use crate::geometry::{Clearance, Scene};

pub use super::params::{Anneal, MAX_ITERATIONS, MAX_SEGMENTS, SdsParams};

mod body;

use self::body::*;

/// The six moves of eq. 4 (design §2), in a fixed order: ties go to the earlier move.
const MOVES: [Vector3<f64>; 6] = [
    Vector3::new(1.0, 0.0, 0.0),
    Vector3::new(-1.0, 0.0, 0.0),
    Vector3::new(0.0, 1.0, 0.0),
    Vector3::new(0.0, -1.0, 0.0),
    Vector3::new(0.0, 0.0, 1.0),
    Vector3::new(0.0, 0.0, -1.0),
];

/// With the body's term, the search stops at this multiple of `δ_min`: the links' energy
/// moves the path by whole steps where they come near an obstacle, and the finest steps
/// (which refine the tip's path against the path energy) cost the most with it.
const BODY_STEP_MIN_FACTOR: f64 = 4.0;

/// The sign of each move along its axis (`MOVES[k]` is axis `k / 2` times it).
const MOVE_SIGN: [f64; 6] = [1.0, -1.0, 1.0, -1.0, 1.0, -1.0];

/// The SDS global planner (`sds`).
#[derive(Debug, Clone, Copy, Default)]
pub struct Sds;

impl Planner for Sds {
    fn name(&self) -> &'static str {
        "sds"
    }

    fn plan(&self, problem: &Problem, ctx: &mut PlanContext) -> Result<Plan, PlanError> {
        let result = search(problem, ctx)?;
        Ok(Plan {
            path: result.path,
            times_s: None,
            iterations: result.iterations,
            converged: result.converged,
            energy: result.energy,
            key_nodes: result.key_nodes,
            global_path: Vec::new(),
            global_iterations: 0,
            trace: Vec::new(),
            postures: result.postures,
        })
    }
}

/// What [`search`] returns: the collision-free path (metres), its key nodes (excluding the
/// start, ending at the goal), the total energy before the first and after every iteration
/// (`energy[k]` is `Q` after `k` iterations), and whether the step fell below `δ_min` before
/// the iteration cap.
#[derive(Debug, Clone, PartialEq)]
pub struct SdsResult {
    pub path: Vec<Point3<f64>>,
    pub key_nodes: Vec<Point3<f64>>,
    pub energy: Vec<f64>,
    pub iterations: usize,
    pub converged: bool,
    /// Escape stages used ([`SdsParams::escape_stages`]).
    pub escape_stages: usize,
    /// With a body: its posture at each point of `path` ([`Plan::postures`]); empty otherwise.
    pub postures: Vec<Posture>,
}

/// Checks that the start and goal are outside every (agent-inflated) obstacle at time `t_s`.
pub fn check_endpoints(problem: &Problem, scene: &Scene, t_s: f64) -> Result<(), PlanError> {
    let c = scene.clearance_at(&problem.start, t_s);
    if let (Some(obstacle), true) = (c.obstacle, c.distance_m <= 0.0) {
        return Err(PlanError::StartInCollision {
            obstacle,
            depth_m: -c.distance_m,
        });
    }
    let c = scene.clearance_at(&problem.goal, t_s);
    if let (Some(obstacle), true) = (c.obstacle, c.distance_m <= 0.0) {
        return Err(PlanError::GoalInCollision {
            obstacle,
            depth_m: -c.distance_m,
        });
    }
    Ok(())
}

/// Nodes evaluated between two looks at the deadline within a sweep ([`Chain::sweep`]).
const NODES_PER_CHECK: usize = 8;

/// Runs SDS on `problem` against its obstacles at t = 0.
///
/// # Errors
/// [`PlanError::StartInCollision`] / [`PlanError::GoalInCollision`] when an endpoint is inside
/// an (agent-inflated) obstacle; [`PlanError::PathInCollision`] when the converged path fails
/// the exact check; [`PlanError::TimedOut`] / [`PlanError::Cancelled`] from the context.
pub fn search(problem: &Problem, ctx: &mut PlanContext) -> Result<SdsResult, PlanError> {
    let params = &problem.params.sds;
    // Exact checks use the agent-inflated radii; the energy also adds the safety margin.
    let checked = problem.agent_scene().frozen_at(0.0);
    check_endpoints(problem, &checked, 0.0)?;
    let energised = checked.inflated(params.safety_margin_m);

    let start = problem.start;
    let goal = problem.goal;
    let straight = (goal - start).norm();
    let ell = energised
        .min_radius_m()
        .unwrap_or(straight)
        .max(f64::MIN_POSITIVE);
    if straight <= ell * 1e-9 {
        return Ok(SdsResult {
            path: vec![start, goal],
            key_nodes: vec![goal],
            energy: vec![0.0],
            iterations: 0,
            converged: true,
            escape_stages: 0,
            postures: Vec::new(),
        });
    }
    let s = params
        .segments
        .unwrap_or_else(|| auto_segments(straight, ell));

    // Normalised frame: x' = (x − S) / ℓ.
    let to_norm = |p: &Point3<f64>| Point3::from((p - start) / ell);
    let from_norm = |p: &Point3<f64>| start + p.coords * ell;
    let t_final = params.temperature;
    let temperature_at = |k: usize| match params.anneal {
        Some(a) => (a.start * a.factor.powi(k.min(100_000) as i32)).max(t_final),
        None => t_final,
    };
    let net = EnergyNetwork::over(&energised.obstacles, start, ell, temperature_at(0));

    let goal_n = to_norm(&goal);
    let seg_n = straight / ell / s as f64;
    // The body's probes see its own obstacles (true radii, whatever the tip's problem holds:
    // [`Body::scene`]), grown by the body's margin and the energy's safety margin.
    let body = ctx.body.as_deref().map(|body| {
        let frozen = body.scene().frozen_at(0.0);
        let grown = frozen.inflated(body.margin_m() + params.safety_margin_m);
        let net = EnergyNetwork::over(&grown.obstacles, start, ell, temperature_at(0));
        BodyTerm::new(body, net, start, ell, frozen)
    });
    let mut chain = Chain::new(
        net,
        goal_n,
        s,
        params.zeta,
        params.eta / (seg_n * seg_n),
        (
            to_norm(&energised.workspace.min),
            to_norm(&energised.workspace.max),
        ),
    );

    if let Some(b) = body {
        chain.attach(b);
    }
    let mut energy = Vec::with_capacity(params.max_iterations.min(4096) + 1);
    energy.push(chain.total());
    let mut iterations = 0;
    let mut stage = 0;
    loop {
        let mut delta = params.step0;
        let mut converged = false;
        while iterations < params.max_iterations {
            ctx.check()?;
            chain.set_temperature(temperature_at(iterations));
            let moved = chain.sweep(delta, ctx)?;
            iterations += 1;
            energy.push(chain.total());
            if !moved {
                delta *= 0.5;
                if delta
                    < params.step_min
                        * if chain.body.is_some() {
                            BODY_STEP_MIN_FACTOR
                        } else {
                            1.0
                        }
                {
                    converged = true;
                    break;
                }
                chain.invalidate();
            }
        }

        let mut path: Vec<Point3<f64>> = chain.nodes.iter().map(from_norm).collect();
        path[0] = start;
        path[s] = goal;
        let clearances = segment_clearances(&checked, &path);
        let Some((segment, c)) = clearances
            .iter()
            .enumerate()
            .find(|(_, c)| c.distance_m <= 0.0)
        else {
            let spacing = params.key_node_spacing * ell;
            let key_nodes = match chain.body.as_mut() {
                Some(b) => {
                    let node_clearance = b.node_clearances();
                    key_nodes(&checked, &path, &clearances, spacing, |anchor, j| {
                        b.shortcut_ok(&path, anchor, j, &node_clearance)
                    })
                }
                None => key_nodes(&checked, &path, &clearances, spacing, |_, _| true),
            };
            let postures = chain
                .body
                .as_ref()
                .map(|b| b.postures.clone())
                .unwrap_or_default();
            return Ok(SdsResult {
                path,
                key_nodes,
                energy,
                iterations,
                converged,
                escape_stages: stage,
                postures,
            });
        };
        if stage == params.escape_stages || iterations >= params.max_iterations {
            return Err(PlanError::PathInCollision {
                segment,
                obstacle: c.obstacle.unwrap_or(0),
                clearance_m: c.distance_m,
                iterations,
            });
        }
        stage += 1;
        chain.w *= params.escape_eta_factor;
        chain.invalidate();
    }
}

/// The search state in normalised coordinates: the nodes, their collision energies and the
/// caches that let a sweep skip work whose result is known. Allocated once per search.
struct Chain<'a> {
    net: EnergyNetwork,
    /// The body behind the tip, when there is one.
    body: Option<BodyTerm<'a>>,
    nodes: Vec<Point3<f64>>,
    /// `q(p_i)` for every node (the tip's and, with a body, the body's).
    q: Vec<f64>,
    /// Node `i` must be re-examined (it, a neighbour, δ or T changed since its last look).
    dirty: Vec<bool>,
    /// Collision energy at each node's six candidate positions: it depends only on the node's
    /// own position, δ and T, not on its neighbours, so a node re-examined because a neighbour
    /// moved reuses it (same numbers, no exponentials).
    candidate_q: Vec<Option<[f64; 6]>>,
    zeta: f64,
    /// `η / L₀²` (normalised).
    w: f64,
    lo: Point3<f64>,
    hi: Point3<f64>,
}

impl<'a> Chain<'a> {
    fn new(
        net: EnergyNetwork,
        goal: Point3<f64>,
        s: usize,
        zeta: f64,
        w: f64,
        (lo, hi): (Point3<f64>, Point3<f64>),
    ) -> Self {
        let mut nodes: Vec<Point3<f64>> = (0..=s)
            .map(|i| Point3::from(goal.coords * (i as f64 / s as f64)))
            .collect();
        nodes[0] = Point3::origin();
        nodes[s] = goal;
        let q: Vec<f64> = nodes.iter().map(|p| net.energy(p)).collect();
        Self {
            net,
            body: None,
            nodes,
            q,
            dirty: vec![true; s + 1],
            candidate_q: vec![None; s + 1],
            zeta,
            w,
            lo,
            hi,
        }
    }

    /// Adds the body's term to the collision energy, its postures solved along the current
    /// nodes, each from the one before, and forgets every cached result.
    fn attach(&mut self, mut b: BodyTerm<'a>) {
        let s = self.nodes.len() - 1;
        let mut posture = b.body.start();
        let unplaced = b.unplaced();
        b.postures.push(posture);
        for (node, qi) in self.nodes.iter().zip(self.q.iter_mut()).skip(1) {
            match b.place(node, &posture) {
                Some(next) => {
                    posture = next;
                    *qi += b.energy(&posture);
                }
                None => *qi += unplaced,
            }
            b.postures.push(posture);
        }
        b.candidate_postures = vec![[None; 6]; s + 1];
        b.rates_at = vec![None; s + 1];
        self.body = Some(b);
        self.invalidate();
    }

    /// Total energy `Q` (eq. 6 as design §2 fixes it).
    fn total(&self) -> f64 {
        let s = self.nodes.len() - 1;
        let collision: f64 = self.q[1..s].iter().sum();
        let path: f64 = self
            .nodes
            .windows(2)
            .map(|p| (p[1] - p[0]).norm_squared())
            .sum();
        self.zeta * collision + self.w * path
    }

    /// Forgets every cached result (δ or a weight changed).
    fn invalidate(&mut self) {
        self.dirty.fill(true);
        self.candidate_q.fill(None);
    }

    fn set_temperature(&mut self, t: f64) {
        if t == self.net.temperature() {
            return;
        }
        self.net.set_temperature(t);
        for (qi, p) in self.q.iter_mut().zip(&self.nodes) {
            *qi = self.net.energy(p);
        }
        if let Some(b) = self.body.as_mut() {
            b.net.set_temperature(t);
            for i in 1..self.nodes.len() {
                let posture = b.postures[i];
                self.q[i] += b.energy(&posture);
            }
        }
        self.invalidate();
    }

    fn inside(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|k| p[k] >= self.lo[k] && p[k] <= self.hi[k])
    }

    /// One Gauss–Seidel sweep at step `delta`: every interior node, in order, takes the best of
    /// its six moves if that lowers its local energy. Returns whether any node moved.
    /// Allocation-free. With hundreds of obstacles and the arm's body term a sweep takes
    /// milliseconds, so `ctx`'s deadline is looked at every [`NODES_PER_CHECK`] nodes
    /// evaluated (an abort is an error, never a different path).
    fn sweep(&mut self, delta: f64, ctx: &PlanContext) -> Result<bool, PlanError> {
        let s = self.nodes.len() - 1;
        let (zeta, w) = (self.zeta, self.w);
        let mut moved = false;
        let mut evaluated = 0usize;
        for i in 1..s {
            if !self.dirty[i] {
                continue;
            }
            evaluated += 1;
            if evaluated.is_multiple_of(NODES_PER_CHECK) {
                ctx.check()?;
            }
            self.dirty[i] = false;
            let prev = self.nodes[i - 1];
            let next = self.nodes[i + 1];
            let local = |p: &Point3<f64>, qp: f64| {
                zeta * qp + w * ((p - prev).norm_squared() + (next - p).norm_squared())
            };
            let here = self.nodes[i];
            let current = local(&here, self.q[i]);
            let tolerance = 1e-12 * current.abs().max(1.0);
            let cq = match self.candidate_q[i] {
                Some(cq) => cq,
                None => {
                    let mut cq = [f64::INFINITY; 6];
                    // The body's postures at the candidates, to first order from the node's.
                    let rates = self.body.as_mut().map(|b| b.rates(i));
                    // Only the probes the moves can bring into range are evaluated; with none,
                    // the body's energy is the same constant at every candidate.
                    let mut near = 0;
                    if let (Some(b), Some(Some(rates))) = (self.body.as_mut(), rates) {
                        let here_posture = b.postures[i];
                        let reach_m = (0..6)
                            .map(|k| {
                                let p = b.step(i, &rates[k / 2], MOVE_SIGN[k] * delta);
                                b.body.travel_bound_m(&here_posture, &p)
                            })
                            .fold(0.0, f64::max);
                        near = b.mark_near(&here_posture, reach_m);
                        if near > 0 {
                            b.mark_moves(&here_posture, &rates);
                        }
                    }
                    let floor = self
                        .body
                        .as_ref()
                        .map_or(0.0, |b| b.net.probe_floor() * b.near.len() as f64);
                    for (k, m) in MOVES.iter().enumerate() {
                        let candidate = here + m * delta;
                        if !self.inside(&candidate) {
                            continue;
                        }
                        cq[k] = self.net.energy(&candidate);
                        if let (Some(b), Some(rates)) = (self.body.as_mut(), rates) {
                            // At a singularity no move is predicted: the node stays.
                            let predicted =
                                rates.map(|r| b.step(i, &r[k / 2], MOVE_SIGN[k] * delta));
                            b.candidate_postures[i][k] = predicted;
                            cq[k] = match predicted {
                                Some(_) if near == 0 => cq[k] + floor,
                                Some(_) => cq[k] + b.energy_moved(k / 2, MOVE_SIGN[k] * delta),
                                None => f64::INFINITY,
                            };
                        }
                    }
                    self.candidate_q[i] = Some(cq);
                    cq
                }
            };
            let mut best = (current - tolerance, None);
            for (k, (m, qc)) in MOVES.iter().zip(cq).enumerate() {
                if qc == f64::INFINITY {
                    continue;
                }
                let candidate = here + m * delta;
                let e = local(&candidate, qc);
                if e < best.0 {
                    best = (e, Some((candidate, qc, k)));
                }
            }
            if let (_, Some((p, mut qp, k))) = best {
                if let Some(b) = self.body.as_mut()
                    && let Some(predicted) = b.candidate_postures[i][k]
                {
                    // The node moves only if the exactly solved posture there still lowers its
                    // energy (so that `Q` stays non-increasing); otherwise the candidate's
                    // cached energy becomes the solved one (∞ if it cannot be solved) and the
                    // node is looked at again.
                    let solved = b.place(&p, &predicted);
                    let exact = solved.map(|posture| {
                        // The tip's part of the candidate's energy, as it was computed for it.
                        let tip = self.net.energy(&p);
                        (posture, tip + b.energy(&posture))
                    });
                    match exact {
                        Some((posture, q_exact)) if local(&p, q_exact) < current - tolerance => {
                            b.postures[i] = posture;
                            qp = q_exact;
                        }
                        _ => {
                            if let Some(cq) = self.candidate_q[i].as_mut() {
                                cq[k] = exact.map_or(f64::INFINITY, |(_, q)| q);
                            }
                            b.candidate_postures[i][k] = exact.map(|(posture, _)| posture);
                            self.dirty[i] = true;
                            continue;
                        }
                    }
                }
                self.nodes[i] = p;
                self.q[i] = qp;
                self.candidate_q[i] = None;
                self.dirty[i - 1] = true;
                self.dirty[i] = true;
                self.dirty[i + 1] = true;
                moved = true;
            }
        }
        Ok(moved)
    }
}

/// `ceil(|G − S| / (ℓ / 2))`, clamped to 8..=256: nodes about half the smallest radius apart,
/// so that no segment can cut through a sphere between two clear nodes by much.
fn auto_segments(straight: f64, ell: f64) -> usize {
    let n = (straight / (0.5 * ell)).ceil();
    if n.is_finite() {
        (n as usize).clamp(8, 256)
    } else {
        256
    }
}

/// Exact clearance of every segment of `path` (obstacles frozen in `scene`).
fn segment_clearances(scene: &Scene, path: &[Point3<f64>]) -> Vec<Clearance> {
    path.windows(2)
        .map(|p| scene.segment_clearance(&p[0], &p[1], 0.0))
        .collect()
}

/// Greedy line-of-sight pruning (module docs). Returns the key nodes after the start, the goal
/// last. From each key node the farthest node whose shortcut passes the tip's test is taken,
/// if `body_ok(anchor, j)` accepts the shortcut too (else the next farthest; the next node is
/// always taken: its segment is the path's own).
pub fn key_nodes(
    scene: &Scene,
    path: &[Point3<f64>],
    clearances: &[Clearance],
    max_spacing_m: f64,
    mut body_ok: impl FnMut(usize, usize) -> bool,
) -> Vec<Point3<f64>> {
    let last = path.len() - 1;
    let mut keys = Vec::new();
    let mut passing = Vec::new();
    let mut anchor = 0;
    while anchor < last {
        passing.clear();
        let mut stretch = f64::INFINITY;
        for j in anchor + 1..=last {
            stretch = stretch.min(clearances[j - 1].distance_m);
            if j > anchor + 1 && (path[j] - path[anchor]).norm() > max_spacing_m {
                break;
            }
            let shortcut = scene.segment_clearance(&path[anchor], &path[j], 0.0);
            if j == anchor + 1 || shortcut.distance_m >= stretch {
                passing.push(j);
            }
        }
        let chosen = passing
            .iter()
            .rev()
            .copied()
            .find(|&j| j == anchor + 1 || body_ok(anchor, j))
            .unwrap_or(anchor + 1);
        keys.push(path[chosen]);
        anchor = chosen;
    }
    keys
}

#[cfg(test)]
mod tests;
