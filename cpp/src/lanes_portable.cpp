// The lane kernel for any x86-64 CPU: four doubles as an array, each operation a loop over them
// (the compiler's SSE2 code does two at a time). The reference for the AVX2 kernel's lane
// arithmetic and the batch's lanes where AVX2 is missing.
#include <cmath>
#include <cstdint>
#include <cstring>

#include "lane_math.hpp"
#include "lanes.hpp"

namespace qcar {
namespace {

struct VP {
  double v[4];
  VP() = default;
  VP(double x) : v{x, x, x, x} {}  // NOLINT: broadcast, as the scalar code mixes in constants
};
struct MP {
  bool b[4];
  MP() = default;
  explicit MP(bool x) : b{x, x, x, x} {}
};

template <>
struct LaneTraits<VP> {
  using Mask = MP;
  static constexpr int N = 4;
};

template <class F>
inline VP map2(const VP& a, const VP& b, F f) {
  VP r;
  for (int i = 0; i < 4; ++i) r.v[i] = f(a.v[i], b.v[i]);
  return r;
}
template <class F>
inline MP cmp(const VP& a, const VP& b, F f) {
  MP r;
  for (int i = 0; i < 4; ++i) r.b[i] = f(a.v[i], b.v[i]);
  return r;
}
inline VP operator+(const VP& a, const VP& b) { return map2(a, b, [](double x, double y) { return x + y; }); }
inline VP operator-(const VP& a, const VP& b) { return map2(a, b, [](double x, double y) { return x - y; }); }
inline VP operator*(const VP& a, const VP& b) { return map2(a, b, [](double x, double y) { return x * y; }); }
inline VP operator/(const VP& a, const VP& b) { return map2(a, b, [](double x, double y) { return x / y; }); }
inline VP operator+(const VP& a, double b) { return a + VP(b); }
inline VP operator-(const VP& a, double b) { return a - VP(b); }
inline VP operator*(const VP& a, double b) { return a * VP(b); }
inline VP operator/(const VP& a, double b) { return a / VP(b); }
inline VP operator+(double a, const VP& b) { return VP(a) + b; }
inline VP operator-(double a, const VP& b) { return VP(a) - b; }
inline VP operator*(double a, const VP& b) { return VP(a) * b; }
inline VP operator/(double a, const VP& b) { return VP(a) / b; }
inline VP operator-(const VP& a) {
  VP r;
  for (int i = 0; i < 4; ++i) r.v[i] = -a.v[i];
  return r;
}
inline MP operator<(const VP& a, const VP& b) { return cmp(a, b, [](double x, double y) { return x < y; }); }
inline MP operator<=(const VP& a, const VP& b) { return cmp(a, b, [](double x, double y) { return x <= y; }); }
inline MP operator>(const VP& a, const VP& b) { return cmp(a, b, [](double x, double y) { return x > y; }); }
inline MP operator>=(const VP& a, const VP& b) { return cmp(a, b, [](double x, double y) { return x >= y; }); }
inline MP operator<(const VP& a, double b) { return a < VP(b); }
inline MP operator<=(const VP& a, double b) { return a <= VP(b); }
inline MP operator>(const VP& a, double b) { return a > VP(b); }
inline MP operator>=(const VP& a, double b) { return a >= VP(b); }

inline VP select(const MP& m, const VP& a, const VP& b) {
  VP r;
  for (int i = 0; i < 4; ++i) r.v[i] = m.b[i] ? a.v[i] : b.v[i];
  return r;
}
inline MP land(const MP& a, const MP& b) {
  MP r;
  for (int i = 0; i < 4; ++i) r.b[i] = a.b[i] && b.b[i];
  return r;
}
inline MP lor(const MP& a, const MP& b) {
  MP r;
  for (int i = 0; i < 4; ++i) r.b[i] = a.b[i] || b.b[i];
  return r;
}
inline MP lxor(const MP& a, const MP& b) {
  MP r;
  for (int i = 0; i < 4; ++i) r.b[i] = a.b[i] != b.b[i];
  return r;
}
inline MP lnot(const MP& a) {
  MP r;
  for (int i = 0; i < 4; ++i) r.b[i] = !a.b[i];
  return r;
}
inline bool any(const MP& m) { return m.b[0] || m.b[1] || m.b[2] || m.b[3]; }
inline bool all(const MP& m) { return m.b[0] && m.b[1] && m.b[2] && m.b[3]; }
inline bool mask_lane(const MP& m, int i) { return m.b[i]; }
inline VP vabs(const VP& a) {
  VP r;
  for (int i = 0; i < 4; ++i) r.v[i] = std::fabs(a.v[i]);
  return r;
}
inline VP vsqrt(const VP& a) {
  VP r;
  for (int i = 0; i < 4; ++i) r.v[i] = std::sqrt(a.v[i]);
  return r;
}
inline VP vtrunc(const VP& a) {
  VP r;
  for (int i = 0; i < 4; ++i) r.v[i] = std::trunc(a.v[i]);
  return r;
}
inline void store(const VP& v, double* a) {
  for (int i = 0; i < 4; ++i) a[i] = v.v[i];
}
inline void load(VP& v, const double* a) {
  for (int i = 0; i < 4; ++i) v.v[i] = a[i];
}
inline double lane(const VP& a, int i) { return a.v[i]; }
inline void set_lane(VP& a, int i, double x) { a.v[i] = x; }
inline MP int_bit(const VP& biased, uint64_t bit) {
  MP r;
  for (int i = 0; i < 4; ++i) r.b[i] = int_bit(biased.v[i], bit);
  return r;
}
inline VP pow2_of(const VP& biased) {
  VP r;
  for (int i = 0; i < 4; ++i) r.v[i] = pow2_of(biased.v[i]);
  return r;
}

}  // namespace
}  // namespace qcar

#include "lanes_kernel.hpp"

namespace qcar {

void integrate_lanes_portable(const LaneSlot* slots, long n) { integrate_lanes_t<VP>(slots, n); }

}  // namespace qcar
