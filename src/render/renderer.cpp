// EGL (surfaceless Mesa) + OpenGL ES 3.0 renderer; see renderer.h.
#include "codetalker/render/renderer.h"

#define EGL_EGLEXT_PROTOTYPES 0
#include <EGL/egl.h>
#include <EGL/eglext.h>
#include <GLES3/gl3.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <mutex>

#include "codetalker/data/traits.h"
#include "codetalker/io/error.h"

namespace codetalker::render {

Dataset parse_dataset(const std::string& name) {
  return &data::dataset_traits(name) == &data::biwi_traits() ? Dataset::Biwi : Dataset::Vocaset;
}

Dataset dataset_for_mesh(const std::string& flag, int64_t num_vertices, const std::string& mesh_path) {
  if (!flag.empty()) return parse_dataset(flag);
  if (const auto* t = data::dataset_traits_for_vertices(num_vertices)) return parse_dataset(t->name);
  throw FormatError(mesh_path, "mesh has " + std::to_string(num_vertices) +
                                   " vertices (neither FLAME's 5023 nor BIWI's 23370): pass --dataset");
}

AntiAliasing parse_antialiasing(const std::string& name) {
  if (name == "none") return AntiAliasing::None;
  if (name == "fxaa") return AntiAliasing::Fxaa;
  if (name == "msaa") return AntiAliasing::Msaa;
  throw Error("unknown anti-aliasing '" + name + "' (none, fxaa or msaa)");
}

const char* antialiasing_name(AntiAliasing a) {
  switch (a) {
    case AntiAliasing::None: return "none";
    case AntiAliasing::Fxaa: return "fxaa";
    case AntiAliasing::Msaa: return "msaa";
  }
  return "?";
}

static const data::DatasetTraits& traits(Dataset d) {
  return d == Dataset::Vocaset ? data::vocaset_traits() : data::biwi_traits();
}
const char* dataset_name(Dataset d) { return traits(d).name; }
int dataset_fps(Dataset d) { return static_cast<int>(traits(d).fps); }

RenderSettings settings_for(Dataset d, int size, bool white_background) {
  if (size < 16 || size > 8192 || size % 2 != 0)
    throw Error("render size " + std::to_string(size) + " must be even and in [16, 8192]");
  RenderSettings s;
  const double scale = size / 800.0;
  const double f = 4754.97941935 / (d == Dataset::Vocaset ? 2.0 : 8.0);
  s.width = s.height = size;
  s.fx = s.fy = f * scale;
  s.cx = s.cy = 400.0 * scale;
  s.white_background = white_background;
  return s;
}

void vertex_normals(const float* v, int64_t nv, const std::vector<int32_t>& faces, float* n) {
  std::fill(n, n + nv * 3, 0.0f);
  const size_t nf = faces.size() / 3;
  for (size_t f = 0; f < nf; ++f) {
    const int32_t a = faces[3 * f], b = faces[3 * f + 1], c = faces[3 * f + 2];
    const float* pa = v + 3 * a;
    const float* pb = v + 3 * b;
    const float* pc = v + 3 * c;
    const float e1[3] = {pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]};
    const float e2[3] = {pc[0] - pa[0], pc[1] - pa[1], pc[2] - pa[2]};
    float x = e1[1] * e2[2] - e1[2] * e2[1];
    float y = e1[2] * e2[0] - e1[0] * e2[2];
    float z = e1[0] * e2[1] - e1[1] * e2[0];
    const float len = std::sqrt(x * x + y * y + z * z);
    if (!(len > 0.0f)) continue;  // degenerate face: no direction
    x /= len, y /= len, z /= len;
    for (int32_t i : {a, b, c}) {
      n[3 * i] += x;
      n[3 * i + 1] += y;
      n[3 * i + 2] += z;
    }
  }
  for (int64_t i = 0; i < nv; ++i) {
    float* p = n + 3 * i;
    const float len = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
    if (len > 0.0f) {
      p[0] /= len, p[1] /= len, p[2] /= len;
    } else {
      p[0] = 0, p[1] = 0, p[2] = 1;
    }
  }
}

namespace {

const char* kVertexShader = R"(#version 300 es
layout(location = 0) in vec3 a_position;
layout(location = 1) in vec3 a_normal;
uniform mat4 u_view_projection;
out vec3 v_position;
out vec3 v_normal;
void main() {
  v_position = a_position;
  v_normal = a_normal;
  gl_Position = u_view_projection * vec4(a_position, 1.0);
}
)";

// pyrender's metallic-roughness model (the glTF reference BRDF): Schlick
// Fresnel, Smith-Schlick-GGX occlusion, Trowbridge-Reitz distribution,
// Lambert diffuse, then ambient * base colour and a 1/2.2 gamma.
const char* kFragmentShader = R"(#version 300 es
precision highp float;
in vec3 v_position;
in vec3 v_normal;
uniform vec3 u_camera_position;
uniform vec3 u_light_directions[5];  // direction the light travels
uniform float u_light_intensities[5];
uniform int u_light_count;
uniform vec3 u_base_color;
uniform float u_metallic;
uniform float u_roughness;
uniform float u_ambient;
out vec4 frag_color;
const float PI = 3.141592653589793;
const float kMinRoughness = 0.04;
void main() {
  vec3 n = normalize(v_normal);
  vec3 v = normalize(u_camera_position - v_position);
  vec3 c_diff = mix(vec3(0.0), u_base_color * (1.0 - kMinRoughness), 1.0 - u_metallic);
  vec3 f0 = mix(vec3(kMinRoughness), u_base_color, u_metallic);
  vec3 f90 = vec3(clamp(max(max(f0.r, f0.g), f0.b) * 50.0, 0.0, 1.0));
  float r = u_roughness;
  float alpha = r * r;
  vec3 color = vec3(0.0);
  for (int i = 0; i < u_light_count; ++i) {
    vec3 l = -u_light_directions[i];
    vec3 h = normalize(l + v);
    float nl = clamp(dot(n, l), 0.001, 1.0);
    float nv = clamp(abs(dot(n, v)), 0.001, 1.0);
    float nh = clamp(dot(n, h), 0.0, 1.0);
    float vh = clamp(dot(v, h), 0.0, 1.0);
    vec3 F = f0 + (f90 - f0) * pow(clamp(1.0 - vh, 0.0, 1.0), 5.0);
    float gl = 2.0 * nl / (nl + sqrt(r * r + (1.0 - r * r) * nl * nl));
    float gv = 2.0 * nv / (nv + sqrt(r * r + (1.0 - r * r) * nv * nv));
    float a2 = alpha * alpha;
    float f = (nh * a2 - nh) * nh + 1.0;
    float D = a2 / (PI * f * f);
    vec3 diffuse = (1.0 - F) * c_diff / PI;
    vec3 specular = F * gl * gv * D / (4.0 * nl * nv);
    color += nl * u_light_intensities[i] * (diffuse + specular);
  }
  color += u_base_color * u_ambient;
  frag_color = vec4(clamp(pow(color, vec3(1.0 / 2.2)), 0.0, 1.0), 1.0);
}
)";

const char* kPackageHint =
    "headless rendering needs Mesa's EGL and software rasteriser: install the Debian packages "
    "libegl1 libegl-mesa0 libgles2 libgl1-mesa-dri";

std::string egl_error_string(EGLint e) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "0x%04x", static_cast<unsigned>(e));
  return buf;
}

GLuint compile(GLenum type, const char* src) {
  GLuint s = glCreateShader(type);
  glShaderSource(s, 1, &src, nullptr);
  glCompileShader(s);
  GLint ok = 0;
  glGetShaderiv(s, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[2048] = {};
    glGetShaderInfoLog(s, sizeof log, nullptr, log);
    glDeleteShader(s);
    throw Error(std::string("renderer: shader compilation failed: ") + log);
  }
  return s;
}

GLuint link(const char* vertex_src, const char* fragment_src) {
  GLuint vs = compile(GL_VERTEX_SHADER, vertex_src);
  GLuint fs = compile(GL_FRAGMENT_SHADER, fragment_src);
  GLuint program = glCreateProgram();
  glAttachShader(program, vs);
  glAttachShader(program, fs);
  glLinkProgram(program);
  glDeleteShader(vs);
  glDeleteShader(fs);
  GLint ok = 0;
  glGetProgramiv(program, GL_LINK_STATUS, &ok);
  if (!ok) throw Error("renderer: shader program failed to link");
  return program;
}

// Rodrigues vector -> row-major 3x3 rotation.
std::array<double, 9> rodrigues(const std::array<double, 3>& r) {
  const double theta = std::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
  std::array<double, 9> m{1, 0, 0, 0, 1, 0, 0, 0, 1};
  if (theta < 1e-12) return m;
  const double x = r[0] / theta, y = r[1] / theta, z = r[2] / theta;
  const double c = std::cos(theta), s = std::sin(theta), t = 1 - c;
  m = {t * x * x + c,     t * x * y - s * z, t * x * z + s * y,
       t * x * y + s * z, t * y * y + c,     t * y * z - s * x,
       t * x * z - s * y, t * y * z + s * x, t * z * z + c};
  return m;
}

}  // namespace

struct Renderer::Impl {
  std::vector<int32_t> faces;
  int64_t nv = 0;
  RenderSettings s;
  EGLDisplay display = EGL_NO_DISPLAY;
  EGLContext context = EGL_NO_CONTEXT;
  GLuint program = 0, vao = 0, vbo = 0, ibo = 0;
  GLuint fbo_ms = 0, color_ms = 0, depth_ms = 0, fbo_resolve = 0, color_resolve = 0;
  int samples = 0;
  std::vector<float> interleaved, normals, rotated;
  std::vector<uint8_t> rgba;
  Image aliased;  // FXAA input
  bool rotate = false;
  std::array<double, 9> rot{};

  void make_current() {
    if (eglGetCurrentContext() != context &&
        !eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, context))
      throw Error("renderer: eglMakeCurrent failed (" + egl_error_string(eglGetError()) + ")");
  }

  void init_egl() {
    auto get_platform_display = reinterpret_cast<PFNEGLGETPLATFORMDISPLAYEXTPROC>(
        eglGetProcAddress("eglGetPlatformDisplayEXT"));
    if (!get_platform_display)
      throw Error(std::string("renderer: EGL has no eglGetPlatformDisplayEXT; ") + kPackageHint);
    // Surfaceless Mesa first (works with no display and no GPU), then devices.
    display = get_platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr);
    EGLint major = 0, minor = 0;
    if (display == EGL_NO_DISPLAY || !eglInitialize(display, &major, &minor)) {
      display = EGL_NO_DISPLAY;
      auto query_devices = reinterpret_cast<PFNEGLQUERYDEVICESEXTPROC>(
          eglGetProcAddress("eglQueryDevicesEXT"));
      EGLDeviceEXT devices[8];
      EGLint count = 0;
      if (query_devices && query_devices(8, devices, &count)) {
        for (EGLint i = 0; i < count && display == EGL_NO_DISPLAY; ++i) {
          EGLDisplay d = get_platform_display(EGL_PLATFORM_DEVICE_EXT, devices[i], nullptr);
          if (d != EGL_NO_DISPLAY && eglInitialize(d, &major, &minor)) display = d;
        }
      }
    }
    if (display == EGL_NO_DISPLAY)
      throw Error(std::string("renderer: no headless EGL display (surfaceless or device); ") +
                  kPackageHint);
    if (!eglBindAPI(EGL_OPENGL_ES_API))
      throw Error(std::string("renderer: EGL cannot bind OpenGL ES; ") + kPackageHint);
    // Rendering goes to framebuffer objects: any surface type will do (the
    // default, EGL_WINDOW_BIT, has no configs on the surfaceless platform).
    const EGLint config_attribs[] = {EGL_RENDERABLE_TYPE, EGL_OPENGL_ES3_BIT, EGL_SURFACE_TYPE,
                                     EGL_DONT_CARE, EGL_NONE};
    EGLConfig config = nullptr;
    EGLint num = 0;
    if (!eglChooseConfig(display, config_attribs, &config, 1, &num) || num < 1)
      throw Error(std::string("renderer: no EGL config with OpenGL ES 3; ") + kPackageHint);
    const EGLint context_attribs[] = {EGL_CONTEXT_MAJOR_VERSION, 3, EGL_CONTEXT_MINOR_VERSION, 0,
                                      EGL_NONE};
    context = eglCreateContext(display, config, EGL_NO_CONTEXT, context_attribs);
    if (context == EGL_NO_CONTEXT)
      throw Error("renderer: cannot create an OpenGL ES 3.0 context (" +
                  egl_error_string(eglGetError()) + "); " + kPackageHint);
    if (!eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, context))
      throw Error("renderer: surfaceless eglMakeCurrent failed (" +
                  egl_error_string(eglGetError()) + "); " + kPackageHint);
  }

  void init_gl() {
    program = link(kVertexShader, kFragmentShader);

    glGenVertexArrays(1, &vao);
    glBindVertexArray(vao);
    glGenBuffers(1, &vbo);
    glBindBuffer(GL_ARRAY_BUFFER, vbo);
    glBufferData(GL_ARRAY_BUFFER, GLsizeiptr(nv * 6 * sizeof(float)), nullptr, GL_STREAM_DRAW);
    glEnableVertexAttribArray(0);
    glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 6 * sizeof(float), nullptr);
    glEnableVertexAttribArray(1);
    glVertexAttribPointer(1, 3, GL_FLOAT, GL_FALSE, 6 * sizeof(float),
                          reinterpret_cast<const void*>(3 * sizeof(float)));
    glGenBuffers(1, &ibo);
    glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, ibo);
    glBufferData(GL_ELEMENT_ARRAY_BUFFER, GLsizeiptr(faces.size() * sizeof(int32_t)),
                 faces.data(), GL_STATIC_DRAW);

    GLint max_samples = 0;
    glGetIntegerv(GL_MAX_SAMPLES, &max_samples);
    samples = s.aa != AntiAliasing::Msaa || s.msaa <= 1 ? 0 : std::min(s.msaa, int(max_samples));
    glGenFramebuffers(1, &fbo_ms);
    glBindFramebuffer(GL_FRAMEBUFFER, fbo_ms);
    glGenRenderbuffers(1, &color_ms);
    glBindRenderbuffer(GL_RENDERBUFFER, color_ms);
    glRenderbufferStorageMultisample(GL_RENDERBUFFER, samples, GL_RGBA8, s.width, s.height);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER, color_ms);
    glGenRenderbuffers(1, &depth_ms);
    glBindRenderbuffer(GL_RENDERBUFFER, depth_ms);
    glRenderbufferStorageMultisample(GL_RENDERBUFFER, samples, GL_DEPTH_COMPONENT24, s.width,
                                     s.height);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, depth_ms);
    if (glCheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE)
      throw Error("renderer: scene framebuffer incomplete");
    glGenFramebuffers(1, &fbo_resolve);
    glBindFramebuffer(GL_FRAMEBUFFER, fbo_resolve);
    glGenRenderbuffers(1, &color_resolve);
    glBindRenderbuffer(GL_RENDERBUFFER, color_resolve);
    glRenderbufferStorage(GL_RENDERBUFFER, GL_RGBA8, s.width, s.height);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER,
                              color_resolve);
    if (glCheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE)
      throw Error("renderer: resolve framebuffer incomplete");

    // Uniforms that do not change between frames.
    glUseProgram(program);
    // pyrender IntrinsicsCamera projection (OpenGL clip space, y up).
    const double w = s.width, h = s.height, zn = s.znear, zf = s.zfar;
    double P[16] = {};  // row-major
    P[0] = 2.0 * s.fx / w;
    P[5] = 2.0 * s.fy / h;
    P[2] = 1.0 - 2.0 * s.cx / w;
    P[6] = 2.0 * s.cy / h - 1.0;
    P[10] = (zf + zn) / (zn - zf);
    P[11] = 2.0 * zf * zn / (zn - zf);
    P[14] = -1.0;
    // View = inverse camera pose (identity rotation, translation camera_position).
    const auto& c = s.camera_position;
    double V[16] = {1, 0, 0, -c[0], 0, 1, 0, -c[1], 0, 0, 1, -c[2], 0, 0, 0, 1};
    float VP[16];  // column-major for GL
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j) {
        double acc = 0;
        for (int k = 0; k < 4; ++k) acc += P[4 * i + k] * V[4 * k + j];
        VP[4 * j + i] = float(acc);
      }
    glUniformMatrix4fv(glGetUniformLocation(program, "u_view_projection"), 1, GL_FALSE, VP);
    glUniform3f(glGetUniformLocation(program, "u_camera_position"), float(c[0]), float(c[1]),
                float(c[2]));
    // The demo adds five DirectionalLights whose poses differ only in
    // translation (camera position, and it rotated by +-30 deg about x and y);
    // a directional light shines along its pose's -z, so all five travel
    // along -z. Lights with the same direction are merged (their intensities
    // add), which is what makes the shading cost one light instead of five.
    const float five[5][3] = {{0, 0, -1}, {0, 0, -1}, {0, 0, -1}, {0, 0, -1}, {0, 0, -1}};
    std::vector<RenderSettings::Light> lights = s.lights;
    if (lights.empty())
      for (const auto& d : five) lights.push_back({{d[0], d[1], d[2]}, s.light_intensity});
    if (lights.size() > 5) throw Error("renderer: at most 5 lights");
    float dirs[15] = {}, intensities[5] = {};
    int count = 0;
    for (const auto& light : lights) {
      float d[3] = {light.direction[0], light.direction[1], light.direction[2]};
      const float len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
      if (!(len > 0)) throw Error("renderer: a light has a zero direction");
      for (float& x : d) x /= len;
      int j = 0;
      while (j < count && !(dirs[3 * j] == d[0] && dirs[3 * j + 1] == d[1] && dirs[3 * j + 2] == d[2])) ++j;
      if (j == count) {
        std::memcpy(dirs + 3 * j, d, sizeof d);
        ++count;
      }
      intensities[j] += light.intensity;
    }
    glUniform3fv(glGetUniformLocation(program, "u_light_directions"), 5, dirs);
    glUniform1fv(glGetUniformLocation(program, "u_light_intensities"), 5, intensities);
    glUniform1i(glGetUniformLocation(program, "u_light_count"), count);
    glUniform3f(glGetUniformLocation(program, "u_base_color"), s.base_color * s.tint[0], s.base_color * s.tint[1],
                s.base_color * s.tint[2]);
    glUniform1f(glGetUniformLocation(program, "u_metallic"), s.metallic);
    glUniform1f(glGetUniformLocation(program, "u_roughness"), s.roughness);
    glUniform1f(glGetUniformLocation(program, "u_ambient"), s.ambient);

    glEnable(GL_DEPTH_TEST);
    glDepthFunc(GL_LESS);
    glDisable(GL_CULL_FACE);
    glDisable(GL_BLEND);
    glViewport(0, 0, s.width, s.height);
    if (glGetError() != GL_NO_ERROR) throw Error("renderer: OpenGL setup failed");
  }

  ~Impl() {
    if (display != EGL_NO_DISPLAY && context != EGL_NO_CONTEXT) {
      eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, context);
      if (program) glDeleteProgram(program);
      GLuint buffers[] = {vbo, ibo};
      glDeleteBuffers(2, buffers);
      glDeleteVertexArrays(1, &vao);
      GLuint fbos[] = {fbo_ms, fbo_resolve};
      glDeleteFramebuffers(2, fbos);
      GLuint rbs[] = {color_ms, depth_ms, color_resolve};
      glDeleteRenderbuffers(3, rbs);
      eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
      eglDestroyContext(display, context);
    }
    // The display is shared process-wide by EGL; it is not terminated here
    // so that other renderers keep working.
  }
};

Renderer::Renderer(std::vector<int32_t> faces, int64_t num_vertices, const RenderSettings& s)
    : impl_(new Impl) {
  if (faces.size() % 3 != 0) throw Error("renderer: face index count is not a multiple of 3");
  if (num_vertices <= 0 || num_vertices > (int64_t(1) << 28))
    throw Error("renderer: vertex count " + std::to_string(num_vertices) + " out of range");
  for (int32_t i : faces)
    if (i < 0 || i >= num_vertices)
      throw Error("renderer: face index " + std::to_string(i) + " outside [0, " +
                  std::to_string(num_vertices) + ")");
  if (s.width <= 0 || s.height <= 0 || s.width > 8192 || s.height > 8192)
    throw Error("renderer: image size out of range");
  impl_->faces = std::move(faces);
  impl_->nv = num_vertices;
  impl_->s = s;
  impl_->rot = rodrigues(s.rotation);
  impl_->rotate = s.rotation[0] != 0 || s.rotation[1] != 0 || s.rotation[2] != 0;
  impl_->init_egl();
  impl_->init_gl();
  impl_->interleaved.resize(size_t(num_vertices) * 6);
  impl_->normals.resize(size_t(num_vertices) * 3);
  impl_->rgba.resize(size_t(s.width) * s.height * 4);
}

Renderer::~Renderer() = default;

void Renderer::set_rotation(const std::array<double, 3>& rotation) {
  impl_->s.rotation = rotation;
  impl_->rot = rodrigues(rotation);
  impl_->rotate = rotation[0] != 0 || rotation[1] != 0 || rotation[2] != 0;
}

RenderSettings demo_look(int size) {
  RenderSettings s = settings_for(Dataset::Vocaset, size);
  s.base_color = 0.62f;
  s.tint = {1.0f, 0.80f, 0.68f};
  s.metallic = 0.0f;
  s.roughness = 0.62f;
  s.ambient = 0.10f;
  s.lights = {{{0.55f, -0.40f, -0.73f}, 2.6f},   // key: from the camera's upper left
              {{-0.70f, -0.05f, -0.71f}, 0.9f},  // fill: from the right, weaker
              {{-0.25f, -0.55f, 0.80f}, 1.8f},   // rim: from behind and above
              {{0.0f, 0.0f, -1.0f}, 0.35f}};     // a little light from the camera
  return s;
}

void Renderer::render(const float* vertices, Image& out) {
  Impl& m = *impl_;
  m.make_current();
  const int64_t nv = m.nv;
  const float* pos = vertices;
  if (m.rotate) {
    m.rotated.resize(size_t(nv) * 3);
    const auto& R = m.rot;
    const auto& c = m.s.rotation_center;
    for (int64_t i = 0; i < nv; ++i) {
      const double d[3] = {vertices[3 * i] - c[0], vertices[3 * i + 1] - c[1],
                           vertices[3 * i + 2] - c[2]};
      for (int k = 0; k < 3; ++k)
        m.rotated[3 * i + k] = float(R[3 * k] * d[0] + R[3 * k + 1] * d[1] + R[3 * k + 2] * d[2] + c[k]);
    }
    pos = m.rotated.data();
  }
  vertex_normals(pos, nv, m.faces, m.normals.data());
  float* dst = m.interleaved.data();
  for (int64_t i = 0; i < nv; ++i) {
    std::memcpy(dst + 6 * i, pos + 3 * i, 3 * sizeof(float));
    std::memcpy(dst + 6 * i + 3, m.normals.data() + 3 * i, 3 * sizeof(float));
  }
  glBindBuffer(GL_ARRAY_BUFFER, m.vbo);
  glBufferSubData(GL_ARRAY_BUFFER, 0, GLsizeiptr(m.interleaved.size() * sizeof(float)),
                  m.interleaved.data());

  glBindFramebuffer(GL_FRAMEBUFFER, m.fbo_ms);
  const float bg = m.s.white_background ? 1.0f : 0.0f;
  glClearColor(bg, bg, bg, 1.0f);
  glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
  glUseProgram(m.program);
  glBindVertexArray(m.vao);
  glDrawElements(GL_TRIANGLES, GLsizei(m.faces.size()), GL_UNSIGNED_INT, nullptr);

  glBindFramebuffer(GL_READ_FRAMEBUFFER, m.fbo_ms);
  glBindFramebuffer(GL_DRAW_FRAMEBUFFER, m.fbo_resolve);
  glBlitFramebuffer(0, 0, m.s.width, m.s.height, 0, 0, m.s.width, m.s.height,
                    GL_COLOR_BUFFER_BIT, GL_NEAREST);
  glBindFramebuffer(GL_READ_FRAMEBUFFER, m.fbo_resolve);
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glReadPixels(0, 0, m.s.width, m.s.height, GL_RGBA, GL_UNSIGNED_BYTE, m.rgba.data());
  if (GLenum e = glGetError(); e != GL_NO_ERROR)
    throw Error("renderer: OpenGL error " + std::to_string(e) + " while rendering");

  // GL rows are bottom-up; images are top-down RGB.
  const int w = m.s.width, h = m.s.height;
  out.width = w;
  out.height = h;
  out.rgb.resize(size_t(w) * h * 3);
  Image& rgb = m.s.aa == AntiAliasing::Fxaa ? m.aliased : out;
  rgb.width = w;
  rgb.height = h;
  rgb.rgb.resize(size_t(w) * h * 3);
  for (int y = 0; y < h; ++y) {
    const uint8_t* src = m.rgba.data() + size_t(h - 1 - y) * w * 4;
    uint8_t* row = rgb.rgb.data() + size_t(y) * w * 3;
    for (int x = 0; x < w; ++x) {
      row[3 * x] = src[4 * x];
      row[3 * x + 1] = src[4 * x + 1];
      row[3 * x + 2] = src[4 * x + 2];
    }
  }
  if (m.s.aa == AntiAliasing::Fxaa) fxaa(m.aliased, out);
}

Image Renderer::render(const float* vertices) {
  Image img;
  render(vertices, img);
  return img;
}

int64_t Renderer::num_vertices() const { return impl_->nv; }
int64_t Renderer::num_faces() const { return int64_t(impl_->faces.size() / 3); }
const RenderSettings& Renderer::settings() const { return impl_->s; }
int Renderer::msaa_samples() const { return impl_->samples; }
std::string Renderer::gl_renderer() const {
  impl_->make_current();
  const GLubyte* r = glGetString(GL_RENDERER);
  return r ? reinterpret_cast<const char*>(r) : "?";
}

}  // namespace codetalker::render
