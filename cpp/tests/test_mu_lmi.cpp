// The D-G LMI solver (method of centres, mu_lmi.cpp) on problems whose mu is known in closed
// form (a full block: sigma_max; one repeated complex scalar: the spectral radius; complex
// scalars on a rank-one matrix: sum |u_i||v_i|; a real scalar: |m|), and on random mixed
// structures against the BFGS optimiser of the same bound, which it must not lose to by more than
// its stopping tolerance (rtol = 1e-4 on lambda, the bound's square): the LMI optimum is the
// infimum that BFGS approaches.
#include <Eigen/Eigenvalues>
#include <random>

#include "check.hpp"
#include "mu_cases.hpp"
#include "qcar/mu_lmi.hpp"

using namespace qcar::mu;

namespace {
using qcar_test::random_matrix;

// The solver's bound on mu of M / sigma_max(M), times sigma_max (it expects a normalised M).
LmiResult solve(const CMat& M, const std::vector<Block>& b, double& mu) {
  const double s = Eigen::JacobiSVD<CMat>(M).singularValues()[0];
  LmiResult r = minimise_upper_lmi(M / s, b, Vec::Zero(parameter_count(b)), LmiOptions{});
  mu = std::sqrt(std::max(r.value, 0.0)) * s;
  return r;
}
}  // namespace

int main() {
  std::mt19937 rng(11);
  {  // one full block: D = d I leaves nothing to optimise, the bound is sigma_max
    const CMat M = random_matrix(4, rng);
    const double smax = Eigen::JacobiSVD<CMat>(M).singularValues()[0];
    double mu;
    const LmiResult r = solve(M, {{BlockKind::Full, 0, 4}}, mu);
    CHECK(r.converged && std::abs(mu - smax) <= 1e-9 * smax, "full block: %.15g vs sigma_max %.15g", mu, smax);
  }
  for (int trial = 0; trial < 3; ++trial) {  // one repeated complex scalar: the spectral radius
    const CMat M = random_matrix(3, rng);
    const double rho = Eigen::ComplexEigenSolver<CMat>(M).eigenvalues().cwiseAbs().maxCoeff();
    double mu;
    const LmiResult r = solve(M, {{BlockKind::Complex, 0, 3}}, mu);
    CHECK(r.converged && mu >= rho * (1 - 1e-9) && mu <= rho * (1 + 1e-3), "repeated scalar: %.10g vs rho %.10g", mu,
          rho);
  }
  {  // rank one, four complex scalars: mu = sum |u_i| |v_i|, which the D bound attains
    const qcar_test::RankOne c = qcar_test::rank_one(rng);
    double mu;
    const LmiResult r = solve(c.M, c.blocks, mu);
    const double exact = c.mu;
    CHECK(r.converged && mu >= exact * (1 - 1e-9) && mu <= exact * (1 + 1e-3), "rank one: %.10g vs %.10g", mu, exact);
  }
  {  // a real scalar: mu = |m| (G acts on nothing: j(g m - m g) = 0)
    CMat M(1, 1);
    M(0, 0) = cd(-2.0, 0.0);
    double mu;
    const LmiResult r = minimise_upper_lmi(M / 2.0, {{BlockKind::Real, 0, 1}}, Vec::Zero(2), LmiOptions{});
    mu = 2.0 * std::sqrt(r.value);
    CHECK(r.converged && std::abs(mu - 2.0) <= 1e-9, "real scalar: %.15g", mu);
  }
  // random mixed structures: converged, and not above BFGS's bound beyond 2 rtol (the same objective)
  const std::vector<std::vector<Block>> structures{
      {{BlockKind::Real, 0, 4}, {BlockKind::Full, 4, 1}},  // the rig's: delta_TP x4 and the input
      {{BlockKind::Real, 0, 2}, {BlockKind::Complex, 2, 1}, {BlockKind::Real, 3, 1}},
      {{BlockKind::Complex, 0, 3}, {BlockKind::Full, 3, 2}},
      {{BlockKind::Real, 0, 1}, {BlockKind::Real, 1, 1}, {BlockKind::Real, 2, 1}, {BlockKind::Complex, 3, 1}},
  };
  for (const auto& b : structures) {
    const int S = b.back().start + b.back().size;
    for (int trial = 0; trial < 3; ++trial) {
      CMat M = random_matrix(S, rng);
      M /= Eigen::JacobiSVD<CMat>(M).singularValues()[0];
      const Vec x0 = Vec::Zero(parameter_count(b));
      const UpperResult q = minimise_upper(M, b, x0, UpperOptions{});
      const LmiResult r = minimise_upper_lmi(M, b, x0, LmiOptions{});
      const LmiResult w = minimise_upper_lmi(M, b, q.x, LmiOptions{});  // from BFGS's point
      DGObjective check(M, b);
      CHECK(r.converged && r.value <= q.value * (1 + 2e-4), "S=%d trial %d: LMI %.10g above BFGS %.10g (converged %d)",
            S, trial, r.value, q.value, int(r.converged));
      CHECK(w.converged && std::abs(w.value - r.value) <= 3e-4 * r.value, "S=%d: from BFGS's start %.10g vs %.10g", S,
            w.value, r.value);
      CHECK(check.value(r.x) == r.value, "the value is lambda_max at the returned parameters");
    }
  }
  return qcar_test::report("test_mu_lmi");
}
