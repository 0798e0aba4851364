//! Loop statistics without allocation in the tick: a fixed 1 µs-bin histogram (allocated once)
//! gives p50 / p99, the exact maximum is tracked alongside.

/// Histogram range [µs]; longer samples land in the last bin (the max stays exact).
pub const RANGE_US: usize = 200_000;

/// A histogram of durations in 1 µs bins.
#[derive(Debug, Clone)]
pub struct Histogram {
    bins: Vec<u32>,
    count: u64,
    max_us: f64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram (allocates its bins once).
    pub fn new() -> Self {
        Self {
            bins: vec![0; RANGE_US + 1],
            count: 0,
            max_us: 0.0,
        }
    }

    /// Adds a sample [µs] (no allocation).
    #[inline]
    pub fn add(&mut self, us: f64) {
        let us = if us.is_finite() { us.max(0.0) } else { 0.0 };
        let i = (us.round() as usize).min(RANGE_US);
        self.bins[i] = self.bins[i].saturating_add(1);
        self.count += 1;
        if us > self.max_us {
            self.max_us = us;
        }
    }

    /// Samples so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `p`-quantile (0..=1) [µs], to the bin (1 µs); 0 when empty.
    pub fn quantile(&self, p: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((p.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &n) in self.bins.iter().enumerate() {
            seen += u64::from(n);
            if seen >= rank {
                return (i as f64).min(self.max_us);
            }
        }
        self.max_us
    }

    /// The exact maximum [µs].
    pub fn max(&self) -> f64 {
        self.max_us
    }
}

/// p50 / p99 / max of a histogram [µs].
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Percentiles {
    /// Median [µs].
    pub p50: f64,
    /// 99th percentile [µs].
    pub p99: f64,
    /// Maximum [µs].
    pub max: f64,
}

impl From<&Histogram> for Percentiles {
    fn from(h: &Histogram) -> Self {
        Self {
            p50: h.quantile(0.5),
            p99: h.quantile(0.99),
            max: h.max(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_match_a_sorted_reference() {
        let mut h = Histogram::new();
        let samples: Vec<f64> = (0..1000).map(|i| f64::from((i * 37) % 1000)).collect();
        for s in &samples {
            h.add(*s);
        }
        let mut sorted = samples.clone();
        sorted.sort_by(f64::total_cmp);
        assert_eq!(h.quantile(0.5), sorted[499]);
        assert_eq!(h.quantile(0.99), sorted[989]);
        assert_eq!(h.max(), 999.0);
        h.add(1e9);
        assert_eq!(h.max(), 1e9);
    }
}
