//! Image pyramids, border handling and Scharr derivatives, bit-exact with OpenCV.
//!
//! - [`pyr_down`] is OpenCV's `pyrDown` for 8-bit images: the separable 5x5 Gaussian
//!   `[1 4 6 4 1] (x) [1 4 6 4 1] / 256` evaluated at even source pixels, with
//!   `BORDER_REFLECT_101` (`-1 -> 1`, `n -> n-2`), an exact integer sum and rounding
//!   `(sum + 128) >> 8`. The output is `((w + 1) / 2) x ((h + 1) / 2)`.
//! - [`Padded`] stores an image inside a border of `pad` pixels on every side, in one contiguous
//!   buffer with stride `width + 2 pad`: the memory layout OpenCV's `buildOpticalFlowPyramid`
//!   gives each level, so that the Lucas-Kanade tracker may read windows that stick out of the
//!   image exactly like OpenCV does. Images are padded with `BORDER_REFLECT_101`, derivatives
//!   with zeros (`BORDER_CONSTANT`).
//! - [`scharr`] is OpenCV's `calcScharrDeriv`: unnormalised Scharr derivatives
//!   `Ix = [-3 0 3; -10 0 10; -3 0 3] * I`, `Iy = Ix^T`-kernel, as `i16`, with
//!   `BORDER_REFLECT_101` at the image edge. They are 32 times the intensity gradient.
//! - [`Pyramid`] is a plain Gaussian pyramid of [`GrayImage`]s; [`KltPyramid`] the padded form
//!   with optional derivatives used by [`crate::klt`], or (built by [`KltPyramid::new_warped`],
//!   as the tracker does) with row pairs instead: each byte of the padded level followed by the
//!   one a row below ([`KltLevel::pairs`]), so that one 4-byte read holds a 2 x 2
//!   neighbourhood for the gyro-aided tracker's bilinear template.

use crate::image::GrayImage;

/// `BORDER_REFLECT_101` index: reflect about the edge pixel without repeating it
/// (`-1 -> 1`, `len -> len - 2`), repeatedly for far indices; `len == 1` maps everything to 0.
#[inline]
pub fn reflect101(mut p: isize, len: usize) -> usize {
    let n = len as isize;
    if n == 1 {
        return 0;
    }
    while p < 0 || p >= n {
        if p < 0 {
            p = -p;
        } else {
            p = 2 * n - 2 - p;
        }
    }
    p as usize
}

/// OpenCV `pyrDown` (8-bit, `BORDER_DEFAULT` = reflect 101), output `((w+1)/2) x ((h+1)/2)`.
/// Integer arithmetic; an AVX2 build runs when the CPU has it (identical output).
pub fn pyr_down(src: &GrayImage) -> GrayImage {
    let mut dst = GrayImage::filled(1, 1, 0);
    pyr_down_into(src, &mut dst);
    dst
}

/// [`pyr_down`] into `dst` (its buffer is reused when it has the output size).
pub fn pyr_down_into(src: &GrayImage, dst: &mut GrayImage) {
    let (dw, dh) = (src.width().div_ceil(2), src.height().div_ceil(2));
    if (dst.width(), dst.height()) != (dw, dh) {
        *dst = GrayImage::filled(dw, dh, 0);
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked above); the function is plain safe Rust.
            return unsafe { pyr_down_avx2(src, dst) };
        }
    }
    pyr_down_impl(src, dst)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn pyr_down_avx2(src: &GrayImage, dst: &mut GrayImage) {
    pyr_down_impl(src, dst)
}

#[inline(always)]
#[allow(clippy::needless_range_loop)] // index loops over the lanes vectorise
fn pyr_down_impl(src: &GrayImage, dst: &mut GrayImage) {
    let (w, h) = (src.width(), src.height());
    let (dw, dh) = (w.div_ceil(2), h.div_ceil(2));
    let dst = dst.data_mut();
    // Per output row: the vertical pass over the whole source row (contiguous, `u16`: at most
    // 16 * 255), padded by 2 reflected columns, then the horizontal pass at even columns. The
    // sum is exact, so the order of the two passes does not change the result.
    // Two more than `w + 4` so that the even / odd split may read `v[2 (dw + 1) + 1]`.
    let mut v = vec![0u16; w + 6];
    let mut even = vec![0u16; dw + 2];
    let mut odd = vec![0u16; dw + 2];
    for y in 0..dh {
        let r = |k: isize| src.row(reflect101(2 * y as isize + k, h));
        let (r0, r1, r2, r3, r4) = (r(-2), r(-1), r(0), r(1), r(2));
        {
            let vi = &mut v[2..2 + w];
            for x in 0..w {
                vi[x] = r0[x] as u16
                    + 4 * (r1[x] as u16 + r3[x] as u16)
                    + 6 * r2[x] as u16
                    + r4[x] as u16;
            }
        }
        for i in (0..2).chain(w + 2..w + 4) {
            v[i] = v[2 + reflect101(i as isize - 2, w)];
        }
        // The horizontal pass in `u16`: the sum is at most 256 * 255 = 65280, and + 128 fits.
        // Even and odd columns apart (`e[x] = v[2x]`, `o[x] = v[2x + 1]`), so that the sum
        // `e[x] + 4 (o[x] + o[x + 1]) + 6 e[x + 1] + e[x + 2]` reads contiguous lanes.
        let (ev, od) = (&mut even[..dw + 2], &mut odd[..dw + 2]);
        for ((e, o), p) in ev.iter_mut().zip(od.iter_mut()).zip(v.chunks_exact(2)) {
            *e = p[0];
            *o = p[1];
        }
        let out = &mut dst[y * dw..(y + 1) * dw];
        for x in 0..dw {
            let sum = ev[x] + 4 * (od[x] + od[x + 1]) + 6 * ev[x + 1] + ev[x + 2];
            out[x] = ((sum + 128) >> 8) as u8;
        }
    }
}

/// A Gaussian pyramid: `levels[0]` is the input, each next level is [`pyr_down`] of the previous.
#[derive(Debug, Clone)]
pub struct Pyramid {
    pub levels: Vec<GrayImage>,
}

impl Pyramid {
    /// Levels `0..=max_level` (fewer if the image becomes smaller than 1 px wide/high).
    pub fn new(img: &GrayImage, max_level: usize) -> Self {
        let mut levels = vec![img.clone()];
        for _ in 0..max_level {
            let last = levels.last().expect("non-empty");
            if last.width() < 2 && last.height() < 2 {
                break;
            }
            levels.push(pyr_down(last));
        }
        Pyramid { levels }
    }
}

/// An image of `width x height` values inside a border of `pad` on every side, contiguous with
/// stride `width + 2 pad` (see the module docs).
#[derive(Debug, Clone)]
pub struct Padded<T> {
    pub width: usize,
    pub height: usize,
    pub pad: usize,
    pub stride: usize,
    pub data: Vec<T>,
}

impl<T: Copy> Padded<T> {
    /// Buffer index of image pixel `(x, y)`; valid for `-pad <= x < width + pad` (same for y).
    #[inline]
    pub fn index(&self, x: isize, y: isize) -> usize {
        ((y + self.pad as isize) as usize) * self.stride + (x + self.pad as isize) as usize
    }
    /// Value at image coordinates `(x, y)` (the border included).
    #[inline]
    pub fn at(&self, x: isize, y: isize) -> T {
        self.data[self.index(x, y)]
    }
}

impl Padded<u8> {
    /// Pad an image with `BORDER_REFLECT_101`.
    pub fn reflect(img: &GrayImage, pad: usize) -> Self {
        let mut out = Padded {
            width: 0,
            height: 0,
            pad,
            stride: 0,
            data: Vec::new(),
        };
        out.reflect_from(img, pad);
        out
    }

    /// [`Padded::reflect`] into this buffer (reused when large enough: no allocation).
    pub fn reflect_from(&mut self, img: &GrayImage, pad: usize) {
        let (w, h) = (img.width(), img.height());
        let stride = w + 2 * pad;
        let rows = h + 2 * pad;
        self.data.resize(stride * rows, 0);
        (self.width, self.height, self.pad, self.stride) = (w, h, pad, stride);
        let data = &mut self.data;
        if pad + 1 < w && pad + 1 < h {
            // The usual case, the border narrower than the image: every reflected index is
            // one reflection away, so the borders are reversed runs of the row (columns) and
            // copies of padded rows (rows), both of which vectorise.
            for y in 0..h {
                let src = img.row(y);
                let dst = &mut data[(y + pad) * stride..(y + pad + 1) * stride];
                dst[pad..pad + w].copy_from_slice(src);
                // Column -1 - k reads column 1 + k; column w + k reads column w - 2 - k.
                for (d, &v) in dst[..pad].iter_mut().rev().zip(&src[1..=pad]) {
                    *d = v;
                }
                for (d, &v) in dst[pad + w..]
                    .iter_mut()
                    .zip(src[w - 1 - pad..w - 1].iter().rev())
                {
                    *d = v;
                }
            }
            // Row -1 - k is row 1 + k; row h + k is row h - 2 - k (padded rows, borders
            // included: the reflection of the columns does not depend on the row).
            for k in 0..pad {
                let from = (pad + 1 + k) * stride;
                data.copy_within(from..from + stride, (pad - 1 - k) * stride);
                let from = (pad + h - 2 - k) * stride;
                data.copy_within(from..from + stride, (pad + h + k) * stride);
            }
            return;
        }
        let xmap: Vec<usize> = (0..stride)
            .map(|i| reflect101(i as isize - pad as isize, w))
            .collect();
        for r in 0..rows {
            let src = img.row(reflect101(r as isize - pad as isize, h));
            let dst = &mut data[r * stride..(r + 1) * stride];
            dst[pad..pad + w].copy_from_slice(src);
            for i in (0..pad).chain(pad + w..stride) {
                dst[i] = src[xmap[i]];
            }
        }
    }
}

/// OpenCV `calcScharrDeriv` of an image, zero-padded by `pad`: `[Ix, Iy]` per pixel (`i16`).
/// Integer arithmetic; an AVX2 build runs when the CPU has it (identical output).
pub fn scharr(img: &GrayImage, pad: usize) -> Padded<[i16; 2]> {
    let mut out = Padded {
        width: 0,
        height: 0,
        pad,
        stride: 0,
        data: Vec::new(),
    };
    scharr_into(img, pad, &mut out);
    out
}

/// [`scharr`] into `out`, reusing its buffer when it already has this geometry (the zero
/// border is then kept and only the interior is written).
pub fn scharr_into(img: &GrayImage, pad: usize, out: &mut Padded<[i16; 2]>) {
    let (w, h) = (img.width(), img.height());
    if (out.width, out.height, out.pad) != (w, h, pad)
        || out.data.len() != (w + 2 * pad) * (h + 2 * pad)
    {
        *out = Padded {
            width: w,
            height: h,
            pad,
            stride: w + 2 * pad,
            data: vec![[0i16; 2]; (w + 2 * pad) * (h + 2 * pad)],
        };
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked above); the function is plain safe Rust.
            return unsafe { scharr_avx2(img, out) };
        }
    }
    scharr_impl(img, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn scharr_avx2(img: &GrayImage, out: &mut Padded<[i16; 2]>) {
    scharr_impl(img, out)
}

#[inline(always)]
fn scharr_impl(img: &GrayImage, out: &mut Padded<[i16; 2]>) {
    let (w, h, pad) = (out.width, out.height, out.pad);
    let stride = out.stride;
    let data = &mut out.data;
    // Vertical pass into rows padded by one reflected value on each side.
    let mut t0 = vec![0i16; w + 2];
    let mut t1 = vec![0i16; w + 2];
    for y in 0..h {
        let r0 = img.row(if y > 0 {
            y - 1
        } else if h > 1 {
            1
        } else {
            0
        });
        let r1 = img.row(y);
        let r2 = img.row(if y + 1 < h {
            y + 1
        } else if h > 1 {
            h - 2
        } else {
            0
        });
        for x in 0..w {
            t0[x + 1] = (r0[x] as i16 + r2[x] as i16) * 3 + r1[x] as i16 * 10;
            t1[x + 1] = r2[x] as i16 - r0[x] as i16;
        }
        let (x0, x1) = if w > 1 { (1, w - 2) } else { (0, 0) };
        t0[0] = t0[x0 + 1];
        t1[0] = t1[x0 + 1];
        t0[w + 1] = t0[x1 + 1];
        t1[w + 1] = t1[x1 + 1];
        let row = &mut data[(y + pad) * stride + pad..(y + pad) * stride + pad + w];
        for (x, o) in row.iter_mut().enumerate() {
            let ix = t0[x + 2].wrapping_sub(t0[x]);
            let iy = (t1[x + 2] + t1[x]) * 3 + t1[x + 1] * 10;
            *o = [ix, iy];
        }
    }
}

/// One level of a [`KltPyramid`]: the padded image and (optionally) its padded derivatives.
#[derive(Debug, Clone)]
pub struct KltLevel {
    pub img: Padded<u8>,
    pub deriv: Option<Padded<[i16; 2]>>,
    /// The padded image with each byte followed by the one a row below:
    /// `pairs[2 i] = img.data[i]`, `pairs[2 i + 1] = img.data[i + stride]` (0 past the last
    /// row), so that one 4-byte read at `2 i` holds the 2 x 2 neighbourhood
    /// `(I00, I10, I01, I11)` of index `i`. Built by [`KltPyramid::new_warped`] for the
    /// gyro-aided tracker's template (one gather per 8 samples instead of two).
    pub pairs: Option<Vec<u8>>,
}

/// [`KltLevel::pairs`] of a padded image into `out` (its buffer reused).
pub fn row_pairs_into(img: &Padded<u8>, out: &mut Vec<u8>) {
    out.resize(2 * img.data.len(), 0);
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked above); the function is plain safe Rust.
            return unsafe { row_pairs_avx2(&img.data, img.stride, out) };
        }
    }
    row_pairs_impl(&img.data, img.stride, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn row_pairs_avx2(d: &[u8], s: usize, out: &mut [u8]) {
    row_pairs_impl(d, s, out)
}

/// The interleave of [`row_pairs_into`] as index loops over bounded slices (the compiler turns
/// them into vector unpacks).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // index loops over the lanes vectorise
fn row_pairs_impl(d: &[u8], s: usize, out: &mut [u8]) {
    let n = d.len();
    let split = n.saturating_sub(s);
    let (a, b) = (&d[..split], &d[n - split..]);
    let o = &mut out[..2 * split];
    for i in 0..split {
        o[2 * i] = a[i];
        o[2 * i + 1] = b[i];
    }
    for (o, &a) in out[2 * split..2 * n].chunks_exact_mut(2).zip(&d[split..]) {
        o[0] = a;
        o[1] = 0;
    }
}

/// The pyramid the Lucas-Kanade tracker works on, built like OpenCV's `calcOpticalFlowPyrLK`
/// does from a plain image: `buildOpticalFlowPyramid(img, win, maxLevel)` (levels padded by the
/// window size with reflect 101, construction stops early once a level would be no larger than
/// the window), plus the Scharr derivatives of each level zero-padded by the window size.
#[derive(Debug, Clone)]
pub struct KltPyramid {
    pub levels: Vec<KltLevel>,
    /// Border of every level (the largest window the tracker may use).
    pub pad: usize,
    /// Unpadded levels `1..` (reused by [`KltPyramid::rebuild`]).
    scratch: Vec<GrayImage>,
}

impl KltPyramid {
    /// Build levels `0..=max_level` for windows up to `win` pixels; `with_deriv` also computes
    /// derivatives (needed when this image is the *previous* one of a tracking step).
    pub fn new(img: &GrayImage, max_level: usize, win: usize, with_deriv: bool) -> Self {
        let mut p = KltPyramid {
            levels: Vec::new(),
            pad: win,
            scratch: Vec::new(),
        };
        p.rebuild(img, max_level, win, with_deriv);
        p
    }

    /// The pyramid of an image that will be the template source of the gyro-aided tracker
    /// ([`crate::klt::track_warped`]): no derivatives, with [`KltLevel::pairs`].
    pub fn new_warped(img: &GrayImage, max_level: usize, win: usize) -> Self {
        let mut p = KltPyramid {
            levels: Vec::new(),
            pad: win,
            scratch: Vec::new(),
        };
        p.build(img, max_level, win, false, true);
        p
    }

    /// [`KltPyramid::new_warped`] into the buffers of this pyramid (see
    /// [`KltPyramid::rebuild`]).
    pub fn rebuild_warped(&mut self, img: &GrayImage, max_level: usize, win: usize) {
        self.build(img, max_level, win, false, true);
    }

    /// Rebuild this pyramid for a new image (same result as [`KltPyramid::new`]), reusing the
    /// buffers of the previous build: no allocation when the image size is unchanged.
    pub fn rebuild(&mut self, img: &GrayImage, max_level: usize, win: usize, with_deriv: bool) {
        self.build(img, max_level, win, with_deriv, false);
    }

    fn build(
        &mut self,
        img: &GrayImage,
        max_level: usize,
        win: usize,
        with_deriv: bool,
        with_pairs: bool,
    ) {
        let pad = win;
        self.pad = pad;
        let mut n = 0;
        for level in 0..=max_level {
            if level > 0 {
                if self.scratch.len() < level {
                    self.scratch.push(GrayImage::filled(1, 1, 0));
                }
                let (done, rest) = self.scratch.split_at_mut(level - 1);
                let src = if level == 1 { img } else { &done[level - 2] };
                pyr_down_into(src, &mut rest[0]);
            }
            let cur = if level == 0 {
                img
            } else {
                &self.scratch[level - 1]
            };
            if self.levels.len() <= level {
                self.levels.push(KltLevel {
                    img: Padded::reflect(cur, pad),
                    deriv: None,
                    pairs: None,
                });
            } else {
                self.levels[level].img.reflect_from(cur, pad);
            }
            let lv = &mut self.levels[level];
            if with_deriv {
                match lv.deriv.as_mut() {
                    Some(d) => scharr_into(cur, pad, d),
                    None => lv.deriv = Some(scharr(cur, pad)),
                }
            } else {
                lv.deriv = None;
            }
            if with_pairs {
                let mut buf = lv.pairs.take().unwrap_or_default();
                row_pairs_into(&lv.img, &mut buf);
                lv.pairs = Some(buf);
            } else {
                lv.pairs = None;
            }
            n = level + 1;
            let (nw, nh) = (cur.width().div_ceil(2), cur.height().div_ceil(2));
            if nw <= win || nh <= win {
                break;
            }
        }
        self.levels.truncate(n);
    }

    /// Index of the coarsest level.
    pub fn max_level(&self) -> usize {
        self.levels.len() - 1
    }

    /// Size of level 0.
    pub fn size(&self) -> (usize, usize) {
        (self.levels[0].img.width, self.levels[0].img.height)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflect101_rules() {
        assert_eq!(reflect101(-1, 5), 1);
        assert_eq!(reflect101(-2, 5), 2);
        assert_eq!(reflect101(5, 5), 3);
        assert_eq!(reflect101(6, 5), 2);
        assert_eq!(reflect101(-7, 3), 1); // -7 -> 7 -> -3 -> 3 -> 1
        assert_eq!(reflect101(4, 1), 0);
    }

    /// Direct 2-D definition of pyrDown, independent of the separable implementation.
    fn pyr_down_reference(src: &GrayImage) -> GrayImage {
        let k = [1u32, 4, 6, 4, 1];
        let (w, h) = (src.width(), src.height());
        GrayImage::from_fn(w.div_ceil(2), h.div_ceil(2), |x, y| {
            let mut s = 0;
            for (j, kj) in k.iter().enumerate() {
                for (i, ki) in k.iter().enumerate() {
                    let sx = reflect101(2 * x as isize + i as isize - 2, w);
                    let sy = reflect101(2 * y as isize + j as isize - 2, h);
                    s += ki * kj * src.get(sx, sy) as u32;
                }
            }
            ((s + 128) >> 8) as u8
        })
    }

    #[test]
    fn pyr_down_matches_definition_on_odd_sizes() {
        for (w, h) in [(13, 7), (8, 8), (1, 5), (2, 1), (37, 24)] {
            let img = GrayImage::from_fn(w, h, |x, y| ((x * 37 + y * 91 + x * y * 13) % 256) as u8);
            assert_eq!(pyr_down(&img), pyr_down_reference(&img), "{w}x{h}");
        }
    }

    #[test]
    fn scharr_of_a_ramp() {
        // I = 2x + 3y: Ix = 32 * 2 = 64, Iy = 32 * 3 = 96 inside the image.
        let img = GrayImage::from_fn(10, 8, |x, y| (2 * x + 3 * y) as u8);
        let d = scharr(&img, 4);
        assert_eq!(d.at(4, 4), [64, 96]);
        // Reflect-101 border: the derivative across the edge is zero.
        assert_eq!(d.at(0, 4)[0], 0);
        assert_eq!(d.at(4, 0)[1], 0);
        // Zero padding outside.
        assert_eq!(d.at(-1, 4), [0, 0]);
        let p = Padded::reflect(&img, 4);
        assert_eq!(p.at(-1, 0), img.get(1, 0));
        assert_eq!(p.at(10, 7), img.get(8, 7));
        assert_eq!(p.at(3, -2), img.get(3, 2));
    }

    #[test]
    fn rebuild_reuses_buffers_and_equals_new() {
        let img =
            |w, h, k| GrayImage::from_fn(w, h, |x, y| ((x * 31 + y * 17 + k * x * y) % 256) as u8);
        let mut p = KltPyramid::new(&img(100, 60, 1), 2, 12, true);
        for (w, h, k, d) in [
            (100, 60, 2, true),
            (81, 47, 3, true),
            (100, 60, 4, false),
            (100, 60, 5, true),
        ] {
            let i = img(w, h, k);
            p.rebuild(&i, 2, 12, d);
            let q = KltPyramid::new(&i, 2, 12, d);
            assert_eq!(p.levels.len(), q.levels.len());
            for (a, b) in p.levels.iter().zip(&q.levels) {
                assert_eq!(
                    (a.img.width, a.img.height, a.img.stride),
                    (b.img.width, b.img.height, b.img.stride)
                );
                assert_eq!(a.img.data, b.img.data);
                assert_eq!(
                    a.deriv.as_ref().map(|d| &d.data),
                    b.deriv.as_ref().map(|d| &d.data)
                );
            }
        }
    }

    #[test]
    fn reflect_borders_follow_reflect101() {
        // Borders narrower than the image (the fast path), as wide as it allows, and wider
        // (several reflections: the general path).
        for (w, h, pad) in [
            (40, 30, 12),
            (13, 9, 7),
            (14, 10, 8),
            (9, 5, 7),
            (3, 2, 4),
            (1, 1, 2),
        ] {
            let img = GrayImage::from_fn(w, h, |x, y| (x * 37 + y * 101 + 5) as u8);
            let mut p = Padded::reflect(&GrayImage::filled(2, 2, 9), 1);
            p.reflect_from(&img, pad);
            assert_eq!((p.width, p.height, p.stride), (w, h, w + 2 * pad));
            assert_eq!(p.data.len(), (w + 2 * pad) * (h + 2 * pad));
            let n = pad as isize;
            for y in -n..h as isize + n {
                for x in -n..w as isize + n {
                    let want = img.get(reflect101(x, w), reflect101(y, h));
                    assert_eq!(p.at(x, y), want, "{w}x{h} pad {pad} at ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn row_pairs_interleave_each_row_with_the_next() {
        let img = GrayImage::from_fn(9, 5, |x, y| (x * 13 + y * 41 + 7) as u8);
        let mut p = KltPyramid::new(&img, 1, 4, false);
        p.rebuild_warped(&img, 1, 4);
        let q = KltPyramid::new_warped(&img, 1, 4);
        for (a, b) in p.levels.iter().zip(&q.levels) {
            assert!(a.deriv.is_none());
            let (d, s) = (&a.img.data, a.img.stride);
            let pairs = a.pairs.as_ref().unwrap();
            assert_eq!(Some(pairs), b.pairs.as_ref());
            assert_eq!(pairs.len(), 2 * d.len());
            for i in 0..d.len() {
                let below = if i + s < d.len() { d[i + s] } else { 0 };
                assert_eq!((pairs[2 * i], pairs[2 * i + 1]), (d[i], below), "index {i}");
            }
        }
        p.rebuild(&img, 1, 4, true);
        assert!(
            p.levels
                .iter()
                .all(|l| l.pairs.is_none() && l.deriv.is_some())
        );
    }

    #[test]
    fn klt_pyramid_stops_like_opencv() {
        let img = GrayImage::filled(100, 60, 7);
        // 100x60 -> 50x30 -> 25x15: with win 21, 25x15 has 15 <= 21, so level 2 is never built.
        let p = KltPyramid::new(&img, 5, 21, true);
        assert_eq!(p.max_level(), 1);
        assert_eq!(p.levels[1].img.width, 50);
    }
}
