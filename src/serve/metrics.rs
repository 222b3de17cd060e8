//! `GET /metrics`: the service's counters, gauges and latency histograms in the Prometheus /
//! OpenMetrics text format (`prometheus-client`).
//!
//! | metric | labels | what |
//! | --- | --- | --- |
//! | `armplan_http_requests_total` | `route`, `status` | requests answered (the route template, e.g. `/v1/plans/{plan_id}`; `unmatched` otherwise) |
//! | `armplan_http_request_duration_seconds` | `route` | from the request's arrival to its response |
//! | `armplan_plans_total` | `planner`, `code` | plans finished (`OK` or the outcome code) |
//! | `armplan_stage_duration_seconds` | `stage` | `queue` (waiting for a planning slot), `plan` (planner and arm stages), `serialisation` |
//! | `armplan_queue_depth` | | plans admitted and waiting for a slot |
//! | `armplan_plans_running` | | plans being planned |
//! | `armplan_store_bytes`, `armplan_store_plans` | | what the plan store holds |
//! | `armplan_connections_open` | | open HTTP connections |
//! | `armplan_connections_refused_total` | | connections answered 503 at the connection cap |

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RouteStatus {
    pub route: String,
    pub status: u16,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct Route {
    pub route: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct Outcome {
    pub planner: String,
    pub code: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct StageLabel {
    pub stage: String,
}

/// Latency buckets: 0.5 ms to ~16 s, doubling.
fn latency() -> Histogram {
    Histogram::new(exponential_buckets(0.0005, 2.0, 16))
}

/// Every metric of the service, shared by requests.
#[derive(Debug)]
pub struct Metrics {
    registry: Registry,
    pub requests: Family<RouteStatus, Counter>,
    pub request_seconds: Family<Route, Histogram, fn() -> Histogram>,
    pub plans: Family<Outcome, Counter>,
    pub stage_seconds: Family<StageLabel, Histogram, fn() -> Histogram>,
    pub queue_depth: Gauge,
    pub plans_running: Gauge,
    pub store_bytes: Gauge,
    pub store_plans: Gauge,
    pub connections_open: Gauge,
    pub connections_refused: Counter,
}

impl Default for Metrics {
    fn default() -> Self {
        let mut registry = Registry::with_prefix("armplan");
        let requests = Family::<RouteStatus, Counter>::default();
        let request_seconds = Family::<Route, Histogram, fn() -> Histogram>::new_with_constructor(
            latency as fn() -> Histogram,
        );
        let plans = Family::<Outcome, Counter>::default();
        let stage_seconds =
            Family::<StageLabel, Histogram, fn() -> Histogram>::new_with_constructor(
                latency as fn() -> Histogram,
            );
        let (queue_depth, plans_running, store_bytes, store_plans, connections_open) = (
            Gauge::default(),
            Gauge::default(),
            Gauge::default(),
            Gauge::default(),
            Gauge::default(),
        );
        let connections_refused = Counter::default();
        registry.register("http_requests", "HTTP requests answered", requests.clone());
        registry.register(
            "http_request_duration_seconds",
            "From a request's arrival to its response",
            request_seconds.clone(),
        );
        registry.register(
            "plans",
            "Plans finished, by planner and outcome code",
            plans.clone(),
        );
        registry.register(
            "stage_duration_seconds",
            "Time per stage of a plan request",
            stage_seconds.clone(),
        );
        registry.register(
            "queue_depth",
            "Plans waiting for a slot",
            queue_depth.clone(),
        );
        registry.register(
            "plans_running",
            "Plans being planned",
            plans_running.clone(),
        );
        registry.register(
            "store_bytes",
            "Bytes of plan text in the store",
            store_bytes.clone(),
        );
        registry.register("store_plans", "Plans in the store", store_plans.clone());
        registry.register(
            "connections_open",
            "Open HTTP connections",
            connections_open.clone(),
        );
        registry.register(
            "connections_refused",
            "Connections refused at the connection cap",
            connections_refused.clone(),
        );
        Metrics {
            registry,
            requests,
            request_seconds,
            plans,
            stage_seconds,
            queue_depth,
            plans_running,
            store_bytes,
            store_plans,
            connections_open,
            connections_refused,
        }
    }
}

impl Metrics {
    /// Observes `seconds` for `stage`.
    pub fn stage(&self, stage: &str, seconds: f64) {
        self.stage_seconds
            .get_or_create(&StageLabel {
                stage: stage.to_owned(),
            })
            .observe(seconds);
    }

    /// Counts a finished plan.
    pub fn plan(&self, planner: &str, code: &str) {
        self.plans
            .get_or_create(&Outcome {
                planner: planner.to_owned(),
                code: code.to_owned(),
            })
            .inc();
    }

    /// The text exposition.
    pub fn encode(&self) -> String {
        let mut out = String::new();
        // Writing into a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut out, &self.registry);
        out
    }
}

/// Adds 1 to a gauge until dropped (requests queued, plans running, connections open).
pub struct GaugeGuard(prometheus_client::metrics::gauge::Gauge);

impl GaugeGuard {
    pub fn new(g: &prometheus_client::metrics::gauge::Gauge) -> GaugeGuard {
        g.inc();
        GaugeGuard(g.clone())
    }
}

impl Drop for GaugeGuard {
    fn drop(&mut self) {
        self.0.dec();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_exposition_names_every_family_with_its_labels() {
        let m = Metrics::default();
        m.requests
            .get_or_create(&RouteStatus {
                route: "/v1/plans".into(),
                status: 200,
            })
            .inc();
        m.plan("sds", "OK");
        m.stage("queue", 0.002);
        m.store_bytes.set(1234);
        let text = m.encode();
        assert!(
            text.contains(r#"armplan_http_requests_total{route="/v1/plans",status="200"} 1"#),
            "{text}"
        );
        assert!(text.contains(r#"armplan_plans_total{planner="sds",code="OK"} 1"#));
        assert!(text.contains(r#"armplan_stage_duration_seconds_count{stage="queue"} 1"#));
        assert!(text.contains("armplan_store_bytes 1234"));
        assert!(text.contains("# EOF"));
    }
}
