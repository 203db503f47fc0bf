//! Per-stage latency histograms: fixed buckets, no allocation when recording.

use std::time::Duration;

const SUB_BUCKETS: u32 = 4; // four buckets per power of two
const BUCKETS: usize = 25 * SUB_BUCKETS as usize; // 1 µs .. ~33 s

/// A latency histogram over log-spaced buckets (4 per octave, 1 µs to ~33 s).
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    buckets: [u32; BUCKETS],
    count: u64,
    sum_us: u64,
    min_us: u64,
    max_us: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self { buckets: [0; BUCKETS], count: 0, sum_us: 0, min_us: u64::MAX, max_us: 0 }
    }
}

fn bucket_of(us: u64) -> usize {
    if us <= 1 {
        return 0;
    }
    let octave = 63 - us.leading_zeros(); // floor(log2)
    let frac = if octave >= 2 { (us >> (octave - 2)) & 0b11 } else { (us << (2 - octave)) & 0b11 };
    ((octave * SUB_BUCKETS) as usize + frac as usize).min(BUCKETS - 1)
}

fn bucket_upper_us(index: usize) -> f64 {
    let octave = index as u32 / SUB_BUCKETS;
    let frac = index as u32 % SUB_BUCKETS;
    2f64.powi(octave as i32) * (1.0 + (frac as f64 + 1.0) / SUB_BUCKETS as f64)
}

impl LatencyHistogram {
    /// Record one duration.
    pub fn record(&mut self, d: Duration) {
        self.record_us(d.as_micros().min(u128::from(u64::MAX)) as u64);
    }

    /// Record one duration given in µs.
    pub fn record_us(&mut self, us: u64) {
        self.buckets[bucket_of(us)] += 1;
        self.count += 1;
        self.sum_us += us;
        self.min_us = self.min_us.min(us);
        self.max_us = self.max_us.max(us);
    }

    /// Number of samples.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Upper edge of the bucket holding quantile `q` (0..=1), µs; 0 when empty.
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = (q.clamp(0.0, 1.0) * self.count as f64).ceil().max(1.0) as u64;
        let mut seen = 0u64;
        for (i, &n) in self.buckets.iter().enumerate() {
            seen += u64::from(n);
            if seen >= rank {
                return bucket_upper_us(i).min(self.max_us as f64);
            }
        }
        self.max_us as f64
    }

    /// Summary for reports.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            count: self.count,
            mean_us: if self.count == 0 { 0.0 } else { self.sum_us as f64 / self.count as f64 },
            min_us: if self.count == 0 { 0 } else { self.min_us },
            p50_us: self.quantile_us(0.5),
            p90_us: self.quantile_us(0.9),
            p99_us: self.quantile_us(0.99),
            max_us: self.max_us,
        }
    }
}

/// Summary of one histogram, µs (quantiles are bucket upper edges, <= 19 % above the truth).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LatencySummary {
    /// Samples.
    pub count: u64,
    /// Mean, µs.
    pub mean_us: f64,
    /// Minimum, µs.
    pub min_us: u64,
    /// Median, µs.
    pub p50_us: f64,
    /// 90th percentile, µs.
    pub p90_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Maximum, µs.
    pub max_us: u64,
}

/// The stages of one tick, each with its own histogram.
#[derive(Debug, Clone, Default)]
pub struct StageLatencies {
    /// Waiting for the camera frame (frame clock) or for the tick deadline (wall clock).
    pub frame_wait: LatencyHistogram,
    /// RGB8 -> normalised NCHW f32 (inference thread).
    pub preprocess: LatencyHistogram,
    /// Encoder forward pass (inference thread).
    pub encode: LatencyHistogram,
    /// D3RQN forward pass (inference thread).
    pub policy: LatencyHistogram,
    /// Serialising and sending this tick's MAVLink messages.
    pub send: LatencyHistogram,
    /// Whole tick, excluding the frame wait.
    pub tick: LatencyHistogram,
}

/// JSON report of all stages plus loop counters.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LatencyReport {
    /// Frame wait, µs.
    pub frame_wait: LatencySummary,
    /// Preprocess, µs.
    pub preprocess: LatencySummary,
    /// Encoder, µs.
    pub encode: LatencySummary,
    /// Policy, µs.
    pub policy: LatencySummary,
    /// Send, µs.
    pub send: LatencySummary,
    /// Tick (without frame wait), µs.
    pub tick: LatencySummary,
    /// Ticks run.
    pub ticks: u64,
    /// Ticks that ended after the next tick was due (wall clock) or took longer than one period (frame clock).
    pub overruns: u64,
}

impl std::fmt::Display for LatencyReport {
    /// A table: one row per stage, µs.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{:<11} {:>7} {:>10} {:>10} {:>10} {:>10}", "stage", "count", "mean_us", "p50_us", "p99_us", "max_us")?;
        for (name, s) in [
            ("frame_wait", &self.frame_wait),
            ("preprocess", &self.preprocess),
            ("encode", &self.encode),
            ("policy", &self.policy),
            ("send", &self.send),
            ("tick", &self.tick),
        ] {
            writeln!(f, "{:<11} {:>7} {:>10.0} {:>10.0} {:>10.0} {:>10}", name, s.count, s.mean_us, s.p50_us, s.p99_us, s.max_us)?;
        }
        write!(f, "ticks {}, overruns {}", self.ticks, self.overruns)
    }
}

impl StageLatencies {
    /// Summaries of every stage plus loop counters.
    pub fn report(&self, ticks: u64, overruns: u64) -> LatencyReport {
        LatencyReport {
            frame_wait: self.frame_wait.summary(),
            preprocess: self.preprocess.summary(),
            encode: self.encode.summary(),
            policy: self.policy.summary(),
            send: self.send.summary(),
            tick: self.tick.summary(),
            ticks,
            overruns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_bracket_the_samples() {
        let mut h = LatencyHistogram::default();
        for us in 1..=1000 {
            h.record_us(us);
        }
        let p50 = h.quantile_us(0.5);
        assert!((500.0..=620.0).contains(&p50), "{p50}");
        assert_eq!(h.summary().max_us, 1000);
    }
}
