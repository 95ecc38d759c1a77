// D-G upper bound on mixed mu: objective, analytic gradient, (L-)BFGS with a strong-Wolfe line
// search, soft-max stages (see mu_upper.hpp; the Python reference is robust/mu/upper.py).
#include "qcar/mu_upper.hpp"

#include <algorithm>
#include <cmath>
#include <deque>
#include <limits>
#include <stdexcept>

namespace qcar::mu {

namespace {
constexpr double kClip = 50.0;  // log-scales are clipped as in upper.py (e^50 ~ 5e21)
const cd kJ(0.0, 1.0);

double clipped_exp(double v) { return std::exp(std::clamp(v, -kClip, kClip)); }

int upper_pairs(int k) { return k * (k - 1) / 2; }
}  // namespace

int parameter_count(const std::vector<Block>& blocks) {
  int n = 0;
  for (const Block& b : blocks) n += b.kind == BlockKind::Full ? 1 : b.size * b.size;
  for (const Block& b : blocks)
    if (b.kind == BlockKind::Real) n += b.size * b.size;
  return n;
}

DGObjective::DGObjective(const CMat& M, std::vector<Block> blocks) : M_(M), blocks_(std::move(blocks)) {
  S_ = static_cast<int>(M_.rows());
  if (M_.cols() != S_) throw std::invalid_argument("mu upper bound: M must be square (the padded problem)");
  int n = 0, covered = 0;
  for (const Block& b : blocks_) {
    if (b.size < 1 || b.start != covered) throw std::invalid_argument("mu upper bound: blocks must tile 0..S-1 in order");
    covered += b.size;
    t0_.push_back(n);
    n += b.kind == BlockKind::Full ? 1 : b.size * b.size;
  }
  if (covered != S_) throw std::invalid_argument("mu upper bound: the blocks do not cover M");
  for (const Block& b : blocks_) {
    g0_.push_back(n);
    if (b.kind == BlockKind::Real) n += b.size * b.size;
  }
  n_ = n;
  T_ = CMat::Zero(S_, S_);
  Ti_ = CMat::Zero(S_, S_);
  G_ = CMat::Zero(S_, S_);
}

bool DGObjective::build(const Vec& x) {
  if (x.size() != n_) throw std::invalid_argument("mu upper bound: parameter vector has the wrong length");
  T_.setZero();
  Ti_.setZero();
  G_.setZero();
  for (size_t i = 0; i < blocks_.size(); ++i) {
    const Block& b = blocks_[i];
    const int s = b.start, k = b.size, i0 = t0_[i];
    if (b.kind == BlockKind::Full) {
      const double e = clipped_exp(x[i0]);
      for (int a = 0; a < k; ++a) {
        T_(s + a, s + a) = e;
        Ti_(s + a, s + a) = 1.0 / e;
      }
      continue;
    }
    // T_i = diag(e) C with C unit upper triangular; T_i^-1 = C^-1 diag(1/e)
    const int m = upper_pairs(k);
    unit_upper(x, i0, k, C_);
    Ci_.setIdentity(k, k);
    C_.triangularView<Eigen::UnitUpper>().solveInPlace(Ci_);
    for (int a = 0; a < k; ++a) {
      const double e = clipped_exp(x[i0 + a]);
      T_.block(s + a, s, 1, k) = e * C_.row(a);
      Ti_.block(s, s + a, k, 1) = Ci_.col(a) / e;
    }
    if (b.kind == BlockKind::Real) {
      const int j0 = g0_[i];
      for (int a = 0; a < k; ++a) G_(s + a, s + a) = x[j0 + a];
      int t = 0;
      for (int a = 0; a < k; ++a)
        for (int c = a + 1; c < k; ++c, ++t) {
          const cd v(x[j0 + k + t], x[j0 + k + m + t]);
          G_(s + a, s + c) = v;
          G_(s + c, s + a) = std::conj(v);
        }
    }
  }
  GM_.noalias() = M_ * Ti_;
  Mh_.noalias() = T_ * GM_;
  GM_.noalias() = G_ * Mh_;
  H_.noalias() = Mh_.adjoint() * Mh_;
  H_ += kJ * (GM_ - GM_.adjoint());
  ++evals_;
  return H_.allFinite();  // (Hermitian up to rounding; the eigensolver reads the lower triangle)
}

void DGObjective::unit_upper(const Vec& x, int i0, int k, CMat& C) const {
  const int m = upper_pairs(k);
  C.setIdentity(k, k);
  int t = 0;
  for (int a = 0; a < k; ++a)
    for (int c = a + 1; c < k; ++c, ++t) C(a, c) = cd(x[i0 + k + t], x[i0 + k + m + t]);
}

double DGObjective::value(const Vec& x) {
  if (!build(x)) return std::numeric_limits<double>::infinity();
  eig_.compute(H_, Eigen::EigenvaluesOnly);
  if (eig_.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
  return eig_.eigenvalues()[S_ - 1];
}

bool DGObjective::scalings(const Vec& x, CMat& D, CMat& G) {
  if (!build(x)) return false;
  D.noalias() = T_.adjoint() * T_;
  G.noalias() = T_.adjoint() * G_ * T_;
  return D.allFinite() && G.allFinite();
}

double DGObjective::soft(const Vec& x, double tau, Vec& g, double& lmax) {
  const double inf = std::numeric_limits<double>::infinity();
  g.setZero(n_);
  lmax = inf;
  if (!build(x)) return inf;
  eig_.compute(H_);
  if (eig_.info() != Eigen::Success) return inf;
  const Vec& lam = eig_.eigenvalues();
  const CMat& V = eig_.eigenvectors();
  lmax = lam[S_ - 1];
  // weights below e^-40 (1e-17 of the largest) are dropped: they change nothing in double
  // precision, and their denormal products made an evaluation 5x slower
  Vec w = ((lam.array() - lmax) / tau).max(-40.0).exp();
  w = (w.array() > 4.3e-18).select(w, 0.0);
  const double sw = w.sum();
  const double f = lmax + tau * std::log(sw);
  // W = V diag(w/sw) V^H: d f = tr(W dH)
  w /= sw;
  TiE_.noalias() = V * w.asDiagonal();
  W_.noalias() = TiE_ * V.adjoint();
  K_ = Mh_.adjoint() + kJ * G_;
  E_.noalias() = 2.0 * W_ * K_;
  TiE_.noalias() = Ti_ * E_;
  K_.noalias() = M_ * TiE_;
  K_.noalias() -= TiE_ * Mh_;  // d f = Re tr(K dT)
  F_.noalias() = Mh_ * W_;
  E_ = kJ * (F_ - F_.adjoint());  // d f = Re tr(E dG), E = j(Mh W - W Mh^H)
  for (size_t i = 0; i < blocks_.size(); ++i) {
    const Block& b = blocks_[i];
    const int s = b.start, k = b.size, i0 = t0_[i];
    if (b.kind == BlockKind::Full) {
      cd tr = 0.0;
      for (int a = 0; a < k; ++a) tr += K_(s + a, s + a);
      g[i0] = clipped_exp(x[i0]) * tr.real();
      continue;
    }
    const int m = upper_pairs(k);
    unit_upper(x, i0, k, C_);
    auto Kb = K_.block(s, s, k, k);
    int t = 0;
    for (int a = 0; a < k; ++a) {
      const double e = clipped_exp(x[i0 + a]);
      g[i0 + a] = e * (C_.row(a) * Kb.col(a)).value().real();  // with T = E C: dT = dE C + E dC
      for (int c = a + 1; c < k; ++c, ++t) {
        const cd gc = e * Kb(c, a);
        g[i0 + k + t] = gc.real();
        g[i0 + k + m + t] = -gc.imag();
      }
    }
    if (b.kind == BlockKind::Real) {
      const int j0 = g0_[i];
      for (int a = 0; a < k; ++a) g[j0 + a] = E_(s + a, s + a).real();
      t = 0;
      for (int a = 0; a < k; ++a)
        for (int c = a + 1; c < k; ++c, ++t) {
          const cd fab = E_(s + a, s + c), fba = E_(s + c, s + a);
          g[j0 + k + t] = (fab + fba).real();
          g[j0 + k + m + t] = fab.imag() - fba.imag();
        }
    }
  }
  return f;
}

namespace {
struct Stop {  // lambda_max fell below stop_below: the target is reached
  Vec x;
  double lmax;
};

// The scaled soft-max objective of one stage: f / scale, g / scale.
struct Stage {
  DGObjective& prob;
  double tau, scale, stop_below;
  double operator()(const Vec& x, Vec& g) {
    double lmax;
    const double f = prob.soft(x, tau, g, lmax);
    if (lmax < stop_below) throw Stop{x, lmax};
    g /= scale;
    return f / scale;
  }
};

struct Point {
  double a, f, d;  // step, value, directional derivative
};

// Step from safeguarded cubic interpolation between lo and hi (bisection where it fails).
double interpolate(const Point& lo, const Point& hi) {
  const double mid = 0.5 * (lo.a + hi.a);
  if (!std::isfinite(hi.f) || !std::isfinite(hi.d)) return lo.a + 0.25 * (hi.a - lo.a);
  const double d1 = lo.d + hi.d - 3.0 * (lo.f - hi.f) / (lo.a - hi.a);
  const double disc = d1 * d1 - lo.d * hi.d;
  if (!(disc >= 0)) return mid;
  const double d2 = std::copysign(std::sqrt(disc), hi.a - lo.a);
  const double a = hi.a - (hi.a - lo.a) * (hi.d + d2 - d1) / (hi.d - lo.d + 2.0 * d2);
  const double l = std::min(lo.a, hi.a), h = std::max(lo.a, hi.a), w = h - l;
  if (!std::isfinite(a) || a < l + 0.1 * w || a > h - 0.1 * w) return mid;
  return a;
}

// Strong-Wolfe line search (Nocedal & Wright, algorithms 3.5 and 3.6) along p from x.
// On success xa, fa, ga hold the accepted point.
bool wolfe_search(Stage& fn, const Vec& x, double f0, const Vec& g0, const Vec& p, double a1, Vec& xa, double& fa,
                  Vec& ga) {
  constexpr double c1 = 1e-4, c2 = 0.9;
  const double d0 = g0.dot(p);
  if (!(d0 < 0)) return false;
  auto eval = [&](double a) {
    xa = x + a * p;
    fa = fn(xa, ga);
    return Point{a, fa, std::isfinite(fa) ? ga.dot(p) : std::numeric_limits<double>::quiet_NaN()};
  };
  auto zoom = [&](Point lo, Point hi) {
    for (int j = 0; j < 30; ++j) {
      Point c = eval(interpolate(lo, hi));
      if (!std::isfinite(c.f) || c.f > f0 + c1 * c.a * d0 || c.f >= lo.f) {
        hi = c;
      } else {
        if (std::abs(c.d) <= -c2 * d0) return true;
        if (c.d * (hi.a - lo.a) >= 0) hi = lo;
        lo = c;
      }
      if (std::abs(hi.a - lo.a) <= 1e-14 * std::max(1.0, lo.a)) break;
    }
    if (lo.a > 0 && lo.f < f0) {  // sufficient decrease holds there: take it
      eval(lo.a);
      return std::isfinite(fa);
    }
    return false;
  };
  // extrapolation by 4 per trial (as MINPACK's dcsrch in scipy's BFGS): where mu is ~0 at a
  // nearly real M the optimal G grows like 1/Im(M), 1e9 at w = 1e-9, and must be reached
  Point prev{0.0, f0, d0};
  double a = a1;
  for (int i = 0; i < 40; ++i) {
    Point c = eval(a);
    // (a value equal to the previous one, a step lost in rounding, keeps extrapolating)
    if (!std::isfinite(c.f) || c.f > f0 + c1 * a * d0 || (i > 0 && c.f > prev.f)) return zoom(prev, c);
    if (std::abs(c.d) <= -c2 * d0) return true;
    if (c.d >= 0) return zoom(c, prev);
    prev = c;
    a *= 4.0;
  }
  return false;
}

// Iterations of one stage from x (in place): dense BFGS or L-BFGS.
void quasi_newton(Stage& fn, Vec& x, const UpperOptions& o) {
  const int n = static_cast<int>(x.size());
  const bool dense = n <= o.dense_max;
  Vec g(n), ga(n), xa(n);
  double f = fn(x, g);
  if (!std::isfinite(f)) return;
  Eigen::MatrixXd Hinv;
  if (dense) Hinv = Eigen::MatrixXd::Identity(n, n);
  std::deque<std::pair<Vec, Vec>> mem;  // L-BFGS (s, y) pairs
  std::vector<double> hist;
  double f_old = f + 0.5 * g.norm();  // scipy's first-step heuristic: a1 = 1.01 / |g|
  for (int it = 0; it < o.maxiter; ++it) {
    if (g.lpNorm<Eigen::Infinity>() <= o.gtol) break;
    Vec p;
    if (dense) {
      p = -Hinv * g;
    } else {  // two-loop recursion
      p = -g;
      std::vector<double> alpha(mem.size());
      for (int i = static_cast<int>(mem.size()) - 1; i >= 0; --i) {
        alpha[i] = mem[i].first.dot(p) / mem[i].second.dot(mem[i].first);
        p -= alpha[i] * mem[i].second;
      }
      if (!mem.empty()) p *= mem.back().first.dot(mem.back().second) / mem.back().second.squaredNorm();
      for (size_t i = 0; i < mem.size(); ++i) {
        const double beta = mem[i].second.dot(p) / mem[i].second.dot(mem[i].first);
        p += (alpha[i] - beta) * mem[i].first;
      }
    }
    double d0 = g.dot(p);
    if (!(d0 < 0)) {  // not a descent direction (lost curvature): restart from steepest descent
      if (dense) Hinv.setIdentity();
      mem.clear();
      p = -g;
      d0 = g.dot(p);
    }
    double a1 = 1.01 * 2.0 * (f - f_old) / d0;
    a1 = (std::isfinite(a1) && a1 > 0) ? std::min(1.0, a1) : 1.0;
    if (!dense && mem.empty()) a1 = std::min(1.0, 1.0 / g.norm());
    double fa;
    if (!wolfe_search(fn, x, f, g, p, a1, xa, fa, ga)) break;
    Vec s = xa - x, y = ga - g;
    f_old = f;
    x = xa;
    f = fa;
    g = ga;
    const double ys = y.dot(s);
    if (ys > 1e-300) {
      if (dense) {
        const double rho = 1.0 / ys;
        Vec Hy = Hinv * y;
        const double yHy = y.dot(Hy);
        // (I - rho s y^T) H (I - rho y s^T) + rho s s^T, expanded
        Hinv += (rho * rho * yHy + rho) * (s * s.transpose()) - rho * (Hy * s.transpose() + s * Hy.transpose());
      } else {
        mem.emplace_back(s, y);
        if (static_cast<int>(mem.size()) > o.lbfgs_memory) mem.pop_front();
      }
    }
    hist.push_back(f);
    const int W = o.stall_window;
    if (static_cast<int>(hist.size()) > W && hist[hist.size() - 1 - W] - f <= o.stall_rtol * std::abs(f)) break;
    if (!dense && (f_old - f) <= 1e-10 * std::max({std::abs(f_old), std::abs(f), 1.0})) break;  // L-BFGS-B's ftol
  }
}
}  // namespace

UpperResult minimise_upper(const CMat& M, const std::vector<Block>& blocks, const Vec& x0, const UpperOptions& o) {
  DGObjective prob(M, blocks);
  Vec best_x = x0;
  double best = prob.value(x0);
  if (best < o.stop_below) return {best, best_x, prob.evaluations(), true};
  if (o.maxiter == 0 || !std::isfinite(best)) return {best, best_x, prob.evaluations(), false};
  const double scale = std::max(best, 1e-300);
  Vec x = x0;
  try {
    for (double rel : o.taus) {
      Stage fn{prob, rel * scale, scale, o.stop_below};
      quasi_newton(fn, x, o);
      const double v = prob.value(x);
      if (v < best) {
        best = v;
        best_x = x;
      }
      x = best_x;
    }
  } catch (const Stop& s) {
    return {s.lmax, s.x, prob.evaluations(), true};
  }
  return {best, best_x, prob.evaluations(), false};
}

namespace {
std::pair<CMat, CMat> psd_sqrt(const CMat& A) {
  Eigen::SelfAdjointEigenSolver<CMat> es(0.5 * (A + A.adjoint()));
  Vec w = es.eigenvalues().cwiseMax(1e-300).cwiseSqrt();
  const CMat& V = es.eigenvectors();
  return {V * w.asDiagonal() * V.adjoint(), V * w.cwiseInverse().asDiagonal() * V.adjoint()};
}
}  // namespace

CMat frame_rotation(const CMat& Mt0, const std::vector<Block>& repeated, int sweeps, double tol, double step) {
  CMat Mt = Mt0;
  const int S = static_cast<int>(Mt.rows());
  CMat R = CMat::Identity(S, S);
  for (int sweep = 0; sweep < sweeps; ++sweep) {
    double worst = 0.0;
    for (const Block& b : repeated) {
      const int s = b.start, k = b.size;
      if (s < 0 || k < 1 || s + k > S) throw std::invalid_argument("frame rotation: block outside the matrix");
      CMat P = Mt.middleRows(s, k) * Mt.middleRows(s, k).adjoint();
      CMat Q = Mt.middleCols(s, k).adjoint() * Mt.middleCols(s, k);
      const double big = std::max(P.trace().real(), Q.trace().real());
      if (!(big > 0)) continue;  // the block is decoupled: nothing to balance
      const CMat I = 1e-12 * big * CMat::Identity(k, k);
      auto [Ph, Pih] = psd_sqrt(P + I);
      CMat X = Pih * psd_sqrt(Ph * (Q + I) * Ph).first * Pih;
      Eigen::SelfAdjointEigenSolver<CMat> es(X);
      Vec w = es.eigenvalues().cwiseMax(1e-300).array().log().matrix();
      w = w.cwiseMax(-step).cwiseMin(step);
      const CMat& V = es.eigenvectors();
      CMat Rh = V * (0.5 * w).array().exp().matrix().asDiagonal() * V.adjoint();
      CMat Rih = V * (-0.5 * w).array().exp().matrix().asDiagonal() * V.adjoint();
      R.middleRows(s, k) = (Rh * R.middleRows(s, k)).eval();
      Mt.middleRows(s, k) = (Rh * Mt.middleRows(s, k)).eval();
      Mt.middleCols(s, k) = (Mt.middleCols(s, k) * Rih).eval();
      worst = std::max(worst, w.cwiseAbs().maxCoeff());
    }
    if (worst < tol) break;
  }
  return R;
}

namespace {
// One Osborne sweep over the groups of one matrix (A = |M|^2): x updated, largest step returned.
double osborne_sweep(const Eigen::MatrixXd& A, Vec& x, const std::vector<std::vector<int>>& groups,
                     std::vector<char>& in) {
  const int S = static_cast<int>(A.rows());
  double biggest = 0.0;
  for (const auto& g : groups) {
    std::fill(in.begin(), in.end(), 0);
    for (int i : g) in[i] = 1;
    const Vec e = (2.0 * x).array().exp();
    double r = 0.0, c = 0.0;  // the group's scaled row and column norms^2
    for (int i : g)
      for (int j = 0; j < S; ++j)
        if (!in[j]) {
          r += A(i, j) / e[j];
          c += A(j, i) * e[j];
        }
    r *= e[g[0]];
    c /= e[g[0]];
    const double step = (r > 1e-300 && c > 1e-300) ? 0.25 * std::log(c / r) : 0.0;
    for (int i : g) x[i] += step;
    biggest = std::max(biggest, std::abs(step));
  }
  x.array() -= x.mean();
  return biggest;
}
}  // namespace

Eigen::MatrixXd osborne(const std::vector<CMat>& Ms, const std::vector<std::vector<int>>& groups, int sweeps) {
  const int N = static_cast<int>(Ms.size()), S = N ? static_cast<int>(Ms[0].rows()) : 0;
  std::vector<Eigen::MatrixXd> A;
  for (const CMat& M : Ms) {
    if (M.rows() != S || M.cols() != S) throw std::invalid_argument("osborne: the matrices must be S x S");
    A.push_back(M.cwiseAbs2());
  }
  Eigen::MatrixXd X = Eigen::MatrixXd::Zero(N, S);
  std::vector<char> in(S);
  for (int sweep = 0; sweep < sweeps; ++sweep) {
    double biggest = 0.0;  // over the whole stack, as upper.py's vectorised sweeps
    for (int n = 0; n < N; ++n) {
      Vec x = X.row(n).transpose();
      biggest = std::max(biggest, osborne_sweep(A[n], x, groups, in));
      X.row(n) = x.transpose();
    }
    if (biggest < 1e-3) break;  // balanced to 0.1 %: plenty for a starting point
  }
  return X.cwiseMax(-30.0).cwiseMin(30.0);
}

}  // namespace qcar::mu
