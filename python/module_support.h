// What the translation units of the Python module share (codetalker_module.cpp,
// characters_module.cpp): numpy argument and result types.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>
#include <utility>
#include <vector>

namespace py = pybind11;

namespace codetalker::python {

using FloatIn = py::array_t<float, py::array::c_style | py::array::forcecast>;
using IntIn = py::array_t<int32_t, py::array::c_style | py::array::forcecast>;

// An array's shape as Python prints it: "(2, 3)", "(5,)".
inline std::string shape_of(const py::array& a) {
  std::string shape;
  for (py::ssize_t i = 0; i < a.ndim(); ++i) shape += (i ? ", " : "") + std::to_string(a.shape(i));
  return "(" + shape + (a.ndim() == 1 ? ",)" : ")");
}

// A float32 array of `rows` × `cols` owning `values` (moved, not copied).
template <typename T>
py::array_t<T> to_array(std::vector<T>&& values, py::ssize_t rows, py::ssize_t cols) {
  if (values.empty()) return py::array_t<T>(std::vector<py::ssize_t>{rows, cols});
  auto* owned = new std::vector<T>(std::move(values));
  py::capsule base(owned, [](void* p) { delete static_cast<std::vector<T>*>(p); });
  return py::array_t<T>({rows, cols}, owned->data(), base);
}

// A 1-D array owning `values`.
template <typename T>
py::array_t<T> to_array(std::vector<T>&& values) {
  const auto n = static_cast<py::ssize_t>(values.size());
  auto* owned = new std::vector<T>(std::move(values));
  py::capsule base(owned, [](void* p) { delete static_cast<std::vector<T>*>(p); });
  return py::array_t<T>({n}, owned->data(), base);
}

// The Retarget and Rig classes (characters_module.cpp).
void bind_characters(py::module_& m);

}  // namespace codetalker::python
