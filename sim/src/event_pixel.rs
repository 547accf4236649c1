//! The event pixel's update over one sample interval (the model of [`crate::event_camera`]):
//! exact low-pass step, leak, refractory period, threshold crossings with interpolated times and
//! shot-noise events, for one pixel ([`Pixel::step`]) and for a run of up to eight pixels over a
//! whole packet ([`run_lanes`]).
//!
//! Most intervals of most pixels only move the low-pass output and the leaky reference: no
//! crossing, no reset, no noise event. [`run_lanes`] does that common case for eight pixels at
//! once (AVX2 when available) and hands every interval where anything else may happen (a
//! crossing of either threshold, a reset still running at the interval's start, a noise
//! candidate before its end) to [`Pixel::step`], from the state the one-pixel code would have
//! there. The common case is the same f32 arithmetic as [`Pixel::step`], so both paths give
//! identical pixels and events; the baseline build of [`run_lanes`] also writes the event keys in
//! the AVX2 build's order (the readout thinning draws one number per key in that order). Each pixel draws its noise from its own random stream for the
//! packet (forked from the tile's on first use), so the result does not depend on the order in
//! which pixels run.

use crate::batch::{LANES, LogSample};
use ftq_core::rng::Rng;
use ftq_core::time::Nanos;

/// State of one pixel.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Pixel {
    /// Log-intensity input at the last sample.
    pub x: f32,
    /// Low-passed log intensity at the last sample.
    pub y: f32,
    /// Memorized level of the last event.
    pub y_ref: f32,
    pub c_on: f32,
    pub c_off: f32,
    /// Time (s since the camera's origin) until which the pixel is in reset.
    pub refractory_until: f64,
    /// Next candidate shot-noise time (s since origin).
    pub next_noise: f64,
}

/// One sample interval of a tile: its end's pose index, times and the low-pass constants of a
/// pixel at the largest cut-off.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Interval {
    pub pose: usize,
    pub ta: f64,
    pub tb: f64,
    pub dt: f32,
    pub e_max: f32,
    pub g_max: f32,
}

/// Constants of the pixel update.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PixelConsts {
    /// Event record layout ([`crate::radix::EventKey`]): an event at `te` (s since the camera's
    /// origin) gets the key time `round(te 1e9) - key_base` (ns).
    pub key: crate::radix::EventKey,
    pub key_base: Nanos,
    /// Refractory period (s).
    pub refr: f64,
    /// Leak rate (Hz).
    pub leak: f32,
    /// Shot noise: dark rate (Hz), bright factor, half-way photocurrent (lux).
    pub r_dark: f64,
    pub fac: f64,
    pub half: f64,
}

/// Events of a tile's packet, as packed keys (`PixelConsts::key`).
#[derive(Debug, Clone, Default)]
pub(crate) struct TileOut {
    pub events: Vec<u64>,
    pub noise: usize,
}

impl PixelConsts {
    /// The packed key of an event at `te` (s since the origin) at pixel `(xi, yi)`.
    #[inline(always)]
    fn key_of(&self, te: f64, xi: u16, yi: u16, pol: bool) -> u64 {
        let t = crate::fastmath::round_i64(te * 1e9) as Nanos - self.key_base;
        self.key.pack(t, xi, yi, pol)
    }
}

/// A pixel's random stream of the packet, forked from the tile's on first use.
pub(crate) struct LazyRng<'a> {
    base: &'a Rng,
    stream: u64,
    rng: Option<Rng>,
}

impl<'a> LazyRng<'a> {
    pub fn new(base: &'a Rng, stream: u64) -> Self {
        LazyRng {
            base,
            stream,
            rng: None,
        }
    }

    #[inline]
    fn get(&mut self) -> &mut Rng {
        let (base, stream) = (self.base, self.stream);
        self.rng.get_or_insert_with(|| base.fork(stream))
    }
}

impl Pixel {
    /// Advance over interval `iv` with input `x = ln I` at its end and low-pass factors
    /// `(E, G)`; events go to `out` at pixel `(xi, yi)`. The photocurrent `I = e^x` of the
    /// shot-noise rate is evaluated only for a noise candidate.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        iv: &Interval,
        (x1, e, g): (f32, f32, f32),
        c: &PixelConsts,
        rng: &mut LazyRng,
        out: &mut TileOut,
        xi: u16,
        yi: u16,
    ) {
        let st = self;
        let (ta, tb, dt) = (iv.ta, iv.tb, iv.dt);
        let (x0, y0) = (st.x, st.y);
        let y1 = x1 + (y0 - x0) * e - (x1 - x0) * g;
        st.x = x1;
        st.y = y1;
        st.y_ref -= c.leak * st.c_on * dt;
        if tb <= st.refractory_until {
            // In reset for the whole interval: the reference follows the input.
            st.y_ref = y1;
        } else {
            let dy = y1 - y0;
            let lerp = |t: f64| y0 + dy * ((t - ta) / (tb - ta)) as f32;
            if st.refractory_until > ta {
                // Released inside the interval, at the level of that instant.
                st.y_ref = lerp(st.refractory_until);
            }
            loop {
                let d = y1 - st.y_ref;
                let (target, pol) = if d >= st.c_on {
                    (st.y_ref + st.c_on, true)
                } else if -d >= st.c_off {
                    (st.y_ref - st.c_off, false)
                } else {
                    break;
                };
                let frac = if dy.abs() > 1e-12 {
                    ((target - y0) / dy).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                let te = (ta + (tb - ta) * frac as f64).max(st.refractory_until);
                out.events.push(c.key_of(te, xi, yi, pol));
                st.refractory_until = te + c.refr;
                if st.refractory_until >= tb {
                    st.y_ref = y1;
                    break;
                }
                st.y_ref = lerp(st.refractory_until);
            }
        }
        // Shot noise: thinning of a rate-R_dark Poisson process.
        while st.next_noise <= tb {
            let rng = rng.get();
            let te = st.next_noise.max(ta);
            let i_lux = crate::fastmath::exp(x1) as f64;
            let keep = 1.0 + (c.fac - 1.0) * i_lux / (i_lux + c.half);
            if rng.uniform() < keep && te >= st.refractory_until {
                let pol = rng.uniform() < 0.5;
                st.y_ref += if pol { st.c_on } else { -st.c_off };
                st.refractory_until = te + c.refr;
                out.noise += 1;
                out.events.push(c.key_of(te, xi, yi, pol));
            }
            st.next_noise += -rng.uniform().max(1e-300).ln() / c.r_dark;
        }
    }
}

/// Run `px` (at most eight pixels of one image row, the first at `(xi, yi)`) over the packet's
/// intervals with their inputs (`input[k]` lane `l` for pixel `l` at interval `k`). Pixel `l`
/// draws from `base.fork(stream0 + l)`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_lanes(
    px: &mut [Pixel],
    ivs: &[Interval],
    input: &[LogSample],
    c: &PixelConsts,
    base: &Rng,
    stream0: u64,
    out: &mut TileOut,
    xi: u16,
    yi: u16,
) {
    assert!(px.len() <= LANES && input.len() >= ivs.len());
    #[cfg(target_arch = "x86_64")]
    if crate::batch::use_avx2() {
        // SAFETY: the CPU has AVX2.
        unsafe { avx2::run(px, ivs, input, c, base, stream0, out, xi, yi) };
        return;
    }
    run_scalar(px, ivs, input, c, base, stream0, out, xi, yi);
}

/// The baseline build of [`run_lanes`]: the one-pixel step of every lane, interval by interval,
/// writing the keys in the order of the AVX2 build (the readout thinning draws one number per
/// key in the order written, so the order is part of the result). Per interval, first the
/// lanes that the AVX2 build completes itself (free at the interval's start, no noise
/// candidate in it, one crossing whose reset outlasts it), in lane order, then the events of
/// the other lanes, in lane order.
#[allow(clippy::too_many_arguments)]
fn run_scalar(
    px: &mut [Pixel],
    ivs: &[Interval],
    input: &[LogSample],
    c: &PixelConsts,
    base: &Rng,
    stream0: u64,
    out: &mut TileOut,
    xi: u16,
    yi: u16,
) {
    let mut rngs: [LazyRng; LANES] =
        std::array::from_fn(|l| LazyRng::new(base, stream0 + l as u64));
    let mut later: Vec<u64> = Vec::new();
    for (iv, inp) in ivs.iter().zip(input) {
        for (l, p) in px.iter_mut().enumerate() {
            let simple = p.refractory_until <= iv.ta && p.next_noise > iv.tb;
            let n0 = out.events.len();
            let (e, g) = inp.eg(l, iv.e_max, iv.g_max);
            p.step(
                iv,
                (inp.x[l], e, g),
                c,
                &mut rngs[l],
                out,
                xi + l as u16,
                yi,
            );
            let n = out.events.len() - n0;
            let done = simple && n == 1 && p.refractory_until >= iv.tb;
            if n > 0 && !done {
                later.extend(out.events.drain(n0..));
            }
        }
        out.events.append(&mut later);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::*;
    use crate::batch::avx2::{ld, st};
    use std::arch::x86_64::*;

    /// The eight f64 lanes `v[0..8]` as two vectors.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn ld_pd(v: &[f64; LANES]) -> (__m256d, __m256d) {
        // SAFETY: eight f64.
        unsafe {
            (
                _mm256_loadu_pd(v.as_ptr()),
                _mm256_loadu_pd(v.as_ptr().add(4)),
            )
        }
    }

    /// Bit `l` set where the f64 comparison `P` of lane `l` with `t` holds.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn mask_pd<const P: i32>((lo, hi): (__m256d, __m256d), t: f64) -> i32 {
        let t = _mm256_set1_pd(t);
        _mm256_movemask_pd(_mm256_cmp_pd::<P>(lo, t))
            | (_mm256_movemask_pd(_mm256_cmp_pd::<P>(hi, t)) << 4)
    }

    /// The f32 lane mask (all ones / zero) of the bits of `m`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn lanes_of(m: i32) -> __m256 {
        let bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
        _mm256_castsi256_ps(_mm256_cmpeq_epi32(
            _mm256_and_si256(_mm256_set1_epi32(m), bit),
            bit,
        ))
    }

    /// The crossing of lanes `lanes` (free at the interval's start, a crossing of `y1` against
    /// the leaked reference `r1`, `d = y1 - r1`, no noise candidate): the ON / OFF target, the
    /// interpolated time `te`, the reset end `te + refr`. Lanes whose reset ends at or after
    /// `tb` are done (one event, their reset end written to `refr`) and returned as a mask;
    /// the others are left to the one-pixel step.
    #[inline]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    fn one_crossing(
        (y0, y1, r1, d): (__m256, __m256, __m256, __m256),
        (vcon, vcoff): (__m256, __m256),
        iv: &Interval,
        c: &PixelConsts,
        lanes: i32,
        refr: &mut [f64; LANES],
        out: &mut TileOut,
        xi: u16,
        yi: u16,
    ) -> i32 {
        let one = _mm256_set1_ps(1.0);
        let on = _mm256_cmp_ps::<_CMP_GE_OQ>(d, vcon);
        let target = _mm256_blendv_ps(_mm256_sub_ps(r1, vcoff), _mm256_add_ps(r1, vcon), on);
        let dy = _mm256_sub_ps(y1, y0);
        // clamp((target - y0) / dy, 0, 1) where |dy| > 1e-12, else 1.
        let q = _mm256_div_ps(_mm256_sub_ps(target, y0), dy);
        let q = _mm256_min_ps(_mm256_max_ps(q, _mm256_setzero_ps()), one);
        let abs = _mm256_andnot_ps(_mm256_set1_ps(-0.0), dy);
        let frac = _mm256_blendv_ps(
            one,
            q,
            _mm256_cmp_ps::<_CMP_GT_OQ>(abs, _mm256_set1_ps(1e-12)),
        );
        // te = max(ta + (tb - ta) frac, refractory_until); reset end te + refr.
        let (ta, tb) = (_mm256_set1_pd(iv.ta), _mm256_set1_pd(iv.tb));
        let span = _mm256_sub_pd(tb, ta);
        let (r_lo, r_hi) = ld_pd(refr);
        let te = |f: __m128, r: __m256d| {
            _mm256_max_pd(
                _mm256_add_pd(ta, _mm256_mul_pd(span, _mm256_cvtps_pd(f))),
                r,
            )
        };
        let te_lo = te(_mm256_castps256_ps128(frac), r_lo);
        let te_hi = te(_mm256_extractf128_ps::<1>(frac), r_hi);
        let rr = _mm256_set1_pd(c.refr);
        let (end_lo, end_hi) = (_mm256_add_pd(te_lo, rr), _mm256_add_pd(te_hi, rr));
        let done = lanes
            & (_mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(end_lo, tb))
                | (_mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(end_hi, tb)) << 4));
        if done == 0 {
            return 0;
        }
        let (mut tev, mut endv) = ([0f64; LANES], [0f64; LANES]);
        // SAFETY: eight f64 each.
        unsafe {
            _mm256_storeu_pd(tev.as_mut_ptr(), te_lo);
            _mm256_storeu_pd(tev.as_mut_ptr().add(4), te_hi);
            _mm256_storeu_pd(endv.as_mut_ptr(), end_lo);
            _mm256_storeu_pd(endv.as_mut_ptr().add(4), end_hi);
        }
        let pol = _mm256_movemask_ps(on);
        let mut m = done;
        while m != 0 {
            let l = m.trailing_zeros() as usize;
            m &= m - 1;
            refr[l] = endv[l];
            out.events
                .push(c.key_of(tev[l], xi + l as u16, yi, pol & (1 << l) != 0));
        }
        done
    }

    /// AVX2 build of the lane loop of [`super::run_lanes`].
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn run(
        px: &mut [Pixel],
        ivs: &[Interval],
        input: &[LogSample],
        c: &PixelConsts,
        base: &Rng,
        stream0: u64,
        out: &mut TileOut,
        xi: u16,
        yi: u16,
    ) {
        let nl = px.len();
        let live = (1i32 << nl) - 1;
        // Structure-of-arrays state; unused lanes are never handed to the one-pixel step.
        let (mut x, mut y, mut yr) = ([0f32; LANES], [0f32; LANES], [0f32; LANES]);
        let (mut con, mut coff) = ([0f32; LANES], [0f32; LANES]);
        let (mut refr, mut noise) = ([f64::MIN; LANES], [f64::INFINITY; LANES]);
        for (l, p) in px.iter().enumerate() {
            (x[l], y[l], yr[l], con[l], coff[l]) = (p.x, p.y, p.y_ref, p.c_on, p.c_off);
            (refr[l], noise[l]) = (p.refractory_until, p.next_noise);
        }
        let mut rngs: [LazyRng; LANES] =
            std::array::from_fn(|l| LazyRng::new(base, stream0 + l as u64));
        let (vcon, vcoff) = (ld(&con), ld(&coff));
        let leak_con = _mm256_mul_ps(_mm256_set1_ps(c.leak), vcon);
        let sign = _mm256_set1_ps(-0.0);
        // The input, output and reference stay in registers from interval to interval (the
        // arrays are written only around one-pixel steps); the earliest noise candidate of the
        // lanes skips the noise comparison of intervals that end before it.
        let (mut vx, mut vy, mut vyr) = (ld(&x), ld(&y), ld(&yr));
        let lanes_min = |v: &[f64; LANES]| v[..nl].iter().fold(f64::INFINITY, |a, &b| a.min(b));
        let mut noise_min = lanes_min(&noise);
        for (iv, inp) in ivs.iter().zip(input) {
            let (x0, y0, r0) = (vx, vy, vyr);
            let x1 = ld(&inp.x);
            let (ve, vg) = if inp.all_fast {
                (_mm256_set1_ps(iv.e_max), _mm256_set1_ps(iv.g_max))
            } else {
                (ld(&inp.e), ld(&inp.g))
            };
            // y1 = x1 + (y0 - x0) E - (x1 - x0) G, and the leak, as in `Pixel::step`.
            let y1 = _mm256_sub_ps(
                _mm256_add_ps(x1, _mm256_mul_ps(_mm256_sub_ps(y0, x0), ve)),
                _mm256_mul_ps(_mm256_sub_ps(x1, x0), vg),
            );
            let r1 = _mm256_sub_ps(r0, _mm256_mul_ps(leak_con, _mm256_set1_ps(iv.dt)));
            let d = _mm256_sub_ps(y1, r1);
            let crosses = |d: __m256| {
                _mm256_movemask_ps(_mm256_or_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(d, vcon),
                    _mm256_cmp_ps::<_CMP_GE_OQ>(_mm256_xor_ps(d, sign), vcoff),
                ))
            };
            // The reset state of `Pixel::step`: still in reset at the interval's end (the
            // reference follows the output), released inside it (the reference restarts at
            // the interpolated level of the release instant), or free (leaky reference).
            let rv = ld_pd(&refr);
            let after_ta = mask_pd::<_CMP_GT_OQ>(rv, iv.ta) & live;
            let whole = mask_pd::<_CMP_GE_OQ>(rv, iv.tb) & after_ta;
            let part = after_ta & !whole;
            let free_cross = crosses(d) & !after_ta & live;
            let noisy = if noise_min <= iv.tb {
                mask_pd::<_CMP_LE_OQ>(ld_pd(&noise), iv.tb)
            } else {
                0
            };
            let mut special = free_cross | noisy;
            let mut r_new = r1;
            if whole != 0 {
                r_new = _mm256_blendv_ps(r_new, y1, lanes_of(whole));
            }
            if part != 0 {
                // `lerp(refractory_until)` of `Pixel::step`, in the same f64 / f32 steps.
                let (ta, tb) = (_mm256_set1_pd(iv.ta), _mm256_set1_pd(iv.tb));
                let span = _mm256_sub_pd(tb, ta);
                let f = |v: __m256d| _mm256_cvtpd_ps(_mm256_div_pd(_mm256_sub_pd(v, ta), span));
                let frac = _mm256_set_m128(f(rv.1), f(rv.0));
                let rel = _mm256_add_ps(y0, _mm256_mul_ps(_mm256_sub_ps(y1, y0), frac));
                special |= crosses(_mm256_sub_ps(y1, rel)) & part;
                r_new = _mm256_blendv_ps(r_new, rel, lanes_of(part));
            }
            special &= live;
            if special == 0 {
                (vx, vy, vyr) = (x1, y1, r_new);
                continue;
            }
            // The common crossing in AVX2 too: a pixel free at `ta`, no noise candidate, whose
            // first crossing's reset outlasts the interval (one event; the reference then follows
            // the output), with the f32 / f64 steps of `Pixel::step`.
            let simple = free_cross & !noisy;
            if simple != 0 {
                let done = one_crossing(
                    (y0, y1, r1, d),
                    (vcon, vcoff),
                    iv,
                    c,
                    simple,
                    &mut refr,
                    out,
                    xi,
                    yi,
                );
                if done != 0 {
                    r_new = _mm256_blendv_ps(r_new, y1, lanes_of(done));
                    special &= !done;
                    if special == 0 {
                        (vx, vy, vyr) = (x1, y1, r_new);
                        continue;
                    }
                }
            }
            let (mut ox, mut oy, mut or) = ([0f32; LANES], [0f32; LANES], [0f32; LANES]);
            st(&mut ox, x0);
            st(&mut oy, y0);
            st(&mut or, r0);
            st(&mut x, x1);
            st(&mut y, y1);
            st(&mut yr, r_new);
            let mut m = special;
            while m != 0 {
                let l = m.trailing_zeros() as usize;
                m &= m - 1;
                let mut p = Pixel {
                    x: ox[l],
                    y: oy[l],
                    y_ref: or[l],
                    c_on: con[l],
                    c_off: coff[l],
                    refractory_until: refr[l],
                    next_noise: noise[l],
                };
                let (e, g) = inp.eg(l, iv.e_max, iv.g_max);
                p.step(
                    iv,
                    (inp.x[l], e, g),
                    c,
                    &mut rngs[l],
                    out,
                    xi + l as u16,
                    yi,
                );
                (x[l], y[l], yr[l]) = (p.x, p.y, p.y_ref);
                (refr[l], noise[l]) = (p.refractory_until, p.next_noise);
            }
            (vx, vy, vyr) = (ld(&x), ld(&y), ld(&yr));
            noise_min = lanes_min(&noise);
        }
        st(&mut x, vx);
        st(&mut y, vy);
        st(&mut yr, vyr);
        for (l, p) in px.iter_mut().enumerate() {
            (p.x, p.y, p.y_ref) = (x[l], y[l], yr[l]);
            (p.refractory_until, p.next_noise) = (refr[l], noise[l]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lane loop and the one-pixel loop agree on random inputs with frequent crossings,
    /// resets and noise; the baseline build of the lane loop writes the same keys in the same
    /// order as the lane loop (AVX2 when available).
    #[test]
    fn lanes_match_the_one_pixel_loop() {
        let mut r = Rng::new(4);
        let c = PixelConsts {
            key: crate::radix::EventKey::for_size(346, 260),
            key_base: -1000,
            refr: 3e-4,
            leak: 0.5,
            r_dark: 3000.0,
            fac: 0.25,
            half: 10.0,
        };
        let mut ivs = Vec::new();
        let mut input = Vec::new();
        let mut t = 0.0;
        for _ in 0..300 {
            let dt = 1e-5 + 2e-4 * r.uniform();
            ivs.push(Interval {
                pose: 0,
                ta: t,
                tb: t + dt,
                dt: dt as f32,
                e_max: 0.8,
                g_max: 0.9,
            });
            t += dt;
            let mut s = LogSample::default();
            for l in 0..LANES {
                s.x[l] = ((1.0 + 50.0 * r.uniform()) as f32).ln();
                s.e[l] = r.uniform() as f32;
                s.g[l] = r.uniform() as f32;
            }
            // Some samples with every lane at the largest cut-off (`e`, `g` then unused).
            s.all_fast = r.uniform() < 0.25;
            input.push(s);
        }
        let base = Rng::new(11);
        for nl in [8, 5] {
            let init: Vec<Pixel> = (0..nl)
                .map(|l| Pixel {
                    x: 1.0,
                    y: 1.0,
                    y_ref: 1.0,
                    c_on: 0.15 + 0.01 * l as f32,
                    c_off: 0.2,
                    refractory_until: if l == 2 { 1e-4 } else { f64::MIN },
                    next_noise: 1e-3 * l as f64,
                })
                .collect();
            let (mut a, mut oa) = (init.clone(), TileOut::default());
            run_lanes(&mut a, &ivs, &input, &c, &base, 7, &mut oa, 3, 4);
            let (mut b, mut ob) = (init.clone(), TileOut::default());
            for (l, p) in b.iter_mut().enumerate() {
                let mut rng = LazyRng::new(&base, 7 + l as u64);
                for (iv, inp) in ivs.iter().zip(&input) {
                    let (e, g) = inp.eg(l, iv.e_max, iv.g_max);
                    p.step(iv, (inp.x[l], e, g), &c, &mut rng, &mut ob, 3 + l as u16, 4);
                }
            }
            // The baseline build writes the keys in the AVX2 build's order, not just the same
            // set (the readout thinning draws per key in that order); the one-pixel loop over
            // whole pixels above writes another order, so the order is not trivially the same.
            let (mut s, mut os) = (init.clone(), TileOut::default());
            run_scalar(&mut s, &ivs, &input, &c, &base, 7, &mut os, 3, 4);
            assert_eq!(oa.events, os.events, "key order, {nl} lanes");
            assert_ne!(oa.events, ob.events);
            for (p, q) in a.iter().zip(&s) {
                assert_eq!(p.refractory_until.to_bits(), q.refractory_until.to_bits());
                assert_eq!(p.y_ref.to_bits(), q.y_ref.to_bits());
            }
            oa.events.sort_unstable();
            ob.events.sort_unstable();
            assert!(
                ob.events.len() > 300 && ob.noise > 20,
                "{} events, {} noise",
                ob.events.len(),
                ob.noise
            );
            assert_eq!(oa.events, ob.events);
            assert_eq!(oa.noise, ob.noise);
            for (p, q) in a.iter().zip(&b) {
                assert_eq!(
                    (p.x.to_bits(), p.y.to_bits(), p.y_ref.to_bits()),
                    (q.x.to_bits(), q.y.to_bits(), q.y_ref.to_bits())
                );
                assert_eq!(p.refractory_until.to_bits(), q.refractory_until.to_bits());
                assert_eq!(p.next_noise.to_bits(), q.next_noise.to_bits());
            }
        }
    }
}
