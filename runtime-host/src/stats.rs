//! Latency statistics: a fixed-size log-linear histogram (constant-time, allocation-free
//! recording for the serving loop) and exact percentiles of a sample set (for benchmarks).

/// Sub-buckets per power of two; the relative bucket width is at most `1 / SUB`.
const SUB: u64 = 16;
const SUB_BITS: u32 = 4;
/// Buckets cover `0 ..= 2^40` ns (about 18 minutes); larger values land in the last bucket.
const BUCKETS: usize = ((40 - SUB_BITS as usize + 1) * SUB as usize) + SUB as usize;

/// Histogram of durations in nanoseconds, accurate to about 6 %.
#[derive(Clone)]
pub struct Histogram {
    counts: Box<[u64; BUCKETS]>,
    total: u64,
    max: u64,
}

impl std::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Histogram")
            .field("total", &self.total)
            .field("max", &self.max)
            .finish()
    }
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

fn bucket_of(ns: u64) -> usize {
    if ns < SUB {
        return ns as usize;
    }
    let e = 63 - ns.leading_zeros(); // >= SUB_BITS
    let mantissa = (ns >> (e - SUB_BITS)) & (SUB - 1);
    let index = ((e - SUB_BITS + 1) as u64 * SUB + mantissa) as usize;
    index.min(BUCKETS - 1)
}

fn bucket_floor(index: usize) -> u64 {
    let index = index as u64;
    if index < SUB {
        return index;
    }
    let e = index / SUB - 1 + SUB_BITS as u64;
    let mantissa = index % SUB;
    (SUB + mantissa) << (e - SUB_BITS as u64)
}

impl Histogram {
    /// An empty histogram.
    pub fn new() -> Self {
        Self {
            counts: Box::new([0; BUCKETS]),
            total: 0,
            max: 0,
        }
    }

    /// Records one duration.
    pub fn record(&mut self, ns: u64) {
        self.counts[bucket_of(ns)] += 1;
        self.total += 1;
        self.max = self.max.max(ns);
    }

    /// Number of recorded values.
    pub fn count(&self) -> u64 {
        self.total
    }

    /// Largest recorded value.
    pub fn max(&self) -> u64 {
        self.max
    }

    /// Lower edge of the bucket holding quantile `q` (0..=1); 0 when empty.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return bucket_floor(i).min(self.max);
            }
        }
        self.max
    }

    /// Forgets every value.
    pub fn clear(&mut self) {
        self.counts.fill(0);
        self.total = 0;
        self.max = 0;
    }
}

/// Exact quantile `q` of sorted samples (nearest rank); 0 for an empty slice.
pub fn exact_quantile(sorted: &[u64], q: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let rank = ((q.clamp(0.0, 1.0) * sorted.len() as f64).ceil() as usize).max(1);
    sorted[rank.min(sorted.len()) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_monotone_and_tight() {
        let mut last = 0;
        for ns in (0..100_000u64).chain([1 << 30, 1 << 39, u64::MAX]) {
            let b = bucket_of(ns);
            assert!(b >= last && b < BUCKETS);
            last = b;
            let floor = bucket_floor(b);
            assert!(floor <= ns, "{ns} -> {b} floor {floor}");
            if ns < 1 << 40 {
                assert!(ns - floor <= ns / SUB, "{ns} floor {floor}");
            }
        }
    }

    #[test]
    fn quantiles() {
        let mut h = Histogram::new();
        assert_eq!(h.quantile(0.5), 0);
        for ns in 1..=1000 {
            h.record(ns);
        }
        let p50 = h.quantile(0.5);
        assert!((470..=500).contains(&p50), "{p50}");
        assert!(h.quantile(1.0) <= 1000 && h.quantile(1.0) > 930);
        assert_eq!(h.count(), 1000);
        h.clear();
        assert_eq!((h.count(), h.max()), (0, 0));
        let sorted: Vec<u64> = (1..=1000).collect();
        assert_eq!(exact_quantile(&sorted, 0.5), 500);
        assert_eq!(exact_quantile(&sorted, 0.999), 999);
        assert_eq!(exact_quantile(&[], 0.5), 0);
    }
}
