//! The online suite (`armplan bench --online-suite N`): seeded session cases of the three kinds
//! online sessions are judged on, for the bundled arm or a robot of the user's, run closed loop
//! with every moving obstacle hidden and judged independently.
//!
//! Case `i` is of kind `i mod 3`. Its TCP start and goal are drawn as the random arm suite's
//! ([`super::random_arm`]), among 0–3 known static spheres off the start–goal line, with one or
//! two hidden spheres (25–70 mm) that
//! - **cross** the start–goal line once, at 100–800 mm/s, square to it;
//! - **stop in the way**: come onto the line at 150–500 mm/s, stay there 1–2 s and go back;
//! - **come at the goal**: 2.5–5 s in (when the arm is at its goal or about to be), come at
//!   150–400 mm/s to a point within half their radius of the goal TCP — a contact for an arm
//!   that stays where it is — stay there 1 s and go back.
//!
//! Every hidden sphere begins at least [`START_CLEAR_M`] beyond the safety margin from the arm
//! at its start configuration (a draw that does not is drawn again).
//!
//! Each case runs as a session ([`crate::online::simulate`]: the hidden spheres observed every
//! period, with the given noise and latency; every period's commanded motion checked against
//! the true obstacles, certified between samples) that goes on [`WATCH_AFTER_ARRIVAL_S`] after
//! the arm arrives, so an arm at rest at its goal is judged like a moving one. The same case
//! planned offline with the motion known (`sds-fcdwa`) gives the duration the online arrival is
//! compared with. A case one of whose spheres runs into the robot's base or shoulder (a contact
//! whatever the arm does, [`simulate::runs_into_the_base`]) is left out and counted — a draw
//! whose sphere would enter the column above the base is drawn again — and a contact the base
//! check finds unavoidable at the time is counted apart from the others; every other contact
//! is judged by witness evasions from the commands half a second before it
//! ([`simulate::witness_clearance`]: the first three joints accelerated at their limits every
//! way, then a stop) — one that keeps clear makes it an **avoidable** contact.

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;
use std::sync::Arc;
use std::time::Duration;

use super::random_arm::{draw_ends, mm, random_unit, round, validated};
use crate::online::simulate::{self, Ending, SimOptions, percentile};
use crate::plan::{PlanContext, PlannerKind};
use crate::robot::Robot;
use crate::scenario::Scenario;

/// How long a run goes on after the arm arrives (s): the goal kind's spheres come 2.5–5 s in
/// and are gone 3–4 s later.
pub const WATCH_AFTER_ARRIVAL_S: f64 = 8.0;

/// The longest run (s of session time).
pub const MAX_RUN_S: f64 = 40.0;

/// The kinds of case, in the order cases cycle through them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    Crossing,
    StopInTheWay,
    AtTheGoal,
}

impl Kind {
    pub const ALL: [Kind; 3] = [Kind::Crossing, Kind::StopInTheWay, Kind::AtTheGoal];

    pub fn name(self) -> &'static str {
        match self {
            Kind::Crossing => "crossing",
            Kind::StopInTheWay => "stop in the way",
            Kind::AtTheGoal => "at the goal",
        }
    }
}

/// The suite's options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnlineSuite {
    pub count: usize,
    pub seed: u64,
}

/// One case: its kind and the request (the moving spheres' motion known to the offline plan,
/// hidden from the session).
#[derive(Debug, Clone)]
pub struct Case {
    pub kind: Kind,
    pub scenario: Scenario,
}

/// The suite's cases for `robot`, in order.
pub fn cases(suite: &OnlineSuite, robot: &Arc<Robot>) -> Vec<Case> {
    (0..suite.count).map(|i| case(suite, robot, i)).collect()
}

/// Case `i` of the suite for `robot` (module docs); draws are repeated until one is a valid
/// request.
pub fn case(suite: &OnlineSuite, robot: &Arc<Robot>, i: usize) -> Case {
    let kind = Kind::ALL[i % Kind::ALL.len()];
    // The vertical column about the first joint's axis, which no arm motion clears.
    let (axis_mm, _) = crate::request::reach_about_first_joint_mm(robot);
    let column = Column {
        x_mm: axis_mm[0],
        y_mm: axis_mm[1],
        radius_mm: column_radius_mm(robot, &axis_mm),
    };
    let mut rng =
        ChaCha8Rng::seed_from_u64(suite.seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    loop {
        let Some((start, goal)) = draw_ends(&mut rng, robot) else {
            continue;
        };
        let mut obstacles = Vec::new();
        let statics = rng.random_range(0..=3);
        for _ in 0..statics * 20 {
            if obstacles.len() == statics {
                break;
            }
            let r: f64 = rng.random_range(20.0..60.0);
            let along = start + (goal - start) * rng.random_range(0.2..0.8);
            let c = along + random_unit(&mut rng) * rng.random_range(r + 60.0..r + 160.0);
            if (c - start).norm() < r + 60.0 || (c - goal).norm() < r + 60.0 || c.z < r {
                continue;
            }
            obstacles.push(serde_json::json!({"center_mm": mm(&c), "radius_mm": round(r)}));
        }
        let movers = rng.random_range(1..=2);
        let mut moving = Vec::new();
        for _ in 0..movers * 20 {
            if moving.len() == movers {
                break;
            }
            if let Some(o) = mover(&mut rng, kind, &start, &goal, &column) {
                moving.push(o);
            }
        }
        if moving.is_empty() {
            continue;
        }
        obstacles.extend(moving);
        let Some(request) = validated(robot, &start, &goal, obstacles) else {
            continue;
        };
        // Valid: the arm clear at the start (the spheres where they are then) and at the goal,
        // and no hidden sphere begins where the arm could not get away in time.
        let Ok(prepared) = crate::motion::prepare(&request.problem, robot, &request.arm) else {
            continue;
        };
        if starts_on_the_arm(robot, &request, &prepared.ends.start_rad) {
            continue;
        }
        return Case {
            kind,
            scenario: Scenario {
                name: format!("online-suite-{}-{i}", suite.seed),
                description: format!(
                    "online suite seed {}, case {i}: {}",
                    suite.seed,
                    kind.name()
                ),
                expectations: Vec::new(),
                source: format!("online-suite:{}:{i}", suite.seed),
                request,
            },
        };
    }
}

/// How far (m, beyond the safety margin) every hidden sphere begins from the arm at its start
/// configuration: the TCP line rule (a moving sphere begins 250 mm beyond its radius from the
/// start–goal line) leaves a link out of the TCP's way — a UR5e's forearm — free to begin
/// against one, a contact no reaction can avoid.
pub const START_CLEAR_M: f64 = 0.1;

/// Whether a moving sphere of `request` begins within [`START_CLEAR_M`] beyond the margin of
/// the arm at `start` (draw again).
fn starts_on_the_arm(
    robot: &Robot,
    request: &crate::scenario::Request,
    start: &crate::robot::Joints,
) -> bool {
    let scene = &request.problem.scene;
    let shapes = robot.collision.without_floor();
    let mut per_link = crate::robot::collision::ArmShapes::scratch(robot);
    scene.obstacles.iter().any(|o| {
        if o.is_static() {
            return false;
        }
        let alone = crate::geometry::Scene {
            obstacles: vec![o.clone()].into(),
            ..scene.clone()
        };
        shapes
            .clearances(robot, start, &alone, 0.0, &mut per_link)
            .distance_m
            < request.arm.safety_margin_m + START_CLEAR_M
    })
}

/// The column above the robot's base (mm): a sphere's path that enters it is drawn again (no
/// arm motion avoids a sphere there, module docs).
struct Column {
    x_mm: f64,
    y_mm: f64,
    radius_mm: f64,
}

/// How far the links that only turn about the vertical (the base, and a shoulder only the
/// first joint moves, [`Robot::floor_level_frame`]) reach from the first joint's axis at
/// `axis_mm` (mm), by their shapes' bounding capsules, plus 50 mm.
fn column_radius_mm(robot: &Robot, axis_mm: &[f64; 3]) -> f64 {
    let mut frames = [nalgebra::Isometry3::identity(); crate::robot::MAX_FRAMES];
    let n = robot.frame_count().min(frames.len());
    robot.frames(&robot.home(), &mut frames[..n]);
    let low = robot.floor_level_frame();
    let from_axis = |p: &Point3<f64>| (p.x * 1e3 - axis_mm[0]).hypot(p.y * 1e3 - axis_mm[1]);
    robot
        .links
        .iter()
        .filter(|l| l.frame <= low && l.frame < n)
        .flat_map(|l| {
            let f = frames[l.frame];
            l.shapes.iter().map(move |shape| {
                let (a, b, r) = shape.bounding_capsule();
                from_axis(&(f * a)).max(from_axis(&(f * b))) + r * 1e3
            })
        })
        .fold(0.0, f64::max)
        + 50.0
}

impl Column {
    /// Whether a sphere of radius `r` (mm) on the straight move from `a` to `b` (mm) enters it.
    fn entered(&self, a: &Point3<f64>, b: &Point3<f64>, r: f64) -> bool {
        let steps = ((b - a).norm() / 10.0).ceil().max(1.0) as usize;
        (0..=steps).any(|k| {
            let p = a + (b - a) * (k as f64 / steps as f64);
            (p.x - self.x_mm).hypot(p.y - self.y_mm) < self.radius_mm + r
        })
    }
}

/// A unit vector square to `u` (unit), drawn at random.
fn square_to(rng: &mut ChaCha8Rng, u: &Vector3<f64>) -> Vector3<f64> {
    loop {
        let v = random_unit(rng);
        let w = v - u * u.dot(&v);
        if w.norm() > 0.2 {
            return w.normalize();
        }
    }
}

/// One hidden sphere of `kind` for a motion from `start` to `goal` (mm), as a request's
/// obstacle; `None` when this draw starts below the floor.
fn mover(
    rng: &mut ChaCha8Rng,
    kind: Kind,
    start: &Point3<f64>,
    goal: &Point3<f64>,
    column: &Column,
) -> Option<serde_json::Value> {
    let r: f64 = round(rng.random_range(25.0..70.0));
    let u = (goal - start).normalize();
    let on_line = start + (goal - start) * rng.random_range(0.25..0.75);
    let (from, times, points): (Point3<f64>, Vec<f64>, Vec<Point3<f64>>) = match kind {
        Kind::Crossing => {
            let d = square_to(rng, &u);
            let v: f64 = rng.random_range(100.0..800.0);
            // It reaches the line 0.3–1.5 s in, from at least 250 mm beyond its radius.
            let before = (v * rng.random_range(0.3..1.5)).max(r + 250.0);
            let after = r + 400.0;
            (
                on_line - d * before,
                vec![(before + after) / v],
                vec![on_line + d * after],
            )
        }
        Kind::StopInTheWay => {
            let d = square_to(rng, &u);
            let v: f64 = rng.random_range(150.0..500.0);
            let away = r + 300.0;
            let (t0, dwell) = (rng.random_range(0.0..1.0), rng.random_range(1.0..2.0));
            let there = t0 + away / v;
            (
                on_line + d * away,
                vec![t0, there, there + dwell, there + dwell + away / v],
                vec![on_line + d * away, on_line, on_line, on_line + d * away],
            )
        }
        Kind::AtTheGoal => {
            let d = loop {
                let d = random_unit(rng);
                if d.z > -0.3 {
                    break d;
                }
            };
            let at = goal + random_unit(rng) * rng.random_range(0.0..0.5 * r);
            let v: f64 = rng.random_range(150.0..400.0);
            let away = r + 350.0;
            let t0 = rng.random_range(2.5..5.0);
            let there = t0 + away / v;
            (
                at + d * away,
                vec![t0, there, there + 1.0, there + 1.0 + away / v],
                vec![at + d * away, at, at, at + d * away],
            )
        }
    };
    // Below the floor, or waiting on the arm's way (a goal kind's sphere drawn beyond the
    // start): draw again.
    let to_line = |q: &Point3<f64>| {
        let w = goal - start;
        let s = ((q - start).dot(&w) / w.norm_squared()).clamp(0.0, 1.0);
        (q - (start + w * s)).norm()
    };
    let mut path = std::iter::once(&from).chain(&points);
    let mut last = from;
    let into_column = path.any(|p| {
        let entered = column.entered(&last, p, r);
        last = *p;
        entered
    });
    if into_column
        || points.iter().chain(std::iter::once(&from)).any(|p| p.z < r)
        || to_line(&from) < r + 250.0
    {
        return None;
    }
    Some(serde_json::json!({
        "center_mm": mm(&from),
        "radius_mm": r,
        "motion": {
            "kind": "waypoints",
            "times_s": times.iter().map(|t| (t * 1e3).round() / 1e3).collect::<Vec<_>>(),
            "points_mm": points.iter().map(mm).collect::<Vec<_>>(),
        },
    }))
}

/// The figures of one kind (or of all).
#[derive(Debug, Clone, Serialize)]
pub struct KindRow {
    pub kind: &'static str,
    pub cases: usize,
    /// Left out: a sphere runs into the base (module docs). The other counts are of the rest.
    pub into_the_base: usize,
    pub not_started: usize,
    pub arrived: usize,
    /// Runs that touched a true obstacle (or the floor, or itself)...
    pub contacts: usize,
    /// ...of which the base check found no arm motion could have avoided at the time...
    pub unavoidable_contacts: usize,
    /// ...and of which a witness evasion from the commands half a second before keeps clear
    /// ([`simulate::witness_clearance`]): contacts the session could have avoided.
    pub avoidable_contacts: usize,
    /// Runs without contact that came within the safety margin.
    pub margin_breaches: usize,
    pub stopped: usize,
    pub timeouts: usize,
    /// Runs with a command past a joint's position limit, and the largest excess (rad).
    pub runs_past_limits: usize,
    pub max_limit_excess_rad: f64,
    /// The least true whole-arm clearance over every run (mm).
    pub least_clearance_mm: Option<f64>,
    /// Medians over the arrived runs: arrival time (s), the offline plan's duration (s) where
    /// it planned, and the ratio of the two per case.
    pub arrival_median_s: Option<f64>,
    pub offline_duration_median_s: Option<f64>,
    pub arrival_ratio_median: Option<f64>,
    pub offline_planned: usize,
    pub step_us_p50: f64,
    pub step_us_p99: f64,
    /// The runs that touched something: the case's index (`bench --online-suite` replays it
    /// at the same seed), the least clearance (mm), when (s) and the session's reason.
    pub contact_cases: Vec<ContactCase>,
}

/// One run that touched a true obstacle, the floor or the arm itself.
#[derive(Debug, Clone, Serialize)]
pub struct ContactCase {
    pub case: usize,
    pub least_clearance_mm: f64,
    pub at_s: f64,
    pub reason: Option<String>,
    /// The least true clearance the clearest witness evasion keeps (mm; positive: the
    /// contact was avoidable), where the base check did not find it unavoidable.
    pub witness_mm: Option<f64>,
}

/// What became of one case.
struct Outcome {
    case: usize,
    kind: Kind,
    margin_m: f64,
    offline_s: Option<f64>,
    run: Option<Box<simulate::SimReport>>,
    into_the_base: bool,
}

/// Runs every case (in parallel) and sums them up by kind, then over all.
pub fn run(cases: &[Case], options: &SimOptions) -> Vec<KindRow> {
    let outcomes: Vec<Outcome> = cases
        .par_iter()
        .enumerate()
        .map(|(i, c)| run_case(i, c, options))
        .collect();
    let mut rows: Vec<KindRow> = Kind::ALL
        .iter()
        .map(|k| {
            let of: Vec<&Outcome> = outcomes.iter().filter(|o| o.kind == *k).collect();
            row(k.name(), &of)
        })
        .collect();
    rows.push(row("all", &outcomes.iter().collect::<Vec<_>>()));
    rows
}

fn run_case(i: usize, case: &Case, options: &SimOptions) -> Outcome {
    let request = &case.scenario.request;
    let mut outcome = Outcome {
        case: i,
        kind: case.kind,
        margin_m: request.arm.safety_margin_m,
        offline_s: None,
        run: None,
        into_the_base: false,
    };
    let Some(robot) = request.robot.as_ref() else {
        return outcome;
    };
    let truth = &request.problem.scene;
    if simulate::runs_into_the_base(robot, truth, MAX_RUN_S).is_some() {
        outcome.into_the_base = true;
        return outcome;
    }
    let mut ctx = PlanContext::new(0, Some(Duration::from_secs(60)));
    outcome.offline_s = crate::motion::plan_arm(
        &request.problem,
        robot,
        &request.arm,
        PlannerKind::SdsFcDwa,
        &mut ctx,
    )
    .ok()
    .and_then(|m| m.arm.trajectory.t_s.last().copied());
    let o = SimOptions {
        hidden: true,
        max_duration_s: MAX_RUN_S,
        watch_after_arrival_s: WATCH_AFTER_ARRIVAL_S,
        ..*options
    };
    outcome.run = simulate::run(robot, &request.problem, &[], &request.arm, &o)
        .ok()
        .map(Box::new);
    outcome
}

fn row(kind: &'static str, outcomes: &[&Outcome]) -> KindRow {
    let mut row = KindRow {
        kind,
        cases: outcomes.len(),
        into_the_base: 0,
        not_started: 0,
        arrived: 0,
        contacts: 0,
        unavoidable_contacts: 0,
        avoidable_contacts: 0,
        margin_breaches: 0,
        stopped: 0,
        timeouts: 0,
        runs_past_limits: 0,
        max_limit_excess_rad: 0.0,
        least_clearance_mm: None,
        arrival_median_s: None,
        offline_duration_median_s: None,
        arrival_ratio_median: None,
        offline_planned: 0,
        step_us_p50: f64::NAN,
        step_us_p99: f64::NAN,
        contact_cases: Vec::new(),
    };
    let (mut arrivals, mut offline, mut ratios, mut steps) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for o in outcomes {
        if o.into_the_base {
            row.into_the_base += 1;
            continue;
        }
        row.offline_planned += usize::from(o.offline_s.is_some());
        let Some(r) = &o.run else {
            row.not_started += 1;
            continue;
        };
        steps.extend_from_slice(&r.step_us);
        let (excess, _) = r.limit_excess_rad();
        if excess > 0.0 {
            row.runs_past_limits += 1;
            row.max_limit_excess_rad = row.max_limit_excess_rad.max(excess);
        }
        let c = r.min_clearance_m * 1e3;
        row.least_clearance_mm = Some(row.least_clearance_mm.map_or(c, |m: f64| m.min(c)));
        match r.ending {
            Ending::Collision => {
                row.contacts += 1;
                row.unavoidable_contacts += usize::from(r.unavoidable());
                row.avoidable_contacts += usize::from(r.avoidable());
                row.contact_cases.push(ContactCase {
                    case: o.case,
                    least_clearance_mm: c,
                    at_s: r.min_clearance_at_s,
                    reason: r.reason.clone(),
                    witness_mm: r.witness_m.map(|w| w * 1e3),
                });
                continue;
            }
            Ending::Arrived => {
                row.arrived += 1;
                arrivals.push(r.duration_s);
                if let Some(off) = o.offline_s {
                    offline.push(off);
                    if off > 0.0 {
                        ratios.push(r.duration_s / off);
                    }
                }
            }
            Ending::Stopped => row.stopped += 1,
            Ending::Timeout => row.timeouts += 1,
        }
        if r.min_clearance_m < o.margin_m {
            row.margin_breaches += 1;
        }
    }
    let median = |v: &[f64]| (!v.is_empty()).then(|| percentile(v, 50.0));
    row.arrival_median_s = median(&arrivals);
    row.offline_duration_median_s = median(&offline);
    row.arrival_ratio_median = median(&ratios);
    row.step_us_p50 = percentile(&steps, 50.0);
    row.step_us_p99 = percentile(&steps, 99.0);
    row
}

/// The suite's report as Markdown.
pub fn markdown(
    rows: &[KindRow],
    suite: &OnlineSuite,
    robot: &str,
    options: &SimOptions,
) -> String {
    let opt =
        |v: Option<f64>, digits: usize| v.map_or("—".to_owned(), |v| format!("{v:.digits$}"));
    let mut s = format!(
        "## Online suite ({} cases for {robot}, seed {}; moving spheres hidden, noise {} mm, latency {} ms)\n\n\
         Every period's commanded motion checked against the true obstacles (certified between samples); runs \
         go on {WATCH_AFTER_ARRIVAL_S} s after arrival. Left out: a sphere runs into the base. Arrival ratio: \
         online arrival over the offline `sds-fcdwa` plan's duration (motion known), per case.\n\n\
         | kind | cases | left out | arrived | contacts (avoidable / unavoidable) | margin breaches | stopped / timed out | past a position limit (max rad) | least clearance mm | arrival median s | offline median s | arrival ratio median | step µs p50 / p99 |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        suite.count,
        suite.seed,
        options.noise_m * 1e3,
        options.latency_s * 1e3,
    );
    for r in rows {
        let served = r.cases - r.into_the_base;
        s += &format!(
            "| {} | {} | {} | {}/{served} | {} ({} / {}) | {} | {} / {} | {} ({:.3}) | {} | {} | {} | {} | {:.0} / {:.0} |\n",
            r.kind,
            r.cases,
            r.into_the_base,
            r.arrived,
            r.contacts,
            r.avoidable_contacts,
            r.unavoidable_contacts,
            r.margin_breaches,
            r.stopped,
            r.timeouts,
            r.runs_past_limits,
            r.max_limit_excess_rad,
            opt(r.least_clearance_mm, 1),
            opt(r.arrival_median_s, 2),
            opt(r.offline_duration_median_s, 2),
            opt(r.arrival_ratio_median, 2),
            r.step_us_p50,
            r.step_us_p99,
        );
    }
    if let Some(all) = rows.iter().find(|r| r.kind == "all")
        && !all.contact_cases.is_empty()
    {
        s += "\nRuns with a contact (case index, least clearance, when, the session's reason; the clearest witness evasion's least clearance from the commands 0.5 s before — positive: avoidable):\n\n";
        for c in &all.contact_cases {
            let witness = c
                .witness_mm
                .map_or_else(|| "no witness".to_owned(), |w| format!("witness {w:.1} mm"));
            s += &format!(
                "- case {}: {:.1} mm at {:.2} s — {} — {witness}\n",
                c.case,
                c.least_clearance_mm,
                c.at_s,
                c.reason.as_deref().unwrap_or("no reason")
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_suite_runs_every_case_to_an_ending_and_replays_exactly() {
        let robot = Arc::new(Robot::bundled().expect("loads"));
        let suite = OnlineSuite { count: 6, seed: 5 };
        let all = cases(&suite, &robot);
        let options = SimOptions::default();
        let first = run(&all, &options);
        let second = run(&all, &options);
        assert_eq!(first.len(), Kind::ALL.len() + 1);
        for (a, b) in first.iter().zip(&second) {
            // Every case ends one way (or is left out), and the kinds add up to all.
            let ended = a.arrived + a.contacts + a.stopped + a.timeouts + a.not_started;
            assert_eq!(ended + a.into_the_base, a.cases, "{a:?}");
            // Sessions are bounded by work, not by the clock: the same runs again.
            let strip = |r: &KindRow| {
                let mut v = serde_json::to_value(r).expect("serialises");
                for k in ["step_us_p50", "step_us_p99"] {
                    v[k] = serde_json::Value::Null;
                }
                v
            };
            assert_eq!(strip(a), strip(b));
        }
        let total = &first[Kind::ALL.len()];
        assert_eq!(total.cases, 6);
        assert_eq!(
            first[..Kind::ALL.len()]
                .iter()
                .map(|r| r.arrived)
                .sum::<usize>(),
            total.arrived
        );
        assert_eq!(total.runs_past_limits, 0, "{total:?}");
        let text = markdown(&first, &suite, &robot.name, &options);
        assert!(text.contains("| at the goal | 2 |"), "{text}");
    }

    #[test]
    fn each_kind_of_case_comes_at_the_arm_as_it_says() {
        let robot = Arc::new(Robot::bundled().expect("loads"));
        let suite = OnlineSuite { count: 12, seed: 3 };
        let all = cases(&suite, &robot);
        // The same suite again: the same cases.
        let again = cases(&suite, &robot);
        for (c, k) in all.iter().zip(&again) {
            assert_eq!(c.scenario.request.problem, k.scenario.request.problem);
        }
        for (i, c) in all.iter().enumerate() {
            assert_eq!(c.kind, Kind::ALL[i % 3]);
            let p = &c.scenario.request.problem;
            let (start, goal) = (p.start, p.goal);
            let movers: Vec<_> = p
                .scene
                .obstacles
                .iter()
                .filter(|o| !o.is_static())
                .collect();
            assert!((1..=2).contains(&movers.len()), "case {i}");
            assert!(p.scene.obstacles.len() - movers.len() <= 3);
            // The least distance of a mover's centre to the start–goal segment over its motion,
            // and to the goal.
            let to_line = |q: &Point3<f64>| {
                let u = goal - start;
                let s = ((q - start).dot(&u) / u.norm_squared()).clamp(0.0, 1.0);
                (q - (start + u * s)).norm()
            };
            // Every mover begins clear of the whole arm at its start by the margin and more.
            let request = &c.scenario.request;
            let at_start = crate::motion::prepare(p, &robot, &request.arm)
                .expect("a valid case")
                .ends
                .start_rad;
            let shapes = robot.collision.without_floor();
            let mut per_link = crate::robot::collision::ArmShapes::scratch(&robot);
            for o in &movers {
                let alone = crate::geometry::Scene {
                    obstacles: vec![(*o).clone()].into(),
                    ..p.scene.clone()
                };
                let gap = shapes
                    .clearances(&robot, &at_start, &alone, 0.0, &mut per_link)
                    .distance_m;
                assert!(
                    gap >= request.arm.safety_margin_m + START_CLEAR_M,
                    "case {i}: a mover begins {gap} m from the arm"
                );
            }
            for o in movers {
                let samples: Vec<(f64, Point3<f64>)> = (0..=4000)
                    .map(|k| {
                        let t = k as f64 * 0.005;
                        (t, o.center_at(t))
                    })
                    .collect();
                let r = o.radius_m;
                assert!((0.025..=0.07).contains(&r), "case {i}: radius {r}");
                let start_gap = to_line(&o.center_at(0.0));
                assert!(
                    start_gap > r + 0.2,
                    "case {i}: starts {start_gap} m from the line"
                );
                match c.kind {
                    Kind::Crossing => {
                        // Through the line once, at 100–800 mm/s.
                        let least = samples
                            .iter()
                            .map(|(_, q)| to_line(q))
                            .fold(f64::MAX, f64::min);
                        assert!(least < 2e-3, "case {i}: passes {least} m from the line");
                        let v = o.motion.max_speed_m_s();
                        assert!((0.1..=0.8 + 1e-9).contains(&v), "case {i}: {v} m/s");
                    }
                    Kind::StopInTheWay => {
                        // On the line for at least a second.
                        let on: usize = samples.iter().filter(|(_, q)| to_line(q) < 1e-3).count();
                        assert!(
                            on as f64 * 0.005 >= 0.99,
                            "case {i}: {on} samples on the line"
                        );
                    }
                    Kind::AtTheGoal => {
                        // Holds the goal TCP inside it for a second, from 2.5 s on.
                        let inside: Vec<f64> = samples
                            .iter()
                            .filter(|(_, q)| (q - goal).norm() <= 0.5 * r + 1e-3)
                            .map(|(t, _)| *t)
                            .collect();
                        assert!(inside.len() as f64 * 0.005 >= 0.99, "case {i}");
                        assert!(inside[0] >= 2.5, "case {i}: at the goal {} s in", inside[0]);
                        // An arm that stayed at its goal would be hit.
                        let ends = crate::motion::prepare(p, &robot, &c.scenario.request.arm)
                            .expect("valid")
                            .ends;
                        let at = robot.collision.min_clearance(
                            &robot,
                            &ends.goal_rad,
                            &p.scene,
                            inside[0],
                        );
                        assert!(at < 0.0, "case {i}: {at} m from the arm at rest");
                    }
                }
            }
        }
    }
}
