//! What the side file adds to the URDF: the tool's radius, the safety margins, the reference
//! poses, the default accelerations, and the SRDF whose `disable_collisions` is the allowed
//! self-collision matrix.

use std::path::Path;

use super::{
    DEFAULT_ACCELERATION_PER_S, Errors, JointInfo, Joints, LoadOptions, Robot, RobotError,
    self_collision,
};

/// The warning for joints without an acceleration limit in the side file, if any.
pub(super) fn defaulted_accelerations(joints: &[JointInfo]) -> Option<String> {
    let defaulted: Vec<String> = joints
        .iter()
        .filter(|j| j.acceleration_rad_s2.is_none())
        .map(|j| {
            format!(
                "{} {:.3}",
                j.name,
                j.velocity_rad_s * DEFAULT_ACCELERATION_PER_S
            )
        })
        .collect();
    (!defaulted.is_empty()).then(|| {
        format!(
            "no acceleration limit in the side file ([acceleration_limits]) for {}: using the default, {DEFAULT_ACCELERATION_PER_S} × the velocity limit per second (rad/s²: {})",
            if defaulted.len() == joints.len() {
                "any joint".to_owned()
            } else {
                format!("{} joints", defaulted.len())
            },
            defaulted.join(", ")
        )
    })
}

/// `[tool] radius` (m, default 0): at most a quarter of the arm's reach `reach_m`, which
/// catches millimetres given for metres.
pub(super) fn tool_radius(
    err: &Errors<'_>,
    radius: Option<f64>,
    reach_m: f64,
) -> Result<f64, RobotError> {
    let r = radius.unwrap_or(0.0);
    if !(r.is_finite() && r >= 0.0) {
        return Err(err.side("tool.radius", format!("must be 0 or more, got {r}")));
    }
    if r > 0.25 * reach_m {
        return Err(err.side(
            "tool.radius",
            format!(
                "{r} m is more than a quarter of the arm's reach ({reach_m:.3} m): lengths are in metres"
            ),
        ));
    }
    Ok(r)
}

/// A `[collision]` margin (m, default 0): 0 up to a quarter of the reach.
pub(super) fn margin(
    err: &Errors<'_>,
    field: &str,
    v: Option<f64>,
    reach_m: f64,
) -> Result<f64, RobotError> {
    let v = v.unwrap_or(0.0);
    if v.is_finite() && v >= 0.0 && v <= 0.25 * reach_m {
        Ok(v)
    } else {
        Err(err.side(
            field,
            format!("must be 0 m or more and at most a quarter of the reach, got {v}"),
        ))
    }
}

/// `home_rad` (default zeros) and the preferred configuration (`home_rad`, else the middle
/// of every joint's range): one position per joint, within its limits.
pub(super) fn home(
    err: &Errors<'_>,
    home_rad: Option<&[f64]>,
    joints: &[JointInfo],
) -> Result<(Joints, Joints), RobotError> {
    let home = match home_rad {
        None => Joints::zeros(joints.len()),
        Some(v) => {
            let Some(home) = Joints::from_slice(v).filter(|h| h.len() == joints.len()) else {
                return Err(err.side(
                    "home_rad",
                    format!("needs {} joint positions, got {}", joints.len(), v.len()),
                ));
            };
            if let Some((j, q)) = home
                .iter()
                .enumerate()
                .find(|(j, q)| !(q.is_finite() && joints[*j].contains(**q)))
            {
                return Err(err.side(
                    &format!("home_rad[{j}]"),
                    format!(
                        "{q} rad is outside joint `{}`'s limits {} .. {}",
                        joints[j].name, joints[j].lower_rad, joints[j].upper_rad
                    ),
                ));
            }
            home
        }
    };
    let preferred = match home_rad {
        Some(_) => home,
        None => Joints::from_fn(joints.len(), |j| {
            let (lo, hi) = (joints[j].lower_rad, joints[j].upper_rad);
            if lo.is_finite() && hi.is_finite() {
                0.5 * (lo + hi)
            } else {
                0.0
            }
        }),
    };
    Ok((home, preferred))
}

/// The SRDF to read, as `(name, text)`: `--srdf` over the side file's `srdf` (relative to
/// `dir`); an embedded robot's text when it has one and no `--srdf` is given.
pub(super) fn srdf_text(
    options: &LoadOptions,
    side_srdf: Option<&str>,
    dir: Option<&Path>,
    embedded: Option<&str>,
) -> Result<Option<(String, String)>, RobotError> {
    let srdf = match (&options.srdf, side_srdf) {
        (Some(p), _) => Some(p.clone()),
        (None, Some(rel)) => Some(dir.unwrap_or(Path::new(".")).join(rel)),
        (None, None) => None,
    };
    Ok(match (&srdf, embedded) {
        (Some(p), Some(text)) if options.srdf.is_none() => {
            Some((p.display().to_string(), text.to_owned()))
        }
        (None, _) => None,
        (Some(p), _) => Some((
            p.display().to_string(),
            std::fs::read_to_string(p).map_err(|source| RobotError::Read {
                file: p.display().to_string(),
                source,
            })?,
        )),
    })
}

/// The allowed self-collision matrix: the SRDF's `disable_collisions` (names that are no link
/// of the robot become warnings), else sampled.
pub(super) fn self_collision_matrix(
    robot: &mut Robot,
    srdf: Option<(String, String)>,
) -> Result<self_collision::Matrix, RobotError> {
    let Some((name, text)) = srdf else {
        return Ok(self_collision::Matrix::sampled(robot));
    };
    let (mut m, unknown) =
        self_collision::Matrix::from_srdf(robot, &text).map_err(|reason| RobotError::Invalid {
            file: name.clone(),
            field: "disable_collisions".into(),
            reason,
        })?;
    m.source = self_collision::Source::Srdf(name.clone());
    for l in unknown {
        robot.warnings.push(format!(
            "{name}: disable_collisions names `{l}`, not a link of the robot"
        ));
    }
    Ok(m)
}
