//! Most-significant-digit bucket sort of `u64` keys, and the event camera's packet order built
//! on it.
//!
//! A packet holds ~60 000 events whose order is a function of `(t, y, x, polarity)` alone. All
//! four fit in one integer key `((t - base) << 19) | (y << 10) | (x << 1) | polarity` (x, y below
//! 512, a packet shorter than 2^44 ns), so the packet is sorted by sorting the keys and decoding
//! them: one counting pass into 4096 buckets of the leading key bits, then small sorts of the
//! buckets in parallel; the result is exactly the order of a comparison sort by the key (equal
//! keys are identical events).

use ftq_core::msg::Event;
use ftq_core::time::Nanos;

/// Bits of the leading digit: 4096 buckets, a few tens of keys each in a packet.
const DIGIT: u32 = 12;

/// Sort `keys` ascending; every key must be below `2^bits`. `tmp` is scratch space.
///
/// One most-significant-digit pass (a histogram of the leading `DIGIT` bits, then a scatter into
/// the buckets) and a comparison sort of each bucket, the buckets in parallel: every bucket is
/// small and stays in the cache, and the result is the sorted sequence (buckets are ordered by
/// their leading digit, keys inside a bucket by the sort).
pub(crate) fn sort_u64(keys: &mut Vec<u64>, tmp: &mut Vec<u64>, bits: u32) {
    use rayon::prelude::*;
    let n = keys.len();
    if n < 2 {
        return;
    }
    let shift = bits.saturating_sub(DIGIT);
    let buckets = 1usize << bits.min(DIGIT);
    let mut start = vec![0usize; buckets + 1];
    for &k in keys.iter() {
        start[(k >> shift) as usize + 1] += 1;
    }
    for b in 0..buckets {
        start[b + 1] += start[b];
    }
    tmp.clear();
    tmp.resize(n, 0);
    let mut next = start.clone();
    for &k in keys.iter() {
        let d = (k >> shift) as usize;
        // SAFETY: `next[d]` runs from the start of bucket `d` to its end (the prefix sums of
        // the counts), so it stays below `n = tmp.len()`.
        unsafe { *tmp.get_unchecked_mut(next[d]) = k };
        next[d] += 1;
    }
    let mut parts = Vec::with_capacity(buckets);
    let mut rest: &mut [u64] = tmp;
    for b in 0..buckets {
        let (head, tail) = rest.split_at_mut(start[b + 1] - start[b]);
        if head.len() > 1 {
            parts.push(head);
        }
        rest = tail;
    }
    parts
        .par_iter_mut()
        .with_min_len(64)
        .for_each(|p| p.sort_unstable());
    std::mem::swap(keys, tmp);
}

/// Sort `events` by `(t, y, x, polarity)`. Uses the key sort when every event fits the key
/// (pixels below 512, times in `[base, base + 2^44)` with `base` a little before the earliest);
/// otherwise a comparison sort by the same tuple (identical order).
pub(crate) fn sort_events(events: &mut [Event]) {
    let Some(t_min) = events.iter().map(|e| e.t_ns).min() else {
        return;
    };
    let t_max = events.iter().map(|e| e.t_ns).max().unwrap_or(t_min);
    let base: Nanos = t_min;
    let span = (t_max - base) as u64;
    let fits = span < 1 << 44 && events.iter().all(|e| e.x < 512 && e.y < 512);
    if !fits {
        events.sort_unstable_by_key(|e| (e.t_ns, e.y, e.x, e.polarity));
        return;
    }
    let mut keys: Vec<u64> = events
        .iter()
        .map(|e| {
            (((e.t_ns - base) as u64) << 19)
                | ((e.y as u64) << 10)
                | ((e.x as u64) << 1)
                | e.polarity as u64
        })
        .collect();
    let bits = 64 - (span << 19 | ((1 << 19) - 1)).leading_zeros();
    let mut tmp = Vec::new();
    sort_u64(&mut keys, &mut tmp, bits);
    for (e, &k) in events.iter_mut().zip(&keys) {
        *e = Event {
            t_ns: base + (k >> 19) as Nanos,
            y: ((k >> 10) & 511) as u16,
            x: ((k >> 1) & 511) as u16,
            polarity: k & 1 == 1,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ftq_core::rng::Rng;

    #[test]
    fn keys_sort_like_the_standard_sort() {
        let mut r = Rng::new(5);
        for (n, bits) in [(0, 8), (1, 8), (7, 3), (5000, 42), (20000, 64), (3000, 11)] {
            let mut a: Vec<u64> = (0..n)
                .map(|_| {
                    let v = r.next_u64();
                    if bits == 64 { v } else { v & ((1 << bits) - 1) }
                })
                .collect();
            // Some duplicates.
            if n > 10 {
                a[3] = a[9];
            }
            let mut b = a.clone();
            b.sort_unstable();
            sort_u64(&mut a, &mut Vec::new(), bits);
            assert_eq!(a, b, "n {n} bits {bits}");
        }
    }

    #[test]
    fn events_sort_by_time_row_column_polarity() {
        let mut r = Rng::new(6);
        let mk = |r: &mut Rng, t0: Nanos, span: u64, xy: u64| Event {
            t_ns: t0 + r.below(span) as Nanos,
            x: r.below(xy) as u16,
            y: r.below(xy) as u16,
            polarity: r.chance(0.5),
        };
        // Key path (negative base included) and fallback path (a wide pixel index).
        for (t0, span, xy) in [(-3_000, 5_000_000, 346), (10_000, 50, 4), (0, 1000, 600)] {
            let mut a: Vec<Event> = (0..4000).map(|_| mk(&mut r, t0, span, xy)).collect();
            let mut b = a.clone();
            b.sort_unstable_by_key(|e| (e.t_ns, e.y, e.x, e.polarity));
            sort_events(&mut a);
            assert_eq!(a, b);
        }
    }
}
