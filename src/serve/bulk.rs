//! The bulk lane: large response bodies (stored plans, CSV, session state pages) go out in
//! chunks paced on one shared timeline, so that clients downloading them cannot take the
//! machine's time from the control loops (a session step is a few hundred bytes and never
//! waits here).
//!
//! Writing a body costs the server CPU in the kernel's copy (on loopback, the receiver's as
//! well) in proportion to its bytes; unpaced, two clients re-fetching an 8.8 MB plan moved
//! 2.2 GB/s on a 2-core machine and tripled the round-trip p99 of four 50 Hz control loops
//! beside them. Paced, the lane moves at most [`BulkLane::bytes_per_s`] in total (default
//! 128 MiB/s, above a 1 Gb/s cell network's line rate, so a remote client does not notice),
//! shared round-robin: each body reserves one chunk at a time on the timeline, after every
//! chunk already reserved, so `n` concurrent downloads each get `1/n` of the rate.
//!
//! A lane idle for a while lets a body's first [`BURST_BYTES`] go at once: a typical plan of a
//! few hundred kilobytes is never delayed.

use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;

use axum::body::{Body, Bytes};
use http_body::{Frame, SizeHint};
use tokio::time::{Instant, Sleep};

/// Bodies up to this size are sent whole, unpaced (bytes).
pub const CHUNK_BYTES: usize = 64 * 1024;

/// The unused rate a lane may bank while idle, as bytes sent at once.
pub const BURST_BYTES: usize = 1 << 20;

/// The stated range of the lane's rate, MiB/s (`--bulk-mib-per-s`).
pub const RATE_RANGE_MIB_PER_S: std::ops::RangeInclusive<f64> = 1.0..=1_048_576.0;

/// One timeline shared by every large body of a server.
#[derive(Debug)]
pub struct BulkLane {
    bytes_per_s: f64,
    /// When the last reserved chunk has been paid for.
    paid_until: Mutex<Instant>,
}

impl BulkLane {
    /// A lane moving `mib_per_s` MiB/s in total (clamped into [`RATE_RANGE_MIB_PER_S`]).
    pub fn new(mib_per_s: f64) -> Arc<BulkLane> {
        let rate = if mib_per_s.is_finite() {
            mib_per_s.clamp(*RATE_RANGE_MIB_PER_S.start(), *RATE_RANGE_MIB_PER_S.end())
        } else {
            *RATE_RANGE_MIB_PER_S.start()
        };
        let bytes_per_s = rate * (1 << 20) as f64;
        let now = Instant::now();
        let banked = Duration::from_secs_f64(BURST_BYTES as f64 / bytes_per_s);
        Arc::new(BulkLane {
            bytes_per_s,
            // A new lane starts as one long idle: its burst is banked.
            paid_until: Mutex::new(now.checked_sub(banked).unwrap_or(now)),
        })
    }

    /// The lane's total rate, bytes/s.
    pub fn bytes_per_s(&self) -> f64 {
        self.bytes_per_s
    }

    /// Reserves `bytes` on the timeline and returns when they may be sent.
    fn reserve(&self, bytes: usize, now: Instant) -> Instant {
        let cost = Duration::from_secs_f64(bytes as f64 / self.bytes_per_s);
        let burst = Duration::from_secs_f64(BURST_BYTES as f64 / self.bytes_per_s);
        // A poisoned lock only means a panic elsewhere mid-update of an `Instant`: still valid.
        let mut paid = self.paid_until.lock().unwrap_or_else(|e| e.into_inner());
        let start = (*paid).max(now.checked_sub(burst).unwrap_or(now));
        *paid = start + cost;
        // The chunk may go once the lane has paid for the ones before it, less the burst.
        start.max(now)
    }

    /// `bytes` as a response body: whole when small, else paced chunks on this lane. The
    /// body states its exact length (a `Content-Length`, not chunked encoding).
    pub fn body(self: &Arc<Self>, bytes: Bytes) -> Body {
        if bytes.len() <= CHUNK_BYTES {
            return Body::from(bytes);
        }
        Body::new(PacedBody {
            rest: bytes,
            lane: Arc::clone(self),
            wait: None,
        })
    }
}

/// A body sent a chunk at a time, each chunk when its slot on the lane comes.
struct PacedBody {
    rest: Bytes,
    lane: Arc<BulkLane>,
    wait: Option<Pin<Box<Sleep>>>,
}

impl http_body::Body for PacedBody {
    type Data = Bytes;
    type Error = std::convert::Infallible;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, Self::Error>>> {
        if self.rest.is_empty() {
            return Poll::Ready(None);
        }
        let n = self.rest.len().min(CHUNK_BYTES);
        if self.wait.is_none() {
            let now = Instant::now();
            let at = self.lane.reserve(n, now);
            if at > now {
                self.wait = Some(Box::pin(tokio::time::sleep_until(at)));
            }
        }
        if let Some(wait) = self.wait.as_mut() {
            if wait.as_mut().poll(cx).is_pending() {
                return Poll::Pending;
            }
            self.wait = None;
        }
        let chunk = self.rest.split_to(n);
        Poll::Ready(Some(Ok(Frame::data(chunk))))
    }

    fn is_end_stream(&self) -> bool {
        self.rest.is_empty()
    }

    fn size_hint(&self) -> SizeHint {
        SizeHint::with_exact(self.rest.len() as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use http_body_util::BodyExt;

    #[tokio::test(start_paused = true)]
    async fn a_large_body_arrives_whole_at_the_lanes_rate() {
        let lane = BulkLane::new(1.0); // 1 MiB/s
        let data: Vec<u8> = (0..(3usize << 20)).map(|i| (i % 251) as u8).collect();
        let start = Instant::now();
        let body = lane.body(Bytes::from(data.clone()));
        assert_eq!(
            http_body::Body::size_hint(&body).exact(),
            Some(3 << 20),
            "the exact length is stated"
        );
        let got = body.collect().await.unwrap().to_bytes();
        assert_eq!(got.as_ref(), data.as_slice(), "every byte, in order");
        // 3 MiB at 1 MiB/s with 1 MiB of burst: the last chunk waits ~2 s.
        let took = start.elapsed().as_secs_f64();
        assert!((1.9..2.1).contains(&took), "took {took} s");
    }

    #[tokio::test(start_paused = true)]
    async fn concurrent_bodies_share_the_rate_round_robin() {
        let lane = BulkLane::new(1.0);
        // The banked burst is spent first (it goes to whichever body is polled first).
        lane.body(Bytes::from(vec![0u8; 1 << 20]))
            .collect()
            .await
            .unwrap();
        let a = lane.body(Bytes::from(vec![1u8; 2 << 20]));
        let b = lane.body(Bytes::from(vec![2u8; 2 << 20]));
        let start = Instant::now();
        let (ta, tb) = tokio::join!(
            async {
                a.collect().await.unwrap();
                start.elapsed().as_secs_f64()
            },
            async {
                b.collect().await.unwrap();
                start.elapsed().as_secs_f64()
            }
        );
        // 4 MiB at 1 MiB/s, a chunk of each in turn: both end near 4 s, a chunk apart.
        for t in [ta, tb] {
            assert!((3.8..4.1).contains(&t), "ended at {t} s ({ta}, {tb})");
        }
        assert!((ta - tb).abs() < 0.2, "{ta} s and {tb} s");
    }

    #[test]
    fn a_small_body_is_not_paced_and_rates_are_clamped() {
        let lane = BulkLane::new(f64::NAN);
        assert_eq!(lane.bytes_per_s(), (1 << 20) as f64);
        assert_eq!(
            BulkLane::new(1e300).bytes_per_s(),
            1_048_576.0 * (1 << 20) as f64
        );
        let small = lane.body(Bytes::from(vec![0u8; CHUNK_BYTES]));
        assert_eq!(
            http_body::Body::size_hint(&small).exact(),
            Some(CHUNK_BYTES as u64)
        );
    }
}
