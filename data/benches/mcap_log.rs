//! Write and read a 60 s log with 50 Hz 376x240 images and events at 2 Mev/s (plus IMU and
//! ground truth at 200 Hz, range at 100 Hz, 500 event packets per second), in memory.
//! Real time is 60 s: the ratio `60 s / time` is the speed-up over real time.
//!
//! Run: `cargo bench -p ftq-data --bench mcap_log`. The byte counter is the raw payload
//! (image and event bytes as ROS messages), so divan's throughput is payload MB/s.
//!
//! Baseline, measured in the same run: `*_mcap_crate` writes the same messages with the `mcap`
//! crate's `Writer` (same compression, level and chunk size; ftq's CDR encoders into a message
//! buffer, then `write_to_known_channel`), and reads with the `mcap` crate's `MessageStream` and
//! ftq's decoders.

use ftq_core::msg::{EventPacket, Image, SensorMsg};
use ftq_core::rng::Rng;
use ftq_data::cdr::CdrWriter;
use ftq_data::event_codec::EventDecoder;
use ftq_data::synth;
use ftq_data::*;
use std::io::Cursor;
use std::sync::OnceLock;

const SECONDS: i64 = 60;
const PACKET_HZ: i64 = 500;
const EVENTS_PER_S: usize = 2_000_000;

fn main() {
    divan::main();
}

struct Pool {
    packets: Vec<EventPacket>,
    images: Vec<ftq_core::msg::Image>,
}

/// One second of packets and images, re-stamped for every second of the log.
fn pool() -> &'static Pool {
    static P: OnceLock<Pool> = OnceLock::new();
    P.get_or_init(|| {
        let mut rng = Rng::new(7);
        let period = 1_000_000_000 / PACKET_HZ;
        let per = EVENTS_PER_S / PACKET_HZ as usize;
        let packets = (0..PACKET_HZ)
            .map(|k| synth::events(&mut rng, k * period, (k + 1) * period, per, 346, 260))
            .collect();
        let images = (0..50)
            .map(|k| synth::image(&mut rng, k * 20_000_000, 376, 240))
            .collect();
        Pool { packets, images }
    })
}

/// Raw payload bytes of the log (events as 8-byte words, image pixels).
fn payload_bytes() -> u64 {
    (SECONDS as u64) * (EVENTS_PER_S as u64 * 8 + 50 * 376 * 240)
}

/// What the benchmark writes into.
trait Log {
    fn msg(&mut self, m: &SensorMsg);
    fn image(&mut self, m: &Image);
    fn events(&mut self, p: &EventPacket);
    fn done(self) -> Vec<u8>;
}

/// Output buffers, re-used across iterations and pre-faulted, so that the timings measure the
/// writer and not the kernel handing out 1.2 GB of fresh zeroed pages.
static BUFFERS: std::sync::Mutex<Vec<Vec<u8>>> = std::sync::Mutex::new(Vec::new());

fn sink() -> Cursor<Vec<u8>> {
    let mut v = BUFFERS.lock().unwrap().pop().unwrap_or_else(|| {
        let mut v = Vec::with_capacity(1_400_000_000);
        v.resize(v.capacity(), 1);
        v
    });
    v.clear();
    Cursor::new(v)
}

fn recycle(v: Vec<u8>) -> usize {
    let n = v.len();
    BUFFERS.lock().unwrap().push(v);
    n
}

fn ftq_writer(compression: LogCompression) -> LogWriter<Cursor<Vec<u8>>> {
    let opts = LogOptions {
        compression,
        ..Default::default()
    };
    LogWriter::new(sink(), opts).unwrap()
}

impl Log for LogWriter<Cursor<Vec<u8>>> {
    fn msg(&mut self, m: &SensorMsg) {
        self.write(m).unwrap()
    }
    fn image(&mut self, m: &Image) {
        self.write_image(m).unwrap()
    }
    fn events(&mut self, p: &EventPacket) {
        self.write_events(p).unwrap()
    }
    fn done(self) -> Vec<u8> {
        self.finish().unwrap().into_inner()
    }
}

/// Baseline: the `mcap` crate's writer, messages serialized into a buffer first.
struct McapCrate {
    w: mcap::Writer<Cursor<Vec<u8>>>,
    ids: std::collections::BTreeMap<&'static str, u16>,
    cdr: CdrWriter,
    seq: u64,
}

impl McapCrate {
    fn new(compression: LogCompression) -> Self {
        let w = mcap::WriteOptions::new()
            .profile("ros2")
            .compression(match compression {
                LogCompression::Zstd => Some(mcap::Compression::Zstd),
                LogCompression::Lz4 => Some(mcap::Compression::Lz4),
                LogCompression::None => None,
            })
            .compression_threads(0)
            .calculate_data_section_crc(false)
            .compression_level(LogOptions::default().compression_level)
            .chunk_size(Some(LogOptions::default().chunk_size))
            .create(sink())
            .unwrap();
        Self {
            w,
            ids: Default::default(),
            cdr: CdrWriter::with_capacity(1 << 16),
            seq: 0,
        }
    }
    /// Write the CDR buffer on `topic`.
    fn emit(&mut self, topic: &'static str, schema: &'static str, t: i64) {
        let id = match self.ids.get(topic) {
            Some(id) => *id,
            None => {
                let text = ros2::schemas::text(schema).unwrap();
                let sid = self
                    .w
                    .add_schema(schema, "ros2msg", text.as_bytes())
                    .unwrap();
                let id = self
                    .w
                    .add_channel(sid, topic, "cdr", &Default::default())
                    .unwrap();
                self.ids.insert(topic, id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: 0,
            log_time: t as u64,
            publish_time: t as u64,
        };
        self.w
            .write_to_known_channel(&header, self.cdr.as_bytes())
            .unwrap();
    }
}

impl Log for McapCrate {
    fn msg(&mut self, m: &SensorMsg) {
        use ros2::schemas as s;
        let t = m.t_ns();
        self.cdr.reset();
        match m {
            SensorMsg::Imu(x) => {
                ros2::write_imu(&mut self.cdr, x, topics::FRAME_IMU);
                self.emit(topics::IMU, s::IMU, t);
            }
            SensorMsg::Range(x) => {
                ros2::write_range(&mut self.cdr, x, topics::FRAME_RANGE);
                self.emit(topics::RANGE, s::RANGE, t);
            }
            SensorMsg::GroundTruth(g) => {
                ros2::write_thrust(&mut self.cdr, t, &g.thrust, topics::FRAME_BODY);
                self.emit(topics::GROUND_TRUTH_THRUST, s::ROTOR_THRUST, t);
                self.cdr.reset();
                let o = ros2::Odom::from_truth(g);
                ros2::write_odometry(&mut self.cdr, &o, topics::FRAME_WORLD, topics::FRAME_BODY);
                self.emit(topics::GROUND_TRUTH, s::ODOMETRY, t);
            }
            SensorMsg::Estimate(e) => {
                let o = ros2::Odom::from_estimate(e);
                ros2::write_odometry(&mut self.cdr, &o, topics::FRAME_WORLD, topics::FRAME_BODY);
                self.emit(topics::ESTIMATE, s::ODOMETRY, t);
            }
            SensorMsg::Command(c) => {
                ros2::write_thrust(&mut self.cdr, t, &c.thrust, topics::FRAME_BODY);
                self.emit(topics::COMMANDS, s::ROTOR_THRUST, t);
            }
            SensorMsg::Failure(f) => {
                ros2::write_failure(&mut self.cdr, f, topics::FRAME_BODY);
                self.emit(topics::FAILURES, s::ROTOR_FAILURE, t);
            }
            SensorMsg::Image(m) => self.image(m),
            SensorMsg::Events(p) => self.events(p),
        }
    }
    fn image(&mut self, m: &Image) {
        self.cdr.reset();
        ros2::write_exposure(
            &mut self.cdr,
            m.t_ns,
            m.exposure_s,
            m.gain_db,
            topics::FRAME_CAM,
        );
        self.emit(topics::EXPOSURE, ros2::schemas::EXPOSURE, m.t_ns);
        self.cdr.reset();
        ros2::write_image(&mut self.cdr, m, topics::FRAME_CAM);
        self.emit(topics::IMAGE, ros2::schemas::IMAGE, m.t_ns);
    }
    fn events(&mut self, p: &EventPacket) {
        self.cdr.reset();
        let n = p.events.len();
        event_codec::write_mono(
            &mut self.cdr,
            p,
            0..n,
            p.t_ns,
            self.seq,
            topics::FRAME_EVENT_CAM,
        )
        .unwrap();
        self.seq += 1;
        self.emit(topics::EVENTS, ros2::schemas::EVENT_PACKET, p.t_ns);
    }
    fn done(mut self) -> Vec<u8> {
        self.w.finish().unwrap();
        self.w.into_inner().into_inner()
    }
}

fn write_log<L: Log>(mut w: L) -> Vec<u8> {
    let p = pool();
    let all = synth::messages(&synth::SynthSpec {
        duration_s: 1.0,
        image_hz: 1e-9,
        events_per_s: 0.0,
        packet_hz: 1.0,
        ..Default::default()
    });
    // 200 Hz IMU / ground truth / commands, 100 Hz range and estimates of the first second.
    let small: Vec<SensorMsg> = all
        .into_iter()
        .filter(|m| !matches!(m, SensorMsg::Image(_) | SensorMsg::Events(_)))
        .collect();
    let mut pk = p.packets.clone();
    let mut im = p.images.clone();
    for s in 0..SECONDS {
        let off = s * 1_000_000_000;
        let mut msgs: Vec<SensorMsg> = Vec::with_capacity(small.len());
        for m in &small {
            let mut m = m.clone();
            match &mut m {
                SensorMsg::Imu(x) => x.t_ns += off,
                SensorMsg::Range(x) => x.t_ns += off,
                SensorMsg::GroundTruth(x) => x.t_ns += off,
                SensorMsg::Estimate(x) => x.t_ns += off,
                SensorMsg::Command(x) => x.t_ns += off,
                SensorMsg::Failure(x) => x.t_ns += off,
                _ => {}
            }
            if m.t_ns() < off + 1_000_000_000 {
                msgs.push(m);
            }
        }
        for (dst, src) in pk.iter_mut().zip(&p.packets) {
            dst.t_ns = src.t_ns + off;
            for (e, s0) in dst.events.iter_mut().zip(&src.events) {
                e.t_ns = s0.t_ns + off;
            }
        }
        for (dst, src) in im.iter_mut().zip(&p.images) {
            dst.t_ns = src.t_ns + off;
        }
        // Merge by time without copying the big messages.
        msgs.sort_by_key(|m| m.t_ns());
        let (mut i, mut j, mut k) = (0, 0, 0);
        loop {
            let ti = msgs.get(i).map_or(i64::MAX, |m| m.t_ns());
            let tj = pk.get(j).map_or(i64::MAX, |m| m.t_ns);
            let tk = im.get(k).map_or(i64::MAX, |m| m.t_ns);
            if ti == i64::MAX && tj == i64::MAX && tk == i64::MAX {
                break;
            }
            if ti <= tj && ti <= tk {
                w.msg(&msgs[i]);
                i += 1;
            } else if tk <= tj {
                w.image(&im[k]);
                k += 1;
            } else {
                w.events(&pk[j]);
                j += 1;
            }
        }
    }
    w.done()
}

struct Count(u64);
impl MessageSink for Count {
    fn message(&mut self, m: SensorMsg) {
        self.0 += match m {
            SensorMsg::Events(p) => p.events.len() as u64,
            _ => 1,
        };
    }
}

fn log(compression: LogCompression) -> &'static [u8] {
    static Z: OnceLock<Vec<u8>> = OnceLock::new();
    static L: OnceLock<Vec<u8>> = OnceLock::new();
    let cell = if compression == LogCompression::Zstd {
        &Z
    } else {
        &L
    };
    cell.get_or_init(|| {
        let b = write_log(ftq_writer(compression));
        eprintln!(
            "{compression:?} log: {:.1} MB for {:.1} MB payload",
            b.len() as f64 / 1e6,
            payload_bytes() as f64 / 1e6
        );
        b
    })
}

const ARGS: [LogCompression; 2] = [LogCompression::Lz4, LogCompression::Zstd];

#[divan::bench(args = ARGS, sample_count = 3, sample_size = 1)]
fn write_60s(bencher: divan::Bencher, compression: LogCompression) {
    pool();
    bencher
        .counter(divan::counter::BytesCount::new(payload_bytes()))
        .bench(|| recycle(write_log(ftq_writer(compression))));
}

#[divan::bench(args = ARGS, sample_count = 3, sample_size = 1)]
fn write_60s_mcap_crate(bencher: divan::Bencher, compression: LogCompression) {
    pool();
    bencher
        .counter(divan::counter::BytesCount::new(payload_bytes()))
        .bench(|| recycle(write_log(McapCrate::new(compression))));
}

#[divan::bench(args = ARGS, sample_count = 3, sample_size = 1)]
fn read_60s(bencher: divan::Bencher, compression: LogCompression) {
    let bytes = log(compression);
    bencher
        .counter(divan::counter::BytesCount::new(payload_bytes()))
        .bench(|| {
            let (c, report) = scan_mcap(bytes, &ReadOptions::default(), Count(0)).unwrap();
            assert!(report.issues.is_empty());
            assert!(c.0 >= SECONDS as u64 * EVENTS_PER_S as u64);
            c.0
        });
}

/// Baseline reader: the `mcap` crate's `MessageStream`, then ftq's decoders by topic.
#[divan::bench(args = ARGS, sample_count = 3, sample_size = 1)]
fn read_60s_mcap_crate(bencher: divan::Bencher, compression: LogCompression) {
    let bytes = log(compression);
    bencher
        .counter(divan::counter::BytesCount::new(payload_bytes()))
        .bench(|| {
            let mut c = Count(0);
            let mut dec = EventDecoder::new();
            for m in mcap::MessageStream::new(bytes).unwrap() {
                let m = m.unwrap();
                let msg = match m.channel.topic.as_str() {
                    topics::EVENTS => SensorMsg::Events(dec.decode(&m.data).unwrap()),
                    topics::IMAGE => SensorMsg::Image(ros2::read_image(&m.data).unwrap()),
                    topics::IMU => SensorMsg::Imu(ros2::read_imu(&m.data).unwrap()),
                    topics::RANGE => SensorMsg::Range(ros2::read_range(&m.data).unwrap()),
                    topics::COMMANDS => SensorMsg::Command(ros2::read_thrust(&m.data).unwrap()),
                    _ => continue,
                };
                c.message(msg);
            }
            assert!(c.0 >= SECONDS as u64 * EVENTS_PER_S as u64);
            c.0
        });
}
