// The D-G upper bound on mixed mu (issue 11): the inner optimisation loop in C++.
//
// The same problem, parametrisation and soft-max objective as python/qcar/robust/mu/upper.py
// (_Upper, _upper_one): minimise lambda_max(Mh^H Mh + j(G Mh - Mh^H G)), Mh = T M T^-1, over
// block-diagonal T commuting with the structure and Hermitian G on the real blocks.  Python
// keeps everything around it (the frame, the certificate check): it recomputes lambda_max at
// the returned parameters itself, so an error here can only make a bound looser, never unsound.
#pragma once
#include <Eigen/Dense>
#include <complex>
#include <vector>

namespace qcar::mu {

using cd = std::complex<double>;
using CMat = Eigen::MatrixXcd;
using Vec = Eigen::VectorXd;

enum class BlockKind { Real = 0, Complex = 1, Full = 2 };

// One block of the padded square problem: its kind, first slot and size.
struct Block {
  BlockKind kind;
  int start;
  int size;
};

// Parameters, in this order (as upper.py's _Upper): for each block, a full one's log-scale
// (T_i = e^x I) or a repeated one's k log-scales s and k(k-1)/2 complex entries of the unit
// upper-triangular C (T_i = diag(e^s) C: real parts, then imaginary parts, row-major upper
// triangle); then, for each real block, the k diagonal entries and k(k-1)/2 complex
// upper-triangle entries of the Hermitian G_i.
int parameter_count(const std::vector<Block>& blocks);

class DGObjective {
 public:
  DGObjective(const CMat& M, std::vector<Block> blocks);
  int n() const { return n_; }
  // lambda_max of the scaled Hermitian matrix (+inf where it is not finite).
  double value(const Vec& x);
  // The scalings at x: D = T^H T and G = T^H Ghat T (false if not finite).
  bool scalings(const Vec& x, CMat& D, CMat& G);
  // Soft-max tau log sum exp(lambda_i / tau) >= lambda_max and its gradient; lmax gets lambda_max.
  double soft(const Vec& x, double tau, Vec& grad, double& lmax);
  long evaluations() const { return evals_; }

 private:
  bool build(const Vec& x);  // T, Ti, G, Mh and H at x; false if not finite
  void unit_upper(const Vec& x, int i0, int k, CMat& C) const;  // a repeated block's C
  CMat M_, T_, Ti_, G_, Mh_, H_;
  CMat GM_, W_, E_, TiE_, K_, F_, C_, Ci_;  // scratch (the matrices are small: no allocations per call)
  std::vector<Block> blocks_;
  std::vector<int> t0_, g0_;  // first parameter of each block's T and (real blocks) G
  int S_, n_;
  long evals_ = 0;
  Eigen::SelfAdjointEigenSolver<CMat> eig_;
};

struct UpperOptions {
  int maxiter = 300;                      // iterations per soft-max stage
  std::vector<double> taus{1e-2, 1e-3, 1e-4};  // soft-max widths relative to the starting value
  double stop_below = 0.0;                // stop as soon as lambda_max < this (a target reached)
  int dense_max = 200;                    // dense BFGS up to this many parameters, L-BFGS beyond
  int lbfgs_memory = 10;
  int stall_window = 20;                  // stop a stage that gained < stall_rtol over this many iterations
  double stall_rtol = 1e-5;
  double gtol = 1e-10;                    // gradient (inf-norm, of the scaled objective) tolerance
};

struct UpperResult {
  double value;     // lambda_max at x (the square of the bound on mu)
  Vec x;
  long evaluations; // objective + gradient evaluations
  bool stopped;     // stop_below was reached
};

// Minimise lambda_max from x0 by (L-)BFGS on soft-max stages of shrinking width.
UpperResult minimise_upper(const CMat& M, const std::vector<Block>& blocks, const Vec& x0, const UpperOptions& o);

// block_frame's full scaling of the repeated blocks (upper.py, _frame_rotation): block-diagonal
// R (identity outside the blocks) from Frobenius-balancing sweeps; `step` caps each sweep's
// log-change.  Mt is the Osborne-balanced matrix (normalised).
CMat frame_rotation(const CMat& Mt, const std::vector<Block>& repeated, int sweeps, double tol, double step);

// upper.py's osborne on a stack: log-scales (one row per matrix) balancing |M|^2 with one scale
// per group (a full block's indices form one group, each index of a repeated block its own),
// mean zero, clipped to +-30; sweeps until the whole stack has converged, as the numpy version.
Eigen::MatrixXd osborne(const std::vector<CMat>& Ms, const std::vector<std::vector<int>>& groups, int sweeps);

}  // namespace qcar::mu
