//! The self-collision matrix: which pairs of links are checked against each other.
//!
//! Links connected only by fixed joints are one rigid body and never checked against each
//! other; bodies on either side of one movable joint are **adjacent** (their shapes meet at
//! the joint by design) and not checked either. Every other pair of links with shapes is
//! checked, unless allowed to touch:
//!
//! - by an SRDF's `<disable_collisions link1 link2/>` (MoveIt's allowed-collision matrix;
//!   `--srdf PATH` or the side file's `[collision] srdf`), or, without one,
//! - by seeded sampling at load, as MoveIt's Setup Assistant does: [`SAMPLES`] configurations
//!   uniform within the joint limits (continuous joints and wider ranges within ±π, which
//!   covers every pose); a pair in contact in **every** sample cannot be told apart from its
//!   geometry's overlap (`always`), a pair in contact at the home configuration is modelled
//!   overlapping (`default`), and a pair that stays farther than [`NEVER_CLEARANCE_M`] apart
//!   in every sample is left out as `never` — stricter than the Setup Assistant, which leaves
//!   out every pair it never saw touch: a pair that came close stays checked.
//!
//! The sampled matrix is a pure function of the robot's chain, limits and shapes; it is cached
//! on disk beside the mesh cache ([`super::mesh`]) under a key of those.

use rand::SeedableRng;

use super::{MAX_FRAMES, Robot};
use nalgebra::Isometry3;

/// Configurations sampled to compute the matrix.
pub const SAMPLES: usize = 2000;

/// A pair that never comes closer than this in the samples is not checked (m).
pub const NEVER_CLEARANCE_M: f64 = 0.05;

/// Why a pair of links is not checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Allowed {
    /// One rigid body (fixed joints only between them).
    SameBody,
    /// On either side of one movable joint.
    Adjacent,
    /// In contact in every sample.
    Always,
    /// In contact at the home configuration.
    Default,
    /// Never within [`NEVER_CLEARANCE_M`] in the samples.
    Never,
    /// Listed in the SRDF.
    Srdf,
    /// Allowed by a request's planning scene (MoveIt's allowed collision matrix).
    Scene,
}

/// Where the matrix came from.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum Source {
    /// Not computed (a robot being built).
    #[default]
    None,
    /// An SRDF file.
    Srdf(String),
    /// Seeded sampling ([`SAMPLES`] configurations).
    Sampled { samples: usize, cached: bool },
}

/// The pairs checked and the pairs allowed (link indices, `a < b`, links with shapes only).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Matrix {
    pub checked: Vec<(usize, usize)>,
    pub allowed: Vec<(usize, usize, Allowed)>,
    pub source: Source,
}

/// Link pairs with shapes on both sides, and whether structure alone allows them.
fn candidate_pairs(robot: &Robot) -> Vec<(usize, usize, Option<Allowed>)> {
    let with_shapes: Vec<usize> = (0..robot.links.len())
        .filter(|&l| !robot.links[l].shapes.is_empty())
        .collect();
    let mut out = Vec::new();
    for (i, &a) in with_shapes.iter().enumerate() {
        for &b in &with_shapes[i + 1..] {
            let ba = robot.body_of_frame(robot.links[a].frame);
            let bb = robot.body_of_frame(robot.links[b].frame);
            let structural = match ba.abs_diff(bb) {
                0 => Some(Allowed::SameBody),
                1 => Some(Allowed::Adjacent),
                _ => None,
            };
            out.push((a.min(b), a.max(b), structural));
        }
    }
    out
}

impl Matrix {
    /// The checked pairs by link name.
    pub fn checked_names<'a>(&self, robot: &'a Robot) -> Vec<(&'a str, &'a str)> {
        let name = |l: usize| robot.links[l].name.as_str();
        self.checked
            .iter()
            .map(|&(a, b)| (name(a), name(b)))
            .collect()
    }

    /// This matrix with the link pairs `pairs` (`a < b`) allowed too ([`Allowed::Scene`]):
    /// those of them it checks are no longer checked.
    pub fn allowing(&self, pairs: &[(usize, usize)]) -> Matrix {
        let mut m = self.clone();
        m.checked.retain(|p| !pairs.contains(p));
        for p in self.checked.iter().filter(|p| pairs.contains(p)) {
            m.allowed.push((p.0, p.1, Allowed::Scene));
        }
        m
    }

    /// The matrix from an SRDF's `disable_collisions`; also returns the link names it gave
    /// that the robot does not have.
    ///
    /// # Errors
    /// The SRDF is not XML, or an element lacks `link1` / `link2`.
    pub fn from_srdf(robot: &Robot, text: &str) -> Result<(Matrix, Vec<String>), String> {
        let doc = roxmltree::Document::parse(text).map_err(|e| format!("not valid XML: {e}"))?;
        let index = |name: &str| robot.links.iter().position(|l| l.name == name);
        let mut disabled = Vec::new();
        let mut unknown = Vec::new();
        for node in doc
            .descendants()
            .filter(|n| n.has_tag_name("disable_collisions"))
        {
            let (Some(l1), Some(l2)) = (node.attribute("link1"), node.attribute("link2")) else {
                return Err("a <disable_collisions> element needs link1 and link2".into());
            };
            match (index(l1), index(l2)) {
                (Some(a), Some(b)) => disabled.push((a.min(b), a.max(b))),
                (a, b) => {
                    for (found, name) in [(a, l1), (b, l2)] {
                        if found.is_none() && !unknown.iter().any(|u| u == name) {
                            unknown.push(name.to_owned());
                        }
                    }
                }
            }
        }
        let mut m = Matrix {
            source: Source::Srdf(String::new()),
            ..Matrix::default()
        };
        for (a, b, structural) in candidate_pairs(robot) {
            match structural {
                Some(why) => m.allowed.push((a, b, why)),
                None if disabled.contains(&(a, b)) => m.allowed.push((a, b, Allowed::Srdf)),
                None => m.checked.push((a, b)),
            }
        }
        Ok((m, unknown))
    }

    /// The matrix by seeded sampling (module docs), from the disk cache when it has it.
    pub fn sampled(robot: &Robot) -> Matrix {
        let pairs = candidate_pairs(robot);
        let key = cache_key(robot);
        if let Some(m) = read_cache(&key, &pairs) {
            return m;
        }
        let open: Vec<(usize, usize)> = pairs
            .iter()
            .filter(|p| p.2.is_none())
            .map(|p| (p.0, p.1))
            .collect();
        let shapes = &robot.collision;
        let n = robot.frame_count();
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        robot.frames(&robot.home(), &mut frames[..n]);
        let at_home: Vec<bool> = open
            .iter()
            .map(|&(a, b)| shapes.pair_distance(&frames[..n], a, b) <= 0.0)
            .collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5e1f);
        let mut hits = vec![0usize; open.len()];
        let mut closest = vec![f64::INFINITY; open.len()];
        for _ in 0..SAMPLES {
            let q = robot.random_configuration(&mut rng);
            robot.frames(&q, &mut frames[..n]);
            for (k, &(a, b)) in open.iter().enumerate() {
                // Exact only below the "never" clearance: farther is all the matrix needs.
                let d = shapes.pair_distance_below(&frames[..n], a, b, NEVER_CLEARANCE_M + 1e-9);
                if d <= 0.0 {
                    hits[k] += 1;
                }
                closest[k] = closest[k].min(d);
            }
        }
        let mut m = Matrix {
            source: Source::Sampled {
                samples: SAMPLES,
                cached: false,
            },
            ..Matrix::default()
        };
        for (a, b, structural) in &pairs {
            if let Some(why) = structural {
                m.allowed.push((*a, *b, *why));
            }
        }
        for (k, &(a, b)) in open.iter().enumerate() {
            let why = if hits[k] == SAMPLES {
                Some(Allowed::Always)
            } else if at_home[k] {
                Some(Allowed::Default)
            } else if closest[k] > NEVER_CLEARANCE_M {
                Some(Allowed::Never)
            } else {
                None
            };
            match why {
                Some(w) => m.allowed.push((a, b, w)),
                None => m.checked.push((a, b)),
            }
        }
        write_cache(&key, &m);
        m
    }
}

/// A content key of everything the sampled matrix depends on.
fn cache_key(robot: &Robot) -> String {
    let text = format!(
        "v1 {SAMPLES} {NEVER_CLEARANCE_M} {:?} {:?} {:?} {:?}",
        robot.chain(),
        robot.joints,
        robot.home_rad,
        robot.links
    );
    format!("acm-{}.json", super::mesh::content_key(text.as_bytes()))
}

#[derive(serde::Serialize, serde::Deserialize)]
struct CacheEntry {
    checked: Vec<(usize, usize)>,
    allowed: Vec<(usize, usize, Allowed)>,
}

fn read_cache(key: &str, pairs: &[(usize, usize, Option<Allowed>)]) -> Option<Matrix> {
    let path = super::mesh::cache_dir()?.join(key);
    let e: CacheEntry = serde_json::from_slice(&std::fs::read(path).ok()?).ok()?;
    // Every candidate pair exactly once, or the entry is not ours.
    let mut seen: Vec<(usize, usize)> = e
        .checked
        .iter()
        .copied()
        .chain(e.allowed.iter().map(|p| (p.0, p.1)))
        .collect();
    seen.sort_unstable();
    let mut want: Vec<(usize, usize)> = pairs.iter().map(|p| (p.0, p.1)).collect();
    want.sort_unstable();
    (seen == want).then_some(Matrix {
        checked: e.checked,
        allowed: e.allowed,
        source: Source::Sampled {
            samples: SAMPLES,
            cached: true,
        },
    })
}

fn write_cache(key: &str, m: &Matrix) {
    let Some(dir) = super::mesh::cache_dir() else {
        return;
    };
    let entry = CacheEntry {
        checked: m.checked.clone(),
        allowed: m.allowed.clone(),
    };
    if let Ok(bytes) = serde_json::to_vec(&entry) {
        super::mesh::write_atomically(&dir, key, &bytes);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Robot;

    #[test]
    fn the_bundled_arm_checks_its_distant_links_against_each_other() {
        let r = Robot::bundled().expect("loads");
        let name = |l: usize| r.links[l].name.as_str();
        let checked = r.self_collision.checked_names(&r);
        // The tool can reach back to the base and the shoulder; the upper arm and the wrist
        // come close when the elbow folds.
        for pair in [
            ("base", "tool"),
            ("shoulder", "tool"),
            ("upper_arm", "wrist"),
        ] {
            assert!(checked.contains(&pair), "{pair:?} not in {checked:?}");
        }
        // Neighbours across one joint are never checked.
        assert!(!checked.contains(&("base", "shoulder")));
        assert!(!checked.contains(&("forearm", "wrist")));
        // Sampling is seeded: the same matrix every time. With the URDF's cylinders as
        // cylinders it finds what the SRDF says of two pairs: the upper arm and the forearm
        // overlap at the elbow housing in the home pose, and the J3 limit keeps the elbow
        // away from the shoulder.
        let sampled = Matrix::sampled(&r);
        assert_eq!(Matrix::sampled(&r).checked, sampled.checked);
        let allowed = |pair: (&str, &str), reason: Allowed| {
            sampled
                .allowed
                .iter()
                .any(|&(a, b, why)| (name(a), name(b), why) == (pair.0, pair.1, reason))
        };
        assert!(allowed(("upper_arm", "forearm"), Allowed::Default));
        assert!(allowed(("shoulder", "elbow"), Allowed::Never));
    }

    #[test]
    fn an_srdf_disables_the_pairs_it_lists() {
        let r = Robot::bundled().expect("loads");
        let srdf = r#"<robot name="x"><disable_collisions link1="tool" link2="base" reason="User"/>
            <disable_collisions link1="nope" link2="base"/></robot>"#;
        let (m, unknown) = Matrix::from_srdf(&r, srdf).expect("parses");
        let idx = |n: &str| r.links.iter().position(|l| l.name == n).expect("link");
        let pair = (idx("base").min(idx("tool")), idx("base").max(idx("tool")));
        assert!(!m.checked.contains(&pair));
        assert!(m.allowed.contains(&(pair.0, pair.1, Allowed::Srdf)));
        assert_eq!(unknown, vec!["nope".to_owned()]);
        assert!(Matrix::from_srdf(&r, "<robot").is_err());
    }
}
