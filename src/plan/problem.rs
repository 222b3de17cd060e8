//! A validated planning problem: the scene, start and goal, the agent and the planner
//! parameters, all in SI units. Built once (from a scenario file or a request) and then only
//! read by the planners.

use nalgebra::Point3;

use crate::geometry::{Scene, Workspace};
pub use crate::plan::params::PlannerParams;
use crate::validate::{self, FieldError};

/// The mobile agent of the paper's simulations (Table 3) — for the arm, the tool tip.
/// Defaults are Table 3 at the paper's scale (metres); SPEC §7 gives the arm-scale values,
/// which the arm scenarios set explicitly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentParams {
    /// Radius of the agent itself; obstacles are inflated by it (SPEC §1). Default 0 (a point).
    pub radius_m: f64,
    /// Distance at which the final goal counts as reached (SPEC §3; default 0.5 m).
    pub goal_tolerance_m: f64,
    pub v_min_m_s: f64,
    pub v_max_m_s: f64,
    pub accel_m_s2: f64,
    pub yaw_rate_max_rad_s: f64,
    pub yaw_accel_rad_s2: f64,
    pub pitch_rate_max_rad_s: f64,
    pub pitch_accel_rad_s2: f64,
    pub v_resolution_m_s: f64,
    pub rate_resolution_rad_s: f64,
    pub predict_time_s: f64,
    pub dt_s: f64,
}

impl Default for AgentParams {
    /// Table 3.
    fn default() -> Self {
        let deg = std::f64::consts::PI / 180.0;
        Self {
            radius_m: 0.0,
            goal_tolerance_m: 0.5,
            v_min_m_s: 0.0,
            v_max_m_s: 2.0,
            accel_m_s2: 0.8,
            yaw_rate_max_rad_s: 20.0 * deg,
            yaw_accel_rad_s2: 20.0 * deg,
            pitch_rate_max_rad_s: 20.0 * deg,
            pitch_accel_rad_s2: 20.0 * deg,
            v_resolution_m_s: 0.05,
            rate_resolution_rad_s: 2.0 * deg,
            predict_time_s: 3.0,
            dt_s: 0.1,
        }
    }
}

impl AgentParams {
    /// The same agent `k` times faster: speeds, turn rates and their grids × `k`,
    /// accelerations × `k²`, the control step and the prediction horizon ÷ `k`. Against
    /// static obstacles it drives the same path `k` times faster (every step is the same
    /// candidate, at `k` times the speed for `1/k` the time); `k < 1` slows it down.
    pub fn time_scaled(&self, k: f64) -> AgentParams {
        AgentParams {
            v_min_m_s: self.v_min_m_s * k,
            v_max_m_s: self.v_max_m_s * k,
            accel_m_s2: self.accel_m_s2 * k * k,
            yaw_rate_max_rad_s: self.yaw_rate_max_rad_s * k,
            pitch_rate_max_rad_s: self.pitch_rate_max_rad_s * k,
            yaw_accel_rad_s2: self.yaw_accel_rad_s2 * k * k,
            pitch_accel_rad_s2: self.pitch_accel_rad_s2 * k * k,
            v_resolution_m_s: self.v_resolution_m_s * k,
            rate_resolution_rad_s: self.rate_resolution_rad_s * k,
            predict_time_s: self.predict_time_s / k,
            dt_s: self.dt_s / k,
            ..*self
        }
    }

    /// Checks every field; errors name the field (without a parent prefix).
    pub fn validate(&self) -> Result<(), FieldError> {
        validate::non_negative("radius", self.radius_m)?;
        validate::positive("goal_tolerance", self.goal_tolerance_m)?;
        validate::non_negative("v_min", self.v_min_m_s)?;
        validate::positive("v_max", self.v_max_m_s)?;
        if self.v_min_m_s > self.v_max_m_s {
            return Err(FieldError::new(
                "v_min",
                format!(
                    "must not exceed v_max ({} > {})",
                    self.v_min_m_s, self.v_max_m_s
                ),
            ));
        }
        validate::positive("accel", self.accel_m_s2)?;
        validate::positive("yaw_rate_max", self.yaw_rate_max_rad_s)?;
        validate::positive("yaw_accel", self.yaw_accel_rad_s2)?;
        validate::positive("pitch_rate_max", self.pitch_rate_max_rad_s)?;
        validate::positive("pitch_accel", self.pitch_accel_rad_s2)?;
        validate::positive("v_resolution", self.v_resolution_m_s)?;
        validate::positive("rate_resolution", self.rate_resolution_rad_s)?;
        validate::positive("dt", self.dt_s)?;
        validate::positive("predict_time", self.predict_time_s)?;
        if self.predict_time_s < self.dt_s {
            return Err(FieldError::new(
                "predict_time",
                format!(
                    "must be at least dt ({} < {})",
                    self.predict_time_s, self.dt_s
                ),
            ));
        }
        // From rest the window spans [0, accel·dt]: with a coarser speed grid its only sample
        // is 0 and the agent could never start.
        if self.v_resolution_m_s > self.accel_m_s2 * self.dt_s * (1.0 + 1e-9) {
            return Err(FieldError::new(
                "v_resolution",
                format!(
                    "must be at most accel · dt ({} > {} · {}): otherwise the dynamic window \
                     from rest holds only v = 0",
                    self.v_resolution_m_s, self.accel_m_s2, self.dt_s
                ),
            ));
        }
        // Sample counts per axis and prediction steps stay bounded (no hang on huge counts).
        let per_axis = [
            (
                "v_resolution",
                (self.v_max_m_s - self.v_min_m_s) / self.v_resolution_m_s,
            ),
            (
                "rate_resolution",
                2.0 * self.yaw_rate_max_rad_s.max(self.pitch_rate_max_rad_s)
                    / self.rate_resolution_rad_s,
            ),
            ("predict_time", self.predict_time_s / self.dt_s),
        ];
        for (field, n) in per_axis {
            if n > 10_000.0 {
                return Err(FieldError::new(
                    field,
                    format!("gives {n:.0} samples; at most 10000 are allowed"),
                ));
            }
        }
        Ok(())
    }
}

/// Everything a planner needs, validated and in SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Obstacles with their true radii (not inflated).
    pub scene: Scene,
    pub start: Point3<f64>,
    pub goal: Point3<f64>,
    pub agent: AgentParams,
    pub params: PlannerParams,
}

/// Largest number of obstacles a problem may have.
pub const MAX_OBSTACLES: usize = 100_000;

impl Problem {
    /// Validates and builds a problem. Errors name the field: `workspace`, `start`, `goal`,
    /// `obstacles[j]...`, `agent.*`, `sds.*`, `dwa.*`, `apf.*`, `rrt.*`. Start or goal inside an obstacle is *not* a
    /// validation error — it is a planning outcome with its own reason
    /// ([`crate::plan::PlanError::StartInCollision`]).
    pub fn new(
        scene: Scene,
        start: Point3<f64>,
        goal: Point3<f64>,
        agent: AgentParams,
        params: PlannerParams,
    ) -> Result<Problem, FieldError> {
        validate_workspace(&scene.workspace)?;
        validate::point("start", start.into())?;
        validate::point("goal", goal.into())?;
        if !scene.workspace.contains(&start) {
            return Err(FieldError::new("start", "is outside the workspace"));
        }
        if !scene.workspace.contains(&goal) {
            return Err(FieldError::new("goal", "is outside the workspace"));
        }
        if scene.obstacles.len() > MAX_OBSTACLES {
            return Err(FieldError::new(
                "obstacles",
                format!(
                    "has {} obstacles; at most {MAX_OBSTACLES} are allowed",
                    scene.obstacles.len()
                ),
            ));
        }
        for (j, o) in scene.obstacles.iter().enumerate() {
            let within = |e: FieldError| e.within(&format!("obstacles[{j}]"));
            validate::positive("radius", o.radius_m).map_err(within)?;
            validate::point("center", o.center_at(0.0).into()).map_err(within)?;
            validate::point("axis", o.axis_m.into()).map_err(within)?;
            let speed_field = match o.motion {
                crate::geometry::Motion::ConstantVelocity { .. } => "motion.velocity",
                _ => "motion.speed",
            };
            validate::in_range(speed_field, o.motion.max_speed_m_s(), 0.0, 1e6).map_err(within)?;
        }
        agent.validate().map_err(|e| e.within("agent"))?;
        params.validate()?;
        Ok(Problem {
            scene,
            start,
            goal,
            agent,
            params,
        })
    }

    /// A problem in the paper's 10 m cube (corner at the origin) with every default: the
    /// setting of the paper's simulations and of many tests.
    ///
    /// # Errors
    /// As [`Problem::new`].
    pub fn in_paper_cube(
        obstacles: Vec<crate::geometry::Obstacle>,
        start: Point3<f64>,
        goal: Point3<f64>,
    ) -> Result<Problem, FieldError> {
        Problem::new(
            Scene {
                workspace: Workspace::new(Point3::origin(), Point3::new(10.0, 10.0, 10.0)),
                obstacles,
            },
            start,
            goal,
            AgentParams::default(),
            PlannerParams::default(),
        )
    }

    /// The scene as the agent sees it: every obstacle grown by the agent's radius, so that
    /// clearances are surface to surface.
    pub fn agent_scene(&self) -> Scene {
        self.scene.inflated(self.agent.radius_m)
    }
}

fn validate_workspace(w: &Workspace) -> Result<(), FieldError> {
    let min = validate::point("workspace.min", w.min.into())?;
    let max = validate::point("workspace.max", w.max.into())?;
    for k in 0..3 {
        if min[k] >= max[k] {
            return Err(FieldError::new(
                format!("workspace.max[{k}]"),
                format!(
                    "must be greater than workspace.min[{k}] ({} <= {})",
                    max[k], min[k]
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_speed_grid_coarser_than_one_step_of_acceleration_is_refused() {
        let ok = AgentParams::default();
        assert!(ok.validate().is_ok());
        let coarse = AgentParams {
            v_resolution_m_s: ok.accel_m_s2 * ok.dt_s * 1.5,
            ..ok
        };
        let e = coarse.validate().expect_err("refused");
        assert_eq!(e.field, "v_resolution");
        assert!(e.reason.contains("accel"), "{}", e.reason);
    }
}
