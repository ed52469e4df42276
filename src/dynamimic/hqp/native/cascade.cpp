// The fast hierarchical solver (see dynamimic/hqp/cascade.py for the method and its tolerances).
//
// The solution set of the levels solved so far is kept as x = x0 + Z z (Z orthonormal) intersected
// with the held inequality rows; each level is solved on z by one column-pivoted QR (equality levels
// whose least-squares answer keeps the held rows) or a small QP (daqp), after which its rows with a
// unique value are fixed through the nullspace and the others join the held rows. The last-resort QP
// solver (PIQP) stays in Python and is called back. Compiled because the Python version spent most of
// its time around the factorisations, not in them (bench/step.py: 3.1 of the demo's 4.0 ms per step).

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

// ---------------------------------------------------------------------------------------------------
// Levels

// The rows of A where mask is `want`.
template <typename Derived>
typename Derived::PlainObject select_rows(const Eigen::MatrixBase<Derived>& A, const Mask& mask, bool want) {
    std::vector<int> idx;
    for (int i = 0; i < static_cast<int>(mask.size()); ++i)
        if (mask[i] == want) idx.push_back(i);
    typename Derived::PlainObject out(idx.size(), A.cols());
    for (size_t k = 0; k < idx.size(); ++k) out.row(k) = A.row(idx[k]);
    return out;
}

Vec select(const Eigen::Ref<const Vec>& v, const Mask& mask, bool want) {
    std::vector<double> out;
    for (int i = 0; i < v.size(); ++i)
        if (mask[i] == want) out.push_back(v[i]);
    return Eigen::Map<Vec>(out.data(), out.size());
}

// The columns [first, end) outside which every row of A that `keep` keeps (all where null) is zero, A
// seen widened to n columns (zero from A.cols() on; n: A's own columns where -1). ({n, n}: every row is
// zero.) A level's A is scanned as given, before widening: the scan stops at its last column.
std::pair<Eigen::Index, Eigen::Index> nonzero_columns(const Eigen::Ref<const RowMat>& A, const bool* keep = nullptr,
                                                      Eigen::Index n = -1) {
    Eigen::Index first = A.cols(), end = 0;
    for (Eigen::Index i = 0; i < A.rows(); ++i) {
        if (keep && !keep[i]) continue;
        Eigen::Index j = 0, k = A.cols();
        while (j < first && A(i, j) == 0.0) ++j;
        while (k > end && A(i, k - 1) == 0.0) --k;
        first = std::min(first, j);
        end = std::max(end, k);
    }
    if (first == A.cols() && n >= 0) return {n, n};
    return {first, std::max(first, end)};
}

// Per row of A, the column of its only non-zero entry, where every row is a unit row (1 there, 0
// elsewhere: the rows select variables, as a posture's and the rest level's do); else empty.
std::vector<int> unit_columns(const Eigen::Map<const RowMat>& A) {
    std::vector<int> out(A.rows());
    for (Eigen::Index i = 0; i < A.rows(); ++i) {
        int col = -1;
        for (Eigen::Index j = 0; j < A.cols(); ++j) {
            const double a = A(i, j);
            if (a == 0.0) continue;
            if (a != 1.0 || col >= 0) return {};
            col = static_cast<int>(j);
        }
        if (col < 0) return {};
        out[i] = col;
    }
    return out;
}

// A row's tag, for warm starts (see daqp_solve): its level and its row there before screening.
constexpr long NO_TAG = -1;
long row_tag(int level, int row) { return (static_cast<long>(level) << 20) | row; }

// The rows of a level's A (m × k, k <= n: zero on the variables from k on) that the mask keeps (all where
// it is null), on all n variables.
RowMat widened_rows(const double* a, int m, int k, int n, const bool* keep) {
    const Eigen::Map<const RowMat> given(a, m, k);
    RowMat out(keep ? static_cast<int>(std::count(keep, keep + m, true)) : m, n);
    for (int i = 0, j = 0; i < m; ++i)
        if (!keep || keep[i]) {
            out.row(j).head(k) = given.row(i);
            out.row(j++).tail(n - k).setZero();
        }
    return out;
}

// lb then ub of the rows that the mask keeps, in one vector.
Vec kept_bounds(const double* lb, const double* ub, int m, const bool* keep) {
    const int kept = static_cast<int>(std::count(keep, keep + m, true));
    Vec out(2 * kept);
    for (int i = 0, j = 0; i < m; ++i)
        if (keep[i]) {
            out[j] = lb[i];
            out[kept + j++] = ub[i];
        }
    return out;
}

// The rows lb <= A x <= ub of one level, or those of them that a mask keeps (WorkingSetSolver's screening).
// A may have k < n columns (Python's Level: rows on the leading variables only); it is then widened.
// Where neither is the case, A and the bounds are the caller's arrays, not copied (a hierarchy is made
// anew at every screening round of every control step).
struct Level {
    RowMat storage;   // the rows on all n variables, where the mask leaves some out or A is narrower
    Vec bounds;       // the kept rows' lb then ub, where the mask leaves some out
    Eigen::Map<const RowMat> A;
    Eigen::Map<const Vec> lb, ub;
    double damping;
    bool feasible;
    Mask eq;   // per row: lb == ub
    bool masked;   // screened: some of its rows left out
    bool all_equality;
    double abs_max;   // the largest |A_ij| (equality levels only: their settled test; 0 for the others)
    std::pair<Eigen::Index, Eigen::Index> cols;   // nonzero_columns(A), which every product with Z takes
    std::vector<int> unit;       // equality levels: unit_columns(A), where A Z is then rows of Z (Subspace::on_free)
    int index;                   // in the hierarchy
    std::vector<int> original;   // per row, its row in the level before screening (empty: no mask)

    Level(int index_, const double* a, int m, int k, int n, const double* lb_, const double* ub_, double damping_,
          bool feasible_, const bool* keep)
        : storage(keep || k < n ? widened_rows(a, m, k, n, keep) : RowMat()),
          bounds(keep ? kept_bounds(lb_, ub_, m, keep) : Vec()),
          A(keep || k < n ? storage.data() : a, keep || k < n ? storage.rows() : m, n),
          lb(keep ? bounds.data() : lb_, A.rows()), ub(keep ? bounds.data() + A.rows() : ub_, A.rows()),
          damping(damping_), feasible(feasible_), eq(A.rows()), masked(keep != nullptr) {
        all_equality = true;
        for (int i = 0; i < rows(); ++i) {
            eq[i] = lb[i] == ub[i];
            all_equality = all_equality && eq[i];
        }
        // (over A as given: the widened columns are zero)
        const Eigen::Map<const RowMat> given(a, m, k);
        abs_max = 0.0;
        if (all_equality)
            for (int i = 0; i < m; ++i)
                if (k && (!keep || keep[i])) abs_max = std::max(abs_max, given.row(i).cwiseAbs().maxCoeff());
        cols = nonzero_columns(given, keep, n);
        if (all_equality && !keep) unit = unit_columns(given);
        index = index_;
        if (keep)
            for (int i = 0; i < m; ++i)
                if (keep[i]) original.push_back(i);
    }
    Level(Level&&) = default;
    Level(const Level&) = delete;

    long tag(int row) const { return row_tag(index, original.empty() ? row : original[row]); }
    int rows() const { return static_cast<int>(A.rows()); }

    Vec violation(const Vec& x) const {
        Vec Ax = A * x;
        return (lb - Ax).cwiseMax(Ax - ub).cwiseMax(0.0);
    }
    // Rows whose value is unique at this level's optimum: equalities and violated rows (levels.py).
    Mask rows_to_fix(const Vec& x) const {
        Vec Ax = A * x, w = (lb - Ax).cwiseMax(Ax - ub).cwiseMax(0.0);
        Mask fixed(rows());
        for (int i = 0; i < rows(); ++i) fixed[i] = eq[i] || w[i] > VIOLATED_TOL * (1.0 + std::abs(Ax[i]));
        return fixed;
    }
};

// lo <= Ax <= hi to `tol` (1 + |A x|): daqp has returned "optimal" with rows violated by several units.
bool within(const Vec& Ax, const Vec& lo, const Vec& hi, double tol_relative = 1e-7) {
    for (int i = 0; i < Ax.size(); ++i) {
        double tol = tol_relative * (1.0 + std::abs(Ax[i]));
        if (!(Ax[i] >= lo[i] - tol && Ax[i] <= hi[i] + tol)) return false;
    }
    return true;
}

// ---------------------------------------------------------------------------------------------------
// daqp

// Warm starts. The QP of one level (at one call site) at one control step starts daqp from the rows that
// were active at the same QP's answer at the step before, a row known by its tag (its level and its row
// there, before screening; NO_TAG: none): daqp then adds them first, one update of its factorisation
// each, where it would find them one at a time, each a pass over every row. On 05_02 a posture QP took
// 26 iterations, 8 so started. Where the start fails (its rows dependent), daqp starts again from none.
constexpr int DAQP_ACTIVE = 1, DAQP_LOWER = 2, DAQP_IMMUTABLE = 4;   // daqp's sense bits

using WarmEntry = std::unordered_map<long, bool>;   // the tags of the rows active at the last answer -> at the lower bound

// A WorkingSetSolver's memory of the active rows, per level and call site.
class WarmStarts {
  public:
    WarmEntry& entry(int level, int site) { return entries_[{level, site}]; }

  private:
    std::map<std::pair<int, int>, WarmEntry> entries_;
};

// A WorkingSetSolver's memory (screening.py): per level, known by its name and rows, the rows active at
// the last answer (the next solve's screened rows), and the warm starts of its QPs.
struct Screening {
    std::map<std::pair<std::string, int>, std::vector<char>> active;
    WarmStarts warm;
};

struct Warm {
    const std::vector<long>& tags;   // per row of the QP (the simple bounds first)
    WarmEntry& entry;
};

// The optimum of daqp_solve's QP (H diagonal, as it takes it) where its active rows are the equalities
// and the rows of the warm start's entry, each at the bound the entry says (the answer at the last control
// step had them, and they seldom change from one step to the next): the equality-constrained minimiser,
// from the normal equations of the working set (E H⁻¹ Eᵀ λ = b + E H⁻¹ f, y = H⁻¹(Eᵀλ − f)), is the QP's
// optimum where it meets every other row (to primal_tol, relative) and each multiplier has its bound's
// sign (the KKT conditions; H > 0 makes the optimum unique). False, with y and lam unspecified, where it
// does not, or where the working set's rows are dependent: daqp then solves the QP. lam as daqp gives it
// (negative at a lower bound). On the demo's first 4 s it answers 2.9 of the 4.1 QPs a step (05_02's:
// 4.4 of 6.5), a try taking ~4.6 µs: the time in daqp and here a step went 34.7 → 27.8 µs (05_02's:
// 91 → 77), the step's median 3-9 % lower (three runs each, alternated).
bool guessed_answer(const Mat& H, const Vec& f, const RowMat& A, const Vec& bupper, const Vec& blower,
                    const std::vector<int>& sense, double primal_tol, int ms, const Warm& warm, Vec& y, Vec& lam) {
    const Eigen::Index n = H.rows(), m = bupper.size();
    const Vec h_inv = H.diagonal().cwiseInverse();
    if (!(h_inv.array() > 0.0).all()) return false;
    std::vector<Eigen::Index> working;
    std::vector<char> at_lower;
    for (Eigen::Index i = 0; i < m; ++i) {
        if (sense[i] & DAQP_IMMUTABLE) {
            working.push_back(i);
            at_lower.push_back(0);
            continue;
        }
        const auto found = warm.tags[i] == NO_TAG ? warm.entry.end() : warm.entry.find(warm.tags[i]);
        if (found == warm.entry.end()) continue;
        working.push_back(i);
        at_lower.push_back(found->second);
    }
    const Eigen::Index k = static_cast<Eigen::Index>(working.size());
    if (k > n) return false;
    RowMat E = RowMat::Zero(k, n);   // the working set's rows of [I_ms 0; A]
    Vec b(k);
    for (Eigen::Index j = 0; j < k; ++j) {
        const Eigen::Index i = working[j];
        if (i < ms)
            E(j, i) = 1.0;
        else
            E.row(j) = A.row(i - ms);
        b[j] = at_lower[j] ? blower[i] : bupper[i];
    }
    const RowMat EH = E * h_inv.asDiagonal();
    const Mat K = EH * E.transpose();
    Eigen::LLT<Mat> llt(K);
    if (llt.info() != Eigen::Success) return false;
    // a row nearly in the span of the ones before it (in the H⁻¹ metric) makes the multipliers ambiguous
    const Vec pivots = llt.matrixLLT().diagonal();
    for (Eigen::Index j = 0; j < k; ++j)
        if (!(pivots[j] * pivots[j] > 1e-12 * K(j, j))) return false;
    const Vec multipliers = llt.solve(b + EH * f);
    y = h_inv.cwiseProduct(E.transpose() * multipliers - f);
    const double floor = 1e-12 * (1.0 + (k ? multipliers.cwiseAbs().maxCoeff() : 0.0));
    lam.setZero();
    for (Eigen::Index j = 0; j < k; ++j) {
        const Eigen::Index i = working[j];
        const bool wrong_sign = at_lower[j] ? multipliers[j] < -floor : multipliers[j] > floor;
        if (wrong_sign && !(sense[i] & DAQP_IMMUTABLE)) return false;
        lam[i] = -multipliers[j];
    }
    const Vec values = A * y;
    for (Eigen::Index i = 0; i < m; ++i) {
        const double v = i < ms ? y[i] : values[i - ms], tol = primal_tol * (1.0 + std::abs(v));
        if (!(v >= blower[i] - tol && v <= bupper[i] + tol)) return false;
    }
    return true;
}

// min ½ yᵀH y + fᵀy s.t. blower <= [y_0..y_{ms−1}; A y] <= bupper, H diagonal (every QP of the cascade's
// is: I, or a slack QP's weights); sense is daqp's (equalities marked). lam, where given, gets the
// multipliers (non-zero on the rows the answer holds at a bound). With `warm`, first the working set of
// its entry (guessed_answer), else daqp started from the rows of its entry, which then gets the answer's
// active rows.
int daqp_solve(Mat& H, Vec& f, RowMat& A, Vec& bupper, Vec& blower, std::vector<int>& sense, double primal_tol,
               Vec& y, int ms = 0, Vec* lam_out = nullptr, Warm* warm = nullptr) {
    Timed timed(timing.daqp);
    const int n = static_cast<int>(H.rows()), m = static_cast<int>(bupper.size());
    y.resize(n);
    Vec own;
    Vec& lam = lam_out ? *lam_out : own;
    lam.resize(std::max(m, 1));
    if (warm && guessed_answer(H, f, A, bupper, blower, sense, primal_tol, ms, *warm, y, lam)) {
        ++timing.guessed;
        return 1;   // (the entry holds these rows already)
    }
    DAQPProblem qp{n, m, ms, H.data(), f.data(), A.rows() ? A.data() : nullptr,
                   m ? bupper.data() : nullptr, m ? blower.data() : nullptr, m ? sense.data() : nullptr,
                   nullptr, 0, 0};
    DAQPSettings settings;
    daqp_default_settings(&settings);
    settings.primal_tol = primal_tol;
    DAQPResult res{y.data(), lam.data(), 0, 0, 0, 0, 0, 0, 0};
    const std::vector<int> cold = sense;
    bool started = false;
    if (warm)
        for (int i = 0; i < m; ++i) {
            const auto found = warm->tags[i] == NO_TAG ? warm->entry.end() : warm->entry.find(warm->tags[i]);
            if (found == warm->entry.end() || (sense[i] & DAQP_IMMUTABLE)) continue;
            sense[i] |= DAQP_ACTIVE | (found->second ? DAQP_LOWER : 0);
            started = true;
        }
    daqp_quadprog(&res, &qp, &settings);
    timing.iterations += res.iter;
    if (started && res.exitflag < 1) {
        sense = cold;
        daqp_quadprog(&res, &qp, &settings);
        timing.iterations += res.iter;
    }
    sense = cold;   // (as given: the ladders reuse it)
    if (warm && res.exitflag >= 1) {
        warm->entry.clear();
        for (int i = 0; i < m; ++i)
            if (lam[i] != 0.0 && warm->tags[i] != NO_TAG && !(cold[i] & DAQP_IMMUTABLE)) warm->entry[warm->tags[i]] = lam[i] < 0.0;
    }
    return res.exitflag;
}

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

// ---------------------------------------------------------------------------------------------------
// Nullspaces

// The columns of C before its trailing all-zero ones (C's rows do not depend on those variables).
int live_columns(const Mat& C) {
    Eigen::Index live = C.cols();
    while (live > 0 && (C.col(live - 1).array() == 0.0).all()) --live;
    return static_cast<int>(live);
}

// The nullspace of an m×r C from the pivoted QR of Cᵀ: Cᵀ P = Q [R; 0], spanned by Q's columns from
// `rank` on. C's trailing all-zero columns (live_columns: Subspace orders the directions that leave a
// task's variables alone last, and task rows are zero on them) stay out of the QR and pass through
// unchanged: N = [Q[:, rank:] 0; 0 I]. X Q[:, rank:] goes through the k = min(m, live) reflectors where
// 4k < live − rank (the COM levels: few rows on many free variables), else through Q[:, rank:] formed
// once (cascade.py measured it): the reflectors applied to [0; I], not the whole of Q formed (before the
// split, forming all 49 columns of the demo's 32-row posture level took a sixth of the cascade's time).
class Nullspace {
  public:
    explicit Nullspace(const Mat& C)
        : r_(static_cast<int>(C.cols())), live_(live_columns(C)), k_(static_cast<int>(std::min<Eigen::Index>(C.rows(), live_))) {
        Timed timed(timing.factorisations);
        qr_.compute(C.leftCols(live_).transpose());
        Vec d = qr_.matrixQR().diagonal().head(k_).cwiseAbs();
        rank_ = 0;
        const double floor = k_ ? RANK_TOL * std::max(1.0, d[0]) : 0.0;
        for (int i = 0; i < k_; ++i) rank_ += d[i] > floor;
    }
    // The nullspace of a C whose `live` leading columns are known independent (DampedLeastSquares::
    // independent_columns): only the passing columns are left, and no QR is made (least_squares and
    // from_row_space, which need it, are not to be called).
    struct Independent {};
    Nullspace(const Mat& C, int live, Independent)
        : r_(static_cast<int>(C.cols())), live_(live), k_(live), rank_(live) {}
    int rank() const { return rank_; }
    int rows() const { return static_cast<int>(qr_.cols()); }
    int passing() const { return r_ - live_; }   // the trailing columns that pass through N

    // N, r × (r − rank), orthonormal.
    Mat basis() const {
        Mat N = Mat::Zero(r_, r_ - rank_);
        N.topLeftCorner(live_, live_ - rank_) = live_basis();
        N.bottomRightCorner(passing(), passing()).setIdentity();
        return N;
    }

    // X N
    Mat times(const Mat& X) const {
        Mat XN(X.rows(), r_ - rank_);
        XN.rightCols(passing()) = X.rightCols(passing());
        auto head = XN.leftCols(live_ - rank_);
        const auto X_live = X.leftCols(live_);
        if (k_ == 0 || X.rows() == 0 || live_ == rank_) {
            head = X_live.rightCols(live_ - rank_);
        } else if (!reflectors()) {
            head.noalias() = X_live * live_basis();
        } else {
            Timed timed(timing.factorisations);
            Mat XQ = X_live * qr_.householderQ();
            head = XQ.rightCols(live_ - rank_);
        }
        return XN;
    }

    // Q[:, :rank] y: a point of C's row space from its coordinates.
    Vec from_row_space(const Vec& y) const {
        Vec full = Vec::Zero(r_);
        full.head(rank_) = y;
        if (k_) full.head(live_).applyOnTheLeft(qr_.householderQ());
        return full;
    }

    // Least-norm least-squares solution of C z ≈ d (damped: + λ²‖z‖²). z = Q1 y with R1ᵀ y ≈ Pᵀ d: a
    // triangular solve when the rows are independent and undamped, else the QR least squares of
    // [R1ᵀ; λ I], which never squares the condition number.
    Vec least_squares(const Vec& d, double damping) const {
        if (rank_ == 0) return Vec::Zero(r_);
        Timed timed(timing.factorisations);
        const int m = rows();
        Vec dp = qr_.colsPermutation().transpose() * d;
        Mat R1 = qr_.matrixQR().topRows(rank_);   // upper trapezoidal; below the diagonal: reflectors
        for (int j = 0; j < rank_; ++j) R1.col(j).tail(rank_ - j - 1).setZero();
        Vec y;
        if (damping == 0.0 && rank_ == m) {
            y = R1.leftCols(m).transpose().template triangularView<Eigen::Lower>().solve(dp);
        } else {
            const int extra = damping > 0.0 ? rank_ : 0;
            Mat L = Mat::Zero(m + extra, rank_);
            Vec rhs = Vec::Zero(m + extra);
            L.topRows(m) = R1.transpose();
            if (extra) L.bottomRows(rank_).diagonal().setConstant(damping);
            rhs.head(m) = dp;
            y = L.householderQr().solve(rhs);
        }
        return from_row_space(y);
    }

  private:
    bool reflectors() const { return 4 * k_ < live_ - rank_; }
    // Q[:, rank:] over the live columns
    const Mat& live_basis() const {
        if (!basis_) {
            Timed timed(timing.factorisations);
            Mat E = Mat::Zero(live_, live_ - rank_);
            E.bottomRows(live_ - rank_).setIdentity();
            // (not for no columns: Eigen still builds the reflectors' block factor, 7 µs on the posture level)
            if (k_ && E.cols()) E.applyOnTheLeft(qr_.householderQ());
            basis_ = std::move(E);
        }
        return *basis_;
    }
    Eigen::ColPivHouseholderQR<Mat> qr_;
    int r_, live_, k_, rank_;
    mutable std::optional<Mat> basis_;
};

// The nullspace of A (the rows a first level fixes, on all n variables, Z still I) with a basis whose
// last columns are zero on the first s variables: [Z_a, Z_i] with Z_i = [0; N_p], N_p spanning
// null(A_p) (A_p: A's columns from s on), and Z_a the rest, whose part beyond s lies in A_p's row space.
// In the inverse dynamics (s = nv) Z_i are the changes of the contact forces that the dynamics leave
// alone (26 of the 52 directions in double support), on which every task row is zero: the task levels'
// products and factorisations then skip half the free variables (Nullspace's passing columns). On
// x = (q, Q_p[:, :t] γ), A is B = [A_q, A_p Q_p[:, :t]], whose QR gives Z_a and the least squares.
class SplitNullspace {
  public:
    SplitNullspace(const Eigen::Ref<const RowMat>& A, Eigen::Index s)
        : s_(s), Qp_(Mat::Identity(A.cols() - s, A.cols() - s)), t_(0), N_(range_columns(A)) {}

    // [Z_a, Z_i] and Z_a's columns
    std::pair<Mat, int> basis() const {
        const Eigen::Index p = Qp_.rows(), n = s_ + p;
        const Mat NB = N_.basis();
        const int active = static_cast<int>(NB.cols());
        Mat Z = Mat::Zero(n, active + p - t_);
        Z.topLeftCorner(s_, active) = NB.topRows(s_);
        Z.bottomLeftCorner(p, active).noalias() = Qp_.leftCols(t_) * NB.bottomRows(t_);
        Z.bottomRightCorner(p, p - t_) = Qp_.rightCols(p - t_);
        return {Z, active};
    }

    // The least-norm least-squares solution of A x ≈ d.
    Vec least_squares(const Vec& d) const {
        const Vec y = N_.least_squares(d, 0.0);
        Vec x(s_ + Qp_.rows());
        x.head(s_) = y.head(s_);
        x.tail(Qp_.rows()) = Qp_.leftCols(t_) * y.tail(t_);
        return x;
    }

  private:
    // B, after Q_p (the pivoted QR of A_pᵀ: its first t columns span A_p's row space, the others null(A_p))
    Mat range_columns(const Eigen::Ref<const RowMat>& A) {
        const Eigen::Index m = A.rows(), p = Qp_.rows();
        {
            Timed timed(timing.factorisations);
            // A_p's non-zero rows only (the contact rows are zero on the forces): fewer reflectors
            std::vector<Eigen::Index> rows;
            for (Eigen::Index i = 0; i < m; ++i)
                if ((A.row(i).tail(p).array() != 0.0).any()) rows.push_back(i);
            if (rows.empty()) return Mat(A.leftCols(s_));   // t = 0: A_p is zero, null(A_p) everything
            Mat Apt(p, static_cast<Eigen::Index>(rows.size()));
            for (size_t j = 0; j < rows.size(); ++j) Apt.col(j) = A.row(rows[j]).tail(p).transpose();
            Eigen::ColPivHouseholderQR<Mat> qr(Apt);
            Vec d = qr.matrixQR().diagonal().head(std::min<Eigen::Index>(Apt.cols(), p)).cwiseAbs();
            const double floor = d.size() ? RANK_TOL * std::max(1.0, d[0]) : 0.0;
            t_ = static_cast<int>((d.array() > floor).count());
            if (d.size()) Qp_.applyOnTheLeft(qr.householderQ());
        }
        Mat B(m, s_ + t_);
        B.leftCols(s_) = A.leftCols(s_);
        B.rightCols(t_).noalias() = A.rightCols(p) * Qp_.leftCols(t_);
        return B;
    }

    Eigen::Index s_;
    Mat Qp_;
    int t_;
    Nullspace N_;
};

// ---------------------------------------------------------------------------------------------------
// The solution set so far

class Subspace {
  public:
    // split: where > 0, the leading equality levels solved jointly (solve_jointly) build Z split at that
    // column (SplitNullspace), and the later restricts keep it split while they can (`active_`).
    Subspace(int n, int split) : n_(n), split_at_(split), x0(Vec::Zero(n)), Ain(0, n) {}

    int free() const { return identity_ ? n_ : static_cast<int>(Z_.cols()); }
    // The split column where Z is still I (solve_jointly then splits it), else 0.
    int first_split() const { return identity_ ? split_at_ : 0; }
    bool has_held() const { return Ain.rows() > 0; }

    // A Z: the rows as functions of z.
    // (over the columns where A has a non-zero: task rows act on q̈ only, force bounds on ρ only, and the
    // product skips the rows of Z that zeros would multiply; the same terms, their round-off summed in
    // another order: 05_02's captured answers moved by 1e-9 relative, the solves took 5 % less)
    Mat on_free(const Eigen::Ref<const RowMat>& A) const { return on_free(A, identity_ ? std::pair<Eigen::Index, Eigen::Index>{} : nonzero_columns(A)); }
    Mat on_free(const Level& level) const {
        return level.unit.empty() || identity_ ? on_free(level.A, level.cols) : rows_of_Z(level.unit, level.cols);
    }
    // A Z for rows that select variables (Level::unit): rows of Z, the product's own terms (1 · z plus
    // zeros: exact) without the product (a posture's 32 rows: 5.6 µs of a standing step).
    Mat rows_of_Z(const std::vector<int>& unit, std::pair<Eigen::Index, Eigen::Index> cols) const {
        const Eigen::Index m = static_cast<Eigen::Index>(unit.size());
        if (split() && cols.second <= split_at_) {   // zero on the split's last columns, as on_free has it
            Mat C = Mat::Zero(m, Z_.cols());
            for (Eigen::Index i = 0; i < m; ++i) C.row(i).head(active_) = Z_.row(unit[i]).head(active_);
            return C;
        }
        Mat C(m, Z_.cols());
        for (Eigen::Index i = 0; i < m; ++i) C.row(i) = Z_.row(unit[i]);
        return C;
    }
    // (cols: nonzero_columns(A))
    Mat on_free(const Eigen::Ref<const RowMat>& A, std::pair<Eigen::Index, Eigen::Index> cols) const {
        if (identity_) return Mat(A);
        const auto [first, end] = cols;
        if (split() && end <= split_at_) {   // zero on the split's last columns
            Mat C = Mat::Zero(A.rows(), Z_.cols());
            if (end > first) C.leftCols(active_).noalias() = A.middleCols(first, end - first) * Z_.block(first, 0, end - first, active_);
            return C;
        }
        if (first == 0 && end == A.cols()) return A * Z_;
        return A.middleCols(first, end - first) * Z_.middleRows(first, end - first);
    }
    Vec along(const Vec& z) const { return identity_ ? z : Vec(Z_ * z); }   // Z z
    Vec point(const Vec& z) const { return x0 + along(z); }
    Vec Zt(const Vec& x) const { return identity_ ? x : Vec(Z_.transpose() * x); }

    // Keep A x at its current value: restrict Z to the nullspace of A Z.
    void fix_rows(const RowMat& A) {
        if (A.rows() == 0 || free() == 0) return;
        restrict(Nullspace(on_free(A)));
    }

    // Z <- the split's basis (Z was I).
    void restrict(const SplitNullspace& split) {
        std::tie(Z_, active_) = split.basis();
        identity_ = false;
        AinZ_.reset();
        drop_settled_rows(Mat(Ain * Z_));
    }

    // Z <- Z N; held rows that no longer depend on z are dropped (a row 0·z within bounds that hold
    // only to round-off would make every later QP infeasible).
    void restrict(const Nullspace& N) {
        std::optional<Mat> kept = std::move(AinZ_);
        AinZ_.reset();
        if (identity_) {   // (no split: that is made where the leading equality levels are solved jointly)
            Z_ = N.basis();
        } else {
            // the split stays where N leaves the last columns alone (task rows are zero on them)
            if (split()) active_ = N.passing() >= Z_.cols() - active_ ? active_ - N.rank() : -1;
            Z_ = N.times(Z_);
        }
        identity_ = false;
        if (!has_held()) return;
        drop_settled_rows(kept ? N.times(*kept) : Mat(Ain * Z_));
    }

    void drop_settled_rows(Mat AinZ) {
        if (!has_held()) return;
        Mask live(AinZ.rows());
        bool all = true;
        for (int i = 0; i < AinZ.rows(); ++i) {
            live[i] = AinZ.row(i).norm() > RANK_TOL * std::max(1.0, row_norms_[i]);
            all = all && live[i];
        }
        if (!all) {
            Ain = select_rows(Ain, live, true);
            lo = select(lo, live, true);
            hi = select(hi, live, true);
            row_norms_ = select(row_norms_, live, true);
            AinZ = select_rows(AinZ, live, true);
            std::vector<long> tags;
            for (size_t i = 0; i < live.size(); ++i)
                if (live[i]) tags.push_back(tags_[i]);
            tags_ = std::move(tags);
        }
        AinZ_ = std::move(AinZ);
    }

    // Hold rows that x0 satisfies; bounds widen by round-off and, where a QP left x0 a hair outside,
    // up to x0, so that z = 0 stays feasible for every later level.
    void hold_inequalities(const RowMat& A, const Vec& lb, const Vec& ub, const std::vector<long>& tags) {
        if (A.rows() == 0) return;
        tags_.insert(tags_.end(), tags.begin(), tags.end());
        Vec Ax = A * x0;
        const Eigen::Index k = Ain.rows(), m = A.rows();
        Ain.conservativeResize(k + m, Eigen::NoChange);
        Ain.bottomRows(m) = A;
        lo.conservativeResize(k + m);
        hi.conservativeResize(k + m);
        row_norms_.conservativeResize(k + m);
        for (Eigen::Index i = 0; i < m; ++i) {
            double tol = FEASIBILITY_TOL * (1.0 + std::abs(Ax[i]));
            lo[k + i] = std::min(lb[i] - tol, Ax[i]);
            hi[k + i] = std::max(ub[i] + tol, Ax[i]);
            row_norms_[k + i] = A.row(i).norm();
        }
        AinZ_.reset();
    }

    // A level's rows after it is solved: those marked `fixed` keep their value (through the nullspace),
    // the others are held as inequalities.
    void hold_and_fix(const Level& level, const Mask& fixed) {
        std::vector<long> tags;
        for (int i = 0; i < level.rows(); ++i)
            if (!fixed[i]) tags.push_back(level.tag(i));
        hold_inequalities(select_rows(level.A, fixed, false), select(level.lb, fixed, false), select(level.ub, fixed, false), tags);
        fix_rows(select_rows(level.A, fixed, true));
    }

    // Widen the held rows to contain x0 after a QP moved it (the QP holds them only to its tolerance).
    void include_x0() {
        if (!has_held()) return;
        Vec Ax = Ain * x0;
        lo = lo.cwiseMin(Ax);
        hi = hi.cwiseMax(Ax);
    }

    // The held rows on z, bounds relative to x0 and clipped to ±1e30 for daqp.
    struct Held {
        RowMat A;
        Vec lo, hi;
        const std::vector<long>& tags;   // per row, its tag (warm starts)
    };
    Held held_rows() {
        if (!AinZ_) AinZ_ = on_free(Ain);
        Vec Ah0 = Ain * x0;
        return {RowMat(*AinZ_), (lo - Ah0).cwiseMax(-BIG), (hi - Ah0).cwiseMin(BIG), tags_};
    }

    bool held_satisfied(const Vec& x) const {
        if (!has_held()) return true;
        Vec Ax = Ain * x;
        for (int i = 0; i < Ax.size(); ++i)
            if (!(Ax[i] >= lo[i] && Ax[i] <= hi[i])) return false;
        return true;
    }

  private:
    bool split() const { return active_ >= 0; }
    int n_;
    int split_at_;
    int active_ = -1;        // Z's first columns that may be non-zero on the first split_at_ variables (-1: no split)
    bool identity_ = true;   // Z is still I: products with it are skipped
    Mat Z_;

  public:
    Vec x0;
    RowMat Ain;
    Vec lo, hi;

  private:
    Vec row_norms_;
    std::vector<long> tags_;    // per held row, its tag (warm starts)
    std::optional<Mat> AinZ_;   // Ain Z, kept until Ain or Z changes
};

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

// ---------------------------------------------------------------------------------------------------
// The cascade

// The consecutive undamped all-equality levels starting at k.
std::vector<const Level*> equality_run(const std::vector<Level>& levels, size_t k) {
    std::vector<const Level*> run;
    for (size_t j = k; j < levels.size(); ++j) {
        const Level& level = levels[j];
        if (level.rows() == 0 || !level.all_equality || level.damping > 0) break;
        run.push_back(&level);
    }
    return run;
}

// Consecutive equality levels solved by one QR when they are compatible (each is met exactly);
// false, with nothing changed, when they conflict.
bool solve_jointly(Subspace& space, const std::vector<const Level*>& group, int n) {
    int total = 0;
    for (auto* level : group) total += level->rows();
    RowMat A(total, n);
    Vec b(total);
    int at = 0;
    for (auto* level : group) {
        A.middleRows(at, level->rows()) = level->A;
        b.segment(at, level->rows()) = level->lb;
        at += level->rows();
    }
    const Vec d = b - A * space.x0;
    auto accept = [&](const Vec& x_try) {
        for (auto* level : group)
            if ((level->A * x_try - level->lb).norm() > 1e-9 * (1.0 + level->lb.norm())) return false;
        if (!space.held_satisfied(x_try)) return false;
        space.x0 = x_try;
        return true;
    };
    if (const int split = space.first_split()) {
        const SplitNullspace N(A, split);
        if (!accept(space.x0 + N.least_squares(d))) return false;
        space.restrict(N);
    } else {
        const Nullspace N(space.on_free(A));
        if (!accept(space.point(N.least_squares(d, 0.0)))) return false;
        space.restrict(N);
    }
    return true;
}

// min ‖x0 + Z z‖ over the held rows; (x, true), or (x0, false) where daqp failed at every tolerance
// (x0 is already lexicographically optimal: only the least-norm tie-break is lost).
std::pair<Vec, bool> least_norm(Subspace& space, const Options& opt) {
    const int r = space.free();
    if (r == 0) return {space.x0, true};
    Vec Ztx = space.Zt(space.x0);
    Vec x_proj = space.x0 - space.along(Ztx);
    if (space.held_satisfied(x_proj)) return {x_proj, true};
    auto held = space.held_rows();
    const int rows = static_cast<int>(held.A.rows());
    Vec lo(r + rows), hi(r + rows);
    lo.head(r).setConstant(-BIG);
    hi.head(r).setConstant(BIG);
    lo.tail(rows) = held.lo;
    hi.tail(rows) = held.hi;
    Mat I = Mat::Identity(r, r);
    const std::vector<long> tags = qp_tags(r, nullptr, held.tags);
    std::optional<Warm> warm = opt.warm_start(-1, LEAST_NORM, tags);
    for (double tol : {1e-10, 1e-8, 1e-6}) {
        std::vector<int> sense(r + rows, 0);
        Vec z;
        if (daqp_solve(I, Ztx, held.A, hi, lo, sense, tol, z, r, nullptr, warm ? &*warm : nullptr) >= 1 &&
            within(held.A * z, held.lo, held.hi))
            return {space.point(z), true};
    }
    return {space.x0, false};
}

struct Result {
    Vec x;
    int failed_level = -1, failed_exitflag = 0;
    Counters count;
    bool least_norm = true;
    int split = 0;   // Subspace's split column (0: none)
};

// Where some levels act on a leading block of the variables only (their rows are zero from some column
// on) and others do not (the inverse dynamics: contact and task rows act on q̈ only, the dynamics and the
// force bounds on the forces too), the end of the block that most of those rows share (Subspace's split),
// else 0. (A wider block, such as a sole's torque-limit rows, which act on that sole's forces too, would
// leave the task levels fewer zero columns.)
int split_column(const std::vector<Level>& levels, int n) {
    std::map<Eigen::Index, int> rows_ending_at;
    for (const Level& level : levels) {
        if (level.rows() == 0) continue;
        const auto [first, end] = level.cols;
        if (first == 0 && end < n) rows_ending_at[end] += level.rows();
    }
    Eigen::Index split = 0;
    int most = 0;
    for (const auto& [end, rows] : rows_ending_at)
        if (rows >= most) split = end, most = rows;
    return static_cast<int>(split);
}

// The subspace after the leading levels solved jointly (solve_jointly) in a screened solve's first round,
// where its later rounds start: equality levels are never screened, so every round solves them alike (the
// demo's first 4 s: 8 % of the solves are later rounds, 05_02's 17 %; the joint solve is a quarter of a
// solve there, half of a standing one).
// (Only where no level up to the last one solved jointly is screened: a level that the screening has cut
// to its equality rows joins the run, and one cut to no rows is passed over; the next round gives them
// rows that the run does not hold. A level unscreened in one round stays so in the later ones: the
// rounds only add rows back.)
struct JointStart {
    std::optional<Subspace> space;
    int merged_until = -1, split = 0;
};

bool none_masked(const std::vector<Level>& levels, int until) {
    for (int k = 0; k <= until && k < static_cast<int>(levels.size()); ++k)
        if (levels[k].masked) return false;
    return true;
}

Result solve(const std::vector<Level>& levels, int n, const Options& opt, JointStart* start = nullptr) {
    Result result;
    const long iterations = timing.iterations, guessed = timing.guessed;
    result.split = split_column(levels, n);
    Subspace space(n, result.split);
    Counters& count = result.count;
    int merged_until = -1;
    bool try_merge = true, touched = false;   // touched: a level has been solved or held
    if (start && start->space && start->split == result.split) {
        space = *start->space;
        merged_until = start->merged_until;
        try_merge = false;
    }
    // (summed here, then added to `timing`: PIQP's Python callback may run another solve meanwhile)
    std::vector<double> level_seconds(levels.size(), 0.0);
    double least_norm_seconds = 0.0;
    for (int k = 0; k < static_cast<int>(levels.size()); ++k) {
        const Level& level = levels[k];
        if (level.rows() == 0 || space.free() == 0 || k <= merged_until) continue;
        Timed timed(level_seconds[k]);
        Mat C;
        std::optional<Nullspace> nullspace;   // an equality level's, where the least-squares step made it
        std::optional<DampedLeastSquares> unconstrained;   // a least_distance_level's
        if (level.all_equality) {
            C = space.on_free(level);
            if (C.cwiseAbs().maxCoeff() <= RANK_TOL * std::max(1.0, level.abs_max)) continue;   // settled
            const bool leading = !touched;
            touched = true;
            // Only the leading run of equality levels is tried jointly (dynamics + contacts, always
            // compatible); task levels below usually conflict, and a failed try costs one QR.
            auto group = try_merge ? equality_run(levels, k) : std::vector<const Level*>{};
            if (group.size() > 1) {
                int total = 0;
                for (auto* g : group) total += g->rows();
                if (total <= space.free() && solve_jointly(space, group, n)) {
                    merged_until = k + static_cast<int>(group.size()) - 1;
                    try_merge = false;
                    if (start && leading && none_masked(levels, merged_until))
                        *start = JointStart{space, merged_until, result.split};
                    continue;
                }
            }
            try_merge = false;
            // A least_distance_level's least-squares answer from the normal equations that its QP starts
            // from: the demo's posture level needs that QP at 94 % of the steps, and the QR least squares
            // cost as much as the Cholesky (17 µs against 16).
            const Vec d = level.lb - level.A * space.x0;
            if (least_distance_level(level, opt)) unconstrained.emplace(C, d, level.damping * level.damping);
            if (unconstrained && unconstrained->independent_columns)
                nullspace.emplace(C, unconstrained->live(), Nullspace::Independent{});
            else
                nullspace.emplace(C);
            Vec x_try = space.point(unconstrained && unconstrained->ok ? unconstrained->z_star
                                                                       : nullspace->least_squares(d, level.damping));
            if (space.held_satisfied(x_try)) {
                space.x0 = x_try;
                space.restrict(*nullspace);
                continue;
            }
        } else {
            touched = true;
            Vec w = level.violation(space.x0);
            if ((w.array() <= FEASIBILITY_TOL).all()) {
                space.hold_and_fix(level, level.eq);
                continue;
            }
            C = space.on_free(level);
        }
        const bool forced_failure =
            std::find(opt.failing_levels.begin(), opt.failing_levels.end(), k) != opt.failing_levels.end();
        std::optional<Vec> z;
        int exitflag = -1;
        if (!forced_failure) {
            // A level known feasible is met as constraints first; the slack QP where that fails.
            if (level.feasible) z = constrained_point(space, level, opt);
            if (!z) {
                LevelAnswer answer = level_qp(space, level, C, opt, count, unconstrained ? &*unconstrained : nullptr);
                z = answer.z;
                exitflag = answer.exitflag;
                count.fallbacks += exitflag == FALLBACK;
            }
        }
        ++count.qp_solves;
        if (!z) {
            // Held where the levels above left it (no lower level worsens it); the cascade goes on.
            if (result.failed_level < 0) {
                result.failed_level = k;
                result.failed_exitflag = exitflag;
            }
            space.hold_and_fix(level, level.eq);
            continue;
        }
        space.x0 = space.point(*z);
        space.include_x0();
        if (nullspace) {   // an equality level: all its rows fixed, on the Z its QR was taken on
            space.restrict(*nullspace);
            continue;
        }
        space.hold_and_fix(level, level.rows_to_fix(space.x0));
    }
    std::pair<Vec, bool> answer;
    {
        Timed timed(least_norm_seconds);
        answer = least_norm(space, opt);
    }
    auto [x, least] = answer;
    if (timing.levels.size() == levels.size())
        for (size_t k = 0; k < levels.size(); ++k) timing.levels[k] += level_seconds[k];
    timing.least_norm += least_norm_seconds;
    result.count.qp_iterations = timing.iterations - iterations;
    result.count.qp_guessed = timing.guessed - guessed;
    result.x = x;
    result.least_norm = least;
    return result;
}

// A level whose rows do not fit the hierarchy (columns, sizes) or hold NaN, inf in A, lb > ub: the
// Python side (cascade.py) then finds and names it with levels.check_levels.
struct LevelError : std::invalid_argument {
    using std::invalid_argument::invalid_argument;
};

// What is wrong with one level's rows, in one pass (problem, row): problem 0 none, 1 NaN or inf in A,
// 2 NaN in lb or ub, 3 lb > ub (in `row`), 4 lb = +inf or ub = -inf (in `row`). Every solve runs it on
// every level (Hierarchy::check); levels.py words the problem.
std::pair<int, int> level_problem(const double* A, Eigen::Index size, const double* l, const double* u, Eigen::Index m) {
    // 0·a is 0 for a finite entry and NaN otherwise; Eigen's sum is vectorised (a loop testing
    // std::isfinite per entry took 17 µs on 44×82)
    if (size && std::isnan((Eigen::Map<const Eigen::ArrayXd>(A, size) * 0.0).sum())) return {1, 0};
    int problem = 0, row = 0;
    for (Eigen::Index i = 0; i < m; ++i) {
        int found = std::isnan(l[i]) || std::isnan(u[i]) ? 2 : l[i] > u[i] ? 3
                    : l[i] == INFINITY || u[i] == -INFINITY ? 4 : 0;
        if (found && (problem == 0 || found < problem)) {
            row = static_cast<int>(i);
            problem = found;
        }
    }
    return {problem, row};
}

using RowArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

py::tuple check_level(const RowArray& A, const RowArray& lb, const RowArray& ub) {
    if (lb.size() != ub.size()) throw std::invalid_argument("check_level: lb and ub differ in size");
    auto [problem, row] = level_problem(A.data(), A.size(), lb.data(), ub.data(), lb.size());
    return py::make_tuple(problem, row);
}

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

// The arrays as given where they already are C-contiguous arrays of T, else converted. (The solves take
// numpy arrays and convert here: pybind11's own conversion to array_t calls numpy's PyArray_FromAny even
// on an array that needs none, ~2,000 instructions an array, and a solve of the control loop has ~30.)
template <typename Converted>
Converted converted(const py::array& a) {
    if (Converted::check_(a)) return py::reinterpret_borrow<Converted>(a);
    Converted out = Converted::ensure(a);
    if (!out) throw py::error_already_set();
    return out;
}

// The levels as Python hands them (hqp.Level objects: their A, lb, ub, damping and feasible read here,
// their name where the level is screened; five lists built in Python cost the control loop ~5 µs a
// step), checked once.
struct Hierarchy {
    std::vector<Array> As, lbs, ubs;
    std::vector<double> dampings;
    std::vector<bool> feasibles;
    py::sequence given;   // the Level objects (their names: `name`)
    int n;

    Hierarchy(const py::sequence& levels, int n_) : given(levels), n(n_) {
        // (the attribute names made once, and kept to the end: a static py::str would be released after
        // the interpreter has gone)
        static const py::handle A = py::str("A").release(), lb = py::str("lb").release(), ub = py::str("ub").release(),
                                damping = py::str("damping").release(), feasible = py::str("feasible").release();
        const size_t count = py::len(levels);
        for (auto* v : {&As, &lbs, &ubs}) v->reserve(count);
        for (size_t k = 0; k < count; ++k) {
            const py::handle level = levels[k];
            As.push_back(converted<Array>(level.attr(A)));
            lbs.push_back(converted<Array>(level.attr(lb)));
            ubs.push_back(converted<Array>(level.attr(ub)));
            dampings.push_back(level.attr(damping).cast<double>());
            feasibles.push_back(level.attr(feasible).cast<bool>());
        }
    }

    std::string name(size_t k) const {   // (read where needed only: the screened levels')
        return given[k].attr("name").cast<std::string>();
    }

    size_t size() const { return As.size(); }
    int rows(size_t k) const { return static_cast<int>(lbs[k].size()); }
    int columns(size_t k) const { return rows(k) ? static_cast<int>(As[k].shape(1)) : n; }   // <= n

    void check() const {
        for (size_t k = 0; k < size(); ++k) {
            const int m = rows(k);
            if (As[k].ndim() != 2 || As[k].shape(0) != m || (m > 0 && As[k].shape(1) > n) || ubs[k].size() != m ||
                level_problem(As[k].data(), As[k].size(), lbs[k].data(), ubs[k].data(), m).first)
                throw LevelError("level " + std::to_string(k));
        }
    }

    // Each level restricted to the rows its mask keeps (nullptr: all).
    std::vector<Level> levels(const std::vector<const bool*>& keeps) const {
        std::vector<Level> out;
        out.reserve(size());
        for (size_t k = 0; k < size(); ++k) {
            const int m = rows(k);
            out.emplace_back(static_cast<int>(k), m ? As[k].data() : nullptr, m, columns(k), n, lbs[k].data(), ubs[k].data(),
                             dampings[k], feasibles[k], keeps[k]);
        }
        return out;
    }

    Vec values(size_t k, const Vec& x) const {   // A x over every row of level k
        const int m = rows(k);
        return m ? Vec(Eigen::Map<const RowMat>(As[k].data(), m, columns(k)) * x.head(columns(k))) : Vec(0);
    }

    // The answer, with the violation of every row (kept or not) at it, level after level in one array
    // (`ends`: where each level's rows end), and per level the largest (0 for none). `known` gives A x
    // for the levels whose rows the screening has just evaluated at this x (empty: not known); `rounds`,
    // where not 0, the screening's rounds. (x, violations, ends, worst, failed level or None, its daqp exit
    // flag, info), what cascade._solution reads.
    py::tuple outputs(const Result& result, const std::vector<Vec>& known = {}, int rounds = 0) const {
        std::vector<int> ends(size());
        std::vector<double> worst(size(), 0.0);
        int total = 0;
        for (size_t k = 0; k < size(); ++k) ends[k] = total += rows(k);
        Vec violations(total);
        for (size_t k = 0, at = 0; k < size(); at = ends[k++]) {
            if (rows(k) == 0) continue;
            const Vec Ax = k < known.size() && known[k].size() ? known[k] : values(k, result.x);
            Eigen::Map<const Vec> lb(lbs[k].data(), rows(k)), ub(ubs[k].data(), rows(k));
            auto w = violations.segment(at, rows(k));
            w = (lb - Ax).cwiseMax(Ax - ub).cwiseMax(0.0);
            worst[k] = w.maxCoeff();
        }
        // Solution.info as it is; its keys made once (and kept to the end, as Hierarchy's attribute names)
        static const py::handle keys[] = {py::str("qp_solves").release(), py::str("qp_iterations").release(),
                                          py::str("qp_guessed").release(), py::str("fallbacks").release(),
                                          py::str("least_distance").release(), py::str("repaired").release(),
                                          py::str("least_norm").release(), py::str("split").release(),
                                          py::str("screening_rounds").release()};
        const py::object values[] = {py::int_(result.count.qp_solves), py::int_(result.count.qp_iterations),
                                     py::int_(result.count.qp_guessed), py::int_(result.count.fallbacks),
                                     py::int_(result.count.least_distance), py::int_(result.count.repaired),
                                     py::bool_(result.least_norm), py::int_(result.split),
                                     rounds ? py::object(py::int_(rounds)) : py::object()};
        py::dict info;
        for (size_t i = 0; i < std::size(keys); ++i)
            if (values[i] && PyDict_SetItem(info.ptr(), keys[i].ptr(), values[i].ptr())) throw py::error_already_set();
        return py::make_tuple(result.x, std::move(violations), std::move(ends), std::move(worst),
                              result.failed_level < 0 ? py::object(py::none()) : py::int_(result.failed_level),
                              result.failed_exitflag, std::move(info));
    }
};

py::tuple solve_py(const py::sequence& levels, int n, bool fallback, py::object interior_point, int ldp_min_rows,
                  std::vector<int> failing_levels, int daqp_fault) {
    const Hierarchy h(levels, n);
    h.check();
    timing.start_solve(h.size());
    Options opt{fallback, std::move(interior_point), ldp_min_rows, std::move(failing_levels),
                static_cast<DaqpFault>(daqp_fault)};
    return h.outputs(solve(h.levels(std::vector<const bool*>(h.size(), nullptr)), n, opt));
}

// WorkingSetSolver's screening (screening.py says why the answer is the full hierarchy's): the levels
// with an inequality row are screened, solved first with their equality rows and the rows that `memory`
// holds for them (those active at the last solve of a level of that name and size; none at first); the
// left-out rows that the answer violates are added back, again until none is (every row after
// max_rounds); where that fails, the full hierarchy with the PIQP fallback. `memory` then gets, per
// screened level, the rows active at the answer (not after a failure); its warm starts start daqp (and
// are forgotten first without `warm_start`). info["screening_rounds"] says how many rounds it took.
py::tuple screened_solve_py(const py::sequence& levels, int n, int max_rounds, py::object interior_point,
                           int ldp_min_rows, std::vector<int> failing_levels, int daqp_fault, Screening& memory,
                           bool warm_start) {
    const Hierarchy h(levels, n);
    h.check();
    timing.start_solve(h.size());
    if (!warm_start) memory.warm = WarmStarts{};
    std::vector<std::vector<char>> keeps(h.size());   // per screened level, the rows solved with
    for (size_t k = 0; k < h.size(); ++k) {
        const double *lb = h.lbs[k].data(), *ub = h.ubs[k].data();
        const int m = h.rows(k);
        if (std::equal(lb, lb + m, ub)) continue;   // equality rows only: not screened
        const auto before = memory.active.find({h.name(k), m});
        keeps[k].resize(m);
        for (int i = 0; i < m; ++i) keeps[k][i] = lb[i] == ub[i] || (before != memory.active.end() && before->second[i]);
    }
    Options opt{false, interior_point, ldp_min_rows, failing_levels, static_cast<DaqpFault>(daqp_fault), &memory.warm};
    Result result;
    JointStart start;
    int rounds = 0;
    std::vector<Vec> values(h.size());
    while (true) {
        ++rounds;
        std::vector<const bool*> masks(h.size(), nullptr);
        for (size_t k = 0; k < h.size(); ++k)
            if (!keeps[k].empty() && std::find(keeps[k].begin(), keeps[k].end(), 0) != keeps[k].end())
                masks[k] = reinterpret_cast<const bool*>(keeps[k].data());
        result = solve(h.levels(masks), n, opt, &start);
        if (result.failed_level >= 0) {
            // Without screening, and with the fallback: daqp often solves on all rows what it called
            // infeasible on the screened ones (05_12 at 3.7 s).
            opt.fallback = true;
            result = solve(h.levels(std::vector<const bool*>(h.size(), nullptr)), n, opt, &start);
            return h.outputs(result, {}, rounds);
        }
        bool added = false;
        for (size_t k = 0; k < h.size(); ++k) {
            if (keeps[k].empty()) continue;
            values[k] = h.values(k, result.x);
            const double *lb = h.lbs[k].data(), *ub = h.ubs[k].data();
            for (int i = 0; i < h.rows(k); ++i) {
                const double Ax = values[k][i], tol = FEASIBILITY_TOL * (1.0 + std::abs(Ax));
                if (!keeps[k][i] && (Ax < lb[i] - tol || Ax > ub[i] + tol)) {
                    keeps[k][i] = 1;
                    added = true;
                }
            }
        }
        if (!added) break;
        if (rounds >= max_rounds)   // give up screening: every row
            for (auto& keep : keeps) std::fill(keep.begin(), keep.end(), 1);
    }
    for (size_t k = 0; k < h.size(); ++k) {
        if (keeps[k].empty()) continue;
        std::vector<char>& active = memory.active[{h.name(k), h.rows(k)}];
        active.resize(h.rows(k));
        const double *lb = h.lbs[k].data(), *ub = h.ubs[k].data();
        for (int i = 0; i < h.rows(k); ++i) {
            const double Ax = values[k][i], tol = ACTIVE_TOL * (1.0 + std::abs(Ax));
            active[i] = Ax <= lb[i] + tol || Ax >= ub[i] - tol;
        }
    }
    return h.outputs(result, values, rounds);
}

// daqp's C API from the extension module that `import daqp` loaded, and a check of the struct layout.
void bind_daqp() {
    std::string path = py::module_::import("daqp").attr("__file__").cast<std::string>();
    void* handle = dlopen(path.c_str(), RTLD_NOW | RTLD_NOLOAD);
    if (!handle) handle = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (!handle) throw std::runtime_error("cannot open daqp's library " + path + ": " + dlerror());
    daqp_quadprog = reinterpret_cast<daqp_quadprog_fn>(dlsym(handle, "daqp_quadprog"));
    daqp_default_settings = reinterpret_cast<daqp_default_settings_fn>(dlsym(handle, "daqp_default_settings"));
    if (!daqp_quadprog || !daqp_default_settings)
        throw std::runtime_error(path + " does not export daqp_quadprog / daqp_default_settings (daqp 0.11.0 does)");
    // min ½‖y‖² − y₀ s.t. y₀ + y₁ = 0.5 and y₁ >= 0.1: y = (0.4, 0.1).
    Mat H = Mat::Identity(2, 2);
    Vec f(2), bu(2), bl(2), y;
    f << -1.0, 0.0;
    RowMat A(2, 2);
    A << 1.0, 1.0, 0.0, 1.0;
    bu << 0.5, BIG;
    bl << 0.5, 0.1;
    std::vector<int> sense{5, 0};
    int flag = daqp_solve(H, f, A, bu, bl, sense, 1e-10, y);
    if (flag < 1 || std::abs(y[0] - 0.4) > 1e-9 || std::abs(y[1] - 0.1) > 1e-9)
        throw std::runtime_error("daqp's C API at " + path + " does not answer as daqp 0.11.0 does "
                                 "(pyproject.toml pins daqp==0.11.0): exit flag " + std::to_string(flag));
}

}  // namespace

PYBIND11_MODULE(_cascade, m) {
    m.doc() = "The fast HQP cascade (see dynamimic.hqp.cascade).";
    bind_daqp();
    m.def("solve", &solve_py, py::arg("levels"), py::arg("n"), py::arg("fallback"), py::arg("interior_point"),
          py::arg("ldp_min_rows"), py::arg("failing_levels"), py::arg("daqp_fault"));
    py::class_<Screening>(m, "Screening", "A WorkingSetSolver's memory of the rows active at its last answer and at its QPs.")
        .def(py::init<>());
    m.def("screened_solve", &screened_solve_py, py::arg("levels"), py::arg("n"), py::arg("max_rounds"),
          py::arg("interior_point"), py::arg("ldp_min_rows"), py::arg("failing_levels"), py::arg("daqp_fault"),
          py::arg("memory"), py::arg("warm_start"));
    m.def("check_level", &check_level, py::arg("A"), py::arg("lb"), py::arg("ub"));
    py::register_exception<LevelError>(m, "LevelError", PyExc_ValueError);
    m.def("timing", [] { return py::dict(py::arg("daqp") = timing.daqp, py::arg("factorisations") = timing.factorisations); },
          "Seconds spent so far in daqp and in the factorisations (QR, Cholesky, reflectors).");
    m.def("reset_timing", [] { timing = Timing{}; });
    m.def("last_level_times", [] { return py::make_tuple(timing.levels, timing.least_norm); },
          "The last solve's seconds per level (summed over its screening rounds; the levels solved jointly "
          "with the first of them count as it) and in its least-norm step.");
}
