//! The raw scenario file, as written (serde), and its one conversion into a validated
//! [`Scenario`] in SI units.

use std::collections::BTreeMap;

use nalgebra::Point3;
use serde::Deserialize;

use super::{Expectation, Scenario};
use crate::geometry::{Motion, Obstacle, Scene, Workspace};
use crate::plan::apf::ApfParams;
use crate::plan::dwa::{Aim, DistMode, DwaParams, ObstaclePrediction, YawHeading};
use crate::plan::fuzzy::Weights;
use crate::plan::rrt::RrtParams;
use crate::plan::sds::{Anneal, SdsParams};
use crate::plan::{AgentParams, PlannerKind, PlannerParams, Problem};
use crate::validate::{self, FieldError};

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
    radius: f64,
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

/// Table 3 fields; `None` keeps the default. Angles in degrees, lengths in the file's units.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAgent {
    radius: Option<f64>,
    goal_tolerance: Option<f64>,
    v_min: Option<f64>,
    v_max: Option<f64>,
    accel: Option<f64>,
    yaw_rate_max_deg: Option<f64>,
    yaw_accel_deg: Option<f64>,
    pitch_rate_max_deg: Option<f64>,
    pitch_accel_deg: Option<f64>,
    v_resolution: Option<f64>,
    rate_resolution_deg: Option<f64>,
    predict_time: Option<f64>,
    dt: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSds {
    segments: Option<usize>,
    step0: Option<f64>,
    step_min: Option<f64>,
    temperature: Option<f64>,
    anneal: Option<RawAnneal>,
    zeta: Option<f64>,
    eta: Option<f64>,
    max_iterations: Option<usize>,
    safety_margin: Option<f64>,
    key_node_spacing: Option<f64>,
    escape_stages: Option<usize>,
    escape_eta_factor: Option<f64>,
}

/// Local-planner parameters; `None` keeps the default. Lengths in the file's units.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDwa {
    alpha: Option<f64>,
    beta: Option<f64>,
    gamma: Option<f64>,
    mu: Option<f64>,
    dist_cap: Option<f64>,
    d_sense: Option<f64>,
    dist_mode: Option<RawDistMode>,
    yaw_heading: Option<RawYawHeading>,
    dist_length: Option<f64>,
    ds: Option<f64>,
    subgoal_tolerance: Option<f64>,
    obstacle_prediction: Option<RawPrediction>,
    max_steps: Option<usize>,
    stuck_steps: Option<usize>,
    stall_steps: Option<usize>,
    pitch_limit_deg: Option<f64>,
    arrival_limit: Option<bool>,
    aim: Option<RawAim>,
}

/// `[dwa] aim`: `"target"` (design §5; the default for point scenes) or `"lookahead"` (the
/// default for arm scenes and requests; see `Aim`).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
enum RawAim {
    Target,
    Lookahead,
}

/// APF parameters (multiples of the smallest inflated radius, see `ApfParams`).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawApf {
    step: Option<f64>,
    k_att: Option<f64>,
    k_rep: Option<f64>,
    influence: Option<f64>,
    stall_window: Option<usize>,
    max_steps: Option<usize>,
}

/// RRT / RRT* parameters (see `RrtParams`).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRrt {
    step: Option<f64>,
    goal_bias: Option<f64>,
    max_samples: Option<usize>,
    rewire_max: Option<f64>,
    refine: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
enum RawPrediction {
    Predicted,
    None,
}

/// `[dwa] dist_mode`: `"path"` (default, design §3) or `"rollout"` (the earlier reading).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
enum RawDistMode {
    Path,
    Rollout,
}

/// `[dwa] yaw_heading`: `"paper"`, `"cos_pitch"` or `"spherical"` (see `YawHeading`).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "snake_case")]
enum RawYawHeading {
    Paper,
    CosPitch,
    Spherical,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAnneal {
    start: f64,
    factor: f64,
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
                o.to_obstacle(k)
                    .map_err(|e| e.within(&format!("obstacles[{j}]")))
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
                obstacles,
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
                .map_err(|err| err.within(&format!("expect.{name}")))?;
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
            robot,
            arm,
            name: self.name,
            description: self.description,
            units: self.units,
            problem,
            planner,
            expectations,
            source: file.to_owned(),
            hidden,
        })
    }
}

impl RawObstacle {
    fn to_obstacle(&self, k: f64) -> Result<Obstacle, FieldError> {
        let center = validate::point("center", self.center)? * k;
        let radius_m = validate::positive("radius", self.radius)? * k;
        let motion = match &self.motion {
            None => Motion::Static { center },
            Some(m) => m.to_motion(center, k).map_err(|e| e.within("motion"))?,
        };
        Ok(Obstacle::sphere(radius_m, motion))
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

/// A [`Motion::Waypoints`] from `center` at t = 0 through `points` at `times` (s): as many
/// of each, 1 … 1000, times finite, above 0 and increasing. Errors name `times[i]` or
/// `points`.
/// Latest waypoint time (s): a day.
pub const MAX_WAYPOINT_TIME_S: f64 = 86_400.0;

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

impl RawAgent {
    fn to_agent(&self, k: f64) -> AgentParams {
        self.over_agent(&AgentParams::default(), k)
    }

    /// `base` with the fields this table gives replaced (file units × `k`).
    fn over_agent(&self, base: &AgentParams, k: f64) -> AgentParams {
        let d = *base;
        let deg = std::f64::consts::PI / 180.0;
        let len = |v: Option<f64>, default_si: f64| v.map_or(default_si, |v| v * k);
        let ang = |v: Option<f64>, default_rad: f64| v.map_or(default_rad, |v| v * deg);
        AgentParams {
            radius_m: len(self.radius, d.radius_m),
            goal_tolerance_m: len(self.goal_tolerance, d.goal_tolerance_m),
            v_min_m_s: len(self.v_min, d.v_min_m_s),
            v_max_m_s: len(self.v_max, d.v_max_m_s),
            accel_m_s2: len(self.accel, d.accel_m_s2),
            yaw_rate_max_rad_s: ang(self.yaw_rate_max_deg, d.yaw_rate_max_rad_s),
            yaw_accel_rad_s2: ang(self.yaw_accel_deg, d.yaw_accel_rad_s2),
            pitch_rate_max_rad_s: ang(self.pitch_rate_max_deg, d.pitch_rate_max_rad_s),
            pitch_accel_rad_s2: ang(self.pitch_accel_deg, d.pitch_accel_rad_s2),
            v_resolution_m_s: len(self.v_resolution, d.v_resolution_m_s),
            rate_resolution_rad_s: ang(self.rate_resolution_deg, d.rate_resolution_rad_s),
            predict_time_s: self.predict_time.unwrap_or(d.predict_time_s),
            dt_s: self.dt.unwrap_or(d.dt_s),
        }
    }
}

impl RawApf {
    fn to_params(&self) -> ApfParams {
        self.over(&ApfParams::default())
    }

    fn over(&self, base: &ApfParams) -> ApfParams {
        let d = *base;
        ApfParams {
            step: self.step.unwrap_or(d.step),
            k_att: self.k_att.unwrap_or(d.k_att),
            k_rep: self.k_rep.unwrap_or(d.k_rep),
            influence: self.influence.unwrap_or(d.influence),
            stall_window: self.stall_window.unwrap_or(d.stall_window),
            max_steps: self.max_steps.unwrap_or(d.max_steps),
        }
    }
}

impl RawRrt {
    fn to_params(&self) -> RrtParams {
        self.over(&RrtParams::default())
    }

    fn over(&self, base: &RrtParams) -> RrtParams {
        let d = *base;
        RrtParams {
            step: self.step.unwrap_or(d.step),
            goal_bias: self.goal_bias.unwrap_or(d.goal_bias),
            max_samples: self.max_samples.unwrap_or(d.max_samples),
            rewire_max: self.rewire_max.unwrap_or(d.rewire_max),
            refine: self.refine.unwrap_or(d.refine),
        }
    }
}

impl RawDwa {
    fn to_params(&self, k: f64) -> DwaParams {
        self.over(&DwaParams::default(), k)
    }

    fn over(&self, base: &DwaParams, k: f64) -> DwaParams {
        let d = *base;
        let w = d.weights;
        DwaParams {
            weights: Weights {
                alpha: self.alpha.unwrap_or(w.alpha),
                beta: self.beta.unwrap_or(w.beta),
                gamma: self.gamma.unwrap_or(w.gamma),
                mu: self.mu.unwrap_or(w.mu),
            },
            dist_cap_m: self.dist_cap.map(|v| v * k).or(d.dist_cap_m),
            d_sense_m: self.d_sense.map(|v| v * k).or(d.d_sense_m),
            dist_mode: match self.dist_mode {
                Some(RawDistMode::Path) => DistMode::Path,
                Some(RawDistMode::Rollout) => DistMode::Rollout,
                None => d.dist_mode,
            },
            yaw_heading: match self.yaw_heading {
                Some(RawYawHeading::Paper) => YawHeading::Paper,
                Some(RawYawHeading::CosPitch) => YawHeading::CosPitch,
                Some(RawYawHeading::Spherical) => YawHeading::Spherical,
                None => d.yaw_heading,
            },
            dist_length_m: self.dist_length.map(|v| v * k).or(d.dist_length_m),
            ds_m: self.ds.map(|v| v * k).or(d.ds_m),
            subgoal_tolerance_m: self
                .subgoal_tolerance
                .map(|v| v * k)
                .or(d.subgoal_tolerance_m),
            obstacle_prediction: match self.obstacle_prediction {
                Some(RawPrediction::Predicted) => ObstaclePrediction::Predicted,
                Some(RawPrediction::None) => ObstaclePrediction::None,
                None => d.obstacle_prediction,
            },
            max_steps: self.max_steps.unwrap_or(d.max_steps),
            stuck_steps: self.stuck_steps.unwrap_or(d.stuck_steps),
            stall_steps: self.stall_steps.unwrap_or(d.stall_steps),
            pitch_limit_rad: self
                .pitch_limit_deg
                .map_or(d.pitch_limit_rad, f64::to_radians),
            arrival_limit: self.arrival_limit.unwrap_or(d.arrival_limit),
            aim: match self.aim {
                Some(RawAim::Target) => Aim::Target,
                Some(RawAim::Lookahead) => Aim::Lookahead,
                None => d.aim,
            },
        }
    }
}

impl RawSds {
    fn to_params(&self, k: f64) -> SdsParams {
        self.over(&SdsParams::default(), k)
    }

    fn over(&self, base: &SdsParams, k: f64) -> SdsParams {
        let d = *base;
        SdsParams {
            segments: self.segments.or(d.segments),
            step0: self.step0.unwrap_or(d.step0),
            step_min: self.step_min.unwrap_or(d.step_min),
            temperature: self.temperature.unwrap_or(d.temperature),
            anneal: self
                .anneal
                .as_ref()
                .map(|a| Anneal {
                    start: a.start,
                    factor: a.factor,
                })
                .or(d.anneal),
            zeta: self.zeta.unwrap_or(d.zeta),
            eta: self.eta.unwrap_or(d.eta),
            max_iterations: self.max_iterations.unwrap_or(d.max_iterations),
            safety_margin_m: self.safety_margin.map_or(d.safety_margin_m, |v| v * k),
            key_node_spacing: self.key_node_spacing.unwrap_or(d.key_node_spacing),
            escape_stages: self.escape_stages.unwrap_or(d.escape_stages),
            escape_eta_factor: self.escape_eta_factor.unwrap_or(d.escape_eta_factor),
        }
    }
}

/// Parameter overrides for every scenario of a run (`armplan bench --params FILE.toml`): the
/// scenario files' `[agent]`, `[sds]`, `[dwa]`, `[apf]` and `[rrt]` tables, lengths in the
/// file's `units` (default metres). Only the keys given change.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Overrides {
    #[serde(default)]
    units: Option<Units>,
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
}

impl Overrides {
    /// Parses an overrides file (`file` names it in errors).
    pub fn parse(file: &str, text: &str) -> Result<Overrides, super::ScenarioError> {
        toml::from_str(text).map_err(|e| super::ScenarioError::Parse {
            file: file.to_owned(),
            message: super::describe_toml_error(text, &e),
        })
    }

    /// Overrides from a JSON object with the same tables (the HTTP API's `params`, with its
    /// `units`). Errors name the field as in a file (`agent.v_max`).
    pub fn from_json(value: serde_json::Value) -> Result<Overrides, FieldError> {
        serde_path_to_error::deserialize(value).map_err(|e| {
            let field = e.path().to_string();
            FieldError::new(
                if field == "." { String::new() } else { field },
                e.into_inner().to_string(),
            )
        })
    }

    /// The agent and planner parameters with the overrides applied over the defaults (not yet
    /// validated: [`Problem::new`] does that).
    pub fn over_defaults(&self) -> (AgentParams, PlannerParams) {
        self.over(&AgentParams::default(), &PlannerParams::default())
    }

    /// As [`Overrides::over_defaults`], over `agent` and `defaults` (an arm's, say).
    pub fn over(
        &self,
        agent: &AgentParams,
        defaults: &PlannerParams,
    ) -> (AgentParams, PlannerParams) {
        let k = self.units.unwrap_or(Units::Metres).to_si();
        (
            self.agent.over_agent(agent, k),
            PlannerParams {
                sds: self.sds.over(&defaults.sds, k),
                dwa: self.dwa.over(&defaults.dwa, k),
                apf: self.apf.over(&defaults.apf),
                rrt: self.rrt.over(&defaults.rrt),
            },
        )
    }

    /// `scenario` with the overrides applied, validated like a file's parameters.
    ///
    /// # Errors
    /// The field an override makes invalid (`dwa.ds`, `agent.v_max`, ...).
    pub fn apply(&self, scenario: &Scenario) -> Result<Scenario, FieldError> {
        let k = self.units.unwrap_or(Units::Metres).to_si();
        let p = &scenario.problem;
        let agent = self.agent.over_agent(&p.agent, k);
        let params = PlannerParams {
            sds: self.sds.over(&p.params.sds, k),
            dwa: self.dwa.over(&p.params.dwa, k),
            apf: self.apf.over(&p.params.apf),
            rrt: self.rrt.over(&p.params.rrt),
        };
        let problem = Problem::new(p.scene.clone(), p.start, p.goal, agent, params)?;
        Ok(Scenario {
            problem,
            ..scenario.clone()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::ScenarioError;

    const BASE: &str = r#"
name = "t"
units = "mm"
start = [100, 100, 100]
goal = [900, 900, 900]
[workspace]
min = [0, 0, 0]
max = [1000, 1000, 1000]
[[obstacles]]
center = [500, 500, 500]
radius = 50
"#;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse("t.toml", text)
    }

    fn invalid_field(text: &str) -> (String, String) {
        match parse(text) {
            Err(ScenarioError::Invalid { file, error }) => {
                assert_eq!(file, "t.toml");
                (error.field, error.reason)
            }
            other => panic!("expected a validation error, got {other:?}"),
        }
    }

    #[test]
    fn millimetres_become_metres() {
        let s = parse(BASE).expect("valid");
        assert_eq!(s.units, Units::Millimetres);
        assert!((s.problem.start.x - 0.1).abs() < 1e-15);
        assert!((s.problem.scene.obstacles[0].radius_m - 0.05).abs() < 1e-15);
        assert_eq!(s.planner, PlannerKind::SdsFcDwa);
    }

    #[test]
    fn bad_values_name_the_field_and_the_reason() {
        let (f, r) = invalid_field(&BASE.replace("radius = 50", "radius = -5"));
        assert_eq!(f, "obstacles[0].radius");
        assert!(r.contains("greater than 0"), "{r}");
        let (f, r) =
            invalid_field(&BASE.replace("goal = [900, 900, 900]", "goal = [900, 900, 1900]"));
        assert_eq!(f, "goal");
        assert!(r.contains("outside the workspace"), "{r}");
        let (f, _) =
            invalid_field(&BASE.replace("max = [1000, 1000, 1000]", "max = [1000, 0, 1000]"));
        assert_eq!(f, "workspace.max[1]");
        let (f, r) = invalid_field(&format!("{BASE}\n[sds]\nsegments = 100000000\n"));
        assert_eq!(f, "sds.segments");
        assert!(r.contains("between"), "{r}");
        let (f, _) = invalid_field(&format!("{BASE}\n[agent]\ndt = 0\n"));
        assert_eq!(f, "agent.dt");
        let (f, r) = invalid_field(&format!("{BASE}\n[expect.astar]\nsuccess = true\n"));
        assert_eq!(f, "expect.astar");
        assert!(r.contains("unknown planner"), "{r}");
        let (f, _) = invalid_field(&BASE.replace(
            "radius = 50",
            "radius = 50\nmotion = { kind = \"shuttle\", speed = 10, to = [500, 500, 500] }",
        ));
        assert_eq!(f, "obstacles[0].motion.to");
        let (f, _) = invalid_field(&BASE.replace(
            "radius = 50",
            "radius = 50\nmotion = { kind = \"shuttle\", speed = 10 }",
        ));
        assert_eq!(f, "obstacles[0].motion.kind");
    }

    #[test]
    fn a_workspace_error_quotes_the_files_units() {
        let text = BASE.replace("max = [1000, 1000, 1000]", "max = [1000, -5, 1000]");
        let (field, reason) = invalid_field(&text);
        assert_eq!(field, "workspace.max[1]");
        assert!(reason.contains("-5 mm <= 0 mm"), "{reason}");
    }

    #[test]
    fn expect_tables_take_the_typed_codes_and_refuse_unknown_ones() {
        let ok = parse(&format!(
            "{BASE}[expect.sds]\nsuccess = false\nfailure = \"PLANNING_FAILED\"\nreason = \"STALLED\"\n"
        ))
        .expect("known codes");
        let e = &ok.expectations[0].1;
        assert_eq!(e.failure, Some(crate::plan::Code::PlanningFailed));
        assert_eq!(e.reason, Some(crate::plan::Reason::Stalled));
        match parse(&format!(
            "{BASE}[expect.sds]\nfailure = \"PLANING_FAILED\"\n"
        )) {
            Err(ScenarioError::Parse { message, .. }) => {
                assert!(
                    message.contains("PLANNING_FAILED"),
                    "lists the known codes: {message}"
                )
            }
            other => panic!("expected a parse error, got {other:?}"),
        }
    }

    #[test]
    fn malformed_files_name_the_problem() {
        for (text, needle) in [
            (
                BASE.replace("radius = 50", "radius = 50\ncolour = \"red\""),
                "colour",
            ),
            (
                BASE.replace("units = \"mm\"", "units = \"furlong\""),
                "furlong",
            ),
            (
                BASE.replace("start = [100, 100, 100]", "start = [100, 100]"),
                "start",
            ),
            ("name = ".to_owned(), "line 1"),
            (BASE.replace("radius = 50", "radius = nan"), "finite"),
        ] {
            match parse(&text) {
                Err(e @ (ScenarioError::Parse { .. } | ScenarioError::Invalid { .. })) => {
                    let msg = e.to_string();
                    assert!(msg.starts_with("t.toml: "), "{msg}");
                    assert!(msg.contains(needle), "`{needle}` not in: {msg}");
                }
                other => panic!("expected an error for {text}, got {other:?}"),
            }
        }
    }

    #[test]
    fn shuttles_read_both_ways() {
        let about = parse(&BASE.replace(
            "radius = 50",
            "radius = 50\nmotion = { kind = \"shuttle\", axis = [0, 0, 2], amplitude = 100, speed = 50 }",
        ))
        .expect("valid");
        let m = &about.problem.scene.obstacles[0].motion;
        assert!((m.center_at(2.0).z - 0.6).abs() < 1e-12, "up 100 mm in 2 s");
        let to = parse(&BASE.replace(
            "radius = 50",
            "radius = 50\nmotion = { kind = \"shuttle\", to = [300, 500, 500], speed = 100 }",
        ))
        .expect("valid");
        let m = &to.problem.scene.obstacles[0].motion;
        assert!((m.center_at(2.0).x - 0.3).abs() < 1e-12);
        assert!((m.center_at(4.0).x - 0.5).abs() < 1e-12);
    }
}
