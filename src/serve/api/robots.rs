//! `GET /v1/robots/{id}`'s body: the chain, the joints and limits, the collision shapes
//! per link, the self-collision matrix.

use super::*;

/// `GET /v1/robots`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RobotSummary {
    pub id: String,
    pub name: String,
    pub joints: usize,
}

/// `GET /v1/robots/{id}`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RobotBody {
    pub id: String,
    pub name: String,
    pub joints: Vec<JointBody>,
    pub tcp_link: String,
    pub tool_radius_mm: f64,
    pub safety_margin_mm: f64,
    pub self_margin_mm: f64,
    /// The reference configuration: IK seed of `tcp_mm` starts, default tool orientation.
    #[schema(value_type = Vec<f64>)]
    pub home_rad: Joints,
    pub links: Vec<LinkBody>,
    pub self_collision: SelfCollisionBody,
    /// What loading could not check or had to assume (also in every plan for this robot).
    pub warnings: Vec<String>,
    /// Chain joints the side file holds at a position (`[locked_joints]`): fixed for planning,
    /// not in `joints` nor in any joint vector.
    pub locked_joints: Vec<LockedJoint>,
    /// The kinematic chain: frame `k + 1` = frame `k` · origin · rotation about `axis` by joint
    /// `joint` (none for a fixed joint); frame 0 is the base.
    pub chain: Vec<ChainSegment>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct LockedJoint {
    pub name: String,
    pub position_rad: f64,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ChainSegment {
    pub origin_mm: [f64; 3],
    pub origin_quaternion_xyzw: [f64; 4],
    pub axis: Option<[f64; 3]>,
    pub joint: Option<usize>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct JointBody {
    pub name: String,
    /// `null` for an unbounded (continuous) joint.
    pub lower_rad: Option<f64>,
    /// `null` for an unbounded (continuous) joint.
    pub upper_rad: Option<f64>,
    pub velocity_rad_s: f64,
    /// The acceleration limit used (rad/s²).
    pub acceleration_rad_s2: f64,
    /// Where it comes from: `side_file`, or `default` (the velocity limit per second).
    pub acceleration_source: String,
}

/// Which link pairs are checked for self-collision, and why the others are not.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct SelfCollisionBody {
    /// `srdf:PATH`, `sampled` or `sampled (cached)`.
    pub source: String,
    pub checked: Vec<[String; 2]>,
    pub allowed: Vec<AllowedPair>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct AllowedPair {
    pub links: [String; 2],
    /// `same_body`, `adjacent`, `always`, `default`, `never` or `srdf`.
    pub reason: String,
}

/// A link and its collision shapes in the link's frame.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct LinkBody {
    pub name: String,
    /// For a fixed side link: the chain link it hangs from (its shapes are in that frame).
    pub attached_to: Option<String>,
    /// Index of the link's frame in the chain (0: the base).
    pub frame: usize,
    pub shapes: Vec<ShapeBody>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum ShapeBody {
    Capsule {
        a_mm: [f64; 3],
        b_mm: [f64; 3],
        radius_mm: f64,
    },
    /// Flat caps centred on `a_mm` and `b_mm`.
    Cylinder {
        a_mm: [f64; 3],
        b_mm: [f64; 3],
        radius_mm: f64,
    },
    Sphere {
        center_mm: [f64; 3],
        radius_mm: f64,
    },
    /// A convex piece of a mesh or box (the mesh's hull, or a piece of its decomposition): the
    /// geometry the checks use, to draw as triangles.
    Convex {
        vertices_mm: Vec<[f64; 3]>,
        triangles: Vec<[u32; 3]>,
        /// The collision element's mesh URI (`box` for a box).
        source: String,
    },
}

impl RobotBody {
    pub fn new(id: &str, robot: &Robot) -> RobotBody {
        let mm = |p: &Point3<f64>| [p.x * 1e3, p.y * 1e3, p.z * 1e3];
        RobotBody {
            id: id.to_owned(),
            name: robot.name.clone(),
            joints: robot
                .joints
                .iter()
                .enumerate()
                .map(|(i, j)| {
                    let (a, default) = robot.acceleration_limit(i);
                    JointBody {
                        name: j.name.clone(),
                        lower_rad: j.lower_rad.is_finite().then_some(j.lower_rad),
                        upper_rad: j.upper_rad.is_finite().then_some(j.upper_rad),
                        velocity_rad_s: j.velocity_rad_s,
                        acceleration_rad_s2: a,
                        acceleration_source: if default { "default" } else { "side_file" }.into(),
                    }
                })
                .collect(),
            tcp_link: robot.links[robot.tcp_link].name.clone(),
            tool_radius_mm: robot.tool_radius_m * 1e3,
            safety_margin_mm: robot.safety_margin_m * 1e3,
            self_margin_mm: robot.self_margin_m * 1e3,
            home_rad: robot.home_rad,
            self_collision: {
                let name = |l: usize| robot.links[l].name.clone();
                let m = &robot.self_collision;
                SelfCollisionBody {
                    source: match &m.source {
                        crate::robot::self_collision::Source::Srdf(p) => format!("srdf:{p}"),
                        crate::robot::self_collision::Source::Sampled { cached: true, .. } => {
                            "sampled (cached)".into()
                        }
                        _ => "sampled".into(),
                    },
                    checked: m.checked.iter().map(|&(a, b)| [name(a), name(b)]).collect(),
                    allowed: m
                        .allowed
                        .iter()
                        .map(|&(a, b, why)| AllowedPair {
                            links: [name(a), name(b)],
                            reason: serde_json::to_value(why)
                                .ok()
                                .and_then(|v| v.as_str().map(str::to_owned))
                                .unwrap_or_default(),
                        })
                        .collect(),
                }
            },
            warnings: robot.warnings.clone(),
            locked_joints: robot
                .locked_joints
                .iter()
                .map(|(name, at)| LockedJoint {
                    name: name.clone(),
                    position_rad: *at,
                })
                .collect(),
            links: robot
                .links
                .iter()
                .map(|l| LinkBody {
                    name: l.name.clone(),
                    attached_to: l.attached_to.clone(),
                    frame: l.frame,
                    shapes: l
                        .shapes
                        .iter()
                        .map(|s| match s {
                            crate::robot::Shape::Capsule { a, b, radius_m } => ShapeBody::Capsule {
                                a_mm: mm(a),
                                b_mm: mm(b),
                                radius_mm: radius_m * 1e3,
                            },
                            crate::robot::Shape::Cylinder { a, b, radius_m } => {
                                ShapeBody::Cylinder {
                                    a_mm: mm(a),
                                    b_mm: mm(b),
                                    radius_mm: radius_m * 1e3,
                                }
                            }
                            crate::robot::Shape::Sphere { center, radius_m } => ShapeBody::Sphere {
                                center_mm: mm(center),
                                radius_mm: radius_m * 1e3,
                            },
                            crate::robot::Shape::Convex { piece, source } => ShapeBody::Convex {
                                vertices_mm: piece.points.iter().map(mm).collect(),
                                triangles: piece.triangles.clone(),
                                source: source.to_string(),
                            },
                        })
                        .collect(),
                })
                .collect(),
            chain: robot
                .chain()
                .into_iter()
                .map(|(origin, axis)| {
                    let t = origin.translation.vector * 1e3;
                    let q = origin.rotation.coords;
                    ChainSegment {
                        origin_mm: [t.x, t.y, t.z],
                        origin_quaternion_xyzw: [q.x, q.y, q.z, q.w],
                        axis: axis.map(|(a, _)| [a.x, a.y, a.z]),
                        joint: axis.map(|(_, j)| j),
                    }
                })
                .collect(),
        }
    }
}
