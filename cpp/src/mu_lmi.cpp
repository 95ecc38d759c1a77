// The D-G LMI by the method of centres (see mu_lmi.hpp; Boyd, El Ghaoui, Feron, Balakrishnan,
// "Linear Matrix Inequalities in System and Control Theory", SIAM 1994, section 4.4.1 on the
// generalised eigenvalue problem).
#include "qcar/mu_lmi.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace qcar::mu {

namespace {
const cd kJ(0.0, 1.0);

// One real variable: E = sum c e_a e_b^T (Hermitian), in D or in G.
struct Term {
  int a, b;
  cd c;
};
struct Var {
  bool in_g;
  std::vector<Term> terms;
};

// The variables in mu_upper.hpp's order (so that the i-th variable sits where its T/Ghat
// parameters do): per block a full one's d or a repeated one's k diagonal, k(k-1)/2 real and
// k(k-1)/2 imaginary off-diagonal entries of D; then the same for G on each real block.
std::vector<Var> variables(const std::vector<Block>& blocks) {
  std::vector<Var> v;
  auto hermitian = [&v](const Block& b, bool in_g) {
    const int s = b.start, k = b.size;
    for (int a = 0; a < k; ++a) v.push_back({in_g, {{s + a, s + a, 1.0}}});
    for (int a = 0; a < k; ++a)
      for (int c = a + 1; c < k; ++c) v.push_back({in_g, {{s + a, s + c, 1.0}, {s + c, s + a, 1.0}}});
    for (int a = 0; a < k; ++a)
      for (int c = a + 1; c < k; ++c) v.push_back({in_g, {{s + a, s + c, kJ}, {s + c, s + a, -kJ}}});
  };
  for (const Block& b : blocks) {
    if (b.kind == BlockKind::Full) {
      Var d{false, {}};
      for (int a = 0; a < b.size; ++a) d.terms.push_back({b.start + a, b.start + a, 1.0});
      v.push_back(d);
    } else {
      hermitian(b, false);
    }
  }
  for (const Block& b : blocks)
    if (b.kind == BlockKind::Real) hermitian(b, true);
  return v;
}

class Centres {
 public:
  Centres(const CMat& M, const std::vector<Block>& blocks, double weight, double g_radius)
      : M_(M), MH_(M.adjoint()), vars_(variables(blocks)), S_(static_cast<int>(M.rows())), q_(weight) {
    g_radius2_ = g_radius * g_radius;
    const int n = static_cast<int>(vars_.size());
    Phi_.resize(S_ * S_, n);
    int kmax = 1;
    for (const Block& b : blocks) {
      DBlock d{b.start, b.size, {}};
      for (int i = 0; i < n; ++i)
        if (!vars_[i].in_g && vars_[i].terms[0].a >= b.start && vars_[i].terms[0].a < b.start + b.size) d.vars.push_back(i);
      kmax = std::max(kmax, b.size);
      dblocks_.push_back(d);
    }
    Pb_.resize(kmax * kmax, kmax * kmax);
    for (const Var& v : vars_) {
      double e = 0.0;
      for (const Term& t : v.terms) e += std::norm(t.c);
      gnorm_.push_back(e);
    }
    g_.resize(n);
    H_.resize(n, n);
  }
  int n() const { return static_cast<int>(vars_.size()); }

  // D, G and A = M^H D M + j(G M - M^H G) at y.
  void build(const Vec& y) {
    D_.setZero(S_, S_);
    G_.setZero(S_, S_);
    for (int i = 0; i < n(); ++i)
      for (const Term& t : vars_[i].terms) (vars_[i].in_g ? G_ : D_)(t.a, t.b) += y[i] * t.c;
    A_.noalias() = MH_ * D_ * M_;
    GM_.noalias() = G_ * M_;
    A_ += kJ * (GM_ - GM_.adjoint());
  }

  // The barrier -w log det(tD - A) - log det D - log det(I - D) - log(r^2 - ||G||^2) at y (+inf outside
  // the domain).
  double barrier(const Vec& y, double t) {
    build(y);
    double v = 0.0;
    X_ = t * D_ - A_;
    if (!logdet(X_, LF_, v, q_) || !logdet(D_, LD_, v, 1.0)) return std::numeric_limits<double>::infinity();
    X_ = -D_;
    X_.diagonal().array() += 1.0;
    if (!logdet(X_, LR_, v, 1.0)) return std::numeric_limits<double>::infinity();
    const double room = g_room(y);
    if (!(room > 0)) return std::numeric_limits<double>::infinity();
    return v - std::log(room);
  }

  // Gradient g_ and Hessian H_ of the barrier at y, the point of the last barrier() call.
  // With L L^H = F and Ft_i = L^-1 F_i L^-H: g_i = -w tr Ft_i, H_ij = w tr(Ft_i Ft_j); each Ft_i is
  // a sum of rank-one terms in the columns of L^-1 (p) and L^-1 M^H (n), never a full product.
  void derivatives(double t, const Vec& y) {
    g_.setZero();
    inverse_lower(LF_, P_);
    N_.noalias() = P_ * MH_;
    const double wq = std::sqrt(q_);
    for (int i = 0; i < n(); ++i) {
      const Var& v = vars_[i];
      X_.setZero(S_, S_);
      for (const Term& e : v.terms) {
        if (v.in_g) {  // F_i = -j(E M - M^H E)
          outer(X_, -kJ * e.c, P_.col(e.a).data(), N_.col(e.b).data());
          outer(X_, kJ * e.c, N_.col(e.a).data(), P_.col(e.b).data());
        } else {  // F_i = t E - M^H E M
          outer(X_, t * e.c, P_.col(e.a).data(), P_.col(e.b).data());
          outer(X_, -e.c, N_.col(e.a).data(), N_.col(e.b).data());
        }
      }
      g_[i] -= q_ * X_.trace().real();
      put(X_, wq, i);
    }
    // H = Phi^T Phi as column dot products (Eigen's blocked GEMM costs more than the arithmetic
    // at these sizes: 25 x 33 on the rig)
    for (int j = 0; j < n(); ++j)
      for (int i = 0; i <= j; ++i) H_(i, j) = H_(j, i) = Phi_.col(i).dot(Phi_.col(j));
    // -log det D - log det(I - D): D is block diagonal, so are its Cholesky factors and their
    // inverses; per block, the same Gram construction on the block's k x k entries only
    inverse_lower(LD_, Q_);
    inverse_lower(LR_, R_);
    for (const DBlock& b : dblocks_) {
      for (int which = 0; which < 2; ++which) {
        const CMat& Z = which == 0 ? Q_ : R_;
        const double sign = which == 0 ? 1.0 : -1.0;  // (I - D)_i = -E_i
        for (size_t u = 0; u < b.vars.size(); ++u) {
          Xb_.setZero(b.k, b.k);
          for (const Term& e : vars_[b.vars[u]].terms)
            for (int c = 0; c < b.k; ++c) {
              const cd cv = sign * e.c * std::conj(Z(b.s + c, e.b));
              for (int a = 0; a < b.k; ++a) Xb_(a, c) += Z(b.s + a, e.a) * cv;
            }
          g_[b.vars[u]] -= Xb_.trace().real();
          int r = 0;
          for (int a = 0; a < b.k; ++a) {
            Pb_(r++, u) = Xb_(a, a).real();
            for (int c = a + 1; c < b.k; ++c) {
              Pb_(r++, u) = std::sqrt(2.0) * Xb_(a, c).real();
              Pb_(r++, u) = std::sqrt(2.0) * Xb_(a, c).imag();
            }
          }
        }
        const int m = static_cast<int>(b.vars.size());
        const int rows = b.k * b.k;
        for (int u = 0; u < m; ++u)
          for (int w = 0; w < m; ++w) H_(b.vars[u], b.vars[w]) += Pb_.col(u).head(rows).dot(Pb_.col(w).head(rows));
      }
    }
    g_derivatives(y);
  }

  // -log(r^2 - ||G||_F^2): keeps the centre from drifting along directions in which G hardly
  // acts (on the rig 196 -> 129 Newton steps at one frequency).  A problem whose optimum needs a
  // larger G (a nearly real M) does not converge here and is left to BFGS by the caller.
  double g_room(const Vec& y) const {
    double s = 0.0;
    for (int i = 0; i < n(); ++i)
      if (vars_[i].in_g) s += gnorm_[i] * y[i] * y[i];
    return g_radius2_ - s;
  }
  void g_derivatives(const Vec& y) {
    const double room = g_room(y);
    for (int i = 0; i < n(); ++i) {
      if (!vars_[i].in_g) continue;
      const double gi = 2.0 * gnorm_[i] * y[i] / room;
      g_[i] += gi;
      H_(i, i) += 2.0 * gnorm_[i] / room;
      for (int j = 0; j < n(); ++j)
        if (vars_[j].in_g) H_(i, j) += gi * 2.0 * gnorm_[j] * y[j] / room;
    }
  }

  // lambda_max(A, D) at the point of the last build(): the square of the bound.
  double generalised_lambda() {
    Eigen::LLT<CMat> llt(D_);
    if (llt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
    const CMat Li = llt.matrixL().solve(CMat::Identity(S_, S_));
    eig_.compute(Li * A_ * Li.adjoint(), Eigen::EigenvaluesOnly);
    return eig_.info() == Eigen::Success ? eig_.eigenvalues()[S_ - 1] : std::numeric_limits<double>::infinity();
  }

  const Vec& g() const { return g_; }
  // The variables of Hermitian D, G (each variable's E_i is orthogonal to the others': y_i =
  // <E_i, X> / <E_i, E_i>).
  Vec coordinates(const CMat& D, const CMat& G) const {
    Vec y(n());
    for (int i = 0; i < n(); ++i) {
      const CMat& X = vars_[i].in_g ? G : D;
      cd num = 0.0;
      double den = 0.0;
      for (const Term& t : vars_[i].terms) {
        num += std::conj(t.c) * X(t.a, t.b);
        den += std::norm(t.c);
      }
      y[i] = num.real() / den;
    }
    return y;
  }
  const Eigen::MatrixXd& H() const { return H_; }
  const CMat& D() const { return D_; }
  const CMat& G() const { return G_; }

 private:
  // w log det of a Hermitian X subtracted from v (its Cholesky factor kept); false if X is not PD.
  bool logdet(const CMat& X, CMat& L, double& v, double w) {
    llt_.compute(X);
    if (llt_.info() != Eigen::Success) return false;
    L = llt_.matrixL();
    double s = 0.0;
    for (int a = 0; a < L.rows(); ++a) {
      const double d = L(a, a).real();
      if (!(d > 0) || !std::isfinite(d)) return false;
      s += std::log(d);
    }
    v -= 2.0 * w * s;
    return true;
  }

  // Xinv = L^-1 of a lower-triangular L.
  void inverse_lower(const CMat& L, CMat& Xinv) const {
    Xinv.setIdentity(S_, S_);
    L.triangularView<Eigen::Lower>().solveInPlace(Xinv);
  }

  // X += c u v^H, written out (a temporary per rank-one product cost more than the arithmetic).
  void outer(CMat& X, cd c, const cd* u, const cd* v) const {
    cd* x = X.data();
    for (int b = 0; b < S_; ++b) {
      const cd cv = c * std::conj(v[b]);
      for (int a = 0; a < S_; ++a) x[b * S_ + a] += u[a] * cv;
    }
  }

  // Column i of the real Gram factor: the upper triangle of the Hermitian X (off-diagonal
  // entries times sqrt 2, real and imaginary parts), so that Phi^T Phi = sum tr(Xt_i Xt_j).
  void put(const CMat& X, double w, int i) {
    int r = 0;
    const double s2 = std::sqrt(2.0) * w;
    for (int a = 0; a < S_; ++a) {
      Phi_(r++, i) = w * X(a, a).real();
      for (int c = a + 1; c < S_; ++c) {
        Phi_(r++, i) = s2 * X(a, c).real();
        Phi_(r++, i) = s2 * X(a, c).imag();
      }
    }
  }

  CMat M_, MH_, D_, G_, A_, GM_, LF_, LD_, LR_, P_, N_, X_;
  struct DBlock {
    int s, k;
    std::vector<int> vars;  // the block's variables in D
  };
  std::vector<DBlock> dblocks_;
  std::vector<double> gnorm_;  // <E_i, E_i>
  double g_radius2_ = 1e8;
  CMat Q_, R_, Xb_;
  Eigen::MatrixXd Pb_;
  Eigen::LLT<CMat> llt_;
  std::vector<Var> vars_;
  int S_;
  double q_;
  Eigen::MatrixXd Phi_, H_;
  Vec g_;
  Eigen::SelfAdjointEigenSolver<CMat> eig_;
};

// mu_upper.hpp's parameters of (D, G): T = chol(D)^H = diag(e^s) C per block, Ghat = T^-H G T^-1.
Vec to_parameters(const CMat& D, const CMat& G, const std::vector<Block>& blocks) {
  const int S = static_cast<int>(D.rows());
  Vec x = Vec::Zero(parameter_count(blocks));
  CMat T = CMat::Zero(S, S);
  int i0 = 0;
  for (const Block& b : blocks) {
    const int s = b.start, k = b.size;
    if (b.kind == BlockKind::Full) {
      const double d = D(s, s).real();
      x[i0++] = 0.5 * std::log(d);
      T.block(s, s, k, k) = std::sqrt(d) * CMat::Identity(k, k);
      continue;
    }
    const CMat Db = D.block(s, s, k, k);
    const CMat Rb = Eigen::LLT<CMat>(Db).matrixU();  // D = R^H R, R upper with a positive diagonal
    T.block(s, s, k, k) = Rb;
    const int m = k * (k - 1) / 2;
    int t = 0;
    for (int a = 0; a < k; ++a) {
      const double r = Rb(a, a).real();
      x[i0 + a] = std::log(r);
      for (int c = a + 1; c < k; ++c, ++t) {
        const cd v = Rb(a, c) / r;  // C = diag(1/r) R: unit upper triangular
        x[i0 + k + t] = v.real();
        x[i0 + k + m + t] = v.imag();
      }
    }
    i0 += k * k;
  }
  const CMat Ti = T.triangularView<Eigen::Upper>().solve(CMat::Identity(S, S));
  const CMat Gh = Ti.adjoint() * G * Ti;
  for (const Block& b : blocks) {
    if (b.kind != BlockKind::Real) continue;
    const int s = b.start, k = b.size, m = k * (k - 1) / 2;
    int t = 0;
    for (int a = 0; a < k; ++a) {
      x[i0 + a] = Gh(s + a, s + a).real();
      for (int c = a + 1; c < k; ++c, ++t) {
        x[i0 + k + t] = Gh(s + a, s + c).real();
        x[i0 + k + m + t] = Gh(s + a, s + c).imag();
      }
    }
    i0 += k * k;
  }
  return x;
}
}  // namespace

LmiResult minimise_upper_lmi(const CMat& M, const std::vector<Block>& blocks, const Vec& x0, const LmiOptions& o) {
  DGObjective check(M, blocks);  // (validates the blocks)
  Centres c(M, blocks, o.weight, o.g_radius);
  const int n = c.n(), S = static_cast<int>(M.rows());
  Vec y = Vec::Zero(n), dy(n);
  Eigen::MatrixXd H(n, n);
  Eigen::LLT<Eigen::MatrixXd> llt(n);
  LmiResult res{std::numeric_limits<double>::infinity(), x0, 0, false, false};
  CMat D0, G0;
  if (x0.size() != n || !check.scalings(x0, D0, G0)) return res;
  const double top = Eigen::SelfAdjointEigenSolver<CMat>(D0, Eigen::EigenvaluesOnly).eigenvalues()[S - 1];
  if (!(top > 0) || !std::isfinite(top)) return res;
  y = c.coordinates(D0 / (2.0 * top), G0 / (2.0 * top));  // (the bound is homogeneous in (D, G))
  if (!(c.g_room(y) > 0)) y = c.coordinates(D0 / (2.0 * top), 0.0 * G0);  // (a start with G beyond the radius)
  c.build(y);
  double lam = c.generalised_lambda();
  if (!(lam > 0) || !std::isfinite(lam)) return res;
  Vec best_y = y;
  double best = lam, t = lam * 1.01, t_prev = 0.0;
  Vec y_prev = y;
  bool have_prev = false;
  int newton = 0;
  while (newton < o.max_newton) {
    double f = c.barrier(y, t);
    if (!std::isfinite(f)) break;
    for (int it = 0; it < 50 && newton < o.max_newton; ++it) {  // centring: damped Newton
      c.derivatives(t, y);
      H = c.H();
      H.diagonal().array() += 1e-13 * H.trace() / n + 1e-300;  // (directions G does not act on)
      llt.compute(H);  // (a Gram matrix plus a ridge: positive definite, bar rounding)
      if (llt.info() == Eigen::Success) {
        dy = -llt.solve(c.g());
      } else {
        dy = -Eigen::LDLT<Eigen::MatrixXd>(H).solve(c.g());
      }
      ++newton;
      const double dec2 = -c.g().dot(dy);
      if (!(dec2 >= 0) || !std::isfinite(dec2)) break;
      if (dec2 < o.centring * o.weight) break;  // centred enough for the method of centres
      double a = 1.0, fa = std::numeric_limits<double>::infinity();
      for (; a > 1e-10; a *= 0.5) {  // backtracking: stay inside the domain, Armijo decrease
        fa = c.barrier(y + a * dy, t);
        if (std::isfinite(fa) && fa <= f - 0.25 * a * dec2) break;
      }
      if (!(a > 1e-10)) break;
      y += a * dy;
      f = fa;
    }
    c.build(y);
    lam = c.generalised_lambda();
    if (!std::isfinite(lam)) break;
    if (lam < best) {
      best = lam;
      best_y = y;
    }
    if (lam < o.stop_below) {
      res.stopped = true;
      break;
    }
    // at the centre of {lambda < t} the gap t - lambda shrinks with t - lambda* (roughly by the
    // weighted barrier's share w / (w S + 2 S)): a small gap means t is near the optimum.  (A
    // stopping rule, not a proof: the caller compares with the BFGS bound where it matters.)
    if ((t - lam) * S / o.weight <= o.rtol * lam) {
      res.converged = true;
      break;
    }
    if (!(lam < t)) break;  // (not inside: a numerical failure; keep the best so far)
    const double t_next = lam + o.theta * (t - lam);
    // predictor: the next centre extrapolated along the central path from the last two, kept
    // only where the barrier at t_next is lower there than at this centre
    if (have_prev) {
      const Vec yp = y + (y - y_prev) * ((t_next - t) / (t - t_prev));
      const double fp = c.barrier(yp, t_next);
      if (std::isfinite(fp) && fp < c.barrier(y, t_next)) {
        y_prev = y;
        y = yp;
      } else {
        y_prev = y;
      }
    } else {
      y_prev = y;
    }
    have_prev = true;
    t_prev = t;
    t = t_next;
  }
  c.build(best_y);
  res.x = to_parameters(c.D(), c.G(), blocks);
  res.value = check.value(res.x);
  res.newton = newton;
  return res;
}

}  // namespace qcar::mu
