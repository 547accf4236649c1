//! Cutting the event stream into event frames, touching only the events a frame can use.
//!
//! An event frame is due every `period` of event time, the first one `period` after the first
//! event; the frame at time `T` is built from the newest `n` events with `t < T` (the
//! front-end's fixed event count). It fires when the first event at or after `T` arrives.
//!
//! At ~10 M events/s (500 lux, spinning) a 5 ms packet holds ~50 000 events and a frame uses
//! 15 000, so [`EventWindow::feed`] does not walk the packet: it finds each frame boundary by
//! bisection (events are time-ordered, as [`ftq_core::msg::Streams::validate`] requires), hands
//! the front-end the newest `n` events straight from the packet when the packet holds that
//! many before the boundary, and otherwise keeps at most `n` events for the next frame. The
//! events a frame gets are checked once for order: events older than the event before them, or
//! than the previous frame's newest, are dropped (so out-of-order input costs a frame some
//! events, never a panic or an out-of-order error downstream).

use ftq_core::msg::Event;
use ftq_core::time::Nanos;

/// The event-frame cutter (module docs).
#[derive(Debug, Clone, Default)]
pub(crate) struct EventWindow {
    /// Events per frame.
    n: usize,
    /// Frame period (ns, >= 1).
    period: Nanos,
    /// Time of the next frame, once the first event is seen.
    next: Option<Nanos>,
    /// The newest events (at most `n`) since the last frame, order not yet checked.
    kept: Vec<Event>,
    /// Newest event given to a frame.
    last_t: Option<Nanos>,
}

impl EventWindow {
    /// Frames of `n` events every `period_ns` (clamped to >= 1 ns and >= 1 event).
    pub(crate) fn new(n: usize, period_ns: Nanos) -> Self {
        EventWindow {
            n: n.max(1),
            period: period_ns.max(1),
            next: None,
            kept: Vec::new(),
            last_t: None,
        }
    }

    /// Feed one packet; `frame(t, events)` is called for every frame that falls due, with the
    /// frame time and its events (time-ordered, at most `n`).
    pub(crate) fn feed(&mut self, evs: &[Event], mut frame: impl FnMut(Nanos, &[Event])) {
        let n = self.n;
        let mut start = 0;
        while start < evs.len() {
            let next = *self.next.get_or_insert(evs[start].t_ns + self.period);
            let k = start + evs[start..].partition_point(|e| e.t_ns < next);
            if k == evs.len() {
                self.keep(&evs[start..]);
                return;
            }
            let chunk = &evs[start..k];
            start = k;
            self.next = Some(next + self.period);
            if chunk.len() >= n {
                let tail = &chunk[chunk.len() - n..];
                self.kept.clear();
                if self.in_order(tail) {
                    self.last_t = Some(tail[n - 1].t_ns);
                    frame(next, tail);
                    continue;
                }
                self.kept.extend_from_slice(tail);
            } else {
                self.keep(chunk);
            }
            self.order_kept();
            frame(next, &self.kept);
            self.kept.clear();
        }
    }

    /// Append the newest `n` of `evs` to the kept events, keeping at most `n`.
    fn keep(&mut self, evs: &[Event]) {
        let tail = &evs[evs.len().saturating_sub(self.n)..];
        if tail.len() == self.n {
            // The tail alone is the newest `n`: what was kept before is older.
            self.kept.clear();
        }
        self.kept.extend_from_slice(tail);
        if self.kept.len() > self.n {
            let cut = self.kept.len() - self.n;
            self.kept.drain(..cut);
        }
    }

    /// Time-ordered and not older than what the previous frame got.
    fn in_order(&self, evs: &[Event]) -> bool {
        evs.first()
            .is_none_or(|f| self.last_t.is_none_or(|l| f.t_ns >= l))
            && evs.is_sorted_by_key(|e| e.t_ns)
    }

    /// Drop kept events older than the one before them, then note the newest.
    fn order_kept(&mut self) {
        if !self.in_order(&self.kept) {
            let mut last = self.last_t;
            self.kept.retain(|e| {
                let ok = last.is_none_or(|l| e.t_ns >= l);
                if ok {
                    last = Some(e.t_ns);
                }
                ok
            });
        }
        if let Some(e) = self.kept.last() {
            self.last_t = Some(e.t_ns);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ftq_core::rng::Rng;

    fn ev(t_ns: Nanos, k: u16) -> Event {
        Event {
            t_ns,
            x: k,
            y: 0,
            polarity: true,
        }
    }

    /// A sorted stream with bursts, gaps and equal timestamps, cut into packets.
    fn stream(rng: &mut Rng, count: usize) -> Vec<Event> {
        let mut t = 1_000;
        (0..count)
            .map(|k| {
                let u = rng.uniform();
                t += if u < 0.01 {
                    20_000 + (rng.uniform() * 50_000.0) as Nanos // gap over frames
                } else if u < 0.3 {
                    0
                } else {
                    (rng.uniform() * 60.0) as Nanos
                };
                ev(t, k as u16)
            })
            .collect()
    }

    fn packets(rng: &mut Rng, evs: &[Event]) -> Vec<Vec<Event>> {
        let mut out = vec![];
        let mut i = 0;
        while i < evs.len() {
            let len = 1 + (rng.uniform() * 700.0) as usize;
            out.push(evs[i..(i + len).min(evs.len())].to_vec());
            i += len;
        }
        out
    }

    #[test]
    fn frames_get_the_newest_events_before_their_time() {
        let mut rng = Rng::new(7);
        for &(n, period) in &[
            (50usize, 5_000 as Nanos),
            (400, 2_000),
            (1, 700),
            (3000, 9_000),
        ] {
            let all = stream(&mut rng, 20_000);
            let mut w = EventWindow::new(n, period);
            let mut got: Vec<(Nanos, Vec<Event>)> = vec![];
            for p in packets(&mut rng, &all) {
                w.feed(&p, |t, e| got.push((t, e.to_vec())));
            }
            // Reference: frames at t0 + j period while an event at or after that time exists,
            // each with the newest n of the events since the previous frame time (the
            // front-end, which keeps its newest n across frames, then holds the newest n
            // before the frame time).
            let t_last = all.last().unwrap().t_ns;
            let mut t = all[0].t_ns + period;
            let mut prev = Nanos::MIN;
            let mut want = vec![];
            while t <= t_last {
                let lo = all.partition_point(|e| e.t_ns < prev);
                let end = all.partition_point(|e| e.t_ns < t);
                want.push((t, all[end.saturating_sub(n).max(lo)..end].to_vec()));
                prev = t;
                t += period;
            }
            assert!(got.len() > 10, "n {n}: {} frames", got.len());
            assert_eq!(got.len(), want.len(), "n {n} period {period}");
            for (g, w) in got.iter().zip(&want) {
                assert_eq!(g, w, "n {n} period {period} frame at {}", w.0);
            }
        }
    }

    #[test]
    fn out_of_order_events_are_dropped_not_passed_on() {
        let mut rng = Rng::new(3);
        let mut all = stream(&mut rng, 5_000);
        // Swap some neighbours and move a few events far back in time.
        for k in (10..all.len() - 1).step_by(37) {
            all.swap(k, k + 1);
        }
        for k in (5..all.len()).step_by(501) {
            all[k].t_ns -= 100_000;
        }
        let mut w = EventWindow::new(64, 3_000);
        let mut last: Option<Nanos> = None;
        let mut frames = 0;
        let mut prev_t = None;
        for p in packets(&mut rng, &all) {
            w.feed(&p, |t, e| {
                assert!(prev_t.is_none_or(|p| t > p));
                prev_t = Some(t);
                assert!(e.len() <= 64);
                for x in e {
                    assert!(last.is_none_or(|l| x.t_ns >= l), "out of order passed on");
                    last = Some(x.t_ns);
                }
                frames += 1;
            });
        }
        assert!(frames > 10);
    }
}
