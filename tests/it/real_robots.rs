//! Real robots as vendors publish them: the UR5e URDF with its STL collision meshes, loaded
//! unmodified, and judged by an oracle that measures distance to the **raw triangles** (not
//! the hulls armplan checks), with link poses from `k`.

use armplan::robot::Joints;
use std::path::{Path, PathBuf};

use armplan::plan::{PlanContext, PlannerKind};
use armplan::robot::arm::{self, ArmOptions};
use armplan::robot::{LoadOptions, Robot, Shape};
use armplan::scenario::{Scenario, runner};
use nalgebra::{Isometry3, Point3, Translation3, Vector3};

use crate::fixture;

/// A robot as its vendor publishes it, in `tests/fixtures/NAME/`: `NAME.urdf` (with its
/// side file) and its meshes under `packages/`.
struct Vendor(&'static str);

/// Universal Robots' UR5e.
const UR5E: Vendor = Vendor("ur5e");
/// Franka's Panda (seven joints, STL collision meshes and the `*_sc` capsule links fixed to
/// each link), with its side file: all seven joints planned.
const PANDA: Vendor = Vendor("panda");

impl Vendor {
    fn dir(&self) -> PathBuf {
        fixture(self.0)
    }

    fn urdf(&self) -> PathBuf {
        self.dir().join(format!("{}.urdf", self.0))
    }

    fn packages(&self) -> PathBuf {
        self.dir().join("packages")
    }

    fn options(&self) -> LoadOptions {
        LoadOptions::with_package_paths(vec![self.packages()])
    }

    fn robot(&self) -> Robot {
        Robot::load_with(&self.urdf(), &self.options())
            .unwrap_or_else(|e| panic!("{} loads: {e}", self.0))
    }
}

fn ur5e() -> Robot {
    UR5E.robot()
}

/// The raw collision triangles of every link of a URDF, in each link's frame (metres),
/// read with mesh-loader directly from the files the URDF names.
struct RawArm {
    chain: k::Chain<f64>,
    /// (link name, triangles in the link frame).
    links: Vec<(String, Vec<[Point3<f64>; 3]>)>,
}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p.xyz[0], p.xyz[1], p.xyz[2]),
        nalgebra::UnitQuaternion::from_euler_angles(p.rpy[0], p.rpy[1], p.rpy[2]),
    )
}

impl RawArm {
    fn load(urdf_path: &Path, packages: &Path) -> RawArm {
        let urdf = urdf_rs::read_file(urdf_path).expect("urdf");
        let chain = k::Chain::<f64>::from(&urdf);
        let mut links = Vec::new();
        for link in &urdf.links {
            let mut tris = Vec::new();
            for c in &link.collision {
                let urdf_rs::Geometry::Mesh { filename, scale } = &c.geometry else {
                    continue;
                };
                let scale = scale.map_or([1.0; 3], |s| s.0);
                let rel = filename.strip_prefix("package://").expect("package uri");
                let scene = mesh_loader::Loader::default()
                    .merge_meshes(true)
                    .load(packages.join(rel))
                    .expect("mesh");
                let o = pose(&c.origin);
                for m in &scene.meshes {
                    let v = |i: u32| {
                        let p = m.vertices[i as usize];
                        o * Point3::new(
                            f64::from(p[0]) * scale[0],
                            f64::from(p[1]) * scale[1],
                            f64::from(p[2]) * scale[2],
                        )
                    };
                    for f in &m.faces {
                        tris.push([v(f[0]), v(f[1]), v(f[2])]);
                    }
                }
            }
            links.push((link.name.clone(), tris));
        }
        RawArm { chain, links }
    }

    /// The triangles of every link in the world at joint positions `q`.
    fn posed(&self, q: &[f64]) -> Vec<(String, Vec<[Point3<f64>; 3]>)> {
        self.chain.set_joint_positions_clamped(q);
        self.chain.update_transforms();
        self.links
            .iter()
            .map(|(name, tris)| {
                let t = self
                    .chain
                    .find_link(name)
                    .and_then(|n| n.world_transform())
                    .expect("link in k");
                let world = Isometry3::from_parts(
                    Translation3::new(t.translation.x, t.translation.y, t.translation.z),
                    nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        t.rotation.w,
                        t.rotation.i,
                        t.rotation.j,
                        t.rotation.k,
                    )),
                );
                (
                    name.clone(),
                    tris.iter().map(|tr| tr.map(|p| world * p)).collect(),
                )
            })
            .collect()
    }
}

/// Distance from `p` to triangle `abc` (Ericson, Real-Time Collision Detection, 5.1.5).
fn point_triangle_distance(p: &Point3<f64>, [a, b, c]: &[Point3<f64>; 3]) -> f64 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return (p - a).norm();
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return (p - b).norm();
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return (p - (a + ab * (d1 / (d1 - d3)))).norm();
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return (p - c).norm();
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return (p - (a + ac * (d2 / (d2 - d6)))).norm();
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (p - (b + (c - b) * w)).norm();
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    (p - (a + ab * v + ac * w)).norm()
}

/// Whether `p` is inside the closed triangle surface (ray parity along a skewed direction).
fn inside(p: &Point3<f64>, tris: &[[Point3<f64>; 3]]) -> bool {
    let dir = Vector3::new(0.5773, 0.5774, 0.5775).normalize();
    let mut crossings = 0;
    for [a, b, c] in tris {
        // Möller–Trumbore.
        let (e1, e2) = (b - a, c - a);
        let h = dir.cross(&e2);
        let det = e1.dot(&h);
        if det.abs() < 1e-15 {
            continue;
        }
        let s = p - a;
        let u = s.dot(&h) / det;
        let q = s.cross(&e1);
        let v = dir.dot(&q) / det;
        let t = e2.dot(&q) / det;
        if (0.0..=1.0).contains(&u) && v >= 0.0 && u + v <= 1.0 && t > 0.0 {
            crossings += 1;
        }
    }
    crossings % 2 == 1
}

/// Signed clearance of a sphere to every link's raw mesh at `q` (negative: penetrating), with
/// the nearest link's name.
fn raw_sphere_clearance(raw: &RawArm, q: &[f64], c: &Point3<f64>, r: f64) -> (f64, String) {
    let mut best = (f64::INFINITY, String::new());
    for (name, tris) in raw.posed(q) {
        if tris.is_empty() {
            continue;
        }
        let d = tris
            .iter()
            .map(|t| point_triangle_distance(c, t))
            .fold(f64::INFINITY, f64::min);
        let signed = if inside(c, &tris) { -d - r } else { d - r };
        if signed < best.0 {
            best = (signed, name);
        }
    }
    best
}

#[test]
fn the_ur5e_loads_unmodified_with_geometry_on_every_moving_link() {
    let r = ur5e();
    assert_eq!(r.joints.len(), 6);
    // The chain ends at tool0 (the deepest link below the six joints); `base`, the
    // ROS-Industrial side frame, hangs off the root.
    assert_eq!(r.links[r.tcp_link].name, "tool0");
    let base = r
        .links
        .iter()
        .find(|l| l.name == "base")
        .expect("side link");
    assert_eq!(base.attached_to.as_deref(), Some("base_link"));
    for name in [
        "base_link_inertia",
        "shoulder_link",
        "upper_arm_link",
        "forearm_link",
        "wrist_1_link",
        "wrist_2_link",
        "wrist_3_link",
    ] {
        let link = r.links.iter().find(|l| l.name == name).expect(name);
        assert!(
            link.shapes
                .iter()
                .any(|s| matches!(s, Shape::Convex { .. })),
            "{name} has mesh geometry"
        );
    }
    // The sweep bound covers every mesh vertex (the forearm mesh reaches ~0.45 m from the
    // elbow; shoulder pan carries everything).
    assert!(r.sweep_radius_m[0] > 0.9, "{:?}", r.sweep_radius_m);
    // No acceleration limits in the URDF: a visible default, and the side file's home.
    assert!(
        r.warnings.iter().any(|w| w.contains("acceleration")),
        "{:?}",
        r.warnings
    );
    assert!((r.home_rad[1] + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    // Self-collision pairs: the wrist can fold onto the shoulder and the base.
    let checked = r.self_collision.checked_names(&r);
    assert!(
        checked.contains(&("shoulder_link", "wrist_2_link")),
        "{checked:?}"
    );
}

#[test]
fn hulls_contain_the_raw_meshes() {
    // Every raw vertex lies inside its link's convex pieces: no distance armplan computes can
    // exceed the distance to the real mesh.
    use parry3d_f64::query::PointQuery;
    let r = ur5e();
    let raw = RawArm::load(&UR5E.urdf(), &UR5E.packages());
    for (name, tris) in &raw.links {
        let Some(link) = r.links.iter().find(|l| &l.name == name) else {
            continue;
        };
        let pieces: Vec<_> = link
            .shapes
            .iter()
            .filter_map(|s| match s {
                Shape::Convex { piece, .. } => {
                    parry3d_f64::shape::ConvexPolyhedron::from_convex_mesh(
                        piece.points.clone(),
                        &piece.triangles,
                    )
                }
                _ => None,
            })
            .collect();
        for t in tris {
            for v in t {
                let d = pieces
                    .iter()
                    .map(|p| p.distance_to_local_point(v, true))
                    .fold(f64::INFINITY, f64::min);
                assert!(d < 1e-7, "{name}: a raw vertex is {d} m outside the hull");
            }
        }
    }
}

/// A robot, its raw meshes, and where its URDF is (scenario files go beside it).
#[derive(Clone, Copy)]
struct ArmUnderTest<'a> {
    robot: &'a Robot,
    raw: &'a RawArm,
    dir: &'a Path,
    options: &'a LoadOptions,
    urdf_name: &'a str,
}

/// A sphere on the `forearm` link's raw mesh at the middle of the straight TCP sweep from
/// `start` to `goal` (tool kept as at home): every planner either avoids it — judged at every
/// trajectory point and between points against the raw triangles — or refuses with a named
/// reason. Returns what each planner did.
fn sweep_through_the_forearm(
    arm: &ArmUnderTest<'_>,
    forearm: &str,
    start: Point3<f64>,
    goal: Point3<f64>,
) -> Vec<String> {
    let ArmUnderTest {
        robot: r,
        raw,
        dir: scenario_dir,
        options,
        urdf_name,
    } = *arm;
    let home = r.home();
    let orientation = r.tcp_pose(&home).rotation;
    let mid = nalgebra::center(&start, &goal);
    let q_mid = r
        .solve_ik(
            &Isometry3::from_parts(Translation3::from(mid.coords), orientation),
            &home,
            &armplan::robot::ik::IkOptions::default(),
        )
        .expect("mid reachable")
        .q;
    let (_, tris) = raw
        .posed(&q_mid)
        .into_iter()
        .find(|(n, _)| n == forearm)
        .expect("forearm");
    let n = (tris.len() * 3) as f64;
    let centroid = Point3::from(
        tris.iter()
            .flat_map(|t| t.iter().map(|p| p.coords))
            .sum::<Vector3<f64>>()
            / n,
    );
    let radius = 0.04;
    // The oracle agrees the straight sweep's forearm hits it, while the tip line is clear.
    let (c, link) = raw_sphere_clearance(raw, &q_mid, &centroid, radius);
    assert!(c < 0.0 && link == forearm, "{c} {link}");
    let tip_line = armplan::geometry::point_segment_distance(&centroid, &start, &goal);
    assert!(tip_line > radius + 0.02, "tip line {tip_line}");

    let mm = |p: &Point3<f64>| format!("[{:.3}, {:.3}, {:.3}]", p.x * 1e3, p.y * 1e3, p.z * 1e3);
    let text = format!(
        r#"name = "forearm-sweep"
description = "a sphere in the forearm's straight sweep"
units = "mm"
robot = "{urdf_name}"
start = {}
goal = {}
[workspace]
min = [-900, -900, 0]
max = [900, 900, 1200]
[[obstacles]]
center = {}
radius = {}
[agent]
radius = 0
goal_tolerance = 15
"#,
        mm(&start),
        mm(&goal),
        mm(&centroid),
        radius * 1e3
    );
    let file = scenario_dir
        .join("forearm-sweep.toml")
        .display()
        .to_string();
    let scenario = Scenario::parse_with(&file, &text, options).expect("scenario");
    let obstacle = scenario.request.problem.scene.obstacles[0].center_at(0.0);
    let mut outcomes = Vec::new();
    for planner in [
        PlannerKind::Sds,
        PlannerKind::SdsFcDwa,
        PlannerKind::RrtStar,
    ] {
        let run = runner::run(&scenario, planner, PlanContext::new(1, None));
        match run.outcome() {
            Ok(done) => {
                let a = done.arm.as_ref().expect("arm plan");
                let q = &a.trajectory.positions_rad;
                // Every point and three poses between each pair, against the raw triangles.
                for i in 0..q.len() {
                    let steps = if i + 1 < q.len() { 4 } else { 1 };
                    for k in 0..steps {
                        let s = k as f64 / steps as f64;
                        let qi = Joints::from_fn(q[i].len(), |j| {
                            let next = q.get(i + 1).map_or(q[i][j], |n| n[j]);
                            q[i][j] + (next - q[i][j]) * s
                        });
                        let (c, link) = raw_sphere_clearance(raw, &qi, &obstacle, radius);
                        assert!(c > 0.0, "{planner}: {link} {c} m at point {i}+{s}");
                    }
                }
                outcomes.push(format!("{planner}: success"));
            }
            Err(e) => {
                // A refusal names its reason; never a panic or an unnamed failure.
                assert!(!e.to_string().is_empty(), "a named failure: {}", e.code());
                outcomes.push(format!("{planner}: {} {} ({e})", e.code(), e.reason()));
            }
        }
    }
    outcomes
}

#[test]
fn a_sphere_in_the_forearms_straight_sweep_is_avoided_or_refused_never_passed_through() {
    let r = ur5e();
    let raw = RawArm::load(&UR5E.urdf(), &UR5E.packages());
    // A sideways sweep of the tool, pointing down, 200 mm below and in front of home.
    let p = r.tcp_pose(&r.home()).translation.vector;
    let (dir, options) = (UR5E.dir(), UR5E.options());
    let arm = ArmUnderTest {
        robot: &r,
        raw: &raw,
        dir: &dir,
        options: &options,
        urdf_name: "ur5e.urdf",
    };
    let outcomes = sweep_through_the_forearm(
        &arm,
        "forearm_link",
        Point3::new(p.x - 0.05, p.y - 0.25, p.z - 0.2),
        Point3::new(p.x - 0.05, p.y + 0.25, p.z - 0.2),
    );
    // At least one planner gets around it (the check is not vacuous).
    assert!(
        outcomes.iter().any(|o| o.ends_with("success")),
        "{outcomes:?}"
    );
}

#[test]
fn floor_and_self_collision_poses_are_refused_naming_the_links() {
    let r = ur5e();
    let raw = RawArm::load(&UR5E.urdf(), &UR5E.packages());
    let scene = armplan::geometry::Scene {
        workspace: armplan::geometry::Workspace::new(
            Point3::new(-1.0, -1.0, -1.0),
            Point3::new(1.0, 1.0, 1.5),
        ),
        obstacles: vec![].into(),
    };
    let refuse = |q: [f64; 6]| {
        let q = Joints::from(q);
        let tcp = Point3::from(r.tcp_pose(&q).translation.vector);
        let options = ArmOptions {
            start_joints_rad: Some(q),
            ..ArmOptions::default()
        };
        arm::check_endpoints(&r, &scene, &tcp, &tcp, &options).expect_err("refused")
    };
    // Shoulder lift down by 60°: the stretched arm points into the floor; the raw meshes agree.
    let down = [0.0, std::f64::consts::FRAC_PI_3, 0.0, 0.0, 0.0, 0.0];
    let lowest = raw
        .posed(&down)
        .iter()
        .filter(|(n, _)| n != "base_link_inertia")
        .flat_map(|(_, t)| t.iter().flat_map(|tr| tr.iter().map(|p| p.z)))
        .fold(f64::INFINITY, f64::min);
    assert!(lowest < -0.1, "{lowest}");
    let e = refuse(down);
    assert_eq!(e.code(), "START_IN_COLLISION", "{e}");
    assert!(e.to_string().contains("the floor"), "{e}");
    // Elbow folded fully back: the wrist goes through the upper arm / shoulder. Find such a
    // pose where a raw vertex of one link is inside another's raw mesh (a deep contact the
    // hulls cannot invent), and check it is refused naming both links.
    let mut found = false;
    for elbow in [3.0, -3.0, 2.9, -2.9] {
        let q = [0.0, -std::f64::consts::FRAC_PI_2, elbow, 0.0, 0.0, 0.0];
        let posed = raw.posed(&q);
        let deep = posed.iter().enumerate().any(|(i, (na, ta))| {
            posed.iter().enumerate().any(|(k, (nb, tb))| {
                k.abs_diff(i) >= 2
                    && !ta.is_empty()
                    && !tb.is_empty()
                    && na != nb
                    && ta.iter().any(|t| inside(&t[0], tb))
            })
        });
        if !deep {
            continue;
        }
        found = true;
        let e = refuse(q);
        assert_eq!(e.code(), "START_IN_COLLISION", "{e}");
        assert!(e.to_string().contains("collide with each other"), "{e}");
        break;
    }
    assert!(found, "no deep self-contact pose found to test");
}

#[test]
fn a_missing_mesh_is_a_load_error_naming_the_link_and_file_unless_allowed() {
    let dir = tempfile::tempdir().expect("tmp");
    let urdf = dir.path().join("ur5e.urdf");
    std::fs::copy(UR5E.urdf(), &urdf).expect("copy");
    // No package path, no packages beside it: nothing resolves.
    let e = Robot::load_with(&urdf, &LoadOptions::default()).expect_err("refused");
    let msg = e.to_string();
    assert!(msg.contains("link `base_link_inertia`"), "{msg}");
    assert!(
        msg.contains("package://ur_description/meshes/ur5e/collision/base.stl"),
        "{msg}"
    );
    assert!(msg.contains("package `ur_description` not found"), "{msg}");
    // An empty mesh file is refused too.
    let pkg = dir.path().join("pkgs/ur_description/meshes/ur5e/collision");
    std::fs::create_dir_all(&pkg).expect("mkdir");
    for entry in std::fs::read_dir(
        UR5E.dir()
            .join("packages/ur_description/meshes/ur5e/collision"),
    )
    .expect("meshes")
    {
        let entry = entry.expect("entry");
        std::fs::copy(entry.path(), pkg.join(entry.file_name())).expect("copy mesh");
    }
    std::fs::write(pkg.join("forearm.stl"), b"").expect("truncate");
    let options = LoadOptions::with_package_paths(vec![dir.path().join("pkgs")]);
    let e = Robot::load_with(&urdf, &options).expect_err("empty mesh");
    assert!(e.to_string().contains("link `forearm_link`"), "{e}");
    // Allowed: a warning that says the geometry is not checked, on the robot.
    let allowed = LoadOptions {
        allow_missing_geometry: true,
        ..options
    };
    let r = Robot::load_with(&urdf, &allowed).expect("loads with a warning");
    let forearm = r
        .links
        .iter()
        .find(|l| l.name == "forearm_link")
        .expect("forearm");
    assert!(forearm.shapes.is_empty());
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("forearm_link") && w.contains("NOT checked")),
        "{:?}",
        r.warnings
    );
}

// ---------- a second vendor arm, modelled from public kinematics ----------

type Tris = Vec<[Point3<f64>; 3]>;

/// A closed box from `lo` to `hi` (outward triangles).
fn box_tris(lo: [f64; 3], hi: [f64; 3]) -> Tris {
    let c = Vector3::new(lo[0] + hi[0], lo[1] + hi[1], lo[2] + hi[2]) / 2.0;
    let h = Vector3::new(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 2.0;
    let (p, t) = armplan::robot::mesh::box_mesh(c, h);
    t.iter().map(|f| f.map(|i| p[i as usize])).collect()
}

/// A closed 24-gon prism (a cylinder) of radius `r` along `axis` (0 x, 2 z) from `a` to `b`.
fn cylinder_tris(axis: usize, a: f64, b: f64, r: f64) -> Tris {
    let n = 24;
    let at = |s: f64, k: usize| {
        let phi = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
        let (u, v) = (r * phi.cos(), r * phi.sin());
        if axis == 0 {
            Point3::new(s, u, v)
        } else {
            Point3::new(u, v, s)
        }
    };
    let centre = |s: f64| {
        if axis == 0 {
            Point3::new(s, 0.0, 0.0)
        } else {
            Point3::new(0.0, 0.0, s)
        }
    };
    let mut out = Vec::new();
    for k in 0..n {
        let k1 = (k + 1) % n;
        out.push([at(a, k), at(a, k1), at(b, k1)]);
        out.push([at(a, k), at(b, k1), at(b, k)]);
        out.push([centre(a), at(a, k1), at(a, k)]);
        out.push([centre(b), at(b, k), at(b, k1)]);
    }
    out
}

fn write_stl_binary(path: &Path, tris: &Tris) {
    let mut bytes = vec![0u8; 80];
    bytes.extend((tris.len() as u32).to_le_bytes());
    for t in tris {
        bytes.extend([0f32; 3].iter().flat_map(|v| v.to_le_bytes()));
        for p in t {
            for c in [p.x, p.y, p.z] {
                bytes.extend((c as f32).to_le_bytes());
            }
        }
        bytes.extend([0u8; 2]);
    }
    std::fs::write(path, bytes).expect("write stl");
}

fn write_stl_ascii(path: &Path, tris: &Tris) {
    let mut s = String::from("solid link\n");
    for t in tris {
        s += "  facet normal 0 0 0\n    outer loop\n";
        for p in t {
            s += &format!("      vertex {} {} {}\n", p.x, p.y, p.z);
        }
        s += "    endloop\n  endfacet\n";
    }
    s += "endsolid link\n";
    std::fs::write(path, s).expect("write stl");
}

fn write_obj(path: &Path, tris: &Tris) {
    let mut s = String::from("# link\no link\n");
    for t in tris {
        for p in t {
            s += &format!("v {} {} {}\n", p.x, p.y, p.z);
        }
    }
    for i in 0..tris.len() {
        s += &format!("f {} {} {}\n", 3 * i + 1, 3 * i + 2, 3 * i + 3);
    }
    std::fs::write(path, s).expect("write obj");
}

fn write_dae(path: &Path, tris: &Tris) {
    let floats: Vec<String> = tris
        .iter()
        .flat_map(|t| t.iter().flat_map(|p| [p.x, p.y, p.z]))
        .map(|v| v.to_string())
        .collect();
    let indices: Vec<String> = (0..tris.len() * 3).map(|i| i.to_string()).collect();
    let s = format!(
        r##"<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="meter" meter="1"/><up_axis>Z_UP</up_axis></asset>
  <library_geometries>
    <geometry id="g" name="g"><mesh>
      <source id="g-pos"><float_array id="g-pos-array" count="{}">{}</float_array>
        <technique_common><accessor source="#g-pos-array" count="{}" stride="3"><param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/></accessor></technique_common></source>
      <vertices id="g-vtx"><input semantic="POSITION" source="#g-pos"/></vertices>
      <triangles count="{}"><input semantic="VERTEX" source="#g-vtx" offset="0"/><p>{}</p></triangles>
    </mesh></geometry>
  </library_geometries>
  <library_visual_scenes><visual_scene id="s"><node id="n"><instance_geometry url="#g"/></node></visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#s"/></scene>
</COLLADA>
"##,
        floats.len(),
        floats.join(" "),
        tris.len() * 3,
        tris.len(),
        indices.join(" ")
    );
    std::fs::write(path, s).expect("write dae");
}

/// The IRB 120-class arm's collision meshes, written in four formats under
/// `DIR/abb_irb120_support/meshes/collision/`. Returns the package directory.
fn write_irb120_meshes(dir: &Path) -> PathBuf {
    let out = dir.join("abb_irb120_support/meshes/collision");
    std::fs::create_dir_all(&out).expect("mkdir");
    write_stl_binary(
        &out.join("base_link.stl"),
        &cylinder_tris(2, 0.0, 0.2, 0.09),
    );
    write_stl_ascii(&out.join("link_1.stl"), &cylinder_tris(2, 0.15, 0.33, 0.08));
    write_obj(
        &out.join("link_2.obj"),
        &box_tris([-0.04, -0.05, -0.02], [0.04, 0.05, 0.29]),
    );
    // The elbow housing and the forearm's root: an L, which its hull would over-cover.
    let mut l = box_tris([-0.04, -0.05, -0.13], [0.04, 0.05, 0.09]);
    l.extend(box_tris([0.04, -0.05, 0.05], [0.25, 0.05, 0.09]));
    write_dae(&out.join("link_3.dae"), &l);
    write_stl_binary(
        &out.join("link_4.stl"),
        &cylinder_tris(0, 0.05, 0.26, 0.045),
    );
    // In millimetres: the URDF scales it by 0.001.
    let wrist: Tris = box_tris([-0.035, -0.035, -0.035], [0.035, 0.035, 0.035])
        .into_iter()
        .map(|t| t.map(|p| Point3::from(p.coords * 1000.0)))
        .collect();
    write_stl_binary(&out.join("link_5.stl"), &wrist);
    write_stl_binary(&out.join("link_6.stl"), &cylinder_tris(0, 0.0, 0.02, 0.03));
    dir.to_path_buf()
}

#[test]
fn a_second_vendor_arm_with_stl_obj_and_collada_meshes_is_checked_the_same_way() {
    let tmp = tempfile::tempdir().expect("tmp");
    let packages = write_irb120_meshes(tmp.path());
    let fixture_dir = fixture("abb-irb120");
    let options = LoadOptions::with_package_paths(vec![packages.clone()]);
    let r = Robot::load_with(&fixture_dir.join("irb120.urdf"), &options).expect("loads");
    assert_eq!(r.links[r.tcp_link].name, "tool0");
    // Every format became geometry; the L was decomposed (its hull holds 1.7× its volume).
    for link in [
        "base_link",
        "link_1",
        "link_2",
        "link_3",
        "link_4",
        "link_5",
        "link_6",
    ] {
        let l = r.links.iter().find(|x| x.name == link).expect(link);
        assert!(!l.shapes.is_empty(), "{link}");
    }
    let elbow = r.links.iter().find(|x| x.name == "link_3").expect("link_3");
    assert!(
        elbow.shapes.len() > 1,
        "decomposed into {}",
        elbow.shapes.len()
    );
    // The mm-scaled wrist is 70 mm across.
    let wrist = r.links.iter().find(|x| x.name == "link_5").expect("link_5");
    let Shape::Convex { piece, .. } = &wrist.shapes[0] else {
        panic!("convex")
    };
    let extent = piece
        .points
        .iter()
        .map(|p| p.x)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!((extent - 0.035).abs() < 1e-6, "{extent}");
    // TCP at home: the wrist bent down, the tool pointing down.
    let tcp = r.tcp_pose(&r.home());
    assert!((tcp.rotation * Vector3::z() - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9);
    assert!((tcp.translation.vector - Vector3::new(0.302, 0.0, 0.63 - 0.072)).norm() < 1e-9);

    let raw = RawArm::load(&fixture_dir.join("irb120.urdf"), &packages);
    let p = tcp.translation.vector;
    let arm = ArmUnderTest {
        robot: &r,
        raw: &raw,
        dir: &fixture_dir,
        options: &options,
        urdf_name: "irb120.urdf",
    };
    let outcomes = sweep_through_the_forearm(
        &arm,
        "link_4",
        Point3::new(p.x + 0.05, p.y - 0.2, p.z - 0.2),
        Point3::new(p.x + 0.05, p.y + 0.2, p.z - 0.2),
    );
    eprintln!("{outcomes:?}");
    assert!(
        outcomes.iter().any(|o| o.ends_with("success")),
        "{outcomes:?}"
    );
}

#[test]
fn the_certification_bound_covers_every_mesh_vertex() {
    // Between two poses no point of the arm may move farther than Σ|Δq_j|·R_j: checked on
    // every hull vertex of the UR5e (the sweep radii include the mesh extents).
    use rand::{Rng, SeedableRng};
    let r = ur5e();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    for _ in 0..300 {
        let qa = Joints::from_fn(6, |_| rng.random_range(-3.0..3.0));
        let qb = Joints::from_fn(6, |j| qa[j] + rng.random_range(-0.2..0.2));
        let bound: f64 = (0..6)
            .map(|j| (qb[j] - qa[j]).abs() * r.sweep_radius_m[j])
            .sum();
        for (l, link) in r.links.iter().enumerate() {
            let (pa, pb) = (r.link_pose(&qa, l), r.link_pose(&qb, l));
            for shape in &link.shapes {
                if let Shape::Convex { piece, .. } = shape {
                    for v in &piece.points {
                        let moved = (pb * v - pa * v).norm();
                        assert!(moved <= bound + 1e-12, "{}: {moved} > {bound}", link.name);
                    }
                }
            }
        }
    }
}

fn panda() -> Robot {
    PANDA.robot()
}

/// Plans `count` requests of the random arm suite (`seed`) for `robot` with `sds-fcdwa`:
/// every plan has the robot's joint count and passes the suite's independent check. How many
/// planned.
fn plan_random_requests(robot: &std::sync::Arc<Robot>, count: usize, seed: u64) -> usize {
    let suite = armplan::bench::random_arm::RandomArmSuite {
        count,
        seed,
        moving_share: 0.25,
    };
    let mut planned = 0;
    for s in armplan::bench::random_arm::generate_for(&suite, robot) {
        let run = runner::run(&s, PlannerKind::SdsFcDwa, PlanContext::new(0, None));
        let Ok(done) = run.outcome() else { continue };
        let arm = done.arm.as_ref().expect("an arm plan");
        let dof = robot.dof();
        assert!(arm.trajectory.positions_rad.iter().all(|q| q.len() == dof));
        let c = armplan::bench::random_arm::check(
            robot,
            &arm.trajectory,
            &s.request.problem.goal,
            s.request.arm.orientation.as_ref(),
            Some((&s.request.problem.scene, s.request.arm.safety_margin_m)),
        );
        assert!(c.passes(), "{}: {c:?}", s.name);
        planned += 1;
    }
    planned
}

#[test]
fn the_panda_loads_with_seven_joints_and_its_kinematics_match_k() {
    use rand::SeedableRng;
    let r = panda();
    assert!(r.locked_joints.is_empty());
    let names: Vec<&str> = r.joints.iter().map(|j| j.name.as_str()).collect();
    let expected: Vec<String> = (1..=7).map(|j| format!("panda_joint{j}")).collect();
    assert_eq!(names, expected);
    assert_eq!(r.dof(), 7);
    // The chain ends at the flange frame `panda_link8`, not at a `*_sc` collision sub-link;
    // the sub-links' capsules move with their links.
    assert_eq!(r.links[r.tcp_link].name, "panda_link8");
    let sc = r
        .links
        .iter()
        .find(|l| l.name == "panda_link5_sc")
        .expect("sc");
    assert_eq!(sc.attached_to.as_deref(), Some("panda_link5"));
    assert!(!sc.shapes.is_empty());
    // FK of every link equals k's at random configurations; the Jacobian's seven columns
    // equal finite differences of the TCP pose.
    let urdf = urdf_rs::read_file(PANDA.urdf()).expect("urdf");
    let chain = k::Chain::<f64>::from(&urdf);
    assert_eq!(chain.dof(), 7);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    for _ in 0..50 {
        let q = r.random_configuration(&mut rng);
        chain.set_joint_positions(&q).expect("within limits");
        chain.update_transforms();
        for (l, link) in r.links.iter().enumerate() {
            let theirs = chain
                .find_link(&link.name)
                .and_then(|n| n.world_transform())
                .expect("k has the link");
            let ours = r.link_pose(&q, l).translation.vector;
            let gap = (0..3)
                .map(|i| (theirs.translation.vector[i] - ours[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(gap < 1e-9, "{}: {gap}", link.name);
        }
        let (tcp, jac) = r.jacobian(&q);
        for j in 0..7 {
            let mut qp = q;
            qp[j] += 1e-7;
            let v = (r.tcp_pose(&qp).translation.vector - tcp.translation.vector) / 1e-7;
            assert!(
                (v - jac.fixed_view::<3, 1>(0, j)).norm() < 1e-5,
                "joint {j}"
            );
        }
    }
}

#[test]
fn the_panda_ik_steers_the_elbow_home_and_follows_a_path_without_self_motion_jumps() {
    use armplan::robot::ik::IkOptions;
    use rand::SeedableRng;
    let r = panda();
    let home = r.home();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let targets: Vec<Isometry3<f64>> = (0..200)
        .map(|_| r.tcp_pose(&r.random_configuration(&mut rng)))
        .collect();
    // How far a solution is from the best elbow for its pose: the part of the way to the
    // reference configuration that the self-motion could still go, `|(I − J⁺J)(q_ref − q)|`.
    let swivel_left = |q: &Joints| {
        let (_, jac) = r.jacobian(q);
        let z = nalgebra::SVector::<f64, 7>::from_fn(|j, _| r.preferred_rad[j] - q[j]);
        let jjt = (jac * jac.transpose()).try_inverse().expect("regular");
        (z - jac.transpose() * jjt * (jac * z)).norm()
    };
    let (mut with, mut without) = (Vec::new(), Vec::new());
    for t in &targets {
        let free = IkOptions {
            null_space_gain: 0.0,
            ..IkOptions::default()
        };
        let (Ok(a), Ok(b)) = (
            r.solve_ik(t, &home, &IkOptions::default()),
            r.solve_ik(t, &home, &free),
        ) else {
            continue;
        };
        for s in [&a, &b] {
            let got = r.tcp_pose(&s.q);
            assert!((got.translation.vector - t.translation.vector).norm() < 1e-5);
            assert!((got.rotation.inverse() * t.rotation).angle() < 1e-5);
            assert!(r.within_limits(&s.q));
        }
        with.push(swivel_left(&a.q));
        without.push(swivel_left(&b.q));
    }
    assert!(
        with.len() >= 190,
        "{} of 200 random poses solved",
        with.len()
    );
    // The null-space term settles the elbow: what is left of the way along the self-motion
    // is small, and far smaller than without it.
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (with, without) = (median(with), median(without));
    assert!(with < 0.01 && with < 0.1 * without, "{with} vs {without}");
    // The self-motion: other solutions of one pose, every one on the pose within the limits,
    // spread along the swivel (a goal whose settled elbow collides tries these).
    let target = &targets[0];
    let solved = r
        .solve_ik(target, &home, &IkOptions::default())
        .expect("solves");
    let others = r.self_motion(target, &solved.q, 0.1, 10, &IkOptions::default());
    assert!(others.len() >= 6, "{} swivel poses", others.len());
    let mut farthest: f64 = 0.0;
    for q in &others {
        let got = r.tcp_pose(q);
        assert!((got.translation.vector - target.translation.vector).norm() < 1e-5);
        assert!((got.rotation.inverse() * target.rotation).angle() < 1e-5);
        assert!(r.within_limits(q));
        farthest = farthest.max(
            q.iter()
                .zip(solved.q.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max),
        );
    }
    assert!(farthest > 0.4, "the swivel reaches {farthest} rad away");
    // Warm-started along a 300 mm line in 1 mm steps: each step moves every joint a little
    // (no swivel jump between neighbouring waypoints).
    let start = r.tcp_pose(&home);
    let mut q = home;
    let warm = IkOptions {
        restarts: 0,
        ..IkOptions::default()
    };
    for k in 1..=300 {
        let t = Isometry3::from_parts(
            Translation3::from(start.translation.vector + Vector3::new(0.0, 0.001, 0.0) * k as f64),
            start.rotation,
        );
        let s = r.solve_ik(&t, &q, &warm).expect("the next waypoint");
        let step = q
            .iter()
            .zip(s.q.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(step < 0.02, "waypoint {k}: a joint moved {step} rad");
        q = s.q;
    }
}

#[test]
fn the_panda_plans_the_readme_example_and_random_requests_with_all_seven_joints() {
    let dir = PANDA.dir();
    let scenario = load_example(&PANDA);
    let run = runner::run(&scenario, PlannerKind::SdsFcDwa, PlanContext::new(0, None));
    let done = run.outcome().expect("the README example plans");
    let arm = done.arm.as_ref().expect("an arm plan");
    assert_eq!(arm.trajectory.joint_names.len(), 7);
    assert!(arm.trajectory.positions_rad.iter().all(|q| q.len() == 7));
    let robot = std::sync::Arc::new(panda());
    let raw = RawArm::load(&dir.join("panda.urdf"), &dir.join("packages"));
    assert_example_motion_is_clear(&robot, &raw, &scenario, &arm.trajectory, "sds-fcdwa");
    // Random requests: some plan, and every plan passes the independent check.
    let planned = plan_random_requests(&robot, 12, 3);
    assert!(planned > 0, "some Panda requests are planned");
}

#[test]
fn the_ur5e_readme_example_loads_and_plans_with_both_planners_clear_of_its_sphere() {
    // The example the robots guide runs (`docs/robots.md`): it must load as published (its
    // `[agent]` over the robot-derived speeds validates) and plan, for the mesh oracle too.
    let scenario = load_example(&UR5E);
    let robot = std::sync::Arc::new(ur5e());
    let raw = RawArm::load(&UR5E.urdf(), &UR5E.packages());
    for planner in [PlannerKind::Sds, PlannerKind::SdsFcDwa] {
        let run = runner::run(&scenario, planner, PlanContext::new(0, None));
        let done = run.outcome().expect("the example plans");
        let arm = done.arm.as_ref().expect("an arm plan");
        assert_example_motion_is_clear(&robot, &raw, &scenario, &arm.trajectory, planner.name());
    }
}

/// A vendor's README example scenario (`example.toml` beside its URDF), parsed as published.
fn load_example(vendor: &Vendor) -> Scenario {
    let file = vendor.dir().join("example.toml");
    let text = std::fs::read_to_string(&file).expect("example");
    Scenario::parse_with(&file.display().to_string(), &text, &vendor.options()).expect("parses")
}

/// An example's motion passes the independent check (goal, limits, whole-arm clearance at the
/// margin), and the raw-triangle oracle agrees: no link's mesh meets the example's sphere at
/// four samples per interval.
fn assert_example_motion_is_clear(
    robot: &std::sync::Arc<Robot>,
    raw: &RawArm,
    scenario: &Scenario,
    trajectory: &armplan::robot::timing::JointTrajectory,
    label: &str,
) {
    let request = &scenario.request;
    let c = armplan::bench::random_arm::check(
        robot,
        trajectory,
        &request.problem.goal,
        request.arm.orientation.as_ref(),
        Some((&request.problem.scene, request.arm.safety_margin_m)),
    );
    assert!(c.passes(), "{label}: {c:?}");
    let obstacle = &request.problem.scene.obstacles[0];
    let q = &trajectory.positions_rad;
    for i in 0..q.len() {
        let next = q.get(i + 1).unwrap_or(&q[i]);
        for k in 0..4 {
            let qi = q[i].zip_map(next, |a, b| a + (b - a) * k as f64 / 4.0);
            let (c, link) =
                raw_sphere_clearance(raw, &qi, &obstacle.center_at(0.0), obstacle.radius_m);
            assert!(c > 0.0, "{label}: {link} {c} m at point {i}");
        }
    }
}

#[test]
fn a_sphere_in_the_pandas_forearm_sweep_is_avoided_or_refused_never_passed_through() {
    let r = panda();
    let raw = RawArm::load(&PANDA.urdf(), &PANDA.packages());
    let p = r.tcp_pose(&r.home()).translation.vector;
    let (dir, options) = (PANDA.dir(), PANDA.options());
    let arm = ArmUnderTest {
        robot: &r,
        raw: &raw,
        dir: &dir,
        options: &options,
        urdf_name: "panda.urdf",
    };
    let outcomes = sweep_through_the_forearm(
        &arm,
        "panda_link5",
        Point3::new(p.x + 0.1, p.y - 0.3, p.z - 0.15),
        Point3::new(p.x + 0.1, p.y + 0.3, p.z - 0.15),
    );
    assert!(
        outcomes.iter().any(|o| o.ends_with("success")),
        "{outcomes:?}"
    );
}

#[test]
fn the_panda_with_a_locked_joint_plans_as_six_and_bad_joint_counts_are_refused() {
    // The side file's `[locked_joints]` holds joint 3: six planned joints, FK through the
    // fixed joint equal to k's with joint 3 at its value.
    let dir = tempfile::tempdir().expect("tmp");
    let urdf_text = std::fs::read_to_string(PANDA.urdf()).expect("urdf");
    let urdf = dir.path().join("panda.urdf");
    std::fs::write(&urdf, &urdf_text).expect("copy");
    let side = |text: &str| std::fs::write(dir.path().join("panda.toml"), text).expect("side");
    side("[locked_joints]\npanda_joint3 = 0.3\n");
    let r = Robot::load_with(&urdf, &PANDA.options()).expect("loads with a lock");
    assert_eq!(r.locked_joints, vec![("panda_joint3".to_owned(), 0.3)]);
    assert_eq!(r.dof(), 6);
    assert!(r.joints.iter().all(|j| j.name != "panda_joint3"));
    let chain = k::Chain::<f64>::from(&urdf_rs::read_file(&urdf).expect("urdf"));
    let q = Joints::from([0.2, -0.5, -2.0, 0.1, 1.6, 0.7]);
    chain
        .set_joint_positions(&[q[0], q[1], 0.3, q[2], q[3], q[4], q[5]])
        .expect("7 positions");
    chain.update_transforms();
    let theirs = chain
        .find_link("panda_link8")
        .and_then(|n| n.world_transform())
        .expect("flange");
    let ours = r.tcp_pose(&q).translation.vector;
    let gap = (0..3)
        .map(|i| (theirs.translation.vector[i] - ours[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(gap < 1e-9, "{gap}");
    // Without a side file all seven are planned (with the default accelerations, warned).
    std::fs::remove_file(dir.path().join("panda.toml")).expect("rm");
    let bare = Robot::load_with(&urdf, &PANDA.options()).expect("loads bare");
    assert_eq!(bare.dof(), 7);
    assert!(bare.warnings.iter().any(|w| w.contains("acceleration")));
    // Its IK reference is then the middle of each joint's range.
    let mid = (bare.joints[3].lower_rad + bare.joints[3].upper_rad) / 2.0;
    assert!((bare.preferred_rad[3] - mid).abs() < 1e-12);
    // Two locks leave five joints, and a revolute flange makes eight: both refused, saying
    // what armplan plans for and how to get there.
    side("[locked_joints]\npanda_joint3 = 0.0\npanda_joint5 = 0.0\n");
    let e = Robot::load_with(&urdf, &PANDA.options()).expect_err("5 joints");
    assert!(
        e.to_string()
            .contains("has 5 movable joints; armplan plans for 6 or 7"),
        "{e}"
    );
    std::fs::remove_file(dir.path().join("panda.toml")).expect("rm");
    let eight = urdf_text.replace(
        r#"<joint name="panda_joint8" type="fixed">"#,
        r#"<joint name="panda_joint8" type="revolute"><axis xyz="0 0 1"/><limit effort="1" lower="-1" upper="1" velocity="1"/>"#,
    );
    std::fs::write(&urdf, eight).expect("eight");
    let e = Robot::load_with(&urdf, &PANDA.options()).expect_err("8 joints");
    let msg = e.to_string();
    assert!(
        msg.contains("has 8 movable joints; armplan plans for 6 or 7")
            && msg.contains("[locked_joints]"),
        "{msg}"
    );
    // A lock outside the joint's limits, or of no chain joint, names the field.
    std::fs::write(&urdf, &urdf_text).expect("copy");
    for (text, needle) in [
        (
            "[locked_joints]\npanda_joint4 = 0.5\n",
            "locked_joints.panda_joint4",
        ),
        ("[locked_joints]\nelbow = 0.0\n", "locked_joints.elbow"),
        (
            "home_rad = [0.0, 0.0, 0.0, -1.0, 0.0, 1.0]\n",
            "needs 7 joint positions, got 6",
        ),
    ] {
        side(text);
        let e = Robot::load_with(&urdf, &PANDA.options()).expect_err(needle);
        assert!(e.to_string().contains(needle), "{e}");
    }
}

#[test]
fn hostile_files_name_what_is_wrong() {
    // Hostile variants of the UR5e: each a load error naming the joint or link and the reason.
    let text = std::fs::read_to_string(UR5E.urdf()).expect("urdf");
    let cases = [
        (
            text.replace(r#"xyz="-0.425 0 0""#, r#"xyz="NaN 0 0""#),
            "joint elbow_joint.origin",
        ),
        (
            text.replace(
                r#"collision/wrist3.stl"/>"#,
                r#"collision/wrist3.stl" scale="0 0 0"/>"#,
            ),
            "must be finite, non-zero",
        ),
        (
            text.replace(
                r#"collision/wrist3.stl"/>"#,
                r#"collision/wrist3.stl" scale="1e308 1e308 1e308"/>"#,
            ),
            "must be finite, non-zero",
        ),
    ];
    let dir = tempfile::tempdir().expect("tmp");
    for (i, (urdf, needle)) in cases.iter().enumerate() {
        let path = dir.path().join(format!("hostile{i}.urdf"));
        std::fs::write(&path, urdf).expect("write");
        let e = Robot::load_with(&path, &UR5E.options()).expect_err(needle);
        assert!(e.to_string().contains(needle), "{e}");
    }
    // A mesh file of random bytes.
    let pkg = dir.path().join("pkgs/ur_description/meshes/ur5e/collision");
    std::fs::create_dir_all(&pkg).expect("mkdir");
    for entry in std::fs::read_dir(
        UR5E.dir()
            .join("packages/ur_description/meshes/ur5e/collision"),
    )
    .expect("meshes")
    {
        let entry = entry.expect("entry");
        std::fs::copy(entry.path(), pkg.join(entry.file_name())).expect("copy");
    }
    let noise: Vec<u8> = (0..3001u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    std::fs::write(pkg.join("forearm.stl"), noise).expect("noise");
    let urdf = dir.path().join("ur5e.urdf");
    std::fs::write(&urdf, &text).expect("write");
    let e = Robot::load_with(
        &urdf,
        &LoadOptions::with_package_paths(vec![dir.path().join("pkgs")]),
    )
    .expect_err("garbage mesh");
    assert!(e.to_string().contains("link `forearm_link`"), "{e}");
}

#[test]
fn a_seven_joint_arm_with_continuous_joints_solves_and_plans_within_the_checks() {
    // Ours, not a vendor's: the iiwa 14's link lengths with joints 1, 3, 5 and 7 continuous
    // (unbounded, as on Kinova's Gen3), cylinder links, a side file with a bent-elbow home.
    use armplan::robot::ik::IkOptions;
    use rand::SeedableRng;
    let r = Robot::load(&fixture("seven-continuous/seven.urdf")).expect("loads");
    assert_eq!(r.dof(), 7);
    assert!(r.joints[0].lower_rad.is_infinite() && r.joints[6].upper_rad.is_infinite());
    // Unbounded joints prefer 0 (there is no middle); the side file's home is the reference.
    assert_eq!(r.preferred_rad, r.home_rad);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let mut solved = 0;
    for _ in 0..200 {
        let t = r.tcp_pose(&r.random_configuration(&mut rng));
        if let Ok(s) = r.solve_ik(&t, &r.home(), &IkOptions::default()) {
            let got = r.tcp_pose(&s.q);
            assert!((got.translation.vector - t.translation.vector).norm() < 1e-5);
            assert!((got.rotation.inverse() * t.rotation).angle() < 1e-5);
            solved += 1;
        }
    }
    assert!(solved >= 195, "{solved} of 200");
    let planned = plan_random_requests(&std::sync::Arc::new(r), 16, 5);
    assert!(planned >= 4, "{planned} of 16 random requests planned");
}
