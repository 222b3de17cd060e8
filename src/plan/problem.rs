//! A validated planning problem: the scene, start and goal, the agent and the planner
//! parameters, all in SI units. Built once (from a scenario file or a request) and then only
//! read by the planners.

use nalgebra::Point3;

use crate::geometry::{Core, Scene, Solid, SolidKind, Workspace};
pub use crate::plan::params::PlannerParams;
use crate::validate::{self, FieldError};

/// The mobile agent of the paper's simulations (Table 3) — for the arm, the tool tip.
/// Defaults are Table 3 at the paper's scale (metres); design §7 gives the arm-scale values,
/// which the arm scenarios set explicitly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentParams {
    /// Radius of the agent itself; obstacles are inflated by it (design §1). Default 0 (a point).
    pub radius_m: f64,
    /// Distance at which the final goal counts as reached (design §3; default 0.5 m).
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

    /// The samples of the dynamic window (eqs. 12–13) along each axis — speed, yaw rate,
    /// pitch rate — at most: the window spans `2 · accel · dt` about the current value,
    /// clipped to the admissible range, sampled at the resolution. Their product bounds the
    /// candidates of one control step ([`MAX_WINDOW_CANDIDATES`]).
    pub fn window_samples(&self) -> [f64; 3] {
        let axis = |accel: f64, range: f64, res: f64| {
            ((2.0 * accel * self.dt_s).min(range) / res + 1e-9).floor() + 1.0
        };
        [
            axis(
                self.accel_m_s2,
                self.v_max_m_s - self.v_min_m_s,
                self.v_resolution_m_s,
            ),
            axis(
                self.yaw_accel_rad_s2,
                2.0 * self.yaw_rate_max_rad_s,
                self.rate_resolution_rad_s,
            ),
            axis(
                self.pitch_accel_rad_s2,
                2.0 * self.pitch_rate_max_rad_s,
                self.rate_resolution_rad_s,
            ),
        ]
    }

    /// Checks every field against its stated range ([`AGENT_RANGES`]) and the counts they
    /// give (window samples, prediction steps); errors name the field (without a parent
    /// prefix).
    pub fn validate(&self) -> Result<(), FieldError> {
        let fields = [
            self.radius_m,
            self.goal_tolerance_m,
            self.v_min_m_s,
            self.v_max_m_s,
            self.accel_m_s2,
            self.yaw_rate_max_rad_s,
            self.yaw_accel_rad_s2,
            self.pitch_rate_max_rad_s,
            self.pitch_accel_rad_s2,
            self.v_resolution_m_s,
            self.rate_resolution_rad_s,
            self.dt_s,
            self.predict_time_s,
        ];
        for (range, value) in AGENT_RANGES.iter().zip(fields) {
            range.check(value)?;
        }
        if self.v_min_m_s > self.v_max_m_s {
            return Err(FieldError::new(
                "v_min",
                format!(
                    "must not exceed v_max ({} > {})",
                    self.v_min_m_s, self.v_max_m_s
                ),
            ));
        }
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
                "rate_resolution_deg",
                2.0 * self.yaw_rate_max_rad_s.max(self.pitch_rate_max_rad_s)
                    / self.rate_resolution_rad_s,
            ),
            ("predict_time", self.predict_time_s / self.dt_s),
        ];
        for (field, n) in per_axis {
            if n > MAX_AXIS_SAMPLES {
                return Err(FieldError::new(
                    field,
                    format!("gives {n:.0} samples; at most {MAX_AXIS_SAMPLES} are allowed"),
                ));
            }
        }
        // The window's candidates (the product of its axes) size the evaluator's buffers and
        // the work of every control step.
        let [v, r, q] = self.window_samples();
        let candidates = v * r * q;
        if candidates > MAX_WINDOW_CANDIDATES as f64 {
            let field = if v >= r && v >= q {
                "accel"
            } else if r >= q {
                "yaw_accel_deg"
            } else {
                "pitch_accel_deg"
            };
            return Err(FieldError::new(
                field,
                format!(
                    "gives a dynamic window of {v:.0} × {r:.0} × {q:.0} = {candidates:.0} \
                     candidates; at most {MAX_WINDOW_CANDIDATES} are allowed (lower the \
                     accelerations, or coarsen v_resolution / rate_resolution_deg)"
                ),
            ));
        }
        Ok(())
    }
}

/// Most samples along one axis of the window, or prediction steps of one candidate.
pub const MAX_AXIS_SAMPLES: f64 = 10_000.0;

/// Most candidates of one dynamic window (Table 3 gives 36 in mid-flight).
pub const MAX_WINDOW_CANDIDATES: usize = 100_000;

/// The stated range of one agent field, as its file field is named (`yaw_accel_deg`); the
/// bounds are SI, shown in `unit` (degrees for the `_deg` fields, metres for lengths whatever
/// the file's or request's units).
#[derive(Debug, Clone, Copy)]
pub struct FieldRange {
    pub field: &'static str,
    pub unit: &'static str,
    /// SI value × `display` = the value in `unit`.
    pub display: f64,
    /// Whether the lower bound itself is allowed (`0 ≤ radius`) or not (`0 < v_max`).
    pub lo_inclusive: bool,
    pub lo: f64,
    pub hi: f64,
}

impl FieldRange {
    /// `value` within the range, or the error naming the field and the range.
    pub fn check(&self, value: f64) -> Result<f64, FieldError> {
        let above = if self.lo_inclusive {
            value >= self.lo
        } else {
            value > self.lo
        };
        if value.is_finite() && above && value <= self.hi {
            return Ok(value);
        }
        let open = if self.lo_inclusive { "[" } else { "(" };
        let (k, unit) = (self.display, self.unit);
        Err(FieldError::new(
            self.field,
            format!(
                "must be a finite number in {open}{}, {}] {unit}, got {} {unit}",
                self.lo * k,
                self.hi * k,
                value * k
            ),
        ))
    }
}

const DEG: f64 = 180.0 / std::f64::consts::PI;

const fn range(field: &'static str, unit: &'static str, lo: f64, hi: f64) -> FieldRange {
    let deg = matches!(unit.as_bytes()[0], b'd');
    FieldRange {
        field,
        unit,
        display: if deg { DEG } else { 1.0 },
        lo_inclusive: false,
        lo,
        hi,
    }
}

/// The agent's fields and their ranges (SI: m, m/s, m/s², rad/s, rad/s², s), in the order of
/// [`AgentParams::validate`]. Wide enough for any arm's tool and the paper's scenes at any
/// scale, narrow enough that no product of them overflows or sizes an allocation: the counts
/// they give are bounded separately ([`MAX_AXIS_SAMPLES`], [`MAX_WINDOW_CANDIDATES`]).
pub const AGENT_RANGES: [FieldRange; 13] = [
    FieldRange {
        lo_inclusive: true,
        ..range("radius", "m", 0.0, 1e3)
    },
    range("goal_tolerance", "m", 0.0, 1e4),
    FieldRange {
        lo_inclusive: true,
        ..range("v_min", "m/s", 0.0, 1e4)
    },
    range("v_max", "m/s", 0.0, 1e4),
    range("accel", "m/s²", 0.0, 1e6),
    range("yaw_rate_max_deg", "deg/s", 0.0, 1e3),
    range("yaw_accel_deg", "deg/s²", 0.0, 1e6),
    range("pitch_rate_max_deg", "deg/s", 0.0, 1e3),
    range("pitch_accel_deg", "deg/s²", 0.0, 1e6),
    range("v_resolution", "m/s", 0.0, 1e4),
    range("rate_resolution_deg", "deg/s", 0.0, 1e3),
    range("dt", "s", 1e-6, 1e3),
    range("predict_time", "s", 0.0, 1e5),
];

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
            let within = |e: FieldError| e.within(validate::FieldPath::key("obstacles").at(j));
            match &o.core {
                // A solid's size is its own; it may be grown by any radius, 0 included.
                Core::Solid(solid) => {
                    validate::in_range("radius", o.radius_m, 0.0, validate::MAX_COORDINATE_M)
                        .map_err(within)?;
                    validate_solid(solid).map_err(within)?;
                }
                Core::Point | Core::Segment(_) => {
                    validate::positive("radius", o.radius_m).map_err(within)?;
                    validate::in_range("radius", o.radius_m, 0.0, validate::MAX_COORDINATE_M)
                        .map_err(within)?;
                }
            }
            validate::point("center", o.center_at(0.0).into()).map_err(within)?;
            validate::point("axis", o.axis_m().into()).map_err(within)?;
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
                obstacles: obstacles.into(),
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

/// A solid's sizes: finite, above 0 and at most the coordinate range (m); its orientation a
/// unit quaternion and its sweep finite.
fn validate_solid(solid: &Solid) -> Result<(), FieldError> {
    let size = |field: &str, v: f64| {
        validate::positive(field, v)?;
        validate::in_range(field, v, 0.0, validate::MAX_COORDINATE_M)
    };
    match &solid.kind {
        // Pieces are checked when they are built (finite, with volume); the whole mesh must
        // lie within the coordinate range.
        SolidKind::Hulls(_) => {
            let (offset, r) = solid.bounding_sphere();
            validate::in_range("mesh", offset.norm() + r, 0.0, validate::MAX_COORDINATE_M)?;
        }
        SolidKind::Cuboid { half_m } => {
            for (k, h) in half_m.iter().enumerate() {
                size(&format!("size[{k}]"), 2.0 * h)?;
            }
        }
        SolidKind::Cylinder {
            half_length_m,
            radius_m,
        } => {
            size("length", 2.0 * half_length_m)?;
            size("radius", *radius_m)?;
        }
    }
    let q = solid.rotation.coords;
    if !(q.iter().all(|v| v.is_finite()) && (q.norm() - 1.0).abs() < 1e-9) {
        return Err(FieldError::new(
            "quaternion_xyzw",
            "must be a finite unit quaternion",
        ));
    }
    validate::point("sweep", solid.sweep_m.into())?;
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
        assert_eq!(e.field(), "v_resolution");
        assert!(e.reason.contains("accel"), "{}", e.reason);
    }
}
