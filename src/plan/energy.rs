//! The obstacle energy network of §2.1 (eqs. 1–3), as design §1 reads it.
//!
//! A point `p` is the input layer. Each sphere obstacle `j` (already inflated by the agent's
//! radius and the safety margin) is one **first-layer** neuron, the dimensionless constraint
//!
//! ```text
//! u_j(p) = 1 − |p − C_j|² / R_j²          (eq. 1 with the typo R_c³ → R_j², made dimensionless)
//! ```
//!
//! positive inside the sphere. A sphere is one inequality (k = 1, σ = 0.5), and its
//! **second-layer** penalty neuron squashes that constraint before the threshold, so that it
//! outputs exactly 0.5 on the surface:
//!
//! ```text
//! o_j(p) = sig((sig(u_j / T) − 0.5) / T),   sig(x) = 1 / (1 + e^−x)        (eq. 2)
//! ```
//!
//! and the **output layer** sums them: `q(p) = Σ_j o_j(p)` (eq. 3).
//!
//! Because `u_j` is dimensionless, the energy field of a scene scaled by any factor is the same
//! field scaled: metres and millimetres give the same energies.
//!
//! # Obstacles that are not spheres (design §1b)
//!
//! A capsule is k = 1 with the distance to its segment in place of `|p − C|`. A box or a
//! cylinder is the paper's **k-input neuron** ([`SolidNeuron`]): one first-layer constraint per
//! face, `u_k(p) = (d_k − n_k·p) / s` (box: k = 6; cylinder: k = 3, its radial constraint
//! `1 − r²/R²` as a sphere's and its two caps as planes), each face pushed out by the
//! obstacle's growth (inflation), and the second layer exactly eq. 2 with threshold `k − 0.5`:
//! `o(p) = sig((Σ_k sig(u_k / T) − (k − 0.5)) / T)` — 0.5 on a face, towards 1 inside.
//! The length scale `s` is half the grown obstacle's inscribed radius, so that the energy's
//! slope at a face (`−1/s` in `u`) is a sphere's of that radius (`−2/R`).
//!
//! Ours, where §1b is silent: (1) beyond an edge or a corner two or three constraints are
//! violated and eq. 2's sum falls to `sig(−1.5/T)` and below, under the far-field floor
//! `sig(−0.5/T)` a sphere keeps everywhere outside: the regions off the corners would be a
//! basin that pulls nodes towards the diagonals, so the output is held at the floor from
//! below. (2) A swept solid (a moving box's sweep, or a box folded with the distal links) has
//! no face list kept: it is a k = 1 neuron on its exact signed clearance `c`, as a sphere of
//! radius `L` (its inscribed radius) whose surface is at `c = 0` — `u = 1 − (c + L)²/L²`, 1
//! deeper than `L`. (3) A body probe (a capsule, [`EnergyNetwork::energy_grown`]) sees every
//! solid through that same k = 1 neuron on its exact segment clearance.
//!
//! # Performance
//!
//! Far from a sphere `sig(u_j / T)` is below `e^−30 ≈ 1e−13`, so `o_j` is within `1e−13` of
//! its far-field floor `sig(−0.5 / T)`. Each neuron stores the squared distance beyond which
//! that holds and returns the floor there without evaluating either exponential (the two
//! exponentials are most of SDS's run time). The floor is a constant, so this changes no
//! comparison between nearby positions by more than `1e−13` per obstacle.
//!
//! From [`TREE_MIN_OBSTACLES`] sphere and capsule neurons on, a bounding-volume hierarchy over
//! each neuron's range (the ball beyond which it is at its floor for the tip and for every
//! probe, `NeuronIndex`) finds the few neurons a point or a probe is in range of; the rest
//! contribute the floor each, counted instead of visited. The sums then add the same terms in
//! another order (equal to the list's within rounding, ~1e−15 relative), minima are the
//! list's exactly. `arm-paper` among 300 extra spheres spent 44 % of its SDS plan in the
//! probes' neurons, one segment distance per obstacle per probe.

use std::sync::Arc;

use nalgebra::{Point3, Vector3};

use crate::geometry::broad::TREE_MIN_OBSTACLES;
use crate::geometry::{Obstacle, ObstacleTree, Solid, SolidKind};

/// The logistic function.
#[inline]
pub fn sig(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// `u / T` below which a neuron returns its floor (within `1e−13` of the exact value).
const CUTOFF_U_OVER_T: f64 = -30.0;

/// `u / T` below which a probe's neuron returns its floor ([`EnergyNetwork::energy_grown`]).
const PROBE_CUTOFF_U_OVER_T: f64 = -12.0;

/// One obstacle's pair of neurons (first-layer constraint, second-layer penalty). For a
/// capsule obstacle the first layer measures to its axis segment (`center` to `center + axis`)
/// instead of its centre: the same constraint, one dimension up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PenaltyNeuron {
    pub center: Point3<f64>,
    pub axis: Vector3<f64>,
    inv_radius_sq: f64,
    inv_axis_sq: f64,
    /// Squared distance from the centre beyond which the output is taken as the floor.
    cutoff_dist_sq: f64,
}

impl PenaltyNeuron {
    fn new(center: Point3<f64>, axis: Vector3<f64>, radius: f64, temperature: f64) -> Self {
        let inv_radius_sq = 1.0 / (radius * radius);
        // u < CUTOFF·T  ⇔  |p − c|² > R² (1 − CUTOFF·T)
        let cutoff_dist_sq = radius * radius * (1.0 - CUTOFF_U_OVER_T * temperature);
        let axis_sq = axis.norm_squared();
        Self {
            center,
            axis,
            inv_radius_sq,
            inv_axis_sq: if axis_sq > 0.0 { 1.0 / axis_sq } else { 0.0 },
            cutoff_dist_sq,
        }
    }

    /// Squared distance from `p` to the core (the centre, or the axis segment).
    #[inline]
    fn core_dist_sq(&self, p: &Point3<f64>) -> f64 {
        let w = p - self.center;
        if self.inv_axis_sq == 0.0 {
            return w.norm_squared();
        }
        let s = (w.dot(&self.axis) * self.inv_axis_sq).clamp(0.0, 1.0);
        (w - self.axis * s).norm_squared()
    }

    /// Distance from the segment `a`–`b` to the core.
    #[inline]
    fn core_dist_to_segment(&self, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
        if self.inv_axis_sq == 0.0 {
            // A sphere's core is its centre: the point's distance to the segment (what the
            // general case comes to for a zero axis, without its set-up).
            return crate::geometry::point_segment_distance(&self.center, a, b);
        }
        crate::geometry::segment_segment_distance(a, b, &self.center, &(self.center + self.axis))
    }

    /// First hidden layer (eq. 1): `1 − |p − C|² / R²` (`C` the nearest core point).
    #[inline]
    pub fn first_layer(&self, p: &Point3<f64>) -> f64 {
        1.0 - self.core_dist_sq(p) * self.inv_radius_sq
    }
}

/// Second hidden layer (eq. 2) for one constraint `u` at temperature `t`.
#[inline]
pub fn second_layer(u: f64, t: f64) -> f64 {
    sig((sig(u / t) - 0.5) / t)
}

/// A box or cylinder obstacle's neurons (module docs, §1b), in the network's coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct SolidNeuron {
    center: Point3<f64>,
    solid: Solid,
    /// How far the faces are pushed out (the obstacle's growth).
    grow: f64,
    /// The grown obstacle's inscribed radius.
    inscribed: f64,
}

impl SolidNeuron {
    /// The second layer's output at `p` (module docs), at least `floor`.
    fn output(&self, p: &Point3<f64>, t: f64, floor: f64) -> f64 {
        if self.solid.sweep_m != Vector3::zeros() {
            let c = self.solid.distance_to_point(&self.center, p) - self.grow;
            return distance_neuron(c, self.inscribed, t, CUTOFF_U_OVER_T).unwrap_or(floor);
        }
        let w = self
            .solid
            .rotation
            .inverse_transform_vector(&(p - self.center));
        let s = 0.5 * self.inscribed;
        let g = self.grow;
        let mut sum = 0.0;
        let mut k = 0.0;
        let mut face = |u: f64| {
            sum += sig(u / t);
            k += 1.0;
            u
        };
        let worst = match &self.solid.kind {
            // One inequality per face of a convex piece (a neuron is one piece, `over`).
            SolidKind::Hulls(h) => h
                .pieces
                .iter()
                .flat_map(|piece| piece.planes())
                .map(|(n, d)| face((d + g - n.dot(&w)) / s))
                .fold(f64::INFINITY, f64::min),
            SolidKind::Cuboid { half_m } => (0..3)
                .map(|i| {
                    let a = face((half_m[i] + g - w[i]) / s);
                    let b = face((half_m[i] + g + w[i]) / s);
                    a.min(b)
                })
                .fold(f64::INFINITY, f64::min),
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => {
                let (half_length_m, big) = (*half_length_m, radius_m + g);
                let radial = face(1.0 - (w.x * w.x + w.y * w.y) / (big * big));
                let top = face((half_length_m + g - w.z) / s);
                let bottom = face((half_length_m + g + w.z) / s);
                radial.min(top).min(bottom)
            }
        };
        if worst / t < CUTOFF_U_OVER_T {
            return floor;
        }
        sig((sum - (k - 0.5)) / t).max(floor)
    }

    /// The k = 1 neuron of a probe capsule `a`–`b` grown by `grow` (module docs, (3)).
    /// `reach` is `√(1 − cutoff·T)` ([`EnergyNetwork::probe_slack`]'s), worked out by the
    /// caller once for all solids.
    fn probe_output(
        &self,
        (a, b): (&Point3<f64>, &Point3<f64>),
        grow: f64,
        t: f64,
        reach: f64,
    ) -> Option<f64> {
        let l = self.inscribed + grow;
        // Farther than the neuron's range from the solid's bounding sphere: its floor,
        // without the exact (GJK) query.
        if self.segment_distance_lower(a, b) - self.grow - grow > l * (reach - 1.0) {
            return None;
        }
        let c = self.solid.distance_to_segment(&self.center, a, b) - self.grow - grow;
        distance_neuron(c, l, t, PROBE_CUTOFF_U_OVER_T)
    }

    /// A lower bound of the distance from the segment `a`–`b` to the solid
    /// ([`Solid::segment_distance_lower`]).
    #[inline]
    fn segment_distance_lower(&self, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
        self.solid.segment_distance_lower(&self.center, a, b)
    }

    /// How far the probe `a`–`b` grown by `grow` may move before this neuron leaves its floor
    /// ([`EnergyNetwork::probe_slack`]; the bounding sphere's where that is already in range).
    fn probe_slack(&self, a: &Point3<f64>, b: &Point3<f64>, grow: f64, reach: f64) -> f64 {
        let l = self.inscribed + grow;
        let beyond = l * (reach - 1.0) + self.grow + grow;
        let lower = self.segment_distance_lower(a, b) - beyond;
        if lower <= 0.0 {
            return self.solid.distance_to_segment(&self.center, a, b) - beyond;
        }
        lower
    }
}

/// Whether every coordinate of `p` is finite.
fn finite(p: &Point3<f64>) -> bool {
    p.coords.iter().all(|v| v.is_finite())
}

/// A k = 1 neuron on a signed clearance `c` to a surface, as a sphere of radius `l` whose
/// surface is at `c = 0` (module docs, (2)); `None` where `u / T` is below `cutoff` (the floor).
#[inline]
fn distance_neuron(c: f64, l: f64, t: f64, cutoff: f64) -> Option<f64> {
    let rho = (c + l).max(0.0);
    let u = 1.0 - rho * rho / (l * l);
    (u / t >= cutoff).then(|| second_layer(u, t))
}

/// The whole network: one [`PenaltyNeuron`] per sphere or capsule obstacle, one
/// [`SolidNeuron`] per box or cylinder, and the temperature `T`.
#[derive(Debug, Clone, PartialEq)]
pub struct EnergyNetwork {
    neurons: Vec<PenaltyNeuron>,
    radii: Vec<f64>,
    solids: Vec<SolidNeuron>,
    temperature: f64,
    floor: f64,
    /// The sphere and capsule neurons' broad phase, from [`TREE_MIN_OBSTACLES`] of them on.
    index: Option<NeuronIndex>,
}

/// A bounding-volume hierarchy over the sphere and capsule neurons' ranges at one
/// temperature (module docs): neuron `j`'s range is the ball about its core's midpoint of
/// radius `|axis| / 2 + R·√(1 − CUTOFF·T)`, beyond which its tip output is the floor; a probe
/// of radius `g` along `a`–`b` leaves a neuron at its floor unless the ball comes within
/// `g·√(1 − PROBE_CUTOFF·T) + |b − a| / 2` of the probe's midpoint (the probe's cutoff is the
/// nearer one). A function of the neurons, so it takes no part in comparing networks.
#[derive(Debug, Clone)]
struct NeuronIndex(Arc<ObstacleTree>);

impl PartialEq for NeuronIndex {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl NeuronIndex {
    /// The index of `neurons` (radii `radii`) at `temperature`, or `None` below
    /// [`TREE_MIN_OBSTACLES`] (a list is as fast).
    fn over(neurons: &[PenaltyNeuron], radii: &[f64], temperature: f64) -> Option<Self> {
        if neurons.len() < TREE_MIN_OBSTACLES {
            return None;
        }
        let tip = (1.0 - CUTOFF_U_OVER_T * temperature).sqrt();
        let ranges: Vec<Obstacle> = neurons
            .iter()
            .zip(radii)
            .map(|(n, r)| {
                let range = 0.5 * n.axis.norm() + r * tip;
                // A hair wider, so that rounding never leaves out a neuron at its boundary.
                Obstacle::fixed(n.center + 0.5 * n.axis, range * (1.0 + 1e-9) + 1e-12)
            })
            .collect();
        Some(Self(Arc::new(ObstacleTree::new(&ranges))))
    }
}

impl EnergyNetwork {
    /// A network over spheres `(centre, radius)`; radii must be > 0 and `temperature` > 0
    /// (callers validate, see [`crate::plan::sds::SdsParams::validate`]).
    pub fn new(spheres: impl IntoIterator<Item = (Point3<f64>, f64)>, temperature: f64) -> Self {
        Self::with_capsules(
            spheres.into_iter().map(|(c, r)| (c, Vector3::zeros(), r)),
            temperature,
        )
    }

    /// A network over capsules `(centre, axis, radius)` (a zero axis is a sphere).
    pub fn with_capsules(
        capsules: impl IntoIterator<Item = (Point3<f64>, Vector3<f64>, f64)>,
        temperature: f64,
    ) -> Self {
        let mut neurons = Vec::new();
        let mut radii = Vec::new();
        for (c, axis, r) in capsules {
            neurons.push(PenaltyNeuron::new(c, axis, r, temperature));
            radii.push(r);
        }
        let index = NeuronIndex::over(&neurons, &radii, temperature);
        Self {
            neurons,
            radii,
            solids: Vec::new(),
            temperature,
            floor: second_layer(f64::NEG_INFINITY, temperature),
            index,
        }
    }

    /// The same network answering every query from its list (for comparing the two).
    #[cfg(test)]
    fn listed(mut self) -> Self {
        self.index = None;
        self
    }

    /// A network over `obstacles` (grown as they are) at time 0, in coordinates `(p − origin)
    /// / scale`: spheres and capsules as [`EnergyNetwork::with_capsules`], solids as
    /// [`SolidNeuron`]s.
    pub fn over(obstacles: &[Obstacle], origin: Point3<f64>, scale: f64, temperature: f64) -> Self {
        let norm = |p: Point3<f64>| Point3::from((p - origin) / scale);
        let mut net = Self::with_capsules(
            obstacles
                .iter()
                .filter(|o| o.as_solid().is_none())
                .map(|o| {
                    (
                        norm(o.center_at(0.0)),
                        o.axis_m() / scale,
                        o.radius_m / scale,
                    )
                }),
            temperature,
        );
        // One neuron per convex piece (§1b: a mesh's pieces are one obstacle neuron each).
        net.solids = obstacles
            .iter()
            .filter_map(|o| o.as_solid().map(|solid| (o, solid)))
            .flat_map(|(o, solid)| {
                (0..solid.piece_count()).map(move |i| {
                    let piece = solid.piece(i);
                    SolidNeuron {
                        center: norm(o.center_at(0.0)),
                        inscribed: (piece.inscribed_m() + o.radius_m) / scale,
                        solid: piece.scaled(1.0 / scale),
                        grow: o.radius_m / scale,
                    }
                })
            })
            .collect();
        net
    }

    pub fn temperature(&self) -> f64 {
        self.temperature
    }

    pub fn neurons(&self) -> &[PenaltyNeuron] {
        &self.neurons
    }

    /// Changes `T` (for annealing), keeping the obstacles.
    pub fn set_temperature(&mut self, temperature: f64) {
        if temperature == self.temperature {
            return;
        }
        for (n, r) in self.neurons.iter_mut().zip(&self.radii) {
            *n = PenaltyNeuron::new(n.center, n.axis, *r, temperature);
        }
        self.temperature = temperature;
        self.floor = second_layer(f64::NEG_INFINITY, temperature);
        self.index = NeuronIndex::over(&self.neurons, &self.radii, temperature);
    }

    /// Output of neuron `j`'s second layer at `p` (eq. 2).
    pub fn neuron_output(&self, j: usize, p: &Point3<f64>) -> f64 {
        let n = &self.neurons[j];
        second_layer(n.first_layer(p), self.temperature)
    }

    /// Output layer (eq. 3): the collision energy `q(p) = Σ_j o_j(p)`. Allocation-free.
    #[inline]
    pub fn energy(&self, p: &Point3<f64>) -> f64 {
        let t = self.temperature;
        let output = |n: &PenaltyNeuron| {
            let d_sq = n.core_dist_sq(p);
            if d_sq > n.cutoff_dist_sq {
                self.floor
            } else {
                second_layer(1.0 - d_sq * n.inv_radius_sq, t)
            }
        };
        let mut q = 0.0;
        // A point that is not finite is no place: the list makes every term NaN, as it should.
        match self.index.as_ref().filter(|_| finite(p)) {
            Some(index) => {
                let mut visited = 0;
                index.0.visit(p, 0.0, |j| {
                    visited += 1;
                    q += output(&self.neurons[j]);
                    0.0
                });
                q += (self.neurons.len() - visited) as f64 * self.floor;
            }
            None => {
                for n in &self.neurons {
                    q += output(n);
                }
            }
        }
        for n in &self.solids {
            q += n.output(p, t, self.floor);
        }
        q
    }

    /// How far a probe capsule (axis `a`–`b`, radius `grow`) may move before any neuron's
    /// output in [`EnergyNetwork::energy_grown`] leaves its floor (negative: one already
    /// has). Beyond it the probe contributes exactly [`EnergyNetwork::probe_floor`].
    pub fn probe_slack(&self, a: &Point3<f64>, b: &Point3<f64>, grow: f64) -> f64 {
        let reach = (1.0 - PROBE_CUTOFF_U_OVER_T * self.temperature).sqrt();
        let slack =
            |j: usize| self.neurons[j].core_dist_to_segment(a, b) - (self.radii[j] + grow) * reach;
        // A solid's k = 1 neuron leaves its floor where `c + L < L·reach`.
        let solids = self
            .solids
            .iter()
            .map(|n| n.probe_slack(a, b, grow, reach))
            .fold(f64::INFINITY, f64::min);
        match &self.index {
            // A neuron whose range ball is `e` from the probe's midpoint has a slack of at
            // least `e − g·reach − |b − a| / 2` (its range radius holds `R·√(1 − CUTOFF·T)`
            // ≥ `R·reach`): the search narrows to what can still beat the least found.
            Some(index) => {
                let spread = grow * reach + 0.5 * (b - a).norm();
                let mut least = solids;
                index.0.visit(&nalgebra::center(a, b), least + spread, |j| {
                    least = least.min(slack(j));
                    least + spread
                });
                least
            }
            None => (0..self.neurons.len()).map(slack).fold(solids, f64::min),
        }
    }

    /// What a probe far from every obstacle contributes: `neurons × floor`.
    pub fn probe_floor(&self) -> f64 {
        (self.neurons.len() + self.solids.len()) as f64 * self.floor
    }

    /// The collision energy of a capsule (axis `a`–`b`, radius `grow`; a sphere when `a = b`)
    /// — a collision shape of the body behind the tip ([`super::body`]): eq. 3 with each
    /// first-layer neuron measuring from the capsule's axis to the obstacle's core and its
    /// radius grown by `grow`, so that the capsule touching an obstacle is the surface value
    /// 0.5, as the tip's is. `energy_grown(p, p, 0)` is [`EnergyNetwork::energy`] (up to the
    /// cutoff below). Allocation-free.
    ///
    /// A probe's neuron returns the floor beyond `u / T < −12` (within `1e−5` of the exact
    /// output, against `1e−13` for the tip's): the probes shape the path (the exact checks
    /// decide its safety), and most of their cost is the exponentials this leaves out.
    #[inline]
    pub fn energy_grown(&self, a: &Point3<f64>, b: &Point3<f64>, grow: f64) -> f64 {
        let t = self.temperature;
        let cutoff = 1.0 - PROBE_CUTOFF_U_OVER_T * t;
        let output = |j: usize| {
            let big = self.radii[j] + grow;
            let big_sq = big * big;
            let d = self.neurons[j].core_dist_to_segment(a, b);
            let d_sq = d * d;
            if d_sq > big_sq * cutoff {
                self.floor
            } else {
                second_layer(1.0 - d_sq / big_sq, t)
            }
        };
        let mut q = 0.0;
        match self
            .index
            .as_ref()
            .filter(|_| finite(a) && finite(b) && grow.is_finite())
        {
            Some(index) => {
                let reach = grow * cutoff.sqrt() + 0.5 * (b - a).norm();
                let mut visited = 0;
                index.0.visit(&nalgebra::center(a, b), reach, |j| {
                    visited += 1;
                    q += output(j);
                    reach
                });
                q += (self.neurons.len() - visited) as f64 * self.floor;
            }
            None => {
                for j in 0..self.neurons.len() {
                    q += output(j);
                }
            }
        }
        if !self.solids.is_empty() {
            let reach = (1.0 - PROBE_CUTOFF_U_OVER_T * t).sqrt();
            for n in &self.solids {
                q += n.probe_output((a, b), grow, t, reach).unwrap_or(self.floor);
            }
        }
        q
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(t: f64) -> EnergyNetwork {
        EnergyNetwork::new([(Point3::new(1.0, 2.0, 3.0), 2.0)], t)
    }

    #[test]
    fn surface_energy_is_one_half() {
        for t in [0.1, 0.25, 0.5] {
            let net = one(t);
            for dir in [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.6, 0.0, 0.8]] {
                let p = Point3::new(1.0 + 2.0 * dir[0], 2.0 + 2.0 * dir[1], 3.0 + 2.0 * dir[2]);
                assert!((net.energy(&p) - 0.5).abs() < 1e-12, "T = {t}");
            }
        }
    }

    #[test]
    fn energy_is_larger_inside_and_decays_outside() {
        let net = one(0.25);
        let at = |d: f64| net.energy(&Point3::new(1.0 + d, 2.0, 3.0));
        assert!(at(0.0) > at(1.0) && at(1.0) > 0.5);
        let mut last = at(2.0);
        for k in 1..40 {
            let e = at(2.0 + 0.1 * k as f64);
            assert!(e <= last, "non-increasing outside");
            last = e;
        }
        assert!(at(2.05) < 0.5);
        assert!((at(100.0) - second_layer(f64::NEG_INFINITY, 0.25)).abs() < 1e-15);
    }

    #[test]
    fn culled_energy_is_within_1e13_of_the_full_evaluation() {
        let net = EnergyNetwork::new(
            [
                (Point3::new(0.0, 0.0, 0.0), 1.0),
                (Point3::new(3.0, 0.0, 0.0), 0.5),
            ],
            0.2,
        );
        for k in 0..2000 {
            let x = -6.0 + 0.0071 * k as f64;
            let p = Point3::new(x, 0.3, -0.2);
            let full: f64 = (0..2).map(|j| net.neuron_output(j, &p)).sum();
            assert!((net.energy(&p) - full).abs() < 2e-13, "at x = {x}");
        }
    }

    #[test]
    fn energy_is_invariant_to_scaling_the_scene() {
        let metres = EnergyNetwork::new([(Point3::new(4.0, 4.0, 4.0), 1.0)], 0.25);
        let millimetres = EnergyNetwork::new([(Point3::new(4000.0, 4000.0, 4000.0), 1000.0)], 0.25);
        for p in [[4.5, 4.2, 3.9], [5.5, 4.0, 4.0], [3.0, 3.1, 5.2]] {
            let m = metres.energy(&Point3::from(p));
            let mm = millimetres.energy(&Point3::new(p[0] * 1e3, p[1] * 1e3, p[2] * 1e3));
            assert!((m - mm).abs() < 1e-12, "{m} vs {mm}");
        }
    }

    #[test]
    fn a_grown_probe_touching_the_surface_has_the_surface_value() {
        let net = one(0.25);
        // A probe of radius 0.5 whose centre is 2.5 from the centre touches the sphere.
        let p = Point3::new(3.5, 2.0, 3.0);
        assert!((net.energy_grown(&p, &p, 0.5) - 0.5).abs() < 1e-12);
        let q = Point3::new(2.2, 2.9, 3.1);
        assert!((net.energy_grown(&q, &q, 0.0) - net.energy(&q)).abs() < 1e-12);
        assert!(net.energy_grown(&q, &q, 0.5) > net.energy(&q));
        // A capsule whose axis passes by the sphere at 2.5 touches it with radius 0.5, and
        // its energy does not depend on where along the axis the nearest point lies.
        let (a, b) = (Point3::new(3.5, -5.0, 3.0), Point3::new(3.5, 9.0, 3.0));
        assert!((net.energy_grown(&a, &b, 0.5) - 0.5).abs() < 1e-12);
        assert!(net.probe_slack(&a, &b, 0.5) < 0.0, "within range");
        let (a, b) = (Point3::new(13.5, -5.0, 3.0), Point3::new(13.5, 9.0, 3.0));
        assert!(net.probe_slack(&a, &b, 0.5) > 0.0);
        assert!((net.energy_grown(&a, &b, 0.5) - net.probe_floor()).abs() < 1e-15);
    }

    /// 300 spheres and capsules: through the index, the energy of points and probes is the
    /// list's within rounding and the probes' slack is the list's exactly — at two
    /// temperatures (the index is rebuilt with the ranges).
    #[test]
    fn the_index_answers_as_the_list_does() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let capsules: Vec<(Point3<f64>, Vector3<f64>, f64)> = (0..300)
            .map(|k| {
                let c = Point3::new(
                    rng.random_range(-20.0..20.0),
                    rng.random_range(-20.0..20.0),
                    rng.random_range(-20.0..20.0),
                );
                let axis = if k % 3 == 0 {
                    Vector3::new(
                        rng.random_range(-2.0..2.0),
                        rng.random_range(-2.0..2.0),
                        0.5,
                    )
                } else {
                    Vector3::zeros()
                };
                (c, axis, rng.random_range(0.3..2.0))
            })
            .collect();
        let mut indexed = EnergyNetwork::with_capsules(capsules.clone(), 0.25);
        assert!(indexed.index.is_some());
        let mut listed = EnergyNetwork::with_capsules(capsules, 0.25).listed();
        let (mut in_range, mut slack_below) = (0, 0);
        for t in [0.25, 0.05] {
            indexed.set_temperature(t);
            listed.set_temperature(t);
            for _ in 0..2000 {
                let mut point = || {
                    Point3::new(
                        rng.random_range(-22.0..22.0),
                        rng.random_range(-22.0..22.0),
                        rng.random_range(-22.0..22.0),
                    )
                };
                let (p, a) = (point(), point());
                let b = a + Vector3::new(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    1.0,
                );
                let grow = rng.random_range(0.0..1.5);
                let (e, f) = (indexed.energy(&p), listed.energy(&p));
                assert!((e - f).abs() <= 1e-12 * f.abs(), "{e} vs {f}");
                let (e, f) = (
                    indexed.energy_grown(&a, &b, grow),
                    listed.energy_grown(&a, &b, grow),
                );
                assert!((e - f).abs() <= 1e-12 * f.abs(), "{e} vs {f}");
                if f > listed.probe_floor() + 1e-9 {
                    in_range += 1;
                }
                let (e, f) = (
                    indexed.probe_slack(&a, &b, grow),
                    listed.probe_slack(&a, &b, grow),
                );
                assert_eq!(e, f);
                if f < 0.0 {
                    slack_below += 1;
                }
            }
        }
        // Both sides of the cutoffs were exercised.
        assert!(
            in_range > 100 && slack_below > 100,
            "{in_range} {slack_below}"
        );
        let nan = Point3::new(f64::NAN, 0.0, 0.0);
        assert!(indexed.energy(&nan).is_nan());
    }

    #[test]
    fn annealing_changes_the_temperature_but_not_the_surface_value() {
        let mut net = one(0.5);
        let inside = Point3::new(1.5, 2.0, 3.0);
        let hot = net.energy(&inside);
        net.set_temperature(0.1);
        assert!(net.energy(&inside) > hot, "colder is steeper inside");
        assert!((net.energy(&Point3::new(3.0, 2.0, 3.0)) - 0.5).abs() < 1e-12);
    }
}
