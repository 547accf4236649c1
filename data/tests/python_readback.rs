//! A log written by ftq, message by message, read back by the Python `mcap` +
//! `mcap-ros2-support` readers (data/scripts/check_mcap.py) and compared with a JSON dump of
//! what was written. Skipped, with a notice, only when python3 or those modules are missing
//! (CI installs them: `pip install mcap mcap-ros2-support`).

use ftq_core::msg::{SensorMsg, Streams};
use ftq_data::ros2::Odom;
use ftq_data::synth::{self, SynthSpec};
use ftq_data::*;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::process::Command;

fn python_ready() -> bool {
    Command::new("python3")
        .args(["-c", "import mcap, mcap_ros2.decoder"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

fn stamp(t: i64) -> Value {
    json!(t)
}

/// The summary check_mcap.py computes, from what ftq wrote.
fn dump(s: &Streams) -> Value {
    let mut topics: BTreeMap<&str, Vec<Value>> = BTreeMap::new();
    let t0 = s.time_span().unwrap().0;
    let cam_info = |c: &ftq_core::msg::CameraInfo| {
        let ftq_core::msg::CameraModel::PinholeRadtan {
            fx,
            fy,
            cx,
            cy,
            k1,
            k2,
            p1,
            p2,
        } = c.model
        else {
            panic!("synthetic cameras are radtan")
        };
        json!({"t": t0, "stamp": stamp(t0), "width": c.width, "height": c.height, "distortion_model": "plumb_bob",
               "d": [k1, k2, p1, p2, 0.0], "k": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]})
    };
    let cam = s.camera.as_ref().unwrap();
    let ecam = s.event_camera.as_ref().unwrap();
    topics
        .entry(topics::CAMERA_INFO)
        .or_default()
        .push(cam_info(cam));
    topics
        .entry(topics::EVENT_CAMERA_INFO)
        .or_default()
        .push(cam_info(ecam));
    let tf = |c: &ftq_core::msg::CameraInfo, child: &str| {
        json!(["body", child, c.p_CinB.x, c.p_CinB.y, c.p_CinB.z])
    };
    topics
        .entry(topics::TF_STATIC)
        .or_default()
        .push(json!({"t": t0, "transforms": [tf(cam, "cam0")]}));
    topics
        .entry(topics::TF_STATIC)
        .or_default()
        .push(json!({"t": t0, "transforms": [tf(cam, "cam0"), tf(ecam, "event_cam0")]}));
    if let Some(p) = &s.range_mount {
        topics
            .entry(topics::TF_STATIC)
            .or_default()
            .push(json!({"t": t0, "transforms": [
            tf(cam, "cam0"), tf(ecam, "event_cam0"), json!(["body", "range", p.x, p.y, p.z])]}));
    }
    for m in merged(s) {
        let t = m.t_ns();
        match &m {
            SensorMsg::Imu(m) => topics.entry(topics::IMU).or_default().push(json!({"t": t, "stamp": t,
                "gyro": [m.gyro.x, m.gyro.y, m.gyro.z], "acc": [m.acc.x, m.acc.y, m.acc.z], "orientation_covariance0": -1.0})),
            SensorMsg::Range(m) => topics.entry(topics::RANGE).or_default().push(json!({"t": t, "stamp": t,
                "range": m.range_m.map(|r| r as f32 as f64), "radiation_type": 1})),
            SensorMsg::Image(m) => {
                topics.entry(topics::EXPOSURE).or_default().push(json!({"t": t, "stamp": t, "exposure_s": m.exposure_s, "gain_db": m.gain_db}));
                topics.entry(topics::IMAGE).or_default().push(json!({"t": t, "stamp": t, "width": m.width, "height": m.height,
                    "encoding": "mono8", "step": m.width, "sum": m.data.iter().map(|&b| b as u64).sum::<u64>(), "first": m.data[0]}));
            }
            SensorMsg::Events(p) => {
                let ev = |e: &ftq_core::msg::Event| json!([e.t_ns, e.x, e.y, e.polarity as u8]);
                let seq = topics.get(topics::EVENTS).map_or(0, |v| v.len());
                topics.entry(topics::EVENTS).or_default().push(json!({"t": t, "stamp": t, "encoding": "mono",
                    "width": p.width, "height": p.height, "seq": seq,
                    "n": p.events.len(), "first": p.events.first().map(ev), "last": p.events.last().map(ev)}));
            }
            SensorMsg::GroundTruth(g) => {
                topics.entry(topics::GROUND_TRUTH_THRUST).or_default().push(json!({"t": t, "stamp": t, "thrust": g.thrust}));
                let o = Odom::from_truth(g);
                topics.entry(topics::GROUND_TRUTH).or_default().push(json!({"t": t, "stamp": t, "frame_id": "world", "child_frame_id": "body",
                    "p": [o.p_BinW.x, o.p_BinW.y, o.p_BinW.z], "q_xyzw": [o.q_WB.i, o.q_WB.j, o.q_WB.k, o.q_WB.w],
                    "v_body": [o.v_B.x, o.v_B.y, o.v_B.z], "omega": [o.omega_B.x, o.omega_B.y, o.omega_B.z]}));
            }
            SensorMsg::Estimate(e) => {
                let o = Odom::from_estimate(e);
                topics.entry(topics::ESTIMATE).or_default().push(json!({"t": t, "stamp": t, "frame_id": "world", "child_frame_id": "body",
                    "p": [o.p_BinW.x, o.p_BinW.y, o.p_BinW.z], "q_xyzw": [o.q_WB.i, o.q_WB.j, o.q_WB.k, o.q_WB.w],
                    "v_body": [o.v_B.x, o.v_B.y, o.v_B.z], "omega": [o.omega_B.x, o.omega_B.y, o.omega_B.z]}));
            }
            SensorMsg::Command(c) => topics.entry(topics::COMMANDS).or_default().push(json!({"t": t, "stamp": t, "thrust": c.thrust})),
            SensorMsg::Failure(f) => topics.entry(topics::FAILURES).or_default().push(json!({"t": t, "stamp": t, "rotor": f.rotor})),
        }
    }
    json!({ "topics": topics })
}

#[test]
fn python_mcap_readers_read_ftq_logs_message_by_message() {
    if !python_ready() {
        println!(
            "NOTICE: skipping the Python read-back check: python3 with modules `mcap` and `mcap_ros2` not found (pip install mcap mcap-ros2-support)"
        );
        return;
    }
    let dir = std::env::temp_dir().join(format!("ftq_data_py_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (log, expected) = (dir.join("log.mcap"), dir.join("expected.json"));
    let s = synth::streams(&SynthSpec {
        duration_s: 0.6,
        ..Default::default()
    });
    std::fs::write(&expected, serde_json::to_string(&dump(&s)).unwrap()).unwrap();
    for compression in [LogCompression::Lz4, LogCompression::Zstd] {
        // Message by message, as the simulator streams into the writer.
        let mut w = LogWriter::create(
            &log,
            LogOptions {
                compression,
                chunk_size: 64 << 10,
                ..Default::default()
            },
        )
        .unwrap();
        write_streams_to(&mut w, &s).unwrap();
        w.finish().unwrap();
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/check_mcap.py");
        let out = Command::new("python3")
            .arg(script)
            .arg(&log)
            .arg(&expected)
            .output()
            .unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            out.status.success(),
            "check_mcap.py failed on the {compression:?} log:\n{text}"
        );
        assert!(text.contains("ok:"), "{text}");
        println!("{compression:?}: {text}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
