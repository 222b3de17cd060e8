//! Certified lower bounds for the self pairs that only two joints move apart, by cells of
//! those two joints' angles.
//!
//! Two links with exactly two revolute joints `u`, `v` between them on the chain (the base
//! and the upper arm across the shoulder's pan and lift; the forearm and the second wrist
//! link) are at a distance that is a function of `(q_u, q_v)` alone, periodic in each. Such a
//! pair is often near in every pose by design (a UR5's upper arm passes its base a few
//! millimetres away at every angle), so a bound that charges the pair's rate for the joints'
//! travel (`Robot::pair_sweep_m`) splits an edge down to a few hundredths of a radian and
//! queries the pair at each split. Here one turn of each joint is cut into
//! [`CELLS_PER_TURN`] intervals; for a cell (a box of `(q_u, q_v)`) the hull of the moved
//! link's pieces at the box's four corners, widened by the arcs' sagitta, holds every
//! placement of them over the box:
//!
//! a point `x` at distance `ρ_v` from `v`'s axis turns, over `v`'s interval of half-width `h`,
//! on an arc within `ρ_v (1 − cos h)` of its chord; the chord's ends then turn about `u`'s axis
//! within `ρ_u (1 − cos h)` of theirs; so `x` stays within `ρ_u (1 − cos h) + ρ_v (1 − cos h)`
//! of the hull of its four corner placements (`ρ_u` bounded over `v`'s whole turn).
//!
//! So the pair's distance over the cell is at least that hull's distance from the other
//! link's pieces, less the sagitta: the cell's bound, quadratic in the cell's size where the
//! rate bound is linear (with 64 cells a turn, a point half a metre from an axis adds 0.6 mm).
//! A pose is bounded by its cell's bound; a joint-space segment by the bounds of every cell
//! its `(q_u, q_v)` line touches — however far the other joints move.
//!
//! A cell's bound is a pure function of the robot and the cell: it is worked out the first
//! time a check asks for it and kept (`OnceLock`, shared by every plan of the loaded robot),
//! so the same request plans the same path whichever plan, thread or order filled the cells.

use std::sync::OnceLock;

use nalgebra::{Isometry3, Point3, Unit, Vector3};

use super::{Joints, MAX_FRAMES, Robot};

/// Cells per joint turn (2π).
pub const CELLS_PER_TURN: usize = 32;

/// Cell bounds are capped here (m): beyond it a pair is as good as apart for the checks that
/// use them (the joint-space checks' exact band is 20 mm, `SELF_EXACT_M`).
pub const CELL_CAP_M: f64 = 0.05;

/// Every cell a segment's line touches is found by cutting the line into steps of at most
/// one cell (each step's box of cells is at most 2 × 2); a line longer than this many cells
/// (impossible within joint limits of a few turns) is not certified.
const MAX_STEPS: f64 = 64.0 * CELLS_PER_TURN as f64;

/// Angles beyond this (rad, either sign) are not placed in a cell: far past any joint's
/// limits, where a cell's index would no longer hold the angle to within the cells' margin.
const MAX_ANGLE_RAD: f64 = 1e3;

/// Whether `q` is an angle the cells place (finite, within [`MAX_ANGLE_RAD`]).
fn within(q: f64) -> bool {
    q.abs() <= MAX_ANGLE_RAD
}

/// What a self pair's distance must stay above: zero and the robot's self margin.
fn self_floor_m(robot: &Robot) -> f64 {
    robot.self_margin_m.max(0.0)
}

/// The cells of one pair of links (`la`'s frame upstream of `lb`'s) and two joints.
pub struct PairTable {
    pub la: usize,
    pub lb: usize,
    fa: usize,
    fb: usize,
    /// The two joints (indices into `q`), `u` upstream of `v`.
    u: usize,
    v: usize,
    /// `v`'s axis in `lb`'s frame (a point on it and its direction).
    v_origin: Point3<f64>,
    v_dir: Unit<Vector3<f64>>,
    /// Distance of `v`'s frame origin from `u`'s axis (m).
    v_from_u_axis_m: f64,
    cells: Box<[OnceLock<f64>]>,
}

impl std::fmt::Debug for PairTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let known = self.cells.iter().filter(|c| c.get().is_some()).count();
        f.debug_struct("PairTable")
            .field("links", &(self.la, self.lb))
            .field("joints", &(self.u, self.v))
            .field("cells_known", &known)
            .finish()
    }
}

/// The tables of every pair of links with shapes two revolute joints apart.
#[derive(Debug, Default)]
pub struct PairCells {
    tables: Vec<PairTable>,
}

impl PartialEq for PairCells {
    fn eq(&self, other: &Self) -> bool {
        self.tables.len() == other.tables.len()
            && self
                .tables
                .iter()
                .zip(&other.tables)
                .all(|(a, b)| (a.la, a.lb, a.u, a.v) == (b.la, b.lb, b.u, b.v))
    }
}

impl PairCells {
    /// The (empty) tables of `robot`'s link pairs with shapes, of different bodies, exactly
    /// two joints apart on the chain.
    pub fn new(robot: &Robot) -> Self {
        let mut tables = Vec::new();
        let with_shapes: Vec<usize> = (0..robot.links.len())
            .filter(|&l| !robot.links[l].shapes.is_empty())
            .collect();
        for (i, &a) in with_shapes.iter().enumerate() {
            for &b in &with_shapes[i + 1..] {
                if let Some(t) = PairTable::new(robot, a, b) {
                    tables.push(t);
                }
            }
        }
        Self { tables }
    }

    /// The table of links `la` and `lb` (either order), if they are two joints apart.
    pub fn table(&self, la: usize, lb: usize) -> Option<&PairTable> {
        self.tables
            .iter()
            .find(|t| (t.la, t.lb) == (la, lb) || (t.la, t.lb) == (lb, la))
    }
}

impl PairTable {
    fn new(robot: &Robot, l1: usize, l2: usize) -> Option<Self> {
        let (f1, f2) = (robot.links[l1].frame, robot.links[l2].frame);
        let ((la, fa), (lb, fb)) = if f1 <= f2 {
            ((l1, f1), (l2, f2))
        } else {
            ((l2, f2), (l1, f1))
        };
        // Segment k's joint moves the frames after k: those between the two frames' joints.
        let joints: Vec<(usize, usize, Unit<Vector3<f64>>)> = robot
            .segments
            .iter()
            .enumerate()
            .filter(|&(k, _)| fa <= k && k < fb)
            .filter_map(|(k, s)| s.axis.map(|(axis, j)| (k, j, axis)))
            .collect();
        let [(ku, u, axis_u), (kv, v, axis_v)] = joints[..] else {
            return None;
        };
        if fb >= MAX_FRAMES || robot.dof() == 0 {
            return None;
        }
        // The fixed placements between the joints' frames and `lb`'s (any configuration).
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        robot.frames(
            &Joints::zeros(robot.dof()),
            &mut frames[..robot.frame_count()],
        );
        let (frame_u, frame_v) = (frames[ku + 1], frames[kv + 1]);
        let v_in_b = frames[fb].inverse() * frame_v;
        let v_in_u = frame_u.inverse() * frame_v;
        let o = v_in_u.translation.vector;
        let v_from_u_axis_m = (o - axis_u.into_inner() * o.dot(&axis_u)).norm();
        Some(Self {
            la,
            lb,
            fa,
            fb,
            u,
            v,
            v_origin: Point3::from(v_in_b.translation.vector),
            v_dir: Unit::new_normalize(v_in_b.rotation * axis_v.into_inner()),
            v_from_u_axis_m,
            cells: (0..CELLS_PER_TURN * CELLS_PER_TURN)
                .map(|_| OnceLock::new())
                .collect(),
        })
    }

    /// The width of a cell (rad).
    fn width_rad() -> f64 {
        std::f64::consts::TAU / CELLS_PER_TURN as f64
    }

    /// The (unwrapped) index of the cell interval holding angle `q`.
    fn index(q: f64) -> i64 {
        ((q + std::f64::consts::PI) / Self::width_rad()).floor() as i64
    }

    /// A lower bound on the pair's distance at `q` (m, at most [`CELL_CAP_M`]).
    pub fn at(&self, robot: &Robot, q: &Joints) -> f64 {
        let (Some(&qu), Some(&qv)) = (q.get(self.u), q.get(self.v)) else {
            return f64::NEG_INFINITY;
        };
        if !(within(qu) && within(qv)) {
            return f64::NEG_INFINITY;
        }
        self.cell(robot, Self::index(qu), Self::index(qv))
    }

    /// [`PairTable::at`] where it keeps the pair apart by the robot's self margin (and more
    /// than zero): what a check may take instead of the pair's exact distance.
    pub fn clear_at(&self, robot: &Robot, q: &Joints) -> Option<f64> {
        Some(self.at(robot, q)).filter(|&m| m > self_floor_m(robot))
    }

    /// [`PairTable::along`] above the robot's self margin (and zero).
    pub fn clear_along(&self, robot: &Robot, a: &Joints, b: &Joints) -> bool {
        self.along(robot, a, b, self_floor_m(robot))
    }

    /// Whether every cell the line from `a` to `b` touches (in `(q_u, q_v)`) is bounded above
    /// `floor_m`: then so is the pair's distance everywhere on the joint-space segment.
    pub fn along(&self, robot: &Robot, a: &Joints, b: &Joints, floor_m: f64) -> bool {
        let (Some(&ua), Some(&va), Some(&ub), Some(&vb)) =
            (a.get(self.u), a.get(self.v), b.get(self.u), b.get(self.v))
        else {
            return false;
        };
        if ![ua, va, ub, vb].into_iter().all(within) {
            return false;
        }
        let steps = ((ub - ua).abs().max((vb - va).abs()) / Self::width_rad())
            .ceil()
            .max(1.0);
        if steps > MAX_STEPS {
            return false;
        }
        let k = steps as usize;
        let at = |i: usize| {
            let t = i as f64 / k as f64;
            (ua + (ub - ua) * t, va + (vb - va) * t)
        };
        let mut from = at(0);
        for i in 1..=k {
            let to = at(i);
            let (u0, u1) = (Self::index(from.0.min(to.0)), Self::index(from.0.max(to.0)));
            let (v0, v1) = (Self::index(from.1.min(to.1)), Self::index(from.1.max(to.1)));
            for iu in u0..=u1 {
                for iv in v0..=v1 {
                    let bound = self.cell(robot, iu, iv);
                    if bound.is_nan() || bound <= floor_m {
                        return false;
                    }
                }
            }
            from = to;
        }
        true
    }

    /// Cell `(iu, iv)`'s bound (indices taken modulo a turn), worked out when first asked.
    fn cell(&self, robot: &Robot, iu: i64, iv: i64) -> f64 {
        let n = CELLS_PER_TURN as i64;
        let (iu, iv) = (iu.rem_euclid(n), iv.rem_euclid(n));
        let slot = (iu * n + iv) as usize;
        *self.cells[slot].get_or_init(|| self.bound(robot, iu, iv))
    }

    /// The bound of the module docs over cell `(iu, iv)`.
    fn bound(&self, robot: &Robot, iu: i64, iv: i64) -> f64 {
        let w = Self::width_rad();
        // A hair wider than the cell, so that rounding at its edges stays inside.
        let h = 0.5 * w * (1.0 + 1e-9);
        let centre = |i: i64| -std::f64::consts::PI + (i as f64 + 0.5) * w;
        let (cu, cv) = (centre(iu), centre(iv));
        let mut q = Joints::zeros(robot.dof());
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        let mut poses = [Isometry3::identity(); 4];
        for (k, (su, sv)) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)]
            .into_iter()
            .enumerate()
        {
            q[self.u] = cu + su * h;
            q[self.v] = cv + sv * h;
            robot.frames_to(&q, &mut frames[..=self.fb]);
            poses[k] = frames[self.fa].inverse() * frames[self.fb];
        }
        let sagitta = 1.0 - h.cos();
        let slack = |c: &Point3<f64>, r: f64| {
            let off = c - self.v_origin;
            let rho_v = (off - self.v_dir.into_inner() * off.dot(&self.v_dir)).norm() + r;
            let rho_u = self.v_from_u_axis_m + off.norm() + r;
            (rho_u + rho_v) * sagitta
        };
        robot
            .collision
            .swept_pair_lower_m(self.la, self.lb, &poses, slack, CELL_CAP_M)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn ur5e() -> Robot {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ur5e");
        Robot::load_with(
            &dir.join("ur5e.urdf"),
            &crate::robot::LoadOptions::with_package_paths(vec![dir.join("packages")]),
        )
        .expect("the fixture loads")
    }

    /// The pair's exact distance at `q` (every other joint where `q` has it).
    fn exact(r: &Robot, t: &PairTable, q: &Joints) -> f64 {
        let mut frames = vec![Isometry3::identity(); r.frame_count()];
        r.frames(q, &mut frames);
        r.collision.pair_distance(&frames, t.la, t.lb)
    }

    fn random_q(r: &Robot, rng: &mut impl Rng) -> Joints {
        Joints::from_fn(r.dof(), |_| rng.random_range(-6.0..6.0))
    }

    /// A cell's bound is below the pair's exact distance at every pose in the cell, whatever
    /// the other joints (sampled, the cell's corners included), and it certifies something:
    /// the vendor's UR5e has pairs two joints apart whose cells are bounded above zero.
    #[test]
    fn a_cells_bound_is_below_the_pairs_distance_everywhere_in_the_cell() {
        let r = ur5e();
        let cells = &r.pair_cells;
        assert!(
            !cells.tables.is_empty(),
            "the UR5e has links two joints apart"
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let w = PairTable::width_rad();
        let mut positive = 0;
        for t in &cells.tables {
            for _ in 0..6 {
                let mut q = random_q(&r, &mut rng);
                let (iu, iv) = (PairTable::index(q[t.u]), PairTable::index(q[t.v]));
                let bound = t.cell(&r, iu, iv);
                assert!(bound <= CELL_CAP_M);
                positive += usize::from(bound > 0.0);
                let lo = |i: i64| -std::f64::consts::PI + i as f64 * w;
                for k in 0..24 {
                    // The corners first, then anywhere in the cell (another turn too).
                    let (fu, fv) = if k < 4 {
                        ((k / 2) as f64, (k % 2) as f64)
                    } else {
                        (rng.random_range(0.0..1.0), rng.random_range(0.0..1.0))
                    };
                    let turn = std::f64::consts::TAU * f64::from(rng.random_range(-1i32..=1));
                    q = random_q(&r, &mut rng);
                    q[t.u] = lo(iu) + fu * w + turn;
                    q[t.v] = lo(iv) + fv * w;
                    let d = exact(&r, t, &q).min(CELL_CAP_M);
                    assert!(
                        d >= bound || bound == f64::NEG_INFINITY,
                        "links {} and {}: {d} m at {q:?}, below the cell's bound {bound} m",
                        t.la,
                        t.lb
                    );
                }
            }
        }
        assert!(positive > 0, "no sampled cell was bounded above zero");
    }

    /// A joint-space segment that `along` certifies keeps the pair apart at every sampled
    /// point of it; and across a pair that touches, it is refused (a segment through a pose
    /// whose exact distance is not positive is never certified).
    #[test]
    fn a_segment_certified_along_its_cells_keeps_the_pair_apart() {
        let r = ur5e();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (mut certified, mut refused) = (0, 0);
        for t in &r.pair_cells.tables {
            for _ in 0..8 {
                let a = random_q(&r, &mut rng);
                let mut b = a;
                // Short and long moves of the pair's joints, the others anywhere.
                let reach = if rng.random_bool(0.5) { 0.3 } else { 2.0 };
                for j in 0..r.dof() {
                    b[j] = a[j] + rng.random_range(-reach..reach);
                }
                let ok = t.along(&r, &a, &b, 0.0);
                let least = (0..=200)
                    .map(|i| {
                        let s = f64::from(i) / 200.0;
                        exact(&r, t, &a.zip_map(&b, |x, y| x + (y - x) * s))
                    })
                    .fold(f64::INFINITY, f64::min);
                if ok {
                    certified += 1;
                    assert!(least > 0.0, "certified, yet {least} m on the segment");
                } else {
                    refused += 1;
                }
            }
        }
        assert!(certified > 0, "nothing certified");
        let _ = refused;
    }

    /// Non-finite joint values and angles far past any limit are bounded by nothing (never a
    /// panic, never certified).
    #[test]
    fn non_finite_angles_are_never_certified() {
        let r = ur5e();
        let t = &r.pair_cells.tables[0];
        let mut q = Joints::zeros(r.dof());
        q[t.u] = f64::NAN;
        assert_eq!(t.at(&r, &q), f64::NEG_INFINITY);
        let b = Joints::zeros(r.dof());
        assert!(!t.along(&r, &q, &b, 0.0));
        q[t.u] = 1e308;
        assert!(!t.along(&r, &q, &b, 0.0));
        assert_eq!(t.at(&r, &q), f64::NEG_INFINITY);
    }
}
