//! The service's counters in Prometheus form: requests by route and status, latency by route,
//! pipeline stage durations (the protocols add their own gauges when they render `/metrics`).

/// Counts per bucket, sum (s) and count of one histogram.
type Histogram = ([u64; 9], f64, u64);

const BUCKETS: [f64; 9] = [0.005, 0.01, 0.02, 0.04, 0.08, 0.16, 0.32, 0.64, 1.28];

#[derive(Default)]
pub struct Metrics {
    /// (route, status) → count
    requests: std::collections::BTreeMap<(String, u16), u64>,
    /// route → latency histogram
    latency: std::collections::BTreeMap<String, Histogram>,
    /// pipeline stage → duration histogram (pick and locate requests)
    stages: std::collections::BTreeMap<&'static str, Histogram>,
}

fn observe_into(h: &mut Histogram, secs: f64) {
    if let Some(i) = BUCKETS.iter().position(|b| secs <= *b) {
        h.0[i] += 1;
    }
    h.1 += secs;
    h.2 += 1;
}

fn histogram_text(out: &mut String, name: &str, label: &str, key: &str, (counts, sum, n): &Histogram) {
    let mut acc = 0;
    for (b, c) in BUCKETS.iter().zip(counts) {
        acc += c;
        *out += &format!("{name}_bucket{{{label}=\"{key}\",le=\"{b}\"}} {acc}\n");
    }
    *out += &format!("{name}_bucket{{{label}=\"{key}\",le=\"+Inf\"}} {n}\n");
    *out += &format!("{name}_sum{{{label}=\"{key}\"}} {sum}\n{name}_count{{{label}=\"{key}\"}} {n}\n");
}

impl Metrics {
    pub(crate) fn record_stages(&mut self, t: &crate::perception::StageTimings) {
        for (stage, ms) in t.stages() {
            observe_into(self.stages.entry(stage).or_insert(([0; 9], 0.0, 0)), ms / 1e3);
        }
    }

    /// One answered request of `route` (`other` for unknown paths).
    pub(crate) fn record_request(&mut self, route: String, status: u16, secs: f64) {
        *self.requests.entry((route.clone(), status)).or_default() += 1;
        observe_into(self.latency.entry(route).or_insert(([0; 9], 0.0, 0)), secs);
    }

    /// The requests, latencies and stage durations as Prometheus text.
    pub(crate) fn text(&self) -> String {
        let mut out = String::from("# TYPE workcell_requests_total counter\n");
        for ((route, status), n) in &self.requests {
            out += &format!("workcell_requests_total{{route=\"{route}\",status=\"{status}\"}} {n}\n");
        }
        out += "# TYPE workcell_request_duration_seconds histogram\n";
        for (route, h) in &self.latency {
            histogram_text(&mut out, "workcell_request_duration_seconds", "route", route, h);
        }
        out += "# TYPE workcell_stage_duration_seconds histogram\n";
        for (stage, h) in &self.stages {
            histogram_text(&mut out, "workcell_stage_duration_seconds", "stage", stage, h);
        }
        out
    }
}
