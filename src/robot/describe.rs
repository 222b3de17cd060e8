//! The robot as `armplan robot` (and the service's log) describes it.

use super::{Robot, Shape};

/// A human-readable description of a loaded robot (`armplan robot`): joints and limits with
/// their sources, links with their collision geometry, the self-collision matrix, warnings.
pub fn describe(robot: &Robot, load_time: std::time::Duration) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "robot {} · loaded in {:.1} ms · TCP link `{}` · tool radius {} mm · safety margin {} mm · self margin {} mm",
        robot.name,
        load_time.as_secs_f64() * 1e3,
        robot.links[robot.tcp_link].name,
        robot.tool_radius_m * 1e3,
        robot.safety_margin_m * 1e3,
        robot.self_margin_m * 1e3,
    );
    let home_tcp = robot.tcp_pose(&robot.home()).translation.vector * 1e3;
    let _ = writeln!(
        out,
        "joints (home_rad {:?}; TCP there at [{:.1}, {:.1}, {:.1}] mm):",
        robot.home_rad, home_tcp.x, home_tcp.y, home_tcp.z
    );
    for (j, joint) in robot.joints.iter().enumerate() {
        let (a, default) = robot.acceleration_limit(j);
        let _ = writeln!(
            out,
            "  {:<24} {:>9.4} .. {:<9.4} rad  v {:.4} rad/s  a {:.4} rad/s² ({})",
            joint.name,
            joint.lower_rad,
            joint.upper_rad,
            joint.velocity_rad_s,
            a,
            if default { "default" } else { "side file" }
        );
    }
    for (name, at) in &robot.locked_joints {
        let _ = writeln!(out, "  {name:<24} locked at {at:.4} rad (side file)");
    }
    let _ = writeln!(out, "links:");
    for link in &robot.links {
        let mut capsules = 0;
        let mut cylinders = 0;
        let mut spheres = 0;
        let mut pieces = 0;
        let mut vertices = 0;
        for s in &link.shapes {
            match s {
                Shape::Capsule { .. } => capsules += 1,
                Shape::Cylinder { .. } => cylinders += 1,
                Shape::Sphere { .. } => spheres += 1,
                Shape::Convex { piece, .. } => {
                    pieces += 1;
                    vertices += piece.points.len();
                }
            }
        }
        let _ = writeln!(
            out,
            "  {:<24} frame {:>2}{} · {cylinders} cylinders, {capsules} capsules, {spheres} spheres, {pieces} convex pieces ({vertices} vertices)",
            link.name,
            link.frame,
            link.attached_to
                .as_ref()
                .map(|p| format!(" (fixed to `{p}`)"))
                .unwrap_or_default(),
        );
    }
    let m = &robot.self_collision;
    let _ = writeln!(
        out,
        "self-collision: {} pairs checked, {} allowed ({:?})",
        m.checked.len(),
        m.allowed.len(),
        m.source
    );
    for &(a, b) in &m.checked {
        let _ = writeln!(
            out,
            "  checked  {} – {}",
            robot.links[a].name, robot.links[b].name
        );
    }
    for &(a, b, why) in &m.allowed {
        let _ = writeln!(
            out,
            "  allowed  {} – {} ({why:?})",
            robot.links[a].name, robot.links[b].name
        );
    }
    for w in &robot.warnings {
        let _ = writeln!(out, "warning: {w}");
    }
    out
}
