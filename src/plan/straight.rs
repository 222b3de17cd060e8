//! The reference a scene is judged against: the straight start–goal motion at the agent's
//! limits, from rest to rest (a trapezoidal speed profile: accelerate at `accel_m_s2` up to
//! `v_max_m_s`, cruise, brake; a triangle when the segment is too short to reach `v_max_m_s`),
//! sampled every `dt_s` like the local planners.
//!
//! It is not a planner users select: it is what a controller without a planner would do, and a
//! scene that claims "the straight motion collides" (design §7 asks that the moving sphere really
//! crosses it) is tested against it.

use nalgebra::Point3;

use super::{AgentParams, Plan};

/// Distance travelled by time `t_s` along a rest-to-rest trapezoidal profile of total
/// length `length_m`.
fn trapezoid_distance_m(length_m: f64, v_max_m_s: f64, accel_m_s2: f64, t_s: f64) -> f64 {
    // Time to reach v_max and the distance covered meanwhile.
    let t_ramp = v_max_m_s / accel_m_s2;
    let d_ramp = 0.5 * accel_m_s2 * t_ramp * t_ramp;
    let (t_ramp, v_peak, t_cruise) = if 2.0 * d_ramp >= length_m {
        let t = (length_m / accel_m_s2).sqrt();
        (t, accel_m_s2 * t, 0.0)
    } else {
        (t_ramp, v_max_m_s, (length_m - 2.0 * d_ramp) / v_max_m_s)
    };
    let d_ramp = 0.5 * v_peak * t_ramp;
    if t_s <= t_ramp {
        0.5 * accel_m_s2 * t_s * t_s
    } else if t_s <= t_ramp + t_cruise {
        d_ramp + v_peak * (t_s - t_ramp)
    } else {
        let left = (2.0 * t_ramp + t_cruise - t_s).max(0.0);
        length_m - 0.5 * accel_m_s2 * left * left
    }
}

/// Total duration of the rest-to-rest trapezoidal profile.
fn trapezoid_duration_s(length_m: f64, v_max_m_s: f64, accel_m_s2: f64) -> f64 {
    let t_ramp = v_max_m_s / accel_m_s2;
    if v_max_m_s * t_ramp >= length_m {
        2.0 * (length_m / accel_m_s2).sqrt()
    } else {
        2.0 * t_ramp + (length_m - v_max_m_s * t_ramp) / v_max_m_s
    }
}

/// The straight motion from `start` to `goal` at `agent`'s speed and acceleration limits,
/// timed, sampled every `agent.dt_s` (the last sample is the goal, at rest).
///
/// The agent parameters are validated where problems are built (positive speed, acceleration
/// and step), so the sample count is finite; it is capped at 10⁶ regardless.
pub fn straight_motion(start: Point3<f64>, goal: Point3<f64>, agent: &AgentParams) -> Plan {
    let length = (goal - start).norm();
    let duration = trapezoid_duration_s(length, agent.v_max_m_s, agent.accel_m_s2);
    let steps = (duration / agent.dt_s).ceil().clamp(1.0, 1e6) as usize;
    let mut path = Vec::with_capacity(steps + 1);
    let mut times = Vec::with_capacity(steps + 1);
    for i in 0..=steps {
        let t = (i as f64 * agent.dt_s).min(duration);
        let d = trapezoid_distance_m(length, agent.v_max_m_s, agent.accel_m_s2, t);
        let s = if length > 0.0 { d / length } else { 1.0 };
        path.push(start + (goal - start) * s.clamp(0.0, 1.0));
        times.push(t);
    }
    Plan {
        path,
        times_s: Some(times),
        converged: true,
        ..Plan::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_profile_accelerates_cruises_and_brakes_within_the_limits() {
        let agent = AgentParams::default();
        let p = straight_motion(Point3::origin(), Point3::new(10.0, 0.0, 0.0), &agent);
        let t = p.times_s.as_ref().expect("timed");
        assert_eq!(p.path.first(), Some(&Point3::origin()));
        assert!((p.path.last().expect("points").x - 10.0).abs() < 1e-12);
        // 2.5 s ramps of 2.5 m each, then 5 m at 2 m/s: 7.5 s in all.
        assert!((t.last().expect("times") - 7.5).abs() < 1e-12);
        let v: Vec<f64> = p
            .path
            .windows(2)
            .zip(t.windows(2))
            .map(|(w, tw)| (w[1].x - w[0].x) / (tw[1] - tw[0]))
            .collect();
        assert!(v.iter().all(|&v| v <= agent.v_max_m_s + 1e-9));
        assert!(
            v.windows(2)
                .all(|w| (w[1] - w[0]).abs() <= agent.accel_m_s2 * agent.dt_s + 1e-9)
        );
        assert!((v[30] - 2.0).abs() < 1e-9, "cruising mid-way");
    }

    #[test]
    fn a_short_segment_is_a_triangle() {
        let agent = AgentParams::default();
        let p = straight_motion(Point3::origin(), Point3::new(0.0, 0.0, 1.0), &agent);
        let t = p.times_s.as_ref().expect("timed");
        // 0.5 m at 0.8 m/s² takes sqrt(1.25) s each way, peaking below v_max.
        assert!((t.last().expect("times") - 2.0 * 1.25f64.sqrt()).abs() < 1e-12);
        let mid = trapezoid_distance_m(1.0, 2.0, 0.8, 1.25f64.sqrt());
        assert!((mid - 0.5).abs() < 1e-12);
    }
}
