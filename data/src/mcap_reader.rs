//! Tolerant MCAP reader: ftq logs and ROS 2 recordings (CDR) into [`SensorMsg`]s / [`Streams`].
//!
//! The reader walks the top-level records itself (`opcode u8, length u64, body`) so that it
//! knows exactly where a file stops making sense:
//!
//! - a file cut off at any byte is read up to the last complete record (so up to the last
//!   complete chunk); [`LogEnd::Truncated`] says at which byte the incomplete record starts,
//!   how long the file is, and the last message time kept;
//! - a chunk that fails to decompress or whose CRC does not match is skipped as a whole and
//!   reported ([`ReadIssue`] with the byte offset);
//! - a message whose CDR payload does not decode is reported with its topic and log time and
//!   skipped;
//! - channels of unknown types (e.g. `/tf`) are counted in [`ReadReport::skipped_topics`].
//!
//! Messages are dispatched by schema name: `sensor_msgs/msg/Imu`, `Range`, `Image`,
//! `CameraInfo`, `nav_msgs/msg/Odometry`, `event_camera_msgs/msg/EventPacket` (encodings
//! `mono`, `evt3`, `libcaer_cmp`), `tf2_msgs/msg/TFMessage` (for camera extrinsics) and ftq's own
//! types. Which topic feeds which stream is set by [`ReadOptions`].

use crate::error::LogError;
use crate::event_codec::EventDecoder;
use crate::ros2::{self, Tf, schemas};
use crate::topics;
use ftq_core::msg::{CameraInfo, GroundTruth, SensorMsg, StateEstimate, Streams};
use ftq_core::time::Nanos;
use mcap::records::{Record, op};
use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::path::Path;

/// Largest decompressed chunk accepted (a guard against corrupt sizes).
const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// Which topics feed which stream. `None` means "the first topic of that type", except for
/// ground truth, which is only taken from the named topic.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadOptions {
    pub imu_topic: Option<String>,
    pub range_topic: Option<String>,
    pub image_topic: Option<String>,
    pub events_topic: Option<String>,
    /// `nav_msgs/msg/Odometry` topic holding ground truth.
    pub ground_truth_topic: String,
    /// `nav_msgs/msg/Odometry` topic holding estimates (`None`: the first other Odometry topic).
    pub estimate_topic: Option<String>,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            imu_topic: None,
            range_topic: None,
            image_topic: None,
            events_topic: None,
            ground_truth_topic: topics::GROUND_TRUTH.into(),
            estimate_topic: None,
        }
    }
}

/// How the file ended.
#[derive(Debug, Clone, PartialEq)]
pub enum LogEnd {
    /// The footer was found.
    Complete,
    /// The file stops early (a killed writer): everything before `at_byte` was read.
    Truncated {
        /// Byte offset where the first incomplete record starts.
        at_byte: u64,
        /// File length.
        file_len: u64,
        /// What was incomplete.
        what: String,
        /// Log time of the last message kept.
        last_t_ns: Option<Nanos>,
    },
}

impl fmt::Display for LogEnd {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LogEnd::Complete => write!(f, "log complete"),
            LogEnd::Truncated {
                at_byte,
                file_len,
                what,
                last_t_ns,
            } => {
                write!(
                    f,
                    "log truncated: {what} at byte {at_byte} of {file_len}; read everything before it"
                )?;
                match last_t_ns {
                    Some(t) => write!(f, " (last message at t = {:.6} s)", *t as f64 * 1e-9),
                    None => write!(f, " (no messages)"),
                }
            }
        }
    }
}

/// A problem that was skipped over.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadIssue {
    /// Topic, when the problem is in one message.
    pub topic: Option<String>,
    /// Log time of the message, when known.
    pub t_ns: Option<Nanos>,
    /// Byte offset of the record (chunk or message) in the file.
    pub at_byte: u64,
    pub error: String,
}

impl fmt::Display for ReadIssue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (&self.topic, self.t_ns) {
            (Some(topic), Some(t)) => write!(
                f,
                "skipped message on {topic} at t = {:.6} s ({t} ns), record at byte {}: {}",
                t as f64 * 1e-9,
                self.at_byte,
                self.error
            ),
            _ => write!(f, "skipped record at byte {}: {}", self.at_byte, self.error),
        }
    }
}

/// What the reader found besides the messages.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadReport {
    pub end: LogEnd,
    pub issues: Vec<ReadIssue>,
    /// Topics not read, with their schema name and message count.
    pub skipped_topics: BTreeMap<String, (String, u64)>,
    /// Messages decoded.
    pub messages: u64,
    /// Chunks read.
    pub chunks: u64,
}

/// Result of reading a log into memory.
#[derive(Debug, Clone, PartialEq)]
pub struct McapLog {
    pub streams: Streams,
    pub report: ReadReport,
}

/// Where decoded messages go.
pub trait MessageSink {
    fn message(&mut self, msg: SensorMsg);
    /// A CameraInfo (intrinsics) with its frame id; `events` if it belongs to the events topic.
    fn camera_info(&mut self, _frame: &str, _info: CameraInfo, _events: bool) {}
    /// A static transform.
    fn transform(&mut self, _tf: Tf) {}
}

impl<F: FnMut(SensorMsg)> MessageSink for F {
    fn message(&mut self, msg: SensorMsg) {
        self(msg)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Imu,
    Range,
    Image,
    Exposure,
    CameraInfo { events: bool },
    Events,
    GroundTruth,
    GroundTruthThrust,
    Estimate,
    Commands,
    Failures,
    Tf,
    Skip,
}

struct ChannelInfo {
    topic: String,
    schema: String,
    kind: Kind,
}

struct Scanner<'o, S: MessageSink> {
    opts: &'o ReadOptions,
    sink: S,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, ChannelInfo>,
    chosen: HashMap<&'static str, String>,
    decoders: HashMap<u16, EventDecoder>,
    pending_exposure: Option<(Nanos, f64, f64)>,
    pending_thrust: Option<(Nanos, [f64; 4])>,
    report: ReadReport,
    last_t: Option<Nanos>,
    /// Decompressed chunk records (re-used from chunk to chunk).
    chunk_buf: Vec<u8>,
    zstd: Option<zstd::bulk::Decompressor<'static>>,
}

fn prefix(topic: &str) -> &str {
    topic.rsplit_once('/').map_or("", |(p, _)| p)
}

impl<S: MessageSink> Scanner<'_, S> {
    fn pick(&mut self, role: &'static str, wanted: &Option<String>, topic: &str) -> bool {
        if let Some(w) = wanted {
            return w == topic;
        }
        let chosen = self.chosen.entry(role).or_insert_with(|| topic.to_string());
        chosen == topic
    }

    fn classify(&mut self, topic: &str, schema: &str, encoding: &str) -> Kind {
        if encoding != "cdr" {
            return Kind::Skip;
        }
        let o = self.opts;
        match schema {
            schemas::IMU if self.pick("imu", &o.imu_topic, topic) => Kind::Imu,
            schemas::RANGE if self.pick("range", &o.range_topic, topic) => Kind::Range,
            schemas::IMAGE if self.pick("image", &o.image_topic, topic) => Kind::Image,
            schemas::EVENT_PACKET if self.pick("events", &o.events_topic, topic) => Kind::Events,
            schemas::EXPOSURE => Kind::Exposure,
            schemas::CAMERA_INFO => {
                // The CameraInfo next to the chosen image / events topic (same namespace).
                if topic == topics::CAMERA_INFO {
                    Kind::CameraInfo { events: false }
                } else if topic == topics::EVENT_CAMERA_INFO {
                    Kind::CameraInfo { events: true }
                } else if self
                    .chosen
                    .get("image")
                    .is_some_and(|t| prefix(t) == prefix(topic))
                    || o.image_topic
                        .as_deref()
                        .is_some_and(|t| prefix(t) == prefix(topic))
                {
                    Kind::CameraInfo { events: false }
                } else if self
                    .chosen
                    .get("events")
                    .is_some_and(|t| prefix(t) == prefix(topic))
                    || o.events_topic
                        .as_deref()
                        .is_some_and(|t| prefix(t) == prefix(topic))
                {
                    Kind::CameraInfo { events: true }
                } else {
                    Kind::Skip
                }
            }
            schemas::ODOMETRY if topic == o.ground_truth_topic => Kind::GroundTruth,
            schemas::ODOMETRY if self.pick("estimate", &o.estimate_topic, topic) => Kind::Estimate,
            schemas::ROTOR_THRUST if topic == topics::GROUND_TRUTH_THRUST => {
                Kind::GroundTruthThrust
            }
            schemas::ROTOR_THRUST if topic == topics::COMMANDS => Kind::Commands,
            schemas::ROTOR_FAILURE => Kind::Failures,
            schemas::TF_MESSAGE if topic == topics::TF_STATIC => Kind::Tf,
            _ => Kind::Skip,
        }
    }

    fn record(&mut self, rec: Record<'_>, at: u64) {
        match rec {
            Record::Schema { header, .. } => {
                self.schemas
                    .insert(header.id, (header.name, header.encoding));
            }
            Record::Channel(c) => {
                if self.channels.contains_key(&c.id) {
                    return;
                }
                let schema = self
                    .schemas
                    .get(&c.schema_id)
                    .map(|s| s.0.clone())
                    .unwrap_or_default();
                let kind = self.classify(&c.topic, &schema, &c.message_encoding);
                self.channels.insert(
                    c.id,
                    ChannelInfo {
                        topic: c.topic,
                        schema,
                        kind,
                    },
                );
            }
            Record::Message { header, data } => {
                self.message(header.channel_id, header.log_time, &data, at)
            }
            _ => {}
        }
    }

    fn message(&mut self, channel: u16, log_time: u64, data: &[u8], at: u64) {
        let Some(ch) = self.channels.get(&channel) else {
            self.report.issues.push(ReadIssue {
                topic: None,
                t_ns: Some(log_time as i64),
                at_byte: at,
                error: format!("message on unknown channel {channel}"),
            });
            return;
        };
        let kind = ch.kind;
        let t = log_time as i64;
        let result: Result<Option<SensorMsg>, crate::cdr::CdrError> = (|| {
            Ok(match kind {
                Kind::Skip => {
                    let e = self
                        .report
                        .skipped_topics
                        .entry(ch.topic.clone())
                        .or_insert_with(|| (ch.schema.clone(), 0));
                    e.1 += 1;
                    None
                }
                Kind::Imu => Some(SensorMsg::Imu(ros2::read_imu(data)?)),
                Kind::Range => Some(SensorMsg::Range(ros2::read_range(data)?)),
                Kind::Image => {
                    let mut im = ros2::read_image(data)?;
                    if let Some((te, e, g)) = self.pending_exposure.take()
                        && te == im.t_ns
                    {
                        im.exposure_s = e;
                        im.gain_db = g;
                    }
                    Some(SensorMsg::Image(im))
                }
                Kind::Exposure => {
                    let (te, e, g) = ros2::read_exposure(data)?;
                    self.pending_exposure = Some((te, e, g));
                    None
                }
                Kind::CameraInfo { events } => {
                    let (_, frame, info) = ros2::read_camera_info(data)?;
                    self.sink.camera_info(&frame, info, events);
                    None
                }
                Kind::Events => {
                    let dec = self.decoders.entry(channel).or_default();
                    Some(SensorMsg::Events(dec.decode(data)?))
                }
                Kind::GroundTruth => {
                    let o = ros2::read_odometry(data)?;
                    let thrust = match self.pending_thrust.take() {
                        Some((tt, th)) if tt == o.t_ns => th,
                        _ => [f64::NAN; 4],
                    };
                    Some(SensorMsg::GroundTruth(GroundTruth {
                        t_ns: o.t_ns,
                        p_BinW: o.p_BinW,
                        q_WB: o.q_WB,
                        v_BinW: o.v_BinW(),
                        omega_B: o.omega_B,
                        thrust,
                    }))
                }
                Kind::GroundTruthThrust => {
                    let c = ros2::read_thrust(data)?;
                    self.pending_thrust = Some((c.t_ns, c.thrust));
                    None
                }
                Kind::Estimate => {
                    let o = ros2::read_odometry(data)?;
                    Some(SensorMsg::Estimate(StateEstimate {
                        t_ns: o.t_ns,
                        p_BinW: o.p_BinW,
                        q_WB: o.q_WB,
                        v_BinW: o.v_BinW(),
                        omega_B: o.omega_B,
                    }))
                }
                Kind::Commands => Some(SensorMsg::Command(ros2::read_thrust(data)?)),
                Kind::Failures => Some(SensorMsg::Failure(ros2::read_failure(data)?)),
                Kind::Tf => {
                    for tf in ros2::read_tf_message(data)? {
                        self.sink.transform(tf);
                    }
                    None
                }
            })
        })();
        match result {
            Ok(Some(msg)) => {
                self.report.messages += 1;
                self.last_t = Some(self.last_t.map_or(t, |l| l.max(t)));
                self.sink.message(msg);
            }
            Ok(None) => {
                if kind != Kind::Skip {
                    self.last_t = Some(self.last_t.map_or(t, |l| l.max(t)));
                }
            }
            Err(e) => {
                let topic = self.channels.get(&channel).map(|c| c.topic.clone());
                self.report.issues.push(ReadIssue {
                    topic,
                    t_ns: Some(t),
                    at_byte: at,
                    error: e.to_string(),
                });
            }
        }
    }

    fn chunk(&mut self, body: &[u8], at: u64) -> Result<(), String> {
        check_lengths(op::CHUNK, body)?;
        let rec = mcap::read::parse_record(op::CHUNK, body).map_err(|e| e.to_string())?;
        let Record::Chunk { header, data } = rec else {
            return Err("not a chunk".into());
        };
        let span = format!(
            "messages from t = {:.6} s to {:.6} s lost",
            header.message_start_time as f64 * 1e-9,
            header.message_end_time as f64 * 1e-9
        );
        let n = header.uncompressed_size;
        if n > MAX_CHUNK_BYTES {
            return Err(format!(
                "chunk claims {n} uncompressed bytes (limit {MAX_CHUNK_BYTES}); {span}"
            ));
        }
        let n = n as usize;
        let compression = header.compression.as_str();
        let mut buf = std::mem::take(&mut self.chunk_buf);
        let r = self.chunk_records(
            compression,
            &data,
            n,
            &mut buf,
            header.uncompressed_crc,
            at,
            &span,
        );
        self.chunk_buf = buf;
        r
    }

    /// Decompress a chunk's records (into the re-used `buf`), check their size, CRC and framing,
    /// and only then hand them on: a corrupt chunk is dropped entirely.
    #[allow(clippy::too_many_arguments)]
    fn chunk_records(
        &mut self,
        compression: &str,
        data: &[u8],
        n: usize,
        buf: &mut Vec<u8>,
        crc: u32,
        at: u64,
        span: &str,
    ) -> Result<(), String> {
        // The declared size is a hard limit on decompression.
        let raw: &[u8] = match compression {
            "" => data,
            "zstd" => {
                buf.clear();
                buf.reserve(n);
                let dec = match &mut self.zstd {
                    Some(d) => d,
                    None => self
                        .zstd
                        .insert(zstd::bulk::Decompressor::new().map_err(|e| format!("zstd: {e}"))?),
                };
                dec.decompress_to_buffer(data, buf)
                    .map_err(|e| format!("zstd: {e}; {span}"))?;
                buf
            }
            "lz4" => {
                crate::lz4_frame::decompress(data, n, buf).map_err(|e| format!("{e}; {span}"))?;
                buf
            }
            other => return Err(format!("unsupported chunk compression `{other}`; {span}")),
        };
        if raw.len() != n {
            return Err(format!(
                "chunk decompresses to {} bytes, header says {n}; {span}",
                raw.len()
            ));
        }
        if crc != 0 {
            let got = crc32fast::hash(raw);
            if got != crc {
                return Err(format!("chunk CRC {got:08x} != {crc:08x}; {span}"));
            }
        }
        // Check the framing of every record before using any.
        let mut pos = 0usize;
        while pos < raw.len() {
            let (opcode, body, next) = next_record(raw, pos).map_err(|e| format!("{e}; {span}"))?;
            match opcode {
                op::SCHEMA | op::CHANNEL => {
                    check_lengths(opcode, body).map_err(|e| format!("{e}; {span}"))?;
                    mcap::read::parse_record(opcode, body).map_err(|e| format!("{e}; {span}"))?;
                }
                op::MESSAGE if body.len() < MESSAGE_HEADER_LEN => {
                    return Err(format!(
                        "message record of {} bytes is shorter than its header; {span}",
                        body.len()
                    ));
                }
                _ => {}
            }
            pos = next;
        }
        self.report.chunks += 1;
        let mut pos = 0usize;
        while pos < raw.len() {
            let (opcode, body, next) = next_record(raw, pos).expect("checked above");
            match opcode {
                op::MESSAGE => {
                    let channel = u16::from_le_bytes([body[0], body[1]]);
                    let log_time = u64::from_le_bytes(body[6..14].try_into().expect("8 bytes"));
                    self.message(channel, log_time, &body[MESSAGE_HEADER_LEN..], at);
                }
                op::SCHEMA | op::CHANNEL => {
                    let r = mcap::read::parse_record(opcode, body).expect("checked above");
                    self.record(r, at);
                }
                _ => {}
            }
            pos = next;
        }
        Ok(())
    }
}

/// Message record header: channel id u16, sequence u32, log time u64, publish time u64.
const MESSAGE_HEADER_LEN: usize = 2 + 4 + 8 + 8;

/// The record at `pos` of a chunk's records: `(opcode, body, position of the next record)`.
fn next_record(raw: &[u8], pos: usize) -> Result<(u8, &[u8], usize), String> {
    if raw.len() - pos < 9 {
        return Err("chunk ends inside a record header".into());
    }
    let opcode = raw[pos];
    let len = u64::from_le_bytes(raw[pos + 1..pos + 9].try_into().expect("8 bytes"));
    let start = pos + 9;
    if len > (raw.len() - start) as u64 {
        return Err(format!("record of {len} bytes overruns the chunk"));
    }
    let end = start + len as usize;
    Ok((opcode, &raw[start..end], end))
}

/// Read an MCAP log from memory, sending every decoded message to `sink` in file order.
pub fn scan_mcap<S: MessageSink>(
    bytes: &[u8],
    opts: &ReadOptions,
    sink: S,
) -> Result<(S, ReadReport), LogError> {
    let len = bytes.len() as u64;
    let mut sc = Scanner {
        opts,
        sink,
        schemas: HashMap::new(),
        channels: HashMap::new(),
        chosen: HashMap::new(),
        decoders: HashMap::new(),
        pending_exposure: None,
        pending_thrust: None,
        report: ReadReport {
            end: LogEnd::Complete,
            issues: Vec::new(),
            skipped_topics: BTreeMap::new(),
            messages: 0,
            chunks: 0,
        },
        last_t: None,
        chunk_buf: Vec::new(),
        zstd: None,
    };
    let magic = mcap::MAGIC;
    if bytes.len() < magic.len() {
        if magic.starts_with(bytes) {
            sc.report.end = LogEnd::Truncated {
                at_byte: 0,
                file_len: len,
                what: "incomplete magic bytes".into(),
                last_t_ns: None,
            };
            return Ok((sc.sink, sc.report));
        }
        return Err(LogError::NotMcap(bytes.to_vec()));
    }
    if &bytes[..magic.len()] != magic {
        return Err(LogError::NotMcap(bytes[..magic.len()].to_vec()));
    }
    let mut pos = magic.len();
    let truncated = |at: usize, what: String, last: Option<Nanos>| LogEnd::Truncated {
        at_byte: at as u64,
        file_len: len,
        what,
        last_t_ns: last,
    };
    loop {
        if pos == bytes.len() {
            sc.report.end = truncated(pos, "no footer (end of data)".into(), sc.last_t);
            break;
        }
        if bytes.len() - pos < 9 {
            sc.report.end = truncated(pos, "incomplete record header".into(), sc.last_t);
            break;
        }
        let opcode = bytes[pos];
        let rec_len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().expect("8 bytes"));
        let body_start = pos + 9;
        let avail = (bytes.len() - body_start) as u64;
        if rec_len > avail {
            let what = match opcode {
                op::CHUNK => "incomplete chunk".to_string(),
                op::MESSAGE => "incomplete message".to_string(),
                o => format!("incomplete record (opcode 0x{o:02x})"),
            };
            sc.report.end = truncated(
                pos,
                format!("{what} ({rec_len} bytes declared, {avail} present)"),
                sc.last_t,
            );
            break;
        }
        let body = &bytes[body_start..body_start + rec_len as usize];
        match opcode {
            op::CHUNK => {
                if let Err(e) = sc.chunk(body, pos as u64) {
                    sc.report.issues.push(ReadIssue {
                        topic: None,
                        t_ns: None,
                        at_byte: pos as u64,
                        error: format!("corrupt chunk skipped: {e}"),
                    });
                }
            }
            op::SCHEMA | op::CHANNEL | op::MESSAGE => {
                match check_lengths(opcode, body)
                    .and_then(|_| mcap::read::parse_record(opcode, body).map_err(|e| e.to_string()))
                {
                    Ok(r) => sc.record(r, pos as u64),
                    Err(e) => sc.report.issues.push(ReadIssue {
                        topic: None,
                        t_ns: None,
                        at_byte: pos as u64,
                        error: format!("corrupt record skipped: {e}"),
                    }),
                }
            }
            op::FOOTER => {
                sc.report.end = LogEnd::Complete;
                break;
            }
            _ => {}
        }
        pos = body_start + rec_len as usize;
    }
    Ok((sc.sink, sc.report))
}

/// Check, before handing a record to `mcap::read::parse_record`, that every length-prefixed
/// field of a Schema / Channel / Chunk record fits in the record (the parser would otherwise
/// reserve memory for whatever length a corrupt file declares).
fn check_lengths(opcode: u8, body: &[u8]) -> Result<(), String> {
    struct C<'a>(&'a [u8], usize);
    impl C<'_> {
        fn skip(&mut self, n: usize) -> Result<(), String> {
            if self.0.len() - self.1 < n {
                return Err(format!(
                    "field of {n} bytes overruns the record at offset {}",
                    self.1
                ));
            }
            self.1 += n;
            Ok(())
        }
        fn u32(&mut self) -> Result<usize, String> {
            let at = self.1;
            self.skip(4)?;
            Ok(u32::from_le_bytes(self.0[at..at + 4].try_into().expect("4 bytes")) as usize)
        }
        fn string(&mut self) -> Result<(), String> {
            let n = self.u32()?;
            self.skip(n)
        }
    }
    let mut c = C(body, 0);
    match opcode {
        op::SCHEMA => {
            c.skip(2)?;
            c.string()?;
            c.string()?;
            let n = c.u32()?;
            c.skip(n)
        }
        op::CHANNEL => {
            c.skip(4)?;
            c.string()?;
            c.string()?;
            let n = c.u32()?;
            let end = c.1 + n;
            c.skip(n)?;
            let mut m = C(&body[..end], end - n);
            while m.1 < end {
                m.string()?;
                m.string()?;
            }
            Ok(())
        }
        op::CHUNK => {
            c.skip(8 + 8 + 8 + 4)?;
            c.string()
        }
        _ => Ok(()),
    }
}

/// Collects messages into [`Streams`].
#[derive(Debug, Default)]
struct StreamsSink {
    s: Streams,
    cams: Vec<(String, CameraInfo, bool)>,
    tfs: Vec<Tf>,
}

impl MessageSink for StreamsSink {
    fn message(&mut self, msg: SensorMsg) {
        let s = &mut self.s;
        match msg {
            SensorMsg::Imu(m) => s.imu.push(m),
            SensorMsg::Range(m) => s.range.push(m),
            SensorMsg::Image(m) => s.images.push(m),
            SensorMsg::Events(m) => s.events.push(m),
            SensorMsg::GroundTruth(m) => s.ground_truth.push(m),
            SensorMsg::Estimate(m) => s.estimates.push(m),
            SensorMsg::Command(m) => s.commands.push(m),
            SensorMsg::Failure(m) => s.failures.push(m),
        }
    }
    fn camera_info(&mut self, frame: &str, info: CameraInfo, events: bool) {
        self.cams.push((frame.to_string(), info, events));
    }
    fn transform(&mut self, tf: Tf) {
        self.tfs.push(tf);
    }
}

fn sort_by_time<T>(v: &mut [T], t: impl Fn(&T) -> Nanos) {
    if v.windows(2).any(|w| t(&w[1]) < t(&w[0])) {
        v.sort_by_key(|m| t(m));
    }
}

/// Read a whole log from memory into [`Streams`] (each stream sorted by time if it was not).
pub fn read_mcap_bytes(bytes: &[u8], opts: &ReadOptions) -> Result<McapLog, LogError> {
    let (sink, report) = scan_mcap(bytes, opts, StreamsSink::default())?;
    let StreamsSink { mut s, cams, tfs } = sink;
    // The latest static transform `body -> child`.
    let body_tf = |child: &str| {
        tfs.iter()
            .rev()
            .find(|tf| tf.child == child && tf.parent == topics::FRAME_BODY)
    };
    for (frame, mut info, events) in cams {
        if let Some(tf) = body_tf(&frame) {
            info.q_BC = tf.rotation;
            info.p_CinB = tf.translation;
        }
        if events {
            s.event_camera = Some(info);
        } else {
            s.camera = Some(info);
        }
    }
    s.range_mount = body_tf(topics::FRAME_RANGE).map(|tf| tf.translation);
    sort_by_time(&mut s.imu, |m| m.t_ns);
    sort_by_time(&mut s.range, |m| m.t_ns);
    sort_by_time(&mut s.images, |m| m.t_ns);
    sort_by_time(&mut s.events, |m| m.t_ns);
    sort_by_time(&mut s.ground_truth, |m| m.t_ns);
    sort_by_time(&mut s.estimates, |m| m.t_ns);
    sort_by_time(&mut s.commands, |m| m.t_ns);
    sort_by_time(&mut s.failures, |m| m.t_ns);
    Ok(McapLog { streams: s, report })
}

/// Read a log file into [`Streams`].
pub fn read_mcap(path: impl AsRef<Path>, opts: &ReadOptions) -> Result<McapLog, LogError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| LogError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    read_mcap_bytes(&bytes, opts)
}
