// The Python module `codetalker` (pybind11): the public C++ API of codetalker.h with
// numpy arrays in and out. The GIL is released while models load and while frames are
// computed (re-acquired only to call a progress callback), so Python threads sharing one
// Animator run in parallel, as the C++ threads of the header's thread-safety note do.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "codetalker/codetalker.h"

namespace py = pybind11;
using namespace codetalker;

namespace {

using FloatIn = py::array_t<float, py::array::c_style | py::array::forcecast>;
using Path = std::filesystem::path;

// 1-D speech samples (float32, or anything numpy converts to it); ValueError otherwise.
FloatIn speech_arg(const FloatIn& a, const char* what) {
  if (a.ndim() != 1)
    throw py::value_error(std::string(what) + " must be a 1-D array of 16 kHz mono samples, got " +
                          std::to_string(a.ndim()) + " dimensions");
  return a;
}

// A template of shape (V, 3) or (V*3,); the library checks V against the model.
FloatIn template_arg(const FloatIn& a) {
  const bool ok = (a.ndim() == 1 && a.shape(0) % 3 == 0) || (a.ndim() == 2 && a.shape(1) == 3);
  if (!ok) {
    std::string shape;
    for (py::ssize_t i = 0; i < a.ndim(); ++i) shape += (i ? ", " : "") + std::to_string(a.shape(i));
    throw py::value_error("template must have shape (V, 3) or (V*3,), got (" + shape + (a.ndim() == 1 ? ",)" : ")"));
  }
  return a;
}

// A float32 array of `rows` × `cols` owning `values` (moved, not copied).
template <typename T>
py::array_t<T> to_array(std::vector<T>&& values, py::ssize_t rows, py::ssize_t cols) {
  if (values.empty()) return py::array_t<T>(std::vector<py::ssize_t>{rows, cols});
  auto* owned = new std::vector<T>(std::move(values));
  py::capsule base(owned, [](void* p) { delete static_cast<std::vector<T>*>(p); });
  return py::array_t<T>({rows, cols}, owned->data(), base);
}

py::array_t<float> frames_array(std::vector<float>&& v, int64_t vertex_dim) {
  const auto rows = static_cast<py::ssize_t>(v.size() / static_cast<size_t>(vertex_dim));
  return to_array(std::move(v), rows, vertex_dim);
}

StyleChoice style_of(const std::string& condition, const std::optional<std::string>& condition2, double weight) {
  return {condition, condition2.value_or(""), weight};
}

// Runs `call` with the GIL released, giving it a ProgressFn that calls the Python
// `progress(done, total)` under the GIL: a False return cancels (Cancelled), an exception
// raised by the callback cancels the work and is re-raised as itself.
template <typename F>
auto with_progress(const py::object& progress, F&& call) {
  if (progress.is_none()) {
    py::gil_scoped_release nogil;
    return call(ProgressFn{});
  }
  if (!PyCallable_Check(progress.ptr())) throw py::type_error("progress must be a callable (done, total) or None");
  std::optional<py::error_already_set> raised;
  ProgressFn fn = [&](int64_t done, int64_t total) {
    py::gil_scoped_acquire gil;
    try {
      py::object r = progress(done, total);
      if (r.is_none()) return true;
      const int truth = PyObject_IsTrue(r.ptr());
      if (truth < 0) throw py::error_already_set();
      return truth == 1;
    } catch (py::error_already_set& e) {
      raised = std::move(e);
      return false;
    }
  };
  try {
    py::gil_scoped_release nogil;
    return call(fn);
  } catch (const Cancelled&) {
    if (raised) throw std::move(*raised);
    throw;
  }
}

// One Stream per Python object; the lock makes a second thread wait instead of racing
// (a C++ Stream is one thread at a time).
struct PyStream {
  explicit PyStream(Stream s) : stream(std::move(s)) {}
  Stream stream;
  std::mutex lock;
};

// f(stream) under the stream's lock, with the GIL released while waiting and running.
template <typename F>
auto locked(PyStream& s, F&& f) {
  py::gil_scoped_release nogil;
  std::lock_guard<std::mutex> hold(s.lock);
  return f(s.stream);
}

const char* kModuleDoc = R"doc(Speech-driven 3D facial animation (CodeTalker, CVPR 2023).

numpy in and out; the GIL is released while models load and frames are computed:

    m = codetalker.Animator(config="config/synth/stage2.yaml", checkpoint="models/synth_stage2.pth.tar",
                            vqvae="models/synth_stage1.pth.tar", wav2vec2="config/synth/wav2vec2")
    vertices, faces = codetalker.load_face("models/synth_face.ply")
    speech = codetalker.load_audio("clip.wav")        # float32, 16 kHz mono
    v = m.animate(speech, vertices, m.conditions[0])   # float32 (T, V*3) at m.fps
    s = m.stream(vertices, m.conditions[0])
    frames = s.push(chunk)                             # float32 (k, V*3), k >= 0
    rest = s.finish()

Errors are codetalker.Error (a RuntimeError) with the library's message; a cancelled
animate raises codetalker.Cancelled; bad argument shapes raise ValueError.)doc";

}  // namespace

PYBIND11_MODULE(codetalker, m) {
  m.doc() = kModuleDoc;
  m.attr("__version__") = version();

  auto error = py::register_exception<Error>(m, "Error", PyExc_RuntimeError);
  error.doc() = "An error of the codetalker library; the message names the file or value at fault.";
  auto cancelled = py::register_exception<Cancelled>(m, "Cancelled", error.ptr());
  cancelled.doc() = "Raised by Animator.animate when its progress callback returned False.";

  py::class_<PyStream>(m, "Stream", R"doc(One live speech stream (made by Animator.stream).

push() 16 kHz samples of any count, get the frames they determined; finish() at the end
of speech returns the rest, so that all frames together are the offline frame count. One
thread at a time per stream (a second one waits); streams of one Animator may run in
parallel. A stream keeps its model alive.)doc")
      .def(
          "push",
          [](PyStream& s, const FloatIn& samples) {
            FloatIn a = speech_arg(samples, "samples");
            auto frames = locked(s, [&](Stream& st) { return st.push(a.data(), static_cast<size_t>(a.size())); });
            return frames_array(std::move(frames), s.stream.vertex_dim());
          },
          py::arg("samples"),
          R"doc(Feeds 16 kHz mono samples (1-D float32 or float64, any count, normalised inside with
running statistics). Returns the frames they determined: float32 (k, V*3), template
included, k >= 0. After finish() it raises codetalker.Error.)doc")
      .def(
          "finish",
          [](PyStream& s) {
            auto frames = locked(s, [](Stream& st) { return st.finish(); });
            return frames_array(std::move(frames), s.stream.vertex_dim());
          },
          R"doc(Ends the speech: returns the remaining frames, float32 (k, V*3). Audio shorter than one
frame in all raises codetalker.Error; a second finish() returns no frames.)doc")
      .def_property_readonly(
          "frames_emitted", [](PyStream& s) { return locked(s, [](Stream& st) { return st.frames_emitted(); }); },
          "Frames returned so far by push() and finish().")
      .def_property_readonly(
          "samples_received", [](PyStream& s) { return locked(s, [](Stream& st) { return st.samples_received(); }); },
          "Samples pushed so far.")
      .def_property_readonly(
          "vertex_dim", [](const PyStream& s) { return s.stream.vertex_dim(); }, "Values per frame (V*3).")
      .def_property_readonly(
          "fps", [](const PyStream& s) { return s.stream.fps(); }, "Frames per second (30 VOCASET, 25 BIWI).")
      .def_property_readonly(
          "latency", [](const PyStream& s) { return s.stream.latency_s(); },
          "Algorithmic latency in seconds (audio in to frame out, before compute): at most "
          "chunk_s + lookahead_s + 5 ms.");

  py::class_<Animator>(m, "Animator", R"doc(A loaded model: stage I + stage II + the speech encoder and the weights derived from
them. Immutable after loading: any number of Python threads may call animate() and
stream() on one Animator at once (the GIL is released while frames are computed).)doc")
      .def(py::init([](const Path& config, const Path& checkpoint, const std::optional<Path>& vqvae,
                       const std::optional<Path>& wav2vec2, const std::string& mode, int64_t window,
                       std::optional<int> threads, const std::vector<std::string>& overrides, double temperature,
                       double top_p, uint64_t seed) {
             AnimatorOptions o;
             o.config = config.string();
             o.checkpoint = checkpoint.string();
             o.vqvae = vqvae ? vqvae->string() : "";
             o.wav2vec2 = wav2vec2 ? wav2vec2->string() : "";
             o.overrides = overrides;
             o.mode = parse_engine_mode(mode);
             o.window = window;
             if (threads && *threads < 1) throw py::value_error("threads must be None or positive");
             o.threads = threads.value_or(0);
             o.temperature = temperature;
             o.top_p = top_p;
             o.seed = seed;
             py::gil_scoped_release nogil;
             return std::make_unique<Animator>(o);
           }),
           py::arg("config"), py::arg("checkpoint"), py::arg("vqvae") = py::none(), py::arg("wav2vec2") = py::none(),
           py::arg("mode") = "exact", py::arg("window") = 32, py::arg("threads") = py::none(), py::kw_only(),
           py::arg("overrides") = std::vector<std::string>{}, py::arg("temperature") = 0.0, py::arg("top_p") = 1.0,
           py::arg("seed") = 0,
           R"doc(Loads a model (str or os.PathLike paths; codetalker.Error naming the file at fault).

config      stage-II config (released YAML layout)
checkpoint  stage-II checkpoint (.pth.tar)
vqvae       stage-I checkpoint (None: the config's vqvae_pretrained_path)
wav2vec2    Hugging Face wav2vec2 folder for the architecture (None: the config's / built-in base-960h)
mode        "exact" (default), "window", "cached" or "reference" (see codetalker/engine_mode.h)
window      stage-I frames seen inside the loop in window/cached mode
threads     size of the process-wide BLAS thread pool (None: keep the process's setting)
Keyword only: overrides (["KEY", "VALUE", ...] applied to the config); temperature, top_p,
seed (sampling of `decoder ce` configs; regression models need 0 and 1).)doc")
      .def_property_readonly("conditions", &Animator::conditions,
                             "The training subjects usable as speaking styles (list of str).")
      .def_property_readonly("fps", &Animator::fps, "Frames per second of the output (30 VOCASET, 25 BIWI).")
      .def_property_readonly("vertex_dim", &Animator::vertex_dim, "Values per frame (V*3).")
      .def_property_readonly("dataset", &Animator::dataset, "The config's dataset name (\"vocaset\" or \"BIWI\").")
      .def_property_readonly(
          "mode", [](const Animator& a) { return std::string(engine_mode_name(a.mode())); },
          "The engine mode (\"exact\", \"window\", \"cached\" or \"reference\").")
      .def_property_readonly("min_samples", &Animator::min_samples,
                             "Samples of 16 kHz speech needed for at least one frame.")
      .def(
          "animate",
          [](const Animator& a, const FloatIn& speech, const FloatIn& tmpl, const std::string& condition,
             const std::optional<std::string>& condition2, double style_weight, const py::object& progress) {
            FloatIn s = speech_arg(speech, "speech");
            FloatIn t = template_arg(tmpl);
            const StyleChoice style = style_of(condition, condition2, style_weight);
            Animation out = with_progress(progress, [&](const ProgressFn& fn) {
              return a.animate(s.data(), static_cast<size_t>(s.size()), t.data(), static_cast<size_t>(t.size()), style,
                               fn);
            });
            return frames_array(std::move(out.vertices), out.vertex_dim);
          },
          py::arg("speech"), py::arg("template"), py::arg("condition"), py::arg("condition2") = py::none(),
          py::arg("style_weight") = 1.0, py::arg("progress") = py::none(),
          R"doc(Animates a clip: float32 (T, V*3) vertices at self.fps, template included.

speech        1-D 16 kHz mono samples (float32 or float64; normalised inside)
template      the neutral face, (V, 3) or (V*3,)
condition     speaking style: one of self.conditions
condition2    optional second style: style_weight*e(condition) + (1-style_weight)*e(condition2)
style_weight  in [0, 1]
progress      optional callable(done, total) after each frame; returning False cancels
              (codetalker.Cancelled), an exception it raises is re-raised
Errors (codetalker.Error): wrong template size, unknown condition (the message lists the
valid ones), weight outside [0, 1], speech shorter than self.min_samples. Thread-safe.)doc")
      .def(
          "stream",
          [](const Animator& a, const FloatIn& tmpl, const std::string& condition,
             const std::optional<std::string>& condition2, double style_weight, int64_t window, double chunk_s,
             double lookahead_s, double context_s, const std::string& mode) {
            FloatIn t = template_arg(tmpl);
            StreamSettings settings;
            settings.window = window;
            settings.chunk_s = chunk_s;
            settings.lookahead_s = lookahead_s;
            settings.context_s = context_s;
            settings.mode = parse_engine_mode(mode);
            const StyleChoice style = style_of(condition, condition2, style_weight);
            py::gil_scoped_release nogil;
            return std::make_unique<PyStream>(
                a.stream(t.data(), static_cast<size_t>(t.size()), style, settings));
          },
          py::arg("template"), py::arg("condition"), py::arg("condition2") = py::none(), py::arg("style_weight") = 1.0,
          py::kw_only(), py::arg("window") = 32, py::arg("chunk_s") = -1.0, py::arg("lookahead_s") = -1.0,
          py::arg("context_s") = 1.0, py::arg("mode") = "cached",
          R"doc(Opens a streaming session (a Stream) on this model with the style of animate().

Keyword only: window (stage-I frames seen inside the loop), chunk_s (audio per encoder
call, rounded to 0.1 s VOCASET / 0.04 s BIWI; negative, the default: 0.1 s VOCASET, 0.2 s
BIWI), lookahead_s (future audio each call sees; negative: 0.1 s VOCASET, 0.08 s BIWI),
context_s (past audio each call sees), mode ("cached" or "window"). Streamed frames are
close to, not equal to, animate()'s (codetalker/infer/stream.h says what differs).
Regression decoder only (a `decoder ce` model raises codetalker.Error). Thread-safe.)doc")
      .def("__repr__", [](const Animator& a) {
        return "<codetalker.Animator " + a.dataset() + ", " + std::to_string(a.vertex_dim() / 3) + " vertices, " +
               std::to_string(a.conditions().size()) + " conditions, mode " + engine_mode_name(a.mode()) + ">";
      });

  m.def(
      "load_audio",
      [](const Path& path) {
        std::vector<float> s;
        {
          py::gil_scoped_release nogil;
          s = load_audio(path.string());
        }
        const auto n = static_cast<py::ssize_t>(s.size());
        auto* owned = new std::vector<float>(std::move(s));
        py::capsule base(owned, [](void* p) { delete static_cast<std::vector<float>*>(p); });
        return py::array_t<float>({n}, owned->data(), base);
      },
      py::arg("path"),
      R"doc(Reads speech as people record it: WAV/FLAC/OGG/MP3, M4A/AAC, Opus/WebM or the audio track
of MP4/MOV/MKV videos. Returns float32 1-D samples at 16 kHz, channels mixed down to mono
by their mean. codetalker.Error names the file and what was tried.)doc");

  m.def(
      "load_face",
      [](const Path& path, const std::optional<std::string>& subject) {
        Face f;
        {
          py::gil_scoped_release nogil;
          f = load_face(path.string(), subject.value_or(""));
        }
        const auto V = static_cast<py::ssize_t>(f.vertices.size() / 3);
        py::object faces = py::none();
        if (!f.faces.empty()) {
          const auto F = static_cast<py::ssize_t>(f.faces.size() / 3);
          faces = to_array(std::move(f.faces), F, 3);
        }
        return py::make_tuple(to_array(std::move(f.vertices), V, 3), faces);
      },
      py::arg("path"), py::arg("subject") = py::none(),
      R"doc(Reads a neutral face: (vertices, faces) with vertices float32 (V, 3) and faces int32
(F, 3) triangles for a .ply/.obj mesh, None for a .npy array ((V, 3) or (V*3,)) or a
templates .pkl (which needs `subject`; the error lists the subjects it has).)doc");
}
