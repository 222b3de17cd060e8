//! The body term of SDS's energy (ours, design §2): the arm's penalty neurons summed over
//! every moving link's shapes at the posture each node carries, as well as the tip's.

use super::*;

/// The body's part of the collision energy ([`super::body`]): each node carries the body's
/// posture with the tip there (solved from the node's previous posture as it moves, so that
/// neighbouring nodes stay on one branch of the inverse kinematics), and its collision energy
/// is the tip's plus the penalty neurons' output summed over the body's probe spheres, each
/// neuron grown by the probe's radius ([`EnergyNetwork::energy_grown`]).
pub(super) struct BodyTerm<'a> {
    pub(super) body: &'a dyn Body,
    /// The obstacles as the probes see them (normalised).
    pub(super) net: EnergyNetwork,
    /// The body's obstacles at t = 0, true radii (metres).
    pub(super) scene: Scene,
    pub(super) start: Point3<f64>,
    pub(super) ell: f64,
    /// The posture at every node.
    pub(super) postures: Vec<Posture>,
    /// The posture at each node's six candidate positions (valid with `candidate_q`).
    pub(super) candidate_postures: Vec<[Option<Posture>; 6]>,
    pub(super) probes: Vec<Probe>,
    /// Which probes a candidate move can bring within range ([`BodyTerm::mark_near`]).
    pub(super) near: Vec<bool>,
    /// The near probes' ends' velocities along the node's three posture rates
    /// ([`BodyTerm::mark_moves`]).
    pub(super) probe_rates: Vec<ProbeRates>,
    /// Each node's posture rates and the posture they are for ([`BodyTerm::rates`]).
    pub(super) rates_at: Vec<Option<(Posture, Option<[Posture; 3]>)>>,
}

impl<'a> BodyTerm<'a> {
    pub(super) fn new(
        body: &'a dyn Body,
        net: EnergyNetwork,
        start: Point3<f64>,
        ell: f64,
        scene: Scene,
    ) -> Self {
        Self {
            body,
            net,
            scene,
            start,
            ell,
            postures: Vec::new(),
            candidate_postures: Vec::new(),
            probes: Vec::new(),
            near: Vec::new(),
            probe_rates: Vec::new(),
            rates_at: Vec::new(),
        }
    }

    /// The body's collision energy at `posture`.
    pub(super) fn energy(&mut self, posture: &Posture) -> f64 {
        self.body.probes(posture, &mut self.probes);
        let (start, ell) = (self.start, self.ell);
        let norm = |p: &Point3<f64>| Point3::from((p - start) / ell);
        self.probes
            .iter()
            .map(|(a, b, r)| self.net.energy_grown(&norm(a), &norm(b), r / ell))
            .sum()
    }

    /// Marks in `near` the probes at `posture` that a move of at most `reach` (m) can bring
    /// within a neuron's range ([`EnergyNetwork::probe_slack`]); returns how many there are.
    /// The others contribute exactly their floor at every posture within that reach.
    pub(super) fn mark_near(&mut self, posture: &Posture, reach_m: f64) -> usize {
        self.body.probes(posture, &mut self.probes);
        let (start, ell) = (self.start, self.ell);
        let norm = |p: &Point3<f64>| Point3::from((p - start) / ell);
        self.near.clear();
        for (a, b, r) in &self.probes {
            let slack = self.net.probe_slack(&norm(a), &norm(b), r / ell);
            self.near.push(slack * ell <= reach_m);
        }
        self.near.iter().filter(|n| **n).count()
    }

    /// After [`BodyTerm::mark_near`] at `posture`: how the near probes move along `rates`
    /// ([`Body::probe_rates`]), for [`BodyTerm::energy_moved`].
    pub(super) fn mark_moves(&mut self, posture: &Posture, rates: &[Posture; 3]) {
        self.body
            .probe_rates(posture, rates, &self.near, &mut self.probe_rates);
    }

    /// The body's energy at the posture `rates[axis] × d` (normalised length) away from the
    /// one [`BodyTerm::mark_moves`] was given, with the probes moved to first order (each
    /// axis end by its velocity times the step) and those not near at their floor: SDS's
    /// candidate moves, priced without posing the body at each (a move that is taken is
    /// solved and priced exactly).
    pub(super) fn energy_moved(&self, axis: usize, d: f64) -> f64 {
        let (start, ell) = (self.start, self.ell);
        let step_m = d * ell;
        let norm = |p: &Point3<f64>| Point3::from((p - start) / ell);
        let floor = self.net.probe_floor();
        self.probes
            .iter()
            .zip(self.near.iter().zip(&self.probe_rates))
            .map(|((a, b, r), (near, v))| {
                if *near {
                    let (a, b) = (a + v[axis][0] * step_m, b + v[axis][1] * step_m);
                    self.net.energy_grown(&norm(&a), &norm(&b), r / ell)
                } else {
                    floor
                }
            })
            .sum()
    }

    /// The body's exact clearance at every node's posture (its obstacles at t = 0).
    pub(super) fn node_clearances(&self) -> Vec<f64> {
        self.postures
            .iter()
            .map(|p| self.body.clearance(p, &self.scene, 0.0))
            .collect()
    }

    /// Whether the body keeps along the straight shortcut from node `anchor` to node `j`
    /// (tip positions `path`, metres) at least the smallest clearance it has at the nodes the
    /// shortcut replaces — the tip's key-node rule, for the body: sampled as densely as the
    /// nodes. The `k`-th sample is placed from the posture of the node it stands for
    /// (`anchor + k`, on the path's branch and a few millimetres away: one or two iterations
    /// of IK); the last sample is node `j` itself, whose clearance is among those replaced.
    pub(super) fn shortcut_ok(
        &self,
        path: &[Point3<f64>],
        anchor: usize,
        j: usize,
        node_clearance: &[f64],
    ) -> bool {
        let replaced = node_clearance[anchor + 1..=j]
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        let (a, b) = (path[anchor], path[j]);
        let n = j - anchor;
        (1..n).all(|k| {
            let tip = a + (b - a) * (k as f64 / n as f64);
            self.body
                .place(&tip, &self.postures[anchor + k])
                .is_some_and(|p| {
                    self.body.clearance_capped(&p, &self.scene, 0.0, replaced) >= replaced
                })
        })
    }

    /// The posture with the tip at the normalised `p`, from `from`.
    pub(super) fn place(&self, p: &Point3<f64>, from: &Posture) -> Option<Posture> {
        self.body.place(&(self.start + p.coords * self.ell), from)
    }

    /// The posture rates of node `i` along the three axes, per normalised length (`None` at a
    /// singularity). Kept with the posture they were worked out at: a node looked at again
    /// after the step was halved, without having moved, reuses them.
    pub(super) fn rates(&mut self, i: usize) -> Option<[Posture; 3]> {
        let posture = self.postures[i];
        match self.rates_at[i] {
            Some((at, rates)) if at == posture => rates,
            _ => {
                let rates = self.body.tip_rates(&posture);
                self.rates_at[i] = Some((posture, rates));
                rates
            }
        }
    }

    /// Node `i`'s posture moved by `rate × d` (normalised length `d`).
    pub(super) fn step(&self, i: usize, rate: &Posture, d: f64) -> Posture {
        let mut p = self.postures[i];
        for (x, r) in p.0.iter_mut().zip(rate.0) {
            *x += r * d * self.ell;
        }
        p
    }

    /// The energy a node gets where the body cannot be placed: every probe as deep inside as
    /// the network counts (its output's ceiling, 1), so that any placeable move is better.
    pub(super) fn unplaced(&mut self) -> f64 {
        let start = self.body.start();
        self.body.probes(&start, &mut self.probes);
        self.probes.len() as f64
    }
}
