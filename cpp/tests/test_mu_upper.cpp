// The C++ D-G upper-bound optimiser on problems whose mu is known in closed form:
// a full block (mu = sigma_max), one repeated complex scalar (mu = spectral radius, the
// infimum of ||T M T^-1||), complex scalars on a rank-one matrix (mu = sum |u_i||v_i|),
// real scalars (mu = |m| for a real m, 0 for a non-real one); plus the analytic gradient
// against central differences on a mixed structure.
#include <Eigen/Eigenvalues>
#include <random>

#include "check.hpp"
#include "mu_cases.hpp"
#include "qcar/mu_upper.hpp"

using namespace qcar::mu;

namespace {
using qcar_test::random_matrix;

double mu_bound(const CMat& M, const std::vector<Block>& b, UpperOptions o = {}) {
  const Vec x0 = Vec::Zero(parameter_count(b));
  return std::sqrt(std::max(minimise_upper(M, b, x0, o).value, 0.0));
}
}  // namespace

int main() {
  std::mt19937 rng(7);
  {  // one full block: the unscaled bound is already sigma_max
    const CMat M = random_matrix(4, rng);
    const double smax = Eigen::JacobiSVD<CMat>(M).singularValues()[0];
    const double mu = mu_bound(M, {{BlockKind::Full, 0, 4}});
    CHECK(std::abs(mu - smax) <= 1e-10 * smax, "full block: %.15g vs sigma_max %.15g", mu, smax);
  }
  for (int trial = 0; trial < 3; ++trial) {  // one repeated complex scalar: spectral radius
    const CMat M = random_matrix(3, rng);
    const double rho = Eigen::ComplexEigenSolver<CMat>(M).eigenvalues().cwiseAbs().maxCoeff();
    const double mu = mu_bound(M, {{BlockKind::Complex, 0, 3}});
    CHECK(mu >= rho * (1 - 1e-9) && mu <= rho * (1 + 2e-3), "repeated scalar: %.10g vs rho %.10g", mu, rho);
  }
  {  // rank one, four complex scalars: mu = sum |u_i| |v_i| and the D bound attains it
    const qcar_test::RankOne c = qcar_test::rank_one(rng);
    const double mu = mu_bound(c.M, c.blocks), exact = c.mu;
    CHECK(mu >= exact * (1 - 1e-9) && mu <= exact * (1 + 2e-3), "rank one: %.10g vs %.10g", mu, exact);
  }
  {  // real scalars: a real 1x1 m has mu = |m|; a non-real one has mu = 0 (G drives the bound below 0)
    CMat M(1, 1);
    M(0, 0) = cd(-2.0, 0.0);
    const double mu = mu_bound(M, {{BlockKind::Real, 0, 1}});
    CHECK(std::abs(mu - 2.0) <= 1e-9, "real scalar: %.15g", mu);
    M(0, 0) = cd(1.0, 1.0);
    const Vec x0 = Vec::Zero(2);
    const UpperResult r = minimise_upper(M, {{BlockKind::Real, 0, 1}}, x0, UpperOptions{});
    CHECK(r.stopped && r.value < 0, "non-real scalar: lambda_max %.3g stopped %d", r.value, int(r.stopped));
    // nearly real: lambda_max(g) = |m|^2 - 2 g Im m, below 0 only for g > 5e8 (a real-mu
    // problem at w ~ 1e-9), in few iterations (a screening run)
    M(0, 0) = cd(1.0, 1e-9);
    UpperOptions few;
    few.maxiter = 40;
    const UpperResult s = minimise_upper(M, {{BlockKind::Real, 0, 1}}, x0, few);
    CHECK(s.stopped && s.value < 0, "nearly real scalar: lambda_max %.3g stopped %d", s.value, int(s.stopped));
  }
  {  // gradient of the soft-max against central differences: repeated real x3, complex x2, full 2x2
    const std::vector<Block> b{{BlockKind::Real, 0, 3}, {BlockKind::Complex, 3, 2}, {BlockKind::Full, 5, 2}};
    const CMat M = random_matrix(7, rng);
    DGObjective p(M, b);
    std::normal_distribution<double> N(0.0, 0.3);
    Vec x(p.n());
    for (int i = 0; i < p.n(); ++i) x[i] = N(rng);
    Vec g, gd;
    double lmax;
    const double tau = 0.5;
    p.soft(x, tau, g, lmax);
    double worst = 0;
    for (int i = 0; i < p.n(); ++i) {
      Vec xp = x, xm = x;
      const double h = 1e-6;
      xp[i] += h;
      xm[i] -= h;
      const double fd = (p.soft(xp, tau, gd, lmax) - p.soft(xm, tau, gd, lmax)) / (2 * h);
      worst = std::max(worst, std::abs(fd - g[i]) / (1 + std::abs(g[i])));
    }
    CHECK(worst < 1e-6, "gradient vs central differences: worst relative error %.3g", worst);
  }
  {  // the frame rotation is a similarity on the repeated block: the spectrum is unchanged
    const CMat M = random_matrix(5, rng);
    const CMat R = frame_rotation(M, {{BlockKind::Real, 0, 3}}, 30, 1e-3, 3.0);
    const CMat Mt = R * M * R.inverse();
    const double r0 = Eigen::ComplexEigenSolver<CMat>(M).eigenvalues().cwiseAbs().maxCoeff();
    const double r1 = Eigen::ComplexEigenSolver<CMat>(Mt).eigenvalues().cwiseAbs().maxCoeff();
    CHECK(std::abs(r0 - r1) <= 1e-10 * r0, "frame rotation changed the spectral radius: %.15g vs %.15g", r0, r1);
    CHECK((R.block(3, 0, 2, 3).norm() + R.block(0, 3, 3, 2).norm()) == 0.0, "frame rotation left its block");
  }
  return qcar_test::report("test_mu_upper");
}
