#include "codetalker/io/mesh.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cinttypes>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <limits>
#include <set>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/reading.h"

namespace codetalker::io {

std::vector<std::vector<int32_t>> vertex_neighbours(const std::vector<int32_t>& faces, int64_t num_vertices) {
  std::vector<std::vector<int32_t>> nb(static_cast<size_t>(std::max<int64_t>(0, num_vertices)));
  for (size_t t = 0; t + 2 < faces.size(); t += 3)
    for (int k = 0; k < 3; ++k) {
      const int32_t a = faces[t + k], b = faces[t + (k + 1) % 3];
      if (a < 0 || b < 0 || a >= num_vertices || b >= num_vertices)
        throw Error("mesh: face " + std::to_string(t / 3) + " has a vertex index outside [0, " +
                    std::to_string(num_vertices) + ")");
      nb[static_cast<size_t>(a)].push_back(b);
      nb[static_cast<size_t>(b)].push_back(a);
    }
  for (auto& n : nb) {
    std::sort(n.begin(), n.end());
    n.erase(std::unique(n.begin(), n.end()), n.end());
  }
  return nb;
}

namespace {

constexpr bool kHostLittle = __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__;
constexpr int64_t kMaxVertices = std::numeric_limits<int32_t>::max();

bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\v' || c == '\f'; }

// Splits one line into whitespace-separated tokens.
std::vector<std::string> split(const char* b, const char* e) {
  std::vector<std::string> out;
  while (b != e) {
    while (b != e && is_space(*b)) ++b;
    const char* s = b;
    while (b != e && !is_space(*b)) ++b;
    if (b != s) out.emplace_back(s, b);
  }
  return out;
}

bool parse_i64(const char* b, const char* e, int64_t* v) {
  if (b != e && *b == '+') ++b;
  auto r = std::from_chars(b, e, *v);
  return r.ec == std::errc() && r.ptr == e;
}

bool parse_u64(const std::string& s, uint64_t* v) {
  auto r = std::from_chars(s.data(), s.data() + s.size(), *v);
  return !s.empty() && r.ec == std::errc() && r.ptr == s.data() + s.size();
}

bool parse_f64(const char* b, const char* e, double* v) {
  if (b != e && *b == '+') ++b;
  auto r = std::from_chars(b, e, *v);
  return r.ec == std::errc() && r.ptr == e;
}

// ---------------------------------------------------------------- PLY ----

enum class PlyType : uint8_t { I8, U8, I16, U16, I32, U32, F32, F64 };

size_t ply_size(PlyType t) {
  switch (t) {
    case PlyType::I8: case PlyType::U8: return 1;
    case PlyType::I16: case PlyType::U16: return 2;
    case PlyType::I32: case PlyType::U32: case PlyType::F32: return 4;
    case PlyType::F64: return 8;
  }
  return 1;
}

bool ply_is_int(PlyType t) { return t != PlyType::F32 && t != PlyType::F64; }

bool parse_ply_type(const std::string& s, PlyType* t) {
  static const std::pair<const char*, PlyType> table[] = {
      {"char", PlyType::I8},     {"int8", PlyType::I8},    {"uchar", PlyType::U8},   {"uint8", PlyType::U8},
      {"short", PlyType::I16},   {"int16", PlyType::I16},  {"ushort", PlyType::U16}, {"uint16", PlyType::U16},
      {"int", PlyType::I32},     {"int32", PlyType::I32},  {"uint", PlyType::U32},   {"uint32", PlyType::U32},
      {"float", PlyType::F32},   {"float32", PlyType::F32}, {"double", PlyType::F64}, {"float64", PlyType::F64}};
  for (const auto& e : table)
    if (s == e.first) { *t = e.second; return true; }
  return false;
}

struct PlyProp {
  std::string name;
  bool is_list = false;
  PlyType type = PlyType::F32;        // item type for lists
  PlyType count_type = PlyType::U8;   // lists only
};

struct PlyElement {
  std::string name;
  uint64_t count = 0;
  std::vector<PlyProp> props;
};

enum class PlyFormat { Ascii, BinaryLE, BinaryBE };

// Reads values from the PLY body, either binary or ascii tokens, bounds-checked.
class PlyCursor {
 public:
  PlyCursor(const uint8_t* p, const uint8_t* end, PlyFormat fmt, const std::string& name)
      : p_(p), end_(end), fmt_(fmt), swap_((fmt == PlyFormat::BinaryLE) != kHostLittle), name_(name) {}

  void set_context(const PlyElement* el, uint64_t index) { el_ = el, index_ = index; }

  [[noreturn]] void fail(const std::string& what) const {
    std::string where = el_ ? "element '" + el_->name + "' #" + std::to_string(index_) + ": " : std::string();
    throw FormatError(name_, where + what);
  }

  uint64_t remaining() const { return static_cast<uint64_t>(end_ - p_); }

  // An integer value (list counts and indices); floats in ascii are refused.
  int64_t read_int(PlyType t) {
    if (fmt_ == PlyFormat::Ascii) {
      const char* b;
      const char* e;
      token(&b, &e);
      int64_t v;
      if (!parse_i64(b, e, &v)) fail("expected an integer, got '" + std::string(b, e) + "'");
      return v;
    }
    need(ply_size(t));
    int64_t v = 0;
    switch (t) {
      case PlyType::I8: v = static_cast<int8_t>(*p_); break;
      case PlyType::U8: v = *p_; break;
      case PlyType::I16: v = load<int16_t>(); break;
      case PlyType::U16: v = load<uint16_t>(); break;
      case PlyType::I32: v = load<int32_t>(); break;
      case PlyType::U32: v = load<uint32_t>(); break;
      case PlyType::F32: case PlyType::F64: fail("expected an integer type");
    }
    p_ += ply_size(t);
    return v;
  }

  double read_real(PlyType t) {
    if (fmt_ == PlyFormat::Ascii) {
      const char* b;
      const char* e;
      token(&b, &e);
      double v;
      if (!parse_f64(b, e, &v)) fail("expected a number, got '" + std::string(b, e) + "'");
      return v;
    }
    if (ply_is_int(t)) return static_cast<double>(read_int(t));
    need(ply_size(t));
    double v = t == PlyType::F32 ? static_cast<double>(load<float>()) : load<double>();
    p_ += ply_size(t);
    return v;
  }

  void skip(PlyType t, uint64_t n) {
    if (fmt_ == PlyFormat::Ascii) {
      const char* b;
      const char* e;
      for (uint64_t i = 0; i < n; ++i) token(&b, &e);
      return;
    }
    need(n * ply_size(t));  // n <= 2^32 and size <= 8: no overflow
    p_ += n * ply_size(t);
  }

 private:
  void need(uint64_t n) const {
    if (remaining() < n)
      fail("file truncated (needs " + std::to_string(n) + " more bytes, " + std::to_string(remaining()) + " left)");
  }
  template <typename T>
  T load() const {
    uint8_t b[sizeof(T)];
    std::memcpy(b, p_, sizeof(T));
    if (swap_) std::reverse(b, b + sizeof(T));
    T v;
    std::memcpy(&v, b, sizeof(T));
    return v;
  }
  void token(const char** b, const char** e) {
    const char* q = reinterpret_cast<const char*>(p_);
    const char* end = reinterpret_cast<const char*>(end_);
    while (q != end && is_space(*q)) ++q;
    if (q == end) {
      p_ = end_;
      fail("file truncated (ran out of ascii values)");
    }
    *b = q;
    while (q != end && !is_space(*q)) ++q;
    *e = q;
    p_ = reinterpret_cast<const uint8_t*>(q);
  }

  const uint8_t* p_;
  const uint8_t* end_;
  PlyFormat fmt_;
  bool swap_;
  const std::string& name_;
  const PlyElement* el_ = nullptr;
  uint64_t index_ = 0;
};

}  // namespace

static Mesh parse_ply(const uint8_t* data, size_t size, const std::string& name);

Mesh read_ply_bytes(const uint8_t* data, size_t size, const std::string& name) {
  return guard_reading(name, [&] { return parse_ply(data, size, name); });
}

static Mesh parse_ply(const uint8_t* data, size_t size, const std::string& name) {
  const char* text = reinterpret_cast<const char*>(data);
  const char* end = text + size;
  const char* p = text;
  // Header: one line at a time up to end_header.
  std::vector<PlyElement> elements;
  std::set<std::string> element_names, prop_names;  // duplicates are refused
  bool have_format = false, have_end = false;
  PlyFormat fmt = PlyFormat::Ascii;
  int line_no = 0;
  while (p != end && !have_end) {
    const char* nl = static_cast<const char*>(std::memchr(p, '\n', static_cast<size_t>(end - p)));
    const char* le = nl ? nl : end;
    std::vector<std::string> tok = split(p, le);
    p = nl ? nl + 1 : end;
    ++line_no;
    auto bad = [&](const std::string& what) {
      throw FormatError(name, "bad PLY header line " + std::to_string(line_no) + ": " + what);
    };
    if (line_no == 1) {
      if (tok.size() != 1 || tok[0] != "ply") throw FormatError(name, "not a PLY file (first line is not 'ply')");
      continue;
    }
    if (tok.empty() || tok[0] == "comment" || tok[0] == "obj_info") continue;
    if (tok[0] == "format") {
      if (have_format) bad("duplicate format line");
      if (tok.size() != 3) bad("expected 'format <type> <version>'");
      if (tok[1] == "ascii") fmt = PlyFormat::Ascii;
      else if (tok[1] == "binary_little_endian") fmt = PlyFormat::BinaryLE;
      else if (tok[1] == "binary_big_endian") fmt = PlyFormat::BinaryBE;
      else bad("unknown format '" + tok[1] + "'");
      have_format = true;
    } else if (tok[0] == "element") {
      PlyElement el;
      if (tok.size() != 3 || !parse_u64(tok[2], &el.count)) bad("expected 'element <name> <count>'");
      el.name = tok[1];
      if (!element_names.insert(el.name).second) bad("duplicate element '" + el.name + "'");
      prop_names.clear();
      elements.push_back(std::move(el));
    } else if (tok[0] == "property") {
      if (elements.empty()) bad("property before any element");
      PlyProp pr;
      if (tok.size() == 5 && tok[1] == "list") {
        pr.is_list = true;
        if (!parse_ply_type(tok[2], &pr.count_type) || !ply_is_int(pr.count_type))
          bad("list count type '" + tok[2] + "' is not an integer type");
        if (!parse_ply_type(tok[3], &pr.type)) bad("unknown type '" + tok[3] + "'");
        pr.name = tok[4];
      } else if (tok.size() == 3 && tok[1] != "list") {
        if (!parse_ply_type(tok[1], &pr.type)) bad("unknown type '" + tok[1] + "'");
        pr.name = tok[2];
      } else {
        bad("expected 'property <type> <name>' or 'property list <type> <type> <name>'");
      }
      if (!prop_names.insert(pr.name).second) bad("duplicate property '" + pr.name + "'");
      elements.back().props.push_back(std::move(pr));
    } else if (tok[0] == "end_header") {
      if (tok.size() != 1) bad("junk after end_header");
      have_end = true;
    } else {
      bad("unknown keyword '" + tok[0] + "'");
    }
  }
  if (line_no == 0) throw FormatError(name, "not a PLY file (empty)");
  if (!have_end) throw FormatError(name, "PLY header has no end_header line");
  if (!have_format) throw FormatError(name, "PLY header has no format line");

  const uint64_t body = static_cast<uint64_t>(end - p);
  // Every element needs at least this many bytes of body, so counts are
  // bounded by the file size before anything is allocated.
  uint64_t needed = 0;
  for (const auto& el : elements) {
    uint64_t min_bytes = 0;
    for (const auto& pr : el.props)
      min_bytes += fmt == PlyFormat::Ascii ? 2 : ply_size(pr.is_list ? pr.count_type : pr.type);
    if (fmt == PlyFormat::Ascii && min_bytes) min_bytes -= 1;  // the last value needs no separator
    uint64_t el_bytes;
    if (el.count > body || __builtin_mul_overflow(el.count, std::max<uint64_t>(min_bytes, 1), &el_bytes) ||
        __builtin_add_overflow(needed, el_bytes, &needed) || needed > body)
      throw FormatError(name, "PLY element '" + el.name + "' count " + std::to_string(el.count) +
                                  " does not fit in the file (" + std::to_string(body) + " bytes of data)");
  }

  Mesh mesh;
  int64_t num_vertices = -1;
  PlyCursor cur(reinterpret_cast<const uint8_t*>(p), data + size, fmt, name);
  for (const auto& el : elements) {
    const bool is_vertex = el.name == "vertex";
    const bool is_face = el.name == "face";
    int xyz[3] = {-1, -1, -1};
    int list = -1;
    for (size_t i = 0; i < el.props.size(); ++i) {
      const PlyProp& pr = el.props[i];
      if (is_vertex && !pr.is_list && pr.name.size() == 1 && pr.name[0] >= 'x' && pr.name[0] <= 'z')
        xyz[pr.name[0] - 'x'] = static_cast<int>(i);
      if (is_face && pr.is_list && (pr.name == "vertex_indices" || pr.name == "vertex_index"))
        list = static_cast<int>(i);
    }
    if (is_vertex) {
      if (xyz[0] < 0 || xyz[1] < 0 || xyz[2] < 0) throw FormatError(name, "PLY vertex element lacks x, y or z");
      if (el.count > static_cast<uint64_t>(kMaxVertices))
        throw FormatError(name, "too many vertices (" + std::to_string(el.count) + ")");
      num_vertices = static_cast<int64_t>(el.count);
      mesh.vertices.resize(static_cast<size_t>(el.count) * 3);
    }
    if (is_face) {
      if (list < 0) throw FormatError(name, "PLY face element has no vertex_indices list");
      if (!ply_is_int(el.props[list].type)) throw FormatError(name, "PLY face indices are not an integer type");
      mesh.faces.reserve(static_cast<size_t>(std::min<uint64_t>(el.count * 3, body)));
    }
    for (uint64_t k = 0; k < el.count; ++k) {
      cur.set_context(&el, k);
      for (size_t i = 0; i < el.props.size(); ++i) {
        const PlyProp& pr = el.props[i];
        const int ii = static_cast<int>(i);
        if (is_vertex && (ii == xyz[0] || ii == xyz[1] || ii == xyz[2])) {
          const int axis = ii == xyz[0] ? 0 : ii == xyz[1] ? 1 : 2;
          mesh.vertices[static_cast<size_t>(k) * 3 + axis] = static_cast<float>(cur.read_real(pr.type));
          continue;
        }
        if (!pr.is_list) {
          cur.skip(pr.type, 1);
          continue;
        }
        const int64_t n = cur.read_int(pr.count_type);
        if (n < 0) cur.fail("negative list length " + std::to_string(n));
        if (!(is_face && ii == list)) {
          cur.skip(pr.type, static_cast<uint64_t>(n));
          continue;
        }
        if (n < 3) cur.fail("face has " + std::to_string(n) + " vertices (need at least 3)");
        int32_t first = 0, prev = 0;
        for (int64_t j = 0; j < n; ++j) {
          const int64_t idx = cur.read_int(pr.type);
          if (idx < 0 || idx >= kMaxVertices) cur.fail("vertex index " + std::to_string(idx) + " out of range");
          const auto v = static_cast<int32_t>(idx);
          if (j == 0) first = v;
          else if (j >= 2) mesh.faces.insert(mesh.faces.end(), {first, prev, v});  // fan triangulation
          prev = v;
        }
      }
    }
  }
  cur.set_context(nullptr, 0);
  if (num_vertices < 0 && !mesh.faces.empty()) throw FormatError(name, "PLY has faces but no vertex element");
  for (size_t i = 0; i < mesh.faces.size(); ++i)
    if (mesh.faces[i] >= num_vertices)
      throw FormatError(name, "face #" + std::to_string(i / 3) + " uses vertex " + std::to_string(mesh.faces[i]) +
                                  " but there are only " + std::to_string(num_vertices) + " vertices");
  return mesh;
}

Mesh read_ply(const std::string& path) {
  const MappedFile m = map_file(path);
  return read_ply_bytes(m.data.get(), static_cast<size_t>(m.size), path);
}

// ---------------------------------------------------------------- OBJ ----

static Mesh parse_obj(const uint8_t* data, size_t size, const std::string& name);

Mesh read_obj_bytes(const uint8_t* data, size_t size, const std::string& name) {
  return guard_reading(name, [&] { return parse_obj(data, size, name); });
}

static Mesh parse_obj(const uint8_t* data, size_t size, const std::string& name) {
  const char* p = reinterpret_cast<const char*>(data);
  const char* end = p + size;
  Mesh mesh;
  int64_t line_no = 0;
  std::vector<int64_t> poly;
  while (p != end) {
    const char* nl = static_cast<const char*>(std::memchr(p, '\n', static_cast<size_t>(end - p)));
    const char* b = p;
    const char* e = nl ? nl : end;
    p = nl ? nl + 1 : end;
    ++line_no;
    while (b != e && is_space(*b)) ++b;
    if (e - b < 2 || !is_space(b[1]) || (b[0] != 'v' && b[0] != 'f')) continue;  // only "v " and "f " lines
    auto bad = [&](const std::string& what) {
      throw FormatError(name, "line " + std::to_string(line_no) + ": " + what);
    };
    const char kind = b[0];
    b += 2;
    // Walk the tokens of this line.
    auto next_token = [&](const char** tb, const char** te) {
      while (b != e && is_space(*b)) ++b;
      if (b == e || *b == '#') return false;
      *tb = b;
      while (b != e && !is_space(*b)) ++b;
      *te = b;
      return true;
    };
    const char* tb;
    const char* te;
    if (kind == 'v') {
      double xyz[3];
      for (double& c : xyz)
        if (!next_token(&tb, &te) || !parse_f64(tb, te, &c)) bad("expected 'v x y z'");
      if (mesh.num_vertices() >= kMaxVertices) bad("too many vertices");
      for (double c : xyz) mesh.vertices.push_back(static_cast<float>(c));
      continue;
    }
    poly.clear();
    const int64_t nv = mesh.num_vertices();
    while (next_token(&tb, &te)) {
      const char* slash = std::find(tb, te, '/');
      int64_t idx;
      if (!parse_i64(tb, slash, &idx) || idx == 0) bad("bad face vertex '" + std::string(tb, te) + "'");
      if (idx < 0) {
        idx += nv;  // relative to the vertices read so far
        if (idx < 0) bad("relative index " + std::string(tb, slash) + " before the first vertex");
      } else {
        idx -= 1;
      }
      if (idx >= kMaxVertices) bad("vertex index out of range");
      poly.push_back(idx);
    }
    if (poly.size() < 3) bad("face has " + std::to_string(poly.size()) + " vertices (need at least 3)");
    for (size_t j = 2; j < poly.size(); ++j)
      mesh.faces.insert(mesh.faces.end(), {static_cast<int32_t>(poly[0]), static_cast<int32_t>(poly[j - 1]),
                                           static_cast<int32_t>(poly[j])});
  }
  const int64_t nv = mesh.num_vertices();
  for (size_t i = 0; i < mesh.faces.size(); ++i)
    if (mesh.faces[i] >= nv)
      throw FormatError(name, "face #" + std::to_string(i / 3) + " uses vertex " + std::to_string(mesh.faces[i] + 1) +
                                  " but there are only " + std::to_string(nv) + " vertices");
  return mesh;
}

Mesh read_obj(const std::string& path) {
  const MappedFile m = map_file(path);
  return read_obj_bytes(m.data.get(), static_cast<size_t>(m.size), path);
}

Mesh read_mesh(const std::string& path) {
  const size_t dot = path.find_last_of('.');
  std::string ext = dot == std::string::npos ? std::string() : path.substr(dot + 1);
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (ext == "ply") return read_ply(path);
  if (ext == "obj") return read_obj(path);
  throw FormatError(path, "unknown mesh format (expected .ply or .obj)");
}

// ------------------------------------------------------------- writers ----

namespace {

void check_mesh(const std::string& path, int64_t num_vertices, const std::vector<int32_t>& faces) {
  if (faces.size() % 3) throw FormatError(path, "cannot write mesh: face array size is not a multiple of 3");
  if (num_vertices < 0 || num_vertices > kMaxVertices) throw FormatError(path, "cannot write mesh: bad vertex count");
  for (int32_t f : faces)
    if (f < 0 || f >= num_vertices)
      throw FormatError(path, "cannot write mesh: face index " + std::to_string(f) + " out of range (" +
                                  std::to_string(num_vertices) + " vertices)");
}

void append_fmt(std::string& s, const char* fmt, ...) __attribute__((format(printf, 2, 3)));
void append_fmt(std::string& s, const char* fmt, ...) {
  char buf[128];
  va_list ap;
  va_start(ap, fmt);
  const int n = std::vsnprintf(buf, sizeof buf, fmt, ap);
  va_end(ap);
  if (n > 0) s.append(buf, std::min<size_t>(static_cast<size_t>(n), sizeof buf - 1));
}

template <typename T>
void append_le(std::string& s, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  if (!kHostLittle) std::reverse(b, b + sizeof(T));
  s.append(b, sizeof(T));
}

std::string obj_text(const float* v, int64_t nv, const std::vector<int32_t>& faces) {
  std::string s = "# written by codetalker\n";
  s.reserve(static_cast<size_t>(nv) * 36 + faces.size() * 8);
  for (int64_t i = 0; i < nv; ++i) append_fmt(s, "v %.9g %.9g %.9g\n", v[3 * i], v[3 * i + 1], v[3 * i + 2]);
  for (size_t i = 0; i + 2 < faces.size(); i += 3)
    append_fmt(s, "f %d %d %d\n", faces[i] + 1, faces[i + 1] + 1, faces[i + 2] + 1);
  return s;
}

}  // namespace

void write_ply(const std::string& path, const Mesh& mesh, bool binary) {
  if (mesh.vertices.size() % 3) throw FormatError(path, "cannot write mesh: vertex array size is not a multiple of 3");
  check_mesh(path, mesh.num_vertices(), mesh.faces);
  std::string s = "ply\nformat ";
  s += binary ? "binary_little_endian" : "ascii";
  s += " 1.0\ncomment written by codetalker\n";
  s += "element vertex " + std::to_string(mesh.num_vertices()) + "\nproperty float x\nproperty float y\nproperty float z\n";
  s += "element face " + std::to_string(mesh.num_faces()) + "\nproperty list uchar int vertex_indices\nend_header\n";
  if (binary) {
    for (float c : mesh.vertices) append_le(s, c);
    for (size_t i = 0; i < mesh.faces.size(); i += 3) {
      s += '\3';
      for (int k = 0; k < 3; ++k) append_le(s, mesh.faces[i + k]);
    }
  } else {
    const float* v = mesh.vertices.data();
    for (int64_t i = 0; i < mesh.num_vertices(); ++i) append_fmt(s, "%.9g %.9g %.9g\n", v[3 * i], v[3 * i + 1], v[3 * i + 2]);
    for (size_t i = 0; i < mesh.faces.size(); i += 3)
      append_fmt(s, "3 %d %d %d\n", mesh.faces[i], mesh.faces[i + 1], mesh.faces[i + 2]);
  }
  write_file_atomic(path, s.data(), s.size());
}

void write_obj(const std::string& path, const Mesh& mesh) {
  if (mesh.vertices.size() % 3) throw FormatError(path, "cannot write mesh: vertex array size is not a multiple of 3");
  write_obj_vertices(path, mesh.vertices.data(), mesh.num_vertices(), mesh.faces);
}

void write_obj_vertices(const std::string& path, const float* vertices, int64_t num_vertices,
                        const std::vector<int32_t>& faces) {
  check_mesh(path, num_vertices, faces);
  if (num_vertices > 0 && !vertices) throw FormatError(path, "cannot write mesh: no vertex data");
  const std::string s = obj_text(vertices, num_vertices, faces);
  write_file_atomic(path, s.data(), s.size());
}

}  // namespace codetalker::io
