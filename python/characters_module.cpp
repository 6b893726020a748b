// codetalker.Retarget and codetalker.Rig (pybind11): a FIT applied to clips and streamed
// frames (codetalker/retarget.h), a blendshape rig solved per clip and frame by frame
// (codetalker/rig.h). The GIL is released while they compute, as for Animator.
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "codetalker/io/error.h"
#include "codetalker/retarget.h"
#include "codetalker/rig.h"
#include "codetalker/rig/arkit.h"
#include "module_support.h"

namespace codetalker::python {
namespace {

using Path = std::filesystem::path;

// Frames (T, W) or (T, V, 3) as T rows of W floats; `what` names them in errors.
struct Frames {
  FloatIn array;
  int64_t count = 0, width = 0;
};
Frames frames_arg(const FloatIn& a, const char* what) {
  if (a.ndim() == 2) return {a, a.shape(0), a.shape(1)};
  if (a.ndim() == 3 && a.shape(2) == 3) return {a, a.shape(0), 3 * a.shape(1)};
  throw Error(std::string(what) + " must have shape (T, V*3) or (T, V, 3), got " + shape_of(a));
}
// One frame (W,) or (V, 3): its W floats.
int64_t frame_arg(const FloatIn& a, const char* what) {
  if (a.ndim() == 1 || (a.ndim() == 2 && a.shape(1) == 3)) return a.size();
  throw Error(std::string(what) + " must have shape (V*3,) or (V, 3), got " + shape_of(a));
}

// The library names the frames in its FormatErrors about them; here they are an argument
// (BadValueError), not a file: the message still names the handle's file.
template <typename F>
auto frames_are_values(F&& f) {
  try {
    return f();
  } catch (const FormatError& e) {
    throw Error(e.what());
  }
}

struct PyRetarget {
  explicit PyRetarget(const std::string& p) : retarget(p), path(p) {}
  retarget::Retarget retarget;
  std::string path;
};

// A rig with its one stream (solve_next) behind a lock: a second thread waits.
struct PyRig {
  PyRig(rig::Rig r, std::string p) : rig(std::move(r)), path(std::move(p)) {
    const rig::ArkitMapping mapping = rig::map_to_arkit(rig.names());
    for (int a : mapping.arkit)
      arkit.push_back(a < 0 ? std::nullopt : std::optional<std::string>(rig::arkit_names()[static_cast<size_t>(a)]));
  }
  rig::Rig rig;
  std::string path;
  std::vector<std::optional<std::string>> arkit;
  std::mutex stream;
};

}  // namespace

void bind_characters(py::module_& m) {
  py::class_<PyRetarget>(m, "Retarget", R"doc(A FIT file loaded once (docs/RETARGET.md; make one with `codetalker retarget fit`):
the source template's per-frame motion mapped onto a target head of another topology by
one precomputed sparse operator. Immutable: any number of threads may apply it at once
(the GIL is released while it computes).)doc")
      .def(py::init([](const Path& fit_path) {
             py::gil_scoped_release nogil;
             return std::make_unique<PyRetarget>(fit_path.string());
           }),
           py::arg("fit_path"),
           R"doc(Reads a FIT file (str or os.PathLike). A missing one raises codetalker.MissingFileError
(a FileNotFoundError), one that is no FIT or was altered codetalker.FormatError.)doc")
      .def_property_readonly(
          "source_vertices", [](const PyRetarget& r) { return r.retarget.source_vertices(); },
          "Vertices of the source (the model's face the fit was made for): frames have 3x as many values.")
      .def_property_readonly(
          "target_vertices", [](const PyRetarget& r) { return r.retarget.target_vertices(); },
          "Vertices of the target head: output frames have 3x as many values.")
      .def_property_readonly(
          "target_template",
          [](const PyRetarget& r) {
            std::vector<float> v = r.retarget.fit().target_rest;
            return to_array(std::move(v), r.retarget.target_vertices(), 3);
          },
          "The target's rest vertices, float32 (Vt, 3) (a copy).")
      .def_property_readonly(
          "target_faces",
          [](const PyRetarget& r) {
            std::vector<int32_t> f = r.retarget.fit().target_triangles;
            const auto n = static_cast<py::ssize_t>(f.size() / 3);
            return to_array(std::move(f), n, 3);
          },
          "The target's triangles, int32 (F, 3) (a copy; for export_glb).")
      .def(
          "apply",
          [](const PyRetarget& r, const FloatIn& frames) {
            const Frames f = frames_arg(frames, "frames");
            std::vector<float> out;
            {
              py::gil_scoped_release nogil;
              out = frames_are_values(
                  [&] { return r.retarget.apply(f.array.data(), f.count, f.width, "frames for " + r.path); });
            }
            return to_array(std::move(out), f.count, 3 * r.retarget.target_vertices());
          },
          py::arg("frames"),
          R"doc(Maps a clip: source frames float32 (T, Vs*3) or (T, Vs, 3), template included (e.g.
Animator.animate's output) -> target frames float32 (T, Vt*3) in the target's coordinates.
A width other than the source's, or a NaN or infinite value, raises codetalker.BadValueError
naming the FIT file. Thread-safe.)doc")
      .def(
          "apply_frame",
          [](const PyRetarget& r, const FloatIn& frame) {
            const int64_t width = frame_arg(frame, "frame");
            std::vector<float> out;
            {
              py::gil_scoped_release nogil;
              out = frames_are_values([&] { return r.retarget.apply(frame.data(), 1, width, "frame for " + r.path); });
            }
            return to_array(std::move(out));
          },
          py::arg("frame"),
          R"doc(Maps one streamed frame, (Vs*3,) or (Vs, 3) -> float32 (Vt*3,): the numbers apply() gives
for it. A retarget keeps no state: frames may come in any order, from any thread.)doc")
      .def("__repr__", [](const PyRetarget& r) {
        return "<codetalker.Retarget " + r.path + ": " + std::to_string(r.retarget.source_vertices()) + " -> " +
               std::to_string(r.retarget.target_vertices()) + " vertices>";
      });

  const rig::SolveOptions defaults;
  py::class_<PyRig>(m, "Rig", R"doc(A blendshape rig (docs/RIG.md): per frame of its mesh's vertices, the weights in [0, 1]
of its K morph targets whose pose reproduces the frame (bounded least squares with temporal
smoothness and a small sparsity term, each frame warm-started from the one before).
solve() may run on any number of threads at once; the streaming solve_next()/reset() keep
this object's one stream (a second thread waits). The GIL is released while it computes.)doc")
      .def(py::init([](const Path& path, const std::optional<std::variant<int64_t, std::string>>& mesh, double smooth,
                       double sparsity, int max_iterations, double tolerance) {
             std::string spec;
             if (mesh) spec = std::holds_alternative<int64_t>(*mesh) ? std::to_string(std::get<int64_t>(*mesh))
                                                                      : std::get<std::string>(*mesh);
             rig::SolveOptions o;
             o.smooth = smooth;
             o.sparsity = sparsity;
             o.max_iterations = max_iterations;
             o.tolerance = tolerance;
             py::gil_scoped_release nogil;
             return std::make_unique<PyRig>(rig::Rig::load(path.string(), spec, o), path.string());
           }),
           py::arg("path"), py::arg("mesh") = py::none(), py::arg("smooth") = defaults.smooth,
           py::arg("sparsity") = defaults.sparsity, py::kw_only(), py::arg("max_iterations") = defaults.max_iterations,
           py::arg("tolerance") = defaults.tolerance,
           R"doc(Reads a rig: a glTF (.gltf/.glb; meshopt, Draco, quantized), FBX, DAE, ... scene whose
chosen mesh has morph targets, in scene (world) coordinates.

mesh      the mesh's name or index (None: the mesh with the most morph targets)
smooth    weight on (w_t - w_{t-1})^2 per target (>= 0)
sparsity  L1 pull towards 0, in weight units (>= 0)
Keyword only: max_iterations (projected Newton steps per frame), tolerance.
A missing file raises codetalker.MissingFileError; a malformed one, an unknown mesh or one
without morph targets codetalker.FormatError; options out of range BadValueError.)doc")
      .def_property_readonly(
          "names", [](const PyRig& r) { return r.rig.names(); }, "The K target names as the rig spells them.")
      .def_property_readonly(
          "arkit_names", [](const PyRig& r) { return r.arkit; },
          "Per target its ARKit name (jawOpen, eyeBlinkLeft, ...), None for a name that is no ARKit "
          "name or one an earlier target took.")
      .def_property_readonly(
          "inactive", [](const PyRig& r) { return r.rig.inactive(); },
          "Targets whose deltas are all zero (their weights stay 0).")
      .def_property_readonly(
          "vertex_dim", [](const PyRig& r) { return 3 * r.rig.num_vertices(); }, "Values per frame (V*3).")
      .def_property_readonly(
          "num_targets", [](const PyRig& r) { return r.rig.num_targets(); }, "K, the number of targets.")
      .def(
          "solve",
          [](const PyRig& r, const FloatIn& frames) {
            const Frames f = frames_arg(frames, "frames");
            rig::Solution s;
            {
              py::gil_scoped_release nogil;
              s = frames_are_values([&] { return r.rig.solve(f.array.data(), f.count, f.width, "frames for " + r.path); });
            }
            const auto K = static_cast<py::ssize_t>(s.names.size());
            return py::make_tuple(to_array(std::move(s.weights), s.num_frames, K), s.names);
          },
          py::arg("frames"),
          R"doc(Solves a clip: frames of the rig mesh's vertices, float32 (T, V*3) or (T, V, 3) (e.g.
Retarget.apply's output onto it) -> (weights float32 (T, K) in [0, 1], names). The first
frame is solved from rest, each next one from the one before. A width other than the rig's,
or a NaN or infinite value, raises codetalker.BadValueError naming the rig file. It leaves
the stream of solve_next() alone. Thread-safe.)doc")
      .def(
          "solve_next",
          [](PyRig& r, const FloatIn& frame) {
            const int64_t width = frame_arg(frame, "frame");
            if (width != 3 * r.rig.num_vertices())
              throw Error("frame for " + r.path + ": " + std::to_string(width) + " values, the rig's mesh has " +
                          std::to_string(r.rig.num_vertices()) + " vertices (" +
                          std::to_string(3 * r.rig.num_vertices()) + " values)");
            std::vector<float> w;
            {
              py::gil_scoped_release nogil;
              std::lock_guard<std::mutex> hold(r.stream);
              try {
                w = r.rig.solve_next(frame.data());
              } catch (const Error& e) {  // it names no file: say which rig
                throw Error("frame for " + r.path + ": " + e.what());
              }
            }
            return to_array(std::move(w));
          },
          py::arg("frame"),
          R"doc(Streaming: solves one frame, (V*3,) or (V, 3), after the one before it (since the Rig was
made or reset()) -> float32 (K,): frame by frame the numbers of solve() on the whole clip.
A bad frame raises codetalker.BadValueError and leaves the stream as it was.)doc")
      .def(
          "reset",
          [](PyRig& r) {
            py::gil_scoped_release nogil;
            std::lock_guard<std::mutex> hold(r.stream);
            r.rig.reset();
          },
          "Starts the stream over: the next solve_next() frame is solved from rest.")
      .def(
          "pose",
          [](const PyRig& r, const FloatIn& weights) {
            const int64_t K = r.rig.num_targets();
            const bool one = weights.ndim() == 1;
            if (!((one && weights.shape(0) == K) || (weights.ndim() == 2 && weights.shape(1) == K)))
              throw Error("weights must have shape (K,) or (T, K) with K = " + std::to_string(K) + ", got " +
                          shape_of(weights));
            const int64_t T = one ? 1 : weights.shape(0), W = 3 * r.rig.num_vertices();
            std::vector<float> out;
            {
              py::gil_scoped_release nogil;
              out.reserve(static_cast<size_t>(T * W));
              for (int64_t t = 0; t < T; ++t) {
                const std::vector<float> p = r.rig.pose(weights.data() + t * K);
                out.insert(out.end(), p.begin(), p.end());
              }
            }
            if (one) return py::array(to_array(std::move(out)));
            return py::array(to_array(std::move(out), T, W));
          },
          py::arg("weights"),
          R"doc(The rig's pose of weights (K,) -> float32 (V*3,), or (T, K) -> (T, V*3): base + sum_k w_k
delta_k (weights 0 = the base mesh). Thread-safe.)doc")
      .def("__repr__", [](const PyRig& r) {
        return "<codetalker.Rig " + r.path + ": " + std::to_string(r.rig.num_vertices()) + " vertices, " +
               std::to_string(r.rig.num_targets()) + " targets>";
      });
}

}  // namespace codetalker::python
