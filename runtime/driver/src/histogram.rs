//! A preallocated latency histogram: 1 µs buckets up to 20 ms.

/// Counts of latencies, in 1 µs buckets; the loop only increments.
#[derive(Debug, Clone)]
pub struct Histogram {
    buckets: Vec<u32>,
    overflow: u64,
    count: u64,
    max_ns: u64,
}

const BUCKETS: usize = 20_000;

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram (allocates once, here).
    pub fn new() -> Self {
        Self {
            buckets: vec![0; BUCKETS],
            overflow: 0,
            count: 0,
            max_ns: 0,
        }
    }

    /// Adds one latency.
    pub fn record(&mut self, ns: u64) {
        let us = (ns / 1000) as usize;
        match self.buckets.get_mut(us) {
            Some(b) => *b = b.saturating_add(1),
            None => self.overflow += 1,
        }
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// How many latencies were recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The largest latency, µs.
    pub fn max_us(&self) -> f64 {
        self.max_ns as f64 / 1000.0
    }

    /// The `q` quantile (0..1), µs, as `tonus_stats` defines it: the upper
    /// edge of the bucket holding that sample (at most the largest); 0 when
    /// empty.
    pub fn quantile_us(&self, q: f64) -> f64 {
        let Some(index) = tonus_stats::quantile_index(self.count as usize, q) else {
            return 0.0;
        };
        let mut seen = 0u64;
        for (us, &n) in self.buckets.iter().enumerate() {
            seen += n as u64;
            if seen > index as u64 {
                return ((us + 1) as f64).min(self.max_us());
            }
        }
        self.max_us()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_uniform_sample() {
        let mut h = Histogram::new();
        for us in 1..=1000u64 {
            h.record(us * 1000 - 500);
        }
        assert_eq!(h.count(), 1000);
        // Index 499.5 -> 500: the 501st sample, 500.5 µs, in bucket 500.
        assert_eq!(h.quantile_us(0.5), 501.0);
        // Index 989.01 -> 989: 989.5 µs.
        assert_eq!(h.quantile_us(0.99), 990.0);
        assert_eq!(h.quantile_us(0.0), 1.0);
        assert_eq!(h.max_us(), 999.5);
        h.record(50_000_000);
        assert_eq!(h.max_us(), 50_000.0);
        assert_eq!(h.quantile_us(1.0), 50_000.0);
    }
}
