// A user's character: the fit (given, cached or computed), the Retarget built on it, and the
// rig solved from the retargeted frames (include/codetalker/character.h).
#include "codetalker/character.h"

#include <cctype>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/scene.h"

namespace fs = std::filesystem;

namespace codetalker::character {

namespace {

// A file name part from a mesh name: letters, digits, '-' and '_' kept, anything else '_'.
std::string file_part(const std::string& s) {
  std::string out;
  for (char c : s) out += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_') ? c : '_';
  return out.substr(0, 64);
}

// Why the cache at `path` cannot be used for (source, target), or "" when it can.
std::string stale_reason(const std::string& path, const retarget::MeshIdentity& source,
                         const retarget::MeshIdentity& target, retarget::Fit* fit) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return "no cached fit";
  try {
    *fit = retarget::read_fit(path);
  } catch (const Error& e) {
    return std::string("the cached fit is unreadable (") + e.what() + ")";
  }
  if (!(fit->source == source)) return "the cached fit is of another source template";
  if (!(fit->target == target)) return "the cached fit is of another version of the mesh";
  return "";
}

// The fit of `source` onto `target` (the mesh `mesh_name` of `target_path`), from the cache or
// computed and cached.
retarget::Fit fit_through_cache(const io::Mesh& source, const std::string& source_name, const io::Mesh& target,
                                const std::string& target_path, const std::string& mesh_spec,
                                const std::string& mesh_name, const CharacterOptions& options, FitOrigin* origin) {
  const retarget::MeshIdentity sid = retarget::identity_of(source), tid = retarget::identity_of(target);
  const std::string cache = fit_cache_path(target_path, mesh_spec, sid, options.cache_dir);
  retarget::Fit fit;
  FitOrigin o;
  o.reason = stale_reason(cache, sid, tid, &fit);
  if (o.reason.empty()) {
    o.path = cache;
    if (origin) *origin = o;
    return fit;
  }
  o.computed = true;
  if (!options.quiet)
    std::fprintf(stderr, "fitting %s onto %s mesh %s (%s)...\n", source_name.c_str(), target_path.c_str(),
                 mesh_name.c_str(), o.reason.c_str());
  retarget::FitOptions fo;
  fo.quiet = options.quiet;
  fit = retarget::fit(source, source_name, target, target_path, mesh_name, fo);
  try {
    retarget::write_fit(cache, fit);
    o.path = cache;
  } catch (const Error& e) {
    // A read-only folder (a shared asset): the fit is still used, only not kept.
    std::fprintf(stderr, "note: the fit is not cached (%s)\n", e.what());
  }
  if (!options.quiet)
    std::fprintf(stderr, "%s%s%s\n", retarget::describe(fit.report).c_str(), o.path.empty() ? "" : "cached ",
                 o.path.c_str());
  if (origin) *origin = o;
  return fit;
}

}  // namespace

bool is_fit_file(const std::string& path) {
  // A FIT is JSON; of the scene formats only .gltf is JSON too (whose keys are sorted, as the
  // FIT's, so "format" is not at its head: the extension tells them apart).
  std::string ext = fs::path(path).extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (ext == ".gltf") return false;
  std::ifstream in(path, std::ios::binary);
  char c = 0;
  while (in.get(c) && std::isspace(static_cast<unsigned char>(c))) {}
  return in && c == '{';
}

std::string fit_cache_path(const std::string& target_path, const std::string& target_mesh,
                           const retarget::MeshIdentity& source, const std::string& cache_dir) {
  const fs::path target(target_path);
  const fs::path dir = cache_dir.empty() ? target.parent_path() : fs::path(cache_dir);
  std::string name = target.filename().string();
  if (!target_mesh.empty()) name += "." + file_part(target_mesh);
  return (dir / (name + "." + source.hash + ".fit")).string();
}

retarget::Fit cached_fit(const io::Mesh& source, const std::string& source_name, const std::string& target_path,
                         const std::string& target_mesh, const CharacterOptions& options, FitOrigin* origin) {
  const io::Scene scene = io::read_scene(target_path);
  const io::SceneMesh& m = scene.meshes[io::pick_scene_mesh(scene, target_mesh)];
  return fit_through_cache(source, source_name, m.as_mesh(), target_path, target_mesh, m.name, options, origin);
}

struct Character::Impl {
  std::unique_ptr<retarget::Retarget> retarget;
  std::unique_ptr<rig::Rig> rig;
  FitOrigin origin;
  std::string target_path;
};

Character::Character(const io::Mesh& source, const std::string& source_name, const CharacterOptions& options)
    : impl_(std::make_unique<Impl>()) {
  retarget::Fit fit;
  if (!options.rig.empty()) {
    impl_->target_path = options.rig;
    impl_->rig = std::make_unique<rig::Rig>(rig::Rig::load(options.rig, options.rig_mesh, options.solve));
    const rig::Blendshapes& shapes = impl_->rig->shapes();
    const io::Mesh rig_mesh{shapes.base, shapes.triangles};
    if (options.fit.empty()) {
      fit = fit_through_cache(source, source_name, rig_mesh, options.rig, options.rig_mesh, shapes.mesh, options,
                              &impl_->origin);
    } else {
      fit = retarget::read_fit(options.fit);
      impl_->origin.path = options.fit;
      if (!(fit.target == retarget::identity_of(rig_mesh)))
        throw FormatError(options.fit, "the FIT's target (" + std::to_string(fit.target.vertices) + " vertices, hash " +
                                           fit.target.hash + ") is not the rig's mesh " + shapes.mesh + " of " +
                                           options.rig + " (" + std::to_string(rig_mesh.num_vertices()) +
                                           " vertices): fit the template onto that mesh, or leave --fit out");
    }
  } else {
    if (options.target.empty()) throw Error("character: no target (a mesh, a scene or a FIT) and no rig");
    impl_->target_path = options.target;
    if (is_fit_file(options.target)) {
      fit = retarget::read_fit(options.target);
      impl_->origin.path = options.target;
    } else {
      fit = cached_fit(source, source_name, options.target, options.target_mesh, options, &impl_->origin);
    }
  }
  if (fit.source.vertices != source.num_vertices())
    throw FormatError(impl_->origin.path.empty() ? impl_->target_path : impl_->origin.path,
                      "the FIT's source has " + std::to_string(fit.source.vertices) + " vertices, the model's template " +
                          std::to_string(source.num_vertices()) + ": the FIT was made for another model");
  impl_->retarget = std::make_unique<retarget::Retarget>(std::move(fit));
}

Character::~Character() = default;
Character::Character(Character&&) noexcept = default;
Character& Character::operator=(Character&&) noexcept = default;

int64_t Character::source_vertices() const { return impl_->retarget->source_vertices(); }
int64_t Character::target_vertices() const { return impl_->retarget->target_vertices(); }
bool Character::has_rig() const { return impl_->rig != nullptr; }
const retarget::Retarget& Character::retarget() const { return *impl_->retarget; }
const rig::Rig& Character::rig() const {
  if (!impl_->rig) throw Error("character " + impl_->target_path + " has no rig (give a rig to solve weights)");
  return *impl_->rig;
}
const FitOrigin& Character::fit_origin() const { return impl_->origin; }
std::vector<int32_t> Character::target_triangles() const { return impl_->retarget->fit().target_triangles; }
std::string Character::target_path() const { return impl_->target_path; }
std::string Character::target_mesh() const { return impl_->retarget->fit().target_mesh; }

std::vector<float> Character::vertices(const float* frames, int64_t num_frames, int64_t width,
                                       const std::string& name) const {
  return impl_->retarget->apply(frames, num_frames, width, name);
}

rig::Solution Character::weights(const float* frames, int64_t num_frames, int64_t width, const std::string& name) const {
  const std::vector<float> target = vertices(frames, num_frames, width, name);
  return rig().solve(target.data(), num_frames, 3 * target_vertices(), name);
}

Character::Stream::Stream(const Character& character) : character_(&character) {
  if (character.has_rig()) rig_ = std::make_unique<rig::Rig>(character.rig());
}

std::vector<float> Character::Stream::vertices_next(const float* frame) const {
  std::vector<float> out(static_cast<size_t>(3 * character_->target_vertices()));
  character_->retarget().apply_frame(frame, out.data());
  return out;
}

std::vector<float> Character::Stream::weights_next(const float* frame) {
  if (!rig_) character_->rig();  // throws: no rig
  const std::vector<float> target = vertices_next(frame);
  return rig_->solve_next(target.data());
}

void Character::Stream::reset() {
  if (rig_) rig_->reset();
}

}  // namespace codetalker::character
