//! Scenario files (`scenarios/*.toml`): the schema, its validation into a [`Problem`], the
//! bundled scenarios, and the `[expect]` tables that say what a run must show.
//!
//! Parse, then validate: the TOML is read into raw structs that mirror the file (unknown
//! fields are errors), then converted once into SI units and checked field by field. Every
//! error names the file, the field and the reason.
//!
//! ```toml
//! name = "example"
//! description = "what the scene tests"
//! units = "m"                 # or "mm": every length (and speed) in the file
//! planner = "sds"             # default planner of `armplan run`
//! start = [1, 1, 1]
//! goal = [6, 6, 6]
//!
//! [workspace]
//! min = [0, 0, 0]
//! max = [10, 10, 10]
//!
//! [[obstacles]]
//! center = [4, 4, 4]
//! radius = 1
//!
//! [[obstacles]]               # a moving obstacle: its position at t = 0 is `center`
//! center = [2, 4, 3]
//! radius = 1
//! motion = { kind = "shuttle", axis = [0, 0, 1], amplitude = 2, speed = 1 }
//! # or { kind = "shuttle", to = [x, y, z], speed = 1 }   (from `center` to `to` and back)
//! # or { kind = "velocity", velocity = [vx, vy, vz] }
//! # or { kind = "waypoints", times = [t1, ...], points = [[x, y, z], ...] }  (from `center`
//! #    at t = 0 to each point at its time, then held)
//! known = false               # only observed by an online session (`armplan simulate`)
//!
//! [agent]                     # Table 3 by default; angles in degrees
//! v_max = 2.0
//!
//! [sds]                       # SDS parameters (see `SdsParams`)
//! temperature = 0.25
//!
//! [expect.sds]                # what `armplan check` demands of each planner
//! success = true
//! min_clearance_ge = 0.1      # in the file's units
//! ```

pub mod expect;
pub mod runner;
mod schema;
pub use schema::{
    MAX_MESH_TRIANGLES, MAX_MESH_VERTICES, MeshFields, SHAPES, ShapeFields, inline_mesh, shaped,
    waypoints,
};

use std::path::{Path, PathBuf};

use crate::plan::{PlannerKind, Problem};
use crate::validate::FieldError;

pub use expect::Expectation;
pub use schema::{Overrides, Units};

/// A validated request in SI units: the problem, the planner asked for, the arm it is for and
/// how the arm is checked. Every edge converts into it once — HTTP plans and session creation
/// ([`crate::request::ProblemSpec::validate`]), scenario files (a [`Scenario`] is one plus the
/// file's metadata), the bench's generators — and every later stage takes it.
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    /// The units the request speaks (reports are given back in them).
    pub units: Units,
    /// The problem, in SI units.
    pub problem: Problem,
    /// Planner used when none is asked for.
    pub planner: PlannerKind,
    /// The arm whose TCP the problem is for; `None` for point-agent scenes.
    pub robot: Option<std::sync::Arc<crate::robot::Robot>>,
    /// How the arm plan is checked (the robot's defaults unless asked otherwise).
    pub arm: crate::robot::arm::ArmOptions,
    /// Obstacles an online session only observes (`known = false` in a file; indices into the
    /// problem's obstacles). Offline planners know every motion.
    pub hidden: Vec<usize>,
}

/// A validated scenario: the [`Request`] a file poses, and the file's own metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    /// What each planner's run must show (`[expect.<planner>]`), in planner order.
    pub expectations: Vec<(PlannerKind, Expectation)>,
    /// Where it came from (file path or `bundled:<name>`).
    pub source: String,
    /// What it asks for (`robot = "bundled"` or a URDF path relative to the file; `[arm]`).
    pub request: Request,
}

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: {error}")]
    Invalid { file: String, error: FieldError },
    #[error("no scenario file or bundled scenario named `{0}` (bundled: {names})", names = bundled_names())]
    NotFound(String),
}

/// The scenarios shipped in `scenarios/`, embedded in the binary: `(name, TOML text)`.
pub const BUNDLED: &[(&str, &str)] = &[
    (
        "paper-dynamic",
        include_str!("../../scenarios/paper-dynamic.toml"),
    ),
    (
        "dense-static",
        include_str!("../../scenarios/dense-static.toml"),
    ),
    (
        "paper-dynamic-fast",
        include_str!("../../scenarios/paper-dynamic-fast.toml"),
    ),
    ("arm-paper", include_str!("../../scenarios/arm-paper.toml")),
    (
        "arm-hand-crossing",
        include_str!("../../scenarios/arm-hand-crossing.toml"),
    ),
    (
        "arm-two-crossing",
        include_str!("../../scenarios/arm-two-crossing.toml"),
    ),
    (
        "arm-stops-in-way",
        include_str!("../../scenarios/arm-stops-in-way.toml"),
    ),
    (
        "arm-forearm",
        include_str!("../../scenarios/arm-forearm.toml"),
    ),
    ("arm-wrist", include_str!("../../scenarios/arm-wrist.toml")),
    ("crossing", include_str!("../../scenarios/crossing.toml")),
    ("arm-cell", include_str!("../../scenarios/arm-cell.toml")),
    ("table", include_str!("../../scenarios/table.toml")),
];

fn bundled_names() -> String {
    BUNDLED
        .iter()
        .map(|(n, _)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

use crate::robot::LoadOptions;

impl Scenario {
    /// Parses and validates TOML `text`; `file` names it in errors.
    pub fn parse(file: &str, text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse_with(file, text, &LoadOptions::with_package_paths(Vec::new()))
    }

    /// [`Scenario::parse`], loading a `robot = "path"` with `robot` options (package paths,
    /// missing geometry, SRDF).
    pub fn parse_with(
        file: &str,
        text: &str,
        robot: &LoadOptions,
    ) -> Result<Scenario, ScenarioError> {
        let raw: schema::RawScenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            file: file.to_owned(),
            message: describe_toml_error(text, &e),
        })?;
        raw.validate(file, robot)
            .map_err(|error| ScenarioError::Invalid {
                file: file.to_owned(),
                error,
            })
    }

    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        Scenario::load_with(path, &LoadOptions::with_package_paths(Vec::new()))
    }

    /// [`Scenario::load`] with robot-loading options.
    pub fn load_with(path: &Path, robot: &LoadOptions) -> Result<Scenario, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            file: file.clone(),
            source,
        })?;
        Scenario::parse_with(&file, &text, robot)
    }

    /// A bundled scenario by name.
    pub fn bundled(name: &str) -> Option<Result<Scenario, ScenarioError>> {
        BUNDLED
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(n, text)| Scenario::parse(&format!("bundled:{n}"), text))
    }

    /// Every bundled scenario, in order.
    pub fn all_bundled() -> Result<Vec<Scenario>, ScenarioError> {
        BUNDLED
            .iter()
            .map(|(n, text)| Scenario::parse(&format!("bundled:{n}"), text))
            .collect()
    }

    /// Resolves a command-line argument: an existing file path, else a bundled name (also
    /// accepted as `name.toml` or `scenarios/name.toml` when no such file exists).
    pub fn resolve(arg: &str) -> Result<Scenario, ScenarioError> {
        Scenario::resolve_with(arg, &LoadOptions::with_package_paths(Vec::new()))
    }

    /// [`Scenario::resolve`] with robot-loading options for scenario files.
    pub fn resolve_with(arg: &str, robot: &LoadOptions) -> Result<Scenario, ScenarioError> {
        let path = PathBuf::from(arg);
        if path.exists() {
            return Scenario::load_with(&path, robot);
        }
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or(arg)
            .to_owned();
        if let Some(found) = Scenario::bundled(arg).or_else(|| Scenario::bundled(&stem)) {
            return found;
        }
        if path.extension().is_some() || arg.contains('/') {
            return Scenario::load_with(&path, robot);
        }
        Err(ScenarioError::NotFound(arg.to_owned()))
    }

    /// The expectation for `planner`, if the file has one.
    pub fn expectation(&self, planner: PlannerKind) -> Option<&Expectation> {
        self.expectations
            .iter()
            .find(|(k, _)| *k == planner)
            .map(|(_, e)| e)
    }
}

/// A TOML error as one line that names the field: `` `obstacles[].radius` (line 12):
/// invalid type... ``. The field is read off the source at the error's position (the key on
/// that line and the table header above it), since toml's messages do not always name it.
fn describe_toml_error(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().trim().replace('\n', " ");
    let Some(span) = e.span() else {
        return message;
    };
    let offset = span.start.min(text.len());
    let line_no = text[..offset].matches('\n').count() + 1;
    let line = text.lines().nth(line_no - 1).unwrap_or("");
    let table = text[..offset]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(|h| h.trim_matches(|c| c == '[' || c == ']').trim().to_owned());
    let key = line
        .split_once('=')
        .map(|(k, _)| k.trim().trim_matches('"').to_owned())
        .filter(|k| !k.is_empty() && !k.starts_with('['));
    let field = match (table, key) {
        (Some(t), Some(k)) if !line.trim_start().starts_with('[') => Some(format!("{t}.{k}")),
        (None, Some(k)) => Some(k),
        (Some(t), _) => Some(t),
        _ => None,
    };
    match field {
        Some(f) => format!("`{f}` (line {line_no}): {message}"),
        None => format!("line {line_no}: {message}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_bundled_scenario_parses() {
        let all = Scenario::all_bundled().expect("bundled scenarios are valid");
        assert_eq!(all.len(), BUNDLED.len());
        for s in &all {
            assert!(!s.expectations.is_empty(), "{} has no [expect]", s.name);
        }
    }

    #[test]
    fn resolve_accepts_names_and_file_like_names() {
        assert_eq!(
            Scenario::resolve("paper-dynamic").expect("by name").name,
            "paper-dynamic"
        );
        assert!(matches!(
            Scenario::resolve("no-such-scene"),
            Err(ScenarioError::NotFound(_))
        ));
        assert!(matches!(
            Scenario::resolve("/nonexistent/dir/x.toml"),
            Err(ScenarioError::Read { .. })
        ));
    }
}
