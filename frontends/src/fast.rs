//! FAST-9 corner detection (Rosten & Drummond 2006) with OpenCV's exact rules, plus grid
//! bucketing and a per-frame cap.
//!
//! ## Segment test
//! The 16 pixels of a Bresenham circle of radius 3 around `p` are visited in order
//! `(0,3), (1,3), (2,2), (3,1), (3,0), (3,-1), (2,-2), (1,-3), (0,-3), (-1,-3), (-2,-2), (-3,-1),
//! (-3,0), (-3,1), (-2,2), (-1,3)` (`(dx, dy)`). `p` is a corner for threshold `t` when 9
//! contiguous circle pixels (cyclically) are all `> I(p) + t` or all `< I(p) - t` (strict).
//! Pixels closer than 3 px to the border are never tested (OpenCV: rows and columns
//! `3 ..= n - 4`).
//!
//! ## Score
//! OpenCV's `cornerScore<16>`: the largest threshold for which `p` is still a corner,
//! `score = max(t, max over the 16 arcs of 9 pixels of min_arc |I(p) - I(x)| with one sign) - 1`.
//! With `d_k = I(p) - I(x_k)` that is `max(t, max_arcs min_arc d, max_arcs min_arc (-d)) - 1`,
//! which is `>= t` for every corner.
//!
//! ## Non-maximum suppression
//! A corner is kept when its score is strictly greater than the scores of all 8 neighbours,
//! where non-corners have score 0 (OpenCV's 3x3 rule, ties suppress both).
//!
//! ## Selection
//! [`select_bucketed`] keeps at most `max_features` corners spread over a grid: the strongest
//! corner of each cell first (round robin over cells by descending score), never closer than
//! `min_distance` to an existing track or an already selected corner.
//!
//! ## Detection in some grid cells
//! [`detect_in_cells`] returns the corners of [`detect`] that lie in the allowed cells of a
//! `cols x rows` grid (the grid of [`select_bucketed`]), testing only what those need: with
//! AVX2, the 32-pixel chunks that meet the allowed cells grown by 1 px (the 3 x 3
//! suppression of a corner at a cell's edge reads the scores of its neighbours outside).
//! The tracker uses it to re-detect only where tracks are sparse.
//!
//! ## Speed
//! On x86_64 CPUs with AVX2 the segment test and the score run on 32 pixels per step in `u8`
//! lanes (module `avx2`); the scalar path is the reference, and tests require identical corner
//! sets and scores from both.

use crate::image::GrayImage;

#[cfg(target_arch = "x86_64")]
mod avx2;

/// Circle offsets `(dx, dy)` in OpenCV's order.
pub const CIRCLE: [(isize, isize); 16] = [
    (0, 3),
    (1, 3),
    (2, 2),
    (3, 1),
    (3, 0),
    (3, -1),
    (2, -2),
    (1, -3),
    (0, -3),
    (-1, -3),
    (-2, -2),
    (-3, -1),
    (-3, 0),
    (-3, 1),
    (-2, 2),
    (-1, 3),
];

/// A detected corner: integer pixel and OpenCV score.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Corner {
    pub x: u32,
    pub y: u32,
    pub score: u8,
}

/// `true` when the 16-bit cyclic mask has 9 consecutive set bits.
#[inline]
fn has_arc9(m: u32) -> bool {
    // Duplicate to make the circle linear, then AND shifted copies: 1+1 -> 2, 2+2 -> 4,
    // 4+4 -> 8, 8+1 -> 9 consecutive.
    let m = m | (m << 16);
    let a = m & (m >> 1);
    let b = a & (a >> 2);
    let c = b & (b >> 4);
    let d = c & (m >> 8);
    d & 0xFFFF != 0
}

/// OpenCV's `cornerScore<16>` for the circle differences `d[k] = I(p) - I(x_k)`: the minima
/// and maxima over all 16 cyclic arcs of 9 are computed by doubling (arcs of 2, 4, 8, then 9).
#[inline]
pub fn corner_score(d: &[i16; 16], threshold: u8) -> u8 {
    let mut e = [0i16; 32];
    e[..16].copy_from_slice(d);
    e[16..].copy_from_slice(d);
    let mut mn2 = [0i16; 24];
    let mut mx2 = [0i16; 24];
    for k in 0..24 {
        mn2[k] = e[k].min(e[k + 1]);
        mx2[k] = e[k].max(e[k + 1]);
    }
    let mut mn4 = [0i16; 20];
    let mut mx4 = [0i16; 20];
    for k in 0..20 {
        mn4[k] = mn2[k].min(mn2[k + 2]);
        mx4[k] = mx2[k].max(mx2[k + 2]);
    }
    let mut best = threshold as i16;
    for k in 0..16 {
        let lo = mn4[k].min(mn4[k + 4]).min(e[k + 8]);
        let hi = mx4[k].max(mx4[k + 4]).max(e[k + 8]);
        best = best.max(lo).max(-hi);
    }
    (best - 1).clamp(0, 255) as u8
}

/// Offsets of the circle in a buffer of the given row stride.
fn offsets(stride: usize) -> [isize; 16] {
    let mut o = [0isize; 16];
    for (k, &(dx, dy)) in CIRCLE.iter().enumerate() {
        o[k] = dx + dy * stride as isize;
    }
    o
}

/// Corners (before suppression) like [`corners_impl`], with the AVX2 segment test on chunks of
/// 32 pixels (the last chunk of a row overlaps the one before; its repeated lanes are
/// masked). Needs `w >= 38`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn corners_simd(
    img: &GrayImage,
    threshold: u8,
    cells: Option<&CellMask>,
) -> (Vec<(usize, usize, u8)>, Vec<u8>) {
    let (w, h) = (img.width(), img.height());
    assert!(w >= 38 && h >= 7);
    let data = img.data();
    let off = offsets(w);
    let mut scores = vec![0u8; w * h];
    let mut found: Vec<(usize, usize, u8)> = Vec::new();
    let mut need = vec![1u8; w];
    for y in 3..h - 3 {
        if let Some(c) = cells {
            c.needed_columns(y, &mut need);
        }
        let mut x0 = 3;
        while x0 < w - 3 {
            let xs = x0.min(w - 3 - 32);
            if need[x0..xs + 32].iter().all(|&n| n == 0) {
                x0 = xs + 32;
                continue;
            }
            // SAFETY: AVX2 is present (target feature); 3 <= y <= h - 4 and
            // 3 <= xs <= w - 35, so the circles of the 32 pixels are inside the image.
            // The overlapping lanes of a last chunk get the same scores again.
            let i0 = y * w + xs;
            let sc: &mut [u8; 32] = (&mut scores[i0..i0 + 32]).try_into().expect("32 bytes");
            let mut m = unsafe { avx2::segment_test32(data, i0, &off, threshold, sc) };
            m &= u32::MAX << (x0 - xs);
            while m != 0 {
                let x = xs + m.trailing_zeros() as usize;
                m &= m - 1;
                found.push((x, y, sc[x - xs]));
            }
            x0 = xs + 32;
        }
    }
    (found, scores)
}

/// Full segment test at buffer index `i` of a pixel that passed the quick test (>= 3 px from
/// every border). Returns the score when it is a corner.
#[inline(always)]
fn test_pixel(data: &[u8], i: usize, off: &[isize; 16], t: i32) -> Option<u8> {
    let v = data[i] as i16;
    let t = t as i16;
    let mut d = [0i16; 16];
    for (k, dk) in d.iter_mut().enumerate() {
        *dk = v - data[(i as isize + off[k]) as usize] as i16;
    }
    // Brighter neighbour: d < -t; darker: d > t.
    let mut mb = 0u32;
    let mut md = 0u32;
    for (k, &dk) in d.iter().enumerate() {
        mb |= ((dk < -t) as u32) << k;
        md |= ((dk > t) as u32) << k;
    }
    if has_arc9(mb) || has_arc9(md) {
        Some(corner_score(&d, t as u8))
    } else {
        None
    }
}

/// Strong quick rejection for a whole row (vectorisable, `u8` lanes): an arc of 9 contiguous
/// circle pixels contains two cyclically adjacent members of each of the four quadruples
/// `{j, j+4, j+8, j+12}` (`j = 0..4`), i.e. `(f_j | f_{j+8}) & (f_{j+4} | f_{j+12})` holds for
/// every `j`, for the brighter flags or for the darker ones. Writes 1 into `cand[x - 3]` for the
/// columns that pass; only those get the full test. Needs `w >= 7`.
#[allow(clippy::needless_range_loop)] // index loops over the lanes vectorise
#[inline(always)]
fn strong_quick_row(img: &GrayImage, y: usize, t: u8, cand: &mut [u8]) {
    let w = img.width();
    let n = w - 6;
    let rows: [&[u8]; 7] = std::array::from_fn(|r| img.row(y + r - 3));
    let circ = |k: usize| -> &[u8] {
        let (dx, dy) = CIRCLE[k];
        let o = (3 + dx) as usize;
        &rows[(dy + 3) as usize][o..o + n]
    };
    let c = &rows[3][3..3 + n];
    let mut mb = vec![1u8; n];
    let mut md = vec![1u8; n];
    for j in 0..4 {
        let (p0, p4, p8, p12) = (circ(j), circ(j + 4), circ(j + 8), circ(j + 12));
        for x in 0..n {
            let v = c[x];
            let hi = v.saturating_add(t);
            let lo = v.saturating_sub(t);
            let b = ((p0[x] > hi) | (p8[x] > hi)) & ((p4[x] > hi) | (p12[x] > hi));
            let d = ((p0[x] < lo) | (p8[x] < lo)) & ((p4[x] < lo) | (p12[x] < lo));
            mb[x] &= b as u8;
            md[x] &= d as u8;
        }
    }
    for x in 0..n {
        cand[x] = mb[x] | md[x];
    }
}

/// Corners (before suppression) of rows `3 .. h - 3`: `(x, y, score)` in row-major order, and
/// the score map (0 = not a corner).
#[inline(always)]
fn corners_impl(img: &GrayImage, threshold: u8) -> (Vec<(usize, usize, u8)>, Vec<u8>) {
    let (w, h) = (img.width(), img.height());
    let data = img.data();
    let off = offsets(w);
    let t = threshold as i32;
    let mut scores = vec![0u8; w * h];
    let mut found: Vec<(usize, usize, u8)> = Vec::new();
    let mut cand = vec![0u8; w - 6];
    for y in 3..h - 3 {
        strong_quick_row(img, y, threshold, &mut cand);
        // The full test and the score only where the row test passed (skipping 8 empty
        // columns at a time).
        let mut k0 = 0;
        while k0 < cand.len() {
            let e = (k0 + 8).min(cand.len());
            if cand[k0..e].iter().all(|&c| c == 0) {
                k0 = e;
                continue;
            }
            for (k, &c) in cand.iter().enumerate().take(e).skip(k0) {
                if c == 0 {
                    continue;
                }
                let x = k + 3;
                let i = y * w + x;
                if let Some(s) = test_pixel(data, i, &off, t) {
                    scores[i] = s;
                    found.push((x, y, s));
                }
            }
            k0 = e;
        }
    }
    (found, scores)
}

/// FAST-9 corners of `img` for `threshold` (clamped to 0..=255), with or without 3x3
/// non-maximum suppression; the same set as OpenCV's `FAST(img, kp, threshold, nms)` with
/// `TYPE_9_16`, in row-major order. Without suppression the score is still reported.
///
/// Speed: with AVX2 (images at least 38 px wide) the segment test and the score run on 32
/// pixels at a time (module `avx2`); otherwise a strong necessary condition is tested on whole rows
/// and the scalar full test and score run only on the pixels that pass.
pub fn detect(img: &GrayImage, threshold: u8, nonmax_suppression: bool) -> Vec<Corner> {
    detect_with(img, threshold, nonmax_suppression, true)
}

/// [`detect`] with the AVX2 segment test allowed (`simd`, when the CPU has it and the image is
/// at least 38 px wide) or not; the corner sets are identical.
pub(crate) fn detect_with(
    img: &GrayImage,
    threshold: u8,
    nonmax_suppression: bool,
    simd: bool,
) -> Vec<Corner> {
    detect_masked(img, threshold, nonmax_suppression, simd, None)
}

/// The grid cell `(col, row)` of pixel `(x, y)` in a `cols x rows` grid over a `width x height`
/// image: `(x cols / width, y rows / height)`, clamped to the last cell (the cells of
/// [`select_bucketed`] and [`detect_in_cells`]). `cols` and `rows` must be at least 1.
#[inline]
pub fn cell_of(
    x: usize,
    y: usize,
    cols: usize,
    rows: usize,
    width: usize,
    height: usize,
) -> (usize, usize) {
    (
        (x * cols / width.max(1)).min(cols - 1),
        (y * rows / height.max(1)).min(rows - 1),
    )
}

/// Which cells of a `cols x rows` grid over a `width x height` image are allowed; pixel
/// `(x, y)` lies in cell `(x cols / width, y rows / height)` as in [`select_bucketed`].
#[derive(Debug, Clone)]
struct CellMask {
    cols: usize,
    rows: usize,
    width: usize,
    height: usize,
    allowed: Vec<bool>,
    /// Per cell row: 1 for the columns within 1 px of an allowed cell of that row.
    near: Vec<Vec<u8>>,
}

impl CellMask {
    fn new(width: usize, height: usize, cols: usize, rows: usize, allowed: &[bool]) -> Self {
        let col_of = |x: usize| cell_of(x, 0, cols, 1, width, 1).0;
        let near = (0..rows)
            .map(|r| {
                (0..width)
                    .map(|x| {
                        let (a, b) = (x.saturating_sub(1), (x + 1).min(width - 1));
                        (a..=b).any(|xx| allowed[r * cols + col_of(xx)]) as u8
                    })
                    .collect()
            })
            .collect();
        CellMask {
            cols,
            rows,
            width,
            height,
            allowed: allowed.to_vec(),
            near,
        }
    }
    fn row_of(&self, y: usize) -> usize {
        cell_of(0, y, 1, self.rows, 1, self.height).1
    }
    fn contains(&self, x: usize, y: usize) -> bool {
        let (c, r) = cell_of(x, y, self.cols, self.rows, self.width, self.height);
        self.allowed[r * self.cols + c]
    }
    /// `out[x] = 1` where pixel `(x, y)` is within 1 px (8-neighbourhood) of an allowed cell.
    fn needed_columns(&self, y: usize, out: &mut [u8]) {
        let rs = [
            self.row_of(y.saturating_sub(1)),
            self.row_of(y),
            self.row_of((y + 1).min(self.height - 1)),
        ];
        out.copy_from_slice(&self.near[rs[0]]);
        for &r in &rs[1..] {
            if r != rs[0] {
                for (o, &n) in out.iter_mut().zip(&self.near[r]) {
                    *o |= n;
                }
            }
        }
    }
}

/// The corners of [`detect`] that lie in the allowed cells of a `cols x rows` grid
/// (`allowed[row * cols + col]`, cells as in [`select_bucketed`]); only the pixels those
/// corners and their suppression need are tested (with AVX2; the scalar path tests the whole
/// image and filters). `None` when `allowed` does not have `cols * rows` entries or the grid
/// is empty.
pub fn detect_in_cells(
    img: &GrayImage,
    threshold: u8,
    nonmax_suppression: bool,
    cols: usize,
    rows: usize,
    allowed: &[bool],
) -> Option<Vec<Corner>> {
    detect_in_cells_with(
        img,
        threshold,
        nonmax_suppression,
        cols,
        rows,
        allowed,
        true,
    )
}

/// [`detect_in_cells`] with the AVX2 path allowed (`simd`) or not (identical corners).
pub(crate) fn detect_in_cells_with(
    img: &GrayImage,
    threshold: u8,
    nonmax_suppression: bool,
    cols: usize,
    rows: usize,
    allowed: &[bool],
    simd: bool,
) -> Option<Vec<Corner>> {
    if cols == 0 || rows == 0 || allowed.len() != cols * rows {
        return None;
    }
    let (w, h) = (img.width(), img.height());
    if w < 7 || h < 7 {
        return Some(Vec::new());
    }
    let mask = CellMask::new(w, h, cols, rows, allowed);
    Some(detect_masked(
        img,
        threshold,
        nonmax_suppression,
        simd,
        Some(&mask),
    ))
}

/// [`detect_with`], keeping only the corners in the allowed cells of `cells`.
fn detect_masked(
    img: &GrayImage,
    threshold: u8,
    nonmax_suppression: bool,
    simd: bool,
    cells: Option<&CellMask>,
) -> Vec<Corner> {
    let (w, h) = (img.width(), img.height());
    if w < 7 || h < 7 {
        return Vec::new();
    }
    #[cfg(target_arch = "x86_64")]
    let (found, scores) = if simd && w >= 38 && std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked above).
        unsafe { corners_simd(img, threshold, cells) }
    } else {
        corners_impl(img, threshold)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let (found, scores) = {
        let _ = simd;
        corners_impl(img, threshold)
    };
    let found: Vec<(usize, usize, u8)> = match cells {
        Some(c) => found
            .into_iter()
            .filter(|&(x, y, _)| c.contains(x, y))
            .collect(),
        None => found,
    };
    if !nonmax_suppression {
        return found
            .into_iter()
            .map(|(x, y, s)| Corner {
                x: x as u32,
                y: y as u32,
                score: s,
            })
            .collect();
    }
    found
        .into_iter()
        .filter(|&(x, y, s)| {
            let i = y * w + x;
            [
                i - w - 1,
                i - w,
                i - w + 1,
                i - 1,
                i + 1,
                i + w - 1,
                i + w,
                i + w + 1,
            ]
            .iter()
            .all(|&j| s > scores[j])
        })
        .map(|(x, y, s)| Corner {
            x: x as u32,
            y: y as u32,
            score: s,
        })
        .collect()
}

/// Parameters of [`select_bucketed`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BucketParams {
    /// Grid cells across the image.
    pub cols: usize,
    /// Grid cells down the image.
    pub rows: usize,
    /// Upper bound on the number of returned corners.
    pub max_features: usize,
    /// Minimum distance (px) to existing points and between selected corners.
    pub min_distance: f64,
}

impl Default for BucketParams {
    fn default() -> Self {
        BucketParams {
            cols: 8,
            rows: 5,
            max_features: 100,
            min_distance: 8.0,
        }
    }
}

/// Choose up to `max_features` corners spread over a `cols x rows` grid of a `width x height`
/// image: round robin over the cells, each time taking the best remaining corner of the cell,
/// skipping corners within `min_distance` of an `existing` point or an already chosen corner.
/// Deterministic (ties broken by position).
pub fn select_bucketed(
    corners: &[Corner],
    width: usize,
    height: usize,
    existing: &[[f64; 2]],
    params: &BucketParams,
) -> Vec<Corner> {
    let (cols, rows) = (params.cols.max(1), params.rows.max(1));
    let mut cells: Vec<Vec<Corner>> = vec![Vec::new(); cols * rows];
    for c in corners {
        let (cx, cy) = cell_of(c.x as usize, c.y as usize, cols, rows, width, height);
        cells[cy * cols + cx].push(*c);
    }
    for cell in &mut cells {
        // Best last so that pop() takes it.
        cell.sort_by(|a, b| (a.score, b.y, b.x).cmp(&(b.score, a.y, a.x)));
    }
    let d2 = params.min_distance * params.min_distance;
    // Occupancy grid of cell size min_distance for O(1) distance checks.
    let gs = params.min_distance.max(1.0);
    let gw = (width as f64 / gs).ceil() as usize + 1;
    let gh = (height as f64 / gs).ceil() as usize + 1;
    let mut grid: Vec<Vec<[f64; 2]>> = vec![Vec::new(); gw * gh];
    let cell_of = |p: &[f64; 2]| -> Option<(usize, usize)> {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return None;
        }
        let gx = (p[0].max(0.0) / gs) as usize;
        let gy = (p[1].max(0.0) / gs) as usize;
        Some((gx.min(gw - 1), gy.min(gh - 1)))
    };
    for p in existing {
        if let Some((gx, gy)) = cell_of(p) {
            grid[gy * gw + gx].push(*p);
        }
    }
    let free = |grid: &Vec<Vec<[f64; 2]>>, p: &[f64; 2]| -> bool {
        let Some((gx, gy)) = cell_of(p) else {
            return false;
        };
        for yy in gy.saturating_sub(1)..=(gy + 1).min(gh - 1) {
            for xx in gx.saturating_sub(1)..=(gx + 1).min(gw - 1) {
                for q in &grid[yy * gw + xx] {
                    let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
                    if dx * dx + dy * dy < d2 {
                        return false;
                    }
                }
            }
        }
        true
    };
    let mut out = Vec::new();
    let budget = params.max_features;
    loop {
        let mut any = false;
        for cell in cells.iter_mut() {
            if out.len() >= budget {
                return out;
            }
            while let Some(c) = cell.pop() {
                let p = [c.x as f64, c.y as f64];
                if free(&grid, &p) {
                    if let Some((gx, gy)) = cell_of(&p) {
                        grid[gy * gw + gx].push(p);
                    }
                    out.push(c);
                    any = true;
                    break;
                }
            }
        }
        if !any || out.len() >= budget {
            return out;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute-force segment test and score straight from the definitions.
    fn reference(img: &GrayImage, t: i32, nms: bool) -> Vec<Corner> {
        let (w, h) = (img.width(), img.height());
        let mut score = vec![0i32; w * h];
        let mut list = vec![];
        for y in 3..h - 3 {
            for x in 3..w - 3 {
                let v = img.get(x, y) as i32;
                let c: Vec<i32> = CIRCLE
                    .iter()
                    .map(|&(dx, dy)| {
                        img.get((x as isize + dx) as usize, (y as isize + dy) as usize) as i32
                    })
                    .collect();
                let is_corner = |tt: i32| {
                    (0..16).any(|s| (0..9).all(|k| c[(s + k) % 16] > v + tt))
                        || (0..16).any(|s| (0..9).all(|k| c[(s + k) % 16] < v - tt))
                };
                if is_corner(t) {
                    // Largest threshold for which it is still a corner.
                    let mut tt = t;
                    while tt < 255 && is_corner(tt + 1) {
                        tt += 1;
                    }
                    score[y * w + x] = tt;
                    list.push((x, y, tt));
                }
            }
        }
        list.into_iter()
            .filter(|&(x, y, s)| {
                !nms || (-1isize..=1).all(|dy| {
                    (-1isize..=1).all(|dx| {
                        (dx == 0 && dy == 0)
                            || s > score
                                [((y as isize + dy) as usize) * w + (x as isize + dx) as usize]
                    })
                })
            })
            .map(|(x, y, s)| Corner {
                x: x as u32,
                y: y as u32,
                score: s as u8,
            })
            .collect()
    }

    fn noise_image(w: usize, h: usize, seed: u64) -> GrayImage {
        let mut rng = ftq_core::rng::Rng::new(seed);
        let mut img = GrayImage::from_fn(w, h, |_, _| 0);
        for v in img.data_mut() {
            *v = (rng.below(256)) as u8;
        }
        img
    }

    #[test]
    fn matches_brute_force_definition() {
        for seed in 0..3 {
            let img = noise_image(40, 30, seed);
            for t in [10u8, 40, 80] {
                for nms in [false, true] {
                    assert_eq!(
                        detect(&img, t, nms),
                        reference(&img, t as i32, nms),
                        "seed {seed} t {t} nms {nms}"
                    );
                }
            }
        }
    }

    /// Several 32-pixel chunks, the overlapping last chunk, the narrow scalar path, and the
    /// threshold extremes.
    #[test]
    fn row_test_matches_brute_force_on_wide_and_narrow_images() {
        for (w, h, seed) in [(101, 20, 4), (38, 12, 5), (37, 12, 6), (20, 15, 7)] {
            let img = noise_image(w, h, seed);
            for t in [0u8, 1, 25, 254, 255] {
                assert_eq!(
                    detect(&img, t, false),
                    reference(&img, t as i32, false),
                    "{w}x{h} t {t}"
                );
            }
        }
    }

    #[test]
    fn arc_detection() {
        assert!(has_arc9(0x01FF));
        assert!(!has_arc9(0x00FF));
        // Wrapping arc: bits 12..15 and 0..4 = 9 bits.
        assert!(has_arc9(0xF01F));
        assert!(!has_arc9(0xF00F));
        assert!(has_arc9(0xFFFF));
    }

    #[test]
    fn a_bright_square_corner() {
        // Dark square on bright background: the square's corners are FAST corners.
        let img = GrayImage::from_fn(30, 30, |x, y| {
            if (10..20).contains(&x) && (10..20).contains(&y) {
                20
            } else {
                200
            }
        });
        let c = detect(&img, 20, false);
        assert!(c.iter().any(|c| c.x == 10 && c.y == 10), "{c:?}");
        assert!(c.iter().all(|c| c.score >= 20));
        // (10,10) and (11,10) have the same score (179): OpenCV's strict 3x3 rule suppresses
        // such plateaus entirely.
        let at = |x, y| c.iter().find(|c| c.x == x && c.y == y).map(|c| c.score);
        assert_eq!(at(10, 10), Some(179));
        assert_eq!(at(10, 10), at(11, 10));
        assert!(
            !detect(&img, 20, true)
                .iter()
                .any(|c| c.x == 10 && c.y == 10)
        );
        // Flat image: nothing.
        assert!(detect(&GrayImage::filled(30, 30, 9), 5, true).is_empty());
    }

    #[test]
    fn bucketing_caps_and_spreads() {
        let img = noise_image(120, 80, 7);
        let all = detect(&img, 30, true);
        assert!(all.len() > 50);
        let p = BucketParams {
            cols: 4,
            rows: 2,
            max_features: 20,
            min_distance: 5.0,
        };
        let sel = select_bucketed(&all, 120, 80, &[[60.0, 40.0]], &p);
        assert_eq!(sel.len(), 20);
        for (i, a) in sel.iter().enumerate() {
            assert!(((a.x as f64 - 60.0).powi(2) + (a.y as f64 - 40.0).powi(2)) >= 25.0);
            for b in &sel[i + 1..] {
                let d2 = (a.x as f64 - b.x as f64).powi(2) + (a.y as f64 - b.y as f64).powi(2);
                assert!(d2 >= 25.0);
            }
        }
        // Every cell gets at least 2 (20 over 8 cells, round robin).
        let mut per = [0; 8];
        for c in &sel {
            per[(c.y as usize * 2 / 80) * 4 + c.x as usize * 4 / 120] += 1;
        }
        assert!(per.iter().all(|&n| n >= 2), "{per:?}");
    }

    #[test]
    fn detection_in_cells_equals_filtered_detection() {
        let mut rng = ftq_core::rng::Rng::new(31);
        for (w, h, cols, rows) in [
            (376, 240, 8, 5),
            (100, 61, 3, 4),
            (45, 20, 7, 3),
            (40, 8, 1, 1),
        ] {
            let img = noise_image(w, h, 32 + w as u64);
            let blur = GrayImage::from_fn(w, h, |x, y| {
                let (x1, y1) = ((x + 1).min(w - 1), (y + 1).min(h - 1));
                ((img.get(x, y) as u32 + img.get(x1, y) as u32 + img.get(x, y1) as u32) / 3) as u8
            });
            for k in 0..6 {
                // All, none, and random subsets of the cells.
                let allowed: Vec<bool> = (0..cols * rows)
                    .map(|_| match k {
                        0 => true,
                        1 => false,
                        _ => rng.below(3) == 0,
                    })
                    .collect();
                let cell = |c: &Corner| {
                    let cx = (c.x as usize * cols / w).min(cols - 1);
                    let cy = (c.y as usize * rows / h).min(rows - 1);
                    allowed[cy * cols + cx]
                };
                for (t, nms) in [(18u8, true), (5, true), (18, false)] {
                    let want: Vec<Corner> =
                        detect(&blur, t, nms).into_iter().filter(cell).collect();
                    for simd in [true, false] {
                        let got = detect_in_cells_with(&blur, t, nms, cols, rows, &allowed, simd);
                        assert_eq!(got.as_ref(), Some(&want), "{w}x{h} {k} t {t} simd {simd}");
                    }
                }
            }
        }
        let img = noise_image(40, 40, 1);
        assert!(detect_in_cells(&img, 18, true, 2, 2, &[true; 3]).is_none());
        assert!(detect_in_cells(&img, 18, true, 0, 2, &[]).is_none());
    }

    #[test]
    fn simd_and_scalar_detectors_agree() {
        for (w, h, seed) in [(376, 60, 21), (64, 40, 22), (38, 20, 23), (45, 9, 24)] {
            // Smooth-ish noise: many candidates, corners of all scores.
            let img = noise_image(w, h, seed);
            let blur = GrayImage::from_fn(w, h, |x, y| {
                let (x1, y1) = ((x + 1).min(w - 1), (y + 1).min(h - 1));
                ((img.get(x, y) as u32 + img.get(x1, y) as u32 + img.get(x, y1) as u32) / 3) as u8
            });
            for im in [&img, &blur] {
                for t in [0u8, 5, 18, 60, 255] {
                    for nms in [false, true] {
                        assert_eq!(
                            detect_with(im, t, nms, true),
                            detect_with(im, t, nms, false),
                            "{w}x{h} t {t} nms {nms}"
                        );
                    }
                }
            }
        }
    }
}
