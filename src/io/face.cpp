// load_face (codetalker.h): the neutral face from a mesh, an array or a templates pickle.
#include <filesystem>

#include "codetalker/codetalker.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"

namespace codetalker {

Face load_face(const std::string& path, const std::string& subject) {
  const std::string ext = std::filesystem::path(path).extension().string();
  Face f;
  if (ext == ".npy") {
    if (!subject.empty()) throw Error(path + ": a subject is only for a templates .pkl");
    io::Array a = io::read_npy(path);
    if (!(a.ndim() == 1 && a.shape[0] % 3 == 0 && a.shape[0] > 0) && !(a.ndim() == 2 && a.shape[1] == 3 && a.shape[0] > 0))
      throw FormatError(path, "template must have shape (V, 3) or (V*3,), got " + a.shape_str());
    f.vertices = a.to_floats();
  } else if (ext == ".pkl") {
    if (subject.empty()) throw Error(path + ": a templates pickle needs a subject");
    auto all = io::pickle::load_array_dict(path);
    auto it = all.find(subject);
    if (it == all.end()) {
      std::string keys;
      for (auto& kv : all) keys += (keys.empty() ? "" : ", ") + kv.first;
      throw FormatError(path, "no subject '" + subject + "' (has: " + keys + ")");
    }
    if (it->second.numel() % 3 != 0 || it->second.numel() == 0)
      throw FormatError(path, "subject '" + subject + "' is not a (V, 3) template: " + it->second.shape_str());
    f.vertices = it->second.to_floats();
  } else {
    if (!subject.empty()) throw Error(path + ": a subject is only for a templates .pkl");
    io::Mesh m = io::read_mesh(path);
    f.vertices = std::move(m.vertices);
    f.faces = std::move(m.faces);
  }
  return f;
}

}  // namespace codetalker
