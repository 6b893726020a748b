// A user's character driven by the model: the model's frames (its template's vertices) moved
// onto a head of any topology (retarget::Retarget) and, with a blendshape rig, solved into the
// rig's morph-target weights (rig::Rig) — whole clips or streamed frame by frame.
//
// The target is a mesh/scene file (.glb/.gltf/.fbx/.obj/.ply/...) or a FIT (retarget fit).
// Given a mesh, the fit of the model's template onto it is computed once and cached beside the
// mesh (fit_cache_path), keyed by both meshes' identities: a cache whose source or target
// identity is not the current one is recomputed; written atomically. With a rig, the target is
// the rig's chosen mesh (same coordinates as rig::load_blendshapes: scene space), and a FIT
// given for it must have that mesh as its target.
//
// Thread safety: a Character is immutable after construction and may be shared by any number
// of threads (vertices() and weights() are const); a Stream keeps one stream's state.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "codetalker/io/mesh.h"
#include "codetalker/retarget.h"
#include "codetalker/rig.h"

namespace codetalker::character {

struct CharacterOptions {
  // The target head: a mesh/scene file or a FIT. Ignored when `rig` is given (the rig's mesh is
  // the target; `fit`, if given, a FIT onto it).
  std::string target;
  std::string target_mesh;   // mesh of a scene target, by name or index ("" = io::pick_scene_mesh's)
  std::string rig;           // a scene whose chosen mesh has morph targets ("" = no rig)
  std::string rig_mesh;      // mesh of the rig ("" = the one with the most morph targets)
  std::string fit;           // with a rig: a FIT onto the rig's mesh ("" = computed and cached)
  rig::SolveOptions solve;   // the rig solve's settings
  // Where a computed fit is cached: "" = beside the mesh, else this folder. When the folder
  // cannot be written, the fit is computed and used without a cache (a note on stderr).
  std::string cache_dir;
  bool quiet = true;         // no fit progress/report on stderr
};

// True when `path` is taken for a FIT: a JSON file (its first character '{') that is not a .gltf.
// retarget::read_fit then says what is wrong with one that is no FIT.
bool is_fit_file(const std::string& path);

// The cache file of the fit of `source` onto mesh `target_mesh` of `target_path`:
// DIR/<target file name>[.<mesh>].<source hash>.fit, DIR = cache_dir or the target's folder.
std::string fit_cache_path(const std::string& target_path, const std::string& target_mesh,
                           const retarget::MeshIdentity& source, const std::string& cache_dir = "");

struct FitOrigin {
  std::string path;       // the FIT used (the given one, or the cache file; "" = not cached)
  bool computed = false;  // fitted now (no cache, or a stale one)
  std::string reason;     // why it was computed: "no cache", "the cache is of another mesh", ...
};

// The fit of `source` onto mesh `target_mesh` of the scene file `target_path`: the cache when it
// holds both current identities, else fitted (retarget::fit, options.quiet) and cached atomically.
retarget::Fit cached_fit(const io::Mesh& source, const std::string& source_name, const std::string& target_path,
                         const std::string& target_mesh, const CharacterOptions& options, FitOrigin* origin = nullptr);

class Character {
 public:
  // `source`: the model's neutral face with its triangles (what its frames animate); `source_name`
  // names it in the FIT. Throws Error/FormatError naming the file for an unreadable target/rig/FIT,
  // a FIT of another source (its vertex count) or, with a rig, of another mesh than the rig's.
  Character(const io::Mesh& source, const std::string& source_name, const CharacterOptions& options);
  ~Character();
  Character(Character&&) noexcept;
  Character& operator=(Character&&) noexcept;

  int64_t source_vertices() const;
  int64_t target_vertices() const;
  bool has_rig() const;
  const retarget::Retarget& retarget() const;
  const rig::Rig& rig() const;           // throws Error without a rig
  const FitOrigin& fit_origin() const;
  std::vector<int32_t> target_triangles() const;  // the target mesh's triangles
  std::string target_path() const;       // the target (or rig) file
  std::string target_mesh() const;       // the chosen mesh's name

  // (num_frames, width) model frames, width must be source_vertices()*3 (else FormatError naming
  // `name`) -> (num_frames, target_vertices()*3) target vertices.
  std::vector<float> vertices(const float* frames, int64_t num_frames, int64_t width,
                              const std::string& name = "animation") const;
  // The same frames solved into the rig's weights (needs a rig).
  rig::Solution weights(const float* frames, int64_t num_frames, int64_t width,
                        const std::string& name = "animation") const;

  // Streaming: model frames one after another -> target vertices and (with a rig) weights,
  // the same numbers as vertices()/weights() give for the whole clip.
  class Stream {
   public:
    explicit Stream(const Character& character);
    // One model frame (source_vertices()*3 floats) -> its target vertices.
    std::vector<float> vertices_next(const float* frame) const;
    // One model frame -> its rig weights (K, the rig's order), solved after the previous one.
    std::vector<float> weights_next(const float* frame);
    void reset();

   private:
    const Character* character_;
    std::unique_ptr<rig::Rig> rig_;  // a copy sharing the rig's normal equations, with this stream's state
  };
  Stream stream() const { return Stream(*this); }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The character's whole scene per frame, for pictures: its mesh moved by `frames` (num_frames x
// target_vertices()*3, e.g. vertices() or the rig posed by weights()), every other mesh of its file
// moved with it by retarget::SceneMotion (eyes and upper teeth with the skull, lower teeth and
// tongue with the jaw), joined into one vertex list and one triangle list (the character's mesh
// first). A FIT whose target file is gone gives the character's mesh alone.
struct SceneAnimation {
  std::vector<float> frames;  // num_frames x num_vertices*3
  int64_t num_frames = 0, num_vertices = 0;
  std::vector<int32_t> triangles;
  std::vector<std::string> meshes;  // the meshes drawn, the character's first
};
SceneAnimation scene_animation(const Character& character, const float* frames, int64_t num_frames);

}  // namespace codetalker::character
