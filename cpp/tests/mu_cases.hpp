// Shared by the mu ctests (test_mu_upper, test_mu_lmi): random complex test matrices and the
// rank-one case with a closed-form mu.
#pragma once
#include <random>

#include "qcar/mu_upper.hpp"

namespace qcar_test {
inline qcar::mu::CMat random_matrix(int n, std::mt19937& rng) {
  std::normal_distribution<double> N(0.0, 1.0);
  qcar::mu::CMat M(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) M(i, j) = qcar::mu::cd(N(rng), N(rng));
  return M;
}

// A rank-one M = u v^H with four complex scalar blocks: mu = sum |u_i| |v_i| (the D bound attains it).
struct RankOne {
  qcar::mu::CMat M;
  std::vector<qcar::mu::Block> blocks;
  double mu = 0.0;
};
inline RankOne rank_one(std::mt19937& rng) {
  RankOne c;
  const Eigen::VectorXcd u = random_matrix(4, rng).col(0), v = random_matrix(4, rng).col(1);
  c.M = u * v.adjoint();
  for (int i = 0; i < 4; ++i) {
    c.mu += std::abs(u[i]) * std::abs(v[i]);
    c.blocks.push_back({qcar::mu::BlockKind::Complex, i, 1});
  }
  return c;
}
}  // namespace qcar_test
