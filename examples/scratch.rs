use armplan::plan::{PlanContext, PlannerKind};
use armplan::robot::arm;
use armplan::scenario::Scenario;
use std::time::Instant;
fn main() {
    {
        let s = Scenario::bundled("arm-paper").unwrap().unwrap();
        let run = armplan::scenario::runner::run(&s, PlannerKind::SdsFcDwa, PlanContext::default());
        println!(
            "runner: {:?}",
            run.outcome()
                .map(|d| d.plan.path.len())
                .map_err(|e| e.to_string())
        );
    }
    let s = Scenario::bundled("arm-paper").unwrap().unwrap();
    let r = s.robot.clone().unwrap();
    let (d, _) = arm::with_distal_links(&r, &s.problem, &s.arm).unwrap();
    println!("derived obstacles {}", d.scene.obstacles.len());
    for (name, p) in [("tip", &s.problem), ("derived", &d)] {
        let t = Instant::now();
        let mut plan = None;
        for _ in 0..10 {
            plan = Some(
                PlannerKind::SdsFcDwa
                    .planner()
                    .plan(p, &mut PlanContext::default()),
            );
        }
        let plan = plan.unwrap();
        println!(
            "{name}: {:?} per plan, steps {:?}",
            t.elapsed() / 10,
            plan.as_ref().map(|p| p.trace.len())
        );
        if let Ok(plan) = plan {
            let t = Instant::now();
            for _ in 0..10 {
                let _ = arm::arm_plan(&r, &s.problem.scene, &plan, &s.arm);
            }
            println!(
                "  arm_plan {:?}: {:?}",
                t.elapsed() / 10,
                arm::arm_plan(&r, &s.problem.scene, &plan, &s.arm)
                    .map(|a| a.trajectory.t_s.len())
                    .map_err(|e| e.to_string())
            );
        }
    }
}
#[allow(dead_code)]
fn unused() {}
