//! `ftq track IMAGE0 IMAGE1 --points CSV [--window W] [--max-level L] [--csv]`: pyramidal
//! Lucas-Kanade tracking of points from IMAGE0 into IMAGE1 (OpenCV `calcOpticalFlowPyrLK`
//! semantics, no gyro seed).

use anyhow::{Context, Result, bail};
use clap::Args;
use ftq_frontends::GrayImage;
use ftq_frontends::klt::{LkParams, track};
use ftq_frontends::points::read_points_csv;
use ftq_frontends::pyramid::KltPyramid;
use std::path::PathBuf;

/// Track points between two 8-bit grayscale images with pyramidal Lucas-Kanade.
#[derive(Debug, Args)]
pub struct TrackArgs {
    /// First (previous) image, 8-bit grayscale PNG.
    pub image0: PathBuf,
    /// Second (next) image, same size.
    pub image1: PathBuf,
    /// CSV of points in IMAGE0: header `x,y`, one point per line.
    #[arg(long)]
    pub points: PathBuf,
    /// Window size W (W x W pixels).
    #[arg(long, default_value_t = 21)]
    pub window: usize,
    /// Coarsest pyramid level (OpenCV maxLevel; 0 = no pyramid).
    #[arg(long, default_value_t = 3)]
    pub max_level: usize,
    /// Print `x0,y0,x1,y1,status` CSV.
    #[arg(long)]
    pub csv: bool,
}

pub fn run(args: TrackArgs) -> Result<()> {
    if args.window < 3 {
        bail!(
            "ftq track: --window must be at least 3 (got {})",
            args.window
        );
    }
    let i0 = GrayImage::load(&args.image0)
        .with_context(|| format!("ftq track: loading {}", args.image0.display()))?;
    let i1 = GrayImage::load(&args.image1)
        .with_context(|| format!("ftq track: loading {}", args.image1.display()))?;
    if (i0.width(), i0.height()) != (i1.width(), i1.height()) {
        bail!(
            "ftq track: images differ in size: {} is {}x{}, {} is {}x{}",
            args.image0.display(),
            i0.width(),
            i0.height(),
            args.image1.display(),
            i1.width(),
            i1.height()
        );
    }
    let side = i0.width().min(i0.height());
    if args.window > side {
        bail!(
            "ftq track: --window {} is larger than the images' smaller side ({side} px)",
            args.window
        );
    }
    let pts = read_points_csv(&args.points)
        .with_context(|| format!("ftq track: reading points {}", args.points.display()))?;
    let p0 = KltPyramid::new(&i0, args.max_level, args.window, true);
    let p1 = KltPyramid::new(&i1, args.max_level, args.window, false);
    let params = LkParams {
        window: args.window,
        max_level: args.max_level,
        ..LkParams::default()
    };
    let res = track(&p0, &p1, &pts, None, &params);
    if args.csv {
        println!("x0,y0,x1,y1,status");
    } else {
        println!(
            "{} points, window {}, max level {} (used {}): {} tracked",
            pts.len(),
            args.window,
            args.max_level,
            p0.max_level().min(p1.max_level()).min(args.max_level),
            res.iter().filter(|r| r.ok).count()
        );
    }
    for (p, r) in pts.iter().zip(&res) {
        if args.csv {
            println!("{},{},{},{},{}", p[0], p[1], r.pos[0], r.pos[1], r.ok as u8);
        } else {
            println!(
                "  ({:8.3}, {:8.3}) -> ({:8.3}, {:8.3})  {}",
                p[0],
                p[1],
                r.pos[0],
                r.pos[1],
                if r.ok { "ok" } else { "lost" }
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(dir: &std::path::Path, window: usize) -> TrackArgs {
        let img = GrayImage::from_fn(40, 30, |x, y| ((x * 7 + y * 13) % 256) as u8);
        let (a, b) = (dir.join("a.png"), dir.join("b.png"));
        img.save_png(&a).unwrap();
        img.save_png(&b).unwrap();
        let pts = dir.join("pts.csv");
        std::fs::write(&pts, "x,y\n20,15\n").unwrap();
        TrackArgs {
            image0: a,
            image1: b,
            points: pts,
            window,
            max_level: 1,
            csv: true,
        }
    }

    #[test]
    fn a_window_larger_than_the_image_is_an_error_not_an_abort() {
        let dir = std::env::temp_dir().join(format!("ftq-track-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let err = run(args(&dir, 100_000)).unwrap_err().to_string();
        assert!(err.contains("--window 100000 is larger"), "{err}");
        assert!(run(args(&dir, 9)).is_ok());
        std::fs::remove_dir_all(&dir).ok();
    }
}
