// Part of the compiled cascade (cascade.cpp): nullspaces: the column-pivoted QR and its reflectors, damped least squares.
#pragma once

#include "repair.h"

namespace {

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

}  // namespace
