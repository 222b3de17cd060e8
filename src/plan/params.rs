//! The planners' parameters, one table per planner (`[sds]`, `[dwa]`, `[apf]`, `[rrt]` in
//! scenario files) and their validation: a leaf that the problem ([`super::problem`]) and the
//! planners both use, so neither depends on the other for them. Each planner's module documents
//! what its parameters mean in the paper's terms.

use super::fuzzy::Weights;
use crate::geometry::Scene;
use crate::validate::{self, FieldError};

/// Annealing schedule (optional): the temperature starts at `start` and is multiplied by
/// `factor` after every iteration until it reaches [`SdsParams::temperature`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anneal {
    pub start: f64,
    pub factor: f64,
}

/// SDS parameters. Lengths are dimensionless multiples of the reference length `ℓ` (module
/// docs) except `safety_margin_m`, a physical distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SdsParams {
    /// Number of segments `s`; `None` picks `ceil(|G − S| / (ℓ / 2))`, clamped to 8..=256.
    pub segments: Option<usize>,
    /// Initial step `δ0 / ℓ`. Default 0.25.
    pub step0: f64,
    /// Final step `δ_min / ℓ`: the search stops when the step falls below it. Default 0.01.
    pub step_min: f64,
    /// Temperature `T` of the penalty neurons (design §1). Default 0.25: at the surface the
    /// energy's slope is `1 / (8 T² R)`, steep enough at 0.25 to push a node out against the
    /// path energy's pull; at 0.1 a node deep inside sees an almost flat field and stays stuck,
    /// at 0.5 the field spreads beyond 2 R and bends paths around obstacles they would clear.
    pub temperature: f64,
    /// Optional annealing schedule (off by default).
    pub anneal: Option<Anneal>,
    /// Weight `ζ` of the collision energy. Default 1.
    pub zeta: f64,
    /// Weight `η` of the (normalised) path energy. Default 0.05, chosen on seeded random
    /// scenes (radius-1 spheres in a 10 m cube): lower values push paths farther out and make
    /// them longer; higher ones let the path's pull hold nodes inside spheres. Escape stages
    /// lower it where a path stays stuck.
    pub eta: f64,
    /// Iteration (sweep) cap. Default 1000.
    pub max_iterations: usize,
    /// Extra inflation of every obstacle in the energy (m), on top of the agent radius: the
    /// field then pushes the path that much farther out. Default 0. The exact final check
    /// uses the agent-inflated radius without it (a margin shapes the path; contact is what
    /// fails it).
    pub safety_margin_m: f64,
    /// Maximum distance between consecutive key nodes, `/ ℓ`. Default 3.
    pub key_node_spacing: f64,
    /// Escape stages (default 2): when the converged path fails the exact check, the search
    /// continues from it with `η` multiplied by [`SdsParams::escape_eta_factor`] and the step
    /// reset to `δ0`. A node caught deep inside a sphere sees an almost flat field (the double
    /// sigmoid saturates, and a path through a centre is a saddle), so only a stiffer
    /// obstacle-to-path ratio pushes it out. Lowering `η` lowers `Q`, so the energy history
    /// stays non-increasing across stages.
    pub escape_stages: usize,
    /// Factor applied to `η` at each escape stage. Default 0.2.
    pub escape_eta_factor: f64,
}

impl Default for SdsParams {
    fn default() -> Self {
        Self {
            segments: None,
            step0: 0.25,
            step_min: 0.01,
            temperature: 0.25,
            anneal: None,
            zeta: 1.0,
            eta: 0.05,
            max_iterations: 1000,
            safety_margin_m: 0.0,
            key_node_spacing: 3.0,
            escape_stages: 2,
            escape_eta_factor: 0.2,
        }
    }
}

/// Largest gain or weight a parameter may set (ζ, η, APF's gains).
pub const MAX_GAIN: f64 = 1e6;

/// Largest length a parameter may set (m): far beyond any scene, small enough that no
/// square of it overflows.
pub const MAX_LENGTH_M: f64 = 1e6;

/// Largest accepted segment count.
pub const MAX_SEGMENTS: usize = 4096;
/// Largest accepted iteration cap.
pub const MAX_ITERATIONS: usize = 1_000_000;

impl SdsParams {
    /// Checks every field; errors name the field (without a parent prefix).
    pub fn validate(&self) -> Result<(), FieldError> {
        if let Some(s) = self.segments {
            validate::count_in_range("segments", s, 2, MAX_SEGMENTS)?;
        }
        validate::in_range("step0", self.step0, 1e-6, 100.0)?;
        validate::in_range("step_min", self.step_min, 1e-9, 100.0)?;
        if self.step_min > self.step0 {
            return Err(FieldError::new(
                "step_min",
                format!("must not exceed step0 ({} > {})", self.step_min, self.step0),
            ));
        }
        validate::in_range("temperature", self.temperature, 1e-3, 100.0)?;
        if let Some(a) = self.anneal {
            validate::in_range("anneal.start", a.start, self.temperature, 100.0)?;
            validate::in_range("anneal.factor", a.factor, 1e-3, 1.0 - 1e-9)?;
        }
        validate::in_range("zeta", self.zeta, 0.0, MAX_GAIN)?;
        validate::in_range("eta", self.eta, 0.0, MAX_GAIN)?;
        if self.zeta == 0.0 && self.eta == 0.0 {
            return Err(FieldError::new("zeta", "zeta and eta must not both be 0"));
        }
        validate::count_in_range("max_iterations", self.max_iterations, 1, MAX_ITERATIONS)?;
        validate::in_range("safety_margin", self.safety_margin_m, 0.0, MAX_LENGTH_M)?;
        validate::in_range("key_node_spacing", self.key_node_spacing, 1e-3, 1e6)?;
        validate::count_in_range("escape_stages", self.escape_stages, 0, 16)?;
        validate::in_range("escape_eta_factor", self.escape_eta_factor, 1e-6, 1.0)?;
        Ok(())
    }
}

/// How predicted points see moving obstacles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObstaclePrediction {
    /// At the time each predicted point is reached (default).
    Predicted,
    /// At their current positions, as the paper does.
    None,
}

/// How the `dist` term of the score is measured (design §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DistMode {
    /// Along the candidate's **path** (Fox et al. 1997): the curve of the constant command
    /// traced by arc length, every `ds` up to `dist_length`, obstacles where they are now —
    /// the same for every speed with the same rates (default).
    Path,
    /// Over the timed rollout of `predict_time` (this project's earlier reading, kept so the
    /// difference stays measurable): a speed penalty that makes FC-DWA stall.
    Rollout,
}

/// How the yaw heading term treats a target far above or below the agent (design §3 leaves it
/// open; the issue measures them). Near the vertical the bearing's yaw is ill-defined: a small
/// move swings it by up to π, and the paper's term then pulls the agent round in circles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum YawHeading {
    /// The paper's `|wrap(bearing_yaw − φ_end)|`, whatever the bearing's pitch.
    Paper,
    /// That error times `cos(bearing pitch)`: it fades as the target nears the vertical.
    CosPitch,
    /// What the yaw adds to the 3D angle `ψ` between the heading and the bearing beyond the
    /// pitch error: `ψ − |bearing_pitch − θ_end|` (≥ 0 by the triangle inequality on the
    /// sphere). Equal to the paper's error when both directions are horizontal, 0 for a target
    /// straight above or below, `≈ cos θ |Δφ|` for small errors at a common pitch.
    Spherical,
}

/// What the heading terms of eq. 16 point at (design §5 reads eq. 17 as the current target).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Aim {
    /// The current target: the key node, or the goal (design §5; default).
    Target,
    /// Ours, for arms: the point one prediction's reach at full speed (`v_max ·
    /// predict_time`) ahead along the remaining targets' polyline (the goal when that is
    /// nearer), sub-goals still switching as design §5 says. The heading is measured from a
    /// candidate's predicted end, so a target nearer than the prediction reaches makes every
    /// fast candidate end past it, facing away: with SDS key nodes a few centimetres apart the
    /// arm's tip crawled at a fifth of its speed limit (seed 1 of the random arm suite: 450
    /// control steps per plan; 200 with this aim, and 15 % fewer plans left to the joint-space
    /// fallback).
    Lookahead,
}

/// Local-planner parameters beyond the agent's Table 3 limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DwaParams {
    /// Fixed weights of traditional DWA (design §3): α = β = 0.05, γ = 0.2, μ = 0.1.
    pub weights: Weights,
    /// Cap of the `dist` term (m); `None`: twice the smallest obstacle radius (design §3).
    pub dist_cap_m: Option<f64>,
    /// Sensing range that normalises `DistObstacle` (m); `None`: the dist cap (design §4).
    pub d_sense_m: Option<f64>,
    /// How `dist` is measured. Default [`DistMode::Path`].
    pub dist_mode: DistMode,
    /// How the yaw heading term treats steep bearings. Default [`YawHeading::CosPitch`].
    pub yaw_heading: YawHeading,
    /// Arc length of the path `dist` is measured along (m); `None`: the dist cap.
    pub dist_length_m: Option<f64>,
    /// Spacing of the points along that path (m); `None`: a sixteenth of its length.
    pub ds_m: Option<f64>,
    /// Distance at which a sub-goal counts as reached (m); `None`: twice the goal tolerance.
    pub subgoal_tolerance_m: Option<f64>,
    pub obstacle_prediction: ObstaclePrediction,
    /// Control-step cap of a run. Default 3000 (300 s at Table 3's dt).
    pub max_steps: usize,
    /// A run fails as stuck after this many consecutive steps without an admissible velocity.
    /// Default 30 (3 s at Table 3's dt).
    pub stuck_steps: usize,
    /// A run fails as stalled after this many consecutive steps at rest without moving (a
    /// local minimum of the evaluation). Default 100 (10 s at Table 3's dt): waiting for a
    /// moving obstacle to pass is slower than that only in contrived scenes.
    pub stall_steps: usize,
    /// Largest |pitch|. Default 80°.
    pub pitch_limit_rad: f64,
    /// What the heading terms point at. Default [`Aim::Target`]; arms [`Aim::Lookahead`]
    /// ([`DwaParams::arm`]).
    pub aim: Aim,
    /// Ours: near the final goal, no faster than the agent can still turn into it
    /// ([`super::dwa::arrival_speed_cap`]). Default on; off reproduces the paper's plain window, whose
    /// agent orbits a goal it arrives at off-heading.
    pub arrival_limit: bool,
}

/// Traditional DWA's fixed weights (design §3).
pub const TRADITIONAL_WEIGHTS: Weights = Weights {
    alpha: 0.05,
    beta: 0.05,
    gamma: 0.2,
    mu: 0.1,
};

impl Default for DwaParams {
    fn default() -> Self {
        Self {
            weights: TRADITIONAL_WEIGHTS,
            dist_cap_m: None,
            d_sense_m: None,
            dist_mode: DistMode::Path,
            yaw_heading: YawHeading::CosPitch,
            dist_length_m: None,
            ds_m: None,
            subgoal_tolerance_m: None,
            obstacle_prediction: ObstaclePrediction::Predicted,
            max_steps: 3000,
            stuck_steps: 30,
            stall_steps: 100,
            pitch_limit_rad: 80f64.to_radians(),
            aim: Aim::Target,
            arrival_limit: true,
        }
    }
}

impl DwaParams {
    /// The defaults for an arm's TCP: [`Aim::Lookahead`], the rest as [`DwaParams::default`].
    pub fn arm() -> Self {
        Self {
            aim: Aim::Lookahead,
            ..Self::default()
        }
    }
}

/// Most points a candidate's `dist` path may have (bounds `dist_length / ds`).
pub const MAX_PATH_POINTS: usize = 1024;

/// Largest accepted step cap.
pub const MAX_STEPS: usize = 1_000_000;

impl DwaParams {
    /// Checks every field; errors name the field (without a parent prefix).
    pub fn validate(&self) -> Result<(), FieldError> {
        for (field, w) in [
            ("alpha", self.weights.alpha),
            ("beta", self.weights.beta),
            ("gamma", self.weights.gamma),
            ("mu", self.weights.mu),
        ] {
            validate::in_range(field, w, 0.0, 1.0)?;
        }
        for (field, v) in [
            ("dist_cap", self.dist_cap_m),
            ("d_sense", self.d_sense_m),
            ("dist_length", self.dist_length_m),
            ("ds", self.ds_m),
            ("subgoal_tolerance", self.subgoal_tolerance_m),
        ] {
            if let Some(v) = v {
                validate::positive(field, v)?;
                validate::in_range(field, v, 0.0, MAX_LENGTH_M)?;
            }
        }
        if let (Some(ds), Some(length)) = (self.ds_m, self.dist_length_m) {
            // Bounds the points a candidate traces.
            validate::in_range("ds", ds, length / MAX_PATH_POINTS as f64, length)?;
        }
        validate::count_in_range("max_steps", self.max_steps, 1, MAX_STEPS)?;
        validate::count_in_range("stuck_steps", self.stuck_steps, 1, MAX_STEPS)?;
        validate::count_in_range("stall_steps", self.stall_steps, 1, MAX_STEPS)?;
        validate::in_range(
            "pitch_limit_deg",
            self.pitch_limit_rad,
            1f64.to_radians(),
            89f64.to_radians(),
        )?;
        Ok(())
    }

    /// The `dist` cap for a scene: the configured one, else twice its smallest obstacle
    /// radius (1 m when there is no obstacle).
    pub fn dist_cap_for(&self, scene: &Scene) -> f64 {
        self.dist_cap_m
            .unwrap_or_else(|| 2.0 * scene.min_radius_m().unwrap_or(0.5))
    }

    /// The `dist` path's length and point spacing for a scene (design §3): `dist_length`
    /// (default the dist cap) and `ds` (default a sixteenth of it, at most
    /// [`MAX_PATH_POINTS`] points).
    pub fn dist_path_for(&self, scene: &Scene) -> (f64, f64) {
        let length = self
            .dist_length_m
            .unwrap_or_else(|| self.dist_cap_for(scene));
        let ds = self
            .ds_m
            .unwrap_or(length / 16.0)
            .max(length / MAX_PATH_POINTS as f64);
        (length, ds)
    }
}

/// APF parameters; lengths are multiples of `ℓ` (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApfParams {
    /// Step length `/ ℓ`. Default 0.05 (0.05 m in the paper's scenes: a few hundred steps).
    pub step: f64,
    /// Attractive gain. Default 1.
    pub k_att: f64,
    /// Repulsive gain. Default 0.5.
    pub k_rep: f64,
    /// Influence distance `ρ0 / ℓ`. Default 1.
    pub influence: f64,
    /// Steps without progress that count as a local minimum. Default 200.
    pub stall_window: usize,
    /// Step cap. Default 20 000.
    pub max_steps: usize,
}

impl Default for ApfParams {
    fn default() -> Self {
        Self {
            step: 0.05,
            k_att: 1.0,
            k_rep: 0.5,
            influence: 1.0,
            stall_window: 200,
            max_steps: 20_000,
        }
    }
}

impl ApfParams {
    /// Checks every field; errors name the field (without a parent prefix).
    pub fn validate(&self) -> Result<(), FieldError> {
        validate::in_range("step", self.step, 1e-6, 10.0)?;
        validate::positive("k_att", self.k_att)?;
        validate::in_range("k_att", self.k_att, 0.0, MAX_GAIN)?;
        validate::in_range("k_rep", self.k_rep, 0.0, MAX_GAIN)?;
        validate::in_range("influence", self.influence, 1e-6, 1e3)?;
        validate::count_in_range("stall_window", self.stall_window, 1, 1_000_000)?;
        validate::count_in_range("max_steps", self.max_steps, 1, 1_000_000)?;
        Ok(())
    }
}

/// RRT / RRT* parameters; lengths are multiples of `ℓ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RrtParams {
    /// Steering step `/ ℓ`. Default 0.5.
    pub step: f64,
    /// Probability of sampling the goal. Default 0.05.
    pub goal_bias: f64,
    /// Sample cap. Default 20 000.
    pub max_samples: usize,
    /// Largest RRT* neighbourhood radius `/ ℓ`. Default 3.
    pub rewire_max: f64,
    /// RRT*: extra samples after the first solution, as a multiple of the samples it took.
    /// Default 1 (twice the samples in all).
    pub refine: f64,
}

impl Default for RrtParams {
    fn default() -> Self {
        Self {
            step: 0.5,
            goal_bias: 0.05,
            max_samples: 20_000,
            rewire_max: 3.0,
            refine: 1.0,
        }
    }
}

impl RrtParams {
    /// Checks every field; errors name the field (without a parent prefix).
    pub fn validate(&self) -> Result<(), FieldError> {
        validate::in_range("step", self.step, 1e-4, 1e3)?;
        validate::in_range("goal_bias", self.goal_bias, 0.0, 1.0)?;
        validate::count_in_range("max_samples", self.max_samples, 1, 1_000_000)?;
        validate::in_range("rewire_max", self.rewire_max, 1e-4, 1e3)?;
        validate::in_range("refine", self.refine, 0.0, 100.0)?;
        Ok(())
    }
}

/// The parameters of every planner (each reads its own).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlannerParams {
    pub sds: SdsParams,
    pub dwa: DwaParams,
    pub apf: ApfParams,
    pub rrt: RrtParams,
}

impl PlannerParams {
    /// The defaults for an arm's TCP ([`DwaParams::arm`]).
    pub fn arm() -> Self {
        Self {
            dwa: DwaParams::arm(),
            ..Self::default()
        }
    }

    /// Checks every planner's parameters; errors are prefixed `sds.`, `dwa.`, `apf.`, `rrt.`.
    pub fn validate(&self) -> Result<(), FieldError> {
        self.sds.validate().map_err(|e| e.within("sds"))?;
        self.dwa.validate().map_err(|e| e.within("dwa"))?;
        self.apf.validate().map_err(|e| e.within("apf"))?;
        self.rrt.validate().map_err(|e| e.within("rrt"))?;
        Ok(())
    }
}
