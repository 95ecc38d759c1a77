// The D-G upper bound on mixed mu solved as the LMI it is (issue 11, the per-evaluation target):
// a small dedicated barrier solver (method of centres) for the generalised eigenvalue problem
//
//   minimise t  subject to  A(D, G) = M^H D M + j(G M - M^H G) <= t D,  0 < D <= I,
//
// D block-diagonal Hermitian commuting with the structure (d I on a full block), G Hermitian on
// the real blocks.  A and D are linear in (D, G), so Newton's method on the log-det barrier has
// exact, cheap derivatives (no second derivatives of a parametrisation), and its optimum is the
// optimal D-G bound, which the soft-max/BFGS of mu_upper.hpp only approaches.  The result is
// returned in mu_upper.hpp's parameters (T = chol(D), Ghat = T^-H G T^-1), so Python evaluates the
// bound itself at them exactly as for the BFGS result: an error here can only loosen it.
#pragma once
#include "qcar/mu_upper.hpp"

namespace qcar::mu {

struct LmiOptions {
  int max_newton = 600;    // Newton steps in all (over every centring)
  double rtol = 1e-4;      // stop once the centring gap says t is within rtol of the optimum
  double stop_below = 0.0; // stop as soon as the bound's square is below this (a target reached)
  double weight = 10.0;    // weight of the objective LMI's barrier (pulls the centre to the optimum)
  double theta = 0.1;      // after a centring: t <- lambda + theta (t - lambda)
  double g_radius = 1e4;   // ||G||_F < this (D <= I units): a barrier keeps G where it acts
  double centring = 1e-2;  // a centring ends once the squared Newton decrement is below this x weight
};

struct LmiResult {
  double value;    // lambda_max of the scaled matrix at x (DGObjective::value)
  Vec x;           // mu_upper.hpp's parameters
  int newton;      // Newton steps taken
  bool converged;  // the relative gap reached rtol
  bool stopped;    // stop_below was reached
};

// The method of centres on the normalised (sigma_max(M) ~ 1) padded matrix, from the scalings of
// x0 (mu_upper.hpp's parameters, e.g. a few BFGS iterations': far fewer Newton steps than from
// x0 = 0, D = I), scaled into 0 < D <= I/2.
LmiResult minimise_upper_lmi(const CMat& M, const std::vector<Block>& blocks, const Vec& x0, const LmiOptions& o);

}  // namespace qcar::mu
