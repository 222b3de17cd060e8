//! Damped-least-squares inverse kinematics, armplan's own (k's Jacobian solver takes undamped
//! Newton steps and flips wrist branches near singularities; robots/README.md).
//!
//! Each iteration takes `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e` with `e` the pose error at the TCP
//! (position, then the rotation vector of `R_target R⁻¹`; position only in
//! [`IkMode::Position`]). The damping grows near singularities (Nakamura–Hanafusa): with the
//! manipulability `w = sqrt(det(J Jᵀ))`, `λ² = λ_max² (1 − w/w₀)²` below `w₀` and a small floor
//! above, scaled down as the error falls below 1 cm (as Levenberg–Marquardt scales its damping
//! with the error) so that the final steps converge quadratically. The step is clamped to
//! `max_step_rad` per joint (scaled as a whole, so the direction is kept) and joint limits are
//! enforced after every step. It starts from a seed (warm start, e.g. the previous waypoint's
//! solution) and, if that does not converge, restarts from random configurations within the
//! limits drawn from `ChaCha8Rng` seeded with [`IkOptions::seed`].
//!
//! # Seven joints: the redundancy
//!
//! `J` is 6 × 7 (a six-joint arm's seventh column is zero, so the same algebra serves both,
//! and `J Jᵀ` stays 6 × 6). The pose leaves one degree of freedom, the elbow's swivel, and
//! the least-norm step alone would leave it wherever the seed had it. So a redundant arm adds
//! the gradient projection of Liégeois (1977), `(I − J⁺J) k (q_pref − q)`, towards
//! [`Robot::preferred_rad`] (the side file's `home_rad`, else mid-range) while the error is
//! above 1 mm ([`IkOptions::null_space_gain`]), and a converged cold solve then *settles*:
//! null-space steps, each re-converged on the pose, until the swivel is at the reference's
//! nearest ([`IkOptions::settle`]). Warm-started steps along a path (which turn settling off)
//! take only the least-norm step, so the elbow follows the seed without self-motion jumps.
//! [`Robot::self_motion`] walks the swivel for callers that need another solution of the
//! same pose (a goal whose elbow is in an obstacle).
//!
//! # Caps
//!
//! `max_iterations` per attempt, `restarts` random restarts, 30 settling steps.
//! Allocation-free (6 × 7 fixed-size matrices on the stack).

use nalgebra::{Isometry3, Matrix6, SMatrix, SVector, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::joints::largest_step;
use super::{Jacobian, Joints, MAX_DOF, MIN_DOF, Robot};

/// What the solver matches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IkMode {
    /// Position and orientation of the TCP.
    Pose,
    /// Position only (orientation free).
    Position,
}

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions {
    pub mode: IkMode,
    /// Converged when the position error is below this (m). Default 1e-5.
    pub tolerance_m: f64,
    /// ... and the orientation error below this (rad). Default 1e-5.
    pub tolerance_rad: f64,
    /// Iterations per attempt. Default 100.
    pub max_iterations: usize,
    /// Random restarts after the seeded attempt. Default 60.
    pub restarts: usize,
    /// Largest change of any joint per iteration (rad). Default 0.3.
    pub max_step_rad: f64,
    /// Largest damping. Default 0.05.
    pub lambda_max: f64,
    /// Manipulability below which the damping grows. Default 0.002.
    pub manipulability_threshold: f64,
    /// Seed of the restarts.
    pub seed: u64,
    /// For an arm of more than six joints, the fraction of the way towards
    /// [`Robot::preferred_rad`] each iteration moves along the self-motion (the null space of
    /// the Jacobian) while the task error is above 1 mm. Default 0.2; 0 turns it off.
    pub null_space_gain: f64,
    /// For an arm of more than six joints, whether a converged solution then settles: moves
    /// on along its self-motion towards [`Robot::preferred_rad`] (each step re-converged on the
    /// pose) until the steps fall below 1e-4 rad, at most 30 steps. Default true: a cold solve
    /// puts the elbow where the reference has it, whichever attempt converged. Off for
    /// warm-started steps along a path, which keep the seed's elbow (least-norm steps, no
    /// self-motion).
    pub settle: bool,
    /// Whether a failure is diagnosed ([`IkFailure`]; a few more solves, only on failure).
    /// Default true; off for warm-started steps along a path, which diagnose only their final
    /// failure.
    pub diagnose: bool,
}

impl IkOptions {
    /// Whether residuals `ep` (m) and `er` (rad) meet the tolerances of this mode.
    pub fn met(&self, ep: f64, er: f64) -> bool {
        ep <= self.tolerance_m && (self.mode == IkMode::Position || er <= self.tolerance_rad)
    }

    /// These options for re-converging onto a pose from next to it: no null-space term, a
    /// short descent (the settling and self-motion steps).
    fn exact(&self) -> IkOptions {
        IkOptions {
            null_space_gain: 0.0,
            max_iterations: SETTLE_DESCENT_ITERATIONS,
            ..*self
        }
    }
}

impl IkOptions {
    /// For warm-started steps along a path, one period or one probe from the last solution:
    /// the seeded attempt only, at most 30 iterations, no settling along the self-motion and no
    /// diagnosis (the caller reports its own reason).
    pub fn warm_step() -> IkOptions {
        IkOptions {
            restarts: 0,
            settle: false,
            diagnose: false,
            max_iterations: 30,
            ..IkOptions::default()
        }
    }
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            mode: IkMode::Pose,
            tolerance_m: 1e-5,
            tolerance_rad: 1e-5,
            max_iterations: 100,
            restarts: 60,
            max_step_rad: 0.3,
            lambda_max: 0.05,
            manipulability_threshold: 0.002,
            seed: 0,
            null_space_gain: 0.2,
            settle: true,
            diagnose: true,
        }
    }
}

/// Why no solution was returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    #[error("the target is out of reach: {distance_m:.4} m beyond the arm's reach")]
    Unreachable { distance_m: f64 },
    #[error(
        "{cause} (no solution after {attempts} attempts: best residual {position_m:.2e} m, {orientation_rad:.2e} rad)"
    )]
    NotConverged {
        attempts: usize,
        position_m: f64,
        orientation_rad: f64,
        /// The best configuration found.
        best: Joints,
        /// What the diagnosis found when the solve failed ([`IkFailure`]).
        cause: Box<IkFailure>,
    },
    #[error("the target is not finite")]
    NotFinite,
}

/// Why a target within the reach bound has no solution, found by solving relaxed problems
/// after the real one failed ([`Robot::solve_ik`]): the position alone within the joint
/// limits, then the whole pose with the joint limits lifted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkFailure {
    /// Even the position alone cannot be reached within the joint limits.
    #[error("the position is out of the arm's reach within its joint limits")]
    PositionOutOfReach,
    /// The pose is reached only with a joint outside its limits: the one that would leave
    /// them furthest, and the value it would need.
    #[error(
        "the pose needs joint {joint} at {needed_rad:.3} rad, outside its limits [{lower_rad:.3}, {upper_rad:.3}] rad"
    )]
    JointLimits {
        joint: String,
        needed_rad: f64,
        lower_rad: f64,
        upper_rad: f64,
    },
    /// No solution even without limits, but the closest configuration within them holds a
    /// joint at a limit: the pose lies just beyond it (at the edge of what the limits allow).
    #[error(
        "the pose lies beyond joint {joint}'s limits [{lower_rad:.3}, {upper_rad:.3}] rad: the closest configuration within them has it at a limit"
    )]
    AtJointLimit {
        joint: String,
        lower_rad: f64,
        upper_rad: f64,
    },
    /// The position is reachable, but not with this orientation, even without joint limits.
    #[error("the position is reachable, but not with the requested orientation")]
    Orientation,
    /// Neither relaxed problem told (both solved: the solver missed a solution).
    #[error("the solver found no solution although the relaxed problems have one")]
    Missed,
    /// Not diagnosed ([`IkOptions::diagnose`] off).
    #[error("the solve did not converge")]
    NotDiagnosed,
}

/// A solution and how it was found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    pub q: Joints,
    pub iterations: usize,
    /// 0 when the seed converged.
    pub restarts: usize,
    pub position_error_m: f64,
    pub orientation_error_rad: f64,
}

/// Pose error at the TCP: position (m) and rotation vector (rad).
fn error(tcp: &Isometry3<f64>, target: &Isometry3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let dp = target.translation.vector - tcp.translation.vector;
    let dr = (target.rotation * tcp.rotation.inverse()).scaled_axis();
    (dp, dr)
}

impl Robot {
    /// Distance from the J2 axis origin (the shoulder) beyond which nothing is reachable: the
    /// sum of the chain's link lengths after the first joint. A quick, conservative reach test.
    pub fn reach_bound(&self) -> (Vector3<f64>, f64) {
        self.reach
    }

    /// [`Robot::reach_bound`] worked out from the chain (at load).
    pub(super) fn shoulder_and_reach(&self) -> (Vector3<f64>, f64) {
        let mut frames = [Isometry3::identity(); super::MAX_FRAMES];
        let n = self.frame_count().min(frames.len());
        let q = self.zeros();
        self.frames(&q, &mut frames[..n]);
        // The shoulder: the frame of the second movable joint.
        let second = self
            .segments
            .iter()
            .position(|s| s.axis.is_some_and(|(_, j)| j == 1))
            .map_or(0, |k| k + 1);
        let shoulder = frames[second].translation.vector;
        let mut reach = 0.0;
        for k in second..self.tcp_frame {
            reach += self.segments[k].origin.translation.vector.norm();
        }
        (shoulder, reach)
    }

    /// Solves for `target` (TCP pose in the base frame), starting from `seed`.
    ///
    /// # Errors
    /// [`IkError::Unreachable`] (with how far beyond the reach), [`IkError::NotConverged`]
    /// (with the best residuals and configuration), [`IkError::NotFinite`].
    pub fn solve_ik(
        &self,
        target: &Isometry3<f64>,
        seed: &Joints,
        opts: &IkOptions,
    ) -> Result<IkSolution, IkError> {
        let t = target.translation.vector;
        if !(t.iter().all(|v| v.is_finite())
            && target.rotation.coords.iter().all(|v| v.is_finite()))
        {
            return Err(IkError::NotFinite);
        }
        let (shoulder, reach) = self.reach_bound();
        let beyond = (t - shoulder).norm() - reach;
        if beyond > opts.tolerance_m {
            return Err(IkError::Unreachable { distance_m: beyond });
        }
        let mut rng = None;
        let mut best = (f64::INFINITY, f64::INFINITY, *seed);
        let mut iterations = 0;
        for attempt in 0..=opts.restarts {
            let start = if attempt == 0 {
                self.clamp(seed)
            } else {
                let rng = rng.get_or_insert_with(|| ChaCha8Rng::seed_from_u64(opts.seed));
                self.random_start(rng)
            };
            let (q, its, ep, er) = self.descend(target, start, opts);
            iterations += its;
            if opts.met(ep, er) {
                return Ok(self.settled(
                    target,
                    IkSolution {
                        q,
                        iterations,
                        restarts: attempt,
                        position_error_m: ep,
                        orientation_error_rad: er,
                    },
                    opts,
                ));
            }
            let score = |p: f64, r: f64| {
                p + if opts.mode == IkMode::Pose {
                    0.1 * r
                } else {
                    0.0
                }
            };
            if score(ep, er) < score(best.0, best.1) {
                best = (ep, er, q);
            }
        }
        // The best attempt came close: polish it with a longer descent (slow convergence near
        // a singularity or a limit, not a wrong branch).
        if best.0 < 1e-3 {
            let polish = IkOptions {
                max_iterations: opts.max_iterations * 4,
                ..*opts
            };
            let (q, its, ep, er) = self.descend(target, best.2, &polish);
            iterations += its;
            if opts.met(ep, er) {
                return Ok(self.settled(
                    target,
                    IkSolution {
                        q,
                        iterations,
                        restarts: opts.restarts,
                        position_error_m: ep,
                        orientation_error_rad: er,
                    },
                    opts,
                ));
            }
        }
        Err(IkError::NotConverged {
            attempts: opts.restarts + 1,
            position_m: best.0,
            orientation_rad: best.1,
            best: best.2,
            cause: Box::new(if opts.diagnose {
                self.diagnose(target, &best.2, opts)
            } else {
                IkFailure::NotDiagnosed
            }),
        })
    }

    /// A redundant arm's converged `solution` moved along its self-motion towards
    /// [`Robot::preferred_rad`] ([`IkOptions::settle`]): each step is the null-space step of
    /// [`null_space_step`] then a descent back onto the pose without it; the last step that
    /// still meets the tolerances within the limits is kept.
    fn settled(
        &self,
        target: &Isometry3<f64>,
        mut solution: IkSolution,
        opts: &IkOptions,
    ) -> IkSolution {
        if self.dof() <= MIN_DOF || !opts.settle || opts.null_space_gain <= 0.0 {
            return solution;
        }
        let exact = opts.exact();
        for _ in 0..SETTLE_STEPS {
            let (_, jac) = self.jacobian(&solution.q);
            let dn = null_space_step(&jac, &solution.q, &self.preferred_rad, opts.null_space_gain);
            let largest = dn.amax();
            if !(largest >= SETTLE_FLOOR_RAD && largest.is_finite()) {
                break;
            }
            let scale = (opts.max_step_rad / largest).min(1.0);
            let moved = self.clamp(&solution.q.map_indexed(|j, q| q + dn[j] * scale));
            let (q, its, ep, er) = self.descend(target, moved, &exact);
            solution.iterations += its;
            if !opts.met(ep, er) {
                break;
            }
            solution.q = q;
            solution.position_error_m = ep;
            solution.orientation_error_rad = er;
        }
        solution
    }

    /// Other solutions for `target` of a redundant arm, along its self-motion from the solution
    /// `q`: up to `steps` each way, each about `step_rad` of joint motion past the last
    /// (nearest first, alternating sides), each re-converged on the pose within the limits. A
    /// side ends where the self-motion meets a limit or a singularity. Empty for six joints.
    /// For callers that need a solution some other check accepts (a goal pose whose elbow is
    /// in an obstacle, when another swivel is clear).
    pub fn self_motion(
        &self,
        target: &Isometry3<f64>,
        q: &Joints,
        step_rad: f64,
        steps: usize,
        opts: &IkOptions,
    ) -> Vec<Joints> {
        let mut out = Vec::new();
        if self.dof() <= MIN_DOF || step_rad.is_nan() || step_rad <= 0.0 {
            return out;
        }
        let exact = opts.exact();
        let mut sides: [Option<(Joints, SVector<f64, MAX_DOF>)>; 2] = [None, None];
        for (k, side) in sides.iter_mut().enumerate() {
            let sign = if k == 0 { 1.0 } else { -1.0 };
            *side = self.null_direction(q).map(|n| (*q, n * sign));
        }
        for _ in 0..steps {
            for side in &mut sides {
                let Some((from, direction)) = side.take() else {
                    continue;
                };
                let moved = self.clamp(&from.map_indexed(|j, v| v + direction[j] * step_rad));
                let (next, _, ep, er) = self.descend(target, moved, &exact);
                let travelled = largest_step(&next, &from).1;
                if !opts.met(ep, er) || travelled < 0.25 * step_rad {
                    continue;
                }
                // Keep walking the same way: the null direction's sign is arbitrary.
                let Some(mut n) = self.null_direction(&next) else {
                    continue;
                };
                if n.dot(&direction) < 0.0 {
                    n = -n;
                }
                out.push(next);
                *side = Some((next, n));
            }
        }
        out
    }

    /// The unit direction of the Jacobian's null space at `q` (one dimension for seven joints
    /// and a full-rank Jacobian): the largest projection `(I − J⁺J) e_j` of a joint axis.
    fn null_direction(&self, q: &Joints) -> Option<SVector<f64, MAX_DOF>> {
        let (_, jac) = self.jacobian(q);
        let chol = (jac * jac.transpose()).cholesky()?;
        (0..self.dof())
            .map(|j| {
                let mut e = SVector::<f64, MAX_DOF>::zeros();
                e[j] = 1.0;
                e - jac.transpose() * chol.solve(&(jac * e))
            })
            .max_by(|a, b| a.norm().total_cmp(&b.norm()))
            .and_then(|n| n.try_normalize(1e-9))
    }

    /// Why `target` has no solution: solves the position alone within the limits, then the
    /// pose with the limits lifted, from `seed` with the same restarts ([`IkFailure`]). Only
    /// called after a failed solve.
    fn diagnose(&self, target: &Isometry3<f64>, seed: &Joints, opts: &IkOptions) -> IkFailure {
        let position_only = IkOptions {
            mode: IkMode::Position,
            ..*opts
        };
        let position_reached = opts.mode == IkMode::Pose
            && self
                .attempts(target, seed, &position_only, Limits::Joint)
                .is_some();
        if opts.mode == IkMode::Pose && !position_reached {
            return IkFailure::PositionOutOfReach;
        }
        let Some(q) = self.attempts(target, seed, opts, Limits::Lifted) else {
            // The best configuration within the limits (`seed`) against a limit: that joint.
            let at_limit =
                self.joints.iter().zip(seed).find(|(j, v)| {
                    (*v - j.lower_rad).abs() < 1e-9 || (*v - j.upper_rad).abs() < 1e-9
                });
            return match at_limit {
                Some((j, _)) => IkFailure::AtJointLimit {
                    joint: j.name.clone(),
                    lower_rad: j.lower_rad,
                    upper_rad: j.upper_rad,
                },
                None if opts.mode == IkMode::Pose => IkFailure::Orientation,
                None => IkFailure::PositionOutOfReach,
            };
        };
        // A revolute joint's value is equivalent modulo a full turn: report the excess left
        // after the best wrap.
        let mut worst: Option<(usize, f64, f64)> = None;
        for (j, joint) in self.joints.iter().enumerate() {
            let excess = |v: f64| (joint.lower_rad - v).max(v - joint.upper_rad).max(0.0);
            let turn = std::f64::consts::TAU;
            let needed = [q[j], q[j] - turn, q[j] + turn]
                .into_iter()
                .min_by(|a, b| excess(*a).total_cmp(&excess(*b)))
                .unwrap_or(q[j]);
            let e = excess(needed);
            if e > 0.0 && worst.is_none_or(|(_, _, w)| e > w) {
                worst = Some((j, needed, e));
            }
        }
        match worst {
            Some((j, needed_rad, _)) => IkFailure::JointLimits {
                joint: self.joints[j].name.clone(),
                needed_rad,
                lower_rad: self.joints[j].lower_rad,
                upper_rad: self.joints[j].upper_rad,
            },
            None => IkFailure::Missed,
        }
    }

    /// The seeded attempt and the random restarts, without the polish; the first converged
    /// configuration.
    fn attempts(
        &self,
        target: &Isometry3<f64>,
        seed: &Joints,
        opts: &IkOptions,
        limits: Limits,
    ) -> Option<Joints> {
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
        for attempt in 0..=opts.restarts {
            let start = if attempt == 0 {
                *seed
            } else {
                self.random_start(&mut rng)
            };
            let (q, _, ep, er) = self.descend_within(target, start, opts, limits);
            if opts.met(ep, er) {
                return Some(q);
            }
        }
        None
    }

    /// A random configuration within the limits (revolute ranges capped at ±π).
    fn random_start(&self, rng: &mut ChaCha8Rng) -> Joints {
        Joints::from_fn(self.dof(), |j| {
            let (lo, hi) = (self.joints[j].lower_rad, self.joints[j].upper_rad);
            let (lo, hi) = (lo.max(-std::f64::consts::PI), hi.min(std::f64::consts::PI));
            rng.random_range(lo..=hi)
        })
    }

    /// One damped descent from `q` within the joint limits; returns the final configuration,
    /// iterations and residuals.
    fn descend(
        &self,
        target: &Isometry3<f64>,
        q: Joints,
        opts: &IkOptions,
    ) -> (Joints, usize, f64, f64) {
        self.descend_within(target, q, opts, Limits::Joint)
    }

    /// [`Robot::descend`] with the joint limits enforced or lifted (for the diagnosis).
    fn descend_within(
        &self,
        target: &Isometry3<f64>,
        mut q: Joints,
        opts: &IkOptions,
        limits: Limits,
    ) -> (Joints, usize, f64, f64) {
        let n = self.dof();
        let (lower, upper): (Joints, Joints) = match limits {
            Limits::Joint => (
                Joints::from_fn(n, |j| self.joints[j].lower_rad),
                Joints::from_fn(n, |j| self.joints[j].upper_rad),
            ),
            Limits::Lifted => (
                Joints::splat(n, f64::NEG_INFINITY),
                Joints::splat(n, f64::INFINITY),
            ),
        };
        let mut checkpoint = f64::INFINITY;
        for it in 0..opts.max_iterations {
            crate::preempt::point();
            let (tcp, jac) = self.jacobian(&q);
            let (dp, dr) = error(&tcp, target);
            let (ep, er) = (dp.norm(), dr.norm());
            let done = opts.met(ep, er);
            if done {
                return (q, it, ep, er);
            }
            // Stagnation: a descent that has not reduced its error by a tenth over the last
            // STAGNATION_WINDOW iterations sits in a local minimum (or at a limit) far from the
            // target; a restart costs less than the remaining iterations.
            let e = ep + 0.1 * er;
            if it % STAGNATION_WINDOW == 0 {
                if it > 0 && e > 0.9 * checkpoint && e > STAGNATION_FLOOR_M {
                    return (q, it, ep, er);
                }
                checkpoint = e;
            }
            // Joints held at a limit by the step's direction are taken out of the Jacobian
            // (their columns zeroed) and the step solved again: clamping them afterwards would
            // leave the others solving for a motion that cannot happen, and the descent stalls.
            let mut jac = jac;
            let mut dq = SVector::<f64, MAX_DOF>::zeros();
            for _ in 0..n {
                dq = match opts.mode {
                    IkMode::Pose => {
                        let jjt: Matrix6<f64> = jac * jac.transpose();
                        let e = Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z);
                        // One factorisation at the floor damping gives the manipulability
                        // too (det = Π Lᵢᵢ²); a second only when the singularity term adds
                        // damping.
                        let floor = damping(f64::INFINITY, 0.0, opts);
                        let Some(chol) = (jjt + Matrix6::identity() * floor).cholesky() else {
                            break;
                        };
                        let w = chol.l_dirty().diagonal().iter().product::<f64>().abs();
                        let lambda_sq = damping(w, ep + 0.1 * er, opts);
                        let solved = if lambda_sq > floor {
                            let Some(chol) = (jjt + Matrix6::identity() * lambda_sq).cholesky()
                            else {
                                break;
                            };
                            chol.solve(&e)
                        } else {
                            chol.solve(&e)
                        };
                        jac.transpose() * solved
                    }
                    IkMode::Position => {
                        let jp: SMatrix<f64, 3, MAX_DOF> = jac.fixed_rows::<3>(0).into_owned();
                        let jjt = jp * jp.transpose();
                        let w = jjt.determinant().max(0.0).sqrt();
                        let lambda_sq = damping(w, ep, opts);
                        let Some(chol) =
                            (jjt + nalgebra::Matrix3::identity() * lambda_sq).cholesky()
                        else {
                            break;
                        };
                        jp.transpose() * chol.solve(&dp)
                    }
                };
                let mut held = false;
                for j in 0..n {
                    let pushes_out =
                        (q[j] <= lower[j] && dq[j] < 0.0) || (q[j] >= upper[j] && dq[j] > 0.0);
                    if pushes_out && jac.column(j).iter().any(|x| *x != 0.0) {
                        jac.column_mut(j).fill(0.0);
                        held = true;
                    }
                }
                if !held {
                    break;
                }
            }
            if n > MIN_DOF && opts.null_space_gain > 0.0 && e > NULL_SPACE_BELOW_M {
                dq += null_space_step(&jac, &q, &self.preferred_rad, opts.null_space_gain);
            }
            let largest = dq.amax();
            let scale = if largest > opts.max_step_rad {
                opts.max_step_rad / largest
            } else {
                1.0
            };
            if !(largest * scale).is_finite() {
                break;
            }
            for j in 0..n {
                q[j] = (q[j] + dq[j] * scale).clamp(lower[j], upper[j]);
            }
        }
        let (tcp, _) = self.jacobian(&q);
        let (dp, dr) = error(&tcp, target);
        (q, opts.max_iterations, dp.norm(), dr.norm())
    }
}

/// Below this task error (m, rotation weighted 0.1 m/rad) a redundant arm's descent takes no
/// null-space step: the last iterations converge as for six joints, and a warm start already
/// this close (the next waypoint of a path) moves by the least-norm step alone — no
/// self-motion, so the elbow does not jump between neighbouring waypoints.
const NULL_SPACE_BELOW_M: f64 = 1e-3;

/// The null-space step of a redundant arm: `(I − J⁺ J) k (q_pref − q)` with the damped
/// pseudo-inverse `J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹` (Liégeois' gradient projection; the cost is the
/// squared distance to the preferred configuration). A joint whose column is zero (held at a
/// limit, or past the joint count) gets no share. It moves the arm along its self-motion
/// without changing the TCP pose to first order.
fn null_space_step(
    jac: &Jacobian,
    q: &Joints,
    preferred: &Joints,
    gain: f64,
) -> SVector<f64, MAX_DOF> {
    let mut z = SVector::<f64, MAX_DOF>::zeros();
    for j in 0..q.len() {
        if jac.column(j).iter().any(|x| *x != 0.0) {
            z[j] = gain * (preferred[j] - q[j]);
        }
    }
    let jjt: Matrix6<f64> = jac * jac.transpose() + Matrix6::identity() * NULL_SPACE_DAMPING;
    match jjt.cholesky() {
        Some(chol) => z - jac.transpose() * chol.solve(&(jac * z)),
        None => SVector::zeros(),
    }
}

/// Settling ([`IkOptions::settle`]): at most this many null-space steps, each followed by a
/// descent of at most [`SETTLE_DESCENT_ITERATIONS`]; it stops once a step is below
/// [`SETTLE_FLOOR_RAD`].
const SETTLE_STEPS: usize = 30;
const SETTLE_DESCENT_ITERATIONS: usize = 10;
const SETTLE_FLOOR_RAD: f64 = 1e-4;

/// Damping `λ²` of the null-space projector: small, so the projection is near exact away from
/// singularities and bounded at them.
const NULL_SPACE_DAMPING: f64 = 1e-6;

/// Whether a descent keeps the joints within their limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Limits {
    Joint,
    /// Lifted: only for [`Robot::diagnose`].
    Lifted,
}

/// Iterations over which a descent must reduce its error by a tenth (see [`Robot::descend`]).
const STAGNATION_WINDOW: usize = 10;
/// Below this error (m, rotation weighted 0.1 m/rad) a slow descent is converging, not stuck.
const STAGNATION_FLOOR_M: f64 = 1e-3;

/// `λ²` for manipulability `w` and error size `e` (m, with rotation weighted 0.1 m/rad):
/// the singularity term fades as the error falls below 1 cm, so the last iterations are
/// Gauss–Newton steps and converge quadratically (module docs).
fn damping(w: f64, e: f64, opts: &IkOptions) -> f64 {
    let floor = 1e-12;
    if w < opts.manipulability_threshold {
        let f = 1.0 - w / opts.manipulability_threshold;
        floor + opts.lambda_max * opts.lambda_max * f * f * (e / 0.01).min(1.0).powi(2)
    } else {
        floor
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    #[test]
    fn ik_recovers_a_known_pose_and_reports_unreachable_ones() {
        let r = Robot::bundled().expect("loads");
        let q = Joints::from([0.4, 0.3, 1.4, -0.5, 0.9, 0.2]);
        let target = r.tcp_pose(&q);
        let home = Joints::from(crate::robot::HOME_RAD);
        let s = r
            .solve_ik(&target, &home, &IkOptions::default())
            .expect("solves");
        let got = r.tcp_pose(&s.q);
        assert!((got.translation.vector - target.translation.vector).norm() < 1e-5);
        assert!(r.within_limits(&s.q));
        let far = Isometry3::translation(3.0, 0.0, 0.5);
        assert!(matches!(
            r.solve_ik(&far, &home, &IkOptions::default()),
            Err(IkError::Unreachable { distance_m }) if distance_m > 1.5
        ));
        let nan = Isometry3::translation(f64::NAN, 0.0, 0.5);
        assert_eq!(
            r.solve_ik(&nan, &home, &IkOptions::default()),
            Err(IkError::NotFinite)
        );
    }

    #[test]
    fn a_failure_says_whether_the_reach_or_a_joint_limit_is_the_cause() {
        let mut r = Robot::bundled().expect("loads");
        let home = Joints::from(crate::robot::HOME_RAD);
        let opts = IkOptions::default();
        // The flange joint narrowed to ±0.1 rad: the tool's position is still reachable, the
        // pose turned 1 rad about the flange only with J6 (or its wrist-flipped twin at
        // 1 − π) outside the limits.
        r.joints[5].lower_rad = -0.1;
        r.joints[5].upper_rad = 0.1;
        let turned = Joints::from([0.3, 0.4, 1.2, 0.2, 0.8, 1.0]);
        match r.solve_ik(&r.tcp_pose(&turned), &home, &opts) {
            Err(IkError::NotConverged { cause, .. }) => match *cause {
                IkFailure::JointLimits {
                    joint, needed_rad, ..
                } => {
                    assert_eq!(joint, r.joints[5].name);
                    assert!(needed_rad.abs() > 0.9, "{needed_rad}");
                }
                other => panic!("expected a joint-limit failure, got {other:?}"),
            },
            other => panic!("expected a joint-limit failure, got {other:?}"),
        }
        // With the base joint narrowed to ±0.2 rad, a point to the arm's side is inside the
        // reach bound, yet no configuration within the limits puts the tool there.
        r.joints[0].lower_rad = -0.2;
        r.joints[0].upper_rad = 0.2;
        let inside =
            Isometry3::from_parts(Translation3::new(0.0, 0.4, 0.3), r.tcp_pose(&home).rotation);
        let e = r.solve_ik(&inside, &home, &opts).expect_err("unreachable");
        assert!(
            matches!(&e, IkError::NotConverged { cause, .. } if **cause == IkFailure::PositionOutOfReach),
            "{e:?}"
        );
        assert!(e.to_string().contains("out of the arm's reach"), "{e}");
    }

    #[test]
    fn position_mode_ignores_orientation() {
        let r = Robot::bundled().expect("loads");
        let home = Joints::from(crate::robot::HOME_RAD);
        let target = Isometry3::translation(0.4, 0.1, 0.3);
        let opts = IkOptions {
            mode: IkMode::Position,
            ..IkOptions::default()
        };
        let s = r.solve_ik(&target, &home, &opts).expect("solves");
        assert!((r.tcp_pose(&s.q).translation.vector - target.translation.vector).norm() < 1e-5);
    }
}
