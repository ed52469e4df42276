// The numerical rows of a control step that numpy built in many small operations (control/contacts.py
// and control/inverse_dynamics.py say what they are), compiled: at about a microsecond an operation,
// those took a third of the demo's step.
//
// PhysicalRows: the rows that make a step physical, for one set of soles in contact. Given M and b
// (Pinocchio's), the joint velocities v and per sole its Jacobian J (6 × nv, world-aligned), classical
// acceleration drift and placement (p, R), `fill` writes, into arrays that Python sees in place (its
// levels are made once for a set of soles, and refilled at each step: new arrays and levels at every
// step, and the numpy slices around them, cost ~20 µs of a standing step, ~30 of the demo's),
//   the dynamics' rows [M, −Σ Jᵀ G B · unit] on x = (q̈, ρ) (ρ the soles' force variables in their order,
//     in units of `unit` N),
//   the contacts' acceleration rows J q̈ = rhs, per sole (on q̈ alone: the leading variables of x)
//     rhs = −drift − kd J v − kp [p − p_anchor; log3(R R_anchorᵀ)],
//   the torque-limit rows: the actuated rows of the dynamics in shares of each limit, τ_j / limit_j =
//     scale_j (dyn_j x + b_j) within [−1, 1],
//   and per sole its vertices' positions p + R v_i (world);
// and `outcome` reads the answer x back: τ, the vertex forces and their ZMP,
// with G B = [B_1 … B_np; [r_1]× B_1 … [r_np]× B_np], r_i = R v_i the lever arms of the vertices in world
// axes and B_i the per-vertex generators (the friction pyramid's, or I₃): SoleRows holds a sole's.
//
// braking_bound and JointLimits: the joint-limit level's bounds on q̈ (inverse_dynamics.braking_bound
// says what they are; JointLimits.fill writes them in place too). Written as numpy evaluates them,
// operation for operation, and compiled without contraction into fused multiply-adds (setup.py), so that
// the bounds are the same to the bit; min and max let a NaN through, as numpy's do, for the level check
// to find.
//
// PosturePD, ComPD and OperationalRows: the posture, COM and operational tasks' rows. advance: the loop's velocity update.
//
// largest_excess: how far some values leave their bounds at most, for the loop's checks.

#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <Eigen/Dense>
#include <array>
#include <cmath>

#include "arrays.h"
#include "com_pd.h"

namespace py = pybind11;
using Mat = Eigen::MatrixXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Vec = Eigen::VectorXd;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;

namespace {

using dynamimic::Float64;
using dynamimic::float64;
using dynamimic::VecView;
using dynamimic::vector_view;
using dynamimic::View;
using dynamimic::view;

Mat3 skew(const Vec3& e) {
    Mat3 S;
    S << 0.0, -e.z(), e.y(), e.z(), 0.0, -e.x(), -e.y(), e.x(), 0.0;
    return S;
}

class SoleRows {
  public:
    SoleRows(const Mat& vertices, const Mat& per_vertex, const Vec3& anchor_translation, const Mat3& anchor_rotation,
             double kp, double kd)
        : vertices_(vertices), per_vertex_(per_vertex), anchor_p_(anchor_translation), anchor_R_(anchor_rotation),
          kp_(kp), kd_(kd) {
        if (vertices.cols() != 3 || per_vertex.rows() != 3)
            throw std::invalid_argument("SoleRows: vertices must be np × 3 and the generators 3 × k");
    }
    Eigen::Index forces() const { return vertices_.rows() * per_vertex_.cols(); }
    Eigen::Index vertices() const { return vertices_.rows(); }

    // This sole's acceleration rows' rhs, its −Jᵀ G B · unit (the force columns of the dynamics) and its
    // vertices' positions, written into the blocks given.
    void fill(const RowMat& J, const Vec& drift, const Vec3& p, const Mat3& R, const Vec& v, double unit,
              Eigen::Ref<Vec> rhs, Eigen::Ref<RowMat> dynamics_columns, RowMat& positions) const {   // positions: np × 3
        Eigen::Matrix<double, 6, 1> r6 = -drift - kd_ * (J * v);
        r6.head<3>() -= kp_ * (p - anchor_p_);
        const Eigen::AngleAxisd error(R * anchor_R_.transpose());   // log3: the rotation vector
        r6.tail<3>() -= kp_ * error.angle() * error.axis();
        rhs = r6;
        const Eigen::Index np = vertices_.rows(), k = per_vertex_.cols();
        Mat GB(6, np * k);
        for (Eigen::Index i = 0; i < np; ++i) {
            const Vec3 r = R * vertices_.row(i).transpose();
            GB.block(0, i * k, 3, k) = per_vertex_;
            GB.block(3, i * k, 3, k) = skew(r) * per_vertex_;
            positions.row(i) = (p + r).transpose();
        }
        const Mat JtGB = J.transpose() * GB * unit;
        dynamics_columns = -JtGB;
    }

    // (np, 3) vertex forces f_i = B_i ρ_i from this sole's force variables ρ, in N.
    RowMat vertex_forces(const Vec& rho) const {
        const Eigen::Index np = vertices_.rows(), k = per_vertex_.cols();
        RowMat f(np, 3);
        for (Eigen::Index i = 0; i < np; ++i) f.row(i) = (per_vertex_ * rho.segment(i * k, k)).transpose();
        return f;
    }

  private:
    Mat vertices_, per_vertex_;
    Vec3 anchor_p_;
    Mat3 anchor_R_;
    double kp_, kd_;
};

class PhysicalRows {
  public:
    PhysicalRows(std::vector<SoleRows> soles, int nv, double unit, std::vector<Eigen::Index> torque_rows, const Vec& tau_scale)
        : soles_(std::move(soles)), nv_(nv), unit_(unit), torque_rows_(std::move(torque_rows)), tau_scale_(tau_scale) {
        if (static_cast<Eigen::Index>(torque_rows_.size()) != tau_scale_.size())
            throw std::invalid_argument("PhysicalRows: one torque scale a torque row");
        for (Eigen::Index row : torque_rows_)
            if (row < 6 || row >= nv) throw std::invalid_argument("PhysicalRows: a torque row must be an actuated row of v");
        n_ = nv;
        for (const SoleRows& sole : soles_) n_ += sole.forces();
        // (sized once: Python sees them through views, which `fill` refills)
        const Eigen::Index c = static_cast<Eigen::Index>(soles_.size()), m = tau_scale_.size();
        dynamics_ = RowMat::Zero(nv_, n_);
        contacts_ = RowMat::Zero(6 * c, nv_);
        contact_rhs_ = Vec::Zero(6 * c);
        free_flyer_rhs_ = Vec::Zero(6);
        torque_ = RowMat::Zero(m, n_);
        torque_lo_ = Vec::Zero(m);
        torque_hi_ = Vec::Zero(m);
        for (const SoleRows& sole : soles_) positions_.push_back(RowMat::Zero(sole.vertices(), 3));
    }
    Eigen::Index variables() const { return n_; }

    // The rows of the state, written into the arrays that the properties below show. (M, b, v and per sole
    // (J, drift, p, R) as Pinocchio's Python API gives them, seen in place; each J is copied row-major, as
    // numpy's J @ v rounded.)
    void fill(py::handle M_in, py::handle b_in, py::handle v_in, const py::sequence& frames) {
        const size_t c = soles_.size();
        if (frames.size() != c) throw std::invalid_argument("PhysicalRows.fill: one (J, drift, p, R) a sole");
        std::vector<py::object> keep;
        auto in = [&](py::handle h, Eigen::Index rows, Eigen::Index cols, const char* what) {
            return view(h, rows, cols, what, keep, "PhysicalRows.fill");
        };
        const View M = in(M_in, nv_, nv_, "M must be nv × nv");
        const Vec b = in(b_in, nv_, 1, "b must have nv entries"), v = in(v_in, nv_, 1, "v must have nv entries");
        dynamics_.leftCols(nv_) = M;
        free_flyer_rhs_ = -b.head(6);
        Eigen::Index col = nv_;
        for (size_t i = 0; i < c; ++i) {
            const py::tuple frame = frames[i];
            if (frame.size() != 4) throw std::invalid_argument("PhysicalRows.fill: a sole's terms are (J, drift, p, R)");
            const RowMat J = in(frame[0], 6, nv_, "a sole's J must be 6 × nv");
            const Vec drift = in(frame[1], 6, 1, "a sole's drift must have 6 entries");
            const Vec3 p = in(frame[2], 3, 1, "a sole's p must have 3 entries");
            const Mat3 R = in(frame[3], 3, 3, "a sole's R must be 3 × 3");
            contacts_.middleRows(6 * i, 6) = J;
            const Eigen::Index k = soles_[i].forces();
            soles_[i].fill(J, drift, p, R, v, unit_, contact_rhs_.segment(6 * i, 6), dynamics_.middleCols(col, k), positions_[i]);
            col += k;
        }
        for (Eigen::Index j = 0; j < static_cast<Eigen::Index>(torque_rows_.size()); ++j) {
            const Eigen::Index row = torque_rows_[j];
            torque_.row(j) = dynamics_.row(row) * tau_scale_[j];
            const double b_scaled = b[row] * tau_scale_[j];
            torque_lo_[j] = -1.0 - b_scaled;
            torque_hi_[j] = 1.0 - b_scaled;
        }
    }

    // The step's answer x read back: q̈ (x's first nv entries); τ = the actuated rows of the dynamics times
    // x, plus b's; per sole its vertex forces (world, N); and the ZMP of the vertex forces (eq. 11: their
    // moment about the origin's vertical axis over their total normal force), None where that total is
    // below 1e-6 N.
    py::tuple outcome(py::handle b_in, py::handle x_in) const {
        std::vector<py::object> keep;
        auto in = [&](py::handle h, Eigen::Index rows, const char* what) {
            return view(h, rows, 1, what, keep, "PhysicalRows.outcome");
        };
        const Vec b = in(b_in, nv_, "b must have nv entries"), x = in(x_in, n_, "x must have n entries");
        Vec tau = dynamics_.bottomRows(nv_ - 6) * x + b.tail(nv_ - 6);
        py::list forces;
        double normal = 0.0;
        Eigen::Vector2d moment = Eigen::Vector2d::Zero();
        Eigen::Index col = nv_;
        for (size_t i = 0; i < soles_.size(); ++i) {
            const Eigen::Index k = soles_[i].forces();
            RowMat f = soles_[i].vertex_forces(x.segment(col, k) * unit_);
            normal += f.col(2).sum();
            moment += positions_[i].leftCols(2).transpose() * f.col(2);
            forces.append(py::cast(std::move(f)));
            col += k;
        }
        py::object zmp = normal > 1e-6 ? py::cast(Vec(moment / normal)) : py::none();
        return py::make_tuple(Vec(x.head(nv_)), std::move(tau), forces, zmp);
    }

    // The rows as `fill` last wrote them, seen in place (read-only views, which follow each refill):
    // [M, −Σ Jᵀ G B · unit] on x = (q̈, ρ); its free-flyer rows' rhs −b₀…₅; the contacts' J and rhs (on q̈
    // alone); the torque rows and bounds; per sole its vertices' positions (np × 3, world).
    const RowMat& dynamics() const { return dynamics_; }
    const Vec& free_flyer_rhs() const { return free_flyer_rhs_; }
    const RowMat& contacts() const { return contacts_; }
    const Vec& contact_rhs() const { return contact_rhs_; }
    const RowMat& torque() const { return torque_; }
    const Vec& torque_lo() const { return torque_lo_; }
    const Vec& torque_hi() const { return torque_hi_; }
    const std::vector<RowMat>& positions() const { return positions_; }

  private:
    std::vector<SoleRows> soles_;
    Eigen::Index nv_, n_;
    double unit_;
    std::vector<Eigen::Index> torque_rows_;
    Vec tau_scale_;
    RowMat dynamics_, contacts_, torque_;
    Vec contact_rhs_, free_flyer_rhs_, torque_lo_, torque_hi_;
    std::vector<RowMat> positions_;
};

// NaN-propagating min and max (numpy's minimum and maximum).
double nan_min(double a, double b) { return std::isnan(a) || a < b ? a : b; }
double nan_max(double a, double b) { return std::isnan(a) || a > b ? a : b; }
double sign(double x) { return x > 0.0 ? 1.0 : x < 0.0 ? -1.0 : x; }   // np.sign (0 and NaN kept)

// The largest q̈ that leaves a joint `distance` from its limit, moving toward it at v, able to stop there
// braking at `deceleration`, and −deceleration where it cannot.
double braking(double distance, double v, double deceleration, double dt) {
    const double ramp = deceleration * dt;
    const double v_next = sign(distance) * (std::sqrt(ramp * ramp + 2.0 * deceleration * std::abs(distance)) - ramp);
    return nan_max((v_next - v) / dt, -deceleration);
}

Vec braking_bound(const Vec& distance, const Vec& v, double deceleration, double dt) {
    if (distance.size() != v.size()) throw std::invalid_argument("braking_bound: distance and v differ in size");
    Vec out(v.size());
    for (Eigen::Index i = 0; i < v.size(); ++i) out[i] = braking(distance[i], v[i], deceleration, dt);
    return out;
}

// Per joint, one row lower <= q̈ <= upper: the velocity bound and the braking bound, the position's
// winning where they conflict.
class JointLimits {
  public:
    JointLimits(const Vec& lower, const Vec& upper, const Vec& velocity, double deceleration, double dt)
        : lower_(lower), upper_(upper), velocity_(velocity), deceleration_(deceleration), dt_(dt),
          lo_(Vec::Zero(lower.size())), hi_(Vec::Zero(lower.size())) {
        if (upper.size() != lower.size() || velocity.size() != lower.size())
            throw std::invalid_argument("JointLimits: the limits differ in size");
    }

    // The bounds at (q, v), the joints' entries (or a free-flyer robot's whole q and v, whose joints'
    // entries come after the free flyer's 7 and 6), written into the arrays that `lower` and `upper` show.
    void fill(py::handle q_in, py::handle v_in) {
        const Eigen::Index n = lower_.size();
        std::vector<py::object> keep;
        const char* who = "JointLimits.fill";
        const VecView q_all = vector_view(q_in, -1, "q must be a vector", keep, who),
                      v_all = vector_view(v_in, -1, "v must be a vector", keep, who);
        const bool whole = q_all.size() == n + 7 && v_all.size() == n + 6;
        if (!whole && (q_all.size() != n || v_all.size() != n))
            throw std::invalid_argument("JointLimits.fill: q and v need one entry a joint (or the free flyer's first)");
        const auto q = q_all.tail(n), v = v_all.tail(n);
        for (Eigen::Index i = 0; i < n; ++i) {
            const double pos_hi = braking(upper_[i] - q[i], v[i], deceleration_, dt_);
            const double pos_lo = nan_min(-braking(q[i] - lower_[i], -v[i], deceleration_, dt_), pos_hi);
            lo_[i] = nan_max(pos_lo, (-velocity_[i] - v[i]) / dt_);
            hi_[i] = nan_min(pos_hi, (velocity_[i] - v[i]) / dt_);
            if (lo_[i] > hi_[i]) {
                lo_[i] = pos_lo;
                hi_[i] = pos_hi;
            }
        }
    }
    const Vec& lower() const { return lo_; }   // the bounds as `fill` last wrote them (views follow)
    const Vec& upper() const { return hi_; }

  private:
    Vec lower_, upper_, velocity_;
    double deceleration_, dt_;
    Vec lo_, hi_;
};

// The posture task's rows' right-hand side (tasks.PostureTask): kp (q* − q_j) + kd (q̇* − v_j) [+ q̈*] over
// the task's joints j, q and v indexed by its q and v indices. One call a step where numpy took seven
// operations; evaluated as numpy does, operation for operation (see the top).
class PosturePD {
  public:
    using Index = Eigen::Matrix<Eigen::Index, Eigen::Dynamic, 1>;
    PosturePD(double kp, double kd, const Index& q_index, const Index& v_index, bool feedforward)
        : kp_(kp), kd_(kd), q_index_(q_index), v_index_(v_index), feedforward_(feedforward) {
        if (v_index.size() != q_index.size()) throw std::invalid_argument("PosturePD: one q and one v index a joint");
    }

    Vec rhs(py::handle q_ref_in, py::handle v_ref_in, py::handle a_ref_in, py::handle q_in, py::handle v_in) const {
        const Eigen::Index n = q_index_.size();
        std::vector<py::object> keep;
        auto target = [&](py::handle h) { return vector_view(h, n, "the targets need one entry a joint", keep, "PosturePD.rhs"); };
        const VecView q_ref = target(q_ref_in), v_ref = target(v_ref_in), a_ref = target(a_ref_in);
        const VecView q = vector_view(q_in, -1, "q must be a vector", keep, "PosturePD.rhs"),
                      v = vector_view(v_in, -1, "v must be a vector", keep, "PosturePD.rhs");
        if ((n && (q_index_.maxCoeff() >= q.size() || v_index_.maxCoeff() >= v.size())))
            throw std::invalid_argument("PosturePD.rhs: an index beyond q or v");
        Vec out(n);
        for (Eigen::Index i = 0; i < n; ++i) {
            double r = kp_ * (q_ref[i] - q[q_index_[i]]);
            r = r + kd_ * (v_ref[i] - v[v_index_[i]]);
            out[i] = feedforward_ ? r + a_ref[i] : r;
        }
        return out;
    }

  private:
    double kp_, kd_;
    Index q_index_, v_index_;
    bool feedforward_;
};

// The COM task's rows' right-hand side (tasks.ComTask): kd (ċ*_a − ċ_a) + kp (c*_a − c_a) + (c̈*_a − c̈_a) on
// its axes a, from the target's (c*, ċ*, c̈*) (3 entries each: lists or arrays) and the COM's c, ċ and
// drift c̈ (Pinocchio's, through their views). Evaluated as the Python floats did, operation for operation.
class ComPD {
  public:
    ComPD(double kp, double kd, std::vector<int> axes) : kp_(kp), kd_(kd), axes_(std::move(axes)) {
        for (int a : axes_)
            if (a < 0 || a > 2) throw std::invalid_argument("ComPD: an axis is 0, 1 or 2");
    }

    Vec rhs(py::handle c_ref_in, py::handle cd_ref_in, py::handle cdd_ref_in, py::handle c_in, py::handle cd_in,
            py::handle cdd_in) const {
        const std::array<double, 3> c_ref = triple(c_ref_in), cd_ref = triple(cd_ref_in), cdd_ref = triple(cdd_ref_in);
        std::vector<py::object> keep;
        auto com = [&](py::handle h) { return vector_view(h, 3, "the COM's terms need 3 entries", keep, "ComPD.rhs"); };
        const VecView c = com(c_in), cd = com(cd_in), cdd = com(cdd_in);
        Vec out(static_cast<Eigen::Index>(axes_.size()));
        for (size_t i = 0; i < axes_.size(); ++i) {
            const int a = axes_[i];
            out[static_cast<Eigen::Index>(i)] = dynamimic::com_pd(kp_, kd_, c_ref[a], cd_ref[a], cdd_ref[a], c[a], cd[a], cdd[a]);
        }
        return out;
    }

  private:
    // a target's 3 entries: a float64 array's, read in place, or any sequence's
    static std::array<double, 3> triple(py::handle h) {
        if (Float64::check_(h)) {
            const auto a = py::reinterpret_borrow<Float64>(h);
            if (a.ndim() != 1 || a.shape(0) != 3) throw std::invalid_argument("ComPD.rhs: a target needs 3 entries");
            return {a.at(0), a.at(1), a.at(2)};
        }
        try {
            return h.cast<std::array<double, 3>>();
        } catch (const py::cast_error&) {
            throw std::invalid_argument("ComPD.rhs: a target needs 3 numbers");
        }
    }

    double kp_, kd_;
    std::vector<int> axes_;
};

// Python's and numpy's floating-point modulo (the result takes the divisor's sign), as npy_divmod.
double floor_mod(double a, double b) {
    double mod = std::fmod(a, b);
    if (mod != 0.0) {
        if ((b < 0.0) != (mod < 0.0)) mod += b;
    } else {
        mod = std::copysign(0.0, b);
    }
    return mod;
}

// An operational task's rows (tasks.OperationalTask says what they are), the rows of its selection Sx only.
// Given the frame's Jacobian J (6 × nv, world-aligned), its velocity J v, classical acceleration drift,
// position and the target (x*, ẋ*, ẍ*) as 6-vectors, and for the orientation rows the roll-pitch-yaw
// terms (φ, φ̇, E⁻¹ J_ang, E⁻¹ (drift_ang − Ė φ̇)): the position rows J_lin q̈ = p̈* + λv (ṗ* − ṗ) +
// λp (p* − p) − drift, the orientation rows E⁻¹ J_ang q̈ = φ̈* + λv (φ̇* − φ̇) + λp wrap(φ* − φ) −
// E⁻¹ (drift_ang − Ė φ̇). One call where numpy took some twenty operations, as numpy evaluates them. (The
// orientation terms' matrix products stay numpy's: its BLAS rounds them with fused multiply-adds, and
// products of Eigen's compiled without them differed in the last bit, which moved a whole clip's
// reshaping.)
class OperationalRows {
  public:
    OperationalRows(double kp, double kd, const std::vector<bool>& mask, Eigen::Index nv) : kp_(kp), kd_(kd), nv_(nv) {
        if (mask.size() != 6) throw std::invalid_argument("OperationalRows: the selection needs 6 entries");
        for (int i = 0; i < 6; ++i)
            if (mask[i]) selected_.push_back(i);
        orientation_ = !selected_.empty() && selected_.back() >= 3;
    }
    bool orientation() const { return orientation_; }

    py::tuple rows(py::handle J_in, py::handle vel_in, py::handle drift_in, py::handle p_in, py::handle x_in,
                   py::handle xd_in, py::handle xdd_in, py::handle rpy_terms) const {
        std::vector<py::object> keep;
        auto in = [&](py::handle h, Eigen::Index rows, Eigen::Index cols, const char* what) {
            return view(h, rows, cols, what, keep, "OperationalRows.rows");
        };
        const View J = in(J_in, 6, nv_, "J must be 6 × nv");
        const Vec vel = in(vel_in, 6, 1, "J v must have 6 entries"), drift = in(drift_in, 6, 1, "the drift must have 6 entries");
        const Vec3 p = in(p_in, 3, 1, "p must have 3 entries");
        const Vec x = in(x_in, 6, 1, "x* must have 6 entries"), xd = in(xd_in, 6, 1, "ẋ* must have 6 entries"),
                  xdd = in(xdd_in, 6, 1, "ẍ* must have 6 entries");
        Eigen::Matrix<double, 6, 1> rhs;
        RowMat A6(6, nv_);
        A6.topRows(3) = J.topRows(3);
        for (int i = 0; i < 3; ++i) rhs[i] = xdd[i] + kd_ * (xd[i] - vel[i]) + kp_ * (x[i] - p[i]) - drift[i];
        if (orientation_) {
            if (!py::isinstance<py::tuple>(rpy_terms) || py::len(rpy_terms) != 4)
                throw std::invalid_argument("OperationalRows.rows: orientation rows need (rpy, rpy rate, E⁻¹ J_ang, "
                                            "E⁻¹ (drift_ang − Ė φ̇))");
            const py::tuple terms = py::reinterpret_borrow<py::tuple>(rpy_terms);
            const Vec3 rpy = in(terms[0], 3, 1, "rpy must have 3 entries"), rate = in(terms[1], 3, 1, "the rpy rate must have 3 entries");
            A6.bottomRows(3) = in(terms[2], 3, nv_, "E⁻¹ J_ang must be 3 × nv");
            const Vec3 corrected = in(terms[3], 3, 1, "E⁻¹ (drift_ang − Ė φ̇) must have 3 entries");
            for (int i = 0; i < 3; ++i) {
                const double error = floor_mod(x[3 + i] - rpy[i] + M_PI, 2.0 * M_PI) - M_PI;   // (φ* − φ + π) % 2π − π
                rhs[3 + i] = xdd[3 + i] + kd_ * (xd[3 + i] - rate[i]) + kp_ * error - corrected[i];
            }
        }
        const Eigen::Index k = static_cast<Eigen::Index>(selected_.size());
        RowMat A(k, nv_);
        Vec b(k);
        for (Eigen::Index i = 0; i < k; ++i) {
            A.row(i) = A6.row(selected_[i]);
            b[i] = rhs[selected_[i]];
        }
        return py::make_tuple(std::move(A), std::move(b));
    }

  private:
    double kp_, kd_;
    Eigen::Index nv_;
    std::vector<int> selected_;
    bool orientation_;
};

// One step of the loop's semi-implicit Euler on the velocities: v₁ = v + a dt, the configuration's
// step v₁ dt (for pinocchio.integrate) and the largest |v₁| (NaN where v₁ has one), for the divergence
// check; as numpy evaluates them, in one call where numpy took five operations.
py::tuple advance(py::handle v_in, py::handle a_in, double dt) {
    std::vector<py::object> keep;
    const VecView v = vector_view(v_in, -1, "v must be a vector", keep, "advance");
    const VecView a = vector_view(a_in, v.size(), "v and a differ in size", keep, "advance");
    Vec next(v.size()), step(v.size());
    double fastest = 0.0;
    bool nan = false;
    for (Eigen::Index i = 0; i < v.size(); ++i) {
        next[i] = v[i] + a[i] * dt;
        step[i] = next[i] * dt;
        nan = nan || std::isnan(next[i]);
        fastest = std::max(fastest, std::abs(next[i]));
    }
    return py::make_tuple(std::move(next), std::move(step), nan ? NAN : fastest);
}

// The most by which values leave [lo, hi] (the largest of lo_i − v_i and v_i − hi_i: negative where every
// value lies inside) and at which entry: the loop's limit checks of every step (loop.Performability), in
// one call where numpy took four operations each.
py::tuple largest_excess(py::handle values_in, py::handle lo_in, py::handle hi_in) {
    std::vector<py::object> keep;
    const char* what = "values, lo and hi differ in size";
    const VecView values = vector_view(values_in, -1, "values must be a vector", keep, "largest_excess");
    const VecView lo = vector_view(lo_in, values.size(), what, keep, "largest_excess"),
                  hi = vector_view(hi_in, values.size(), what, keep, "largest_excess");
    double largest = -INFINITY;
    Eigen::Index at = 0;
    for (Eigen::Index i = 0; i < values.size(); ++i) {
        const double excess = std::max(lo[i] - values[i], values[i] - hi[i]);
        if (excess > largest) {
            largest = excess;
            at = i;
        }
    }
    return py::make_tuple(largest, at);
}

}  // namespace

namespace dynamimic {
void bind_balance(py::module_& m);   // balance.cpp
}

PYBIND11_MODULE(_rows, m) {
    m.doc() = "The numerical rows of a control step (see control/native/rows.cpp).";
    py::class_<SoleRows>(m, "SoleRows")
        .def(py::init<const Mat&, const Mat&, const Vec3&, const Mat3&, double, double>(), py::arg("vertices"),
             py::arg("per_vertex"), py::arg("anchor_translation"), py::arg("anchor_rotation"), py::arg("kp"),
             py::arg("kd"));
    py::class_<PhysicalRows>(m, "PhysicalRows")
        .def(py::init<std::vector<SoleRows>, int, double, std::vector<Eigen::Index>, const Vec&>(), py::arg("soles"),
             py::arg("nv"), py::arg("unit"), py::arg("torque_rows"), py::arg("torque_scale"))
        .def_property_readonly("variables", &PhysicalRows::variables)
        .def("fill", &PhysicalRows::fill, py::arg("M"), py::arg("b"), py::arg("v"), py::arg("frames"))
        .def("outcome", &PhysicalRows::outcome, py::arg("b"), py::arg("x"))
        .def_property_readonly("dynamics", &PhysicalRows::dynamics, py::return_value_policy::reference_internal)
        .def_property_readonly("free_flyer_rhs", &PhysicalRows::free_flyer_rhs, py::return_value_policy::reference_internal)
        .def_property_readonly("contacts", &PhysicalRows::contacts, py::return_value_policy::reference_internal)
        .def_property_readonly("contact_rhs", &PhysicalRows::contact_rhs, py::return_value_policy::reference_internal)
        .def_property_readonly("torque", &PhysicalRows::torque, py::return_value_policy::reference_internal)
        .def_property_readonly("torque_lo", &PhysicalRows::torque_lo, py::return_value_policy::reference_internal)
        .def_property_readonly("torque_hi", &PhysicalRows::torque_hi, py::return_value_policy::reference_internal)
        .def_property_readonly("positions", [](py::object self) {
            py::list out;
            for (const RowMat& p : self.cast<const PhysicalRows&>().positions())
                out.append(py::cast(p, py::return_value_policy::reference_internal, self));
            return out;
        });
    m.def("braking_bound", &braking_bound, py::arg("distance"), py::arg("v"), py::arg("deceleration"), py::arg("dt"));
    py::class_<PosturePD>(m, "PosturePD")
        .def(py::init<double, double, const PosturePD::Index&, const PosturePD::Index&, bool>(), py::arg("kp"),
             py::arg("kd"), py::arg("q_index"), py::arg("v_index"), py::arg("feedforward"))
        .def("rhs", &PosturePD::rhs, py::arg("q_ref"), py::arg("v_ref"), py::arg("a_ref"), py::arg("q"), py::arg("v"));
    py::class_<ComPD>(m, "ComPD")
        .def(py::init<double, double, std::vector<int>>(), py::arg("kp"), py::arg("kd"), py::arg("axes"))
        .def("rhs", &ComPD::rhs, py::arg("c_ref"), py::arg("cd_ref"), py::arg("cdd_ref"), py::arg("c"), py::arg("cd"),
             py::arg("cdd"));
    py::class_<OperationalRows>(m, "OperationalRows")
        .def(py::init<double, double, const std::vector<bool>&, Eigen::Index>(), py::arg("kp"), py::arg("kd"), py::arg("mask"),
             py::arg("nv"))
        .def_property_readonly("orientation", &OperationalRows::orientation)
        .def("rows", &OperationalRows::rows, py::arg("J"), py::arg("velocity"), py::arg("drift"), py::arg("p"),
             py::arg("x"), py::arg("xd"), py::arg("xdd"), py::arg("rpy_terms"));
    m.def("advance", &advance, py::arg("v"), py::arg("a"), py::arg("dt"));
    m.def("largest_excess", &largest_excess, py::arg("values"), py::arg("lo"), py::arg("hi"));
    py::class_<JointLimits>(m, "JointLimits")
        .def(py::init<const Vec&, const Vec&, const Vec&, double, double>(), py::arg("lower"), py::arg("upper"),
             py::arg("velocity"), py::arg("deceleration"), py::arg("dt"))
        .def("fill", &JointLimits::fill, py::arg("q"), py::arg("v"))
        .def_property_readonly("lower", &JointLimits::lower, py::return_value_policy::reference_internal)
        .def_property_readonly("upper", &JointLimits::upper, py::return_value_policy::reference_internal);
    dynamimic::bind_balance(m);
}
