//! Integration tests, one binary grouped by topic.

mod bench;
mod cli;
mod dwa;
mod hostile;
mod moveit;
mod real_robots;
mod robot;
mod scenarios;
mod sds;
mod serve;
mod sessions;
mod viewer;

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, ChildStderr, Command, Stdio};

use armplan::geometry::Scene;
use nalgebra::Point3;

/// Starts a real server with `config` on an ephemeral port.
pub async fn real_server(config: armplan::serve::ServeConfig) -> std::net::SocketAddr {
    let state =
        std::sync::Arc::new(armplan::serve::AppState::new(config, Vec::new()).expect("state"));
    let (tx, rx) = tokio::sync::oneshot::channel();
    tokio::spawn(armplan::serve::serve(
        "127.0.0.1:0".parse().expect("addr"),
        state,
        move |addr| {
            let _ = tx.send(addr);
        },
    ));
    rx.await.expect("the server binds")
}

/// The whole body of an in-process (`oneshot`) response.
pub async fn body_bytes(response: axum::response::Response) -> axum::body::Bytes {
    use http_body_util::BodyExt;
    response
        .into_body()
        .collect()
        .await
        .expect("body")
        .to_bytes()
}

/// One request on a fresh connection (read for at most 10 s); the status line and the body.
pub async fn http_once(addr: std::net::SocketAddr, request: &str) -> (String, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut stream = tokio::net::TcpStream::connect(addr).await.expect("connect");
    stream.write_all(request.as_bytes()).await.expect("write");
    let mut out = Vec::new();
    let read = stream.read_to_end(&mut out);
    let _ = tokio::time::timeout(std::time::Duration::from_secs(10), read).await;
    let text = String::from_utf8_lossy(&out).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    (
        head.lines().next().unwrap_or("").to_owned(),
        body.to_owned(),
    )
}

/// Path of a file under `tests/fixtures/`.
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// Smallest surface distance between a timed polyline and the (agent-inflated) obstacles,
/// sampled densely in time — independent of the library's exact swept check.
pub fn sampled_min_clearance(
    scene: &Scene,
    path: &[Point3<f64>],
    times: &[f64],
    extra: f64,
) -> f64 {
    let mut min = f64::INFINITY;
    for i in 1..path.len() {
        for k in 0..=20 {
            let s = k as f64 / 20.0;
            let p = path[i - 1] + (path[i] - path[i - 1]) * s;
            let t = times[i - 1] + (times[i] - times[i - 1]) * s;
            for o in &scene.obstacles {
                min = min.min(independent_core_distance(o, &p, &p, t) - o.radius_m - extra);
            }
        }
    }
    min
}

/// Distance from the segment `a`–`b` (a point when they are equal) to obstacle `ob`'s core at
/// time `t_s`, independently of armplan's geometry: a sphere's by hand, a capsule's, box's or
/// cylinder's by parry's own shapes and `query::distance` (0 where they touch or overlap).
pub fn independent_core_distance(
    ob: &armplan::geometry::Obstacle,
    a: &Point3<f64>,
    b: &Point3<f64>,
    t_s: f64,
) -> f64 {
    use armplan::geometry::{Core, SolidKind};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    use parry3d_f64::query::distance;
    use parry3d_f64::shape::{Cuboid, Cylinder, Segment};
    let c = ob.center_at(t_s);
    let segment = Segment::new(*a, *b);
    let at = Isometry3::identity();
    match &ob.core {
        Core::Point => {
            let ab = b - a;
            let s = if ab.norm_squared() > 0.0 {
                ((c - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (a + ab * s - c).norm()
        }
        Core::Segment(axis) => {
            let core = Segment::new(c, c + axis);
            distance(&at, &segment, &at, &core).expect("supported")
        }
        Core::Solid(solid) => {
            // The bundled cells' solids are as written: not swept.
            assert_eq!(solid.sweep_m, Vector3::zeros());
            let pose = Isometry3::from_parts(Translation3::from(c.coords), solid.rotation);
            match &solid.kind {
                SolidKind::Hulls(hulls) => mesh_distance(hulls, &pose, &at, &segment),
                SolidKind::Cuboid { half_m } => {
                    distance(&at, &segment, &pose, &Cuboid::new(*half_m)).expect("supported")
                }
                SolidKind::Cylinder {
                    half_length_m,
                    radius_m,
                } => {
                    // parry's cylinder runs along its own y: turned onto armplan's z.
                    let y_to_z = UnitQuaternion::from_axis_angle(
                        &Vector3::x_axis(),
                        std::f64::consts::FRAC_PI_2,
                    );
                    let shape = Cylinder::new(*half_length_m, *radius_m);
                    distance(&at, &segment, &(pose * y_to_z), &shape).expect("supported")
                }
            }
        }
    }
}

/// Distance from `shape` posed by `shape_pose` to a mesh obstacle's pieces posed by `pose`:
/// parry's own convex hull of each piece's vertices, the least of parry's distances.
fn mesh_distance(
    hulls: &armplan::geometry::solid::Hulls,
    pose: &nalgebra::Isometry3<f64>,
    shape_pose: &nalgebra::Isometry3<f64>,
    shape: &dyn parry3d_f64::shape::Shape,
) -> f64 {
    hulls
        .pieces
        .iter()
        .map(|piece| {
            let hull = parry3d_f64::shape::ConvexPolyhedron::from_convex_hull(&piece.points)
                .expect("a piece with volume");
            parry3d_f64::query::distance(shape_pose, shape, pose, &hull).expect("supported")
        })
        .fold(f64::INFINITY, f64::min)
}

/// A link shape's distance to an obstacle (m).
type ObstacleDistance = Box<dyn Fn(&armplan::geometry::Obstacle) -> f64>;

/// Distance from the URDF cylinder posed by `pose` (its axis the local z, `half` either side of
/// the origin, radius `r`) to obstacle `ob` at `t_s`: a sphere's by hand (signed: inside is
/// negative), in the cylinder's frame; anything else by parry's `distance` (0 when touching).
fn cylinder_obstacle_distance(
    pose: &nalgebra::Isometry3<f64>,
    half: f64,
    r: f64,
    ob: &armplan::geometry::Obstacle,
    t_s: f64,
) -> f64 {
    use armplan::geometry::{Core, SolidKind};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    use parry3d_f64::query::distance;
    use parry3d_f64::shape::{Capsule, Cuboid, Cylinder};
    let c = ob.center_at(t_s);
    // parry's cylinder runs along its own y: turned onto the URDF's z.
    let y_to_z = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
    let link = Cylinder::new(half, r);
    let link_pose = pose * y_to_z;
    match &ob.core {
        Core::Point => {
            let local = pose.inverse() * c;
            let dz = local.z.abs() - half;
            let dr = local.x.hypot(local.y) - r;
            let d = if dz > 0.0 || dr > 0.0 {
                dz.max(0.0).hypot(dr.max(0.0))
            } else {
                dz.max(dr)
            };
            d - ob.radius_m
        }
        Core::Segment(axis) => {
            let capsule = Capsule::new(c, c + axis, ob.radius_m);
            distance(&link_pose, &link, &Isometry3::identity(), &capsule).expect("supported")
        }
        Core::Solid(solid) => {
            assert_eq!(solid.sweep_m, Vector3::zeros());
            let at = Isometry3::from_parts(Translation3::from(c.coords), solid.rotation);
            let d = match &solid.kind {
                SolidKind::Hulls(hulls) => mesh_distance(hulls, &at, &link_pose, &link),
                SolidKind::Cuboid { half_m } => {
                    distance(&link_pose, &link, &at, &Cuboid::new(*half_m)).expect("supported")
                }
                SolidKind::Cylinder {
                    half_length_m,
                    radius_m,
                } => distance(
                    &link_pose,
                    &link,
                    &(at * y_to_z),
                    &Cylinder::new(*half_length_m, *radius_m),
                )
                .expect("supported"),
            };
            d - ob.radius_m
        }
    }
}

/// Whole-arm clearance of the bundled arm at joint positions `q`, obstacles at time `t_s`,
/// computed independently of armplan's robot module: link frames from `k` (the URDF's own
/// chain), collision geometry read from the URDF by `urdf-rs` (cylinders as cylinders, flat
/// caps), a sphere's distance to a cylinder by hand in the cylinder's frame, other obstacles'
/// by parry's generic queries (unsigned: 0 when touching or inside), and the side file's tool
/// ball about the TCP. The floor counts for every link
/// a joint can lower (not the base, nor one moved only by turns about the vertical). Returns
/// (clearance m, link name).
pub fn independent_arm_clearance(q: &[f64], scene: &Scene, t_s: f64) -> (f64, String) {
    use k::nalgebra as na;
    let urdf = urdf_rs::read_from_string(armplan::robot::BUNDLED_URDF).expect("bundled URDF");
    let chain = k::Chain::<f64>::from(&urdf);
    chain.set_joint_positions_clamped(q);
    chain.update_transforms();
    let root = urdf
        .links
        .iter()
        .find(|l| !urdf.joints.iter().any(|j| j.child.link == l.name))
        .expect("a root link")
        .name
        .clone();
    let mut best = (f64::INFINITY, String::new());
    for link in &urdf.links {
        let frame = match urdf.joints.iter().find(|j| j.child.link == link.name) {
            None => na::Isometry3::identity(),
            Some(j) => chain
                .find(&j.name)
                .expect("joint node")
                .world_transform()
                .expect("updated"),
        };
        // The side file's tool radius: a ball about the TCP (the tool link's origin).
        let mut collision = link.collision.clone();
        if link.name == "tool" {
            let radius = armplan::robot::Robot::bundled()
                .expect("loads")
                .tool_radius_m;
            collision.push(urdf_rs::Collision {
                name: None,
                origin: urdf_rs::Pose::default(),
                geometry: urdf_rs::Geometry::Sphere { radius },
            });
        }
        for c in &collision {
            let o = &c.origin;
            let local = na::Isometry3::from_parts(
                na::Translation3::new(o.xyz[0], o.xyz[1], o.xyz[2]),
                na::UnitQuaternion::from_euler_angles(o.rpy[0], o.rpy[1], o.rpy[2]),
            );
            let pose = frame * local;
            let pose = nalgebra::Isometry3::from_parts(
                nalgebra::Translation3::new(
                    pose.translation.x,
                    pose.translation.y,
                    pose.translation.z,
                ),
                nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
                    pose.rotation.w,
                    pose.rotation.i,
                    pose.rotation.j,
                    pose.rotation.k,
                )),
            );
            // (lowest point's height, distance to an obstacle)
            let (lowest, distance): (f64, ObstacleDistance) = match &c.geometry {
                urdf_rs::Geometry::Cylinder { radius, length } => {
                    let (r, half) = (*radius, length / 2.0);
                    let axis = pose.rotation * nalgebra::Vector3::z();
                    let lowest = pose.translation.z
                        - half * axis.z.abs()
                        - r * (1.0 - axis.z * axis.z).max(0.0).sqrt();
                    (
                        lowest,
                        Box::new(move |ob| cylinder_obstacle_distance(&pose, half, r, ob, t_s)),
                    )
                }
                urdf_rs::Geometry::Sphere { radius } => {
                    let p = Point3::from(pose.translation.vector);
                    let r = *radius;
                    (
                        p.z - r,
                        Box::new(move |ob| {
                            independent_core_distance(ob, &p, &p, t_s) - r - ob.radius_m
                        }),
                    )
                }
                other => panic!("unexpected geometry {other:?}"),
            };
            for ob in &scene.obstacles {
                let d = distance(ob);
                if d < best.0 {
                    best = (d, link.name.clone());
                }
            }
            // The floor counts for every link that some joint can lower: one below a joint
            // whose axis is not vertical (links moved only by turns about the vertical, and
            // the root, keep their height).
            let mut lowers = false;
            let mut at = link.name.clone();
            while at != root {
                let j = urdf
                    .joints
                    .iter()
                    .find(|j| j.child.link == at)
                    .expect("parent joint");
                if !matches!(j.joint_type, urdf_rs::JointType::Fixed) {
                    let node = chain.find(&j.name).expect("joint node");
                    let rotation = node.world_transform().expect("updated").rotation;
                    let axis =
                        rotation * na::Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
                    lowers |= axis.x.hypot(axis.y) > 1e-9 * axis.norm();
                }
                at = j.parent.link.clone();
            }
            if lowers {
                let d = lowest;
                if d < best.0 {
                    best = (d, format!("{} (floor)", link.name));
                }
            }
        }
    }
    best
}

/// `armplan serve` on a free port: the child (the caller kills and waits for it), its
/// address, and the rest of its log.
pub fn spawn_server() -> (Server, String, BufReader<ChildStderr>) {
    spawn_server_with(&[])
}

/// A spawned server, killed (and reaped) when dropped — also when a test panics, so that a
/// failing test never leaves a server running (or holding the test run's output open).
pub struct Server(Child);

impl std::ops::Deref for Server {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for Server {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// [`spawn_server`] with more command-line arguments (robots, package paths).
#[allow(clippy::zombie_processes)] // the child is returned as a `Server`, which reaps it
pub fn spawn_server_with(extra: &[&str]) -> (Server, String, BufReader<ChildStderr>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_armplan"))
        .args(["serve", "--addr", "127.0.0.1:0"])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let mut log = BufReader::new(child.stderr.take().expect("stderr"));
    let mut line = String::new();
    loop {
        line.clear();
        if !matches!(log.read_line(&mut line), Ok(n) if n > 0) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the server exited before listening");
        }
        if let Some(rest) = line.split("http://").nth(1) {
            let addr = rest.split('/').next().expect("address").to_owned();
            return (Server(child), addr, log);
        }
    }
}
