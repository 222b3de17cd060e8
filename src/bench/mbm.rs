//! `armplan bench --mbm DIR`: MotionBenchMaker's problems (Chamzas et al., RA-L 2021) — a
//! MoveIt `PlanningScene` and `MotionPlanRequest` per problem, `sceneNNNN.yaml` and
//! `requestNNNN.yaml` in one directory per family — planned one at a time through the same
//! reading as `POST /v1/moveit/plan` ([`crate::moveit`]) and the same arm pipeline as every
//! plan, then every returned motion checked by the independent [`Oracle`] at
//! [`ORACLE_STEP_RAD`] joint steps.
//!
//! Columns as VAMP reports them: valid (the start and the goal accepted as collision-free) /
//! solved / total; the plan time (planning and simplification: armplan's joint-space planner
//! shortcuts its path inside the plan, so they are one figure) — mean, median, p95, max; the
//! path cost (the L2 length in joint space of the returned path's points, after
//! simplification); the motion's duration; plans by the fallback; failures by code; and
//! **colliding successes** (any oracle sample in contact), which must be none.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use super::oracle::{Oracle, OracleReport};
use crate::moveit;
use crate::plan::{Code, PlanContext, PlannerKind};
use crate::robot::Robot;
use crate::scenario::runner;

/// The oracle's joint step (rad): at most this much joint motion between two samples.
pub const ORACLE_STEP_RAD: f64 = 0.005;

/// One problem's outcome.
#[derive(Debug, Clone)]
pub struct ProblemRun {
    pub family: String,
    pub name: String,
    /// The request could be read (else `failure` says why).
    pub read: bool,
    /// Start and goal accepted as collision-free.
    pub valid: bool,
    pub solved: bool,
    /// The failure's code (`START_IN_COLLISION`, ..., or `INVALID_REQUEST` for a file that
    /// cannot be read) and reason.
    pub failure: Option<(String, String)>,
    pub plan_ms: f64,
    pub cost_rad: f64,
    pub duration_s: f64,
    pub fallback: bool,
    /// The largest joint error at the last point (rad).
    pub goal_error_rad: f64,
    pub oracle: Option<OracleReport>,
}

/// The problems of `dir`: its family subdirectories (sorted), or `dir` itself when it holds
/// `scene*.yaml` files; each scene with its request.
///
/// # Errors
/// `dir` cannot be read or holds no problem.
pub fn problems(dir: &Path) -> Result<Vec<(String, PathBuf, PathBuf)>, String> {
    let list = |d: &Path| -> Result<Vec<PathBuf>, String> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(d)
            .map_err(|e| format!("{}: cannot read: {e}", d.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        v.sort();
        Ok(v)
    };
    let scenes_in = |d: &Path, family: &str| -> Result<Vec<(String, PathBuf, PathBuf)>, String> {
        Ok(list(d)?
            .into_iter()
            .filter_map(|p| {
                let name = p.file_name()?.to_str()?;
                let n = name.strip_prefix("scene")?.strip_suffix(".yaml")?;
                let request = d.join(format!("request{n}.yaml"));
                request
                    .exists()
                    .then(|| (family.to_owned(), p.clone(), request))
            })
            .collect())
    };
    let here = scenes_in(dir, &family_name(dir))?;
    let mut out = if here.is_empty() {
        let mut all = Vec::new();
        for sub in list(dir)?.into_iter().filter(|p| p.is_dir()) {
            all.extend(scenes_in(&sub, &family_name(&sub))?);
        }
        all
    } else {
        here
    };
    out.sort();
    if out.is_empty() {
        return Err(format!(
            "{}: no sceneNNNN.yaml with its requestNNNN.yaml here or in its subdirectories",
            dir.display()
        ));
    }
    Ok(out)
}

fn family_name(d: &Path) -> String {
    d.file_name()
        .map_or(String::new(), |s| s.to_string_lossy().into_owned())
}

/// Plans one problem for `robot` with `planner` (the goal's default when `None`) and checks
/// what it returns.
pub fn run_problem(
    robot: &Arc<Robot>,
    family: &str,
    scene: &Path,
    request: &Path,
    planner: Option<PlannerKind>,
    seed: u64,
) -> ProblemRun {
    let name = scene
        .file_stem()
        .map_or(String::new(), |s| s.to_string_lossy().into_owned());
    let mut out = ProblemRun {
        family: family.to_owned(),
        name,
        read: false,
        valid: false,
        solved: false,
        failure: None,
        plan_ms: 0.0,
        cost_rad: 0.0,
        duration_s: 0.0,
        fallback: false,
        goal_error_rad: 0.0,
        oracle: None,
    };
    let read = match moveit::read_files(scene, request, robot, &moveit::FILE_LIMITS) {
        Ok(r) => r,
        Err(e) => {
            out.failure = Some((Code::InvalidRequest.as_str().to_owned(), e.message));
            return out;
        }
    };
    out.read = true;
    let planner = planner.unwrap_or(read.request.planner);
    let budget = Duration::from_millis(read.budget_ms.unwrap_or(moveit::DEFAULT_BUDGET_MS));
    let run = runner::run_request(
        &out.name,
        &read.request,
        planner,
        PlanContext::new(seed, Some(budget)),
    );
    out.plan_ms = run.plan_time.as_secs_f64() * 1e3;
    match run.outcome() {
        Err(e) => {
            let code = e.code();
            out.valid = !matches!(code, Code::StartInCollision | Code::GoalInCollision);
            out.failure = Some((e.reason().as_str().to_owned(), e.to_string()));
        }
        Ok(done) => {
            out.valid = true;
            out.solved = true;
            if let Some(arm) = &done.arm {
                let q = &arm.trajectory.positions_rad;
                out.cost_rad = q
                    .windows(2)
                    .map(|w| {
                        (0..w[0].len())
                            .map(|j| (w[1][j] - w[0][j]).powi(2))
                            .sum::<f64>()
                            .sqrt()
                    })
                    .sum();
                out.duration_s = arm.trajectory.t_s.last().copied().unwrap_or(0.0);
                out.fallback = arm.fallback.is_some();
                if let (Some(last), Some(goal)) = (q.last(), &read.request.arm.goal_joints_rad) {
                    out.goal_error_rad = (0..goal.len())
                        .map(|j| (last[j] - goal[j]).abs())
                        .fold(0.0, f64::max);
                }
                let robot = run.robot.as_deref().unwrap_or(robot);
                let oracle = Oracle::new(robot, &read.request.problem.scene);
                out.oracle = Some(oracle.motion(robot, &arm.motion, ORACLE_STEP_RAD));
            }
        }
    }
    out
}

fn stats(mut v: Vec<f64>) -> String {
    if v.is_empty() {
        return "–".into();
    }
    v.sort_by(f64::total_cmp);
    let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    format!(
        "{mean:.1} / {:.1} / {:.1} / {:.1}",
        at(0.5),
        at(0.95),
        v[v.len() - 1]
    )
}

/// The report of `runs` (Markdown): one row per family and one for all.
pub fn report(runs: &[ProblemRun]) -> String {
    let mut families: Vec<&str> = runs.iter().map(|r| r.family.as_str()).collect();
    families.dedup();
    let mut out = String::from(
        "| family | valid / solved / total | plan ms mean / median / p95 / max | path cost rad median | motion s median | fallback | goal error max (rad) | colliding successes | oracle least clearance (mm) | failures |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    let row = |name: &str, rs: Vec<&ProblemRun>| {
        let solved: Vec<&&ProblemRun> = rs.iter().filter(|r| r.solved).collect();
        let median = |mut v: Vec<f64>| {
            if v.is_empty() {
                return "–".to_owned();
            }
            v.sort_by(f64::total_cmp);
            format!("{:.2}", v[v.len() / 2])
        };
        let colliding = solved
            .iter()
            .filter(|r| r.oracle.is_some_and(|o| o.colliding()))
            .count();
        let least = solved
            .iter()
            .filter_map(|r| r.oracle)
            .map(|o| o.obstacle_m.min(o.self_m))
            .fold(f64::INFINITY, f64::min);
        let mut failures: Vec<(String, usize)> = Vec::new();
        for r in &rs {
            if let Some((code, _)) = &r.failure {
                match failures.iter_mut().find(|(c, _)| c == code) {
                    Some((_, n)) => *n += 1,
                    None => failures.push((code.clone(), 1)),
                }
            }
        }
        format!(
            "| {name} | {} / {} / {} | {} | {} | {} | {} | {:.2e} | {}{} | {} | {} |\n",
            rs.iter().filter(|r| r.valid).count(),
            solved.len(),
            rs.len(),
            stats(rs.iter().filter(|r| r.valid).map(|r| r.plan_ms).collect()),
            median(solved.iter().map(|r| r.cost_rad).collect()),
            median(solved.iter().map(|r| r.duration_s).collect()),
            solved.iter().filter(|r| r.fallback).count(),
            solved.iter().map(|r| r.goal_error_rad).fold(0.0, f64::max),
            colliding,
            if colliding > 0 { " **COLLIDING**" } else { "" },
            if least.is_finite() {
                format!("{:.1}", least * 1e3)
            } else {
                "–".into()
            },
            failures
                .iter()
                .map(|(c, n)| format!("{c} × {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    for f in &families {
        out.push_str(&row(f, runs.iter().filter(|r| r.family == *f).collect()));
    }
    out.push_str(&row("all", runs.iter().collect()));
    out
}
