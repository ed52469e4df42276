// The rows of one sole contact at a control step (control/contacts.py says what they are), compiled:
// in numpy they took ~25 small operations a sole, 135 µs of the demo's ~900 µs step for two soles.
//
// Given the sole's Jacobian J (6 × nv, world-aligned), its classical acceleration drift, its placement
// (p, R) and the joint velocities v, `rows` returns
//   rhs = −drift − kd J v − kp [p − p_anchor; log3(R R_anchorᵀ)]   (the acceleration rows J q̈ = rhs), and
//   Jᵀ G B · unit   (the force variables' share of the dynamics, the variables in units of `unit` N),
// with G B = [B_1 … B_np; [r_1]× B_1 … [r_np]× B_np], r_i = R v_i the lever arms of the vertices in world
// axes and B_i the per-vertex generators (the friction pyramid's, or I₃).

#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>

#include <Eigen/Dense>

namespace py = pybind11;
using Mat = Eigen::MatrixXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Vec = Eigen::VectorXd;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;

namespace {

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

    py::tuple rows(const Eigen::Ref<const RowMat>& J, const Vec& drift, const Vec3& p, const Mat3& R,
                   const Vec& v, double unit) const {
        if (J.rows() != 6 || J.cols() != v.size() || drift.size() != 6)
            throw std::invalid_argument("SoleRows.rows: J must be 6 × nv, the drift 6 and v nv");
        Eigen::Matrix<double, 6, 1> rhs = -drift - kd_ * (J * v);
        rhs.head<3>() -= kp_ * (p - anchor_p_);
        const Eigen::AngleAxisd error(R * anchor_R_.transpose());   // log3: the rotation vector
        rhs.tail<3>() -= kp_ * error.angle() * error.axis();
        const Eigen::Index np = vertices_.rows(), k = per_vertex_.cols();
        Mat GB(6, np * k);
        for (Eigen::Index i = 0; i < np; ++i) {
            const Vec3 r = R * vertices_.row(i).transpose();
            GB.block(0, i * k, 3, k) = per_vertex_;
            GB.block(3, i * k, 3, k) = skew(r) * per_vertex_;
        }
        Mat JtGB = J.transpose() * GB * unit;
        return py::make_tuple(Vec(rhs), JtGB);
    }

  private:
    Mat vertices_, per_vertex_;
    Vec3 anchor_p_;
    Mat3 anchor_R_;
    double kp_, kd_;
};

}  // namespace

PYBIND11_MODULE(_contacts, m) {
    m.doc() = "The rows of a sole contact at a control step (see control/contacts.py).";
    py::class_<SoleRows>(m, "SoleRows")
        .def(py::init<const Mat&, const Mat&, const Vec3&, const Mat3&, double, double>(), py::arg("vertices"),
             py::arg("per_vertex"), py::arg("anchor_translation"), py::arg("anchor_rotation"), py::arg("kp"),
             py::arg("kd"))
        .def("rows", &SoleRows::rows, py::arg("J"), py::arg("drift"), py::arg("translation"), py::arg("rotation"),
             py::arg("v"), py::arg("unit"));
}
