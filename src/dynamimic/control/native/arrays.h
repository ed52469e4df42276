// Float64 arrays seen in place, for the compiled parts of the control step (rows.cpp, balance.cpp).

#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <Eigen/Dense>
#include <stdexcept>
#include <string>
#include <vector>

namespace dynamimic {

namespace py = pybind11;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Vec = Eigen::VectorXd;

// A float64 numpy array of a known shape, seen in place whatever its strides (pybind11's conversion of a
// list of arrays to Eigen matrices copied each: 8 of them cost more than the rows they go into). `keep`
// holds the array, or its float64 copy, while the view is used.
using View = Eigen::Map<const RowMat, 0, Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>>;
using Float64 = py::array_t<double, py::array::forcecast>;

// h itself where it already is a float64 array (pybind11's array_t and Eigen casters call numpy's
// PyArray_FromAny even then, ~2,000 instructions an array, ~30 arrays a step), else numpy's float64 copy
// of it (null where h is not array-like).
inline Float64 float64(py::handle h) {
    if (Float64::check_(h)) return py::reinterpret_borrow<Float64>(h);
    return Float64::ensure(h);
}

inline View view(py::handle h, Eigen::Index rows, Eigen::Index cols, const char* what, std::vector<py::object>& keep,
                 const char* who) {
    auto a = float64(h);
    const bool vector = cols == 1 && a && a.ndim() == 1;
    if (!a || !(vector ? a.shape(0) == rows : a.ndim() == 2 && a.shape(0) == rows && a.shape(1) == cols))
        throw std::invalid_argument(std::string(who) + ": " + what);
    keep.push_back(a);
    const Eigen::Index s0 = a.strides(0) / static_cast<Eigen::Index>(sizeof(double));
    const Eigen::Index s1 = vector ? 1 : a.strides(1) / static_cast<Eigen::Index>(sizeof(double));
    return View(a.data(), rows, cols, Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>(s0, s1));
}

// A float64 vector of `size` entries (any size where -1), seen in place whatever its stride.
using VecView = Eigen::Map<const Vec, 0, Eigen::InnerStride<Eigen::Dynamic>>;
inline VecView vector_view(py::handle h, Eigen::Index size, const char* what, std::vector<py::object>& keep, const char* who) {
    auto a = float64(h);
    if (!a || a.ndim() != 1 || (size >= 0 && a.shape(0) != size)) throw std::invalid_argument(std::string(who) + ": " + what);
    keep.push_back(a);
    return VecView(a.data(), a.shape(0), Eigen::InnerStride<Eigen::Dynamic>(a.strides(0) / static_cast<Eigen::Index>(sizeof(double))));
}

}  // namespace dynamimic
