//! armplan: collision-free, re-planned motion for 6- and 7-joint robot arms, after the hybrid
//! SDS + FC-DWA planner of Li et al. (*Research on Three-Dimensional Global Dynamic Path
//! Planning Algorithm for Mobile Intelligent Agent*), read as `docs/design.md` records
//! (cited as *design §N*).
//!
//! The layers, from the ground up: [`geometry`] (the scene and exact clearances), [`plan`]
//! (the point planners: SDS, the dynamic window, FC-DWA, the baselines), [`robot`] (URDF,
//! kinematics, IK, collision geometry, timing, the continuous whole-arm check), [`motion`]
//! (the arm pipeline: a TCP plan made into a checked joint trajectory, re-planned or planned
//! in joint space when it must be), [`scenario`] (files and their runner), [`online`]
//! (sessions stepped once per control period), [`moveit`] (MoveIt's scene and request
//! messages), [`export`], [`bench`](mod@bench) and [`serve`] (the HTTP
//! service).
//!
//! Plan the paper's §5 scene for the bundled arm and check what comes back:
//!
//! ```
//! use armplan::plan::{PlanContext, PlannerKind};
//! use armplan::scenario::{Scenario, runner};
//!
//! let scenario = Scenario::resolve("arm-paper").expect("bundled");
//! let run = runner::run(&scenario, PlannerKind::Sds, PlanContext::new(0, None));
//! let done = run.outcome().expect("planned");
//! let arm = done.arm.as_ref().expect("an arm scenario gives a joint trajectory");
//! // The motion ends at the goal, at rest, and keeps the safety margin everywhere on it.
//! let tcp_end = arm.trajectory.tcp_m.last().expect("points");
//! assert!((tcp_end - scenario.request.problem.goal).norm() < 1e-4);
//! let rest = arm.trajectory.velocities_rad_s.last().expect("points");
//! assert!(rest.iter().all(|v| v.abs() < 1e-9));
//! assert!(arm.min_clearance.distance_m >= scenario.request.arm.safety_margin_m);
//! ```
#![forbid(unsafe_code)]

pub mod bench;
pub mod export;
pub mod geometry;
pub mod motion;
pub mod moveit;
pub mod online;
pub mod plan;
pub mod preempt;
pub mod request;
pub mod robot;
pub mod scenario;
pub mod serve;
pub mod validate;
