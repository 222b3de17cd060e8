//! The fuzzy weight controller of FC-DWA (§3.3.1, Table 2), as design §4 reads it.
//!
//! Inputs, normalised to [0, 1]: `DistGoal = min(1, d_target / d_ref)` (`d_ref` the distance
//! from where the agent began towards its current target) and `DistObstacle = min(1,
//! clearance / d_sense)`. Both, and the four outputs α, β, γ, μ, use the same five terms ZS,
//! PS, PM, PB, PH: triangles of half-width 0.25 peaking at 0, 0.25, 0.5, 0.75 and 1 (ZS and PH
//! are shoulders: fully true below 0 and above 1). Inference is Mamdani: a rule fires with the
//! minimum of its two input memberships, each output term is clipped at the strongest firing
//! of the rules that name it, the clipped terms are combined by maximum and the result is
//! defuzzified by its centroid.
//!
//! The centroid is exact: the aggregate is piecewise linear, and on each quarter of the universe
//! only two terms overlap, so it is integrated piece by piece between its breakpoints (no
//! sampling grid). A fully fired PH gives 0.9167 (the paper's "nearly 0.9"), ZS 0.0833.
//!
//! Everything here is pure and allocation-free.

/// A fuzzy term of Table 2.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Term {
    Zs = 0,
    Ps = 1,
    Pm = 2,
    Pb = 3,
    Ph = 4,
}

use Term::{Pb, Ph, Pm, Ps, Zs};

/// Peak of each term on the universe [0, 1].
const PEAKS: [f64; 5] = [0.0, 0.25, 0.5, 0.75, 1.0];
const HALF_WIDTH: f64 = 0.25;

/// Table 2, **as printed**: `(DistGoal, DistObstacle) → (α, β, γ, μ)`. Rule 5 gives speed PB
/// although the text's rule (4) says to slow down; α = β in every rule (design §4).
pub const RULES: [(Term, Term, [Term; 4]); 25] = [
    (Zs, Zs, [Zs, Zs, Pb, Zs]),
    (Zs, Ps, [Ps, Ps, Pb, Zs]),
    (Zs, Pm, [Ps, Ps, Pm, Ps]),
    (Zs, Pb, [Ps, Ps, Ps, Pm]),
    (Zs, Ph, [Ps, Ps, Zs, Pb]),
    (Ps, Zs, [Zs, Zs, Ph, Zs]),
    (Ps, Ps, [Ps, Ps, Pb, Zs]),
    (Ps, Pm, [Ps, Ps, Pm, Ps]),
    (Ps, Pb, [Ps, Ps, Ps, Pm]),
    (Ps, Ph, [Ps, Ps, Zs, Pb]),
    (Pm, Zs, [Ps, Ps, Ph, Zs]),
    (Pm, Ps, [Ps, Ps, Pb, Zs]),
    (Pm, Pm, [Ps, Ps, Pm, Ps]),
    (Pm, Pb, [Ps, Ps, Ps, Pm]),
    (Pm, Ph, [Ps, Ps, Zs, Pb]),
    (Pb, Zs, [Ps, Ps, Ph, Zs]),
    (Pb, Ps, [Ps, Ps, Pb, Ps]),
    (Pb, Pm, [Pm, Pm, Pm, Pm]),
    (Pb, Pb, [Pm, Pm, Ps, Pm]),
    (Pb, Ph, [Pb, Pb, Ps, Pb]),
    (Ph, Zs, [Ps, Ps, Ph, Zs]),
    (Ph, Ps, [Ps, Ps, Ph, Ps]),
    (Ph, Pm, [Pm, Pm, Pb, Pm]),
    (Ph, Pb, [Pb, Pb, Pm, Pb]),
    (Ph, Ph, [Pb, Pb, Ps, Ph]),
];

/// The four evaluation weights of eq. 16 / eq. 17.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    /// Yaw heading.
    pub alpha: f64,
    /// Pitch heading.
    pub beta: f64,
    /// Obstacle distance.
    pub gamma: f64,
    /// Speed.
    pub mu: f64,
}

/// Membership of `x` in `term` (inputs outside [0, 1] are clamped: ZS and PH are shoulders).
pub fn membership(term: Term, x: f64) -> f64 {
    let x = if x.is_nan() { 0.0 } else { x.clamp(0.0, 1.0) };
    (1.0 - (x - PEAKS[term as usize]).abs() / HALF_WIDTH).max(0.0)
}

/// The fuzzy weights for normalised inputs `dist_goal`, `dist_obstacle` (clamped to [0, 1];
/// NaN counts as 0). Always in [0, 1].
pub fn weights(dist_goal: f64, dist_obstacle: f64) -> Weights {
    // Strongest firing per output and term.
    let mut levels = [[0.0f64; 5]; 4];
    for (goal, obstacle, outputs) in &RULES {
        let firing = membership(*goal, dist_goal).min(membership(*obstacle, dist_obstacle));
        if firing <= 0.0 {
            continue;
        }
        for (out, term) in outputs.iter().enumerate() {
            let l = &mut levels[out][*term as usize];
            *l = l.max(firing);
        }
    }
    let [alpha, beta, gamma, mu] = levels.map(|l| centroid(&l));
    Weights {
        alpha,
        beta,
        gamma,
        mu,
    }
}

/// Centroid of `max_k min(levels[k], term_k(x))` over [0, 1], exactly. An empty aggregate
/// (every level 0) defuzzifies to 0.5, the middle of the universe.
pub fn centroid(levels: &[f64; 5]) -> f64 {
    let mut area = 0.0;
    let mut moment = 0.0;
    for k in 0..4 {
        let (a, b) = (PEAKS[k], PEAKS[k + 1]);
        let (l1, l2) = (levels[k], levels[k + 1]);
        if l1 <= 0.0 && l2 <= 0.0 {
            continue;
        }
        // On [a, b]: term k falls from 1 to 0, term k + 1 rises from 0 to 1.
        let falling = |x: f64| l1.min((b - x) / HALF_WIDTH).max(0.0);
        let rising = |x: f64| l2.min((x - a) / HALF_WIDTH).max(0.0);
        let g = |x: f64| falling(x).max(rising(x));
        // Every point where either clipped term or their maximum changes slope.
        let mut cuts = [
            a,
            b - HALF_WIDTH * l1,
            a + HALF_WIDTH * l2,
            0.5 * (a + b),
            a + HALF_WIDTH * l1,
            b - HALF_WIDTH * l2,
            b,
        ];
        for c in &mut cuts {
            *c = c.clamp(a, b);
        }
        cuts.sort_by(f64::total_cmp);
        for w in cuts.windows(2) {
            let (x0, x1) = (w[0], w[1]);
            let h = x1 - x0;
            if h <= 0.0 {
                continue;
            }
            let (g0, gm, g1) = (g(x0), g(0.5 * (x0 + x1)), g(x1));
            // g is linear on the piece: trapezoid for ∫g, Simpson (exact for x·g) for ∫x g.
            area += 0.5 * h * (g0 + g1);
            moment += h / 6.0 * (x0 * g0 + 4.0 * 0.5 * (x0 + x1) * gm + x1 * g1);
        }
    }
    if area > 0.0 {
        (moment / area).clamp(0.0, 1.0)
    } else {
        0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn rule_one_alone_gives_the_zs_and_pb_centroids() {
        let w = weights(0.0, 0.0);
        assert!(close(w.alpha, 1.0 / 12.0) && close(w.beta, 1.0 / 12.0) && close(w.mu, 1.0 / 12.0));
        assert!(close(w.gamma, 0.75), "{w:?}");
    }

    #[test]
    fn a_fully_fired_ph_gives_nearly_0_9() {
        let mut levels = [0.0; 5];
        levels[Ph as usize] = 1.0;
        assert!(close(centroid(&levels), 11.0 / 12.0));
        // Rule 6 (DistGoal PS, DistObstacle ZS) fires alone: γ is PH.
        assert!(close(weights(0.25, 0.0).gamma, 11.0 / 12.0));
    }

    #[test]
    fn far_from_goal_and_obstacles_favours_speed() {
        // Rule 25: α = β = PB, γ = PS, μ = PH.
        let w = weights(1.0, 1.0);
        assert!(close(w.alpha, 0.75) && close(w.gamma, 0.25) && close(w.mu, 11.0 / 12.0));
    }

    #[test]
    fn the_exact_centroid_matches_a_fine_riemann_sum() {
        let levels: [f64; 5] = [0.3, 0.0, 0.7, 0.45, 0.1];
        let n = 200_000;
        let (mut area, mut moment) = (0.0, 0.0);
        for i in 0..n {
            let x = (i as f64 + 0.5) / n as f64;
            let g = (0..5)
                .map(|k| levels[k].min((1.0 - (x - PEAKS[k]).abs() / HALF_WIDTH).max(0.0)))
                .fold(0.0, f64::max);
            area += g;
            moment += x * g;
        }
        assert!((centroid(&levels) - moment / area).abs() < 1e-6);
    }

    #[test]
    fn inputs_outside_the_universe_are_clamped() {
        assert_eq!(weights(-3.0, 7.0), weights(0.0, 1.0));
        assert_eq!(weights(f64::NAN, 0.5), weights(0.0, 0.5));
    }
}
