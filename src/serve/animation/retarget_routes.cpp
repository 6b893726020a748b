#include "retarget_routes.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <exception>
#include <filesystem>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include "../assets.h"
#include "codetalker/export/gltf.h"
#include "codetalker/io/array.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/scene.h"
#include "codetalker/retarget.h"
#include "codetalker/runtime.h"
#include "route_util.h"

namespace codetalker::serve {

using nlohmann::json;

namespace {

// What the picker accepts: the formats io::read_scene reads without Assimp (the readers
// fuzzed in tests/fuzz), so an upload never reaches a parser that was not built for strangers.
const char* const kMeshFormats[] = {".glb", ".gltf", ".ply", ".obj"};
const char* const kBusy = "a fit is running already (one at a time); retry when it ends";

std::string lower_extension(const std::string& filename) {
  return lower_ascii(std::filesystem::path(filename).extension().string());
}

// The parts of a multipart body by name; an unknown part is a 400 listing the accepted ones.
struct Parts {
  std::vector<FormPart> all;
  const FormPart* find(const std::string& name) const {
    for (const FormPart& p : all)
      if (p.name == name) return &p;
    return nullptr;
  }
};
Parts multipart_parts(const Request& req, std::initializer_list<const char*> accepted) {
  if (req.media_type() != "multipart/form-data")
    throw HttpError{415, "send multipart/form-data (the page's form does), not '" + escape_text(utf8_prefix(req.media_type(), 64)) + "'"};
  Parts parts{parse_multipart(req)};
  for (const FormPart& p : parts.all) {
    bool ok = false;
    std::string list;
    for (const char* a : accepted) {
      ok |= p.name == a;
      list += (list.empty() ? "" : ", ") + std::string(a);
    }
    if (!ok) throw HttpError{400, "unknown multipart part '" + utf8_prefix(p.name, 64) + "' (accepted: " + list + ")"};
  }
  return parts;
}

// A mesh as the page draws it: flat positions and triangle indices, in the fit's vertex order.
json mesh_arrays(const std::vector<float>& positions, const std::vector<int32_t>& triangles) {
  return {{"vertices", positions.size() / 3}, {"triangles", triangles.size() / 3}, {"positions", positions},
          {"faces", triangles}};
}

}  // namespace

struct RetargetRoutes::Impl {
  RetargetContext context;
  TempDir temp;

  // One fit at a time, on its own thread so that a request can stop waiting for it.
  struct FitJob {
    io::Mesh source, target;
    std::string source_name, target_name, target_mesh;
    retarget::FitOptions options;
    std::optional<retarget::Fit> result;
    std::exception_ptr error;
    bool done = false;
  };
  std::mutex fit_mutex;
  std::condition_variable fit_done;
  bool fitting = false;
  std::thread fit_thread;

  // The sample sentence on the template, computed once.
  std::once_flag sample_once;
  Animation sample;

  explicit Impl(RetargetContext c) : context(std::move(c)), temp(context.temp_dir) {
    if (!context.face) throw Error("serve: the landmark picker needs the server's face");
    for (const auto& l : context.landmarks)
      if (l.second < 0 || l.second >= static_cast<int64_t>(context.face->vertices.size() / 3))
        throw Error("serve: the default landmark '" + l.first + "' is not a vertex of the server's face");
  }
  ~Impl() {  // the fit's thread takes fit_mutex to end: joined without holding it
    std::thread running;
    {
      std::lock_guard<std::mutex> lock(fit_mutex);
      running = std::move(fit_thread);
    }
    if (running.joinable()) running.join();
  }

  // An uploaded mesh file read as `retarget fit` reads it; `what` names it in errors.
  io::Scene read_upload(const FormPart& part, const std::string& what) {
    const std::string ext = lower_extension(part.filename);
    if (std::find(std::begin(kMeshFormats), std::end(kMeshFormats), ext) == std::end(kMeshFormats))
      throw HttpError{400, what + " must be a .glb, .gltf, .ply or .obj file (its filename is '" +
                               utf8_prefix(part.filename, 64) + "')"};
    if (part.content.empty()) throw HttpError{400, what + " is empty"};
    FileGuard f{temp.file(ext)};
    write_bytes(f.path, part.content);
    try {
      io::Scene scene = io::read_scene(f.path);
      if (scene.meshes.empty()) throw HttpError{400, what + " holds no triangle mesh"};
      // A PLY/OBJ mesh is named after its file: the upload's name, not the temporary's.
      const std::string temp_name = std::filesystem::path(f.path).filename().string();
      for (io::SceneMesh& m : scene.meshes)
        if (m.name == temp_name) m.name = utf8_prefix(std::filesystem::path(part.filename).filename().string(), 128);
      return scene;
    } catch (const Error& e) {
      throw HttpError{400, rename_source(e.what(), f.path, what)};
    }
  }

  size_t pick(const io::Scene& scene, const std::string& spec, const std::string& what) {
    size_t index;
    try {
      index = io::pick_scene_mesh(scene, spec);
    } catch (const Error& e) {
      throw HttpError{400, rename_source(e.what(), scene.path, what)};
    }
    const io::SceneMesh& m = scene.meshes[index];
    if (m.num_vertices() > context.max_vertices)
      throw HttpError{413, what + ": mesh '" + utf8_prefix(m.name, 64) + "' has " + std::to_string(m.num_vertices()) +
                               " vertices, more than the server's limit of " + std::to_string(context.max_vertices)};
    if (m.triangles.empty()) throw HttpError{400, what + ": mesh '" + utf8_prefix(m.name, 64) + "' has no triangles"};
    return index;
  }

  // ------------------------------------------------------------ GET /v1/retarget/source, POST mesh

  void source(Response& res) {
    json j = mesh_arrays(context.face->vertices, context.face->faces);
    j["name"] = "the server's template";
    j["landmarks"] = json::array();
    for (const auto& [name, vertex] : context.landmarks) j["landmarks"].push_back({{"name", name}, {"source", vertex}});
    send_json(res, 200, j);
  }

  void mesh(const Request& req, Response& res) {
    check_params(req, {"mesh"});
    const Parts parts = multipart_parts(req, {"mesh"});
    const FormPart* part = parts.find("mesh");
    if (!part) throw HttpError{400, "the multipart body has no part 'mesh'"};
    const std::string what = "the uploaded mesh '" + utf8_prefix(part->filename, 64) + "'";
    context.admitted([&] {
      const io::Scene scene = read_upload(*part, what);
      const size_t index = pick(scene, req.param("mesh"), what);
      const io::SceneMesh& m = scene.meshes[index];
      json list = json::array();
      for (size_t i = 0; i < scene.meshes.size(); ++i) {
        const io::SceneMesh& s = scene.meshes[i];
        list.push_back({{"index", i}, {"name", s.name}, {"vertices", s.num_vertices()}, {"triangles", s.num_triangles()},
                        {"morph_targets", s.targets.size()}});
      }
      json j = mesh_arrays(m.positions, m.triangles);
      j["file"] = utf8_prefix(part->filename, 256);
      j["meshes"] = list;
      j["index"] = index;
      j["name"] = m.name;
      send_json(res, 200, j);
    });
  }

  // ------------------------------------------------------------ POST /v1/retarget/fit

  void fit(const Request& req, Response& res) {
    check_params(req, {"target_mesh", "force"});
    const std::string force = req.param("force");
    if (req.has_param("force") && force != "0" && force != "1") throw HttpError{400, "force must be 0 or 1"};
    const Parts parts = multipart_parts(req, {"target", "landmarks", "source"});
    const FormPart* target_part = parts.find("target");
    if (!target_part) throw HttpError{400, "the multipart body has no part 'target' (the mesh to fit onto)"};
    if (busy()) throw HttpError{503, kBusy};  // before reading the uploads (checked again below)
    auto job = std::make_shared<FitJob>();
    job->options.quiet = true;
    job->options.force = force == "1";

    const std::string target_what = "the target '" + utf8_prefix(target_part->filename, 64) + "'";
    const io::Scene target_scene = read_upload(*target_part, target_what);
    const io::SceneMesh& target = target_scene.meshes[pick(target_scene, req.param("target_mesh"), target_what)];
    job->target = target.as_mesh();
    job->target_name = utf8_prefix(target_part->filename, 256);
    job->target_mesh = target.name;
    if (const FormPart* s = parts.find("source")) {
      const std::string what = "the source '" + utf8_prefix(s->filename, 64) + "'";
      const io::Scene scene = read_upload(*s, what);
      job->source = scene.meshes[pick(scene, "", what)].as_mesh();
      job->source_name = utf8_prefix(s->filename, 256);
    } else {
      job->source = io::Mesh{context.face->vertices, context.face->faces};
      job->source_name = "the server's template";
    }
    if (const FormPart* l = parts.find("landmarks")) {
      FileGuard f{temp.file(".json")};
      write_bytes(f.path, l->content);
      try {
        job->options.landmarks = retarget::read_landmarks(f.path, job->source.num_vertices(), job->target.num_vertices());
      } catch (const Error& e) {
        throw HttpError{400, rename_source(e.what(), f.path, "the landmarks")};
      }
    }

    std::unique_lock<std::mutex> lock(fit_mutex);
    if (fitting) throw HttpError{503, kBusy};
    if (fit_thread.joinable()) fit_thread.join();  // the last one has ended: fitting is false
    fitting = true;
    fit_thread = std::thread([this, job] {
      try {
        const BlasSection blas;
        job->result = retarget::fit(job->source, job->source_name, job->target, job->target_name, job->target_mesh,
                                    job->options);
      } catch (...) {
        job->error = std::current_exception();
      }
      std::lock_guard<std::mutex> done(fit_mutex);
      job->done = true;
      fitting = false;
      fit_done.notify_all();
    });
    const auto limit = std::chrono::duration<double>(context.fit_timeout_s);
    if (!fit_done.wait_for(lock, limit, [&] { return job->done; })) {
      throw HttpError{503, "the fit took longer than the server's limit of " + std::to_string(context.fit_timeout_s) +
                               " s (a smaller mesh fits faster); no other fit starts until it ends"};
    }
    lock.unlock();
    if (job->error) {
      try {
        std::rethrow_exception(job->error);
      } catch (const Error& e) {  // a target the fit refuses (not a head, landmarks it cannot use)
        throw HttpError{400, e.what()};
      }
    }
    const retarget::Fit& f = *job->result;
    FileGuard file{temp.file(".fit")};
    retarget::write_fit(file.path, f);
    json j;
    j["report"] = json::parse(retarget::report_json(f));
    j["summary"] = retarget::describe(f.report);
    j["fit"] = read_bytes(file.path);
    j["target_mesh"] = f.target_mesh;
    j["fitted_source"] = f.fitted_source;
    j["source_faces"] = f.source_triangles;
    j["landmarks"] = job->options.landmarks.size();
    res.set_header("Cache-Control", "no-store");
    send_json(res, 200, j);
  }

  // ------------------------------------------------------------ POST /v1/retarget/apply

  void apply(const Request& req, Response& res) {
    check_params(req, {"format"});
    const std::string format = req.has_param("format") ? req.param("format") : "glb";
    if (format != "glb" && format != "npy") throw HttpError{400, "format must be glb or npy, got '" + utf8_prefix(format, 32) + "'"};
    if (req.body.empty()) throw HttpError{400, "no FIT: the body is empty (send the FIT file `retarget fit` wrote)"};
    context.admitted([&] {
      FileGuard f{temp.file(".fit")};
      write_bytes(f.path, req.body);
      std::optional<retarget::Retarget> rt;
      try {
        rt.emplace(f.path);
      } catch (const Error& e) {
        throw HttpError{400, rename_source(e.what(), f.path, "the FIT")};
      }
      const retarget::Fit& fit = rt->fit();
      const io::Mesh face{context.face->vertices, context.face->faces};
      if (!(fit.source == retarget::identity_of(face)))
        throw HttpError{400, "the FIT was fitted from another source (" + std::to_string(fit.source.vertices) +
                                 " vertices, hash " + fit.source.hash + "), not the server's template (" +
                                 std::to_string(face.num_vertices()) + " vertices): the server animates its template"};
      const BlasSection blas;
      std::call_once(sample_once, [&] { sample = context.sample_animation(); });
      const std::vector<float> target = rt->apply(sample.vertices.data(), sample.frames, sample.vertex_dim, "the sample");
      const int64_t width = rt->target_vertices() * 3;
      res.set_header("X-Frames", std::to_string(sample.frames));
      res.set_header("X-Fps", std::to_string(sample.fps));
      res.set_header("Cache-Control", "no-store");
      if (format == "npy") {
        const std::vector<uint8_t> b = io::npy_bytes(io::Array::from_floats(target, {sample.frames, width}));
        res.set_content(std::string(b.begin(), b.end()), "application/octet-stream");
        return;
      }
      exporter::GlbInput in;
      in.base = fit.target_rest;
      in.faces = fit.target_triangles;
      in.frames = target.data();
      in.num_frames = sample.frames;
      in.fps = sample.fps;
      res.set_content(exporter::glb_bytes(in, nullptr), "model/gltf-binary");
    });
  }

  bool busy() {
    std::lock_guard<std::mutex> lock(fit_mutex);
    return fitting;
  }

  json info() {
    json formats = json::array();
    for (const char* f : kMeshFormats) formats.push_back(f);
    return {{"fitting", busy()},
            {"formats", formats},
            {"limits",
             {{"max_body", context.max_body}, {"max_vertices", context.max_vertices}, {"fit_timeout_s", context.fit_timeout_s}}}};
  }

};

RetargetRoutes::RetargetRoutes(RetargetContext context) : impl_(std::make_unique<Impl>(std::move(context))) {}
RetargetRoutes::~RetargetRoutes() = default;

void RetargetRoutes::add_to(HttpServer& http) {
  Impl* p = impl_.get();
  for (const EmbeddedFile& f : viewer_files()) {
    if (std::string(f.name) != "retarget.html") continue;
    Route page{"GET", "/retarget", [body = std::string(f.data, f.size)](const Request&, Response& res) {
                 res.set_header("Cache-Control", "no-cache");
                 res.set_content(body, "text/html; charset=utf-8");
               }};
    page.quick = page.exact = true;
    http.add(std::move(page));
  }
  http.get("/v1/retarget", [p](const Request&, Response& res) { send_json(res, 200, p->info()); }, /*quick=*/true);
  http.get("/v1/retarget/source", [p](const Request&, Response& res) { p->source(res); });
  const size_t body = p->context.max_body;
  http.post("/v1/retarget/mesh", [p](const Request& req, Response& res) { guarded([&] { p->mesh(req, res); }); }, body);
  http.post("/v1/retarget/fit", [p](const Request& req, Response& res) { guarded([&] { p->fit(req, res); }); }, body);
  http.post("/v1/retarget/apply", [p](const Request& req, Response& res) { guarded([&] { p->apply(req, res); }); },
            body);
}

}  // namespace codetalker::serve
