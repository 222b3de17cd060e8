//! The parameter tables of a scenario file (`[agent]`, `[sds]`, `[dwa]`, `[apf]`, `[rrt]`)
//! as written, their conversion over the defaults, and `bench --params`' overrides.

use super::*;

/// Table 3 fields; `None` keeps the default. Angles in degrees, lengths in the file's units.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawAgent {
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
pub(super) struct RawSds {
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
pub(super) struct RawDwa {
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
pub(super) enum RawAim {
    Target,
    Lookahead,
}

/// APF parameters (multiples of the smallest inflated radius, see `ApfParams`).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawApf {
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
pub(super) struct RawRrt {
    step: Option<f64>,
    goal_bias: Option<f64>,
    max_samples: Option<usize>,
    rewire_max: Option<f64>,
    refine: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(super) enum RawPrediction {
    Predicted,
    None,
}

/// `[dwa] dist_mode`: `"path"` (default, design §3) or `"rollout"` (the earlier reading).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(super) enum RawDistMode {
    Path,
    Rollout,
}

/// `[dwa] yaw_heading`: `"paper"`, `"cos_pitch"` or `"spherical"` (see `YawHeading`).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(super) enum RawYawHeading {
    Paper,
    CosPitch,
    Spherical,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawAnneal {
    start: f64,
    factor: f64,
}

impl RawAgent {
    pub(super) fn to_agent(&self, k: f64) -> AgentParams {
        self.over_agent(&AgentParams::default(), k)
    }

    /// `base` with the fields this table gives replaced (file units × `k`).
    pub(super) fn over_agent(&self, base: &AgentParams, k: f64) -> AgentParams {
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
    pub(super) fn to_params(&self) -> ApfParams {
        self.over(&ApfParams::default())
    }

    pub(super) fn over(&self, base: &ApfParams) -> ApfParams {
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
    pub(super) fn to_params(&self) -> RrtParams {
        self.over(&RrtParams::default())
    }

    pub(super) fn over(&self, base: &RrtParams) -> RrtParams {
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
    pub(super) fn to_params(&self, k: f64) -> DwaParams {
        self.over(&DwaParams::default(), k)
    }

    pub(super) fn over(&self, base: &DwaParams, k: f64) -> DwaParams {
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
    pub(super) fn to_params(&self, k: f64) -> SdsParams {
        self.over(&SdsParams::default(), k)
    }

    pub(super) fn over(&self, base: &SdsParams, k: f64) -> SdsParams {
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
    pub fn parse(file: &str, text: &str) -> Result<Overrides, crate::scenario::ScenarioError> {
        toml::from_str(text).map_err(|e| crate::scenario::ScenarioError::Parse {
            file: file.to_owned(),
            message: crate::scenario::describe_toml_error(text, &e),
        })
    }

    /// Overrides from a JSON object with the same tables (the HTTP API's `params`, with its
    /// `units`). Errors name the field as in a file (`agent.v_max`).
    pub fn from_json(value: serde_json::Value) -> Result<Overrides, FieldError> {
        crate::validate::read(value)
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
        let p = &scenario.request.problem;
        let agent = self.agent.over_agent(&p.agent, k);
        let params = PlannerParams {
            sds: self.sds.over(&p.params.sds, k),
            dwa: self.dwa.over(&p.params.dwa, k),
            apf: self.apf.over(&p.params.apf),
            rrt: self.rrt.over(&p.params.rrt),
        };
        let problem = Problem::new(p.scene.clone(), p.start, p.goal, agent, params)?;
        let mut changed = scenario.clone();
        changed.request.problem = problem;
        Ok(changed)
    }
}
