// Part of the compiled cascade (cascade.cpp): the rows of one level (Level), selections and widenings.
#pragma once

#include "common.h"

namespace {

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

}  // namespace
