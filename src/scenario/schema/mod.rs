//! The raw scenario file, as written (serde), and its one conversion into a validated
//! [`Scenario`] in SI units.

use std::collections::BTreeMap;

use nalgebra::Point3;
use serde::Deserialize;

use super::{Expectation, Request, Scenario};
use crate::geometry::{Motion, Obstacle, Scene, Workspace};
use crate::plan::apf::ApfParams;
use crate::plan::dwa::{Aim, DistMode, DwaParams, ObstaclePrediction, YawHeading};
use crate::plan::fuzzy::Weights;
use crate::plan::rrt::RrtParams;
use crate::plan::sds::{Anneal, SdsParams};
use crate::plan::{AgentParams, PlannerKind, PlannerParams, Problem};
use crate::validate::{self, FieldError};

mod params;
mod shape;

pub use self::params::Overrides;
use self::params::*;
pub use self::shape::{
    MAX_MESH_TRIANGLES, MAX_MESH_VERTICES, MeshFields, SHAPES, ShapeFields, inline_mesh, shaped,
};

/// Units of every length in a scenario file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Units {
    #[serde(rename = "m")]
    Metres,
    #[serde(rename = "mm")]
    Millimetres,
}

impl Units {
    /// Metres per file unit.
    pub fn to_si(self) -> f64 {
        match self {
            Units::Metres => 1.0,
            Units::Millimetres => 1e-3,
        }
    }

    pub fn symbol(self) -> &'static str {
        match self {
            Units::Metres => "m",
            Units::Millimetres => "mm",
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawScenario {
    name: String,
    #[serde(default)]
    description: String,
    units: Units,
    #[serde(default)]
    planner: Option<String>,
    #[serde(default)]
    robot: Option<String>,
    start: [f64; 3],
    goal: [f64; 3],
    workspace: RawWorkspace,
    #[serde(default)]
    obstacles: Vec<RawObstacle>,
    #[serde(default)]
    agent: RawAgent,
    #[serde(default)]
    sds: RawSds,
    #[serde(default)]
    dwa: RawDwa,
    #[serde(default)]
    apf: RawApf,
    #[serde(default)]
    rrt: RawRrt,
    #[serde(default)]
    arm: RawArm,
    #[serde(default)]
    expect: BTreeMap<String, Expectation>,
}

/// `[arm]`: whole-arm check options of an arm scenario.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawArm {
    /// Whole-arm clearance every trajectory point keeps (file units; default: the robot's).
    safety_margin: Option<f64>,
    /// Whether the joint-space fallback may make the plan (default true; `ArmOptions`).
    fallback: Option<bool>,
    /// Fractions of the joint velocity and acceleration limits (0 < f <= 1, default 1).
    velocity_scaling: Option<f64>,
    acceleration_scaling: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWorkspace {
    min: [f64; 3],
    max: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObstacle {
    center: [f64; 3],
    /// `sphere` (default), `box`, `cylinder`, `capsule` or `mesh` ([`shaped`]).
    #[serde(default)]
    shape: Option<String>,
    #[serde(default)]
    radius: Option<f64>,
    /// A box's full sizes.
    #[serde(default)]
    size: Option<[f64; 3]>,
    /// A cylinder's or capsule's length along its own z.
    #[serde(default)]
    length: Option<f64>,
    #[serde(default)]
    quaternion_xyzw: Option<[f64; 4]>,
    /// A mesh file (STL, OBJ, COLLADA): a path relative to the scenario file, `file://` or
    /// `package://` (the robot's package paths); its coordinates in metres, as a URDF's.
    #[serde(default)]
    mesh: Option<String>,
    /// The mesh file's scale along its x, y, z (default 1).
    #[serde(default)]
    scale: Option<[f64; 3]>,
    /// An inline mesh's vertices (file units, the mesh's own frame) and triangles.
    #[serde(default)]
    vertices: Option<Vec<[f64; 3]>>,
    #[serde(default)]
    triangles: Option<Vec<[u32; 3]>>,
    #[serde(default)]
    motion: Option<RawMotion>,
    /// Whether its motion is known to the planner (default); `false`: an online session
    /// only observes it (`armplan simulate`), offline planners know it as always.
    #[serde(default)]
    known: Option<bool>,
}

#[derive(Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
enum RawMotion {
    /// Back and forth: either about `center` along `axis` by `amplitude`, or from `center` to
    /// `to`.
    Shuttle {
        speed: f64,
        #[serde(default)]
        axis: Option<[f64; 3]>,
        #[serde(default)]
        amplitude: Option<f64>,
        #[serde(default)]
        to: Option<[f64; 3]>,
    },
    Velocity {
        velocity: [f64; 3],
    },
    /// From `center` at t = 0 straight to each point in turn, arriving at its time (s),
    /// then held there.
    Waypoints {
        times: Vec<f64>,
        points: Vec<[f64; 3]>,
    },
}

impl RawScenario {
    pub(super) fn validate(
        self,
        file: &str,
        robot_options: &crate::robot::LoadOptions,
    ) -> Result<Scenario, FieldError> {
        if self.name.trim().is_empty() {
            return Err(FieldError::new("name", "must not be empty"));
        }
        let k = self.units.to_si();
        let si = |field: &str, v: [f64; 3]| -> Result<Point3<f64>, FieldError> {
            Ok(validate::point(field, v)? * k)
        };
        // Checked in the file's own units (the message quotes the file's numbers).
        for k in 0..3 {
            let (lo, hi) = (self.workspace.min[k], self.workspace.max[k]);
            if lo.is_finite() && hi.is_finite() && lo >= hi {
                return Err(FieldError::new(
                    format!("workspace.max[{k}]"),
                    format!(
                        "must be greater than workspace.min[{k}] ({hi} {u} <= {lo} {u})",
                        u = self.units.symbol()
                    ),
                ));
            }
        }
        let workspace = Workspace::new(
            si("workspace.min", self.workspace.min)?,
            si("workspace.max", self.workspace.max)?,
        );
        let obstacles = self
            .obstacles
            .iter()
            .enumerate()
            .map(|(j, o)| {
                o.to_obstacle(k, file, robot_options)
                    .map_err(|e| e.within(validate::FieldPath::key("obstacles").at(j)))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let hidden: Vec<usize> = self
            .obstacles
            .iter()
            .enumerate()
            .filter(|(_, o)| o.known == Some(false))
            .map(|(j, _)| j)
            .collect();
        let robot = match self.robot.as_deref() {
            None => None,
            Some("bundled" | "melfa-rv4fl") => Some(std::sync::Arc::new(
                crate::robot::Robot::bundled()
                    .map_err(|e| FieldError::new("robot", e.to_string()))?,
            )),
            Some(path) => {
                let base = std::path::Path::new(file)
                    .parent()
                    .unwrap_or(std::path::Path::new("."));
                let robot = crate::robot::Robot::load_with(&base.join(path), robot_options)
                    .map_err(|e| FieldError::new("robot", e.to_string()))?;
                Some(std::sync::Arc::new(robot))
            }
        };
        for (field, v) in [
            ("arm.velocity_scaling", self.arm.velocity_scaling),
            ("arm.acceleration_scaling", self.arm.acceleration_scaling),
        ] {
            if let Some(f) = v {
                if robot.is_none() {
                    return Err(FieldError::new(
                        field,
                        "only an arm scenario (`robot = ...`) has an arm",
                    ));
                }
                validate::scaling(field, f)?;
            }
        }
        let velocity_scaling = self.arm.velocity_scaling.unwrap_or(1.0);
        let acceleration_scaling = self.arm.acceleration_scaling.unwrap_or(1.0);
        // An arm's agent is derived from the robot (design §7, `motion::arm_agent`); `[agent]`
        // overrides it field by field (`arm-paper` sets the paper's proportions).
        let agent = match &robot {
            Some(r) => self.agent.over_agent(
                &crate::motion::arm_agent(r, velocity_scaling, acceleration_scaling),
                k,
            ),
            None => self.agent.to_agent(k),
        };
        let params = PlannerParams {
            sds: self.sds.to_params(k),
            // An arm's TCP aims ahead along its key nodes (`Aim::Lookahead`) unless the file
            // says otherwise (`arm-paper` keeps the paper's reading).
            dwa: if robot.is_some() {
                self.dwa.over(&DwaParams::arm(), k)
            } else {
                self.dwa.to_params(k)
            },
            apf: self.apf.to_params(),
            rrt: self.rrt.to_params(),
        };
        let problem = Problem::new(
            Scene {
                workspace,
                obstacles: obstacles.into(),
            },
            si("start", self.start)?,
            si("goal", self.goal)?,
            agent,
            params,
        )?;
        let planner = match &self.planner {
            Some(name) => name
                .parse::<PlannerKind>()
                .map_err(|e| FieldError::new("planner", e.to_string()))?,
            None => PlannerKind::DEFAULT,
        };
        let mut expectations = Vec::new();
        for (name, e) in self.expect {
            let kind = name
                .parse::<PlannerKind>()
                .map_err(|err| FieldError::new(format!("expect.{name}"), err.to_string()))?;
            e.validate()
                .map_err(|err| err.within(validate::FieldPath::key("expect").and(name.as_str())))?;
            expectations.push((kind, e));
        }
        expectations.sort_by_key(|(k, _)| *k);
        if let Some(r) = &robot
            && (problem.agent.radius_m - r.tool_radius_m).abs() > 1e-12
        {
            return Err(FieldError::new(
                "agent.radius",
                format!(
                    "must be the robot's tool radius ({} {}) for an arm scenario",
                    r.tool_radius_m / k,
                    self.units.symbol()
                ),
            ));
        }
        if robot.is_none() && self.arm.fallback.is_some() {
            return Err(FieldError::new(
                "arm.fallback",
                "only an arm scenario (`robot = ...`) has an arm",
            ));
        }
        let arm = match (&robot, self.arm.safety_margin) {
            (None, Some(_)) => {
                return Err(FieldError::new(
                    "arm.safety_margin",
                    "only an arm scenario (`robot = ...`) has an arm",
                ));
            }
            (None, None) => crate::robot::arm::ArmOptions::default(),
            (Some(r), margin) => crate::robot::arm::ArmOptions {
                safety_margin_m: match margin {
                    Some(v) => validate::non_negative("arm.safety_margin", v)? * k,
                    None => r.safety_margin_m,
                },
                fallback: self.arm.fallback.unwrap_or(true),
                velocity_scaling,
                acceleration_scaling,
                ..Default::default()
            },
        };
        Ok(Scenario {
            name: self.name,
            description: self.description,
            expectations,
            source: file.to_owned(),
            request: Request {
                units: self.units,
                problem,
                planner,
                robot,
                arm,
                hidden,
            },
        })
    }
}

impl RawObstacle {
    /// The obstacle in SI; a `mesh` file is found from the scenario `file`'s directory or
    /// the robot options' package paths and read (with the mesh cache).
    fn to_obstacle(
        &self,
        k: f64,
        file: &str,
        options: &crate::robot::LoadOptions,
    ) -> Result<Obstacle, FieldError> {
        let center = validate::point("center", self.center)? * k;
        let motion = match &self.motion {
            None => Motion::Static { center },
            Some(m) => m.to_motion(center, k).map_err(|e| e.within("motion"))?,
        };
        let read;
        let mesh = match (&self.mesh, &self.vertices, &self.triangles) {
            (Some(_), Some(_), _) => {
                return Err(FieldError::new(
                    "vertices",
                    "give a mesh either as a `mesh` file or as `vertices` and `triangles`",
                ));
            }
            (Some(uri), None, _) => {
                if self.triangles.is_some() {
                    return Err(FieldError::new(
                        "triangles",
                        "give a mesh either as a `mesh` file or as `vertices` and `triangles`",
                    ));
                }
                let scale = match self.scale {
                    None => [1.0; 3],
                    Some(s) => {
                        for (i, v) in s.iter().enumerate() {
                            validate::positive(&format!("scale[{i}]"), *v)?;
                            validate::in_range(&format!("scale[{i}]"), *v, 0.0, 1e6)?;
                        }
                        s
                    }
                };
                let dir = std::path::Path::new(file).parent();
                let path = options
                    .resolver
                    .resolve(uri, dir)
                    .map_err(|reason| FieldError::new("mesh", reason))?;
                read = crate::robot::mesh::load(&path, scale)
                    .map_err(|e| FieldError::new("mesh", e.to_string()))?;
                Some(MeshFields::Processed(&read))
            }
            (None, v, t) => {
                if self.scale.is_some() {
                    return Err(FieldError::new("scale", "only a `mesh` file has a scale"));
                }
                inline_mesh(v.as_deref(), t.as_deref())
            }
        };
        let fields = ShapeFields {
            shape: self.shape.as_deref(),
            radius: self.radius,
            size: self.size,
            length: self.length,
            quaternion_xyzw: self.quaternion_xyzw,
            mesh,
        };
        shaped(&fields, motion, k)
    }
}

impl RawMotion {
    fn to_motion(&self, center: Point3<f64>, k: f64) -> Result<Motion, FieldError> {
        match self {
            RawMotion::Velocity { velocity } => Ok(Motion::ConstantVelocity {
                start: center,
                velocity_m_s: validate::point("velocity", *velocity)?.coords * k,
            }),
            RawMotion::Waypoints { times, points } => {
                let raw: Vec<Point3<f64>> = points
                    .iter()
                    .enumerate()
                    .map(|(i, p)| validate::point(&format!("points[{i}]"), *p).map(|p| p * k))
                    .collect::<Result<_, _>>()?;
                waypoints(center, times, raw)
            }
            RawMotion::Shuttle {
                speed,
                axis,
                amplitude,
                to,
            } => {
                let speed_m_s = validate::positive("speed", *speed)? * k;
                match (axis, amplitude, to) {
                    (Some(axis), Some(amplitude), None) => {
                        let axis = validate::direction("axis", *axis)?;
                        let amplitude_m = validate::positive("amplitude", *amplitude)? * k;
                        Ok(Motion::shuttle_about(
                            center,
                            axis.into_inner(),
                            amplitude_m,
                            speed_m_s,
                        ))
                    }
                    (None, None, Some(to)) => {
                        let to = validate::point("to", *to)? * k;
                        if (to - center).norm() == 0.0 {
                            return Err(FieldError::new("to", "must differ from the centre"));
                        }
                        Ok(Motion::Shuttle {
                            from: center,
                            to,
                            speed_m_s,
                            phase_m: 0.0,
                        })
                    }
                    _ => Err(FieldError::new(
                        "kind",
                        "a shuttle needs either `axis` and `amplitude`, or `to` (not both)",
                    )),
                }
            }
        }
    }
}

/// Latest waypoint time (s): a day.
pub const MAX_WAYPOINT_TIME_S: f64 = 86_400.0;

/// A [`Motion::Waypoints`] from `center` at t = 0 through `points` at `times` (s): as many
/// of each, 1 … 1000, times finite, above 0 and increasing. Errors name `times[i]` or
/// `points`.
pub fn waypoints(
    center: Point3<f64>,
    times: &[f64],
    points: Vec<Point3<f64>>,
) -> Result<Motion, FieldError> {
    if times.len() != points.len() || times.is_empty() || times.len() > 1000 {
        return Err(FieldError::new(
            "points",
            format!(
                "give 1 … 1000 points and as many times ({} points, {} times)",
                points.len(),
                times.len()
            ),
        ));
    }
    let mut last = 0.0;
    for (i, t) in times.iter().enumerate() {
        if !(t.is_finite() && *t > last && *t <= MAX_WAYPOINT_TIME_S) {
            return Err(FieldError::new(
                format!("times[{i}]"),
                format!(
                    "must be finite, later than {last} s and at most {MAX_WAYPOINT_TIME_S} s, got {t}"
                ),
            ));
        }
        last = *t;
    }
    let mut all_times = Vec::with_capacity(times.len() + 1);
    all_times.push(0.0);
    all_times.extend_from_slice(times);
    let mut all_points = Vec::with_capacity(points.len() + 1);
    all_points.push(center);
    all_points.extend(points);
    Ok(Motion::Waypoints {
        times_s: all_times.into(),
        points: all_points.into(),
    })
}

#[cfg(test)]
mod tests;
