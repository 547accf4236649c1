//! Crash-safe MCAP log writer: one [`SensorMsg`] at a time, ROS 2 CDR messages, chunked and
//! compressed.
//!
//! ## What is written
//!
//! An MCAP file (profile `ros2`; records are `opcode u8, length u64, body`, little endian):
//! magic, Header, then the data section: Chunks, each followed by one Message Index per channel
//! it holds; then Data End, the summary section (Schema, Channel, Statistics and Chunk Index
//! groups, each listed in a Summary Offset), Footer and magic. Schema and Channel records go into
//! the chunk where the channel's first message is, before that message.
//!
//! Each message is serialized straight into the open chunk's buffer (record header, then the CDR
//! message; [`CdrWriter::append_to`]), so the payload is copied once, from the [`SensorMsg`] into
//! the chunk. A full chunk is CRC'd (CRC-32 of the uncompressed records, checked by readers) and
//! compressed in one call into a reused buffer: lz4 frames have no content checksum of their own
//! (the chunk CRC covers it), zstd runs single-threaded at the requested level.
//!
//! ## Crash safety
//!
//! The data section is a sequence of self-contained chunks; a reader recovers every chunk that
//! was completely written. The writer closes the open chunk and flushes the file whenever the log
//! time advances by [`LogOptions::flush_every_ns`] (default 0.25 s of log time) or the chunk
//! reaches [`LogOptions::chunk_size`], so a killed run loses at most the last fraction of a
//! second. [`LogWriter::finish`] (also run on drop) writes the summary section and the footer.
//!
//! Determinism: the same messages give the same bytes on any machine.

use crate::cdr::{CdrError, CdrWriter};
use crate::error::LogError;
use crate::event_codec;
use crate::ros2::{self, Odom, Tf, schemas};
use crate::topics;
use ftq_core::msg::{CameraInfo, EventPacket, Image, SensorMsg};
use ftq_core::time::Nanos;
use mcap::records::op;
use nalgebra::{UnitQuaternion, Vector3};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LogCompression {
    /// zstd: smaller files, slower to write and read.
    Zstd,
    /// lz4 (default): fastest to write and read.
    #[default]
    Lz4,
    /// No compression.
    None,
}

/// Writer options.
#[derive(Debug, Clone, PartialEq)]
pub struct LogOptions {
    pub compression: LogCompression,
    /// Target uncompressed chunk size (bytes).
    pub chunk_size: u64,
    /// Close the chunk and flush the file when log time has advanced this much (ns).
    pub flush_every_ns: Nanos,
    /// Compression level (0: the library default; zstd 1 is fast, 19 small; lz4 0 is fast).
    pub compression_level: u32,
}

impl Default for LogOptions {
    fn default() -> Self {
        Self {
            compression: LogCompression::Lz4,
            chunk_size: 4 << 20,
            flush_every_ns: 250_000_000,
            compression_level: 1,
        }
    }
}

/// Index of the lazily created channels.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Debug)]
enum Ch {
    Imu,
    Range,
    Image,
    Exposure,
    CameraInfo,
    Events,
    EventCameraInfo,
    GroundTruth,
    GroundTruthThrust,
    Estimate,
    Commands,
    Failures,
    TfStatic,
}

impl Ch {
    fn topic_and_schema(self) -> (&'static str, &'static str) {
        match self {
            Ch::Imu => (topics::IMU, schemas::IMU),
            Ch::Range => (topics::RANGE, schemas::RANGE),
            Ch::Image => (topics::IMAGE, schemas::IMAGE),
            Ch::Exposure => (topics::EXPOSURE, schemas::EXPOSURE),
            Ch::CameraInfo => (topics::CAMERA_INFO, schemas::CAMERA_INFO),
            Ch::Events => (topics::EVENTS, schemas::EVENT_PACKET),
            Ch::EventCameraInfo => (topics::EVENT_CAMERA_INFO, schemas::CAMERA_INFO),
            Ch::GroundTruth => (topics::GROUND_TRUTH, schemas::ODOMETRY),
            Ch::GroundTruthThrust => (topics::GROUND_TRUTH_THRUST, schemas::ROTOR_THRUST),
            Ch::Estimate => (topics::ESTIMATE, schemas::ODOMETRY),
            Ch::Commands => (topics::COMMANDS, schemas::ROTOR_THRUST),
            Ch::Failures => (topics::FAILURES, schemas::ROTOR_FAILURE),
            Ch::TfStatic => (topics::TF_STATIC, schemas::TF_MESSAGE),
        }
    }
}

/// A schema written so far.
struct SchemaRec {
    id: u16,
    name: &'static str,
    text: String,
}

/// A channel written so far.
struct ChannelRec {
    id: u16,
    schema_id: u16,
    topic: &'static str,
    /// Next message sequence number.
    seq: u32,
    /// Messages written.
    count: u64,
    /// `(log_time, offset in the open chunk)` of its messages in the open chunk.
    index: Vec<(u64, u64)>,
}

#[inline]
fn put_u16(b: &mut Vec<u8>, v: u16) {
    b.extend_from_slice(&v.to_le_bytes());
}
#[inline]
fn put_u32(b: &mut Vec<u8>, v: u32) {
    b.extend_from_slice(&v.to_le_bytes());
}
#[inline]
fn put_u64(b: &mut Vec<u8>, v: u64) {
    b.extend_from_slice(&v.to_le_bytes());
}
/// MCAP string: `u32` byte length, bytes.
fn put_str(b: &mut Vec<u8>, s: &str) {
    put_u32(b, s.len() as u32);
    b.extend_from_slice(s.as_bytes());
}

/// Append one record: opcode, `u64` body length (patched afterwards), body.
fn put_record(b: &mut Vec<u8>, opcode: u8, body: impl FnOnce(&mut Vec<u8>)) {
    b.push(opcode);
    let at = b.len();
    put_u64(b, 0);
    body(b);
    let len = (b.len() - at - 8) as u64;
    b[at..at + 8].copy_from_slice(&len.to_le_bytes());
}

/// Append a `u32`-byte-length-prefixed list, each element written by `item`.
fn put_list<T>(
    b: &mut Vec<u8>,
    items: impl IntoIterator<Item = T>,
    item: impl Fn(&mut Vec<u8>, T),
) {
    let at = b.len();
    put_u32(b, 0);
    for x in items {
        item(b, x);
    }
    let len = (b.len() - at - 4) as u32;
    b[at..at + 4].copy_from_slice(&len.to_le_bytes());
}

/// Writes an ftq log. See the module docs.
pub struct LogWriter<W: Write = BufWriter<File>> {
    out: Option<W>,
    /// For error messages.
    path: PathBuf,
    opts: LogOptions,
    /// Bytes written to `out`.
    pos: u64,
    /// Uncompressed records of the open chunk.
    chunk: Vec<u8>,
    /// Log-time span of the open chunk's messages.
    chunk_span: Option<(u64, u64)>,
    /// Compressed chunk (re-used).
    packed: Vec<u8>,
    zstd: Option<zstd::bulk::Compressor<'static>>,
    schemas: Vec<SchemaRec>,
    channels: Vec<ChannelRec>,
    channel_of: BTreeMap<Ch, usize>,
    /// Chunk Index records for the summary.
    chunk_indexes: Vec<u8>,
    chunk_count: u32,
    span: Option<(u64, u64)>,
    last_flush: Option<Nanos>,
    event_seq: u64,
    static_tfs: Vec<Tf>,
    messages: u64,
}

impl LogWriter<BufWriter<File>> {
    /// Create (truncate) the file at `path`.
    pub fn create(path: impl AsRef<Path>, opts: LogOptions) -> Result<Self, LogError> {
        let path = path.as_ref();
        let f = File::create(path).map_err(|source| LogError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut w = Self::new(BufWriter::with_capacity(1 << 20, f), opts)?;
        w.path = path.to_path_buf();
        Ok(w)
    }
}

impl<W: Write> LogWriter<W> {
    /// Start a log on any writer (a file, or `Cursor<Vec<u8>>` in memory).
    pub fn new(w: W, opts: LogOptions) -> Result<Self, LogError> {
        let zstd = match opts.compression {
            LogCompression::Zstd => Some(
                zstd::bulk::Compressor::new(opts.compression_level as i32).map_err(|source| {
                    LogError::Io {
                        path: "<zstd>".into(),
                        source,
                    }
                })?,
            ),
            _ => None,
        };
        let cap = opts.chunk_size.min(64 << 20) as usize + (1 << 16);
        let mut w = Self {
            out: Some(w),
            path: "<log>".into(),
            opts,
            pos: 0,
            chunk: Vec::with_capacity(cap),
            chunk_span: None,
            packed: Vec::new(),
            zstd,
            schemas: Vec::new(),
            channels: Vec::new(),
            channel_of: BTreeMap::new(),
            chunk_indexes: Vec::new(),
            chunk_count: 0,
            span: None,
            last_flush: None,
            event_seq: 0,
            static_tfs: Vec::new(),
            messages: 0,
        };
        let mut head = mcap::MAGIC.to_vec();
        put_record(&mut head, op::HEADER, |b| {
            put_str(b, "ros2");
            put_str(b, concat!("ftq-data ", env!("CARGO_PKG_VERSION")));
        });
        w.put(&head)?;
        Ok(w)
    }

    /// Write bytes to the output.
    fn put(&mut self, bytes: &[u8]) -> Result<(), LogError> {
        let out = self.out.as_mut().ok_or(LogError::Finished)?;
        out.write_all(bytes).map_err(|source| LogError::Io {
            path: self.path.clone(),
            source,
        })?;
        self.pos += bytes.len() as u64;
        Ok(())
    }

    /// The channel's index in `self.channels`; its first use writes the Schema (once per type)
    /// and Channel records into the open chunk.
    fn channel(&mut self, ch: Ch) -> usize {
        if let Some(i) = self.channel_of.get(&ch) {
            return *i;
        }
        let (topic, schema) = ch.topic_and_schema();
        let schema_id = match self.schemas.iter().find(|s| s.name == schema) {
            Some(s) => s.id,
            None => {
                let text = schemas::text(schema).expect("every channel has a known schema");
                // Schema id 0 means "no schema" in MCAP.
                let id = self.schemas.len() as u16 + 1;
                put_record(&mut self.chunk, op::SCHEMA, |b| {
                    put_u16(b, id);
                    put_str(b, schema);
                    put_str(b, "ros2msg");
                    put_str(b, &text);
                });
                self.schemas.push(SchemaRec {
                    id,
                    name: schema,
                    text,
                });
                id
            }
        };
        let id = self.channels.len() as u16;
        put_record(&mut self.chunk, op::CHANNEL, |b| {
            put_u16(b, id);
            put_u16(b, schema_id);
            put_str(b, topic);
            put_str(b, "cdr");
            put_u32(b, 0); // no metadata
        });
        self.channels.push(ChannelRec {
            id,
            schema_id,
            topic,
            seq: 0,
            count: 0,
            index: Vec::new(),
        });
        self.channel_of.insert(ch, self.channels.len() - 1);
        self.channels.len() - 1
    }

    /// Append one message on `ch` at log time `t`, serialized by `encode` straight into the
    /// open chunk.
    fn message(
        &mut self,
        ch: Ch,
        t: Nanos,
        encode: impl FnOnce(&mut CdrWriter) -> Result<(), CdrError>,
    ) -> Result<(), LogError> {
        if t < 0 {
            return Err(LogError::NegativeTime { t_ns: t });
        }
        if self.out.is_none() {
            return Err(LogError::Finished);
        }
        if self.chunk.len() as u64 >= self.opts.chunk_size {
            self.finish_chunk()?;
        }
        let c = self.channel(ch);
        let t = t as u64;
        let start = self.chunk.len();
        let chan = &self.channels[c];
        self.chunk.push(op::MESSAGE);
        put_u64(&mut self.chunk, 0);
        put_u16(&mut self.chunk, chan.id);
        put_u32(&mut self.chunk, chan.seq);
        put_u64(&mut self.chunk, t);
        put_u64(&mut self.chunk, t);
        let mut w = CdrWriter::append_to(std::mem::take(&mut self.chunk));
        let r = encode(&mut w);
        self.chunk = w.into_bytes();
        if let Err(e) = r {
            self.chunk.truncate(start);
            return Err(e.into());
        }
        let len = (self.chunk.len() - start - 9) as u64;
        self.chunk[start + 1..start + 9].copy_from_slice(&len.to_le_bytes());
        let chan = &mut self.channels[c];
        chan.seq = chan.seq.wrapping_add(1);
        chan.count += 1;
        chan.index.push((t, start as u64));
        let widen = |s: Option<(u64, u64)>| Some(s.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
        self.chunk_span = widen(self.chunk_span);
        self.span = widen(self.span);
        self.messages += 1;
        Ok(())
    }

    /// Compress and write the open chunk and its message indexes (nothing if it is empty).
    fn finish_chunk(&mut self) -> Result<(), LogError> {
        if self.chunk.is_empty() {
            return Ok(());
        }
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| LogError::Io { path, source }
        };
        let crc = crc32fast::hash(&self.chunk);
        let (compression, packed): (&str, &[u8]) = match self.opts.compression {
            LogCompression::None => ("", &self.chunk),
            LogCompression::Lz4 => {
                crate::lz4_frame::compress(
                    &self.chunk,
                    self.opts.compression_level,
                    &mut self.packed,
                )
                .map_err(|e| LogError::Io {
                    path: self.path.clone(),
                    source: std::io::Error::other(e),
                })?;
                ("lz4", &self.packed)
            }
            LogCompression::Zstd => {
                let z = self.zstd.as_mut().expect("zstd compressor made in new()");
                self.packed.clear();
                self.packed
                    .reserve(zstd::zstd_safe::compress_bound(self.chunk.len()));
                z.compress_to_buffer(&self.chunk[..], &mut self.packed)
                    .map_err(io(&self.path))?;
                ("zstd", &self.packed)
            }
        };
        let (t0, t1) = self.chunk_span.unwrap_or((0, 0));
        let mut head = Vec::with_capacity(64);
        put_record(&mut head, op::CHUNK, |b| {
            put_u64(b, t0);
            put_u64(b, t1);
            put_u64(b, self.chunk.len() as u64);
            put_u32(b, crc);
            put_str(b, compression);
            put_u64(b, packed.len() as u64);
        });
        // The body length so far covers the header fields only; add the records.
        let body_len = (head.len() - 9 + packed.len()) as u64;
        head[1..9].copy_from_slice(&body_len.to_le_bytes());
        let chunk_start = self.pos;
        let chunk_len = (head.len() + packed.len()) as u64;
        let compressed_size = packed.len() as u64;
        let out = self.out.as_mut().ok_or(LogError::Finished)?;
        out.write_all(&head).map_err(io(&self.path))?;
        out.write_all(packed).map_err(io(&self.path))?;
        self.pos += chunk_len;
        // Message indexes, one per channel with messages in this chunk.
        let index_start = self.pos;
        let mut index = Vec::new();
        let mut offsets = Vec::new();
        for c in &mut self.channels {
            if c.index.is_empty() {
                continue;
            }
            offsets.push((c.id, index_start + index.len() as u64));
            put_record(&mut index, op::MESSAGE_INDEX, |b| {
                put_u16(b, c.id);
                put_list(b, c.index.drain(..), |b, (t, off)| {
                    put_u64(b, t);
                    put_u64(b, off);
                });
            });
        }
        self.put(&index)?;
        let uncompressed = self.chunk.len() as u64;
        put_record(&mut self.chunk_indexes, op::CHUNK_INDEX, |b| {
            put_u64(b, t0);
            put_u64(b, t1);
            put_u64(b, chunk_start);
            put_u64(b, chunk_len);
            put_list(b, offsets, |b, (id, off)| {
                put_u16(b, id);
                put_u64(b, off);
            });
            put_u64(b, index.len() as u64);
            put_str(b, compression);
            put_u64(b, compressed_size);
            put_u64(b, uncompressed);
        });
        self.chunk.clear();
        self.chunk_span = None;
        self.chunk_count += 1;
        Ok(())
    }

    fn camera(&mut self, t: Nanos, c: &CameraInfo, events: bool) -> Result<(), LogError> {
        let (ch, frame) = if events {
            (Ch::EventCameraInfo, topics::FRAME_EVENT_CAM)
        } else {
            (Ch::CameraInfo, topics::FRAME_CAM)
        };
        self.message(ch, t, |w| {
            ros2::write_camera_info(w, t, c, frame);
            Ok(())
        })?;
        self.static_transform(t, frame, c.p_CinB, c.q_BC)
    }

    /// Record the range sensor's mount, `p_SinB` in the body (c.g.) frame, as the static
    /// transform `body -> range` (identity rotation: the sensor measures along `-z_B`).
    #[allow(non_snake_case)]
    pub fn set_range_mount(&mut self, t: Nanos, p_SinB: &Vector3<f64>) -> Result<(), LogError> {
        if !p_SinB.iter().all(|x| x.is_finite()) {
            return Err(LogError::NonFinite {
                what: "range mount p_SinB",
            });
        }
        self.static_transform(t, topics::FRAME_RANGE, *p_SinB, UnitQuaternion::identity())
    }

    /// Add or replace the static transform `body -> child` and re-publish the whole set on
    /// `/tf_static` (latched semantics: the last message holds every static frame).
    fn static_transform(
        &mut self,
        t: Nanos,
        child: &str,
        translation: Vector3<f64>,
        rotation: UnitQuaternion<f64>,
    ) -> Result<(), LogError> {
        self.static_tfs.retain(|tf| tf.child != child);
        self.static_tfs.push(Tf {
            t_ns: t,
            parent: topics::FRAME_BODY.into(),
            child: child.into(),
            translation,
            rotation,
        });
        let tfs = std::mem::take(&mut self.static_tfs);
        let r = self.message(Ch::TfStatic, t, |w| {
            ros2::write_tf_message(w, &tfs);
            Ok(())
        });
        self.static_tfs = tfs;
        r
    }

    /// Record the frame-camera calibration (CameraInfo + `body -> cam0` on `/tf_static`) at `t`.
    pub fn set_camera(&mut self, t: Nanos, c: &CameraInfo) -> Result<(), LogError> {
        self.camera(t, c, false)
    }

    /// Record the event-camera calibration at `t`.
    pub fn set_event_camera(&mut self, t: Nanos, c: &CameraInfo) -> Result<(), LogError> {
        self.camera(t, c, true)
    }

    /// Append one message. Messages should come in time order (MCAP does not require it, but
    /// the periodic flush is driven by the largest time seen).
    pub fn write(&mut self, msg: &SensorMsg) -> Result<(), LogError> {
        let t = msg.t_ns();
        let ok = |f: &mut dyn FnMut()| {
            f();
            Ok(())
        };
        match msg {
            SensorMsg::Imu(m) => self.message(Ch::Imu, t, |w| {
                ok(&mut || ros2::write_imu(w, m, topics::FRAME_IMU))
            })?,
            SensorMsg::Range(m) => self.message(Ch::Range, t, |w| {
                ok(&mut || ros2::write_range(w, m, topics::FRAME_RANGE))
            })?,
            SensorMsg::Image(m) => self.encode_image(m)?,
            SensorMsg::Events(p) => self.encode_events(p)?,
            SensorMsg::GroundTruth(g) => {
                self.message(Ch::GroundTruthThrust, t, |w| {
                    ok(&mut || ros2::write_thrust(w, t, &g.thrust, topics::FRAME_BODY))
                })?;
                let o = Odom::from_truth(g);
                self.message(Ch::GroundTruth, t, |w| {
                    ok(
                        &mut || {
                            ros2::write_odometry(w, &o, topics::FRAME_WORLD, topics::FRAME_BODY)
                        },
                    )
                })?;
            }
            SensorMsg::Estimate(e) => {
                let o = Odom::from_estimate(e);
                self.message(Ch::Estimate, t, |w| {
                    ok(
                        &mut || {
                            ros2::write_odometry(w, &o, topics::FRAME_WORLD, topics::FRAME_BODY)
                        },
                    )
                })?;
            }
            SensorMsg::Command(c) => self.message(Ch::Commands, t, |w| {
                ok(&mut || ros2::write_thrust(w, t, &c.thrust, topics::FRAME_BODY))
            })?,
            SensorMsg::Failure(f) => self.message(Ch::Failures, t, |w| {
                ok(&mut || ros2::write_failure(w, f, topics::FRAME_BODY))
            })?,
        }
        self.after(t)
    }

    /// Periodic flush, driven by log time.
    fn after(&mut self, t: Nanos) -> Result<(), LogError> {
        match self.last_flush {
            None => self.last_flush = Some(t),
            Some(last) if t - last >= self.opts.flush_every_ns => {
                self.flush()?;
                self.last_flush = Some(t);
            }
            _ => {}
        }
        Ok(())
    }

    fn encode_image(&mut self, m: &Image) -> Result<(), LogError> {
        let t = m.t_ns;
        // Exposure first: the reader attaches it to the image that follows.
        self.message(Ch::Exposure, t, |w| {
            ros2::write_exposure(w, t, m.exposure_s, m.gain_db, topics::FRAME_CAM);
            Ok(())
        })?;
        self.message(Ch::Image, t, |w| {
            ros2::write_image(w, m, topics::FRAME_CAM);
            Ok(())
        })
    }

    fn encode_events(&mut self, p: &EventPacket) -> Result<(), LogError> {
        for range in event_codec::mono_runs(p) {
            let stamp = match p.events.get(range.end.wrapping_sub(1)) {
                Some(e) if range.end < p.events.len() => e.t_ns,
                _ => p.t_ns,
            };
            let seq = self.event_seq;
            self.message(Ch::Events, stamp, |w| {
                event_codec::write_mono(w, p, range, stamp, seq, topics::FRAME_EVENT_CAM)
            })?;
            self.event_seq += 1;
        }
        Ok(())
    }

    /// Append an image without moving it into a [`SensorMsg`].
    pub fn write_image(&mut self, m: &Image) -> Result<(), LogError> {
        self.encode_image(m)?;
        self.after(m.t_ns)
    }

    /// Append an event packet without moving it into a [`SensorMsg`].
    pub fn write_events(&mut self, p: &EventPacket) -> Result<(), LogError> {
        self.encode_events(p)?;
        self.after(p.t_ns)
    }

    /// Close the open chunk and flush it to the underlying writer.
    pub fn flush(&mut self) -> Result<(), LogError> {
        self.finish_chunk()?;
        let out = self.out.as_mut().ok_or(LogError::Finished)?;
        out.flush().map_err(|source| LogError::Io {
            path: self.path.clone(),
            source,
        })
    }

    /// Messages written so far.
    pub fn message_count(&self) -> u64 {
        self.messages
    }

    /// Close the last chunk, write Data End, the summary section and the footer.
    fn write_summary(&mut self) -> Result<(), LogError> {
        self.finish_chunk()?;
        let mut end = Vec::new();
        put_record(&mut end, op::DATA_END, |b| put_u32(b, 0)); // no data-section CRC
        self.put(&end)?;
        let summary_start = self.pos;
        let mut s = Vec::new();
        let mut groups = Vec::new();
        let mut group = |s: &mut Vec<u8>, opcode: u8, f: &mut dyn FnMut(&mut Vec<u8>)| {
            let at = s.len();
            f(s);
            if s.len() > at {
                groups.push((opcode, summary_start + at as u64, (s.len() - at) as u64));
            }
        };
        group(&mut s, op::SCHEMA, &mut |s| {
            for sc in &self.schemas {
                put_record(s, op::SCHEMA, |b| {
                    put_u16(b, sc.id);
                    put_str(b, sc.name);
                    put_str(b, "ros2msg");
                    put_str(b, &sc.text);
                });
            }
        });
        group(&mut s, op::CHANNEL, &mut |s| {
            for c in &self.channels {
                put_record(s, op::CHANNEL, |b| {
                    put_u16(b, c.id);
                    put_u16(b, c.schema_id);
                    put_str(b, c.topic);
                    put_str(b, "cdr");
                    put_u32(b, 0);
                });
            }
        });
        group(&mut s, op::STATISTICS, &mut |s| {
            let (t0, t1) = self.span.unwrap_or((0, 0));
            put_record(s, op::STATISTICS, |b| {
                put_u64(b, self.messages);
                put_u16(b, self.schemas.len() as u16);
                put_u32(b, self.channels.len() as u32);
                put_u32(b, 0); // attachments
                put_u32(b, 0); // metadata
                put_u32(b, self.chunk_count);
                put_u64(b, t0);
                put_u64(b, t1);
                put_list(b, &self.channels, |b, c| {
                    put_u16(b, c.id);
                    put_u64(b, c.count);
                });
            });
        });
        group(&mut s, op::CHUNK_INDEX, &mut |s| {
            s.extend_from_slice(&self.chunk_indexes)
        });
        let offsets_start = summary_start + s.len() as u64;
        for (opcode, start, len) in groups {
            put_record(&mut s, op::SUMMARY_OFFSET, |b| {
                b.push(opcode);
                put_u64(b, start);
                put_u64(b, len);
            });
        }
        // Footer; its CRC covers the summary section up to and including `summary_offset_start`.
        s.push(op::FOOTER);
        put_u64(&mut s, 8 + 8 + 4);
        put_u64(&mut s, summary_start);
        put_u64(&mut s, offsets_start);
        let crc = crc32fast::hash(&s);
        put_u32(&mut s, crc);
        s.extend_from_slice(mcap::MAGIC);
        self.put(&s)?;
        let out = self.out.as_mut().ok_or(LogError::Finished)?;
        out.flush().map_err(|source| LogError::Io {
            path: self.path.clone(),
            source,
        })
    }

    /// Write the summary and footer and return the underlying writer.
    pub fn finish(mut self) -> Result<W, LogError> {
        let r = self.write_summary();
        // Taken either way, so that drop does not try again.
        let out = self.out.take();
        r?;
        out.ok_or(LogError::Finished)
    }
}

impl<W: Write> Drop for LogWriter<W> {
    /// An unfinished log is finished (errors ignored: call [`LogWriter::finish`] to see them).
    fn drop(&mut self) {
        if self.out.is_some() {
            let _ = self.write_summary();
        }
    }
}
