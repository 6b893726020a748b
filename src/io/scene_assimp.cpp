// Meshes made in DCC tools (FBX, DAE, 3DS, STL) through Assimp: every node instancing
// meshes becomes one SceneMesh (its meshes joined), morph targets from aiAnimMesh, its first
// mesh's material (colours, opacity, two-sided, the diffuse/base-colour texture: embedded
// or a file beside the scene) and texture coordinates. Only
// these formats reach Assimp (its other importers are not exposed to untrusted files), and
// Assimp runs in a child process that hands the scene back through a pipe.
#include <assimp/Importer.hpp>
#include <assimp/material.h>
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include <poll.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cmath>
#include <csignal>
#include <cstring>
#include <map>

#include "codetalker/io/error.h"
#include "codetalker/io/reading.h"
#include "scene_internal.h"

namespace codetalker::io {

namespace {

// What the node visit shares: the scene being built (textures are looked up beside its
// file), materials and images already taken (by Assimp's index, by path).
struct Context {
  const aiScene* s;
  Scene& scene;
  bool fbx = false;
  std::map<unsigned, int> material_of;
  std::map<std::string, int> image_of;
  int counter = 0;
};

// A texture's image: embedded (Assimp's "*N" or a named embedded texture, compressed bytes
// only), else a file beside the scene (an absolute or foreign path: its file name there).
// -1 when it cannot be had or is not an image format glTF takes.
int texture_image(Context& c, const std::string& path) {
  auto known = c.image_of.find(path);
  if (known != c.image_of.end()) return known->second;
  std::vector<uint8_t> bytes;
  if (const aiTexture* t = c.s->GetEmbeddedTexture(path.c_str())) {
    if (t->mHeight == 0 && t->pcData && t->mWidth > 0)
      bytes.assign(reinterpret_cast<const uint8_t*>(t->pcData), reinterpret_cast<const uint8_t*>(t->pcData) + t->mWidth);
  } else if (!path.empty() && path[0] != '*') {
    std::string file = path;
    std::replace(file.begin(), file.end(), '\\', '/');
    if (file[0] == '/' || (file.size() > 1 && file[1] == ':')) file = file.substr(file.rfind('/') + 1);
    bytes = read_beside(c.scene.path, file);
  }
  return c.image_of[path] = keep_image(c.scene, std::move(bytes));
}

// Assimp's material `index` as a glTF-like one (classic materials: not metallic).
int scene_material(Context& c, unsigned index) {
  auto known = c.material_of.find(index);
  if (known != c.material_of.end()) return known->second;
  if (index >= c.s->mNumMaterials || !c.s->mMaterials[index]) return c.material_of[index] = -1;
  const aiMaterial* a = c.s->mMaterials[index];
  SceneMaterial m;
  m.metallic = 0, m.roughness = 0.8f;
  aiString name;
  if (a->Get(AI_MATKEY_NAME, name) == AI_SUCCESS) m.name = name.C_Str();
  aiColor4D colour;
  if (a->Get(AI_MATKEY_BASE_COLOR, colour) == AI_SUCCESS || a->Get(AI_MATKEY_COLOR_DIFFUSE, colour) == AI_SUCCESS)
    m.base_color = {colour.r, colour.g, colour.b, colour.a};
  float value = 1;
  if (a->Get(AI_MATKEY_OPACITY, value) == AI_SUCCESS && std::isfinite(value) && value < 1) m.base_color[3] = std::max(value, 0.f);
  if (a->Get(AI_MATKEY_METALLIC_FACTOR, value) == AI_SUCCESS && std::isfinite(value)) m.metallic = value;
  if (a->Get(AI_MATKEY_ROUGHNESS_FACTOR, value) == AI_SUCCESS && std::isfinite(value)) m.roughness = value;
  aiColor3D emissive;
  if (a->Get(AI_MATKEY_COLOR_EMISSIVE, emissive) == AI_SUCCESS) m.emissive = {emissive.r, emissive.g, emissive.b};
  int two_sided = 0;
  if (a->Get(AI_MATKEY_TWOSIDED, two_sided) == AI_SUCCESS) m.double_sided = two_sided != 0;
  for (float& x : m.base_color) x = std::isfinite(x) ? std::clamp(x, 0.f, 1.f) : 1.f;
  for (float& x : m.emissive) x = std::isfinite(x) ? std::clamp(x, 0.f, 1.f) : 0.f;
  m.metallic = std::clamp(m.metallic, 0.f, 1.f), m.roughness = std::clamp(m.roughness, 0.f, 1.f);
  if (m.base_color[3] < 1) m.alpha_mode = "BLEND";
  aiString path;
  aiTextureMapMode mode[2] = {aiTextureMapMode_Wrap, aiTextureMapMode_Wrap};
  for (aiTextureType type : {aiTextureType_BASE_COLOR, aiTextureType_DIFFUSE})
    if (a->GetTextureCount(type) > 0 &&
        a->GetTexture(type, 0, &path, nullptr, nullptr, nullptr, nullptr, mode) == AI_SUCCESS) {
      m.image = texture_image(c, path.C_Str());
      auto wrap = [](aiTextureMapMode w) { return w == aiTextureMapMode_Clamp ? 33071 : w == aiTextureMapMode_Mirror ? 33648 : 10497; };
      m.wrap_s = wrap(mode[0]), m.wrap_t = wrap(mode[1]);
      break;
    }
  c.scene.materials.push_back(std::move(m));
  return c.material_of[index] = static_cast<int>(c.scene.materials.size() - 1);
}

void visit(Context& ctx, const aiNode* node, const aiMatrix4x4& parent, int depth) {
  const aiScene* s = ctx.s;
  Scene& scene = ctx.scene;
  if (depth > 256) throw FormatError(scene.path, "node hierarchy deeper than 256 levels");
  const aiMatrix4x4 world = parent * node->mTransformation;
  const int index = ctx.counter++;
  if (node->mNumMeshes > 0) {
    SceneMesh m;
    m.node = index;
    m.mesh = static_cast<int>(node->mMeshes[0]);
    m.name = node->mName.length ? node->mName.C_Str() : "";
    for (int c = 0; c < 4; ++c)
      for (int r = 0; r < 4; ++r) m.world[c * 4 + r] = world[r][c];
    bool with_uv = true, first = true;
    for (unsigned k = 0; k < node->mNumMeshes; ++k) {
      if (node->mMeshes[k] >= s->mNumMeshes) throw FormatError(scene.path, "node refers to a mesh that does not exist");
      const aiMesh* mesh = s->mMeshes[node->mMeshes[k]];
      if (!(mesh->mPrimitiveTypes & aiPrimitiveType_TRIANGLE)) continue;
      if (first) m.material = scene_material(ctx, mesh->mMaterialIndex), first = false;
      // Texture coordinates when every mesh of the node has them, v flipped (glTF's origin
      // is the image's top left, Assimp's its bottom left).
      with_uv = with_uv && mesh->mTextureCoords[0] != nullptr;
      if (with_uv)
        for (unsigned i = 0; i < mesh->mNumVertices; ++i) {
          const aiVector3D& t = mesh->mTextureCoords[0][i];
          m.texcoords.push_back(std::isfinite(t.x) ? t.x : 0.f);
          m.texcoords.push_back(std::isfinite(t.y) ? 1.f - t.y : 0.f);
        }
      if (m.name.empty() && mesh->mName.length) m.name = mesh->mName.C_Str();
      const int32_t base = static_cast<int32_t>(m.num_vertices());
      if (k > 0 && mesh->mNumAnimMeshes != m.targets.size())
        throw FormatError(scene.path, "node " + m.name + ": its meshes have different numbers of morph targets");
      if (m.targets.empty()) m.targets.resize(mesh->mNumAnimMeshes);
      for (unsigned i = 0; i < mesh->mNumVertices; ++i)
        for (int c = 0; c < 3; ++c) {
          const float v = mesh->mVertices[i][static_cast<unsigned>(c)];
          if (!std::isfinite(v)) throw FormatError(scene.path, "a vertex coordinate is not finite (NaN or infinity)");
          m.positions.push_back(v);
        }
      for (unsigned f = 0; f < mesh->mNumFaces; ++f) {
        const aiFace& face = mesh->mFaces[f];
        if (face.mNumIndices != 3) continue;
        for (int c = 0; c < 3; ++c) {
          if (face.mIndices[c] >= mesh->mNumVertices) throw FormatError(scene.path, "a face index is out of range");
          m.triangles.push_back(base + static_cast<int32_t>(face.mIndices[c]));
        }
      }
      for (unsigned t = 0; t < mesh->mNumAnimMeshes; ++t) {
        const aiAnimMesh* am = mesh->mAnimMeshes[t];
        auto& target = m.targets[t];
        if (target.name.empty()) target.name = am->mName.length ? am->mName.C_Str() : "target_" + std::to_string(t);
        // FBX's anim-mesh weight is the shape's full weight within its channel (FullWeights,
        // 1 for a channel of one shape), not the pose the file shows: no default pose then.
        target.default_weight = ctx.fbx || !std::isfinite(am->mWeight) ? 0.f : am->mWeight;
        target.deltas.resize(static_cast<size_t>(base) * 3, 0.f);
        for (unsigned i = 0; i < mesh->mNumVertices; ++i)
          for (int c = 0; c < 3; ++c) {
            const float d = am->mVertices && am->mNumVertices == mesh->mNumVertices
                                ? am->mVertices[i][static_cast<unsigned>(c)] - mesh->mVertices[i][static_cast<unsigned>(c)]
                                : 0.f;
            target.deltas.push_back(std::isfinite(d) ? d : 0.f);
          }
      }
    }
    for (auto& t : m.targets) t.deltas.resize(m.positions.size(), 0.f);
    if (!with_uv || m.texcoords.size() != m.positions.size() / 3 * 2) m.texcoords.clear();
    if (!m.triangles.empty()) {
      if (m.name.empty()) m.name = "mesh_" + std::to_string(m.mesh);
      transform_scene_mesh(m);
      scene.meshes.push_back(std::move(m));
    }
  }
  for (unsigned k = 0; k < node->mNumChildren; ++k) visit(ctx, node->mChildren[k], world, depth + 1);
}

// Assimp in this process: the scene, or FormatError / Error naming the file.
Scene import_here(const uint8_t* data, size_t size, const std::string& extension, const std::string& name) {
  Assimp::Importer importer;
  importer.SetPropertyInteger(AI_CONFIG_PP_SBP_REMOVE, aiPrimitiveType_POINT | aiPrimitiveType_LINE);
  // From memory: the file is read once, bounded, and no importer opens other files.
  const aiScene* s = importer.ReadFileFromMemory(data, size,
                                                 aiProcess_Triangulate | aiProcess_JoinIdenticalVertices |
                                                     aiProcess_SortByPType | aiProcess_ValidateDataStructure,
                                                 extension.c_str());
  if (!s || !s->mRootNode) {
    const std::string error = importer.GetErrorString();
    if (error.find("bad_alloc") != std::string::npos)
      throw FormatError(name, "Assimp asked for more memory than reading a file of " + std::to_string(size) +
                                  " bytes may take (1 GiB, or 64 times its size)");
    throw FormatError(name, "Assimp cannot read it: " + error);
  }
  Scene scene;
  scene.path = name;
  Context ctx{s, scene, extension == "fbx", {}, {}, 0};
  visit(ctx, s->mRootNode, aiMatrix4x4(), 0);
  if (scene.meshes.empty()) throw FormatError(name, "no node of the scene has a mesh with triangles");
  return scene;
}

// The scene as bytes through the pipe from the reading process (native layout: the same
// binary writes and reads it).
void put(std::string& out, const void* p, size_t n) {
  if (n > 0) out.append(static_cast<const char*>(p), n);
}
void put_u64(std::string& out, uint64_t v) { put(out, &v, 8); }
template <class T>
void put_vector(std::string& out, const std::vector<T>& v) {
  put_u64(out, v.size());
  put(out, v.data(), v.size() * sizeof(T));
}
void put_string(std::string& out, const std::string& v) {
  put_u64(out, v.size());
  put(out, v.data(), v.size());
}

std::string encode(const Scene& scene) {
  std::string out;
  put_u64(out, scene.meshes.size());
  for (const SceneMesh& m : scene.meshes) {
    put_string(out, m.name);
    put_u64(out, uint64_t(int64_t(m.node))), put_u64(out, uint64_t(int64_t(m.mesh)));
    put(out, m.world.data(), sizeof m.world);
    put_vector(out, m.positions), put_vector(out, m.triangles);
    put_u64(out, m.targets.size());
    for (const MorphTarget& t : m.targets) {
      put_string(out, t.name);
      put_vector(out, t.deltas);
      put(out, &t.default_weight, sizeof t.default_weight);
    }
    put_vector(out, m.texcoords);
    put_u64(out, uint64_t(int64_t(m.material)));
  }
  put_u64(out, scene.materials.size());
  for (const SceneMaterial& m : scene.materials) {
    put_string(out, m.name);
    put(out, m.base_color.data(), sizeof m.base_color), put(out, m.emissive.data(), sizeof m.emissive);
    const float numbers[3] = {m.metallic, m.roughness, m.alpha_cutoff};
    const int64_t ints[6] = {m.double_sided, m.image, m.mag_filter, m.min_filter, m.wrap_s, m.wrap_t};
    put(out, numbers, sizeof numbers), put(out, ints, sizeof ints);
    put_string(out, m.alpha_mode);
  }
  put_u64(out, scene.images.size());
  for (const SceneImage& i : scene.images) put_string(out, i.mime_type), put_vector(out, i.bytes);
  return out;
}

class Decoder {
 public:
  Decoder(const std::string& bytes, const std::string& name) : b_(bytes), name_(name) {}
  void take(void* p, size_t n) {
    if (n > b_.size() - at_) throw Error(name_ + ": the Assimp reading process sent a truncated scene");
    if (n > 0) std::memcpy(p, b_.data() + at_, n);  // an empty vector's data() may be null
    at_ += n;
  }
  uint64_t u64() {
    uint64_t v;
    take(&v, 8);
    return v;
  }
  size_t count(size_t element) {
    const uint64_t n = u64();
    if (n > (b_.size() - at_) / std::max<size_t>(element, 1)) throw Error(name_ + ": the Assimp reading process sent a malformed scene");
    return static_cast<size_t>(n);
  }
  template <class T>
  std::vector<T> vector() {
    std::vector<T> v(count(sizeof(T)));
    take(v.data(), v.size() * sizeof(T));
    return v;
  }
  std::string string() {
    std::string v(count(1), '\0');
    take(v.data(), v.size());
    return v;
  }
  Scene scene() {
    Scene s;
    s.path = name_;
    s.meshes.resize(count(1));
    for (SceneMesh& m : s.meshes) {
      m.name = string();
      m.node = int(int64_t(u64())), m.mesh = int(int64_t(u64()));
      take(m.world.data(), sizeof m.world);
      m.positions = vector<float>();
      m.triangles = vector<int32_t>();
      m.targets.resize(count(1));
      for (MorphTarget& t : m.targets) {
        t.name = string();
        t.deltas = vector<float>();
        take(&t.default_weight, sizeof t.default_weight);
        if (t.deltas.size() != m.positions.size()) throw Error(name_ + ": the Assimp reading process sent a malformed scene");
      }
      m.texcoords = vector<float>();
      m.material = int(int64_t(u64()));
      if (!m.texcoords.empty() && m.texcoords.size() != m.positions.size() / 3 * 2)
        throw Error(name_ + ": the Assimp reading process sent a malformed scene");
      for (int32_t v : m.triangles)
        if (v < 0 || v >= m.num_vertices() || m.positions.size() % 3 || m.triangles.size() % 3)
          throw Error(name_ + ": the Assimp reading process sent a malformed scene");
    }
    s.materials.resize(count(1));
    for (SceneMaterial& m : s.materials) {
      m.name = string();
      take(m.base_color.data(), sizeof m.base_color), take(m.emissive.data(), sizeof m.emissive);
      float numbers[3];
      int64_t ints[6];
      take(numbers, sizeof numbers), take(ints, sizeof ints);
      m.metallic = numbers[0], m.roughness = numbers[1], m.alpha_cutoff = numbers[2];
      m.double_sided = ints[0] != 0, m.image = int(ints[1]), m.mag_filter = int(ints[2]), m.min_filter = int(ints[3]);
      m.wrap_s = int(ints[4]), m.wrap_t = int(ints[5]);
      m.alpha_mode = string();
    }
    s.images.resize(count(1));
    for (SceneImage& i : s.images) i.mime_type = string(), i.bytes = vector<uint8_t>();
    for (const SceneMesh& m : s.meshes)
      if (m.material < -1 || m.material >= int(s.materials.size())) throw Error(name_ + ": the Assimp reading process sent a malformed scene");
    for (const SceneMaterial& m : s.materials)
      if (m.image < -1 || m.image >= int(s.images.size())) throw Error(name_ + ": the Assimp reading process sent a malformed scene");
    return s;
  }

 private:
  const std::string& b_;
  const std::string& name_;
  size_t at_ = 0;
};

// In the child: its address space may grow by what the file can need (1 GiB, or 64 times its
// size), so that a file asking Assimp for terabytes fails there instead of swapping the
// machine. Not under AddressSanitizer, whose shadow memory is all address space.
#if defined(__SANITIZE_ADDRESS__)
#define CODETALKER_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define CODETALKER_ASAN 1
#endif
#endif
void limit_memory(size_t size) {
#ifndef CODETALKER_ASAN
  long pages = 0;
  if (FILE* f = std::fopen("/proc/self/statm", "r")) {
    if (std::fscanf(f, "%ld", &pages) != 1) pages = 0;
    std::fclose(f);
  }
  if (pages <= 0) return;
  const uint64_t now = uint64_t(pages) * uint64_t(::sysconf(_SC_PAGESIZE));
  const uint64_t budget = std::max<uint64_t>(uint64_t(1) << 30, uint64_t(size) * 64);
  const rlimit r{rlim_t(now + budget), rlim_t(now + budget)};
  ::setrlimit(RLIMIT_AS, &r);
#else
  (void)size;
#endif
}

// Writes all of `bytes` to `fd` (the child's end of the pipe).
bool write_all(int fd, const std::string& bytes) {
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;
    done += size_t(n);
  }
  return true;
}

}  // namespace

const std::vector<std::string>& assimp_extensions() {
  static const std::vector<std::string> e = {"fbx", "dae", "3ds", "stl"};
  return e;
}

// Assimp runs in a child process: its own crashes on malformed files (an FBX whose model is
// its own parent recurses until the stack overflows) end as a FormatError here, not as the
// death of the caller (a CLI command, a Python session).
Scene read_assimp_bytes(const uint8_t* data, size_t size, const std::string& extension, const std::string& name,
                        double seconds) {
  return guard_reading(name, [&] {
    if (std::find(assimp_extensions().begin(), assimp_extensions().end(), extension) == assimp_extensions().end())
      throw FormatError(name, "unknown scene format \"." + extension +
                                  "\": codetalker reads .glb, .gltf, .ply, .obj, .fbx, .dae, .3ds and .stl");
    int fds[2];
    if (::pipe(fds) != 0) throw Error(name + ": cannot start the Assimp reading process (pipe: " + std::strerror(errno) + ")");
    const pid_t child = ::fork();
    if (child < 0) {
      ::close(fds[0]), ::close(fds[1]);
      throw Error(name + ": cannot start the Assimp reading process (fork: " + std::strerror(errno) + ")");
    }
    if (child == 0) {
      ::close(fds[0]);
      // A crash here ends this process by its signal, which the parent reports (no handler
      // of the caller's, e.g. a fuzzer's or a crash reporter's, runs for it).
      for (int sig : {SIGSEGV, SIGBUS, SIGILL, SIGFPE, SIGABRT}) std::signal(sig, SIG_DFL);
      limit_memory(size);
      std::string reply;
      try {
        reply = "S" + encode(guard_reading(name, [&] { return import_here(data, size, extension, name); }));
      } catch (const FormatError& e) {
        reply = std::string("F") + e.what();
      } catch (const std::exception& e) {
        reply = std::string("E") + e.what();
      }
      ::_exit(write_all(fds[1], reply) ? 0 : 3);
    }
    ::close(fds[1]);
    // The reply is bounded (a scene Assimp makes of a file is at most 64 times its size, 256
    // MiB at least: binary FBX arrays are deflated) and so is the time: past either, the
    // child is killed and the file refused.
    const size_t max_reply = std::max<size_t>(size_t(256) << 20, size * 64);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    std::string reply, problem;
    char buffer[1 << 16];
    for (;;) {
      const double left = std::chrono::duration<double>(deadline - std::chrono::steady_clock::now()).count();
      pollfd pfd{fds[0], POLLIN, 0};
      const int ready = left > 0 ? ::poll(&pfd, 1, int(std::min(left * 1000.0, 1e9)) + 1) : 0;
      if (ready < 0 && errno == EINTR) continue;
      if (ready == 0) {
        problem = "Assimp took longer than " + std::to_string(int(seconds)) + " s reading it";
        break;
      }
      const ssize_t n = ::read(fds[0], buffer, sizeof buffer);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) break;
      if (reply.size() + size_t(n) > max_reply) {
        problem = "Assimp made a scene of more than " + std::to_string(max_reply >> 20) + " MiB of it";
        break;
      }
      reply.append(buffer, size_t(n));
    }
    ::close(fds[0]);
    if (!problem.empty()) ::kill(child, SIGKILL);
    int status = 0;
    while (::waitpid(child, &status, 0) < 0 && errno == EINTR) {
    }
    if (!problem.empty()) throw FormatError(name, problem);
    const bool clean = WIFEXITED(status) && WEXITSTATUS(status) == 0 && !reply.empty();
    if (!clean) {
      const std::string how = WIFSIGNALED(status) ? "signal " + std::to_string(WTERMSIG(status)) + " (" +
                                                        std::string(strsignal(WTERMSIG(status))) + ")"
                                                  : "exit status " + std::to_string(WEXITSTATUS(status));
      throw FormatError(name, "Assimp crashed reading it (" + how + "): a malformed ." + extension + " file");
    }
    std::string what = reply.substr(1);
    if (reply[0] == 'F') {  // "name: problem"
      if (what.rfind(name + ": ", 0) == 0) what = what.substr(name.size() + 2);
      throw FormatError(name, what);
    }
    if (reply[0] == 'E') throw Error(what);
    return Decoder(what, name).scene();
  });
}

}  // namespace codetalker::io
