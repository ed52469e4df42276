// The fast hierarchical solver (see dynamimic/hqp/cascade.py for the method and its tolerances).
//
// The solution set of the levels solved so far is kept as x = x0 + Z z (Z orthonormal) intersected
// with the held inequality rows; each level is solved on z by one column-pivoted QR (equality levels
// whose least-squares answer keeps the held rows) or a small QP (daqp), after which its rows with a
// unique value are fixed through the nullspace and the others join the held rows. The last-resort QP
// solver (PIQP) stays in Python and is called back. Compiled because the Python version spent most of
// its time around the factorisations, not in them (bench/step.py: 3.1 of the demo's 4.0 ms per step).
//
// The parts, in the order they build on each other: common.h, levels.h, daqp_qp.h, repair.h,
// nullspace.h, solution_set.h, level_qps.h; here the cascade itself and the Python binding.

#include "common.h"
#include "levels.h"
#include "daqp_qp.h"
#include "repair.h"
#include "nullspace.h"
#include "solution_set.h"
#include "level_qps.h"

namespace {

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
