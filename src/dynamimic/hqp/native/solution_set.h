// Part of the compiled cascade (cascade.cpp): the solution set of the levels solved so far (x = x0 + Z z, held rows).
#pragma once

#include "nullspace.h"

namespace {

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

}  // namespace
