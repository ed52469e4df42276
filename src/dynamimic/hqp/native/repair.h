// Part of the compiled cascade (cascade.cpp): daqp's answer repaired at a degenerate vertex.
#pragma once

#include "daqp_qp.h"

namespace {

// ---------------------------------------------------------------------------------------------------
// Degenerate vertices: daqp's answer repaired
//
// At a vertex where more rows are active than there are free variables, and the active rows are nearly
// dependent (05_02's single-support posture level: force, joint-limit and torque-limit rows, multipliers
// of 1e9), daqp's LDL of its working set loses the digits: it returns "optimal" answers that break held
// rows by 1e-7 to 1e-2, or calls a problem infeasible that z = 0 satisfies. A primal active-set method
// that keeps its working set's rows independent (a pivoted QR, so the dependent rows of the vertex never
// enter) finishes the job, started from daqp's working set or from a feasible point.

struct Bound {
    int row;
    bool upper;
};

constexpr double DEPENDENT_TOL = 1e-10;   // a row within this (relative) of the span of the working set's

// The working set W's rows M_W (independent) and the least-norm u with M_W u = b_W, u = M_Wᵀ ν.
class WorkingSet {
  public:
    WorkingSet(const RowMat& M, const Vec& lo, const Vec& hi, const std::vector<Bound>& W)
        : k_(static_cast<int>(W.size())) {
        const int k = k_;
        Mat MWt(M.cols(), k);
        Vec b(k);
        for (int j = 0; j < k; ++j) {
            MWt.col(j) = M.row(W[j].row).transpose();
            b[j] = W[j].upper ? hi[W[j].row] : lo[W[j].row];
        }
        qr_.compute(MWt);
        Vec y = qr_.matrixQR().topLeftCorner(k, k).template triangularView<Eigen::Upper>().transpose().solve(b);
        Vec padded = Vec::Zero(M.cols());
        padded.head(k) = y;
        u = qr_.householderQ() * padded;
        nu = qr_.matrixQR().topLeftCorner(k, k).template triangularView<Eigen::Upper>().solve(y);
    }
    // m within DEPENDENT_TOL (relative) of the span of W's rows
    bool dependent(const Eigen::Ref<const Eigen::RowVectorXd>& m) const {
        if (k_ == 0) return false;
        Vec c = qr_.householderQ().transpose() * m.transpose();
        return c.tail(c.size() - k_).norm() <= DEPENDENT_TOL * m.norm();
    }
    Vec u, nu;

  private:
    int k_;   // rows in W
    Eigen::HouseholderQR<Mat> qr_;
};

// An independent subset of W's rows (those the pivoted QR of M_Wᵀ ranks first).
std::vector<Bound> independent(const RowMat& M, const std::vector<Bound>& W) {
    if (W.empty()) return W;
    Mat MWt(M.cols(), W.size());
    for (size_t j = 0; j < W.size(); ++j) MWt.col(j) = M.row(W[j].row).transpose();
    Eigen::ColPivHouseholderQR<Mat> qr(MWt);
    qr.setThreshold(DEPENDENT_TOL);
    std::vector<Bound> kept;
    for (int j = 0; j < qr.rank(); ++j) kept.push_back(W[qr.colsPermutation().indices()[j]]);
    return kept;
}

// min ½‖u‖² s.t. lo <= M u <= hi from a point u that meets every row and a working set W of rows at their
// bound there; nullopt after an iteration limit.
std::optional<Vec> primal_active_set(const RowMat& M, const Vec& lo, const Vec& hi, Vec u, std::vector<Bound> W) {
    const int m = static_cast<int>(M.rows());
    W = independent(M, W);
    std::vector<char> working(m, 0);
    for (const Bound& b : W) working[b.row] = 1;
    for (int iteration = 0; iteration < 4 * (m + static_cast<int>(M.cols())); ++iteration) {
        WorkingSet s(M, lo, hi, W);
        Vec d = s.u - u;
        if (d.norm() <= 1e-12 * (1.0 + u.norm())) {
            // Optimal on W; optimal where every inequality's multiplier has its sign (ν >= 0 at a lower
            // bound, <= 0 at an upper one), else the most wrong row leaves W.
            const double floor = 1e-12 * std::max(1.0, s.nu.size() ? s.nu.cwiseAbs().maxCoeff() : 0.0);
            int leave = -1;
            double worst = floor;
            for (int j = 0; j < static_cast<int>(W.size()); ++j) {
                if (lo[W[j].row] == hi[W[j].row]) continue;
                const double wrong = W[j].upper ? s.nu[j] : -s.nu[j];
                if (wrong > worst) {
                    worst = wrong;
                    leave = j;
                }
            }
            if (leave < 0) return s.u;
            working[W[leave].row] = 0;
            W.erase(W.begin() + leave);
            continue;
        }
        // Step toward the working-set solution until a row outside W reaches its bound; a row dependent
        // on W's cannot (M_i d = 0 but for round-off) and would make W's multipliers ambiguous.
        Vec Mu = M * u, Md = M * d;
        double step = 1.0;
        int blocking = -1;
        bool upper = false;
        for (int i = 0; i < m; ++i) {
            if (working[i] || Md[i] == 0.0) continue;
            const bool up = Md[i] > 0.0;
            const double room = std::max(0.0, ((up ? hi[i] : lo[i]) - Mu[i]) / Md[i]);
            if (room < step && !s.dependent(M.row(i))) {
                step = room;
                blocking = i;
                upper = up;
            }
        }
        u += step * d;
        if (blocking >= 0) {
            working[blocking] = 1;
            W.push_back({blocking, upper});
        }
    }
    return std::nullopt;
}

// min ½‖u‖² s.t. lo <= M u <= hi where daqp failed: from the rows its multipliers mark active (lam, where
// daqp returned an answer) when their solution meets every row, else from `feasible`.
std::optional<Vec> repaired_least_distance(const RowMat& M, const Vec& lo, const Vec& hi, const Vec* lam,
                                           const Vec& feasible) {
    std::vector<Bound> equalities;
    for (int i = 0; i < M.rows(); ++i)
        if (lo[i] == hi[i]) equalities.push_back({i, false});
    if (lam) {
        std::vector<Bound> W = equalities;
        for (int i = 0; i < M.rows(); ++i)
            if ((*lam)[i] != 0.0 && lo[i] != hi[i]) W.push_back({i, (*lam)[i] > 0.0});
        W = independent(M, W);
        Vec u = WorkingSet(M, lo, hi, W).u;
        if (within(M * u, lo, hi, FEASIBILITY_TOL))
            if (auto answer = primal_active_set(M, lo, hi, u, W)) return answer;
    }
    return primal_active_set(M, lo, hi, feasible, equalities);
}

std::vector<int> equality_sense(const Vec& lo, const Vec& hi) {
    std::vector<int> sense(lo.size());
    for (int i = 0; i < lo.size(); ++i) sense[i] = lo[i] == hi[i] ? 5 : 0;
    return sense;
}

}  // namespace
