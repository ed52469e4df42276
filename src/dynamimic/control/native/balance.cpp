// The balance task's target (control/balance.py says what it is), and its rows' right-hand side, compiled:
// it runs at every control step on 2-vectors, and in Python floats it took ~30 µs of a standing step of
// ~270 µs. Written as Python evaluated it, operation for operation (Python's max and min, its ** as
// libm's pow, its tuple order), and compiled without contraction into fused multiply-adds (setup.py), so
// that the target is the same to the bit. The hulls of the soles come from Python (scipy's qhull), called back where a sole moved.

#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <array>
#include <cmath>
#include <map>
#include <optional>
#include <stdexcept>
#include <utility>
#include <vector>

#include "arrays.h"
#include "com_pd.h"

namespace py = pybind11;

namespace {

using dynamimic::vector_view;
using dynamimic::view;
using XY = std::array<double, 2>;
using Edge = std::array<double, 3>;         // (n_x, n_y, c): n·x + c <= 0 inside
using Placement = std::array<double, 12>;   // a frame's placement: R's rows, then p

// Python's float ** float, libm's pow: gcc would replace pow(x, 2.0) by x * x, which rounds otherwise at
// ~0.1 % of values.
double python_pow(double x, double y) {
    volatile double exponent = y;
    return std::pow(x, exponent);
}

// Python's max(a, b) and min(a, b): the first unless the second is larger (smaller).
double py_max(double a, double b) { return b > a ? b : a; }
double py_min(double a, double b) { return b < a ? b : a; }

// Python's a > b for tuples of floats: decided by the first entries that differ.
bool tuple_greater(const std::array<double, 3>& a, const std::array<double, 3>& b) {
    for (size_t i = 0; i < a.size(); ++i)
        if (!(a[i] == b[i])) return a[i] > b[i];
    return false;
}

struct Motion {   // an x-y point, its rate and its acceleration
    XY p, v, a;
};

struct MinJerk {
    double s, rate, curve;
};

MinJerk min_jerk(double u, double span) {   // tasks.min_jerk
    return {python_pow(u, 3.0) * (10.0 - 15.0 * u + 6.0 * u * u), 30.0 * u * u * python_pow(1.0 - u, 2.0) / span,
            60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / python_pow(span, 2.0)};
}

// How far (x, y) lies outside the shrunk hull's most violated edge (<= 0 inside).
double excess(const std::vector<Edge>& edges, double x, double y) {
    double worst = edges[0][0] * x + edges[0][1] * y + edges[0][2];
    for (size_t i = 1; i < edges.size(); ++i) worst = py_max(worst, edges[i][0] * x + edges[i][1] * y + edges[i][2]);
    return worst;
}

// Nothing where p lies inside the shrunk hull (balance._hull_edges: its edges and the centre of its
// vertices), else a point of its boundary (its centre if the margin leaves nothing): p projected onto
// the most violated edge until none is (a step or two for the 4-8 edges of the soles' hull); if that
// does not converge, the point of the segment to the centre where it enters the polygon (bisection).
// That is the nearest point where one edge is violated and the foot of the perpendicular lies on the
// polygon; off a corner it can lie farther (a point 20 cm out of a 30 cm pentagon: up to 6 cm).
std::optional<XY> projected(const XY& p, const std::vector<Edge>& edges, const XY& centre) {
    if (edges.empty()) throw std::invalid_argument("projected: a hull needs edges");
    double x = p[0], y = p[1];
    if (excess(edges, x, y) <= 0.0) return std::nullopt;
    const double cx = centre[0], cy = centre[1];
    if (excess(edges, cx, cy) > 0.0) return XY{cx, cy};
    for (int round = 0; round < 8; ++round) {
        std::array<double, 3> worst{};   // (excess, n_x, n_y) of the most violated edge, as Python's max of tuples
        for (size_t i = 0; i < edges.size(); ++i) {
            const std::array<double, 3> e{edges[i][0] * x + edges[i][1] * y + edges[i][2], edges[i][0], edges[i][1]};
            if (i == 0 || tuple_greater(e, worst)) worst = e;
        }
        if (worst[0] <= 1e-12) break;
        x = x - worst[0] * worst[1];
        y = y - worst[0] * worst[2];
    }
    if (excess(edges, x, y) > 1e-9) {
        double lo = 0.0, hi = 1.0;
        const double dx = p[0] - cx, dy = p[1] - cy;
        for (int i = 0; i < 40; ++i) {
            const double mid = (lo + hi) / 2.0;
            if (excess(edges, cx + mid * dx, cy + mid * dy) <= 0.0)
                lo = mid;
            else
                hi = mid;
        }
        x = cx + lo * dx;
        y = cy + lo * dy;
    }
    return XY{x, y};
}

// The constants of balance.py.
struct BalanceSettings {
    double start_blend, across_limit, shift_preview, shift_lead, switch_blend, max_step, hull_tolerance;
};

// The target of balance.BalanceTask, with its memory of the previous steps: the start's COM, the support
// and target of the last call, the switches being blended and the hulls of the soles. The soles are the
// robot's contacts, in its order; `schedule_soles` gives each contact schedule's sole.
class BalanceTarget {
  public:
    BalanceTarget(std::vector<std::array<double, 3>> centroids, std::vector<int> schedule_soles,
                  const BalanceSettings& settings)
        : centroids_(std::move(centroids)), schedule_soles_(std::move(schedule_soles)), settings_(settings),
          placements_(centroids_.size()) {
        for (int sole : schedule_soles_)
            if (sole < 0 || sole >= static_cast<int>(centroids_.size()))
                throw std::invalid_argument("BalanceTarget: a schedule's sole is not one of the robot's soles");
    }

    // (c*, ċ*, c̈*), 3 floats each, at t: `c`, `cd`, `cdd` the reference COM's; `ends` per schedule the end
    // of its contact window at t, or None; `poses` per sole its (R, p); `com` the COM now; `hull`,
    // (soles) -> (edges, centre), balance._hull_edges of the hull of their vertices. (Given at each call:
    // kept here, a bound method of the task would make a cycle that Python's collector cannot see.)
    py::tuple target(double t, py::handle c_in, py::handle cd_in, py::handle cdd_in, const py::list& ends,
                     const py::list& poses, py::handle com_in, const py::function& hull) {
        const Target x = computed(t, c_in, cd_in, cdd_in, ends, poses, com_in, hull, "BalanceTarget.target");
        return py::make_tuple(x[0], x[1], x[2]);
    }

    // The balance task's rows' right-hand side: the COM's PD (com_pd, gains kp and kd) on x and y toward the
    // target, `vcom` and `acom` the COM's rate and drift now (the other arguments: target's).
    Eigen::VectorXd rows(double t, py::handle c_in, py::handle cd_in, py::handle cdd_in, const py::list& ends,
                         const py::list& poses, py::handle com_in, const py::function& hull, py::handle vcom_in,
                         py::handle acom_in, double kp, double kd) {
        const char* who = "BalanceTarget.rows";
        const Target x = computed(t, c_in, cd_in, cdd_in, ends, poses, com_in, hull, who);
        std::vector<py::object> keep;
        const auto com = vector_view(com_in, 3, "the COM needs 3 entries", keep, who);
        const auto vcom = vector_view(vcom_in, 3, "the COM's rate needs 3 entries", keep, who);
        const auto acom = vector_view(acom_in, 3, "the COM's drift needs 3 entries", keep, who);
        Eigen::VectorXd rhs(2);
        for (int a = 0; a < 2; ++a) rhs[a] = dynamimic::com_pd(kp, kd, x[0][a], x[1][a], x[2][a], com[a], vcom[a], acom[a]);
        return rhs;
    }

  private:
    using Target = std::array<std::array<double, 3>, 3>;   // (c*, ċ*, c̈*)

    Target computed(double t, py::handle c_in, py::handle cd_in, py::handle cdd_in, const py::list& ends,
                    const py::list& poses, py::handle com_in, const py::function& hull, const char* who) {
        std::vector<py::object> keep;
        const auto c = vector_view(c_in, 3, "the reference COM needs 3 entries", keep, who);
        const auto cd = vector_view(cd_in, 3, "the reference COM's rate needs 3 entries", keep, who);
        const auto cdd = vector_view(cdd_in, 3, "the reference COM's acceleration needs 3 entries", keep, who);
        if (ends.size() != schedule_soles_.size()) throw std::invalid_argument(std::string(who) + ": one end a schedule");
        std::vector<int> frames;   // the soles in contact, in the schedules' order
        std::vector<double> frame_ends;
        for (size_t i = 0; i < schedule_soles_.size(); ++i) {
            if (ends[i].is_none()) continue;
            frames.push_back(schedule_soles_[i]);
            frame_ends.push_back(ends[i].cast<double>());
        }
        if (frames.empty()) return {{{c[0], c[1], c[2]}, {cd[0], cd[1], cd[2]}, {cdd[0], cdd[1], cdd[2]}}};
        read_placements(poses, keep);
        if (!start_) {
            const auto com = vector_view(com_in, 3, "the COM needs 3 entries", keep, who);
            start_ = XY{com[0], com[1]};
        }
        const Shift shift = weight_shift(t, frames, frame_ends);
        Motion point = support_point(shift, {c[0], c[1], cd[0], cd[1], cdd[0], cdd[1]}, hull);
        if (t < settings_.start_blend) point = start_blended(t, point);
        const Support support{frames, shift.stance};
        point = from_switch(t, support, point);
        if (const auto held = inside(point.p, frames, hull)) point = {*held, {0.0, 0.0}, {0.0, 0.0}};   // at rest
        last_ = Last{support, t, point.p, point.v};
        return {{{point.p[0], point.p[1], c[2]}, {point.v[0], point.v[1], cd[2]}, {point.a[0], point.a[1], cdd[2]}}};
    }

    using Support = std::pair<std::vector<int>, std::vector<int>>;   // the soles in contact, the stance soles
    // Before a sole lifts (the others staying): the share in [0, 1] of the target moved onto the stance
    // soles, its two rates, and those soles.
    struct Shift {
        double share = 0.0, rate = 0.0, curve = 0.0;
        std::vector<int> stance;
    };
    struct Last {
        Support support;
        double t;
        XY p, v;
    };
    struct Hull {
        std::vector<Placement> placements;   // of its soles, when it was made
        std::vector<Edge> edges;
        XY centre;
    };

    void read_placements(const py::list& poses, std::vector<py::object>& keep) {
        const char* who = "BalanceTarget.target";
        if (poses.size() != placements_.size()) throw std::invalid_argument(std::string(who) + ": one pose a sole");
        for (size_t i = 0; i < placements_.size(); ++i) {
            const auto pose = poses[i].cast<py::tuple>();
            if (pose.size() != 2) throw std::invalid_argument(std::string(who) + ": a pose is (R, p)");
            const auto R = view(pose[0], 3, 3, "R must be 3 × 3", keep, who);
            const auto p = vector_view(pose[1], 3, "p needs 3 entries", keep, who);
            Placement& M = placements_[i];
            for (int r = 0; r < 3; ++r)
                for (int k = 0; k < 3; ++k) M[3 * r + k] = R(r, k);
            for (int k = 0; k < 3; ++k) M[9 + k] = p[k];
        }
    }

    Shift weight_shift(double t, const std::vector<int>& frames, const std::vector<double>& ends) const {
        std::vector<size_t> lifting;
        for (size_t i = 0; i < frames.size(); ++i)
            if (ends[i] - t < settings_.shift_preview) lifting.push_back(i);
        Shift shift;
        if (lifting.size() != 1 || frames.size() < 2) return shift;
        const double span = settings_.shift_preview - settings_.shift_lead;
        double u = (t - (ends[lifting[0]] - settings_.shift_preview)) / span;
        for (int f : frames)
            if (f != frames[lifting[0]]) shift.stance.push_back(f);
        if (u >= 1.0) {
            shift.share = 1.0;
            return shift;
        }
        u = py_max(u, 0.0);
        shift.share = u * u * (3.0 - 2.0 * u);
        shift.rate = 6.0 * u * (1.0 - u) / span;
        shift.curve = (6.0 - 12.0 * u) / python_pow(span, 2.0);
        return shift;
    }

    // The target before the start blend, the switches and the hull, from the reference COM's x, y, ẋ, ẏ, ẍ, ÿ
    // `com`. The soles stand still while in contact, so the point moves only through λ and the weight shift.
    Motion support_point(const Shift& shift, const std::array<double, 6>& com, const py::function& hull) {
        const auto [cx, cy, vx, vy, wx, wy] = com;
        std::vector<XY> centres;
        for (size_t i = 0; i < centroids_.size(); ++i) {
            const Placement& M = placements_[i];
            const auto [x, y, z] = centroids_[i];
            centres.push_back({M[0] * x + M[1] * y + M[2] * z + M[9], M[3] * x + M[4] * y + M[5] * z + M[10]});
        }
        Motion m;
        if (centres.size() == 2) {
            const auto [x0, y0] = centres[0];
            const auto [x1, y1] = centres[1];
            const double ax = x1 - x0, ay = y1 - y0;
            const double scale = py_max(ax * ax + ay * ay, 1e-12);
            const double lam = ((cx - x0) * ax + (cy - y0) * ay) / scale;
            const bool between = 0.0 < lam && lam < 1.0;
            const double rate = between ? (vx * ax + vy * ay) / scale : 0.0;
            const double curve = between ? (wx * ax + wy * ay) / scale : 0.0;
            const double along = py_min(py_max(lam, 0.0), 1.0);
            m = {{x0 + along * ax, y0 + along * ay}, {rate * ax, rate * ay}, {curve * ax, curve * ay}};
            const double norm = std::sqrt(scale);
            const double nx = -ay / norm, ny = ax / norm;
            const double across = (cx - x0) * nx + (cy - y0) * ny;
            if (std::abs(across) < settings_.across_limit) {
                const double v_across = vx * nx + vy * ny, a_across = wx * nx + wy * ny;
                m.p = {m.p[0] + across * nx, m.p[1] + across * ny};
                m.v = {m.v[0] + v_across * nx, m.v[1] + v_across * ny};
                m.a = {m.a[0] + a_across * nx, m.a[1] + a_across * ny};
            } else {
                const double offset = std::copysign(settings_.across_limit, across);
                m.p = {m.p[0] + offset * nx, m.p[1] + offset * ny};
            }
        } else {
            double sx = 0.0, sy = 0.0;
            for (const XY& centre : centres) {
                sx = sx + centre[0];
                sy = sy + centre[1];
            }
            const double count = static_cast<double>(centres.size());
            m = {{sx / count, sy / count}, {0.0, 0.0}, {0.0, 0.0}};
        }
        if (shift.share > 0.0) {
            if (const auto goal = inside(m.p, shift.stance, hull)) {
                const double s = shift.share, gx = (*goal)[0] - m.p[0], gy = (*goal)[1] - m.p[1];
                return {{m.p[0] + s * gx, m.p[1] + s * gy},
                        {(1.0 - s) * m.v[0] + shift.rate * gx, (1.0 - s) * m.v[1] + shift.rate * gy},
                        {(1.0 - s) * m.a[0] - 2.0 * shift.rate * m.v[0] + shift.curve * gx,
                         (1.0 - s) * m.a[1] - 2.0 * shift.rate * m.v[1] + shift.curve * gy}};
            }
        }
        return m;
    }

    // The reference's start blend (ReferenceTrajectory.blend) of the point from the start's COM.
    Motion start_blended(double t, const Motion& point) const {
        const double duration = settings_.start_blend;
        const MinJerk j = min_jerk(t / duration, duration);
        const auto [x, y] = point.p;
        const auto [vx, vy] = point.v;
        const auto [ax, ay] = point.a;
        const auto [x0, y0] = *start_;
        const double dx = x - x0, dy = y - y0;
        return {{x0 + j.s * dx, y0 + j.s * dy}, {j.s * vx + j.rate * dx, j.s * vy + j.rate * dy},
                {j.s * ax + 2.0 * j.rate * vx + j.curve * dx, j.s * ay + 2.0 * j.rate * vy + j.curve * dy}};
    }

    // The point made continuous where the support changes: the gap at each change fades out over
    // switch_blend, on top of those still fading. (After a time with no sole in contact, where no target
    // is kept, the gap is from where the target was.)
    Motion from_switch(double t, const Support& support, Motion point) {
        if (!switches_.empty()) {
            std::vector<std::pair<double, XY>> fading;
            for (const auto& s : switches_)
                if (t - s.first < settings_.switch_blend) fading.push_back(s);
            switches_ = std::move(fading);
            point = blended(t, point, switches_.begin());
        }
        if (last_ && last_->support != support) {
            const double since = t - last_->t;
            const double ahead = since <= settings_.max_step ? since : 0.0;
            switches_.push_back({t, {last_->p[0] + last_->v[0] * ahead - point.p[0],
                                     last_->p[1] + last_->v[1] * ahead - point.p[1]}});
            point = blended(t, point, switches_.end() - 1);
        }
        return point;
    }

    // the point plus the fading gaps of the switches from `first` on
    Motion blended(double t, Motion point, std::vector<std::pair<double, XY>>::const_iterator first) const {
        for (auto it = first; it != switches_.end(); ++it) {
            const auto [t0, offset] = *it;
            const auto [ox, oy] = offset;
            const MinJerk j = min_jerk((t - t0) / settings_.switch_blend, settings_.switch_blend);
            point = {{point.p[0] + (1.0 - j.s) * ox, point.p[1] + (1.0 - j.s) * oy},
                     {point.v[0] - j.rate * ox, point.v[1] - j.rate * oy},
                     {point.a[0] - j.curve * ox, point.a[1] - j.curve * oy}};
        }
        return point;
    }

    // p projected into the hull of these soles, shrunk by the margin (nothing where it is inside)
    std::optional<XY> inside(const XY& p, const std::vector<int>& frames, const py::function& hull) {
        const Hull& made = support(frames, hull);
        return projected(p, made.edges, made.centre);
    }

    // The hull of these soles, made again where a sole has moved (an entry of its placement) more than
    // hull_tolerance from where it was: a contact's drift is a fraction of a millimetre.
    const Hull& support(const std::vector<int>& frames, const py::function& hull) {
        auto found = hulls_.find(frames);
        if (found != hulls_.end() && !moved(found->second, frames)) return found->second;
        py::tuple made = hull(py::cast(frames));
        if (made.size() != 2) throw std::invalid_argument("BalanceTarget: the hull callback gives (edges, centre)");
        Hull kept{{}, made[0].cast<std::vector<Edge>>(), made[1].cast<XY>()};
        for (int f : frames) kept.placements.push_back(placements_[f]);
        return hulls_[frames] = std::move(kept);
    }

    bool moved(const Hull& hull, const std::vector<int>& frames) const {
        for (size_t i = 0; i < frames.size(); ++i) {
            const Placement &was = hull.placements[i], &now = placements_[frames[i]];
            double most = std::abs(was[0] - now[0]);
            for (size_t k = 1; k < was.size(); ++k) most = py_max(most, std::abs(was[k] - now[k]));
            if (most > settings_.hull_tolerance) return true;
        }
        return false;
    }

    std::vector<std::array<double, 3>> centroids_;   // per sole, its vertices' centroid in its frame
    std::vector<int> schedule_soles_;
    BalanceSettings settings_;
    std::vector<Placement> placements_;   // per sole, at this call
    std::optional<XY> start_;
    std::optional<Last> last_;
    std::vector<std::pair<double, XY>> switches_;   // (t, offset) of the support's changes being blended
    std::map<std::vector<int>, Hull> hulls_;
};

}  // namespace

namespace dynamimic {

void bind_balance(py::module_& m) {
    m.def("projected", &projected, py::arg("p"), py::arg("edges"), py::arg("centre"));
    py::class_<BalanceTarget>(m, "BalanceTarget")
        .def(py::init([](std::vector<std::array<double, 3>> centroids, std::vector<int> schedule_soles,
                         double start_blend, double across_limit, double shift_preview, double shift_lead,
                         double switch_blend, double max_step, double hull_tolerance) {
                 const BalanceSettings settings{start_blend,  across_limit, shift_preview, shift_lead,
                                                switch_blend, max_step,     hull_tolerance};
                 return BalanceTarget(std::move(centroids), std::move(schedule_soles), settings);
             }),
             py::arg("centroids"), py::arg("schedule_soles"), py::arg("start_blend"),
             py::arg("across_limit"), py::arg("shift_preview"), py::arg("shift_lead"), py::arg("switch_blend"),
             py::arg("max_step"), py::arg("hull_tolerance"))
        .def("target", &BalanceTarget::target, py::arg("t"), py::arg("c"), py::arg("cd"), py::arg("cdd"),
             py::arg("ends"), py::arg("poses"), py::arg("com"), py::arg("hull"))
        .def("rows", &BalanceTarget::rows, py::arg("t"), py::arg("c"), py::arg("cd"), py::arg("cdd"), py::arg("ends"),
             py::arg("poses"), py::arg("com"), py::arg("hull"), py::arg("vcom"), py::arg("acom"), py::arg("kp"),
             py::arg("kd"));
}

}  // namespace dynamimic
