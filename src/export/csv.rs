//! The joint-trajectory CSV of `armplan run --csv` (issue 5's format): one row per trajectory
//! point; header `t_s`, then `<joint>_rad` for each joint in chain order, then `<joint>_rad_s`,
//! then the TCP `x_mm,y_mm,z_mm`, then `clearance_mm` (whole arm: the minimum over links and
//! obstacles at that point's time), then `<joint>_rad_s2` (appended last so that the older
//! columns keep their places). Between rows the motion is the clamped cubic joint spline of
//! `docs/api.md`'s "The trajectory a controller replays": each interval is the cubic Hermite of its
//! end rows' positions and velocities, whose accelerations are the rows' `_rad_s2`.

use std::io::{self, Write};

use crate::robot::timing::JointTrajectory;

/// Writes `trajectory` as CSV. Numbers are written with enough digits to round-trip.
pub fn write(trajectory: &JointTrajectory, out: &mut impl Write) -> io::Result<()> {
    let names = &trajectory.joint_names;
    let mut header = vec!["t_s".to_owned()];
    header.extend(names.iter().map(|n| format!("{n}_rad")));
    header.extend(names.iter().map(|n| format!("{n}_rad_s")));
    header.extend(["x_mm", "y_mm", "z_mm", "clearance_mm"].map(str::to_owned));
    header.extend(names.iter().map(|n| format!("{n}_rad_s2")));
    writeln!(out, "{}", header.join(","))?;
    for (k, t) in trajectory.t_s.iter().enumerate() {
        let mut row = vec![t.to_string()];
        row.extend(trajectory.positions_rad[k].iter().map(f64::to_string));
        row.extend(trajectory.velocities_rad_s[k].iter().map(f64::to_string));
        let p = trajectory.tcp_m[k];
        row.extend([p.x, p.y, p.z].map(|v| (v * 1e3).to_string()));
        row.push(match trajectory.clearance_m.get(k) {
            Some(c) if c.is_finite() && *c < crate::robot::collision::PREDICTION_M => {
                (c * 1e3).to_string()
            }
            _ => String::new(),
        });
        row.extend(
            trajectory.accelerations_rad_s2[k]
                .iter()
                .map(f64::to_string),
        );
        writeln!(out, "{}", row.join(","))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Joints;
    use nalgebra::Point3;

    #[test]
    fn the_csv_has_the_documented_header_and_parses_back() {
        let q = vec![
            Joints::zeros(6),
            Joints::from([0.1, 0.0, 0.0, 0.0, 0.0, -0.1]),
            Joints::from([0.2, 0.0, 0.0, 0.0, 0.0, -0.2]),
        ];
        let t = vec![0.0, 0.5, 1.0];
        let names: Vec<String> = (1..=6).map(|j| format!("J{j}")).collect();
        let traj = JointTrajectory::from_samples(
            names,
            &q,
            &t,
            vec![Point3::new(0.1, 0.2, 0.3); 3],
            vec![0.05, 0.04, f64::INFINITY],
        );
        let mut buf = Vec::new();
        write(&traj, &mut buf).expect("writes");
        let text = String::from_utf8(buf).expect("utf-8");
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some(
                "t_s,J1_rad,J2_rad,J3_rad,J4_rad,J5_rad,J6_rad,J1_rad_s,J2_rad_s,J3_rad_s,J4_rad_s,J5_rad_s,J6_rad_s,x_mm,y_mm,z_mm,clearance_mm,J1_rad_s2,J2_rad_s2,J3_rad_s2,J4_rad_s2,J5_rad_s2,J6_rad_s2"
            )
        );
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), 3);
        assert!(rows.iter().all(|r| r.len() == 23));
        let num = |s: &str| s.parse::<f64>().expect("number");
        assert_eq!(num(rows[1][1]), 0.1);
        assert!((num(rows[1][7]) - 0.2).abs() < 1e-12, "J1 velocity mid-way");
        assert_eq!(num(rows[0][7]), 0.0, "starts at rest");
        assert_eq!(num(rows[2][7]), 0.0, "ends at rest");
        assert!((num(rows[0][13]) - 100.0).abs() < 1e-9);
        assert!((num(rows[0][16]) - 50.0).abs() < 1e-9);
        assert_eq!(rows[2][16], "", "no obstacle in reach");
    }
}
