// The compiled cascade's shared definitions: types, tolerances, timing (cascade.cpp is the method).
#pragma once

#include <dlfcn.h>
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "daqp_abi.h"

namespace py = pybind11;
using Mat = Eigen::MatrixXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Vec = Eigen::VectorXd;
using Mask = std::vector<bool>;

namespace {

// Rows whose violation is below this (in the units of the row, relative: times 1 + |A x|) hold.
constexpr double FEASIBILITY_TOL = 1e-9;
// A row violated by more than this at a level's optimum is fixed at its value for the levels below; a
// smaller violation is QP round-off on an active row, which stays an inequality (levels.py's
// Level.rows_to_fix, which the reference cascade uses, has the same rule).
constexpr double VIOLATED_TOL = 1e-6;
constexpr double ACTIVE_TOL = 1e-7;   // screening: a row within this (relative) of a bound is kept next time
constexpr double RANK_TOL = 1e-9;     // the pivoted R's diagonal above this · max(1, |R_00|)
constexpr double INDEPENDENT_TOL = 1e-6;   // DampedLeastSquares::independent_columns: σ_min over √m max(1, ‖C‖_F)
constexpr double EPS_Z = 1e-8;        // the QPs' proximal term ε‖z‖² (slacks have unit weight)
constexpr double EPS_LADDER[] = {EPS_Z, 1e-6, 1e-4};   // retried on a solver failure
// (ε, daqp's primal tolerance) for the slack QP of a level: the ε ladder, then a looser tolerance inside
// daqp (the answer is still checked to 1e-7 by `within`). Where the first rung fails, its QP is repaired
// (repaired_level_qp) before the later rungs are tried: at a degenerate vertex (05_02's single-support
// posture level: 12 force bounds active on 10 free variables, of rank 9) daqp calls the QP infeasible
// whatever ε (the looser tolerance solved 22 of 40 such captured QPs, before the repair existed).
constexpr double QP_LADDER[][2] = {{EPS_Z, 1e-10}, {1e-6, 1e-10}, {1e-4, 1e-10}, {EPS_Z, 1e-6}};
constexpr double BIG = 1e30;          // daqp's infinity
constexpr int FALLBACK = 100;         // exit code marking a level solved by a fallback (w eliminated, or PIQP)

daqp_quadprog_fn daqp_quadprog = nullptr;
daqp_default_settings_fn daqp_default_settings = nullptr;

// Seconds spent in daqp and in the factorisations (QR, Cholesky, reflectors), for bench/step.py; and per
// level of the last solve (summed over its screening rounds) with its least-norm step, which bench/step.py
// reads after each control step's solve (last_level_times) to say which levels the HQP's time goes to.
struct Timing {
    double daqp = 0.0, factorisations = 0.0;
    long iterations = 0;   // daqp's, summed (a solve reports its own: Result::count)
    long guessed = 0;      // QPs answered by their warm start's working set (guessed_answer), summed
    std::vector<double> levels;   // the last solve's, per level (a joint solve's: its first level's)
    double least_norm = 0.0;      // the last solve's
    void start_solve(size_t levels_given) {
        levels.assign(levels_given, 0.0);
        least_norm = 0.0;
    }
} timing;

class Timed {
  public:
    explicit Timed(double& sink) : sink_(sink), start_(std::chrono::steady_clock::now()) {}
    ~Timed() { sink_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); }

  private:
    double& sink_;
    std::chrono::steady_clock::time_point start_;
};

}  // namespace
