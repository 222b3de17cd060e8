//! Why a command was not executed: a closed vocabulary ([`What`]) carrying the numbers and
//! the indices of what was found, written out in words only when it becomes the session's
//! reason — never per rejected candidate, so that a step that holds allocates nothing.

use std::fmt::Write as _;

use super::*;

/// What a failed safety check found (module docs, 3–4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum What {
    /// No candidate at all.
    NoCommand,
    /// No IK solution near the arm for the TCP there (m).
    NoIk { tip_m: Point3<f64> },
    /// The IK solution jumps (a singularity or the reach's edge).
    IkJump,
    /// The arm is at a singularity.
    Singular,
    /// The TCP's step needs these shares of a velocity and an acceleration limit.
    StepLimits { velocity: f64, acceleration: f64 },
    /// The joint-space path's step needs these shares.
    JointPathLimits { velocity: f64, acceleration: f64 },
    /// Joint `joint` would pass its position limit by `excess_rad`.
    PastLimit { joint: usize, excess_rad: f64 },
    /// An obstacle is predicted to come within `clearance_m` of the arm within `dwell_s` of
    /// its stopping.
    Dwell { clearance_m: f64, dwell_s: f64 },
    /// Link `link` would come within `clearance_m` of `nearest` at `t_s`, keeping `keep_m`.
    Near {
        link: usize,
        clearance_m: f64,
        nearest: crate::robot::collision::Nearest,
        t_s: f64,
        keep_m: f64,
    },
    /// Link `link` cannot be certified clear of `nearest` between the two times.
    Uncertified {
        link: usize,
        nearest: crate::robot::collision::Nearest,
        from_s: f64,
        to_s: f64,
    },
    /// Two links would come within `distance_m` of each other.
    SelfNear {
        link_a: usize,
        link_b: usize,
        distance_m: f64,
    },
    /// The arm cannot be certified clear of itself between the two times.
    SelfUncertified { from_s: f64, to_s: f64 },
    /// No joint-space path from here yet (the last search's reason: the session's
    /// `joint_failure_why`).
    NoJointPathYet,
    /// At rest, planning a joint-space path.
    PlanningJointPath,
    /// Braking for a joint-space path.
    BrakingForJointPath,
}

/// A safety check that failed: what, and the clearance it found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Hazard {
    pub(super) what: What,
    pub(super) clearance_m: f64,
    /// Whether it is the robot's own (its kinematics or itself): waiting does not help.
    pub(super) own: bool,
}

impl Hazard {
    /// A motion the joints cannot make (IK, limits): no clearance was measured.
    pub(super) fn kinematic(what: What) -> Hazard {
        Hazard {
            what,
            clearance_m: f64::NEG_INFINITY,
            own: true,
        }
    }

    /// A step beyond the joints' velocity or acceleration limits: a slower one may do, so it
    /// is not the robot's own for re-planning.
    pub(super) fn limits(what: What) -> Hazard {
        Hazard {
            what,
            clearance_m: f64::NEG_INFINITY,
            own: false,
        }
    }

    pub(super) fn obstacle(what: What, clearance_m: f64) -> Hazard {
        Hazard {
            what,
            clearance_m,
            own: false,
        }
    }

    /// The robot against itself.
    pub(super) fn own(what: What, clearance_m: f64) -> Hazard {
        Hazard {
            what,
            clearance_m,
            own: true,
        }
    }

    /// No clearance was measured: the joints could not make the motion.
    pub(super) fn is_kinematic(&self) -> bool {
        self.clearance_m == f64::NEG_INFINITY
    }
}

impl What {
    /// Its class, as a session's reason.
    pub(super) fn code(&self) -> ReasonCode {
        match self {
            What::NoCommand => ReasonCode::NoCommand,
            What::NoIk { .. } => ReasonCode::NoIkSolution,
            What::IkJump => ReasonCode::IkJump,
            What::Singular => ReasonCode::Singular,
            What::StepLimits { .. } | What::JointPathLimits { .. } => ReasonCode::JointLimits,
            What::PastLimit { .. } => ReasonCode::PositionLimit,
            What::Dwell { .. } => ReasonCode::ObstacleDwell,
            What::Near { .. } => ReasonCode::ObstacleNear,
            What::Uncertified { .. } => ReasonCode::ObstacleUncertified,
            What::SelfNear { .. } => ReasonCode::SelfNear,
            What::SelfUncertified { .. } => ReasonCode::SelfUncertified,
            What::NoJointPathYet => ReasonCode::NoJointPathYet,
            What::PlanningJointPath => ReasonCode::PlanningJointPath,
            What::BrakingForJointPath => ReasonCode::BrakingForJointPath,
        }
    }
}

impl Session {
    /// `what` becomes the session's reason.
    pub(super) fn say(&mut self, what: &What) {
        let code = what.code();
        let mut text = std::mem::take(self.reason.write(code));
        self.write_what(what, &mut text);
        *self.reason.write(code) = text;
    }

    /// Writes `what` in words (the text the API reports), naming links and obstacles as the
    /// session knows them now.
    pub(super) fn write_what(&self, what: &What, out: &mut String) {
        // Writing into a String cannot fail.
        let _ = match *what {
            What::NoCommand => out.write_str("no command"),
            What::NoIk { tip_m } => write!(
                out,
                "joint motion: no IK solution near the arm for the TCP at ({:.0}, {:.0}, {:.0}) mm",
                tip_m.x * 1e3,
                tip_m.y * 1e3,
                tip_m.z * 1e3
            ),
            What::IkJump => out.write_str(
                "joint motion: the IK solution jumps (a singularity or the reach's edge)",
            ),
            What::Singular => out.write_str("joint motion: the arm is at a singularity"),
            What::StepLimits {
                velocity,
                acceleration,
            } => write!(
                out,
                "joint limits: the TCP's step needs {:.0} % of a velocity and {:.0} % of an acceleration limit",
                velocity * 100.0,
                acceleration * 100.0
            ),
            What::JointPathLimits {
                velocity,
                acceleration,
            } => write!(
                out,
                "joint limits: the joint-space path needs {:.0} % of a velocity and {:.0} % of an acceleration limit",
                velocity * 100.0,
                acceleration * 100.0
            ),
            What::PastLimit { joint, excess_rad } => write!(
                out,
                "joint limits: {} would pass its limit by {excess_rad:.4} rad",
                self.robot.joints[joint].name
            ),
            What::Dwell {
                clearance_m,
                dwell_s,
            } => write!(
                out,
                "an obstacle is predicted to come within {:.1} mm of the arm within {dwell_s:.2} s of it stopping",
                clearance_m * 1e3
            ),
            What::Near {
                link,
                clearance_m,
                nearest,
                t_s,
                keep_m,
            } => {
                let _ = write!(
                    out,
                    "{} would come within {:.1} mm of ",
                    self.robot.links[link].name,
                    clearance_m * 1e3
                );
                self.write_nearest(nearest, out);
                write!(
                    out,
                    " at t = {t_s:.2} s (keeps {:.1} mm)",
                    keep_m.max(0.0) * 1e3
                )
            }
            What::Uncertified {
                link,
                nearest,
                from_s,
                to_s,
            } => {
                let _ = write!(
                    out,
                    "{} cannot be certified clear of ",
                    self.robot.links[link].name
                );
                self.write_nearest(nearest, out);
                write!(out, " between t = {from_s:.2} and {to_s:.2} s")
            }
            What::SelfNear {
                link_a,
                link_b,
                distance_m,
            } => write!(
                out,
                "self-collision: {} and {} would come within {:.1} mm",
                self.robot.links[link_a].name,
                self.robot.links[link_b].name,
                distance_m * 1e3
            ),
            What::SelfUncertified { from_s, to_s } => write!(
                out,
                "self-collision: the arm cannot be certified clear of itself between t = {from_s:.2} and {to_s:.2} s"
            ),
            What::NoJointPathYet => write!(
                out,
                "no joint-space path from here yet: {}",
                self.joint_failure_why
            ),
            What::PlanningJointPath => out.write_str("at rest, planning a joint-space path"),
            What::BrakingForJointPath => out.write_str("braking for a joint-space path"),
        };
    }

    /// What a link is near: the floor, a known obstacle by index, a track by its id.
    pub(super) fn write_nearest(
        &self,
        nearest: crate::robot::collision::Nearest,
        out: &mut String,
    ) {
        let _ = match nearest {
            crate::robot::collision::Nearest::Floor => out.write_str("the floor"),
            crate::robot::collision::Nearest::Obstacle(j) => self.write_obstacle_name(j, out),
        };
    }

    /// An obstacle as a reason names it: `obstacle j` for a known one, the track's id.
    pub(super) fn write_obstacle_name(&self, j: usize, out: &mut String) -> std::fmt::Result {
        if j >= self.known.len()
            && let Some((id, _)) = self.tracker.iter().nth(j - self.known.len())
        {
            return write!(out, "`{id}`");
        }
        write!(out, "obstacle {j}")
    }
}
