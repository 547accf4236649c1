//! `event_camera_msgs/msg/EventPacket` and its event encodings.
//!
//! The message (ROS 2, CDR): `std_msgs/Header header, uint32 height, uint32 width, uint64 seq,
//! uint64 time_base, string encoding, bool is_bigendian, uint8[] events`.
//!
//! ## `mono` (what ftq writes)
//!
//! Each event is one little-endian `u64` (8 bytes):
//!
//! | bits | field |
//! | --- | --- |
//! | 0..=31 | `dt`: event time minus `time_base`, nanoseconds (u32) |
//! | 32..=47 | `x` (column, u16) |
//! | 48..=62 | `y` (row, 15 bits) |
//! | 63 | polarity (1 = ON) |
//!
//! so the event time is `time_base + dt` in ROS time (ns). ftq sets `time_base` to the first
//! event's time (the packet time when empty), `seq` to a per-topic counter, `header.stamp` to the
//! packet time ([`EventPacket::t_ns`]), `is_bigendian = false`. A packet spanning more than
//! `u32::MAX` ns (4.29 s) is written as several messages.
//!
//! ## Decoded also
//!
//! - `libcaer_cmp` (iniVation DAVIS via libcaer_driver): 16-bit little-endian words, top 4 bits
//!   a code: 0 TIME_HIGH (`t[23:12]`), 1 TIME_LOW (`t[11:0]`), 2 ADDR_X (`x`, 11 bits), 3 ADDR_Y
//!   (`y` 11 bits + polarity bit 11: emits an event at the current x), 4 VECT_BASE_Y (base y 11
//!   bits + polarity), 5 VECT_8 (8-bit mask: events at `base_y + i`, then `base_y += 8`). The time
//!   `((high << 12) | low)` is in microseconds after `time_base` (ns): `t = time_base + 1000 t_us`.
//!   State (x, time) starts at zero in every packet.
//! - `evt3` (Prophesee EVT 3.0): 16-bit words, code in the top 4 bits: 0 ADDR_Y (y), 2 ADDR_X
//!   (x + polarity bit 11: one event), 3 VECT_BASE_X (x + polarity), 4 VECT_12 / 5 VECT_8 (masks
//!   from `base_x`, which then advances by 12 / 8), 6 TIME_LOW (12 bits), 8 TIME_HIGH (12 bits,
//!   with rollover of the 24-bit microsecond counter), others ignored. The decoder state is
//!   kept across packets of one topic; sensor time (us) is mapped to ROS time by the offset
//!   `header.stamp - t_sensor` of the first decoded event.
//!
//! Events outside `width x height` are dropped (as the reference decoders do), and each decoded
//! packet is sorted by time (stable). The decoded packet's `t_ns` is the header stamp, or the
//! last event's time if that is later.

use crate::cdr::{CdrError, CdrReader, CdrWriter};
use crate::ros2::{read_header, write_header};
use ftq_core::msg::{Event, EventPacket};
use ftq_core::time::Nanos;

/// The fields of an `event_camera_msgs/msg/EventPacket`, events still encoded.
#[derive(Debug, Clone, PartialEq)]
pub struct RawEventPacket<'a> {
    pub stamp_ns: Nanos,
    pub frame_id: &'a str,
    pub height: u32,
    pub width: u32,
    pub seq: u64,
    pub time_base: u64,
    pub encoding: &'a str,
    pub is_bigendian: bool,
    pub events: &'a [u8],
}

/// Parse the CDR message.
pub fn read_raw(data: &[u8]) -> Result<RawEventPacket<'_>, CdrError> {
    let mut r = CdrReader::new(data)?;
    let (stamp_ns, frame_id) = read_header(&mut r)?;
    let height = r.u32()?;
    let width = r.u32()?;
    let seq = r.u64()?;
    let time_base = r.u64()?;
    let encoding = r.string()?;
    let is_bigendian = r.bool()?;
    let events = r.bytes()?;
    Ok(RawEventPacket {
        stamp_ns,
        frame_id,
        height,
        width,
        seq,
        time_base,
        encoding,
        is_bigendian,
        events,
    })
}

/// Split `p` into runs whose time span fits the `mono` encoding's 32-bit `dt`.
pub fn mono_runs(p: &EventPacket) -> Vec<std::ops::Range<usize>> {
    // Fast path: a time-ordered packet whose span fits (checked per event by `write_mono`).
    match (p.events.first(), p.events.last()) {
        (Some(a), Some(b)) if (0..=u32::MAX as i64).contains(&(b.t_ns - a.t_ns)) => {
            return std::iter::once(0..p.events.len()).collect();
        }
        (None, _) => return std::iter::once(0..0).collect(),
        _ => {}
    }
    let mut runs = Vec::new();
    let mut start = 0;
    for (i, e) in p.events.iter().enumerate() {
        let dt = e.t_ns - p.events[start].t_ns;
        if !(0..=u32::MAX as i64).contains(&dt) {
            runs.push(start..i);
            start = i;
        }
    }
    runs.push(start..p.events.len());
    runs
}

/// Serialize events `p.events[range]` as one `mono` EventPacket message. `stamp` is the
/// message time. Returns an error if an event is out of the encoding's range (y >= 32768 or a
/// time before `time_base` / more than 4.29 s after it; use [`mono_runs`] to split).
pub fn write_mono(
    w: &mut CdrWriter,
    p: &EventPacket,
    range: std::ops::Range<usize>,
    stamp: Nanos,
    seq: u64,
    frame: &str,
) -> Result<(), CdrError> {
    let ev = &p.events[range];
    let time_base = ev.first().map(|e| e.t_ns).unwrap_or(stamp);
    if time_base < 0 {
        return Err(CdrError::Invalid {
            field: "time_base",
            msg: format!("negative time {time_base} ns"),
        });
    }
    write_header(w, stamp, frame);
    w.u32(p.height);
    w.u32(p.width);
    w.u64(seq);
    w.u64(time_base as u64);
    w.string("mono");
    w.bool(false);
    w.reserve(ev.len() * 8 + 8);
    let slot = w.bytes_slot(ev.len() * 8);
    // One pass, no early exit: out-of-range events only set a flag (a negative `dt` wraps to a
    // value above `u32::MAX`).
    let mut bad = false;
    for (e, out) in ev.iter().zip(slot.chunks_exact_mut(8)) {
        let dt = e.t_ns.wrapping_sub(time_base) as u64;
        bad |= dt > u32::MAX as u64 || e.y >= 0x8000;
        let word = (dt & 0xFFFF_FFFF)
            | (e.x as u64) << 32
            | ((e.y & 0x7FFF) as u64) << 48
            | (e.polarity as u64) << 63;
        out.copy_from_slice(&word.to_le_bytes());
    }
    if bad {
        let e = ev
            .iter()
            .find(|e| {
                let dt = e.t_ns.checked_sub(time_base);
                dt.is_none_or(|d| !(0..=u32::MAX as i64).contains(&d)) || e.y >= 0x8000
            })
            .expect("flagged event");
        return Err(CdrError::Invalid {
            field: "events",
            msg: format!(
                "event (t {} ns, y {}) not representable in `mono`",
                e.t_ns, e.y
            ),
        });
    }
    Ok(())
}

/// Per-topic decoder state (needed by `evt3`, whose time and address state spans packets).
#[derive(Debug, Clone, Default)]
pub struct EventDecoder {
    evt3_high: u64,
    evt3_low: u64,
    evt3_valid: bool,
    evt3_seen_high: bool,
    evt3_y: u16,
    evt3_base_x: u16,
    evt3_pol: bool,
    evt3_offset: Option<i64>,
}

/// Largest event payload decoded (guards against absurd allocations from corrupt input).
const MAX_EVENT_BYTES: usize = 1 << 30;

impl EventDecoder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Decode one EventPacket message into an [`EventPacket`] (`t_ns` = last event time, or the
    /// header stamp when empty).
    pub fn decode(&mut self, data: &[u8]) -> Result<EventPacket, CdrError> {
        let raw = read_raw(data)?;
        self.decode_raw(&raw)
    }

    pub fn decode_raw(&mut self, raw: &RawEventPacket) -> Result<EventPacket, CdrError> {
        if raw.events.len() > MAX_EVENT_BYTES {
            return Err(CdrError::Invalid {
                field: "events",
                msg: "payload too large".into(),
            });
        }
        let (w, h) = (raw.width, raw.height);
        let mut events = Vec::new();
        let tb = raw.time_base as i64;
        match raw.encoding {
            "mono" => {
                if !raw.events.len().is_multiple_of(8) {
                    return Err(CdrError::Invalid {
                        field: "events",
                        msg: format!(
                            "`mono` payload of {} bytes is not a multiple of 8",
                            raw.events.len()
                        ),
                    });
                }
                // One branch-free pass over exact-size 8-byte chunks into a vector of exact
                // capacity; events outside the sensor (rare: corrupt or foreign data) are
                // removed afterwards.
                let big = raw.is_bigendian;
                let mut outside = false;
                events = raw
                    .events
                    .chunks_exact(8)
                    .map(|c| {
                        let b: [u8; 8] = c.try_into().expect("8-byte chunk");
                        let p = if big {
                            u64::from_be_bytes(b)
                        } else {
                            u64::from_le_bytes(b)
                        };
                        let x = (p >> 32) as u16;
                        let y = ((p >> 48) & 0x7FFF) as u16;
                        outside |= (x as u32) >= w || (y as u32) >= h;
                        Event {
                            t_ns: tb.saturating_add((p & 0xFFFF_FFFF) as i64),
                            x,
                            y,
                            polarity: p >> 63 != 0,
                        }
                    })
                    .collect();
                if outside {
                    events.retain(|e| (e.x as u32) < w && (e.y as u32) < h);
                }
            }
            "libcaer_cmp" => decode_libcaer_cmp(raw.events, tb, w, h, &mut events),
            "evt3" => self.decode_evt3(raw, &mut events),
            other => {
                return Err(CdrError::Invalid {
                    field: "encoding",
                    msg: format!("unsupported event encoding `{other}`"),
                });
            }
        }
        if !events.is_sorted_by_key(|e| e.t_ns) {
            events.sort_by_key(|e| e.t_ns);
        }
        // Packet time: the header stamp, unless an event is later than it.
        let t_ns = events
            .last()
            .map_or(raw.stamp_ns, |e| e.t_ns.max(raw.stamp_ns));
        Ok(EventPacket {
            t_ns,
            width: w,
            height: h,
            events,
        })
    }

    fn decode_evt3(&mut self, raw: &RawEventPacket, out: &mut Vec<Event>) {
        let (w, h) = (raw.width, raw.height);
        let mut words: Vec<u16> = raw
            .events
            .chunks_exact(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]))
            .collect();
        if raw.is_bigendian {
            for x in words.iter_mut() {
                *x = x.swap_bytes();
            }
        }
        for word in words {
            let code = word >> 12;
            let rest = word & 0x0FFF;
            match code {
                8 => {
                    // TIME_HIGH with rollover of the 24-bit counter (tolerating small back-steps).
                    let last = (self.evt3_high >> 12) & 0xFFF;
                    let t = rest as u64;
                    if self.evt3_seen_high && t < last && last - t > 10 {
                        self.evt3_high += 1 << 24;
                    }
                    self.evt3_high = (self.evt3_high & !((1u64 << 24) - 1)) | (t << 12);
                    self.evt3_seen_high = true;
                }
                6 => {
                    self.evt3_low = rest as u64;
                    if self.evt3_seen_high {
                        self.evt3_valid = true;
                    }
                }
                _ if !self.evt3_valid => {}
                0 => self.evt3_y = rest & 0x7FF,
                2 => {
                    let x = rest & 0x7FF;
                    let pol = rest & 0x800 != 0;
                    self.push_evt3(raw.stamp_ns, x, pol, w, h, out);
                }
                3 => {
                    self.evt3_base_x = rest & 0x7FF;
                    self.evt3_pol = rest & 0x800 != 0;
                }
                4 | 5 => {
                    let n = if code == 4 { 12 } else { 8 };
                    for i in 0..n {
                        if rest & (1 << i) != 0 {
                            let x = self.evt3_base_x.wrapping_add(i);
                            self.push_evt3(raw.stamp_ns, x, self.evt3_pol, w, h, out);
                        }
                    }
                    self.evt3_base_x = self.evt3_base_x.wrapping_add(n);
                }
                _ => {}
            }
        }
    }

    fn push_evt3(&mut self, stamp: Nanos, x: u16, pol: bool, w: u32, h: u32, out: &mut Vec<Event>) {
        if (x as u32) >= w || (self.evt3_y as u32) >= h {
            return;
        }
        let t_sensor = ((self.evt3_high | self.evt3_low) * 1000) as i64;
        let off = *self.evt3_offset.get_or_insert(stamp - t_sensor);
        out.push(Event {
            t_ns: t_sensor + off,
            x,
            y: self.evt3_y,
            polarity: pol,
        });
    }
}

fn decode_libcaer_cmp(buf: &[u8], time_base: i64, w: u32, h: u32, out: &mut Vec<Event>) {
    let (mut ex, mut base_y, mut pol) = (0u16, 0u16, false);
    let (mut high, mut low) = (0i64, 0i64);
    for c in buf.chunks_exact(2) {
        let word = u16::from_le_bytes([c[0], c[1]]);
        let rest = word & 0x0FFF;
        let t = || time_base.saturating_add(((high << 12) | low) * 1000);
        match word >> 12 {
            0 => high = rest as i64,
            1 => low = rest as i64,
            2 => ex = rest & 0x7FF,
            3 => {
                let y = rest & 0x7FF;
                if (ex as u32) < w && (y as u32) < h {
                    out.push(Event {
                        t_ns: t(),
                        x: ex,
                        y,
                        polarity: rest & 0x800 != 0,
                    });
                }
            }
            4 => {
                base_y = rest & 0x7FF;
                pol = rest & 0x800 != 0;
            }
            5 => {
                for i in 0..8u16 {
                    if rest & (1 << i) != 0 {
                        let y = base_y.wrapping_add(i);
                        if (ex as u32) < w && (y as u32) < h {
                            out.push(Event {
                                t_ns: t(),
                                x: ex,
                                y,
                                polarity: pol,
                            });
                        }
                    }
                }
                base_y = base_y.wrapping_add(8);
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn packet() -> EventPacket {
        let events = vec![
            Event {
                t_ns: 1_000,
                x: 0,
                y: 0,
                polarity: true,
            },
            Event {
                t_ns: 1_500,
                x: 345,
                y: 259,
                polarity: false,
            },
            Event {
                t_ns: 9_000,
                x: 17,
                y: 3,
                polarity: true,
            },
        ];
        EventPacket {
            t_ns: 9_000,
            width: 346,
            height: 260,
            events,
        }
    }

    #[test]
    fn mono_round_trip_and_bit_layout() {
        let p = packet();
        let mut w = CdrWriter::new();
        write_mono(&mut w, &p, 0..3, p.t_ns, 7, "ev").unwrap();
        let raw = read_raw(w.as_bytes()).unwrap();
        assert_eq!(
            (raw.encoding, raw.seq, raw.time_base, raw.events.len()),
            ("mono", 7, 1_000, 24)
        );
        let word = u64::from_le_bytes(raw.events[8..16].try_into().unwrap());
        assert_eq!(word, 500 | 345 << 32 | 259 << 48);
        let back = EventDecoder::new().decode(w.as_bytes()).unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn mono_events_outside_the_sensor_are_dropped() {
        let mut p = packet();
        let mut w = CdrWriter::new();
        write_mono(&mut w, &p, 0..3, p.t_ns, 0, "ev").unwrap();
        // Same payload, declared 300 px wide: the event at x = 345 is outside.
        let mut narrow = packet();
        narrow.width = 300;
        let mut w2 = CdrWriter::new();
        write_mono(&mut w2, &narrow, 0..3, p.t_ns, 0, "ev").unwrap();
        let back = EventDecoder::new().decode(w2.as_bytes()).unwrap();
        p.events.remove(1);
        assert_eq!(back.events, p.events);
        assert_eq!(back.width, 300);
        assert_eq!(
            EventDecoder::new()
                .decode(w.as_bytes())
                .unwrap()
                .events
                .len(),
            3
        );
    }

    #[test]
    fn long_packets_are_split() {
        let mut p = packet();
        p.events[2].t_ns = 1_000 + u32::MAX as i64 + 1;
        assert_eq!(mono_runs(&p), vec![0..2, 2..3]);
        let mut w = CdrWriter::new();
        assert!(write_mono(&mut w, &p, 0..3, 0, 0, "ev").is_err());
    }

    #[test]
    fn libcaer_cmp_words() {
        // TIME_HIGH 1, TIME_LOW 2, ADDR_X 10, ADDR_Y 20 (ON), VECT_BASE_Y 4 OFF, VECT_8 0b101
        let words: [u16; 6] = [0x0001, 0x1002, 0x200A, 0x3814, 0x4004, 0x5005];
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        let mut out = Vec::new();
        decode_libcaer_cmp(&bytes, 5_000_000, 346, 260, &mut out);
        let t = 5_000_000 + ((1 << 12) | 2) * 1000;
        assert_eq!(
            out,
            vec![
                Event {
                    t_ns: t,
                    x: 10,
                    y: 20,
                    polarity: true
                },
                Event {
                    t_ns: t,
                    x: 10,
                    y: 4,
                    polarity: false
                },
                Event {
                    t_ns: t,
                    x: 10,
                    y: 6,
                    polarity: false
                },
            ]
        );
    }

    #[test]
    fn evt3_words() {
        // TIME_HIGH 3, TIME_LOW 5, ADDR_Y 7, ADDR_X 9 ON, VECT_BASE_X 100 OFF, VECT_12 0b11
        let words: [u16; 6] = [0x8003, 0x6005, 0x0007, 0x2809, 0x3064, 0x4003];
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        let mut w = CdrWriter::new();
        write_header(&mut w, 1_000_000_000, "ev");
        w.u32(480);
        w.u32(640);
        w.u64(0);
        w.u64(0);
        w.string("evt3");
        w.bool(false);
        w.bytes(&bytes);
        let p = EventDecoder::new().decode(w.as_bytes()).unwrap();
        let ys: Vec<_> = p.events.iter().map(|e| (e.x, e.y, e.polarity)).collect();
        assert_eq!(ys, vec![(9, 7, true), (100, 7, false), (101, 7, false)]);
        assert!(p.events.iter().all(|e| e.t_ns == 1_000_000_000));
    }

    #[test]
    fn bad_payloads_are_errors() {
        let mut w = CdrWriter::new();
        write_header(&mut w, 0, "ev");
        w.u32(1);
        w.u32(1);
        w.u64(0);
        w.u64(0);
        w.string("mono");
        w.bool(false);
        w.bytes(&[1, 2, 3]);
        assert!(EventDecoder::new().decode(w.as_bytes()).is_err());
    }
}
