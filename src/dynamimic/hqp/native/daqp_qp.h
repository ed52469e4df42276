// Part of the compiled cascade (cascade.cpp): daqp's QPs, with warm starts (daqp_abi.h: its C API, loaded at run time).
#pragma once

#include "levels.h"

namespace {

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

}  // namespace
