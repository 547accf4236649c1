//! MCAP log round trip, truncation at many cut points, corrupt records, and real recordings.

use ftq_core::msg::Streams;
use ftq_data::synth::{self, SynthSpec};
use ftq_data::*;
use std::io::Cursor;

fn write_mem(s: &Streams, opts: LogOptions) -> Vec<u8> {
    let mut w = LogWriter::new(Cursor::new(Vec::new()), opts).unwrap();
    write_streams_to(&mut w, s).unwrap();
    w.finish().unwrap().into_inner()
}

/// Equal except range, which ROS stores as float32.
fn assert_same(a: &Streams, b: &Streams) {
    assert_eq!(a.imu, b.imu);
    assert_eq!(a.images, b.images);
    assert_eq!(a.events, b.events);
    assert_eq!(a.ground_truth.len(), b.ground_truth.len());
    for (x, y) in a.ground_truth.iter().zip(&b.ground_truth) {
        assert_eq!(
            (x.t_ns, x.p_BinW, x.q_WB, x.omega_B, x.thrust),
            (y.t_ns, y.p_BinW, y.q_WB, y.omega_B, y.thrust)
        );
        assert!((x.v_BinW - y.v_BinW).norm() < 1e-12);
    }
    assert_eq!(a.estimates.len(), b.estimates.len());
    assert_eq!(a.commands, b.commands);
    assert_eq!(a.failures, b.failures);
    assert_eq!(a.camera, b.camera);
    assert_eq!(a.event_camera, b.event_camera);
    assert_eq!(a.range_mount, b.range_mount);
    assert_eq!(a.range.len(), b.range.len());
    for (x, y) in a.range.iter().zip(&b.range) {
        assert_eq!(x.t_ns, y.t_ns);
        match (x.range_m, y.range_m) {
            (Some(p), Some(q)) => assert!((p - q).abs() <= 1e-6 * p.abs()),
            (None, None) => {}
            other => panic!("range mismatch {other:?}"),
        }
    }
}

#[test]
fn round_trip_all_streams_all_compressions() {
    let s = synth::streams(&SynthSpec {
        duration_s: 0.5,
        ..Default::default()
    });
    s.validate().unwrap();
    for compression in [
        LogCompression::Zstd,
        LogCompression::Lz4,
        LogCompression::None,
    ] {
        let bytes = write_mem(
            &s,
            LogOptions {
                compression,
                ..Default::default()
            },
        );
        let log = read_mcap_bytes(&bytes, &ReadOptions::default()).unwrap();
        assert_eq!(log.report.end, LogEnd::Complete, "{compression:?}");
        assert!(log.report.issues.is_empty(), "{:?}", log.report.issues);
        assert!(
            log.report.skipped_topics.is_empty(),
            "{:?}",
            log.report.skipped_topics
        );
        log.streams.validate().unwrap();
        assert_same(&s, &log.streams);
    }
}

#[test]
#[allow(non_snake_case)]
fn range_mount_round_trips_beside_the_camera_transforms() {
    let mut s = synth::streams(&SynthSpec {
        duration_s: 0.2,
        ..Default::default()
    });
    let p_SinB = nalgebra::Vector3::new(0.01, -0.02, -0.03);
    s.range_mount = Some(p_SinB);
    let log = read_mcap_bytes(
        &write_mem(&s, LogOptions::default()),
        &ReadOptions::default(),
    )
    .unwrap();
    assert_eq!(log.streams.range_mount, Some(p_SinB));
    // The camera extrinsics come from the same /tf_static set and must survive beside it.
    assert_eq!(log.streams.camera, s.camera);
    assert_eq!(log.streams.event_camera, s.event_camera);
    s.range_mount = None;
    let log = read_mcap_bytes(
        &write_mem(&s, LogOptions::default()),
        &ReadOptions::default(),
    )
    .unwrap();
    assert_eq!(log.streams.range_mount, None);
    let mut w = LogWriter::new(Cursor::new(Vec::new()), LogOptions::default()).unwrap();
    let err = w
        .set_range_mount(0, &nalgebra::Vector3::new(0.0, f64::NAN, 0.0))
        .unwrap_err();
    assert!(err.to_string().contains("range mount"), "{err}");
}

#[test]
fn same_input_gives_same_bytes() {
    let s = synth::streams(&SynthSpec {
        duration_s: 0.3,
        ..Default::default()
    });
    assert_eq!(
        write_mem(&s, LogOptions::default()),
        write_mem(&s, LogOptions::default())
    );
}

fn is_prefix<T: PartialEq + std::fmt::Debug>(part: &[T], full: &[T], what: &str) {
    assert!(part.len() <= full.len(), "{what}");
    assert_eq!(part, &full[..part.len()], "{what}");
}

#[test]
fn truncated_at_many_cut_points_reads_a_prefix() {
    let s = synth::streams(&SynthSpec {
        duration_s: 1.0,
        ..Default::default()
    });
    let opts = LogOptions {
        chunk_size: 16 << 10,
        flush_every_ns: 50_000_000,
        ..Default::default()
    };
    let bytes = write_mem(&s, opts);
    let full = read_mcap_bytes(&bytes, &ReadOptions::default())
        .unwrap()
        .streams;
    let n = bytes.len();
    let mut cuts: Vec<usize> = (0..16).collect();
    cuts.extend((1..400).map(|i| i * n / 400));
    cuts.extend(n - 16..n);
    let mut prev_msgs = 0;
    let mut saw_data = false;
    for cut in cuts {
        let log = read_mcap_bytes(&bytes[..cut], &ReadOptions::default())
            .unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        match &log.report.end {
            LogEnd::Truncated {
                at_byte, file_len, ..
            } => {
                assert!(*at_byte <= cut as u64 && *file_len == cut as u64);
                let msg = log.report.end.to_string();
                assert!(
                    msg.contains("truncated") && msg.contains(&format!("of {cut}")),
                    "{msg}"
                );
            }
            // Only the end magic is missing: nothing is lost.
            LogEnd::Complete => {
                assert_eq!(log.streams, full, "cut at {cut} of {n} reported complete")
            }
        }
        assert!(
            log.report.issues.is_empty(),
            "cut {cut}: {:?}",
            log.report.issues
        );
        let st = &log.streams;
        is_prefix(&st.imu, &full.imu, "imu");
        is_prefix(&st.images, &full.images, "images");
        is_prefix(&st.events, &full.events, "events");
        is_prefix(&st.commands, &full.commands, "commands");
        is_prefix(&st.ground_truth, &full.ground_truth, "ground truth");
        assert!(
            log.report.messages >= prev_msgs,
            "more bytes never give fewer messages"
        );
        prev_msgs = log.report.messages;
        saw_data |= !st.imu.is_empty();
    }
    assert!(saw_data);
    // Cut right at the end of the data section: every message is there.
    let last = read_mcap_bytes(&bytes[..n - 1], &ReadOptions::default()).unwrap();
    assert_eq!(last.streams.imu.len(), full.imu.len());
}

/// Cuts at and around every record boundary of the file (in the record header, right after it,
/// one byte before the next record), for every compression: each gives a clean prefix, chunks
/// before the cut are all kept, and nothing after the cut is invented.
#[test]
fn truncated_at_every_record_boundary_keeps_every_complete_chunk() {
    let s = synth::streams(&SynthSpec {
        duration_s: 0.4,
        ..Default::default()
    });
    for compression in [
        LogCompression::Lz4,
        LogCompression::Zstd,
        LogCompression::None,
    ] {
        let opts = LogOptions {
            compression,
            chunk_size: 8 << 10,
            flush_every_ns: 40_000_000,
            ..Default::default()
        };
        let bytes = write_mem(&s, opts);
        let full = read_mcap_bytes(&bytes, &ReadOptions::default()).unwrap();
        // Top-level records: (start, end, opcode), up to the footer.
        let mut recs = Vec::new();
        let mut pos = 8;
        while pos + 9 <= bytes.len() {
            let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
            recs.push((pos, pos + 9 + len, bytes[pos]));
            if bytes[pos] == 0x02 {
                break;
            }
            pos += 9 + len;
        }
        assert!(recs.iter().filter(|r| r.2 == 0x06).count() > 10);
        for &(start, end, _) in &recs {
            let chunks_before = recs.iter().filter(|r| r.2 == 0x06 && r.1 <= start).count();
            for cut in [start, start + 1, start + 8, start + 9, start + 10, end - 1] {
                let cut = cut.min(end - 1).max(start);
                let log = read_mcap_bytes(&bytes[..cut], &ReadOptions::default())
                    .unwrap_or_else(|e| panic!("{compression:?} cut at {cut}: {e}"));
                assert!(
                    matches!(log.report.end, LogEnd::Truncated { at_byte, .. } if at_byte as usize == start),
                    "{compression:?} cut at {cut}: {:?}",
                    log.report.end
                );
                assert!(log.report.issues.is_empty(), "{:?}", log.report.issues);
                assert_eq!(log.report.chunks as usize, chunks_before, "cut at {cut}");
                let st = &log.streams;
                is_prefix(&st.imu, &full.streams.imu, "imu");
                is_prefix(&st.events, &full.streams.events, "events");
                is_prefix(&st.images, &full.streams.images, "images");
            }
        }
    }
}

#[test]
fn killed_writer_keeps_what_was_flushed() {
    let dir = std::env::temp_dir().join(format!("ftq_data_killed_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("killed.mcap");
    let s = synth::streams(&SynthSpec {
        duration_s: 2.0,
        ..Default::default()
    });
    let mut w = LogWriter::create(&path, LogOptions::default()).unwrap();
    for m in merged(&s) {
        w.write(&m).unwrap();
    }
    // A killed process runs no destructor: no finish, no summary, no final flush.
    std::mem::forget(w);
    let log = read_mcap(&path, &ReadOptions::default()).unwrap();
    let LogEnd::Truncated {
        last_t_ns: Some(last),
        ..
    } = log.report.end
    else {
        panic!("expected a truncated log, got {:?}", log.report.end)
    };
    // Flushed every 0.25 s of log time: at most that much (plus one step) is lost.
    assert!(last >= 2_000_000_000 - 255_000_000, "last kept t = {last}");
    assert_eq!(log.streams.imu[..], s.imu[..log.streams.imu.len()]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn corrupt_message_is_reported_with_topic_and_time_and_skipped() {
    use std::collections::BTreeMap;
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let text = ros2::schemas::text(ros2::schemas::IMU).unwrap();
    let sid = w
        .add_schema(ros2::schemas::IMU, "ros2msg", text.as_bytes())
        .unwrap();
    let cid = w.add_channel(sid, "/imu", "cdr", &BTreeMap::new()).unwrap();
    let s = synth::streams(&SynthSpec {
        duration_s: 0.05,
        ..Default::default()
    });
    let mut cdr = cdr::CdrWriter::new();
    for (i, m) in s.imu.iter().enumerate() {
        cdr.reset();
        ros2::write_imu(&mut cdr, m, "imu");
        let mut data = cdr.as_bytes().to_vec();
        if i == 3 {
            data.truncate(40);
        }
        let header = mcap::records::MessageHeader {
            channel_id: cid,
            sequence: i as u32,
            log_time: m.t_ns as u64,
            publish_time: m.t_ns as u64,
        };
        w.write_to_known_channel(&header, &data).unwrap();
    }
    w.finish().unwrap();
    let bytes = w.into_inner().into_inner();
    let log = read_mcap_bytes(&bytes, &ReadOptions::default()).unwrap();
    assert_eq!(log.report.end, LogEnd::Complete);
    assert_eq!(log.streams.imu.len(), s.imu.len() - 1);
    assert_eq!(log.report.issues.len(), 1);
    let issue = &log.report.issues[0];
    assert_eq!(
        (issue.topic.as_deref(), issue.t_ns),
        (Some("/imu"), Some(s.imu[3].t_ns))
    );
    let text = issue.to_string();
    assert!(
        text.contains("/imu") && text.contains("0.015000 s"),
        "{text}"
    );
}

#[test]
fn corrupt_chunk_is_skipped_and_the_rest_read() {
    let s = synth::streams(&SynthSpec {
        duration_s: 1.0,
        ..Default::default()
    });
    let opts = LogOptions {
        chunk_size: 16 << 10,
        flush_every_ns: 100_000_000,
        ..Default::default()
    };
    let mut bytes = write_mem(&s, opts);
    let full = read_mcap_bytes(&bytes, &ReadOptions::default()).unwrap();
    // Flip 64 bytes inside the compressed records of the chunk that holds the file's middle
    // (record framing intact: the reader must notice through the chunk's CRC / decompression).
    let mid = bytes.len() / 2;
    let mut pos = 8;
    let body = loop {
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if bytes[pos] == 0x06 && pos + 9 + len > mid {
            break pos + 9..pos + 9 + len;
        }
        pos += 9 + len;
    };
    let at = body.start + body.len() / 2;
    assert!(body.len() > 200);
    for b in &mut bytes[at..at + 64] {
        *b ^= 0x5A;
    }
    let log = read_mcap_bytes(&bytes, &ReadOptions::default()).unwrap();
    assert!(!log.report.issues.is_empty());
    assert!(
        log.report.issues.iter().any(|i| i.error.contains("lost")),
        "{:?}",
        log.report.issues
    );
    assert!(log.streams.imu.len() < full.streams.imu.len());
    assert!(log.streams.imu.len() > full.streams.imu.len() / 3);
}

#[test]
fn garbage_is_an_error_not_a_panic() {
    assert!(matches!(
        read_mcap_bytes(b"hello world, not mcap", &ReadOptions::default()),
        Err(LogError::NotMcap(_))
    ));
    assert!(read_mcap("/nonexistent/x.mcap", &ReadOptions::default()).is_err());
    let empty = read_mcap_bytes(b"", &ReadOptions::default()).unwrap();
    assert!(matches!(empty.report.end, LogEnd::Truncated { .. }));
}

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data");

#[test]
fn reads_a_real_ros2_recording_nav2() {
    let log = read_mcap(
        format!("{DATA}/evo_test_data/nav2_turtlebot.mcap"),
        &ReadOptions::default(),
    )
    .unwrap();
    assert_eq!(log.report.end, LogEnd::Complete);
    assert!(log.report.issues.is_empty(), "{:?}", log.report.issues);
    // /odom (nav_msgs/Odometry) becomes the estimate stream; /amcl_pose, /tf are skipped.
    assert_eq!(log.streams.estimates.len(), 2639);
    assert_eq!(log.report.skipped_topics["/tf"].1, 5422);
    log.streams.validate().unwrap();
    let z: Vec<f64> = log.streams.estimates.iter().map(|e| e.p_BinW.z).collect();
    assert!(z.iter().all(|z| z.abs() < 1e-3), "a ground robot");
}

#[test]
fn reads_real_event_packets_libcaer_cmp() {
    let log = read_mcap(
        format!("{DATA}/event_camera_py_samples/test_events_2_0.mcap"),
        &ReadOptions::default(),
    )
    .unwrap();
    assert_eq!(log.report.end, LogEnd::Complete);
    assert!(log.report.issues.is_empty(), "{:?}", log.report.issues);
    let ev = &log.streams.events;
    assert_eq!(ev.len(), 100);
    let n: usize = ev.iter().map(|p| p.events.len()).sum();
    // The first payload has 35868 bytes = 17934 words; most words are events.
    assert!(n > 100 * 5_000, "{n} events");
    for p in ev {
        assert_eq!((p.width, p.height), (346, 260));
        assert!(p.events.iter().all(|e| e.x < 346 && e.y < 260));
    }
    // Event times lie between the packet's time_base (1744227144.732712 s for the first) and a
    // few tens of milliseconds later.
    let first = &ev[0].events;
    assert!(first[0].t_ns >= 1_744_227_144_732_712_000);
    assert!(first.last().unwrap().t_ns < 1_744_227_144_732_712_000 + 50_000_000);
    log.streams.validate().unwrap();
    let on = ev
        .iter()
        .flat_map(|p| &p.events)
        .filter(|e| e.polarity)
        .count();
    assert!(on > n / 10 && on < n * 9 / 10, "both polarities present");
}

/// The summary section, chunk indexes and message indexes are what an indexed MCAP reader uses
/// (Foxglove, `mcap` CLI): check them with the `mcap` crate's own reader, for every compression.
#[test]
fn summary_and_indexes_agree_with_the_mcap_crate_reader() {
    let s = synth::streams(&SynthSpec {
        duration_s: 0.5,
        ..Default::default()
    });
    for compression in [
        LogCompression::Lz4,
        LogCompression::Zstd,
        LogCompression::None,
    ] {
        let opts = LogOptions {
            compression,
            chunk_size: 32 << 10,
            ..Default::default()
        };
        let bytes = write_mem(&s, opts);
        // Sequential reading (checks chunk CRCs and decompression).
        let stream: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().expect("summary");
        let stats = summary.stats.as_ref().expect("statistics");
        assert_eq!(stats.message_count, stream.len() as u64, "{compression:?}");
        assert_eq!(stats.chunk_count as usize, summary.chunk_indexes.len());
        assert_eq!(stats.channel_count as usize, summary.channels.len());
        assert_eq!(stats.schema_count as usize, summary.schemas.len());
        assert_eq!(
            stats.message_start_time,
            stream.iter().map(|m| m.log_time).min().unwrap()
        );
        assert_eq!(
            stats.message_end_time,
            stream.iter().map(|m| m.log_time).max().unwrap()
        );
        let per_channel: u64 = stats.channel_message_counts.values().sum();
        assert_eq!(per_channel, stats.message_count);
        assert!(summary.chunk_indexes.len() > 3);
        // Every message reached through the indexes equals the one read in sequence.
        let mut indexed = Vec::new();
        for ci in &summary.chunk_indexes {
            let idx = summary.read_message_indexes(&bytes, ci).unwrap();
            for entries in idx.values() {
                for e in entries {
                    let m = summary.seek_message(&bytes, ci, e).unwrap();
                    assert_eq!(m.log_time, e.log_time);
                    indexed.push((
                        m.log_time,
                        m.channel.topic.clone(),
                        m.sequence,
                        m.data.to_vec(),
                    ));
                }
            }
        }
        let mut seq: Vec<_> = stream
            .iter()
            .map(|m| {
                (
                    m.log_time,
                    m.channel.topic.clone(),
                    m.sequence,
                    m.data.to_vec(),
                )
            })
            .collect();
        indexed.sort();
        seq.sort();
        assert_eq!(indexed.len(), seq.len());
        assert!(indexed == seq, "{compression:?}: indexed messages differ");
    }
}
