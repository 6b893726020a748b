// The C API of characters (codetalker_c.h): a Retarget (codetalker/retarget.h) and a Rig
// (codetalker/rig.h) behind opaque handles, with the conventions of codetalker_c.cpp.
#include <algorithm>
#include <cstring>
#include <string>
#include <vector>

#include "capi_support.h"
#include "codetalker/retarget.h"
#include "codetalker/rig.h"
#include "codetalker/rig/arkit.h"

struct ct_retarget {
  ct_retarget(codetalker::retarget::Retarget r, std::string p) : retarget(std::move(r)), path(std::move(p)) {}
  codetalker::retarget::Retarget retarget;
  std::string path;  // the FIT file, named in errors about frames
};

struct ct_rig {
  ct_rig(codetalker::rig::Rig r, std::string p) : rig(std::move(r)), path(std::move(p)) {
    const codetalker::rig::ArkitMapping mapping = codetalker::rig::map_to_arkit(rig.names());
    for (size_t k = 0; k < rig.names().size(); ++k) {
      names.push_back(rig.names()[k].c_str());
      const int a = mapping.arkit[k];
      arkit.push_back(a < 0 ? "" : codetalker::rig::arkit_names()[static_cast<size_t>(a)].c_str());
    }
    names.push_back(nullptr);
    arkit.push_back(nullptr);
  }
  codetalker::rig::Rig rig;  // its solve_next state is the handle's stream
  std::string path;          // the rig file, named in errors about frames
  std::vector<const char*> names, arkit;  // NULL-terminated
};

namespace {

using namespace codetalker::capi;

// The library names the frames' source in its FormatErrors about them; through the C API
// the frames are an argument (CT_ERROR_INVALID_ARGUMENT), named with the file of the handle.
template <class F>
auto frames_are_arguments(F&& f) {
  try {
    return f();
  } catch (const codetalker::Error& e) {  // FormatError included
    throw_status(CT_ERROR_INVALID_ARGUMENT, e.what());
  }
}

void need_length(size_t got, int64_t want, const char* fn, const char* what, const std::string& file) {
  if (static_cast<int64_t>(got) != want)
    throw_status(CT_ERROR_INVALID_ARGUMENT, std::string(fn) + ": " + what + " has " + std::to_string(got) +
                                                " floats, " + file + " needs " + std::to_string(want));
}

void need_frames(int64_t n_frames, const char* fn) {
  if (n_frames < 1)
    throw_status(CT_ERROR_INVALID_ARGUMENT, std::string(fn) + ": n_frames " + std::to_string(n_frames) + " (give at least 1)");
}

}  // namespace

extern "C" {

// ---------------------------------------------------------------- retargeting

ct_status ct_retarget_open(const char* fit_path, ct_retarget** retarget) {
  if (retarget) *retarget = nullptr;
  return guarded(CT_ERROR_FORMAT, [&] {
    need(fit_path, "ct_retarget_open", "fit_path");
    need(retarget, "ct_retarget_open", "retarget");
    *retarget = new ct_retarget(codetalker::retarget::Retarget(fit_path), fit_path);
  });
}

void ct_retarget_destroy(ct_retarget* r) { delete r; }

int64_t ct_retarget_source_dim(const ct_retarget* r) {
  return have(r, "ct_retarget_source_dim") ? 3 * r->retarget.source_vertices() : 0;
}
int64_t ct_retarget_target_dim(const ct_retarget* r) {
  return have(r, "ct_retarget_target_dim") ? 3 * r->retarget.target_vertices() : 0;
}

ct_status ct_retarget_target_face(const ct_retarget* r, ct_face* face) {
  if (face) *face = ct_face{};
  return guarded(CT_ERROR_INVALID_ARGUMENT, [&] {
    need(r, "ct_retarget_target_face", "retarget");
    need(face, "ct_retarget_target_face", "face");
    *face = face_of(r->retarget.fit().target_rest, r->retarget.fit().target_triangles);
  });
}

ct_status ct_retarget_apply(const ct_retarget* r, const float* frames, int64_t n_frames, int64_t width,
                            ct_animation* out) {
  if (out) *out = ct_animation{};
  return guarded(CT_ERROR_INVALID_ARGUMENT, [&] {
    const char* fn = "ct_retarget_apply";
    need(r, fn, "retarget");
    need(frames, fn, "frames");
    need(out, fn, "out");
    need_frames(n_frames, fn);
    const std::vector<float> target = frames_are_arguments(
        [&] { return r->retarget.apply(frames, n_frames, width, std::string(fn) + ": frames for " + r->path); });
    out->vertices = malloc_copy(target);
    out->frames = n_frames;
    out->vertex_dim = 3 * r->retarget.target_vertices();
    out->fps = 0;
  });
}

ct_status ct_retarget_apply_frame(const ct_retarget* r, const float* source, size_t source_len, float* target,
                                  size_t target_len) {
  return guarded(CT_ERROR_INVALID_ARGUMENT, [&] {
    const char* fn = "ct_retarget_apply_frame";
    need(r, fn, "retarget");
    need(source, fn, "source");
    need(target, fn, "target");
    need_length(target_len, 3 * r->retarget.target_vertices(), fn, "target", "the target of " + r->path);
    // Through apply(): the same width and finiteness checks, then one frame's numbers.
    const std::vector<float> out = frames_are_arguments([&] {
      return r->retarget.apply(source, 1, static_cast<int64_t>(source_len), std::string(fn) + ": source for " + r->path);
    });
    std::memcpy(target, out.data(), out.size() * sizeof(float));
  });
}

// ---------------------------------------------------------------- rigs

void ct_rig_options_init(ct_rig_options* o) {
  if (!o) return;
  const codetalker::rig::SolveOptions d;
  *o = ct_rig_options{};
  o->smooth = d.smooth;
  o->sparsity = d.sparsity;
  o->max_iterations = d.max_iterations;
  o->tolerance = d.tolerance;
}

ct_status ct_rig_open(const char* path, const ct_rig_options* options, ct_rig** rig) {
  if (rig) *rig = nullptr;
  // A plain Error here is about the options (files raise FormatErrors): CT_ERROR_INVALID_ARGUMENT.
  return guarded(CT_ERROR_INVALID_ARGUMENT, [&] {
    need(path, "ct_rig_open", "path");
    need(rig, "ct_rig_open", "rig");
    ct_rig_options o;
    ct_rig_options_init(&o);
    if (options) o = *options;
    codetalker::rig::SolveOptions so;
    so.smooth = o.smooth;
    so.sparsity = o.sparsity;
    so.max_iterations = o.max_iterations;
    so.tolerance = o.tolerance;
    *rig = new ct_rig(codetalker::rig::Rig::load(path, str(o.mesh), so), path);
  });
}

void ct_rig_destroy(ct_rig* rig) { delete rig; }

int64_t ct_rig_vertex_dim(const ct_rig* rig) { return have(rig, "ct_rig_vertex_dim") ? 3 * rig->rig.num_vertices() : 0; }
int64_t ct_rig_target_count(const ct_rig* rig) { return have(rig, "ct_rig_target_count") ? rig->rig.num_targets() : 0; }
const char* const* ct_rig_names(const ct_rig* rig) { return have(rig, "ct_rig_names") ? rig->names.data() : nullptr; }
const char* const* ct_rig_arkit_names(const ct_rig* rig) {
  return have(rig, "ct_rig_arkit_names") ? rig->arkit.data() : nullptr;
}

ct_status ct_rig_solve(const ct_rig* rig, const float* frames, int64_t n_frames, int64_t width, ct_weights* out) {
  if (out) *out = ct_weights{};
  return guarded(CT_ERROR_INVALID_ARGUMENT, [&] {
    const char* fn = "ct_rig_solve";
    need(rig, fn, "rig");
    need(frames, fn, "frames");
    need(out, fn, "out");
    need_frames(n_frames, fn);
    const codetalker::rig::Solution s = frames_are_arguments(
        [&] { return rig->rig.solve(frames, n_frames, width, std::string(fn) + ": frames for " + rig->path); });
    ct_weights w{};
    w.weights = malloc_copy(s.weights);
    w.frames = s.num_frames;
    w.targets = static_cast<int64_t>(s.names.size());
    w.residual_percent = s.report.residual_percent;
    w.at_zero_percent = s.report.at_zero_percent;
    w.at_one_percent = s.report.at_one_percent;
    *out = w;
  });
}

void ct_weights_free(ct_weights* w) {
  if (!w) return;
  std::free(w->weights);
  *w = ct_weights{};
}

ct_status ct_rig_solve_next(ct_rig* rig, const float* frame, size_t frame_len, float* weights, size_t weights_len) {
  return guarded(CT_ERROR_INVALID_ARGUMENT, [&] {
    const char* fn = "ct_rig_solve_next";
    need(rig, fn, "rig");
    need(frame, fn, "frame");
    need(weights, fn, "weights");
    const std::string of = "the mesh of " + rig->path;
    need_length(frame_len, 3 * rig->rig.num_vertices(), fn, "frame", of);
    need_length(weights_len, rig->rig.num_targets(), fn, "weights", "the targets of " + rig->path);
    const std::vector<float> w = frames_are_arguments([&] {
      try {
        return rig->rig.solve_next(frame);
      } catch (const codetalker::Error& e) {  // it names no file: say which rig
        throw codetalker::Error(std::string(fn) + ": frame for " + rig->path + ": " + e.what());
      }
    });
    std::copy(w.begin(), w.end(), weights);
  });
}

void ct_rig_reset(ct_rig* rig) {
  if (rig) rig->rig.reset();
}

}  // extern "C"
