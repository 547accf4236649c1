//! Time conventions: logs carry nanoseconds as `i64`, math uses seconds as `f64`.

/// Timestamp in nanoseconds (signed, as in ROS 2 and MCAP log times once offset).
pub type Nanos = i64;

/// Nanoseconds per second.
pub const NS_PER_S: i64 = 1_000_000_000;

/// Convert nanoseconds to seconds.
#[inline]
pub fn ns_to_s(t: Nanos) -> f64 {
    t as f64 * 1e-9
}

/// Convert seconds to nanoseconds, rounded to the nearest nanosecond.
#[inline]
pub fn s_to_ns(t: f64) -> Nanos {
    (t * 1e9).round() as Nanos
}

/// User + system CPU time of this process so far (s), from `/proc/self/stat` (Linux; 0 where
/// that is unavailable). For speed reports on a shared machine, where wall time follows the load.
pub fn process_cpu_s() -> f64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            // Fields after the parenthesized command name; utime and stime are the 14th and
            // 15th fields of the line, in clock ticks (100 per second on Linux).
            let rest = &s[s.rfind(')')? + 2..];
            let f: Vec<&str> = rest.split_whitespace().collect();
            let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
            Some(ticks / 100.0)
        })
        .unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        for t in [0i64, 1, 999_999_999, 5_000_000_001, -3] {
            assert_eq!(s_to_ns(ns_to_s(t)), t);
        }
        assert_eq!(s_to_ns(0.005), 5_000_000);
    }

    #[test]
    fn process_cpu_time_grows_with_work() {
        let a = process_cpu_s();
        let mut x = 0u64;
        let t = std::time::Instant::now();
        // Spin until the CPU clock ticks (10 ms) or 5 s of wall time pass.
        let mut b = a;
        while b <= a && t.elapsed().as_secs() < 5 {
            for _ in 0..100_000 {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
            }
            b = process_cpu_s();
        }
        std::hint::black_box(x);
        assert!(b >= a, "{a} -> {b}");
        if cfg!(target_os = "linux") {
            assert!(b > a, "no CPU time counted: {a} -> {b}");
        }
    }
}
