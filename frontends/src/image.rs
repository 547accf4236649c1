//! Owned 8-bit grayscale images and PNG loading.
//!
//! All front-end image processing works on [`GrayImage`]: row-major `u8`, stride = width.
//! PNG files are decoded with the `image` crate. Only 8-bit single-channel (L8) images are
//! accepted: OpenCV's FAST and `calcOpticalFlowPyrLK`, which these algorithms reproduce, take
//! 8-bit grayscale, and a silent RGB -> gray conversion would make results depend on the
//! conversion weights. RGB, 16-bit, alpha and palette images are rejected with
//! [`FrontendError::NotGray8`], whose message says to convert to 8-bit gray first.

use crate::error::FrontendError;
use ftq_core::msg::Image;
use std::path::Path;

/// An 8-bit grayscale image, row-major, `data.len() == width * height`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GrayImage {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl GrayImage {
    /// Wrap a buffer; errors when its length is not `width * height` or a side is zero.
    pub fn new(width: usize, height: usize, data: Vec<u8>) -> Result<Self, FrontendError> {
        if width == 0 || height == 0 || data.len() != width * height {
            return Err(FrontendError::BadBuffer {
                width,
                height,
                len: data.len(),
            });
        }
        Ok(GrayImage {
            width,
            height,
            data,
        })
    }

    /// An image filled with `value`.
    pub fn filled(width: usize, height: usize, value: u8) -> Self {
        GrayImage {
            width: width.max(1),
            height: height.max(1),
            data: vec![value; width.max(1) * height.max(1)],
        }
    }

    /// Build from a function of the pixel coordinates `(x, y)`.
    pub fn from_fn(width: usize, height: usize, f: impl Fn(usize, usize) -> u8) -> Self {
        let (width, height) = (width.max(1), height.max(1));
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                data.push(f(x, y));
            }
        }
        GrayImage {
            width,
            height,
            data,
        }
    }
    /// This image with its content rotated by `angle` (rad) about the pixel `(cx, cy)`:
    /// output pixel `p` samples the input bilinearly at `c + R(-angle) (p - c)`, clamped to the
    /// image, and rounds to 8 bits. Synthetic in-plane rotations for benches and digests.
    pub fn rotated_about(&self, angle: f64, cx: f64, cy: f64) -> GrayImage {
        let (w, h) = (self.width(), self.height());
        let (c, s) = (angle.cos(), angle.sin());
        GrayImage::from_fn(w, h, |x, y| {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            let sx = (cx + c * dx + s * dy).clamp(0.0, w as f64 - 1.001);
            let sy = (cy - s * dx + c * dy).clamp(0.0, h as f64 - 1.001);
            let (x0, y0) = (sx.floor() as usize, sy.floor() as usize);
            let (a, b) = (sx - x0 as f64, sy - y0 as f64);
            let v = (1.0 - a) * (1.0 - b) * self.get(x0, y0) as f64
                + a * (1.0 - b) * self.get(x0 + 1, y0) as f64
                + (1.0 - a) * b * self.get(x0, y0 + 1) as f64
                + a * b * self.get(x0 + 1, y0 + 1) as f64;
            v.round() as u8
        })
    }

    /// Copy the pixels of a sensor message (checks the buffer size).
    pub fn from_msg(img: &Image) -> Result<Self, FrontendError> {
        Self::new(img.width as usize, img.height as usize, img.data.clone())
    }

    /// Width in pixels.
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in pixels.
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }
    /// The pixels, row-major.
    #[inline]
    pub fn data(&self) -> &[u8] {
        &self.data
    }
    /// Mutable pixels, row-major.
    #[inline]
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }
    /// Pixel at `(x, y)` (panics out of bounds, like slice indexing).
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.width + x]
    }
    /// Row `y`.
    #[inline]
    pub fn row(&self, y: usize) -> &[u8] {
        &self.data[y * self.width..(y + 1) * self.width]
    }
    /// Consume into the buffer.
    pub fn into_data(self) -> Vec<u8> {
        self.data
    }

    /// Sample variance of the pixel values (a sharpness measure for event frames).
    pub fn variance(&self) -> f64 {
        let n = self.data.len() as f64;
        let mean = self.data.iter().map(|&v| v as f64).sum::<f64>() / n;
        self.data
            .iter()
            .map(|&v| (v as f64 - mean).powi(2))
            .sum::<f64>()
            / n
    }

    /// Load a PNG (or any format the `image` crate was built with) that must be 8-bit gray.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, FrontendError> {
        let path = path.as_ref();
        let img = image::ImageReader::open(path)
            .map_err(|e| FrontendError::ImageRead {
                path: path.to_path_buf(),
                source: image::ImageError::IoError(e),
            })?
            .with_guessed_format()
            .map_err(|e| FrontendError::ImageRead {
                path: path.to_path_buf(),
                source: image::ImageError::IoError(e),
            })?
            .decode()
            .map_err(|e| FrontendError::ImageRead {
                path: path.to_path_buf(),
                source: e,
            })?;
        match img {
            image::DynamicImage::ImageLuma8(g) => {
                let (w, h) = g.dimensions();
                Self::new(w as usize, h as usize, g.into_raw())
            }
            other => Err(FrontendError::NotGray8 {
                path: path.to_path_buf(),
                found: format!("{:?}", other.color()),
            }),
        }
    }

    /// Save as an 8-bit gray PNG.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<(), FrontendError> {
        let path = path.as_ref();
        image::save_buffer(
            path,
            &self.data,
            self.width as u32,
            self.height as u32,
            image::ExtendedColorType::L8,
        )
        .map_err(|e| FrontendError::ImageRead {
            path: path.to_path_buf(),
            source: e,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotated_about_the_centre() {
        let img = GrayImage::from_fn(7, 5, |x, y| (10 * x + 3 * y) as u8);
        assert_eq!(img.rotated_about(0.0, 3.0, 2.0).data(), img.data());
        // Half a turn about the centre maps (x, y) to (6 - x, 4 - y) (up to the border clamp).
        let r = img.rotated_about(std::f64::consts::PI, 3.0, 2.0);
        for (x, y) in [(1, 1), (3, 2), (5, 3), (2, 3)] {
            assert_eq!(r.get(x, y), img.get(6 - x, 4 - y), "({x}, {y})");
        }
    }

    #[test]
    fn rejects_bad_buffers() {
        assert!(GrayImage::new(3, 2, vec![0; 5]).is_err());
        assert!(GrayImage::new(0, 2, vec![]).is_err());
        let g = GrayImage::new(3, 2, vec![1, 2, 3, 4, 5, 6]).unwrap();
        assert_eq!(g.get(2, 1), 6);
        assert_eq!(g.row(1), &[4, 5, 6]);
    }

    #[test]
    fn png_round_trip_and_rgb_rejected() {
        let dir = std::env::temp_dir().join(format!("ftq_frontends_img_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let g = GrayImage::from_fn(7, 5, |x, y| (x * 30 + y) as u8);
        let p = dir.join("g.png");
        g.save_png(&p).unwrap();
        assert_eq!(GrayImage::load(&p).unwrap(), g);
        let rgb = dir.join("rgb.png");
        image::save_buffer(
            &rgb,
            &[0u8; 4 * 3 * 3],
            4,
            3,
            image::ExtendedColorType::Rgb8,
        )
        .unwrap();
        let e = GrayImage::load(&rgb).unwrap_err();
        assert!(e.to_string().contains("8-bit single-channel"), "{e}");
        let missing = GrayImage::load(dir.join("missing.png")).unwrap_err();
        assert!(missing.to_string().contains("missing.png"), "{missing}");
        let junk = dir.join("junk.png");
        std::fs::write(&junk, b"not a png at all").unwrap();
        assert!(GrayImage::load(&junk).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
