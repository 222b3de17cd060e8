//! Obstacles seen live: one constant-velocity track per observed id.
//!
//! A camera reports where things are, not where they go. Each id gets an **α–β filter**
//! (the steady-state Kalman filter of a constant-velocity target): the position is predicted
//! with the velocity, the residual `r = z − x̂` corrects it, `x ← x̂ + α r`, `v ← v + β r / Δt`,
//! with the critically damped gains `α = 1 − θ²`, `β = (1 − θ)²` ([`SMOOTHING`] = θ). The
//! velocity starts from the first two observations' difference, not from rest, so a hand that
//! enters at 800 mm/s is predicted to move at once. An observation that carries its own
//! velocity (`velocity_mm_s`: a tracker upstream knows it) is taken as it is.
//!
//! **Uncertainty.** The track's radius is grown by twice the running mean of the residual's
//! size (the noise it has seen, at most [`MAX_NOISE_M`]) — what the filter's position may be
//! off by — and, for a track whose velocity is estimated, by the speed it might have that the
//! estimate has not caught yet — up to half the speed seen (a turn, a stop), or up to the
//! session's speed bound for tracks (`SessionOptions::track_speed_bound_m_s`, 0.5 m/s; or the
//! fastest it has been seen to move, if faster) less its speed: one at rest in the way may set
//! off at once — over the time
//! since it was last seen and until the arm can have reacted to what it does next: the
//! session's next look (a reversal just after an observation is not seen before then) and the
//! protective stop the arm may have to make then (one period of speed-up at most, then to rest
//! at the joints' acceleration limits).
//!
//! **Ageing.** An id that is no longer observed is kept, predicted along its velocity, for
//! `forget_after_s`, then dropped. An observation older than the track's last one is ignored
//! (a late packet), one at the same time replaces it.
//!
//! **Bounds.** The session's clock is the client's: steps a microsecond apart would keep
//! every id ever sent for `forget_after_s`. A track is therefore also forgotten once as many
//! steps have passed without it as `forget_after_s` holds control periods
//! ([`Tracker::forget`]), and a tracker holds at most [`MAX_TRACKS`]: beyond, the tracks
//! seen longest ago are forgotten first (never one observed in the step that adds them —
//! a step observes at most that many obstacles). What a step costs and what a session holds
//! are thus bounded whatever ids a client sends.

use std::collections::BTreeMap;

use nalgebra::{Point3, Vector3};

use crate::geometry::{Core, Motion, Obstacle};

/// θ of the critically damped α–β gains (smaller follows faster, larger smooths more).
pub const SMOOTHING: f64 = 0.7;
/// Largest noise a track's radius is grown by (m).
pub const MAX_NOISE_M: f64 = 0.05;
/// Weight of a new residual in the running mean of its size.
const NOISE_WEIGHT: f64 = 0.2;
/// Most tracks one session holds (module docs): as many as a step may observe.
pub const MAX_TRACKS: usize = 256;

/// One observation of an obstacle (SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub id: String,
    /// When it was seen (s, session time).
    pub t_s: f64,
    pub center: Point3<f64>,
    /// A sphere's radius, or the growth of another shape (0 as described).
    pub radius_m: f64,
    /// Its shape about the centre ([`Core::Point`] for a sphere).
    pub core: Core,
    /// Its velocity, when the observer knows it.
    pub velocity_m_s: Option<Vector3<f64>>,
}

/// What a track believes.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// Time of the last observation (s).
    pub seen_s: f64,
    /// Filtered position and velocity at `seen_s`.
    pub center: Point3<f64>,
    pub velocity_m_s: Vector3<f64>,
    pub radius_m: f64,
    /// Its shape about the centre, as last observed.
    pub core: Core,
    /// Running mean of the residual's size (m).
    pub noise_m: f64,
    /// Whether the velocity came with the observations.
    pub velocity_given: bool,
    /// The fastest it has been seen to move (m/s, the filter's speed): what it may do again.
    pub fastest_m_s: f64,
    observations: usize,
    /// The tracker's step count when it was last observed.
    seen_step: u64,
}

impl Track {
    fn new(o: &Observation) -> Track {
        Track {
            seen_s: o.t_s,
            center: o.center,
            velocity_m_s: o.velocity_m_s.unwrap_or_else(Vector3::zeros),
            radius_m: o.radius_m,
            core: o.core.clone(),
            noise_m: 0.0,
            velocity_given: o.velocity_m_s.is_some(),
            fastest_m_s: o.velocity_m_s.map_or(0.0, |v| v.norm()),
            observations: 1,
            seen_step: 0,
        }
    }

    fn update(&mut self, o: &Observation) {
        let dt = o.t_s - self.seen_s;
        if dt < 0.0 {
            return;
        }
        self.radius_m = o.radius_m;
        if self.core != o.core {
            self.core.clone_from(&o.core);
        }
        if let Some(v) = o.velocity_m_s {
            self.center = o.center;
            self.velocity_m_s = v;
            self.velocity_given = true;
        } else if dt == 0.0 {
            self.center = o.center;
        } else if self.observations == 1 || self.velocity_given {
            // The second observation gives the velocity (two-point difference).
            self.velocity_m_s = (o.center - self.center) / dt;
            self.center = o.center;
            self.velocity_given = false;
        } else {
            let alpha = 1.0 - SMOOTHING * SMOOTHING;
            let beta = (1.0 - SMOOTHING) * (1.0 - SMOOTHING);
            let predicted = self.center + self.velocity_m_s * dt;
            let r = o.center - predicted;
            self.center = predicted + r * alpha;
            self.velocity_m_s += r * (beta / dt);
            self.noise_m =
                ((1.0 - NOISE_WEIGHT) * self.noise_m + NOISE_WEIGHT * r.norm()).min(MAX_NOISE_M);
        }
        self.seen_s = o.t_s;
        self.observations += 1;
        let speed = self.velocity_m_s.norm();
        if speed.is_finite() {
            self.fastest_m_s = self.fastest_m_s.max(speed);
        }
    }

    /// The centre predicted at `t_s`.
    pub fn center_at(&self, t_s: f64) -> Point3<f64> {
        self.center + self.velocity_m_s * (t_s - self.seen_s)
    }

    /// The track as an obstacle moving at its velocity from now on (`now_s`), its radius grown
    /// by its uncertainty until the arm can have reacted to what it does next, `reaction_s`
    /// from now (module docs; a session passes its next look and the stop after it): what it
    /// may do at up to `speed_bound_m_s` — or the fastest it has been seen to move, if faster
    /// — that the estimate would not have caught.
    pub fn obstacle(&self, now_s: f64, reaction_s: f64, speed_bound_m_s: f64) -> Obstacle {
        let age = (now_s - self.seen_s).max(0.0);
        // What the estimate may miss, for as long as it has not been observed: a change of
        // speed of up to half the speed seen, or up to the speed bound (or the fastest it has
        // moved): a sphere at rest in the way may set off at once.
        let unseen = if self.velocity_given {
            0.0
        } else {
            let speed = self.velocity_m_s.norm();
            let bound = self.fastest_m_s.max(speed_bound_m_s);
            (0.5 * speed).max(bound - speed) * (age + reaction_s)
        };
        let radius = self.radius_m + 2.0 * self.noise_m + unseen;
        let motion = if self.velocity_m_s == Vector3::zeros() {
            Motion::Static {
                center: self.center,
            }
        } else {
            Motion::ConstantVelocity {
                start: self.center - self.velocity_m_s * self.seen_s,
                velocity_m_s: self.velocity_m_s,
            }
        };
        Obstacle {
            radius_m: radius,
            motion,
            core: self.core.clone(),
        }
    }

    /// The track's shape as observed (not grown), static where it is predicted at `t_s`.
    pub fn shape_at(&self, t_s: f64) -> Obstacle {
        Obstacle {
            radius_m: self.radius_m,
            motion: Motion::Static {
                center: self.center_at(t_s),
            },
            core: self.core.clone(),
        }
    }
}

/// The tracks of one session, by id (ordered: the same observations give the same scene).
#[derive(Debug, Clone, Default)]
pub struct Tracker {
    tracks: BTreeMap<String, Track>,
    /// Steps begun ([`Tracker::begin_step`]).
    step: u64,
    /// The tracks this step may evict, the one seen longest ago last (so `pop` takes it):
    /// sorted once, at the step's first eviction, so that a step of [`MAX_TRACKS`] fresh ids
    /// costs `n log n`, not `n²`. Entries observed later in the step are skipped.
    evictable: Vec<String>,
    /// The step `evictable` was sorted in.
    evictable_step: u64,
}

impl Tracker {
    /// Starts a step: the observations folded in from now on are this step's.
    pub fn begin_step(&mut self) {
        self.step += 1;
    }

    /// Folds in one observation (of the current step). A new id beyond [`MAX_TRACKS`] makes
    /// room by forgetting the track seen longest ago that this step has not observed; when
    /// every track was observed in this step, the observation is not tracked (a step
    /// observes at most [`MAX_TRACKS`] obstacles, so this does not happen to a valid step).
    pub fn observe(&mut self, o: &Observation) {
        let step = self.step;
        if let Some(t) = self.tracks.get_mut(&o.id) {
            t.update(o);
            t.seen_step = step;
            return;
        }
        if self.tracks.len() >= MAX_TRACKS {
            match self.oldest_evictable() {
                Some(id) => {
                    self.tracks.remove(&id);
                }
                None => return,
            }
        }
        let mut track = Track::new(o);
        track.seen_step = step;
        self.tracks.insert(o.id.clone(), track);
    }

    /// The id of the track seen longest ago (by step, then time, then id) among those this
    /// step has not observed, taken off the step's eviction order.
    fn oldest_evictable(&mut self) -> Option<String> {
        let step = self.step;
        if self.evictable_step != step || self.evictable.is_empty() {
            self.evictable_step = step;
            let mut order: Vec<(&String, &Track)> = self
                .tracks
                .iter()
                .filter(|(_, t)| t.seen_step != step)
                .collect();
            // Oldest first, a stable sort keeping the map's id order among equal ages (the
            // earliest id first, as a scan for the minimum would find); reversed for `pop`.
            order.sort_by(|a, b| {
                (a.1.seen_step, a.1.seen_s)
                    .partial_cmp(&(b.1.seen_step, b.1.seen_s))
                    .unwrap_or(std::cmp::Ordering::Equal)
            });
            self.evictable = order.iter().rev().map(|(id, _)| (*id).clone()).collect();
        }
        while let Some(id) = self.evictable.pop() {
            if self.tracks.get(&id).is_some_and(|t| t.seen_step != step) {
                return Some(id);
            }
        }
        None
    }

    /// Drops the tracks not seen for more than `forget_after_s` at `now_s`, or for more than
    /// `forget_after_steps` steps (module docs).
    pub fn forget(&mut self, now_s: f64, forget_after_s: f64, forget_after_steps: u64) {
        let step = self.step;
        self.tracks.retain(|_, t| {
            now_s - t.seen_s <= forget_after_s && step - t.seen_step <= forget_after_steps
        });
    }

    pub fn len(&self) -> usize {
        self.tracks.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tracks.is_empty()
    }

    /// The tracks in id order.
    pub fn iter(&self) -> impl Iterator<Item = (&String, &Track)> {
        self.tracks.iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seen(id: &str, t: f64, x: f64) -> Observation {
        Observation {
            id: id.to_owned(),
            t_s: t,
            center: Point3::new(x, 0.0, 0.5),
            radius_m: 0.05,
            core: Core::Point,
            velocity_m_s: None,
        }
    }

    #[test]
    fn a_track_learns_a_constant_velocity_and_predicts_it() {
        let mut tracker = Tracker::default();
        for k in 0..20 {
            let t = k as f64 * 0.02;
            tracker.observe(&seen("hand", t, 0.1 + 0.6 * t));
        }
        let (_, track) = tracker.iter().next().expect("one track");
        assert!((track.velocity_m_s.x - 0.6).abs() < 1e-9, "{track:?}");
        let t = 0.38 + 0.5;
        assert!((track.center_at(t).x - (0.1 + 0.6 * t)).abs() < 1e-9);
        // The obstacle follows it, grown only by what the estimate may miss since seen.
        let o = track.obstacle(t, 0.0, 0.0);
        assert!((o.center_at(t).x - (0.1 + 0.6 * t)).abs() < 1e-9);
        assert!((o.radius_m - (0.05 + 0.5 * 0.6 * 0.5)).abs() < 1e-9);
        // ... and until the next look.
        let o = track.obstacle(t, 0.02, 0.0);
        assert!((o.radius_m - (0.05 + 0.5 * 0.6 * 0.52)).abs() < 1e-9);
        // Under a speed bound of 1 m/s it may speed up by 0.4 m/s: more than half its 0.6.
        let o = track.obstacle(t, 0.02, 1.0);
        assert!((o.radius_m - (0.05 + 0.4 * 0.52)).abs() < 1e-9);
    }

    /// A sphere seen at rest from the start may set off at the speed bound; one seen moving
    /// keeps the fastest it moved as its own bound when it stops.
    #[test]
    fn a_track_at_rest_is_grown_by_what_it_may_cover_at_the_speed_bound_until_the_next_look() {
        let mut tracker = Tracker::default();
        for k in 0..10 {
            tracker.observe(&seen("still", k as f64 * 0.02, 0.3));
        }
        let (_, still) = tracker.iter().next().expect("one track");
        assert_eq!(still.fastest_m_s, 0.0);
        let t = still.seen_s;
        assert!((still.obstacle(t, 0.02, 0.0).radius_m - 0.05).abs() < 1e-12);
        assert!((still.obstacle(t, 0.02, 1.0).radius_m - (0.05 + 1.0 * 0.02)).abs() < 1e-12);
        // Moving at 2 m/s, then stopped: 2 m/s is its bound, above the session's 1 m/s.
        let mut tracker = Tracker::default();
        let mut x = 0.0;
        for k in 0..80 {
            if k < 10 {
                x += 2.0 * 0.02;
            }
            tracker.observe(&seen("runner", k as f64 * 0.02, x));
        }
        let (_, runner) = tracker.iter().next().expect("one track");
        assert!(runner.fastest_m_s > 1.9, "{runner:?}");
        let speed = runner.velocity_m_s.norm();
        let grown = runner.obstacle(runner.seen_s, 0.02, 1.0).radius_m - 0.05;
        let expected = 2.0 * runner.noise_m + (0.5 * speed).max(runner.fastest_m_s - speed) * 0.02;
        assert!(
            (grown - expected).abs() < 1e-12 && grown > 1.5 * 0.02,
            "{grown}"
        );
    }

    #[test]
    fn noise_grows_the_radius_a_late_observation_is_ignored_and_old_tracks_are_forgotten() {
        let mut tracker = Tracker::default();
        for k in 0..50 {
            let t = k as f64 * 0.02;
            let jitter = if k % 2 == 0 { 0.002 } else { -0.002 };
            tracker.observe(&seen("ball", t, 0.3 + jitter));
        }
        let track = tracker.iter().next().expect("one track").1.clone();
        assert!(track.noise_m > 0.001 && track.noise_m < 0.01, "{track:?}");
        assert!(track.obstacle(track.seen_s, 0.0, 0.0).radius_m > 0.05 + 0.002);
        // A packet from before the last observation changes nothing.
        tracker.observe(&seen("ball", 0.5, 2.0));
        assert_eq!(tracker.iter().next().expect("kept").1, &track);
        tracker.observe(&seen("other", 1.2, 0.0));
        tracker.forget(1.5, 0.4, u64::MAX);
        assert_eq!(tracker.len(), 1);
        assert_eq!(tracker.iter().next().expect("kept").0, "other");
    }

    #[test]
    fn fresh_ids_on_a_fast_client_clock_stay_bounded_by_steps_and_by_the_cap() {
        let mut tracker = Tracker::default();
        // Steps a microsecond apart, 256 fresh ids each: the clock alone forgets nothing.
        for k in 0..100u64 {
            tracker.begin_step();
            let t = k as f64 * 1e-6;
            for i in 0..MAX_TRACKS {
                tracker.observe(&seen(&format!("{k}-{i}"), t, i as f64 * 0.01));
            }
            tracker.forget(t, 0.5, 25);
            assert!(tracker.len() <= MAX_TRACKS, "{}", tracker.len());
        }
        // The cap keeps this step's observations, forgetting the older ones first.
        assert!(tracker.iter().all(|(id, _)| id.starts_with("99-")));
        // Unobserved, they go after `forget_after_steps` steps even though no time passes.
        for _ in 0..25 {
            tracker.begin_step();
            tracker.forget(1e-4, 0.5, 25);
        }
        assert_eq!(tracker.len(), MAX_TRACKS, "kept up to the bound");
        tracker.begin_step();
        tracker.forget(1e-4, 0.5, 25);
        assert!(tracker.is_empty());
    }

    /// The eviction order is the one a scan for the least (step, time, id) among the tracks
    /// not observed this step gives, whatever the mix of ages, ties and re-observations.
    #[test]
    fn eviction_takes_the_track_seen_longest_ago_as_a_scan_would() {
        let mut tracker = Tracker::default();
        // Reference: id -> (step, time) with the scan the eviction replaces.
        let mut model: BTreeMap<String, (u64, f64)> = BTreeMap::new();
        let mut rng = 12345u64;
        let mut next = || {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (rng >> 33) as usize
        };
        for step in 1..=40u64 {
            tracker.begin_step();
            let t = (step / 3) as f64 * 0.02; // equal times across steps, ties within steps
            for _ in 0..(next() % 300) {
                let id = format!("o{}", next() % 600);
                tracker.observe(&seen(&id, t, 0.1));
                if !model.contains_key(&id) && model.len() >= MAX_TRACKS {
                    let oldest = model
                        .iter()
                        .filter(|(_, (s, _))| *s != step)
                        .min_by(|a, b| a.1.partial_cmp(b.1).unwrap_or(std::cmp::Ordering::Equal))
                        .map(|(id, _)| id.clone());
                    match oldest {
                        Some(o) => {
                            model.remove(&o);
                        }
                        None => continue,
                    }
                }
                let seen_s = model.get(&id).map_or(t, |&(_, s)| s.max(t));
                model.insert(id, (step, seen_s));
            }
            let ids: Vec<&String> = tracker.iter().map(|(id, _)| id).collect();
            let expected: Vec<&String> = model.keys().collect();
            assert_eq!(ids, expected, "step {step}");
        }
    }
}
