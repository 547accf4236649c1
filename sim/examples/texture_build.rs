//! Start-up cost and fingerprint of the procedural ground texture: builds a few procedural
//! textures (the default scenario's 2048^2 first), prints the wall and CPU time of each build
//! and an FNV-1a hash of every mip level's texels and of the mean, so that a change of the
//! builder can be checked bit-identical. A second build of the default spec shows the cost when
//! the texture comes from the process cache ([`TextureSpec::build`]).
//!
//! Run: `cargo run --release -p ftq-sim --example texture_build`.
use ftq_sim::world::{Texture, TextureSpec};

fn fnv(t: &Texture) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut put = |b: &[u8]| {
        for &x in b {
            h = (h ^ x as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    let (data, levels) = t.raw_levels();
    for &(w, hh, off) in levels {
        put(&(w as u64).to_le_bytes());
        put(&(hh as u64).to_le_bytes());
        put(&(off as u64).to_le_bytes());
    }
    for v in data {
        put(&v.to_bits().to_le_bytes());
    }
    put(&t.mean().to_bits().to_le_bytes());
    h
}

fn cpu_s() -> f64 {
    ftq_core::time::process_cpu_s()
}

fn timed(name: &str, f: impl FnOnce() -> Texture) {
    let wall = std::time::Instant::now();
    let cpu0 = cpu_s();
    let t = f();
    println!(
        "{name}: wall {:.3} s, CPU {:.2} s, hash {:016x}",
        wall.elapsed().as_secs_f64(),
        cpu_s() - cpu0,
        fnv(&t)
    );
}

fn main() {
    timed("default spec (2048, 5 mm)", || {
        TextureSpec::default().build().unwrap()
    });
    timed("procedural 2048, 10 mm, seed 7", || {
        Texture::procedural(7, 2048, 0.01, 0.16).unwrap()
    });
    timed("procedural 1024, 5 mm, seed 4", || {
        Texture::procedural(4, 1024, 0.005, 0.16).unwrap()
    });
    timed("procedural 256, 20 mm, seed 3, mean 0.3", || {
        Texture::procedural(3, 256, 0.02, 0.3).unwrap()
    });
    timed("default spec again", || {
        TextureSpec::default().build().unwrap()
    });
}
