// The landmark picker's side of `codetalker serve` (docs/SERVING.md, "Landmark picker"): the
// page web/viewer/retarget.html at /retarget and the endpoints it uses.
//
//   GET  /retarget                 the page
//   GET  /v1/retarget              {"fitting", "limits", "formats"}
//   GET  /v1/retarget/source       the server's template as the fit reads it: {"name", "vertices",
//                                  "triangles", "positions": [x0,y0,z0,...], "faces": [...],
//                                  "landmarks": [{"name", "source"}]}
//   POST /v1/retarget/mesh[?mesh=NAME|INDEX]   multipart part `mesh` (.glb/.gltf/.ply/.obj) →
//                                  {"file", "meshes": [{"index","name","vertices","triangles",
//                                  "morph_targets"}], "index", "name", "vertices", "triangles",
//                                  "positions", "faces"}: the chosen mesh in world space, the
//                                  vertex order `retarget fit` uses
//   POST /v1/retarget/fit[?target_mesh=M&force=1]   multipart parts `target` (the mesh file),
//                                  optionally `landmarks` (the JSON list) and `source` (a mesh
//                                  instead of the server's template) → {"report", "summary",
//                                  "fit" (the FIT file's text), "fitted_source", "source_faces"};
//                                  one fit at a time (503 while one runs), at most fit_timeout_s
//   POST /v1/retarget/apply[?format=glb|npy]   body: a FIT of the server's template → the
//                                  server's sample sentence animated and moved onto the target
// Errors are {"error": "..."} naming the part and the problem.
#pragma once

#include <nlohmann/json.hpp>

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "codetalker/codetalker.h"
#include "../http_util.h"

namespace codetalker::serve {

struct RetargetContext {
  const Face* face = nullptr;  // the source template by default: the server's face
  std::string temp_dir;        // uploads are read from files here ("" = $TMPDIR or /tmp)
  // Runs `work` in one of the server's animation slots (HttpError 429 when they are all taken).
  std::function<void(const std::function<void()>& work)> admitted;
  // The server's sample sentence animated on `face`: (T, Vs*3), template included.
  std::function<Animation()> sample_animation;
  // The template's default landmarks (name, vertex of `face`): the page's rows start with them.
  std::vector<std::pair<std::string, int64_t>> landmarks;
  size_t max_body = 20u << 20;    // bytes of an upload (413 beyond)
  int64_t max_vertices = 100000;  // vertices of a mesh to pick on or fit (413 beyond)
  double fit_timeout_s = 120;     // a fit still running then is answered 503 (it finishes alone)
};

class RetargetRoutes {
 public:
  explicit RetargetRoutes(RetargetContext context);
  ~RetargetRoutes();  // waits for a fit still running
  RetargetRoutes(const RetargetRoutes&) = delete;
  RetargetRoutes& operator=(const RetargetRoutes&) = delete;

  void add_to(HttpServer& http);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace codetalker::serve
