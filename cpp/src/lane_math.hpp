// Arithmetic the plant's kernel is written in, for one case (V = double) or several cases at once
// (a vector type with the same free functions, built from double by broadcasting, defined where it
// is compiled: lanes_avx2.cpp, lanes_portable.cpp). Every function does the same IEEE operations in the same order for each
// lane as for a double, so a lane's results equal the scalar ones bit for bit: the lane types have
// no fused multiply-add, and sin/cos/exp are the polynomials below for both (libm's differ between
// its scalar and vector versions, and its scalar one between CPUs).
//
// Private header: everything is in an anonymous namespace, so each translation unit has its own
// copy and an AVX2-compiled copy can never stand in for the scalar one at link time.
#pragma once
#include <cmath>
#include <cstdint>
#include <cstring>

namespace qcar {
namespace {

// ---- the scalar lane type ---------------------------------------------------------------------
template <class V>
struct LaneTraits;
template <>
struct LaneTraits<double> {
  using Mask = bool;
  static constexpr int N = 1;
};
template <class V>
using MaskOf = typename LaneTraits<V>::Mask;

inline double select(bool m, double a, double b) { return m ? a : b; }
inline bool land(bool a, bool b) { return a && b; }
inline bool lor(bool a, bool b) { return a || b; }
inline bool lnot(bool a) { return !a; }
inline bool lxor(bool a, bool b) { return a != b; }
inline bool any(bool m) { return m; }
inline bool all(bool m) { return m; }
inline double vabs(double v) { return std::fabs(v); }
inline double vsqrt(double v) { return std::sqrt(v); }
inline double vtrunc(double v) { return std::trunc(v); }
inline void store(double v, double* a) { a[0] = v; }
inline void load(double& v, const double* a) { v = a[0]; }
inline double lane(double v, int) { return v; }
inline bool mask_lane(bool m, int) { return m; }
inline void set_lane(double& v, int, double x) { v = x; }

inline uint64_t bits_of(double v) {
  uint64_t b;
  std::memcpy(&b, &v, sizeof b);
  return b;
}
inline double from_bits(uint64_t b) {
  double v;
  std::memcpy(&v, &b, sizeof v);
  return v;
}
// For biased = k + kRoundMagic (|k| < 2^51): whether bit `bit` of k (two's complement) is set.
inline bool int_bit(double biased, uint64_t bit) { return (bits_of(biased) & bit) != 0; }
// For biased = k + kRoundMagic, k in [-1022, 1023]: 2^k.
inline double pow2_of(double biased);

// ---- shared constants -------------------------------------------------------------------------
// Adding and subtracting 1.5 * 2^52 rounds to the nearest integer (ties to even), and leaves the
// integer in the low mantissa bits: k + 2^51 there, so its low bits are k's.
constexpr double kRoundMagic = 6755399441055744.0;
constexpr uint64_t kRoundMagicBits = 0x4338000000000000ULL;

inline double pow2_of(double biased) {
  return from_bits((bits_of(biased) - kRoundMagicBits + 1023ULL) << 52);
}

// pi/2 in two parts: the first has 33 significant bits, so k * kPio2Hi is exact for |k| < 2^20.
constexpr double kTwoOverPi = 6.36619772367581382433e-01;
constexpr double kPio2Hi = 1.57079632673412561417e+00;
constexpr double kPio2Lo = 6.07710050650619224932e-11;
// Beyond this |x| (or for NaN/inf) the reduction above is not accurate: libm's sin/cos instead.
constexpr double kSinCosMax = 1e5;
// Minimax polynomials on [-pi/4, pi/4] (fdlibm's kernel coefficients); with the reduction, within
// 1.5 ulp of the exact value (test_lanes), as exp below.
constexpr double kS1 = -1.66666666666666324348e-01, kS2 = 8.33333333332248946124e-03,
                 kS3 = -1.98412698298579493134e-04, kS4 = 2.75573137070700676789e-06,
                 kS5 = -2.50507602534068634195e-08, kS6 = 1.58969099521155010221e-10;
constexpr double kC1 = 4.16666666666666019037e-02, kC2 = -1.38888888888741095749e-03,
                 kC3 = 2.48015872894767294178e-05, kC4 = -2.75573143513906633035e-07,
                 kC5 = 2.08757232129817482790e-09, kC6 = -1.13596475577881948265e-11;

// ln 2 in two parts: the first has 32 significant bits, so k * kLn2Hi is exact for |k| < 2^21.
constexpr double kInvLn2 = 1.44269504088896338700e+00;
constexpr double kLn2Hi = 6.93147180369123816490e-01;
constexpr double kLn2Lo = 1.90821492927058770002e-10;
constexpr double kExpMin = -708.0;  // below: 0 (exp < 3.3e-308, no subnormals)
constexpr double kExpMax = 709.0;   // above (or NaN): libm's exp (inf, NaN)

// ---- sin, cos, exp for any lane type ------------------------------------------------------------
template <class V>
void sincos_core(V x, V& s, V& c) {
  const V biased = x * kTwoOverPi + kRoundMagic;
  const V k = biased - kRoundMagic;
  const V r = (x - k * kPio2Hi) - k * kPio2Lo;  // x - k pi/2, |r| <= pi/4 (+ rounding)
  const V z = r * r;
  // The polynomials in z by Estrin's scheme, pairs of terms combined with z^2: the same terms as
  // Horner's rule with about half of its chain of dependent operations.
  const V z2 = z * z;
  const V ps = r + (z * r) * ((kS1 + z * kS2) + z2 * ((kS3 + z * kS4) + z2 * (kS5 + z * kS6)));
  const V pr = z * ((kC1 + z * kC2) + z2 * ((kC3 + z * kC4) + z2 * (kC5 + z * kC6)));
  const V hz = z * 0.5;
  const V w = 1.0 - hz;
  const V pc = w + (((1.0 - w) - hz) + z * pr);  // 1 - z/2 with its rounding error recovered
  // quadrant k mod 4: sin = ps, pc, -ps, -pc; cos = pc, -ps, -pc, ps
  const MaskOf<V> odd = int_bit(biased, 1), hi = int_bit(biased, 2);
  const V sv = select(odd, pc, ps), cv = select(odd, ps, pc);
  s = select(hi, -sv, sv);
  c = select(lxor(odd, hi), -cv, cv);
}

template <class V>
V exp_core(V x) {
  const V xc = select(x < kExpMin, V(kExpMin), x);  // keeps 2^k a normal number
  const V biased = xc * kInvLn2 + kRoundMagic;
  const V k = biased - kRoundMagic;
  const V hi = xc - k * kLn2Hi;  // exact
  const V lo = k * kLn2Lo;
  const V r = hi - lo;           // |r| <= ln2 / 2 (+ rounding)
  // Taylor to r^13: the remainder is below 5e-18 relative on |r| <= 0.35. 1 + r + r^2 q(r), q by
  // Estrin's scheme (pairs of terms, combined with r^2 and r^4): a chain of 11 dependent operations
  // instead of Horner's 26, and the exp sits on the chain from one RK4 stage to the next.
  constexpr double c2 = 1.0 / 2, c3 = 1.0 / 6, c4 = 1.0 / 24, c5 = 1.0 / 120, c6 = 1.0 / 720, c7 = 1.0 / 5040,
                   c8 = 1.0 / 40320, c9 = 1.0 / 362880, c10 = 1.0 / 3628800, c11 = 1.0 / 39916800,
                   c12 = 1.0 / 479001600, c13 = 1.0 / 6227020800;
  const V r2 = r * r, r4 = r2 * r2;
  const V q = ((c2 + r * c3) + r2 * (c4 + r * c5)) +
              r4 * (((c6 + r * c7) + r2 * (c8 + r * c9)) + r4 * ((c10 + r * c11) + r2 * (c12 + r * c13)));
  const V p = 1.0 + (r + r2 * q);
  return select(x < kExpMin, V(0.0), p * pow2_of(biased));
}

// Lanes outside the polynomials' range take libm, lane by lane, in both the scalar and the lane
// versions (the scalar function below is what each lane gets).
inline void qsincos(double x, double& s, double& c) {
  if (!(std::fabs(x) <= kSinCosMax)) {
    s = std::sin(x);
    c = std::cos(x);
    return;
  }
  sincos_core(x, s, c);
}
inline double qexp(double x) {
  if (!(x <= kExpMax)) return std::exp(x);
  return exp_core(x);
}

template <class V>
void qsincos(V x, V& s, V& c) {
  if (all(vabs(x) <= kSinCosMax)) {
    sincos_core(x, s, c);
    return;
  }
  s = c = x;
  for (int i = 0; i < LaneTraits<V>::N; ++i) {
    double si, ci;
    qsincos(lane(x, i), si, ci);
    set_lane(s, i, si);
    set_lane(c, i, ci);
  }
}
// sin and cos of a + d from s0 = sin a, c0 = cos a and a small d, by the angle-addition formula with
// sin d and cos d - 1 as their Taylor polynomials to d^5 and d^6. On |d| <= kNearMax their remainders
// are below d^7/5040 < 3.5e-19 and d^8/40320 < 3.4e-22 (under 2^-61), so the result's error is s0's
// or c0's own (1.5 ulp), half an ulp for the last sum, and a few ulps of the correction term (at
// most 2^-7 in size): within 2.5e-16 of the exact value (test_lanes, over every angle of [-4, 4]).
constexpr double kNearMax = 0.0078125;  // 2^-7 rad: |phi'| up to 78 rad/s over a 0.1 ms step
template <class V>
void sincos_add(const V& s0, const V& c0, const V& d, V& s, V& c) {
  const V d2 = d * d;
  const V sd = d + (d * d2) * (-1.0 / 6.0 + d2 * (1.0 / 120.0));
  const V cm = d2 * (-0.5 + d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)));
  s = s0 + (s0 * cm + c0 * sd);
  c = c0 + (c0 * cm - s0 * sd);
}

// sin and cos of phi = a + d, given d = phi - a (exact when phi and a are within a factor 2, Sterbenz)
// and s0, c0 of a: sincos_add where |d| <= kNearMax, qsincos(phi) elsewhere (and for NaN), lane by
// lane, so that each lane gets what V = double gets.
template <class V>
void qsincos_near(const V& phi, const V& d, const V& s0, const V& c0, V& s, V& c) {
  const MaskOf<V> near = vabs(d) <= kNearMax;
  if (all(near)) {
    sincos_add(s0, c0, d, s, c);
    return;
  }
  qsincos(phi, s, c);
  if (!any(near)) return;
  V sn, cn;
  sincos_add(s0, c0, d, sn, cn);
  s = select(near, sn, s);
  c = select(near, cn, c);
}

template <class V>
V qexp(V x) {
  if (all(x <= kExpMax)) return exp_core(x);
  V out = x;
  for (int i = 0; i < LaneTraits<V>::N; ++i) set_lane(out, i, qexp(lane(x, i)));
  return out;
}

}  // namespace
}  // namespace qcar
