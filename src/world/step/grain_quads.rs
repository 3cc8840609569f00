//! The per-grain pass's kicks and drift compiled for AVX2, four grains per group (x86-64
//! only; see `integrate.rs` for what the pass does and for the one-grain-at-a-time copy).
//!
//! The pass is component-wise: every component of a grain's velocity, position and force
//! gets the same operations, with the grain's own 1/m, 1/I and m. So the arrays of vectors
//! are read as flat arrays of f64: four grains' velocities in 2D are two vectors of four
//! lanes (x₀ y₀ x₁ y₁ | x₂ y₂ x₃ y₃), in 3D three, and each grain's scalar is spread over its
//! components' lanes by a permutation ([`spread`]). Every lane runs the operations the scalar
//! copy runs for its component, in the same order, without fused multiply–add: the same bits.
//! Only the displacement's squared length, x² + y² (+ z²), needs the components of a grain in
//! one lane; it is summed in that order after a transposition ([`length_squared`]).

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// One share's arrays, as the scalar copy has them cut to the share's `n` grains, with every
/// array of vectors read as `n × components` f64 (`VD` = 2 or 3 for positions, velocities and
/// forces; `AD` = 1 or 3 for angular velocities and torques). `bp`, `br` (the positions and
/// radii at the last neighbour build) are used only when tracked.
pub(super) struct Flat<'a> {
    pub f: &'a mut [f64],
    pub t: &'a mut [f64],
    pub s: &'a mut [f64],
    pub x: &'a mut [f64],
    pub v: &'a mut [f64],
    pub w: &'a mut [f64],
    pub im: &'a [f64],
    pub ii: &'a [f64],
    pub mass: &'a [f64],
    pub radius: &'a [f64],
    pub bp: &'a [f64],
    pub br: &'a [f64],
}

/// The pass's constants: half step, step, local damping, gravity, and whether damping acts
/// only on grains in contact (`free_fall`).
pub(super) struct Consts {
    pub h: f64,
    pub dt: f64,
    pub damping: f64,
    pub grav: [f64; 3],
    pub free_fall: bool,
}

/// The closing half kick (`KICK`) and/or the opening half kick and drift (`DRIFT`) of the
/// first `4 ⌊n/4⌋` grains, four at a time, exactly as the scalar copy does them one at a time:
/// v += ½Δt (F − c |F| sign(v))/m (the damping term with `DAMP`, on grains with ΣF_N > 0 only
/// under `free_fall`), likewise ω with the torque and 1/I; then x += Δt v, F = m g, torque and
/// ΣF_N = 0. Returns how many grains it did and, when `tracked`, the largest squared
/// displacement since the build and the largest growth of those grains (zeros when not).
///
/// # Safety
/// The CPU must have AVX2. Every array must hold the share's `n` grains (`n × VD` or `n × AD`
/// f64 for the flat ones; `bp` and `br` too when `tracked`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn grain_quads<
    const VD: usize,
    const AD: usize,
    const KICK: bool,
    const DAMP: bool,
    const DRIFT: bool,
>(
    a: &mut Flat<'_>,
    k: &Consts,
    n: usize,
    tracked: bool,
) -> (usize, (f64, f64)) {
    const { assert!((VD == 2 || VD == 3) && (AD == 1 || AD == 3)) };
    assert!(
        a.f.len() == n * VD
            && a.x.len() == n * VD
            && a.v.len() == n * VD
            && a.t.len() == n * AD
            && a.w.len() == n * AD
            && a.s.len() == n
            && a.im.len() == n
            && a.ii.len() == n
            && a.mass.len() == n
            && a.radius.len() == n
            && (!tracked || (a.bp.len() == n * VD && a.br.len() == n)),
        "per-grain arrays of unequal lengths (a bug: please report it)"
    );
    let quads = n / 4;
    let (hv, dtv, cv) = (
        _mm256_set1_pd(k.h),
        _mm256_set1_pd(k.dt),
        _mm256_set1_pd(k.damping),
    );
    // Gravity's components in the order the flat lanes hold them: lane l of vector r is
    // component (4r + l) mod VD.
    let grav: [__m256d; 3] = [0, 1, 2].map(|r| {
        _mm256_setr_pd(
            k.grav[4 * r % VD],
            k.grav[(4 * r + 1) % VD],
            k.grav[(4 * r + 2) % VD],
            k.grav[(4 * r + 3) % VD],
        )
    });
    // Damping acts on every grain unless `free_fall` (then only on those in contact).
    let all = _mm256_castsi256_pd(_mm256_set1_epi64x(if k.free_fall { 0 } else { -1 }));
    let zero = _mm256_setzero_pd();
    let (mut acc_d, mut acc_g) = (zero, zero);
    // SAFETY: AVX2 is the caller's guarantee; the lengths are checked above, and group g reads
    // and writes grains 4g..4g + 4 ≤ n, that is f64 4g·VD..(4g + 4)·VD of the flat arrays.
    unsafe {
        let ld = |p: &[f64], e: usize| _mm256_loadu_pd(p.as_ptr().add(e));
        for g in 0..quads {
            let q = 4 * g;
            let touch = if DAMP {
                _mm256_or_pd(all, _mm256_cmp_pd::<_CMP_GT_OQ>(ld(a.s, q), zero))
            } else {
                all
            };
            // im[q] h and ii[q] h, as the scalar copy's factors, then spread over the lanes.
            let imh = spread::<VD>(_mm256_mul_pd(ld(a.im, q), hv));
            let iih = spread::<AD>(_mm256_mul_pd(ld(a.ii, q), hv));
            let tv = spread::<VD>(touch);
            let ta = spread::<AD>(touch);
            let mass = spread::<VD>(ld(a.mass, q));
            let mut d2 = [zero; 3];
            for r in 0..VD {
                let e = q * VD + 4 * r;
                let f = ld(a.f, e);
                let mut v = ld(a.v, e);
                if KICK {
                    v = kick::<DAMP>(v, f, imh[r], tv[r], cv);
                }
                if DRIFT {
                    v = kick::<DAMP>(v, f, imh[r], tv[r], cv);
                    let x = _mm256_add_pd(ld(a.x, e), _mm256_mul_pd(v, dtv));
                    _mm256_storeu_pd(a.x.as_mut_ptr().add(e), x);
                    _mm256_storeu_pd(a.f.as_mut_ptr().add(e), _mm256_mul_pd(grav[r], mass[r]));
                    if tracked {
                        let d = _mm256_sub_pd(x, ld(a.bp, e));
                        d2[r] = _mm256_mul_pd(d, d);
                    }
                }
                _mm256_storeu_pd(a.v.as_mut_ptr().add(e), v);
            }
            for r in 0..AD {
                let e = q * AD + 4 * r;
                let t = ld(a.t, e);
                let mut w = ld(a.w, e);
                if KICK {
                    w = kick::<DAMP>(w, t, iih[r], ta[r], cv);
                }
                if DRIFT {
                    w = kick::<DAMP>(w, t, iih[r], ta[r], cv);
                    _mm256_storeu_pd(a.t.as_mut_ptr().add(e), zero);
                }
                _mm256_storeu_pd(a.w.as_mut_ptr().add(e), w);
            }
            if DRIFT {
                _mm256_storeu_pd(a.s.as_mut_ptr().add(q), zero);
                if tracked {
                    // new > acc ? new : acc, lane by lane: the scalar copy's `max2`.
                    acc_d = _mm256_max_pd(length_squared::<VD>(d2), acc_d);
                    let grow = _mm256_sub_pd(ld(a.radius, q), ld(a.br, q));
                    acc_g = _mm256_max_pd(grow, acc_g);
                }
            }
        }
    }
    // The largest of the lanes; a maximum does not depend on the order it is taken in.
    let (mut d, mut gr) = ([0.0; 4], [0.0; 4]);
    // SAFETY: four f64 stored into arrays of four.
    unsafe {
        _mm256_storeu_pd(d.as_mut_ptr(), acc_d);
        _mm256_storeu_pd(gr.as_mut_ptr(), acc_g);
    }
    let mut acc = (0.0f64, 0.0f64);
    for l in 0..4 {
        acc = (
            if d[l] > acc.0 { d[l] } else { acc.0 },
            if gr[l] > acc.1 { gr[l] } else { acc.1 },
        );
    }
    (4 * quads, acc)
}

/// One half kick of four lanes: v + (F − sign(v) |F| c) · factor with `DAMP` where `touch`,
/// v + F · factor elsewhere (sign(0) = 0), the scalar copy's operations in its order.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn kick<const DAMP: bool>(
    v: __m256d,
    f: __m256d,
    factor: __m256d,
    touch: __m256d,
    c: __m256d,
) -> __m256d {
    // SAFETY: only called from `grain_quads`, which has AVX2.
    unsafe {
        let f = if DAMP {
            let zero = _mm256_setzero_pd();
            let sign = _mm256_or_pd(
                _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(v, zero), _mm256_set1_pd(1.0)),
                _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(v, zero), _mm256_set1_pd(-1.0)),
            );
            let abs = _mm256_andnot_pd(_mm256_set1_pd(-0.0), f);
            let damped = _mm256_sub_pd(f, _mm256_mul_pd(_mm256_mul_pd(sign, abs), c));
            _mm256_blendv_pd(f, damped, touch)
        } else {
            f
        };
        _mm256_add_pd(v, _mm256_mul_pd(f, factor))
    }
}

/// Four grains' scalars [a, b, c, d] spread over the lanes of their `C` components each:
/// C = 1: [a b c d]; C = 2: [a a b b | c c d d]; C = 3: [a a a b | b b c c | c d d d].
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn spread<const C: usize>(s: __m256d) -> [__m256d; 3] {
    // SAFETY: only called from `grain_quads`, which has AVX2.
    unsafe {
        match C {
            1 => [s, s, s],
            2 => [
                _mm256_permute4x64_pd::<0b01_01_00_00>(s),
                _mm256_permute4x64_pd::<0b11_11_10_10>(s),
                s,
            ],
            _ => [
                _mm256_permute4x64_pd::<0b01_00_00_00>(s),
                _mm256_permute4x64_pd::<0b10_10_01_01>(s),
                _mm256_permute4x64_pd::<0b11_11_11_10>(s),
            ],
        }
    }
}

/// The squared lengths x² + y² (+ z²), summed in that order, of four grains whose squared
/// components `c` hold in flat order, one grain per lane (in an order of lanes of its own:
/// only their largest is wanted).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn length_squared<const VD: usize>(c: [__m256d; 3]) -> __m256d {
    // SAFETY: only called from `grain_quads`, which has AVX2.
    unsafe {
        if VD == 2 {
            // [x₀ y₀ x₁ y₁], [x₂ y₂ x₃ y₃] → [x₀ x₂ x₁ x₃] + [y₀ y₂ y₁ y₃].
            _mm256_add_pd(
                _mm256_unpacklo_pd(c[0], c[1]),
                _mm256_unpackhi_pd(c[0], c[1]),
            )
        } else {
            // [x₀ y₀ z₀ x₁], [y₁ z₁ x₂ y₂], [z₂ x₃ y₃ z₃] → x, y and z of grains 0, 1, 2, 3.
            let (a, b, d) = (c[0], c[1], c[2]);
            let x = _mm256_blend_pd::<0b0010>(_mm256_blend_pd::<0b0100>(a, b), d); // x₀ x₃ x₂ x₁
            let y = _mm256_blend_pd::<0b0100>(_mm256_blend_pd::<0b1001>(a, b), d); // y₁ y₀ y₃ y₂
            let z = _mm256_blend_pd::<0b0100>(_mm256_blend_pd::<0b0010>(d, b), a); // z₂ z₁ z₀ z₃
            let x = _mm256_permute4x64_pd::<0b01_10_11_00>(x);
            let y = _mm256_permute4x64_pd::<0b10_11_00_01>(y);
            let z = _mm256_permute4x64_pd::<0b11_00_01_10>(z);
            _mm256_add_pd(_mm256_add_pd(x, y), z)
        }
    }
}
