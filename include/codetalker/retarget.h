// Retargeting: the model's animation on a head of any topology.
//
// A Fit registers the source template (the model's neutral face, or any mesh) onto a
// target head: an automatic similarity alignment, then non-rigid registration of the
// source surface onto the target (src/geometry), then for every target vertex the point of
// the fitted source surface it corresponds to (source triangle, barycentric weights,
// offset along the normal) and a weight that fades to 0 for target vertices far from the
// source (shoulders, hair, eyeballs). A Retarget applies it: the source's per-frame motion
// (animation minus the source template) mapped onto the target by one precomputed sparse
// operator, rotated and scaled into the target's frame (docs/RETARGET.md).
//
// Coordinates: PLY/OBJ vertices as stored; glTF/FBX vertices of the chosen mesh in scene
// space (io/scene.h). The source template is expected as the model's datasets store it
// (y up, facing +z): that names its face region in the report.
// Thread safety: a Retarget is immutable after construction; apply may run on any number
// of threads at once.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "codetalker/io/mesh.h"

namespace codetalker::retarget {

// A mesh as the fit knows it: vertex count and a hash of its vertices and triangles.
struct MeshIdentity {
  int64_t vertices = 0;
  std::string hash;  // XXH3-64 of the float32 vertices then the int32 triangles, 16 hex digits
  bool operator==(const MeshIdentity& o) const { return vertices == o.vertices && hash == o.hash; }
};
MeshIdentity identity_of(const io::Mesh& mesh);

struct Landmark {
  std::string name;
  int64_t source_vertex = -1;           // or, when -1, source_point
  double source_point[3] = {0, 0, 0};
  int64_t target_vertex = -1;           // or, when -1, target_point
  double target_point[3] = {0, 0, 0};
};
// Reads a landmarks file: a JSON list of {"name", "source": index | [x,y,z],
// "target": index | [x,y,z]}; indices are checked against the two vertex counts.
std::vector<Landmark> read_landmarks(const std::string& path, int64_t source_vertices, int64_t target_vertices);
// The same, where an entry may give only {"name", "target"}: its source is the landmark of
// that name in `defaults` (a name it lacks is an error naming the file and the name).
std::vector<Landmark> read_landmarks(const std::string& path, int64_t source_vertices, int64_t target_vertices,
                                     const std::vector<Landmark>& defaults);
// The default source landmarks of a template (the bundled sets: models/landmarks/*.json,
// {"template", "vertices", "landmarks": {name: vertex index}}): the set in folder `dir`
// whose "vertices" is `source_vertices` (name and source vertex; target unset); empty when
// no set there is for a template of that size.
std::vector<Landmark> default_landmarks(const std::string& dir, int64_t source_vertices);

struct FitOptions {
  std::vector<Landmark> landmarks;
  bool force = false;  // keep a fit whose target does not look like a head
  bool quiet = false;
  bool cut = true;     // cut the mouth seam of a target whose lips are joined (--no-cut: false)
};

struct Residuals { double mean = 0, p95 = 0, max = 0; int64_t vertices = 0; };  // % of the target's diagonal

// The mouth the fit found on the target, at the fitted source's lip line.
struct MouthReport {
  std::string state = "not found";  // "open slit", "lips joined" or "not found"
  bool cut = false;                 // the joined lips were cut along the fitted source's lip line
  std::string not_cut;              // joined but not cut: why ("--no-cut", or the cut found no path)
  int64_t cut_vertices = 0;         // vertices the cut added (copies of the seam's vertices)
  int64_t upper = 0, lower = 0;     // target vertices held to the source's upper / lower lip
  double width = 0;                 // corner to corner, % of the target's diagonal
};

struct FitReport {
  Residuals face, overall;     // target vertex -> fitted source surface
  double alignment_residual = 0;  // % of the diagonal, after the similarity alignment only
  double deformation = 0;      // mean displacement the registration gave the source's face, % of the diagonal
  double nose_deformation = 0; // the displacement it gave the source's nose tip (front-most vertex), % of the diagonal
  double scale = 1;            // similarity: target = scale * R * source + t
  double rotation[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};  // row-major
  double translation[3] = {0, 0, 0};
  double target_diagonal = 0;
  double landmark_error = 0;   // mean, % of the diagonal (0 without landmarks)
  int64_t moving_vertices = 0; // target vertices with weight > 0
  bool head_like = true;
  std::string verdict;         // why it is or is not taken for a head
  std::string region;          // "" or, for a head in a larger mesh, the part it was found in
  double seconds = 0, align_seconds = 0, register_seconds = 0;  // whole fit, similarity, non-rigid
  MouthReport mouth;
};

// What the FIT file holds.
struct Fit {
  MeshIdentity source, target;
  std::string source_name, target_name, target_mesh;  // files and the chosen mesh's name
  std::vector<float> source_rest;        // Vs*3
  // The target mesh the animation is written on: the original target, or, when its mouth
  // seam was cut, the cut mesh: the original vertices first, then one copy per cut seam
  // vertex (cut_copies[k]: the original vertex that vertex target.vertices + k copies).
  // `target` (the identity) stays the original mesh's; Vt below = target_rest.size() / 3.
  std::vector<float> target_rest;        // Vt*3
  std::vector<int32_t> target_triangles; // Ft*3
  std::vector<int32_t> cut_copies;       // Vt - target.vertices
  // Per target vertex: the three source vertices of its triangle, their weights, the
  // offset along the fitted normal (target units) and the motion weight in [0, 1].
  std::vector<int32_t> corner;           // Vt*3
  std::vector<float> bary;               // Vt*3
  std::vector<float> offset;             // Vt
  std::vector<float> weight;             // Vt
  double rotation[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};  // source -> target frame (row-major)
  double scale = 1;
  double translation[3] = {0, 0, 0};  // target = scale * rotation * source + translation
  FitReport report;
  // Not saved: the registered source (Vs*3, target frame) and its triangles, for FIT.png.
  std::vector<float> fitted_source;
  std::vector<int32_t> source_triangles;
};

// Registers `source` onto `target` (target_name/target_mesh for the record). Throws Error
// when the target does not look like a head, unless options.force.
Fit fit(const io::Mesh& source, const std::string& source_name, const io::Mesh& target,
        const std::string& target_name, const std::string& target_mesh, const FitOptions& options);

// FIT files (JSON, versioned) and the report beside them (FIT + ".json"); atomic writes.
void write_fit(const std::string& path, const Fit& fit);
Fit read_fit(const std::string& path);
std::string report_json(const Fit& fit);
std::string describe(const FitReport& report);  // terminal lines

// Pictures (headless OpenGL, src/render), in the source's frame (front = the source's +z):
// FIT.png, the target (grey) and the fitted source (blue) half-transparent over each other,
// front and side; and one frame of target vertices (Vt*3) front and side.
void write_fit_png(const std::string& path, const Fit& fit);
void write_frame_png(const std::string& path, const Fit& fit, const float* target_vertices);

// A fit loaded once, applied to any number of clips or streamed frames.
// The target's separate pieces inside the head (teeth, gums, a tongue behind the lips,
// eyeballs in their sockets) that the fitted source's surface does not lie on: the largest
// piece's surface ahead of and to both sides of most of their vertices, their mean offset
// from the fitted source over 0.2 % of the target's diagonal. Their vertices, ascending.
// A Retarget moves them rigidly (with the jaw below the lip line, else with the skull).
std::vector<int32_t> inside_pieces(const Fit& fit);

class Retarget {
 public:
  explicit Retarget(const std::string& fit_path);
  explicit Retarget(Fit fit);
  ~Retarget();
  Retarget(Retarget&&) noexcept;
  Retarget& operator=(Retarget&&) noexcept;

  int64_t source_vertices() const;
  int64_t target_vertices() const;  // of the mesh written (the cut mesh when the fit cut the mouth)
  const Fit& fit() const;
  // One frame: source vertices (Vs*3, template included) -> target vertices (Vt*3).
  void apply_frame(const float* source, float* target) const;
  // Target vertices in separate pieces inside the head (teeth, gums, tongue, a mouth
  // cavity), moved rigidly rather than by the source's surface: their indices (ascending),
  // and how many of them move with the jaw (the rest with the skull).
  const std::vector<int32_t>& inside_vertices() const;
  int64_t jaw_following_vertices() const;
  // (T, width) frames, width must be Vs*3 and every value finite (else FormatError naming
  // `name`) -> (T, Vt*3).
  std::vector<float> apply(const float* frames, int64_t num_frames, int64_t width,
                           const std::string& name = "animation") const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace codetalker::retarget
