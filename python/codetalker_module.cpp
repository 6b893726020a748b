// The Python module `codetalker` (pybind11): the public C++ API of codetalker.h with
// numpy arrays in and out (retargets and rigs: characters_module.cpp). The GIL is released while models load and while frames are
// computed (re-acquired only to call a progress callback), so Python threads sharing one
// Animator run in parallel, as the C++ threads of the header's thread-safety note do.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "codetalker/codetalker.h"
#include "codetalker/export/gltf.h"
#include "module_support.h"

using namespace codetalker;
using namespace codetalker::python;

namespace {

using Path = std::filesystem::path;

// 1-D speech samples (float32, or anything numpy converts to it); otherwise codetalker::Error,
// raised as codetalker.BadValueError (a ValueError) like the library's own bad values.
FloatIn speech_arg(const FloatIn& a, const char* what) {
  if (a.ndim() != 1)
    throw Error(std::string(what) + " must be a 1-D array of 16 kHz mono samples, got " + std::to_string(a.ndim()) +
                " dimensions");
  return a;
}

// A template of shape (V, 3) or (V*3,); the library checks V against the model.
FloatIn template_arg(const FloatIn& a) {
  const bool ok = (a.ndim() == 1 && a.shape(0) % 3 == 0) || (a.ndim() == 2 && a.shape(1) == 3);
  if (!ok) throw Error("template must have shape (V, 3) or (V*3,), got " + shape_of(a));
  return a;
}

py::array_t<float> frames_array(std::vector<float>&& v, int64_t vertex_dim) {
  const auto rows = static_cast<py::ssize_t>(v.size() / static_cast<size_t>(vertex_dim));
  return to_array(std::move(v), rows, vertex_dim);
}

StyleChoice style_of(const std::string& condition, const std::optional<std::string>& condition2, double weight) {
  return {condition, condition2.value_or(""), weight};
}

// ---- Errors: codetalker.Error (a RuntimeError) and subclasses that are also the built-in
// exception Python code expects, chosen from the library's exception and message (the text
// stays the library's, as the CLI prints it after "codetalker: error: ").
struct ErrorTypes {
  PyObject* error;         // codetalker.Error(RuntimeError): anything the library raises
  PyObject* file_error;    // FileError(Error, OSError): a file that exists but cannot be read
  PyObject* missing_file;  // MissingFileError(FileError, FileNotFoundError)
  PyObject* format_error;  // FormatError(Error, ValueError): a file's content is malformed
  PyObject* bad_value;     // BadValueError(Error, ValueError): a bad argument or setting
  PyObject* cancelled;     // Cancelled(Error): a progress callback returned False
};
ErrorTypes g_errors{};

PyObject* new_error_type(py::module_& m, const char* name, const char* doc, std::vector<PyObject*> bases) {
  py::tuple base_tuple(bases.size());
  for (size_t i = 0; i < bases.size(); ++i) base_tuple[i] = py::reinterpret_borrow<py::object>(bases[i]);
  // str(e) is the message alone, also for the OSError subclasses whose filename is set
  // (OSError's own __str__ would print "[Errno 2] ...: 'path'" instead).
  py::dict body;
  body["__str__"] = py::module_::import("builtins").attr("BaseException").attr("__str__");
  body["__module__"] = "codetalker";
  PyObject* type = PyErr_NewExceptionWithDoc((std::string("codetalker.") + name).c_str(), doc, base_tuple.ptr(),
                                             body.ptr());
  if (!type) throw py::error_already_set();
  m.add_object(name, py::handle(type));  // the module keeps a reference for its lifetime
  return type;
}

// The errno whose strerror() text ends `what` ("cannot open: Permission denied" → EACCES), or 0.
int errno_named_in(const std::string& what) {
  for (int e = 1; e < 134; ++e) {
    const std::string text = std::strerror(e);
    const std::string tail = ": " + text;
    if (what.size() > tail.size() && what.compare(what.size() - tail.size(), std::string::npos, tail) == 0)
      return e;
  }
  return 0;
}

bool starts_with(const std::string& s, const char* prefix) { return s.rfind(prefix, 0) == 0; }

// Raises the FormatError `e` as the Python exception its cause calls for.
void raise_format_error(const FormatError& e) {
  const std::string& path = e.path();
  const std::string message = e.what();
  const std::string what = path.empty() ? message : message.substr(std::min(message.size(), path.size() + 2));
  PyObject* type = g_errors.format_error;
  int err = 0;
  std::string filename = path;
  constexpr const char* kNamedMissing = " not found: '";  // a file a config names (models/load.cpp)
  const size_t named = what.find(kNamedMissing);
  if (!path.empty() && ::access(path.c_str(), F_OK) != 0) {
    type = g_errors.missing_file, err = ENOENT;
  } else if (named != std::string::npos) {
    const size_t begin = named + std::strlen(kNamedMissing), end = what.find('\'', begin);
    type = g_errors.missing_file, err = ENOENT;
    if (end != std::string::npos) filename = what.substr(begin, end - begin);
  } else if (starts_with(what, "cannot open: ") || starts_with(what, "cannot memory-map: ") ||
             starts_with(what, "read failed")) {
    type = g_errors.file_error, err = errno_named_in(what);
  } else if (starts_with(what, "not a regular file")) {  // as open() of a folder: IsADirectoryError's errno
    type = g_errors.file_error, err = std::filesystem::is_directory(path) ? EISDIR : 0;
  }
  py::object exc = py::reinterpret_borrow<py::object>(type)(message);
  if (type != g_errors.format_error) {
    if (err) {
      exc.attr("errno") = err;
      exc.attr("strerror") = std::strerror(err);
    }
    if (!filename.empty()) exc.attr("filename") = filename;
  }
  PyErr_SetObject(type, exc.ptr());
}

void translate_errors(std::exception_ptr p) {
  try {
    if (p) std::rethrow_exception(p);
  } catch (const Cancelled& e) {
    PyErr_SetString(g_errors.cancelled, e.what());
  } catch (const FormatError& e) {
    raise_format_error(e);
  } catch (const Error& e) {
    // Plain library errors are about values: unknown condition or mode, weight outside
    // [0, 1], audio too short, wrong template size, push after finish (as io's ValueError
    // for an operation on a closed file).
    PyErr_SetString(g_errors.bad_value, e.what());
  }
}

// ---- Ctrl-C between frames. Python runs its SIGINT handler (KeyboardInterrupt) only in the
// main thread between bytecodes, never while animate() computes with the GIL released, so
// the frame callback looks for a pending signal itself: on the main thread, at most every
// 50 ms (taking the GIL back from busy Python threads costs up to their switch interval).
unsigned long g_main_thread = 0;

struct InterruptCheck {
  static constexpr auto kEvery = std::chrono::milliseconds(50);
  bool on_main = PyThread_get_thread_ident() == g_main_thread;  // constructed holding the GIL
  std::chrono::steady_clock::time_point next{};                 // the first frame checks

  bool due() {
    if (!on_main) return false;
    const auto now = std::chrono::steady_clock::now();
    if (now < next) return false;
    next = now + kEvery;
    return true;
  }
};

// Runs `call` with the GIL released, giving it a ProgressFn that, under the GIL, raises a
// pending KeyboardInterrupt (InterruptCheck) and calls the Python `progress(done, total)`: a
// False return cancels (Cancelled), an exception raised by the callback or the interrupt
// cancels the work and is re-raised as itself.
template <typename F>
auto with_progress(const py::object& progress, F&& call) {
  const bool user = !progress.is_none();
  if (user && !PyCallable_Check(progress.ptr()))
    throw py::type_error("progress must be a callable (done, total) or None");
  InterruptCheck interrupt;
  std::optional<py::error_already_set> raised;
  ProgressFn fn = [&](int64_t done, int64_t total) {
    const bool check_signals = interrupt.due();
    if (!user && !check_signals) return true;
    py::gil_scoped_acquire gil;
    try {
      if (check_signals && PyErr_CheckSignals() != 0) throw py::error_already_set();
      if (!user) return true;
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

// export_glb / glb_bytes arguments as the exporter's input; the arrays stay owned by the caller.
struct GlbArgs {
  FloatIn frames, vertices;
  IntIn faces;
  exporter::GlbInput in;
};

GlbArgs glb_args(const FloatIn& frames, const FloatIn& vertices, const IntIn& faces, double fps, int64_t basis,
                 double tolerance, const std::string& interpolation) {
  if (frames.ndim() != 2)
    throw Error("frames must be a 2-D array (T, V*3), got " + std::to_string(frames.ndim()) + " dimensions");
  if (!((faces.ndim() == 2 && faces.shape(1) == 3) || (faces.ndim() == 1 && faces.shape(0) % 3 == 0)))
    throw Error("faces must have shape (F, 3) or (F*3,)");
  GlbArgs a{frames, template_arg(vertices), faces, {}};
  a.in.base.assign(a.vertices.data(), a.vertices.data() + a.vertices.size());
  a.in.faces.assign(a.faces.data(), a.faces.data() + a.faces.size());
  a.in.frames = a.frames.data();
  a.in.num_frames = a.frames.shape(0);
  a.in.frame_floats = a.frames.shape(1);
  a.in.fps = fps;
  a.in.basis = basis;
  a.in.tolerance = tolerance;
  a.in.interpolation = exporter::parse_interpolation(interpolation);
  a.in.frames_name = "frames";
  a.in.mesh_name = "vertices/faces";
  return a;
}

// The exporter names the arrays in its FormatErrors as files ("frames: ..."): here they are
// values (BadValueError); errors about the output or audio file stay file errors.
template <typename F>
auto arrays_are_values(const exporter::GlbInput& in, F&& f) {
  try {
    return f();
  } catch (const FormatError& e) {
    if (e.path() == in.frames_name || e.path() == in.mesh_name) throw Error(e.what());
    throw;
  }
}

py::dict glb_stats(const exporter::GlbStats& s) {
  py::dict d;
  d["frames"] = s.frames;
  d["vertices"] = s.vertices;
  d["triangles"] = s.triangles;
  d["targets"] = s.targets;
  d["one_per_frame"] = s.one_per_frame;
  d["face_size"] = s.face_size;
  d["max_error"] = s.max_error;
  d["bytes"] = s.bytes;
  return d;
}

const char* kGlbArgsDoc = R"doc(frames         float32 (T, V*3): the animation, template included (animate()'s output)
vertices       the rest face, (V, 3) or (V*3,); faces: int32 triangles (F, 3)
fps            frames per second of the clip (Animator.fps)
basis          -1: the fewest PCA morph targets within tolerance x the face size; 0: one
               target per frame (exact); K > 0: K PCA targets
interpolation  "linear" or "step")doc";

}  // namespace

// codetalker._codetalker, the compiled part of the package codetalker (python/codetalker/__init__.py
// re-exports it and documents the whole).
PYBIND11_MODULE(_codetalker, m) {
  m.doc() = "The compiled part of the codetalker package: import codetalker.";
  m.attr("__version__") = version();
  g_main_thread = py::module_::import("threading").attr("main_thread")().attr("ident").cast<unsigned long>();

  ErrorTypes& e = g_errors;
  e.error = new_error_type(m, "Error",
                           "An error of the codetalker library; the message names the file or value at fault.",
                           {PyExc_RuntimeError});
  e.file_error = new_error_type(m, "FileError",
                                "A file that cannot be read (also an OSError: errno, strerror and filename are set).",
                                {e.error, PyExc_OSError});
  e.missing_file = new_error_type(m, "MissingFileError", "A file that does not exist (also a FileNotFoundError).",
                                  {e.file_error, PyExc_FileNotFoundError});
  e.format_error = new_error_type(m, "FormatError", "A file whose content is malformed (also a ValueError).",
                                  {e.error, PyExc_ValueError});
  e.bad_value = new_error_type(m, "BadValueError",
                               "A bad argument or setting: shape, condition, weight, mode, audio too short "
                               "(also a ValueError).",
                               {e.error, PyExc_ValueError});
  e.cancelled = new_error_type(m, "Cancelled", "Raised by Animator.animate when its progress callback returned False.",
                               {e.error});
  py::register_exception_translator(translate_errors);
  bind_characters(m);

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
             if (threads && *threads < 1) throw Error("threads must be None or positive");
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
           R"doc(Loads a model (str or os.PathLike paths). Errors name the file at fault: a missing one
raises codetalker.MissingFileError (a FileNotFoundError), a malformed one FormatError.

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
Errors (codetalker.BadValueError, a ValueError): wrong template size, unknown condition
(the message lists the valid ones), weight outside [0, 1], speech shorter than
self.min_samples. Ctrl-C raises KeyboardInterrupt between frames. Thread-safe.)doc")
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
      .def(
          "with_mode",
          [](const Animator& a, const std::string& mode, int64_t window) {
            const EngineMode engine = parse_engine_mode(mode);
            py::gil_scoped_release nogil;
            return a.with_mode(engine, window);
          },
          py::arg("mode"), py::arg("window") = 0,
          R"doc(The same loaded model in another engine mode ("exact", "window", "cached" or
"reference"; window 0 keeps this one's): shares the weights, loads nothing. Thread-safe.)doc")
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
        return to_array(std::move(s));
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

  m.def(
      "glb_bytes",
      [](const FloatIn& frames, const FloatIn& vertices, const IntIn& faces, double fps, int64_t basis,
         double tolerance, const std::string& interpolation) {
        GlbArgs a = glb_args(frames, vertices, faces, fps, basis, tolerance, interpolation);
        std::string bytes;
        {
          py::gil_scoped_release nogil;
          bytes = arrays_are_values(a.in, [&] { return exporter::glb_bytes(a.in); });
        }
        return py::bytes(bytes);
      },
      py::arg("frames"), py::arg("vertices"), py::arg("faces"), py::arg("fps"), py::kw_only(), py::arg("basis") = -1,
      py::arg("tolerance") = 1e-4, py::arg("interpolation") = "linear",
      (std::string("The animation as a glTF 2.0 binary (.glb) in memory: bytes (docs/EXPORT.md).\n\n") + kGlbArgsDoc)
          .c_str());

  m.def(
      "export_glb",
      [](const Path& path, const FloatIn& frames, const FloatIn& vertices, const IntIn& faces, double fps,
         const std::optional<Path>& audio, int64_t basis, double tolerance, const std::string& interpolation) {
        GlbArgs a = glb_args(frames, vertices, faces, fps, basis, tolerance, interpolation);
        exporter::GlbStats stats;
        {
          py::gil_scoped_release nogil;
          const std::string audio_path = audio ? audio->string() : "";
          stats = arrays_are_values(a.in, [&] { return exporter::write_glb(a.in, path.string(), audio_path); });
        }
        return glb_stats(stats);
      },
      py::arg("path"), py::arg("frames"), py::arg("vertices"), py::arg("faces"), py::arg("fps"), py::kw_only(),
      py::arg("audio") = py::none(), py::arg("basis") = -1, py::arg("tolerance") = 1e-4,
      py::arg("interpolation") = "linear",
      (std::string("Writes the animation as a glTF 2.0 binary (.glb), atomically; what `codetalker export`\n"
                   "writes. audio: a speech file copied beside it (ANIM.glb + x.wav -> ANIM.wav) and named\n"
                   "in its extras. Returns the statistics: dict of frames, vertices, triangles, targets,\n"
                   "one_per_frame, face_size, max_error (model units), bytes.\n\n") +
       kGlbArgsDoc)
          .c_str());
}
