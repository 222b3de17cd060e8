//! The web viewer in a real headless Chromium, served by a real `armplan serve`: plan
//! `arm-paper` from the form, play it back, plan a MoveIt request pasted in it, run a live
//! online session over its WebSocket, and
//! check the 3D canvas, the four plots, the
//! JavaScript error log and a failing request's message. Saves a screenshot
//! (`target/tmp/viewer.png`).
//!
//! Chromium comes from Debian's `chromium` package (`.ci/run` installs it); `ARMPLAN_CHROMIUM`
//! names another binary. Without one the test fails — unless `ARMPLAN_SKIP_BROWSER=1` says to
//! skip it on purpose.

use std::io::BufRead;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

fn chromium() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("ARMPLAN_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    ["chromium", "chromium-browser", "google-chrome"]
        .iter()
        .flat_map(|name| {
            std::env::var_os("PATH")
                .map(|paths| {
                    std::env::split_paths(&paths)
                        .map(|d| d.join(name))
                        .collect::<Vec<_>>()
                })
                .unwrap_or_default()
        })
        .find(|p| p.is_file())
}

/// `armplan serve` on a free port, its log drained so that it never blocks on a full pipe.
fn server() -> (crate::Server, String) {
    let path = |p: &str| crate::fixture(p).display().to_string();
    let (child, addr, log) = crate::spawn_server_with(&[
        "--robot",
        &path("ur5e/ur5e.urdf"),
        "--package-path",
        &path("ur5e/packages"),
        "--robot",
        &path("panda/panda.urdf"),
        "--package-path",
        &path("panda/packages"),
    ]);
    std::thread::spawn(move || for _ in log.lines() {});
    (child, addr)
}

/// Runs Chromium headless on `url` with `extra` flags, killing it after two minutes.
fn headless(chromium: &PathBuf, url: &str, extra: &[&str]) -> String {
    let mut child = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--hide-scrollbars",
            "--window-size=1640,1000",
            "--virtual-time-budget=60000",
        ])
        .args(extra)
        .arg(url)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromium starts");
    let mut out = child.stdout.take().expect("stdout");
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut out, &mut s).map(|_| s)
    });
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            assert!(status.success(), "chromium failed: {status:?}");
            break;
        }
        if started.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("chromium did not finish within 2 minutes");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    reader.join().expect("reader").expect("stdout")
}

fn unescape(s: &str) -> String {
    s.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&amp;", "&")
}

#[test]
fn the_viewer_plans_plays_back_and_shows_failures_in_headless_chromium() {
    let Some(chromium) = chromium() else {
        if std::env::var("ARMPLAN_SKIP_BROWSER").as_deref() == Ok("1") {
            eprintln!("skipped on purpose: ARMPLAN_SKIP_BROWSER=1");
            return;
        }
        // CI sets ARMPLAN_REQUIRE_BROWSER=1 (and installs Chromium): there a missing browser
        // fails; on a machine with only the Rust toolchain the test says it did not run.
        assert!(
            std::env::var("ARMPLAN_REQUIRE_BROWSER").as_deref() != Ok("1"),
            "no Chromium: install Debian's `chromium` (.ci/run does) or set ARMPLAN_CHROMIUM"
        );
        eprintln!("skipped: no Chromium (CI requires it; set ARMPLAN_CHROMIUM to point at one)");
        return;
    };
    let (mut server, addr) = server();
    // The live session steps over HTTP here: headless Chromium's virtual time waits for
    // fetches, not for WebSocket messages (the WebSocket is tested in `sessions`).
    let url = format!("http://{addr}/?selftest=1&mesh_robot=ur5e,panda&live_transport=http");
    let dom = headless(&chromium, &url, &["--dump-dom"]);
    let start = dom
        .find("<pre id=\"selftest-result\"")
        .unwrap_or_else(|| panic!("the page has its result element: {dom}"));
    let body = &dom[start..];
    let open = body.find('>').expect("tag end") + 1;
    let close = body.find("</pre>").expect("closing tag");
    let text = unescape(&body[open..close]);
    let r: Value = serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("the self-test finished ({e}): `{text}`"));

    assert_eq!(r["ok"], true, "{r}");
    assert_eq!(
        r["errors"],
        serde_json::json!([]),
        "no JavaScript error: {r}"
    );
    assert_eq!(r["planned"], true, "{r}");
    assert!(
        r["played_to_s"].as_f64().expect("time") > 1.0,
        "played back: {r}"
    );
    // The 3D canvas is not blank: the arm (7 cylinders, the elbow's sphere and the tool's
    // ball), the spheres and the paths drawn.
    assert!(r["canvas_pixels"].as_u64().expect("pixels") > 5000, "{r}");
    assert!(
        r["drawn"]["cylinders"].as_u64().expect("cylinders") >= 7,
        "{r}"
    );
    assert!(r["drawn"]["spheres"].as_u64().expect("spheres") >= 3, "{r}");
    assert!(
        r["drawn"]["segments"].as_u64().expect("segments") > 10,
        "{r}"
    );
    for plot in [
        "plot-weights",
        "plot-speed",
        "plot-clearance",
        "plot-energy",
    ] {
        assert!(
            r["plots"][plot].as_u64().unwrap_or(0) > 2,
            "{plot} has data: {r}"
        );
    }
    // The cell's two boxes and cylinder are drawn from their triangles (12, 12 and 96), the
    // arm's cylinders beside them.
    assert_eq!(r["cell"]["planned"], true, "{r}");
    assert_eq!(
        r["cell"]["shapes"],
        serde_json::json!(["box", "cylinder", "box"]),
        "{r}"
    );
    assert!(
        r["cell"]["drawn"]["triangles"].as_u64().unwrap_or(0) >= 12 + 12 + 96,
        "{r}"
    );
    // A MoveIt request pasted in the form: planned by POST /v1/moveit/plan, its primitives
    // and mesh drawn from their triangles (12, 96 and 4).
    assert_eq!(r["moveit"]["planned"], true, "{r}");
    assert!(
        r["moveit"]["message"]
            .as_str()
            .is_some_and(|m| m.contains("error_code 1")),
        "{r}"
    );
    assert_eq!(
        r["moveit"]["shapes"],
        serde_json::json!(["box", "cylinder", "mesh"]),
        "{r}"
    );
    assert!(
        r["moveit"]["drawn"]["triangles"].as_u64().unwrap_or(0) >= 12 + 96 + 4,
        "{r}"
    );
    assert_eq!(r["failure_shown"], true, "{r}");
    let message = r["failure_message"].as_str().expect("message");
    assert!(message.contains("GOAL_IN_COLLISION"), "{message}");
    // A live session ran over its WebSocket to the goal, the hidden hand observed and drawn.
    assert_eq!(r["live"]["status"], "arrived", "{r}");
    assert!(r["live"]["commands"].as_u64().unwrap_or(0) > 50, "{r}");
    assert!(
        r["live"]["drawn"]["spheres"].as_u64().unwrap_or(0) >= 1,
        "{r}"
    );
    // The UR5e and the seven-joint Panda, mesh robots, plan and are drawn from their hulls'
    // triangles.
    for (robot, joints) in [("ur5e", 6), ("panda", 7)] {
        let m = &r["mesh_robots"][robot];
        assert_eq!(m["planned"], true, "{robot}: {r}");
        assert_eq!(m["joints"], joints, "{robot}: {r}");
        assert!(
            m["drawn"]["triangles"].as_u64().unwrap_or(0) > 1000,
            "{robot}: {r}"
        );
    }

    // The screenshot, kept as an artifact.
    let shot = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("viewer.png");
    let _ = std::fs::remove_file(&shot);
    headless(
        &chromium,
        &url,
        &[&format!("--screenshot={}", shot.display())],
    );
    let png = std::fs::read(&shot).expect("screenshot written");
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 20_000,
        "{} bytes",
        png.len()
    );
    eprintln!("viewer screenshot: {}", shot.display());

    let _ = server.kill();
    let _ = server.wait();
}
