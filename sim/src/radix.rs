//! Most-significant-digit bucket sort of packed event keys: the event camera's packet order.
//!
//! A packet holds ~100 000 events whose order is a function of `(t, y, x, polarity)` alone. All
//! four fit in one integer key ([`EventKey`]): `(t << (1 + bx + by)) | (y << (1 + bx)) | (x << 1)
//! | polarity`, with `t` the time (ns) after a base a little before the packet's start and `bx`,
//! `by` the bits of the array's width and height (9 and 9 for 346 x 260, leaving 45 bits of
//! nanoseconds: 9.7 hours). The pixel loops write these 8-byte keys directly (no 16-byte event
//! record until the packet is ordered), so the order is the order of the keys.
//!
//! [`sort_parts`] sorts the tiles' key lists as one sequence, every pass parallel: each of a
//! few groups of tiles counts its keys per bucket of the leading [`DIGIT`] bits (4096 buckets,
//! a few tens of keys each in a packet), the prefix sums over (bucket, group) give every group
//! its own write position in every bucket, the groups scatter their keys in parallel, and the
//! buckets are sorted (small, in cache) in parallel. Buckets are ordered by their leading digit
//! and keys inside a bucket by the sort, so the result is the sorted sequence, whatever the
//! grouping or the thread count (equal keys are identical events).

use ftq_core::msg::Event;
use ftq_core::time::Nanos;
use rayon::prelude::*;

/// Bits of the leading digit: 4096 buckets.
pub(crate) const DIGIT: u32 = 12;

/// Groups of parts that count and scatter their keys in parallel.
const GROUPS: usize = 8;

/// Layout of a packed event key for an array of a given size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct EventKey {
    /// Bits of the column and of the row index.
    bx: u32,
    by: u32,
}

impl EventKey {
    /// The layout for a `w x h` array (`w`, `h` at most 65 536).
    pub fn for_size(w: usize, h: usize) -> Self {
        let bits = |n: usize| (usize::BITS - n.saturating_sub(1).leading_zeros()).max(1);
        EventKey {
            bx: bits(w),
            by: bits(h),
        }
    }

    fn shift_t(&self) -> u32 {
        1 + self.bx + self.by
    }

    /// The largest key time (ns).
    pub fn max_t(&self) -> Nanos {
        ((1u64 << (64 - self.shift_t())) - 1) as Nanos
    }

    /// Key bits of keys whose time is at most `t_max` (ns).
    pub fn bits(&self, t_max: Nanos) -> u32 {
        let top = ((t_max.max(0) as u64) << self.shift_t()) | ((1u64 << self.shift_t()) - 1);
        64 - top.leading_zeros()
    }

    /// The key of an event at key time `t` (ns, clamped at 0; at most [`Self::max_t`]) at pixel
    /// `(x, y)` with polarity `p`.
    #[inline(always)]
    pub fn pack(&self, t: Nanos, x: u16, y: u16, p: bool) -> u64 {
        ((t.max(0) as u64) << self.shift_t())
            | ((y as u64) << (1 + self.bx))
            | ((x as u64) << 1)
            | p as u64
    }

    /// The event of key `k`, its time `base + t`.
    #[inline(always)]
    pub fn unpack(&self, k: u64, base: Nanos) -> Event {
        Event {
            t_ns: base + (k >> self.shift_t()) as Nanos,
            y: ((k >> (1 + self.bx)) & ((1 << self.by) - 1)) as u16,
            x: ((k >> 1) & ((1 << self.bx) - 1)) as u16,
            polarity: k & 1 == 1,
        }
    }
}

/// A pointer the scatter's groups share; each writes only its own positions.
struct Dest(*mut u64);
// SAFETY: the groups write disjoint positions (see `sort_parts`).
unsafe impl Sync for Dest {}

/// The buffers of [`sort_parts`], kept from call to call (no fresh pages per packet).
#[derive(Debug, Clone, Default)]
pub(crate) struct SortScratch {
    /// The sorted keys.
    pub keys: Vec<u64>,
    /// The start of every bucket in `keys` (`buckets + 1` entries, the last the total).
    pub start: Vec<usize>,
    counts: Vec<Vec<usize>>,
    next: Vec<Vec<usize>>,
}

/// The keys of all `parts` in ascending order into `s.keys`, and the start of every bucket of
/// the leading `DIGIT` bits in it into `s.start`. Every key must be below `2^bits` (a larger
/// key panics at its bucket index).
pub(crate) fn sort_parts(parts: &[&[u64]], bits: u32, s: &mut SortScratch) {
    let n: usize = parts.iter().map(|p| p.len()).sum();
    let shift = bits.saturating_sub(DIGIT);
    let buckets = 1usize << bits.min(DIGIT);
    // Contiguous groups of parts of about n / GROUPS keys.
    let mut groups: Vec<&[&[u64]]> = Vec::with_capacity(GROUPS);
    let (mut from, mut acc) = (0, 0);
    for (i, p) in parts.iter().enumerate() {
        acc += p.len();
        if acc * GROUPS >= n * (groups.len() + 1) || i + 1 == parts.len() {
            groups.push(&parts[from..=i]);
            from = i + 1;
        }
    }
    let resize = |v: &mut Vec<Vec<usize>>| {
        v.resize(groups.len(), Vec::new());
        for c in v.iter_mut() {
            c.clear();
            c.resize(buckets, 0);
        }
    };
    resize(&mut s.counts);
    resize(&mut s.next);
    let (counts, next, start) = (&mut s.counts, &mut s.next, &mut s.start);
    counts
        .par_iter_mut()
        .zip(groups.par_iter())
        .for_each(|(c, g)| {
            for &k in g.iter().flat_map(|p| p.iter()) {
                c[(k >> shift) as usize] += 1;
            }
        });
    // Bucket starts, and each group's first position in each bucket.
    start.clear();
    start.resize(buckets + 1, 0);
    let mut pos = 0;
    for b in 0..buckets {
        start[b] = pos;
        for (g, c) in counts.iter().enumerate() {
            next[g][b] = pos;
            pos += c[b];
        }
    }
    start[buckets] = pos;
    let keys = &mut s.keys;
    keys.clear();
    keys.reserve(n);
    let dest = Dest(keys.as_mut_ptr());
    groups
        .par_iter()
        .zip(next.par_iter_mut())
        .for_each(|(g, next)| {
            let dest = &dest;
            for &k in g.iter().flat_map(|p| p.iter()) {
                let d = (k >> shift) as usize;
                // SAFETY: group `g` writes bucket `d` from `next[d]` on, `counts[g][d]` keys: the
                // positions the prefix sums gave it, disjoint from every other group's and below
                // `n`, the capacity of `keys`.
                unsafe { dest.0.add(next[d]).write(k) };
                next[d] += 1;
            }
        });
    // SAFETY: the scatter wrote each of the `n` positions exactly once (the counts add up to
    // `n`), so all are initialized.
    unsafe { keys.set_len(n) };
    let mut rest: &mut [u64] = keys;
    let mut slices = Vec::with_capacity(buckets);
    for b in 0..buckets {
        let (head, tail) = rest.split_at_mut(start[b + 1] - start[b]);
        if head.len() > 1 {
            slices.push(head);
        }
        rest = tail;
    }
    slices
        .par_iter_mut()
        .with_min_len(64)
        .for_each(|p| p.sort_unstable());
}

#[cfg(test)]
mod tests {
    use super::*;
    use ftq_core::rng::Rng;

    #[test]
    fn parts_sort_like_the_standard_sort() {
        let mut r = Rng::new(5);
        for (n, bits, nparts) in [
            (0, 8, 3),
            (1, 8, 1),
            (7, 3, 5),
            (5000, 42, 40),
            (20000, 64, 7),
            (3000, 11, 400),
        ] {
            let mut all: Vec<u64> = (0..n)
                .map(|_| {
                    let v = r.next_u64();
                    if bits == 64 { v } else { v & ((1 << bits) - 1) }
                })
                .collect();
            // Some duplicates.
            if n > 10 {
                all[3] = all[9];
            }
            // Uneven parts, some empty.
            let mut cuts: Vec<usize> = (0..nparts - 1)
                .map(|_| r.below(n as u64 + 1) as usize)
                .collect();
            cuts.push(0);
            cuts.push(n);
            cuts.sort_unstable();
            let parts: Vec<&[u64]> = cuts.windows(2).map(|w| &all[w[0]..w[1]]).collect();
            let mut s = SortScratch::default();
            // Twice into the same buffers (the second call starts from the first's state).
            sort_parts(&parts, bits, &mut s);
            sort_parts(&parts, bits, &mut s);
            let (got, start) = (&s.keys, &s.start);
            let mut want = all.clone();
            want.sort_unstable();
            assert_eq!(*got, want, "n {n} bits {bits}");
            let shift = bits.saturating_sub(DIGIT);
            assert_eq!(*start.last().unwrap(), n);
            for b in 0..start.len() - 1 {
                assert!(
                    got[start[b]..start[b + 1]]
                        .iter()
                        .all(|&k| (k >> shift) as usize == b)
                );
            }
        }
    }

    #[test]
    fn keys_round_trip_and_order_by_time_row_column_polarity() {
        let mut r = Rng::new(6);
        for (w, h) in [(346, 260), (4, 1), (640, 480), (65535, 3)] {
            let key = EventKey::for_size(w, h);
            let t_max = 5_000_000;
            let bits = key.bits(t_max);
            let ev: Vec<(Nanos, u16, u16, bool)> = (0..3000)
                .map(|_| {
                    let t = r.below(t_max as u64 + 1) as Nanos;
                    (
                        t,
                        r.below(w as u64) as u16,
                        r.below(h as u64) as u16,
                        r.chance(0.5),
                    )
                })
                .collect();
            let mut keys: Vec<u64> = ev
                .iter()
                .map(|&(t, x, y, p)| key.pack(t, x, y, p))
                .collect();
            assert!(keys.iter().all(|&k| bits == 64 || k < 1 << bits));
            for (&k, &(t, x, y, p)) in keys.iter().zip(&ev) {
                let e = key.unpack(k, -7);
                assert_eq!((e.t_ns, e.x, e.y, e.polarity), (t - 7, x, y, p));
            }
            keys.sort_unstable();
            let mut by_tuple = ev.clone();
            by_tuple.sort_unstable_by_key(|&(t, x, y, p)| (t, y, x, p));
            let decoded: Vec<_> = keys
                .iter()
                .map(|&k| {
                    let e = key.unpack(k, 0);
                    (e.t_ns, e.x, e.y, e.polarity)
                })
                .collect();
            assert_eq!(decoded, by_tuple, "{w} x {h}");
        }
        let key = EventKey::for_size(346, 260);
        assert_eq!(key.max_t(), (1 << 45) - 1);
        assert_eq!(key.bits(5_000_000), 23 + 19);
    }
}
