//! Bounded, streaming reductions of a log's samples for the flight review: however long the
//! log, each reduction holds a fixed number of values, so `quadd report` reads a log of any
//! size in bounded memory.
//!
//! * [`Decimated`]: a time series as buckets of consecutive samples, each keeping its first,
//!   minimum, maximum and last sample and the first non-finite one (a gap); when
//!   [`KEPT_BUCKETS`] are full, neighbours merge (each bucket then covers twice the samples).
//!   Spikes and gaps survive, as in [`super::plot::decimate`], which then draws them.
//! * [`Thinned`]: a curve that is not a function of time (the path): every k-th row, k
//!   doubling when [`KEPT_ROWS`] are full, and always the last row.
//! * [`Hist`]: a histogram of non-negative values in [`FINE_BINS`] bins whose width doubles
//!   (neighbours merge) when a value falls beyond the last: every count is kept.

/// Buckets a [`Decimated`] keeps (twice the plot's, so the plot's own decimation still picks
/// extremes).
pub const KEPT_BUCKETS: usize = 2 * super::plot::BUCKETS;

/// Rows a [`Thinned`] keeps.
pub const KEPT_ROWS: usize = 4096;

/// Bins of a [`Hist`].
pub const FINE_BINS: usize = 4096;

/// Largest magnitude reduced as a number; beyond it (1e308 and the like) a value is treated
/// as not representable on a plot: a gap in a series, off-scale in a histogram.
pub const MAX_PLOTTED: f64 = 1e300;

/// Whether `v` can be drawn.
#[must_use]
pub fn plottable(v: f64) -> bool {
    v.is_finite() && v.abs() <= MAX_PLOTTED
}

#[derive(Debug, Clone, Copy)]
struct Bucket {
    first: (f64, f64),
    last: (f64, f64),
    min: Option<(f64, f64)>,
    max: Option<(f64, f64)>,
    gap: Option<f64>,
    n: u64,
}

impl Bucket {
    fn new(t: f64, y: f64) -> Self {
        let ok = plottable(y);
        Self {
            first: (t, y),
            last: (t, y),
            min: ok.then_some((t, y)),
            max: ok.then_some((t, y)),
            gap: (!ok).then_some(t),
            n: 1,
        }
    }

    fn add(&mut self, t: f64, y: f64) {
        self.last = (t, y);
        self.n += 1;
        if !plottable(y) {
            self.gap.get_or_insert(t);
            return;
        }
        if self.min.is_none_or(|m| y < m.1) {
            self.min = Some((t, y));
        }
        if self.max.is_none_or(|m| y > m.1) {
            self.max = Some((t, y));
        }
    }

    fn merge(a: Self, b: Self) -> Self {
        let lower = |x: Option<(f64, f64)>, y: Option<(f64, f64)>| match (x, y) {
            (Some(p), Some(q)) => Some(if q.1 < p.1 { q } else { p }),
            (p, q) => p.or(q),
        };
        let higher = |x: Option<(f64, f64)>, y: Option<(f64, f64)>| match (x, y) {
            (Some(p), Some(q)) => Some(if q.1 > p.1 { q } else { p }),
            (p, q) => p.or(q),
        };
        Self {
            first: a.first,
            last: b.last,
            min: lower(a.min, b.min),
            max: higher(a.max, b.max),
            gap: a.gap.or(b.gap),
            n: a.n + b.n,
        }
    }

    /// Its points in time order (a gap as NaN), without repeats.
    fn points(&self, out: &mut Vec<(f64, f64)>) {
        let mut p: Vec<(f64, f64)> = [Some(self.first), self.min, self.max, Some(self.last)]
            .into_iter()
            .flatten()
            .chain(self.gap.map(|t| (t, f64::NAN)))
            .map(|(t, y)| (t, if plottable(y) { y } else { f64::NAN }))
            .collect();
        p.sort_by(|a, b| a.0.total_cmp(&b.0));
        for q in p {
            if out
                .last()
                .is_none_or(|l| l.0.to_bits() != q.0.to_bits() || l.1.to_bits() != q.1.to_bits())
            {
                out.push(q);
            }
        }
    }
}

/// A time series reduced as it streams in (see the module documentation).
#[derive(Debug, Clone, Default)]
pub struct Decimated {
    done: Vec<Bucket>,
    cur: Option<Bucket>,
    per: u64,
    len: u64,
}

impl Decimated {
    /// Adds sample `y` at time `t` [s].
    pub fn push(&mut self, t: f64, y: f64) {
        self.per = self.per.max(1);
        self.len += 1;
        let full = match &mut self.cur {
            None => {
                let b = Bucket::new(t, y);
                let full = b.n >= self.per;
                self.cur = Some(b);
                full
            }
            Some(b) => {
                b.add(t, y);
                b.n >= self.per
            }
        };
        if full && let Some(b) = self.cur.take() {
            self.done.push(b);
            if self.done.len() >= KEPT_BUCKETS {
                self.done = self
                    .done
                    .chunks(2)
                    .map(|c| match c {
                        [a, b] => Bucket::merge(*a, *b),
                        [a] => *a,
                        _ => unreachable!("chunks(2) yields one or two"),
                    })
                    .collect();
                self.per *= 2;
            }
        }
    }

    /// Samples pushed.
    #[must_use]
    pub fn len(&self) -> u64 {
        self.len
    }

    /// Whether no sample was pushed.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The kept points in time order: (times [s], values), non-plottable values as NaN.
    #[must_use]
    pub fn points(&self) -> (Vec<f64>, Vec<f64>) {
        let mut p = Vec::with_capacity((self.done.len() + 1) * 5);
        for b in self.done.iter().chain(&self.cur) {
            b.points(&mut p);
        }
        p.into_iter().unzip()
    }

    /// Count of kept points (bounded by 5 × [`KEPT_BUCKETS`]).
    #[must_use]
    pub fn kept(&self) -> usize {
        self.points().0.len()
    }
}

/// Rows of a curve kept every k-th (see the module documentation).
#[derive(Debug, Clone)]
pub struct Thinned<const N: usize> {
    rows: Vec<[f64; N]>,
    /// The last row pushed when it was not kept.
    last: Option<[f64; N]>,
    every: u64,
    seen: u64,
}

impl<const N: usize> Default for Thinned<N> {
    fn default() -> Self {
        Self {
            rows: Vec::new(),
            last: None,
            every: 1,
            seen: 0,
        }
    }
}

impl<const N: usize> Thinned<N> {
    /// Adds one row.
    pub fn push(&mut self, row: [f64; N]) {
        if self.seen.is_multiple_of(self.every) && self.rows.len() >= KEPT_ROWS {
            {
                let mut i = 0;
                self.rows.retain(|_| {
                    i += 1;
                    i % 2 == 1
                });
                self.every *= 2;
            }
        }
        if self.seen.is_multiple_of(self.every) {
            self.rows.push(row);
            self.last = None;
        } else {
            self.last = Some(row);
        }
        self.seen += 1;
    }

    /// Column `k` of the kept rows and the last row.
    #[must_use]
    pub fn column(&self, k: usize) -> Vec<f64> {
        self.rows
            .iter()
            .chain(self.last.as_ref())
            .map(|r| if plottable(r[k]) { r[k] } else { f64::NAN })
            .collect()
    }

    /// Rows pushed.
    #[must_use]
    pub fn len(&self) -> u64 {
        self.seen
    }

    /// Whether no row was pushed.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.seen == 0
    }
}

/// A histogram of non-negative values (see the module documentation).
#[derive(Debug, Clone, Default)]
pub struct Hist {
    /// Bin width (0 before the first value).
    width: f64,
    bins: Vec<u64>,
    /// Values counted.
    pub n: u64,
    /// Values not counted: negative, non-finite or beyond [`MAX_PLOTTED`].
    pub off_scale: u64,
    /// Largest value counted.
    pub max: f64,
}

impl Hist {
    /// Counts `v`.
    pub fn push(&mut self, v: f64) {
        if !plottable(v) || v < 0.0 {
            self.off_scale += 1;
            return;
        }
        if self.bins.is_empty() {
            self.bins = vec![0; FINE_BINS];
            // The first value lands mid-range.
            self.width = (2.0 * v).max(1e-9) / FINE_BINS as f64;
        }
        while v >= self.width * FINE_BINS as f64 {
            let merged: Vec<u64> = self.bins.chunks(2).map(|c| c.iter().sum()).collect();
            self.bins.fill(0);
            self.bins[..merged.len()].copy_from_slice(&merged);
            self.width *= 2.0;
        }
        let i = ((v / self.width) as usize).min(FINE_BINS - 1);
        self.bins[i] += 1;
        self.n += 1;
        self.max = self.max.max(v);
    }

    /// The counts as (bin centre, count) of the non-empty bins.
    #[must_use]
    pub fn weighted(&self) -> Vec<(f64, u64)> {
        self.bins
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(i, c)| ((i as f64 + 0.5) * self.width, *c))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_series_keeps_its_extremes_and_gaps_in_bounded_memory() {
        // GIVEN a million samples of a sine with one spike each way and one NaN
        let mut d = Decimated::default();
        let n = 1_000_000u32;
        for i in 0..n {
            let t = f64::from(i) * 1e-3;
            let y = match i {
                123_456 => 50.0,
                654_321 => -50.0,
                777_777 => f64::NAN,
                900_000 => 1e308,
                _ => (t * 0.7).sin(),
            };
            d.push(t, y);
        }
        // THEN at most 5 points per kept bucket remain, in time order, with both spikes, a gap
        // at the NaN and none at the non-plottable 1e308 drawn as a number
        let (t, y) = d.points();
        assert_eq!(d.len(), u64::from(n));
        assert!(t.len() <= 5 * KEPT_BUCKETS, "{}", t.len());
        assert!(t.windows(2).all(|w| w[0] <= w[1]));
        assert!(y.contains(&50.0) && y.contains(&-50.0));
        assert!(
            t.iter()
                .zip(&y)
                .any(|(t, y)| (*t - 777.777).abs() < 1e-9 && y.is_nan())
        );
        assert!(y.iter().all(|v| v.is_nan() || v.abs() <= 50.0));
        assert_eq!((t[0], *t.last().unwrap()), (0.0, f64::from(n - 1) * 1e-3));
    }

    #[test]
    fn thinning_and_the_histogram_are_bounded_and_keep_every_count() {
        let mut p = Thinned::<2>::default();
        let mut h = Hist::default();
        for i in 0..100_000u32 {
            p.push([f64::from(i), -f64::from(i)]);
            h.push(f64::from(i % 1000) + 0.5);
        }
        h.push(1e6);
        h.push(-1.0);
        h.push(f64::INFINITY);
        let c = p.column(0);
        assert!(c.len() <= KEPT_ROWS + 1);
        assert_eq!((c[0], *c.last().unwrap()), (0.0, 99_999.0));
        assert_eq!(h.n, 100_001);
        assert_eq!(h.off_scale, 2);
        assert_eq!(h.weighted().iter().map(|w| w.1).sum::<u64>(), 100_001);
        assert_eq!(h.max, 1e6);
    }
}
