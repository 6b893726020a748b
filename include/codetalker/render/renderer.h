// Headless OpenGL rendering of face meshes as in the released CodeTalker demo
// (the released demo's): pyrender-style metallic-roughness shading, IntrinsicsCamera,
// five directional lights of intensity 2, ambient 0.2, smooth normals
// recomputed per frame, no back-face culling, MSAA anti-aliasing.
//
// The GL context is EGL on Mesa (surfaceless platform, llvmpipe software
// rasteriser when there is no GPU): no display, no X, no GPU needed.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace codetalker::render {

enum class Dataset { Vocaset, Biwi };
// "vocaset" / "BIWI" (any case); throws codetalker::Error otherwise.
Dataset parse_dataset(const std::string& name);
// The camera set-up for a mesh: parse_dataset(flag) when given, else from the vertex count
// (5023 = FLAME/VOCASET, 23370 = BIWI); any other count is a FormatError naming `mesh_path`.
Dataset dataset_for_mesh(const std::string& flag, int64_t num_vertices, const std::string& mesh_path);
const char* dataset_name(Dataset d);
// The dataset frame rate: 30 (VOCASET after [::2]) or 25 (BIWI).
int dataset_fps(Dataset d);

// Anti-aliasing. FXAA: one full-screen pass over the rendered image that
// blends pixels across luminance edges (the head's silhouette and occlusion
// boundaries; smooth shading inside triangles needs none). MSAA: `msaa`
// samples per pixel: the sharpest edges, about twice the CPU time on
// llvmpipe (measured: BIWI 46k faces at 800², 82 vs 37 ms per frame).
enum class AntiAliasing { None, Fxaa, Msaa };
AntiAliasing parse_antialiasing(const std::string& name);  // none | fxaa | msaa
const char* antialiasing_name(AntiAliasing a);

struct RenderSettings {
  int width = 800, height = 800;
  // Pinhole intrinsics in pixels for the image size above (pyrender IntrinsicsCamera).
  double fx = 4754.97941935 / 2, fy = 4754.97941935 / 2, cx = 400, cy = 400;
  double znear = 0.01, zfar = 3.0;
  std::array<double, 3> camera_position{0, 0, 1};  // looking along -z, y up
  bool white_background = false;
  // Rodrigues vector (radians) rotating the mesh about `rotation_center`
  // (render_animation uses the first frame's centroid); zero = no rotation.
  std::array<double, 3> rotation{0, 0, 0};
  std::array<double, 3> rotation_center{0, 0, 0};
  AntiAliasing aa = AntiAliasing::Fxaa;
  int msaa = 4;  // AntiAliasing::Msaa samples; clamped to what the driver offers
  // Material and lights (the released demo's values).
  float base_color = 0.3f, metallic = 0.8f, roughness = 0.8f, ambient = 0.2f;
  float light_intensity = 2.0f;
  std::array<float, 3> tint{1.0f, 1.0f, 1.0f};  // multiplies base_color per channel (RGB)
  // Directional lights: the direction each travels and its intensity. Empty = the
  // released demo's five lights (all travelling along -z, light_intensity each). At most 5.
  struct Light {
    std::array<float, 3> direction{0, 0, -1};
    float intensity = 1.0f;
  };
  std::vector<Light> lights;
};

// The bundled demo's look (codetalker demo): the released VOCASET camera at `size`,
// a soft three-point light (a key light from the upper left, a weaker fill from the
// right, a rim light from behind and above), a matte skin-toned material.
RenderSettings demo_look(int size = 800);

// The released camera for `d`, scaled to a square image of `size` pixels
// (800 gives the demo's exact intrinsics: f = 4754.97941935/2 or /8, c = 400).
RenderSettings settings_for(Dataset d, int size = 800, bool white_background = false);

// Framing a mesh of any size and position (its bounding box; `vertices` num_vertices*3):
// frame_bounding_box moves the camera of `s` (intrinsics kept, still looking along -z) in front
// of the box so that its larger side fills `fill` of the image, near/far planes around it;
// in_view says whether the box sits in `s`'s image as the datasets' heads do in their cameras
// (in front of it, its middle in the image's middle half, its larger side 1/4 to 2 images:
// FLAME's neck runs off the bottom); camera_for_mesh keeps `s` (a dataset's released camera) when the mesh is in its view and
// frames the box otherwise (a mesh in centimetres, a scene far from the origin, a scan).
RenderSettings frame_bounding_box(RenderSettings s, const float* vertices, int64_t num_vertices, double fill = 0.8);
bool in_view(const RenderSettings& s, const float* vertices, int64_t num_vertices);
RenderSettings camera_for_mesh(RenderSettings s, const float* vertices, int64_t num_vertices);

// An 8-bit RGB image, rows top to bottom, tightly packed (stride = 3*width).
struct Image {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;
  uint8_t* pixel(int x, int y) { return rgb.data() + (size_t(y) * width + x) * 3; }
  const uint8_t* pixel(int x, int y) const { return rgb.data() + (size_t(y) * width + x) * 3; }
};

// Edge-directed anti-aliasing of an RGB image (the FXAA approach): pixels whose
// 4-neighbourhood has enough luminance contrast find the edge orientation, walk
// along the edge to its ends and blend with the neighbour across it, by how far
// they are from the nearer end (long edges) or by the local sub-pixel contrast
// (thin features). Flat regions, the background included, are copied unchanged.
void fxaa(const Image& in, Image& out);

// Smooth per-vertex normals: the normalised sum of the unit normals of the
// faces around each vertex (trimesh's vertex_normals, which pyrender uses).
// Vertices in no face (or only in degenerate ones) get (0, 0, 1).
void vertex_normals(const float* vertices, int64_t num_vertices, const std::vector<int32_t>& faces,
                    float* normals);

// Renders frames of one mesh topology. Owns an EGL context; use an instance
// from one thread at a time (it makes its context current on each call).
class Renderer {
 public:
  // Throws codetalker::Error when no headless EGL/OpenGL ES 3 context can be
  // made (naming the Debian packages to install), or when a face index is
  // outside [0, num_vertices).
  Renderer(std::vector<int32_t> faces, int64_t num_vertices, const RenderSettings& settings);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // Renders one frame: `vertices` holds num_vertices()*3 floats (x y z ...).
  void render(const float* vertices, Image& out);
  Image render(const float* vertices);
  // Rodrigues vector (radians) about settings().rotation_center for the next renders.
  void set_rotation(const std::array<double, 3>& rotation);

  int64_t num_vertices() const;
  int64_t num_faces() const;
  const RenderSettings& settings() const;
  int msaa_samples() const;        // samples actually used (0 unless AntiAliasing::Msaa)
  std::string gl_renderer() const;  // e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace codetalker::render
