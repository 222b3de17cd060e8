//! The body that carries the tip: what the point planners ask about the rest of the agent.
//!
//! The paper plans a point. An arm's tool tip is that point, but the links behind it are the
//! agent too, so SDS takes an optional [`Body`] (in [`super::PlanContext::body`]) and asks it
//! three things, none of which needs them to know what a joint is:
//!
//! - **where the body is** with its tip at a point, reached from a nearby posture (for an arm:
//!   inverse kinematics warm-started from that posture, [`Body::place`]);
//! - **its probe capsules** there ([`Body::probes`]): SDS sums its penalty neurons (eqs. 1–3)
//!   over them as it does over the tip, so the global path is shaped by every link
//!   ([`super::sds`]);
//! - **its exact clearance** there from the obstacles at a given time ([`Body::clearance`]):
//!   SDS's key nodes keep the body, sampled along each shortcut, as clear as at the nodes the
//!   shortcut replaces.
//!
//! **The dynamic window** uses the body through its guard ([`super::guard`]): with moving
//! obstacles, the window's choices are screened and, where a link could be reached, certified
//! by placing the body along the candidates' predicted tip positions; candidates that bring a
//! link into a moving obstacle are passed over. What the window does *not* do is put the
//! body's clearance into every candidate's `dist` term — a measured decision. Three ways were
//! built and run on the random arm suite (`armplan bench --random-arm 300 --seed 1`), each
//! against the same suite without them: (1) every candidate's body motion over its stopping
//! steps certified exactly, best first, the search stopped by the upper bound of the tip's
//! score, the margin kept against all obstacles; (2) the same, rejecting only contact and
//! falling back to the least bad candidate; (3) a first-order model of the body's clearance in
//! the tip's position and in time at every predicted point of every candidate. None planned
//! more requests in Cartesian space; each cost 2–5 ms more per request, and (1) stalled where
//! the arm pressed against the margin of a static obstacle (a 6-DOF arm with its tool
//! orientation held has no self-motion: only the tip can move it away, and the window's best
//! candidates all lead in). The guard keeps to moving obstacles, to the best-scored candidates
//! and to what the arm has now, which avoids all three costs.
//!
//! A posture is opaque to the planners: [`MAX_BODY_JOINTS`] numbers, of which the body uses
//! as many as it has joints.

use std::fmt::Debug;

use nalgebra::{Point3, Vector3};

use crate::geometry::Scene;

/// Most joints a [`Posture`] holds.
pub const MAX_BODY_JOINTS: usize = 8;

/// A configuration of the body (for an arm: joint positions, rad; unused entries 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Posture(pub [f64; MAX_BODY_JOINTS]);

/// One probe capsule of the body: the ends of its axis and its radius (m, world frame).
pub type Probe = (Point3<f64>, Point3<f64>, f64);

/// A probe's axis ends' velocities under each of three posture changes ([`Body::probe_rates`]):
/// `[k][0]` the first end's under change `k`, `[k][1]` the second's.
pub type ProbeRates = [[Vector3<f64>; 2]; 3];

/// The body behind the tip (module docs). Implemented by the arm-motion pipeline for a robot
/// (`crate::motion::ArmBody`).
pub trait Body: Debug + Send + Sync {
    /// The posture at the problem's start.
    fn start(&self) -> Posture;

    /// The posture with the tip at `tip` (m), reached from the nearby posture `from`; `None`
    /// when the tip cannot be placed there from `from` (out of reach, or only by a jump).
    fn place(&self, tip: &Point3<f64>, from: &Posture) -> Option<Posture>;

    /// The posture's rates along the tip's three axes: `rates[k]` is the change of posture
    /// that moves the tip by 1 m along axis `k` (x, y, z) to first order, the body's other
    /// constraints held (for an arm: the Jacobian's inverse, the tool orientation kept).
    /// `None` at a singularity. SDS predicts its candidates' postures with them and solves
    /// exactly ([`Body::place`]) only where a node moves.
    fn tip_rates(&self, posture: &Posture) -> Option<[Posture; 3]>;

    /// The probe capsules (axis ends, radius; m, world frame; a sphere has equal ends)
    /// covering the parts of the body that move, at `posture`, into `out` (cleared first).
    fn probes(&self, posture: &Posture, out: &mut Vec<Probe>);

    /// How the probes of [`Body::probes`] at `posture` move, to first order, along each of
    /// the posture changes `rates` (per unit of each): for probe `i` with `near[i]`, `out[i][k]`
    /// is the velocity of its two axis ends under `rates[k]` (m per unit); entries of probes
    /// not near are left as they are. `out` is resized to the probe count. SDS prices its
    /// candidate moves with it ([`super::sds`]) instead of posing the body at each of them.
    fn probe_rates(
        &self,
        posture: &Posture,
        rates: &[Posture; 3],
        near: &[bool],
        out: &mut Vec<ProbeRates>,
    );
    /// The whole body's signed clearance (m, negative inside) from the obstacles of `scene`
    /// at `t_s` and from the floor, with the body's exact geometry.
    fn clearance(&self, posture: &Posture, scene: &Scene, t_s: f64) -> f64;

    /// [`Body::clearance`], or `cap_m` where it is more (a body may answer faster: what is
    /// farther than `cap_m` need not be measured).
    fn clearance_capped(&self, posture: &Posture, scene: &Scene, t_s: f64, cap_m: f64) -> f64 {
        self.clearance(posture, scene, t_s).min(cap_m)
    }

    /// An upper bound (m) on how far any point of the body moves on the motion from `a` to
    /// `b` that the body's own checks interpolate.
    fn travel_bound_m(&self, a: &Posture, b: &Posture) -> f64;

    /// The clearance (m) every posture must keep ([`Body::clearance`] above it).
    fn margin_m(&self) -> f64;

    /// The obstacles the body must keep clear of, with their true radii. A problem planned for
    /// the tip may hold other shapes (the arm's distal links turned into obstacles for the tip,
    /// [`crate::robot::distal`]): the body's own terms use these.
    fn scene(&self) -> &Scene;
}

/// A body for tests that is not an arm.
#[cfg(test)]
pub(crate) mod testing {
    use nalgebra::{Point3, Vector3};

    use super::{Body, MAX_BODY_JOINTS, Posture, Probe, ProbeRates};
    use crate::geometry::Scene;

    /// A rod of length [`Rod::LENGTH_M`] and radius [`Rod::RADIUS_M`] hanging straight below
    /// the tip: its posture is the tip's position.
    #[derive(Debug, Clone)]
    pub struct Rod {
        pub scene: Scene,
        pub start: Point3<f64>,
    }

    impl Rod {
        pub const LENGTH_M: f64 = 1.5;
        pub const RADIUS_M: f64 = 0.05;

        pub fn new(scene: Scene, start: Point3<f64>) -> Self {
            Self { scene, start }
        }

        pub fn at(tip: &Point3<f64>) -> Posture {
            let mut p = Posture([0.0; MAX_BODY_JOINTS]);
            p.0[..3].copy_from_slice(tip.coords.as_slice());
            p
        }

        pub fn ends(p: &Posture) -> (Point3<f64>, Point3<f64>) {
            let tip = Point3::new(p.0[0], p.0[1], p.0[2]);
            (tip, tip - Vector3::new(0.0, 0.0, Self::LENGTH_M))
        }
    }

    impl Body for Rod {
        fn start(&self) -> Posture {
            Self::at(&self.start)
        }
        fn place(&self, tip: &Point3<f64>, _: &Posture) -> Option<Posture> {
            Some(Self::at(tip))
        }
        fn tip_rates(&self, _: &Posture) -> Option<[Posture; 3]> {
            let unit = |k: usize| {
                let mut p = Posture([0.0; MAX_BODY_JOINTS]);
                p.0[k] = 1.0;
                p
            };
            Some([unit(0), unit(1), unit(2)])
        }
        fn probes(&self, posture: &Posture, out: &mut Vec<Probe>) {
            let (a, b) = Self::ends(posture);
            out.clear();
            out.push((a, b, Self::RADIUS_M));
        }
        fn probe_rates(
            &self,
            _: &Posture,
            rates: &[Posture; 3],
            _: &[bool],
            out: &mut Vec<ProbeRates>,
        ) {
            // Both ends move with the tip, which is the posture.
            let v = |k: usize| Vector3::new(rates[k].0[0], rates[k].0[1], rates[k].0[2]);
            out.clear();
            out.push([[v(0), v(0)], [v(1), v(1)], [v(2), v(2)]]);
        }
        fn clearance(&self, posture: &Posture, scene: &Scene, t_s: f64) -> f64 {
            let (a, b) = Self::ends(posture);
            scene.segment_clearance(&a, &b, t_s).distance_m - Self::RADIUS_M
        }
        fn travel_bound_m(&self, a: &Posture, b: &Posture) -> f64 {
            (Self::ends(a).0 - Self::ends(b).0).norm()
        }
        fn margin_m(&self) -> f64 {
            0.0
        }
        fn scene(&self) -> &Scene {
            &self.scene
        }
    }
}
