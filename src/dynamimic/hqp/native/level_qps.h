// Part of the compiled cascade (cascade.cpp): the QPs of one level.
#pragma once

#include "solution_set.h"

namespace {

// ---------------------------------------------------------------------------------------------------
// The QPs of one level

enum class DaqpFault { none = 0, broken_answer = 1, infeasible = 2 };

struct Options {
    bool fallback;
    py::object interior_point;   // PIQP, cascade._interior_point(H, A, lo, hi) -> y or None
    int ldp_min_rows;
    std::vector<int> failing_levels;   // tests: levels whose QPs are made to fail
    DaqpFault daqp_fault;              // tests: what daqp's level QPs are made to do
    WarmStarts* warm = nullptr;        // a WorkingSetSolver's (screened_solve), else none

    // The warm start of a QP of `level` at call `site` over rows with these tags (none without WarmStarts).
    std::optional<Warm> warm_start(int level, int site, const std::vector<long>& tags) const {
        if (!warm) return std::nullopt;
        return Warm{tags, warm->entry(level, site)};
    }
};

// Call sites of daqp with warm starts (WarmStarts' entries)
enum Site { LEAST_DISTANCE = 1, SLACK_QP = 2, CONSTRAINED = 3, LEAST_NORM = 4 };

// The tags of a QP's rows: `first` untagged ones (simple bounds), then a level's rows (`level`, or none),
// then the held rows.
std::vector<long> qp_tags(int first, const Level* level, const std::vector<long>& held) {
    std::vector<long> tags(first, NO_TAG);
    if (level)
        for (int i = 0; i < level->rows(); ++i) tags.push_back(level->tag(i));
    tags.insert(tags.end(), held.begin(), held.end());
    return tags;
}

// daqp on a level's QP. Tests (cascade.SIMULATED_DAQP_FAULT) make it fail as it does at degenerate vertices:
// an answer that breaks rows (NaN here, its multipliers kept) or "infeasible".
int level_daqp(const Options& opt, Mat& H, Vec& f, RowMat& A, Vec& hi, Vec& lo, std::vector<int>& sense,
               double tol, Vec& y, Vec* lam, std::optional<Warm>& warm) {
    int flag = daqp_solve(H, f, A, hi, lo, sense, tol, y, 0, lam, warm ? &*warm : nullptr);
    if (opt.daqp_fault == DaqpFault::broken_answer) y.setConstant(std::nan(""));
    return opt.daqp_fault == DaqpFault::infeasible ? -1 : flag;
}

struct Counters {
    int qp_solves = 0, fallbacks = 0, least_distance = 0, repaired = 0;
    long qp_iterations = 0;   // daqp's
    long qp_guessed = 0;      // QPs answered by their warm start's working set (guessed_answer)
};

// min ½‖C z − d‖² + ½μ‖z‖² (μ > 0) without the held rows: the Cholesky factor R of CᵀC + μI and the
// minimiser z*, from the normal equations (their condition number is at most 1 + ‖C‖²/μ). C's trailing
// all-zero columns (live_columns) make R = [R_a 0; 0 √μ I], factorised on the live block only.
class DampedLeastSquares {
  public:
    DampedLeastSquares(const Mat& C, const Vec& d, double mu) : live_(live_columns(C)), root_mu_(std::sqrt(mu)) {
        Timed timed(timing.factorisations);
        const auto Ca = C.leftCols(live_);
        const Mat G = Ca.transpose() * Ca;
        Mat H = G;
        H.diagonal().array() += mu;
        llt_.compute(H);
        ok = llt_.info() == Eigen::Success;
        if (ok) {
            z_star = Vec::Zero(C.cols());
            z_star.head(live_) = llt_.solve(Ca.transpose() * d);
        }
        independent_columns = ok && Ca.rows() >= live_ && independent(G, Ca.rows(), Ca.norm());
    }
    bool ok;
    Vec z_star;
    // C's live columns are independent, with a margin that Nullspace's pivoted QR would see too: the
    // level then fixes every live direction, and its nullspace needs no QR (Nullspace::Independent; the
    // demo's and a standing robot's 32-row posture level on 23 live directions: a third of its solve).
    bool independent_columns = false;
    int live() const { return live_; }

    RowMat right_solve(const RowMat& X) const {   // X R⁻¹
        RowMat out(X.rows(), X.cols());
        out.leftCols(live_) = llt_.matrixU().template solve<Eigen::OnTheRight>(X.leftCols(live_));
        out.rightCols(X.cols() - live_) = X.rightCols(X.cols() - live_) / root_mu_;
        return out;
    }
    Vec solve(const Vec& u) const {   // R⁻¹ u
        Vec z(u.size());
        z.head(live_) = llt_.matrixU().solve(u.head(live_));
        z.tail(u.size() - live_) = u.tail(u.size() - live_) / root_mu_;
        return z;
    }
    Vec times(const Vec& z) const {   // R z
        Vec u(z.size());
        u.head(live_) = llt_.matrixU() * z.head(live_);
        u.tail(z.size() - live_) = z.tail(z.size() - live_) * root_mu_;
        return u;
    }

  private:
    // σ_min(C_a) > INDEPENDENT_TOL · √m · max(1, ‖C_a‖_F) (C_a: m × live), from G = C_aᵀC_a = L Lᵀ:
    // σ_min(C_a) = σ_min(L) ≥ 1/‖L⁻¹‖_F. Nullspace's pivoted QR of C_aᵀ keeps rank `live` where every
    // |R_kk| > RANK_TOL · max(1, |R_00|); pivoting makes |R_kk| the largest column norm of the trailing
    // block, so |R_kk| ≥ σ_k/√m ≥ σ_min/√m, and |R_00| ≤ ‖C_a‖_F. The margin of 1e3 over RANK_TOL covers
    // the round-off of forming and factoring G (~(m + live) ε ‖C_a‖_F², against σ_min² ≥ 1e-12 ‖C_a‖_F²).
    static bool independent(const Mat& G, Eigen::Index m, double norm) {
        Eigen::LLT<Mat> llt(G);
        if (llt.info() != Eigen::Success) return false;
        const Mat L_inv = llt.matrixL().solve(Mat::Identity(G.rows(), G.cols()));
        return 1.0 / L_inv.norm() > INDEPENDENT_TOL * std::sqrt(static_cast<double>(m)) * std::max(1.0, norm);
    }
    int live_;
    double root_mu_;
    Eigen::LLT<Mat> llt_;
};

// min ½‖C z − d‖² + ½μ‖z‖² over the held rows (μ > 0) as a least-distance problem: with CᵀC + μI = RᵀR
// and z* the unconstrained minimiser (`unconstrained`, where the level has it already), u = R (z − z*)
// gives daqp H = I and the held rows only.
std::optional<Vec> eliminated_qp(Subspace& space, const Mat& C, const Vec& d, double mu, const Options& opt,
                                 Counters& count, const DampedLeastSquares* unconstrained = nullptr, int level = -1) {
    std::optional<DampedLeastSquares> own;
    if (!unconstrained) unconstrained = &own.emplace(C, d, mu);
    if (!unconstrained->ok) return std::nullopt;
    const DampedLeastSquares& R = *unconstrained;
    const Vec& z_star = R.z_star;
    auto held = space.held_rows();
    const int r = space.free();
    RowMat M;
    {
        Timed timed(timing.factorisations);
        M = R.right_solve(held.A);   // Ch R⁻¹
    }
    Vec shift = held.A * z_star;
    std::vector<int> sense = equality_sense(held.lo, held.hi);
    Vec hi = (held.hi - shift).cwiseMin(BIG), lo = (held.lo - shift).cwiseMax(-BIG);
    Mat I = Mat::Identity(r, r);
    Vec f = Vec::Zero(r), u, lam;
    const std::vector<long> tags = qp_tags(0, nullptr, held.tags);
    std::optional<Warm> warm = level >= 0 ? opt.warm_start(level, LEAST_DISTANCE, tags) : std::nullopt;
    const bool answered = level_daqp(opt, I, f, M, hi, lo, sense, 1e-10, u, &lam, warm) >= 1;
    Vec z = z_star + R.solve(u);
    if (answered && within(held.A * z, held.lo, held.hi)) return z;
    // z = 0 meets every held row: u = −R z*
    auto repaired = repaired_least_distance(M, lo, hi, answered ? &lam : nullptr, -R.times(z_star));
    if (!repaired) return std::nullopt;
    z = z_star + R.solve(*repaired);
    if (!within(held.A * z, held.lo, held.hi)) return std::nullopt;
    ++count.repaired;
    return z;
}

// An equality level's QP with w eliminated, ε ≤ 1e-4 · ‖C‖² (only where the (z, w) QP failed).
std::optional<Vec> equality_level_qp(Subspace& space, const Mat& C, const Vec& d, const Options& opt,
                                     Counters& count) {
    if (!space.has_held()) return std::nullopt;
    const double scale = std::max(1.0, (C.transpose() * C).cwiseAbs().maxCoeff());
    for (double eps : EPS_LADDER)
        if (auto z = eliminated_qp(space, C, d, eps * scale, opt, count)) return z;
    return std::nullopt;
}

std::optional<Vec> interior_point(const Options& opt, const Mat& H, const RowMat& A, const Vec& lo, const Vec& hi) {
    py::object y = opt.interior_point(H, A, lo, hi);
    if (y.is_none()) return std::nullopt;
    return y.cast<Vec>();
}

// The (z, w) QP of level_qp, min ½ ε‖z‖² + ½‖w‖² s.t. lo <= A (z, w) <= hi, repaired at its first
// rung (repaired_least_distance, on u = (√ε z, w)); its feasible point is z = 0 with w the level's
// violation there.
std::optional<Vec> repaired_level_qp(const RowMat& A, const Vec& lo, const Vec& hi, int r, double eps, const Vec* lam) {
    const int m = static_cast<int>(A.cols()) - r;
    Vec scale = Vec::Ones(A.cols());
    scale.head(r).setConstant(1.0 / std::sqrt(eps));
    RowMat M = A * scale.asDiagonal();
    Vec feasible = Vec::Zero(A.cols());
    feasible.tail(m) = -(lo.head(m).cwiseMax(0.0).cwiseMin(hi.head(m)));   // −w in [lo, hi] at z = 0
    auto u = repaired_least_distance(M, lo, hi, lam, feasible);
    if (!u) return std::nullopt;
    Vec y = u->cwiseProduct(scale);
    if (!within(A * y, lo, hi)) return std::nullopt;
    return Vec(y.head(r));
}

struct LevelAnswer {
    std::optional<Vec> z;
    int exitflag;
};

// A damped equality level of ldp_min_rows rows or more: solved as a least-distance problem first.
bool least_distance_level(const Level& level, const Options& opt) {
    return level.all_equality && level.damping > 0.0 && level.rows() >= opt.ldp_min_rows;
}

// The slack QP of one level in (z, w): min ½‖w‖² + ½ε‖z‖² s.t. lb <= A x − w <= ub and the held rows;
// a least_distance_level first as a least-distance problem (from its `unconstrained` minimiser, where
// the cascade has it).
LevelAnswer level_qp(Subspace& space, const Level& level, const Mat& C, const Options& opt, Counters& count,
                     const DampedLeastSquares* unconstrained) {
    const int r = space.free(), m = level.rows();
    Vec Ax0 = level.A * space.x0;
    if (least_distance_level(level, opt)) {
        if (auto z = eliminated_qp(space, C, level.lb - Ax0, level.damping * level.damping, opt, count, unconstrained,
                                   level.index)) {
            ++count.least_distance;
            return {z, 1};
        }
    }
    auto held = space.held_rows();
    const int rows = m + static_cast<int>(held.A.rows()), cols = r + m;
    RowMat Aqp = RowMat::Zero(rows, cols);
    Aqp.topLeftCorner(m, r) = C;
    Aqp.block(0, r, m, m).diagonal().setConstant(-1.0);
    Aqp.bottomLeftCorner(held.A.rows(), r) = held.A;
    Vec lo(rows), hi(rows);
    lo.head(m) = (level.lb - Ax0).cwiseMax(-BIG);
    hi.head(m) = (level.ub - Ax0).cwiseMin(BIG);
    lo.tail(held.A.rows()) = held.lo;
    hi.tail(held.A.rows()) = held.hi;
    std::vector<int> sense = equality_sense(lo, hi);   // reused across the ladder, as daqp leaves it
    Mat H = Mat::Identity(cols, cols);
    Vec f = Vec::Zero(cols), y, lam;
    const std::vector<long> tags = qp_tags(0, &level, held.tags);
    std::optional<Warm> warm = opt.warm_start(level.index, SLACK_QP, tags);
    int exitflag = -1;
    bool first = true;
    for (const auto& [eps, tol] : QP_LADDER) {
        const double weight = std::max(eps, level.damping * level.damping);
        H.diagonal().head(r).setConstant(weight);
        exitflag = level_daqp(opt, H, f, Aqp, hi, lo, sense, tol, y, &lam, warm);
        if (exitflag >= 1 && within(Aqp * y, lo, hi)) return {Vec(y.head(r)), exitflag};
        if (first) {   // the exact QP (the first rung's) where daqp's answer breaks rows or it gave none
            if (auto z = repaired_level_qp(Aqp, lo, hi, r, weight, exitflag >= 1 ? &lam : nullptr)) {
                ++count.repaired;
                return {z, FALLBACK};
            }
            first = false;
        }
    }
    if (level.all_equality) {   // w eliminated: the form daqp solved where the (z, w) one failed
        if (auto z = equality_level_qp(space, C, level.lb - Ax0, opt, count)) return {z, FALLBACK};
    }
    if (!opt.fallback) return {std::nullopt, exitflag};
    H.diagonal().head(r).setZero();
    if (auto yi = interior_point(opt, H, Aqp, lo, hi)) return {Vec(yi->head(r)), FALLBACK};
    return {std::nullopt, exitflag};
}

// min ½‖z‖² s.t. the level's rows and the held ones as constraints (a level known feasible).
std::optional<Vec> constrained_point(Subspace& space, const Level& level, const Options& opt) {
    Mat C = space.on_free(level);
    Vec Ax0 = level.A * space.x0;
    const int m = level.rows();
    auto held = space.held_rows();
    const int rows = m + static_cast<int>(held.A.rows());
    RowMat A(rows, C.cols());
    A.topRows(m) = C;
    A.bottomRows(held.A.rows()) = held.A;
    Vec lo(rows), hi(rows);
    lo.head(m) = (level.lb - Ax0).cwiseMax(-BIG);
    hi.head(m) = (level.ub - Ax0).cwiseMin(BIG);
    lo.tail(held.A.rows()) = held.lo;
    hi.tail(held.A.rows()) = held.hi;
    std::vector<int> sense = equality_sense(lo, hi);
    const int r = space.free();
    Mat I = Mat::Identity(r, r);
    Vec f = Vec::Zero(r), z;
    const std::vector<long> tags = qp_tags(0, &level, held.tags);
    std::optional<Warm> warm = opt.warm_start(level.index, CONSTRAINED, tags);
    if (daqp_solve(I, f, A, hi, lo, sense, 1e-10, z, 0, nullptr, warm ? &*warm : nullptr) < 1 ||
        !within(A * z, lo, hi, FEASIBILITY_TOL))
        return std::nullopt;
    return z;
}

}  // namespace
