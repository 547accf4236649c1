//! # ftq-data
//!
//! Shared datasets: MCAP logs with ROS 2 CDR messages (crash-safe writer and reader), dataset
//! readers (EuRoC, Event Camera Dataset, TUM, KITTI, ROS 2 mcap), trajectory metrics (ATE, RPE with
//! SE(3) / Sim(3) / position+yaw alignment), plots, and optional rerun logging.
//!
//! - [`cdr`]: CDR (XCDR1 little endian) serializer / deserializer;
//! - [`ros2`]: the ROS 2 message types, their `ros2msg` schemas and codecs;
//! - [`event_codec`]: `event_camera_msgs/msg/EventPacket` encodings (`mono` written; `mono`,
//!   `evt3`, `libcaer_cmp` read);
//! - [`topics`]: topic names and frame ids of ftq logs;
//! - [`mcap_writer`] / [`mcap_reader`]: the log writer ([`LogWriter`]) and the tolerant reader
//!   ([`read_mcap`], [`scan_mcap`]), [`write_streams`] for a whole recording;
//! - [`datasets`]: EuRoC ASL folders and Event Camera Dataset text files into [`Streams`](ftq_core::msg::Streams);
//! - [`traj_files`]: TUM / EuRoC / KITTI trajectory files ([`traj_files::Trajectory`]);
//! - [`metrics`]: association, alignment, ATE, RPE, equal to evo's and rpg_trajectory_evaluation's;
//! - [`plot`]: PNG plots (top view, error over time, attitude);
//! - `rerun_log` (feature `rerun`): trajectories, images, event frames, features, landmarks to rerun;
//! - [`synth`]: seeded synthetic recordings for tests and benchmarks;

pub mod cdr;
pub mod datasets;
pub mod error;
pub mod event_codec;
mod lz4_frame;
pub mod mcap_reader;
pub mod mcap_writer;
pub mod metrics;
pub mod plot;
#[cfg(feature = "rerun")]
pub mod rerun_log;
pub mod ros2;
pub mod synth;
pub mod topics;
pub mod traj_files;

pub use error::{DatasetError, LogError};
pub use mcap_reader::{
    LogEnd, McapLog, MessageSink, ReadIssue, ReadOptions, ReadReport, read_mcap, read_mcap_bytes,
    scan_mcap,
};
pub use mcap_writer::{LogCompression, LogOptions, LogWriter};

/// Write a whole recording (calibration first, then all messages merged in time order) to `path`.
pub fn write_streams(
    path: impl AsRef<std::path::Path>,
    s: &ftq_core::msg::Streams,
    opts: LogOptions,
) -> Result<(), LogError> {
    let mut w = LogWriter::create(path, opts)?;
    write_streams_to(&mut w, s)?;
    w.finish()?;
    Ok(())
}

/// Write a whole recording into an open writer (see [`write_streams`]).
pub fn write_streams_to<W: std::io::Write>(
    w: &mut LogWriter<W>,
    s: &ftq_core::msg::Streams,
) -> Result<(), LogError> {
    let t0 = s.time_span().map_or(0, |(a, _)| a.max(0));
    if let Some(c) = &s.camera {
        w.set_camera(t0, c)?;
    }
    if let Some(c) = &s.event_camera {
        w.set_event_camera(t0, c)?;
    }
    if let Some(p) = &s.range_mount {
        w.set_range_mount(t0, p)?;
    }
    for m in merged(s) {
        w.write(&m)?;
    }
    Ok(())
}

/// All messages of `s` in one time-ordered list (stable: ties keep stream order).
pub fn merged(s: &ftq_core::msg::Streams) -> Vec<ftq_core::msg::SensorMsg> {
    use ftq_core::msg::SensorMsg as M;
    let mut v: Vec<M> = Vec::new();
    v.extend(s.ground_truth.iter().map(|m| M::GroundTruth(*m)));
    v.extend(s.imu.iter().map(|m| M::Imu(*m)));
    v.extend(s.range.iter().map(|m| M::Range(*m)));
    v.extend(s.estimates.iter().map(|m| M::Estimate(*m)));
    v.extend(s.commands.iter().map(|m| M::Command(*m)));
    v.extend(s.failures.iter().map(|m| M::Failure(*m)));
    v.extend(s.images.iter().cloned().map(M::Image));
    v.extend(s.events.iter().cloned().map(M::Events));
    v.sort_by_key(|m| m.t_ns());
    v
}
