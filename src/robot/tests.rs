use super::*;

const DEG: f64 = std::f64::consts::PI / 180.0;

fn flange(r: &Robot, q: [f64; 6]) -> Isometry3<f64> {
    let i = r
        .links
        .iter()
        .position(|l| l.name == "flange")
        .expect("flange");
    r.link_pose(&Joints::from(q), i)
}

#[test]
fn the_bundled_arm_matches_the_robot_md_check_poses() {
    let r = Robot::bundled().expect("loads");
    assert_eq!(r.joints.len(), 6);
    assert_eq!(r.links[r.tcp_link].name, "tool");
    assert_eq!(r.tool_radius_m, 0.02);
    let zero = flange(&r, [0.0; 6]);
    assert!((zero.translation.vector - Vector3::new(-0.050, 0.0, 1.080)).norm() < 1e-9);
    let home = flange(&r, [0.0, 0.0, 90.0 * DEG, 0.0, 90.0 * DEG, 0.0]);
    assert!((home.translation.vector - Vector3::new(0.335, 0.0, 0.625)).norm() < 1e-9);
    let z = home.rotation * Vector3::z();
    assert!(
        (z - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9,
        "flange points down"
    );
    let tcp = r.tcp_pose(&Joints::from([0.0, 0.0, 90.0 * DEG, 0.0, 90.0 * DEG, 0.0]));
    assert!((tcp.translation.vector - Vector3::new(0.335, 0.0, 0.525)).norm() < 1e-9);
    assert_eq!(r.joints[2].lower_rad, 0.0);
    assert_eq!(r.joints[5].acceleration_rad_s2, Some(282.6));
}

#[test]
fn the_compiled_chain_agrees_with_k() {
    let r = Robot::bundled().expect("loads");
    let urdf = urdf_rs::read_from_string(BUNDLED_URDF).expect("parses");
    let chain = k::Chain::<f64>::from(&urdf);
    for q in [
        [0.1, -0.4, 1.2, 0.7, -0.9, 2.0],
        [-2.0, 1.0, 0.3, -3.0, 1.9, -5.0],
        [0.0; 6],
    ] {
        chain.set_joint_positions(&q).expect("within limits");
        chain.update_transforms();
        for link in &r.links {
            let ours = r.link_pose(
                &Joints::from(q),
                r.links.iter().position(|l| l == link).expect("link"),
            );
            let theirs = chain
                .find_link(&link.name)
                .and_then(|n| n.world_transform())
                .expect("k has the link");
            let d = (ours.translation.vector
                - Vector3::new(
                    theirs.translation.x,
                    theirs.translation.y,
                    theirs.translation.z,
                ))
            .norm();
            assert!(d < 1e-12, "{}: {d}", link.name);
            let (qa, qb) = (ours.rotation, theirs.rotation);
            let dot = (qa.w * qb.w + qa.i * qb.i + qa.j * qb.j + qa.k * qb.k).abs();
            assert!((1.0 - dot) < 1e-12, "{}", link.name);
        }
    }
}

#[test]
fn the_jacobian_matches_finite_differences() {
    let r = Robot::bundled().expect("loads");
    let q = Joints::from([0.3, -0.2, 1.1, 0.4, 0.8, -0.6]);
    let (tcp, jac) = r.jacobian(&q);
    let h = 1e-7;
    for j in 0..6 {
        let mut qp = q;
        qp[j] += h;
        let moved = r.tcp_pose(&qp);
        let v = (moved.translation.vector - tcp.translation.vector) / h;
        let w = (moved.rotation * tcp.rotation.inverse()).scaled_axis() / h;
        assert!(
            (v - jac.fixed_view::<3, 1>(0, j)).norm() < 1e-5,
            "joint {j} linear"
        );
        assert!(
            (w - jac.fixed_view::<3, 1>(3, j)).norm() < 1e-5,
            "joint {j} angular"
        );
    }
}

fn long_chain(links: usize) -> String {
    let mut s = String::from("<robot name=\"long\">");
    for i in 0..links {
        s += &format!("<link name=\"l{i}\"/>");
    }
    for i in 1..links {
        let kind = if i + 6 >= links {
            "continuous"
        } else {
            "fixed"
        };
        s += &format!(
            "<joint name=\"j{i}\" type=\"{kind}\"><parent link=\"l{}\"/><child link=\"l{i}\"/><axis xyz=\"0 0 1\"/><limit velocity=\"1\" effort=\"0\"/></joint>",
            i - 1
        );
    }
    s + "</robot>"
}

#[test]
fn a_side_file_base_link_below_a_world_root_is_the_planning_frame() {
    // A cell: `world`, the arm's base 0.5 m up on a pedestal that hangs off `world`.
    let urdf = BUNDLED_URDF.replace(
        "</robot>",
        "  <link name=\"world\"/>\n  <link name=\"pedestal\"><collision><origin xyz=\"0 0 0.25\"/><geometry><sphere radius=\"0.1\"/></geometry></collision></link>\n  <joint name=\"mount\" type=\"fixed\"><origin xyz=\"0 0 0.5\"/><parent link=\"world\"/><child link=\"base\"/></joint>\n  <joint name=\"stand\" type=\"fixed\"><parent link=\"world\"/><child link=\"pedestal\"/></joint>\n</robot>",
    );
    let side = format!("base_link = \"base\"\n{BUNDLED_SIDE}");
    let r = Robot::from_urdf_str_with_srdf("cell.urdf", &urdf, Some(&side), BUNDLED_SRDF)
        .expect("loads");
    let bundled = Robot::bundled().expect("bundled");
    let q = Joints::from([0.3, -0.2, 1.1, 0.4, 0.8, -0.6]);
    assert!(
        (r.tcp_pose(&q).translation.vector - bundled.tcp_pose(&q).translation.vector).norm()
            < 1e-12
    );
    // The pedestal stands with the base, 0.5 m below it.
    let pedestal = r
        .links
        .iter()
        .find(|l| l.name == "pedestal")
        .expect("pedestal");
    assert_eq!(pedestal.frame, 0);
    assert_eq!(
        pedestal.shapes,
        vec![Shape::Sphere {
            center: Point3::new(0.0, 0.0, -0.25),
            radius_m: 0.1
        }]
    );
    // Without the side file's base, the root `world` is the frame.
    let side = BUNDLED_SIDE.to_owned();
    let w = Robot::from_urdf_str_with_srdf("cell.urdf", &urdf, Some(&side), BUNDLED_SRDF)
        .expect("loads");
    assert!(
        (w.tcp_pose(&q).translation.vector.z - bundled.tcp_pose(&q).translation.vector.z - 0.5)
            .abs()
            < 1e-12
    );
    // A base that is not on the way to the tool is refused.
    let bad = format!("base_link = \"pedestal\"\n{BUNDLED_SIDE}");
    let e = Robot::from_urdf_str_with_srdf("cell.urdf", &urdf, Some(&bad), BUNDLED_SRDF)
        .expect_err("off the chain");
    assert!(e.to_string().contains("base_link"), "{e}");
}

#[test]
fn a_body_without_collision_geometry_is_an_error_or_a_visible_warning() {
    // The wrist drawn (a visual) but given no collision element: it would go unchecked.
    let urdf = BUNDLED_URDF.replace(
        "<link name=\"wrist\">\n    <collision>\n      <origin xyz=\"0 0 0.02\" rpy=\"0 0 0\"/>\n      <geometry><cylinder radius=\"0.05\" length=\"0.08\"/></geometry>\n    </collision>",
        "<link name=\"wrist\">\n    <visual><geometry><sphere radius=\"0.05\"/></geometry></visual>",
    );
    assert_ne!(
        urdf, BUNDLED_URDF,
        "the wrist's collision element was replaced"
    );
    let e = Robot::from_urdf_str_with_srdf("t.urdf", &urdf, Some(BUNDLED_SIDE), BUNDLED_SRDF)
        .expect_err("unchecked body");
    let msg = e.to_string();
    assert!(
        msg.contains("link `wrist`") && msg.contains("no <collision>"),
        "{msg}"
    );
    let allowed = LoadOptions {
        allow_missing_geometry: true,
        ..LoadOptions::default()
    };
    let r = urdf::from_str_embedded(
        "t.urdf",
        &urdf,
        Some(BUNDLED_SIDE),
        None,
        &allowed,
        Some(BUNDLED_SRDF),
    )
    .expect("allowed");
    assert!(
        r.warnings.iter().any(|w| w.contains("link `wrist`")),
        "{:?}",
        r.warnings
    );
    // A pure frame (no visual, no mass, no collision) needs no geometry: the bundled
    // arm has none, and UR's `tool0` loads (tests/it/real_robots.rs).
}

#[test]
fn an_absurd_tool_radius_is_refused_with_the_unit_hint() {
    let side = BUNDLED_SIDE.replace("radius = 0.02", "radius = 30");
    let e = Robot::from_urdf_str_with_srdf("t.urdf", BUNDLED_URDF, Some(&side), BUNDLED_SRDF)
        .expect_err("30 m tool");
    let msg = e.to_string();
    assert!(
        msg.contains("tool.radius") && msg.contains("metres"),
        "{msg}"
    );
}

#[test]
fn unsupported_urdfs_say_why() {
    let cases = [
        (BUNDLED_URDF.replace("type=\"revolute\"", "type=\"prismatic\""), "prismatic"),
        (
            BUNDLED_URDF.replace(
                "</robot>",
                "<xacro:macro name=\"m\" params=\"\"/></robot>",
            ),
            "contains xacro elements",
        ),
        (
            BUNDLED_URDF.replace(
                "<child link=\"tool\"/>",
                "<child link=\"tool\"/>\n    <mimic joint=\"J1\"/>",
            ),
            "mimic",
        ),
        (
            BUNDLED_URDF.replace(
                "</robot>",
                "  <link name=\"finger\"/>\n  <joint name=\"grip\" type=\"revolute\"><parent link=\"wrist\"/><child link=\"finger\"/><axis xyz=\"0 0 1\"/><limit lower=\"0\" upper=\"1\" velocity=\"1\" effort=\"0\"/></joint>\n</robot>",
            ),
            "joint `grip` (revolute) is movable but off the chain",
        ),
        ("<robot name=\"x\"><link name=\"a\"/></robot>".to_owned(), "0 movable joints"),
        (long_chain(40), "at most 31"),
        ("not xml at all".to_owned(), "not a valid URDF"),
    ];
    // `xmlns:xacro` alone is an expanded file; a fixed side branch is not part of the chain,
    // but its shapes move with its parent.
    let expanded = BUNDLED_URDF.replace(
        "<robot name=\"melfa-rv4fl\">",
        "<robot name=\"x\" xmlns:xacro=\"http://www.ros.org/wiki/xacro\">",
    );
    assert!(
        Robot::from_urdf_str_with_srdf("t.urdf", &expanded, Some(BUNDLED_SIDE), BUNDLED_SRDF)
            .is_ok()
    );
    let branched = BUNDLED_URDF.replace(
        "</robot>",
        "  <link name=\"camera\"><collision><origin xyz=\"0.1 0 0\"/><geometry><sphere radius=\"0.03\"/></geometry></collision></link>\n  <joint name=\"bracket\" type=\"fixed\"><origin xyz=\"0 0 0.05\"/><parent link=\"wrist\"/><child link=\"camera\"/></joint>\n</robot>",
    );
    let r = Robot::from_urdf_str_with_srdf("t.urdf", &branched, Some(BUNDLED_SIDE), BUNDLED_SRDF)
        .expect("side branch");
    assert_eq!(r.links[r.tcp_link].name, "tool");
    let camera = r.links.iter().find(|l| l.name == "camera").expect("camera");
    let wrist = r.links.iter().find(|l| l.name == "wrist").expect("wrist");
    assert_eq!(camera.frame, wrist.frame);
    assert_eq!(camera.attached_to.as_deref(), Some("wrist"));
    assert_eq!(
        camera.shapes,
        vec![Shape::Sphere {
            center: Point3::new(0.1, 0.0, 0.05),
            radius_m: 0.03
        }]
    );
    for (text, needle) in cases {
        let e = Robot::from_urdf_str("t.urdf", &text, None).expect_err(needle);
        let msg = e.to_string();
        assert!(msg.starts_with("t.urdf"), "{msg}");
        assert!(msg.contains(needle), "`{needle}` not in {msg}");
    }
}
