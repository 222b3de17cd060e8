//! Damped-least-squares inverse kinematics, armplan's own (k's Jacobian solver takes undamped
//! Newton steps and flips wrist branches near singularities; ROBOT.md).
//!
//! Each iteration takes `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e` with `e` the pose error at the TCP
//! (position, then the rotation vector of `R_target R⁻¹`; position only in
//! [`IkMode::Position`]). The damping grows near singularities (Nakamura–Hanafusa): with the
//! manipulability `w = sqrt(det(J Jᵀ))`, `λ² = λ_max² (1 − w/w₀)²` below `w₀` and a small floor
//! above, scaled down as the error falls below 1 cm (as Levenberg–Marquardt scales its damping
//! with the error) so that the final steps converge quadratically. The step is clamped to `max_step_rad` per joint (scaled as a whole, so the direction is
//! kept) and joint limits are enforced after every step. It starts from a seed (warm start, e.g.
//! the previous waypoint's solution) and, if that does not converge, restarts from random
//! configurations within the limits drawn from `ChaCha8Rng` seeded with [`IkOptions::seed`].
//!
//! # Caps
//!
//! `max_iterations` per attempt, `restarts` random restarts. Allocation-free (6×6 fixed-size
//! matrices on the stack).

use nalgebra::{Isometry3, Matrix3x6, Matrix6, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{DOF, Robot};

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
    /// ... and the orientation error below this (rad). Default 1e-4.
    pub tolerance_rad: f64,
    /// Iterations per attempt. Default 100.
    pub max_iterations: usize,
    /// Random restarts after the seeded attempt. Default 30.
    pub restarts: usize,
    /// Largest change of any joint per iteration (rad). Default 0.3.
    pub max_step_rad: f64,
    /// Largest damping. Default 0.05.
    pub lambda_max: f64,
    /// Manipulability below which the damping grows. Default 0.002.
    pub manipulability_threshold: f64,
    /// Seed of the restarts.
    pub seed: u64,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            mode: IkMode::Pose,
            tolerance_m: 1e-5,
            tolerance_rad: 1e-4,
            max_iterations: 100,
            restarts: 30,
            max_step_rad: 0.3,
            lambda_max: 0.05,
            manipulability_threshold: 0.002,
            seed: 0,
        }
    }
}

/// Why no solution was returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    #[error("the target is out of reach: {distance_m:.4} m beyond the arm's reach")]
    Unreachable { distance_m: f64 },
    #[error(
        "did not converge after {attempts} attempts: best residual {position_m:.2e} m, {orientation_rad:.2e} rad"
    )]
    NotConverged {
        attempts: usize,
        position_m: f64,
        orientation_rad: f64,
        /// The best configuration found.
        best: [f64; DOF],
    },
    #[error("the target is not finite")]
    NotFinite,
}

/// A solution and how it was found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    pub q: [f64; DOF],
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
        let mut frames = [Isometry3::identity(); super::MAX_FRAMES];
        let n = self.frame_count().min(frames.len());
        let q = [0.0; DOF];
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
        seed: &[f64; DOF],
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
                std::array::from_fn(|j| {
                    let (lo, hi) = (self.joints[j].lower_rad, self.joints[j].upper_rad);
                    let (lo, hi) = (lo.max(-std::f64::consts::PI), hi.min(std::f64::consts::PI));
                    rng.random_range(lo..=hi)
                })
            };
            let (q, its, ep, er) = self.descend(target, start, opts);
            iterations += its;
            if ep <= opts.tolerance_m && (opts.mode == IkMode::Position || er <= opts.tolerance_rad)
            {
                return Ok(IkSolution {
                    q,
                    iterations,
                    restarts: attempt,
                    position_error_m: ep,
                    orientation_error_rad: er,
                });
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
            if ep <= opts.tolerance_m && (opts.mode == IkMode::Position || er <= opts.tolerance_rad)
            {
                return Ok(IkSolution {
                    q,
                    iterations,
                    restarts: opts.restarts,
                    position_error_m: ep,
                    orientation_error_rad: er,
                });
            }
        }
        Err(IkError::NotConverged {
            attempts: opts.restarts + 1,
            position_m: best.0,
            orientation_rad: best.1,
            best: best.2,
        })
    }

    /// One damped descent from `q`; returns the final configuration, iterations and residuals.
    fn descend(
        &self,
        target: &Isometry3<f64>,
        mut q: [f64; DOF],
        opts: &IkOptions,
    ) -> ([f64; DOF], usize, f64, f64) {
        for it in 0..opts.max_iterations {
            let (tcp, jac) = self.jacobian(&q);
            let (dp, dr) = error(&tcp, target);
            let (ep, er) = (dp.norm(), dr.norm());
            let done = ep <= opts.tolerance_m
                && (opts.mode == IkMode::Position || er <= opts.tolerance_rad);
            if done {
                return (q, it, ep, er);
            }
            // Joints held at a limit by the step's direction are taken out of the Jacobian
            // (their columns zeroed) and the step solved again: clamping them afterwards would
            // leave the others solving for a motion that cannot happen, and the descent stalls.
            let mut jac = jac;
            let mut dq = Vector6::zeros();
            for _ in 0..DOF {
                dq = match opts.mode {
                    IkMode::Pose => {
                        let jjt: Matrix6<f64> = jac * jac.transpose();
                        let w = jjt.determinant().max(0.0).sqrt();
                        let lambda_sq = damping(w, ep + 0.1 * er, opts);
                        let e = Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z);
                        let Some(chol) = (jjt + Matrix6::identity() * lambda_sq).cholesky() else {
                            break;
                        };
                        jac.transpose() * chol.solve(&e)
                    }
                    IkMode::Position => {
                        let jp: Matrix3x6<f64> = jac.fixed_rows::<3>(0).into_owned();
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
                for j in 0..DOF {
                    let joint = &self.joints[j];
                    let pushes_out = (q[j] <= joint.lower_rad && dq[j] < 0.0)
                        || (q[j] >= joint.upper_rad && dq[j] > 0.0);
                    if pushes_out && jac.column(j).iter().any(|x| *x != 0.0) {
                        jac.column_mut(j).fill(0.0);
                        held = true;
                    }
                }
                if !held {
                    break;
                }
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
            for j in 0..DOF {
                q[j] = self.joints[j].clamp(q[j] + dq[j] * scale);
            }
        }
        let (tcp, _) = self.jacobian(&q);
        let (dp, dr) = error(&tcp, target);
        (q, opts.max_iterations, dp.norm(), dr.norm())
    }
}

/// `λ²` for manipulability `w` and error size `e` (m, with rotation weighted 0.1 m/rad):
/// the singularity term fades as the error falls below 1 cm, so the last iterations are
/// Gauss–Newton steps and converge quadratically (module docs).
fn damping(w: f64, e: f64, opts: &IkOptions) -> f64 {
    let floor = 1e-12;
    if w < opts.manipulability_threshold {
        let f = 1.0 - w / opts.manipulability_threshold;
        floor + opts.lambda_max * opts.lambda_max * f * f * (e / 0.01).min(1.0)
    } else {
        floor
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ik_recovers_a_known_pose_and_reports_unreachable_ones() {
        let r = Robot::bundled().expect("loads");
        let q = [0.4, 0.3, 1.4, -0.5, 0.9, 0.2];
        let target = r.tcp_pose(&q);
        let home = crate::robot::HOME_RAD;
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
    fn position_mode_ignores_orientation() {
        let r = Robot::bundled().expect("loads");
        let home = crate::robot::HOME_RAD;
        let target = Isometry3::translation(0.4, 0.1, 0.3);
        let opts = IkOptions {
            mode: IkMode::Position,
            ..IkOptions::default()
        };
        let s = r.solve_ik(&target, &home, &opts).expect("solves");
        assert!((r.tcp_pose(&s.q).translation.vector - target.translation.vector).norm() < 1e-5);
    }
}
