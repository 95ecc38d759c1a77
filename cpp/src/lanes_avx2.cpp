// The lane kernel on AVX2 (4 doubles per register), compiled for AVX2 by the pragma below whatever
// the build's flags, and called only when the CPU has AVX2 (batch.cpp). No FMA: a fused
// multiply-add rounds once where the scalar code rounds twice.
#include <immintrin.h>

#include <cmath>
#include <cstdint>
#include <cstring>

#include "lanes.hpp"
#include "qcar/plant.hpp"
#include "qcar/road.hpp"

#pragma GCC push_options
#pragma GCC target("avx2")

#include "lane_math.hpp"

namespace qcar {
namespace {

struct VA {
  __m256d v;
  VA() = default;
  VA(double x) : v(_mm256_set1_pd(x)) {}  // NOLINT: broadcast, as the scalar code mixes in constants
  explicit VA(__m256d x) : v(x) {}
};
struct MA {
  __m256d v;
  MA() = default;
  explicit MA(bool b) : v(_mm256_castsi256_pd(_mm256_set1_epi64x(b ? -1 : 0))) {}
  explicit MA(__m256d x) : v(x) {}
};

template <>
struct LaneTraits<VA> {
  using Mask = MA;
  static constexpr int N = 4;
};

inline VA operator+(VA a, VA b) { return VA(_mm256_add_pd(a.v, b.v)); }
inline VA operator-(VA a, VA b) { return VA(_mm256_sub_pd(a.v, b.v)); }
inline VA operator*(VA a, VA b) { return VA(_mm256_mul_pd(a.v, b.v)); }
inline VA operator/(VA a, VA b) { return VA(_mm256_div_pd(a.v, b.v)); }
inline VA operator+(VA a, double b) { return a + VA(b); }
inline VA operator-(VA a, double b) { return a - VA(b); }
inline VA operator*(VA a, double b) { return a * VA(b); }
inline VA operator/(VA a, double b) { return a / VA(b); }
inline VA operator+(double a, VA b) { return VA(a) + b; }
inline VA operator-(double a, VA b) { return VA(a) - b; }
inline VA operator*(double a, VA b) { return VA(a) * b; }
inline VA operator/(double a, VA b) { return VA(a) / b; }
inline VA operator-(VA a) { return VA(_mm256_xor_pd(a.v, _mm256_set1_pd(-0.0))); }  // flips the sign bit, as -x does

// Ordered, quiet comparisons: false where either side is NaN, as for doubles.
inline MA operator<(VA a, VA b) { return MA(_mm256_cmp_pd(a.v, b.v, _CMP_LT_OQ)); }
inline MA operator<=(VA a, VA b) { return MA(_mm256_cmp_pd(a.v, b.v, _CMP_LE_OQ)); }
inline MA operator>(VA a, VA b) { return MA(_mm256_cmp_pd(a.v, b.v, _CMP_GT_OQ)); }
inline MA operator>=(VA a, VA b) { return MA(_mm256_cmp_pd(a.v, b.v, _CMP_GE_OQ)); }
inline MA operator<(VA a, double b) { return a < VA(b); }
inline MA operator<=(VA a, double b) { return a <= VA(b); }
inline MA operator>(VA a, double b) { return a > VA(b); }
inline MA operator>=(VA a, double b) { return a >= VA(b); }

inline VA select(MA m, VA a, VA b) { return VA(_mm256_blendv_pd(b.v, a.v, m.v)); }
inline MA land(MA a, MA b) { return MA(_mm256_and_pd(a.v, b.v)); }
inline MA lor(MA a, MA b) { return MA(_mm256_or_pd(a.v, b.v)); }
inline MA lxor(MA a, MA b) { return MA(_mm256_xor_pd(a.v, b.v)); }
inline MA lnot(MA a) { return lxor(a, MA(true)); }
inline bool any(MA m) { return _mm256_movemask_pd(m.v) != 0; }
inline bool all(MA m) { return _mm256_movemask_pd(m.v) == 0xF; }
inline bool mask_lane(MA m, int i) { return (_mm256_movemask_pd(m.v) >> i) & 1; }
inline VA vabs(VA a) { return VA(_mm256_andnot_pd(_mm256_set1_pd(-0.0), a.v)); }
inline VA vsqrt(VA a) { return VA(_mm256_sqrt_pd(a.v)); }  // correctly rounded, as std::sqrt
inline VA vtrunc(VA a) { return VA(_mm256_round_pd(a.v, _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC)); }
inline void store(VA v, double* a) { _mm256_storeu_pd(a, v.v); }
inline void load(VA& v, const double* a) { v.v = _mm256_loadu_pd(a); }
inline double lane(VA a, int i) {
  alignas(32) double d[4];
  _mm256_store_pd(d, a.v);
  return d[i];
}
inline void set_lane(VA& a, int i, double x) {
  alignas(32) double d[4];
  _mm256_store_pd(d, a.v);
  d[i] = x;
  a.v = _mm256_load_pd(d);
}
inline MA int_bit(VA biased, uint64_t bit) {
  const __m256i b = _mm256_set1_epi64x(static_cast<long long>(bit));
  const __m256i hit = _mm256_and_si256(_mm256_castpd_si256(biased.v), b);
  return MA(_mm256_castsi256_pd(_mm256_cmpeq_epi64(hit, b)));
}
inline VA pow2_of(VA biased) {
  const __m256i k = _mm256_sub_epi64(_mm256_castpd_si256(biased.v),
                                     _mm256_set1_epi64x(static_cast<long long>(kRoundMagicBits - 1023ULL)));
  return VA(_mm256_castsi256_pd(_mm256_slli_epi64(k, 52)));
}

}  // namespace
}  // namespace qcar

#include "lanes_kernel.hpp"

namespace qcar {

void integrate_lanes_avx2(const LaneSlot* slots, long n) { integrate_lanes_t<VA>(slots, n); }

}  // namespace qcar

#pragma GCC pop_options
