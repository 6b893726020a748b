#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "test_support.h"

using namespace codetalker::io;
using codetalker::FormatError;

namespace {

// ---- A test-local PLY writer for arbitrary layouts ----

struct TProp {
  std::string type, name;
  std::string count_type;  // empty: scalar property
};
struct TElem {
  std::string name;
  std::vector<TProp> props;
  std::vector<std::vector<std::vector<double>>> rows;  // rows[k][prop] = values (one for scalars)
};

void put(std::string& s, const std::string& type, double v, bool big) {
  char b[8];
  size_t n;
  auto st = [&](auto x) { std::memcpy(b, &x, sizeof x); n = sizeof x; };
  if (type == "char" || type == "int8") st(static_cast<int8_t>(v));
  else if (type == "uchar" || type == "uint8") st(static_cast<uint8_t>(v));
  else if (type == "short" || type == "int16") st(static_cast<int16_t>(v));
  else if (type == "ushort" || type == "uint16") st(static_cast<uint16_t>(v));
  else if (type == "int" || type == "int32") st(static_cast<int32_t>(v));
  else if (type == "uint" || type == "uint32") st(static_cast<uint32_t>(v));
  else if (type == "float" || type == "float32") st(static_cast<float>(v));
  else st(v);
  if (big) std::reverse(b, b + n);
  s.append(b, n);
}

std::string build_ply(const std::string& format, const std::vector<TElem>& elems) {
  std::string s = "ply\nformat " + format + " 1.0\ncomment test layout\nobj_info made by hand\n";
  for (const auto& e : elems) {
    s += "element " + e.name + " " + std::to_string(e.rows.size()) + "\n";
    for (const auto& p : e.props)
      s += p.count_type.empty() ? "property " + p.type + " " + p.name + "\n"
                                : "property list " + p.count_type + " " + p.type + " " + p.name + "\n";
  }
  s += "end_header\n";
  const bool ascii = format == "ascii", big = format == "binary_big_endian";
  for (const auto& e : elems) {
    for (const auto& row : e.rows) {
      for (size_t i = 0; i < e.props.size(); ++i) {
        const TProp& p = e.props[i];
        if (!p.count_type.empty()) {
          if (ascii) s += std::to_string(row[i].size()) + " ";
          else put(s, p.count_type, static_cast<double>(row[i].size()), big);
        }
        for (double v : row[i]) {
          if (ascii) {
            char buf[64];
            std::snprintf(buf, sizeof buf, "%.17g ", v);
            s += buf;
          } else {
            put(s, p.type, v, big);
          }
        }
      }
      if (ascii) s += "\n";
    }
  }
  return s;
}

Mesh parse(const std::string& s, const std::string& name = "mem.ply") {
  return read_ply_bytes(reinterpret_cast<const uint8_t*>(s.data()), s.size(), name);
}

std::string save_text(const std::string& dir, const std::string& name, const std::string& s) {
  const std::string p = dir + "/" + name;
  write_file_atomic(p, s.data(), s.size());
  return p;
}

void expect_rejected_file(const std::string& content, const std::string& needle, const std::string& file) {
  const std::string dir = codetalker::test::temp_dir("mesh_reject");
  const std::string p = save_text(dir, file, content);
  try {
    read_mesh(p);
    ADD_FAILURE() << file << ": accepted, expected error containing '" << needle << "'";
  } catch (const FormatError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(p), std::string::npos) << file << ": message lacks path: " << msg;
    EXPECT_NE(msg.find(needle), std::string::npos) << file << ": message lacks '" << needle << "': " << msg;
  }
}

// A layout with doubles, extra scalar and list properties, other elements,
// ushort list counts, uint indices and polygons.
std::vector<TElem> odd_layout() {
  TElem material{"material", {{"float", "shine", ""}, {"int", "ids", "uchar"}}, {{{0.5}, {1, 2, 3}}, {{1.5}, {}}}};
  TElem vertex{"vertex",
               {{"double", "x", ""}, {"float", "nx", ""}, {"uchar", "red", ""}, {"int", "junk", "uchar"},
                {"double", "z", ""}, {"double", "y", ""}},
               {}};
  const double pos[6][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {0.125, -2.5, 3e-3}, {-1, 7, 1e10}};
  for (int i = 0; i < 6; ++i)
    vertex.rows.push_back({{pos[i][0]}, {0.25}, {200}, std::vector<double>(i % 3, 9.0), {pos[i][2]}, {pos[i][1]}});
  TElem face{"face", {{"int", "flags", ""}, {"uint", "vertex_indices", "ushort"}, {"float", "texcoord", "uchar"}}, {}};
  face.rows.push_back({{7}, {0, 1, 2}, {0.1, 0.2}});
  face.rows.push_back({{-1}, {0, 1, 2, 3}, {}});      // quad
  face.rows.push_back({{0}, {5, 4, 3, 2, 1}, {1, 2, 3, 4, 5, 6}});  // pentagon
  TElem edge{"edge", {{"int", "vertex1", ""}, {"int", "vertex2", ""}}, {{{0}, {1}}, {{1}, {2}}}};
  return {material, vertex, face, edge};
}

std::vector<float> odd_vertices() {
  return {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 0.125f, -2.5f, 3e-3f, -1, 7, 1e10f};
}
std::vector<int32_t> odd_faces() { return {0, 1, 2, 0, 1, 2, 0, 2, 3, 5, 4, 3, 5, 3, 2, 5, 2, 1}; }

Mesh sample_mesh() {
  Mesh m;
  m.vertices = {0.1f, 0.2f, 0.3f, -1e-7f, 3.4028235e38f, 1.0f / 3, 5, 6, 7, 8, 9, 10};
  m.faces = {0, 1, 2, 2, 3, 0};
  return m;
}

bool have_numpy() {
  static const bool ok = codetalker::test::run_command("/usr/bin/python3 -c 'import numpy' >/dev/null") == 0;
  return ok;
}

}  // namespace

TEST(Ply, OddLayoutsInEveryFormat) {
  for (const char* fmt : {"ascii", "binary_little_endian", "binary_big_endian"}) {
    Mesh m = parse(build_ply(fmt, odd_layout()));
    EXPECT_EQ(m.num_vertices(), 6) << fmt;
    EXPECT_EQ(m.vertices, odd_vertices()) << fmt;
    EXPECT_EQ(m.faces, odd_faces()) << fmt;
  }
}

TEST(Ply, CountAndIndexTypesAndPropertyNames) {
  const char* counts[] = {"uchar", "char", "ushort", "short", "int", "uint", "uint8", "int32"};
  const char* indices[] = {"int", "uint", "short", "ushort", "uchar", "uint16", "int8"};
  for (const char* fmt : {"ascii", "binary_little_endian", "binary_big_endian"}) {
    for (const char* ct : counts) {
      for (const char* it : indices) {
        TElem v{"vertex", {{"float", "x", ""}, {"float", "y", ""}, {"float", "z", ""}}, {}};
        for (int i = 0; i < 4; ++i) v.rows.push_back({{double(i)}, {double(2 * i)}, {-double(i)}});
        TElem f{"face", {{it, std::string(ct)[0] == 'u' ? "vertex_index" : "vertex_indices", ct}}, {}};
        f.rows.push_back({{3, 2, 1, 0}});
        f.rows.push_back({{0, 1, 2}});
        Mesh m = parse(build_ply(fmt, {v, f}));
        EXPECT_EQ(m.faces, (std::vector<int32_t>{3, 2, 1, 3, 1, 0, 0, 1, 2})) << fmt << " " << ct << " " << it;
        EXPECT_EQ(m.vertices[3 * 3 + 1], 6.0f);
      }
    }
  }
}

TEST(Ply, PointCloudAndCrlfHeader) {
  std::string s = "ply\r\nformat ascii 1.0\r\nelement vertex 2\r\nproperty float x\r\nproperty float y\r\n"
                  "property float z\r\nend_header\r\n1 2 3\r\n4 5 6\r\n";
  Mesh m = parse(s);
  EXPECT_EQ(m.vertices, (std::vector<float>{1, 2, 3, 4, 5, 6}));
  EXPECT_TRUE(m.faces.empty());
}

TEST(Ply, WriterRoundTrips) {
  const std::string dir = codetalker::test::temp_dir("ply_roundtrip");
  const Mesh m = sample_mesh();
  for (bool binary : {true, false}) {
    const std::string p = dir + (binary ? "/b.ply" : "/a.ply");
    write_ply(p, m, binary);
    Mesh r = read_mesh(p);
    EXPECT_EQ(r.vertices, m.vertices) << binary;
    EXPECT_EQ(r.faces, m.faces) << binary;
  }
  write_obj(dir + "/m.OBJ", m);
  Mesh r = read_mesh(dir + "/m.OBJ");
  EXPECT_EQ(r.vertices, m.vertices);
  EXPECT_EQ(r.faces, m.faces);
  write_obj_vertices(dir + "/v.obj", m.vertices.data(), 4, m.faces);
  EXPECT_EQ(read_obj(dir + "/v.obj").vertices, m.vertices);
  Mesh bad = m;
  bad.faces[4] = 4;
  EXPECT_THROW(write_ply(dir + "/bad.ply", bad), FormatError);
  EXPECT_THROW(write_obj(dir + "/bad.obj", bad), FormatError);
  EXPECT_FALSE(std::filesystem::exists(dir + "/bad.ply"));
  Mesh empty;
  write_ply(dir + "/empty.ply", empty);
  EXPECT_EQ(read_ply(dir + "/empty.ply").num_vertices(), 0);
}

TEST(Ply, RejectsHostileInput) {
  const std::string hdr = "ply\nformat binary_little_endian 1.0\nelement vertex ";
  const std::string props = "\nproperty float x\nproperty float y\nproperty float z\n";
  expect_rejected_file(hdr + "1000000000000" + props + "end_header\n" + std::string(24, '\0'), "does not fit",
                       "huge.ply");
  expect_rejected_file(hdr + "18446744073709551615" + props + "end_header\n", "does not fit", "max.ply");
  expect_rejected_file(hdr + "99999999999999999999999" + props + "end_header\n", "element <name> <count>", "ovf.ply");
  expect_rejected_file(hdr + "2" + props + "element face 1000000000\nproperty list uchar int vertex_indices\nend_header\n" +
                           std::string(100, '\0'),
                       "element 'face' count 1000000000", "hugeface.ply");
  TElem v{"vertex", {{"float", "x", ""}, {"float", "y", ""}, {"float", "z", ""}}, {{{0}, {0}, {0}}, {{1}, {1}, {1}}, {{2}, {2}, {2}}}};
  for (const char* fmt : {"ascii", "binary_little_endian"}) {
    const std::string f = std::string(fmt) + ".ply";
    expect_rejected_file(build_ply(fmt, {v, TElem{"face", {{"int", "vertex_indices", "uchar"}}, {{{0, 1, 3}}}}}),
                         "uses vertex 3 but there are only 3", "oor_" + f);
    expect_rejected_file(build_ply(fmt, {v, TElem{"face", {{"int", "vertex_indices", "uchar"}}, {{{0, -1, 2}}}}}),
                         "out of range", "neg_" + f);
    expect_rejected_file(build_ply(fmt, {v, TElem{"face", {{"int", "vertex_indices", "uchar"}}, {{{0, 1}}}}}),
                         "need at least 3", "two_" + f);
    expect_rejected_file(build_ply(fmt, {v, TElem{"face", {{"float", "vertex_indices", "uchar"}}, {{{0, 1, 2}}}}}),
                         "not an integer type", "floatidx_" + f);
    expect_rejected_file(build_ply(fmt, {v, TElem{"face", {{"int", "other", "uchar"}}, {{{0, 1, 2}}}}}),
                         "no vertex_indices", "nolist_" + f);
    expect_rejected_file(build_ply(fmt, {TElem{"vertex", {{"float", "x", ""}}, {{{1}}}}}), "lacks x, y or z",
                         "noxyz_" + f);
  }
  expect_rejected_file(build_ply("binary_big_endian", {v, TElem{"face", {{"int", "vertex_indices", "char"}}, {{{}}}}}) ,
                       "need at least 3", "zero.ply");
  expect_rejected_file("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
                       "end_header\n1 2 zz\n", "expected a number, got 'zz'", "ascii_junk.ply");
  expect_rejected_file("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty list float int y\n"
                       "end_header\n", "not an integer type", "floatcount.ply");
  expect_rejected_file("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "no end_header", "noend.ply");
  expect_rejected_file("ply\nelement vertex 0\nend_header\n", "no format", "nofmt.ply");
  expect_rejected_file("ply\nformat binary_middle_endian 1.0\nend_header\n", "unknown format", "fmt.ply");
  expect_rejected_file("plx\nformat ascii 1.0\nend_header\n", "not a PLY file", "magic.ply");
  expect_rejected_file("", "not a PLY file", "empty.ply");
  expect_rejected_file("ply\nformat ascii 1.0\nproperty float x\nend_header\n", "property before any element", "prop.ply");
  expect_rejected_file("ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n", "unknown type", "ty.ply");
  expect_rejected_file("ply\nformat ascii 1.0\nelement a 0\nelement a 0\nend_header\n", "duplicate element", "dup.ply");
  expect_rejected_file("ply\nformat ascii 1.0\nelement vertex -1\nend_header\n", "element <name> <count>", "negcount.ply");
  expect_rejected_file("ply\nformat ascii 1.0\nwhatever\nend_header\n", "unknown keyword", "kw.ply");
  expect_rejected_file("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty double x\nend_header\n",
                       "duplicate property 'x'", "dupprop.ply");
  expect_rejected_file("ply\n", "no end_header", "short.mesh.ply");
  expect_rejected_file("x", "unknown mesh format", "mesh.stl");
}

TEST(Ply, EveryTruncationIsRejectedCleanly) {
  for (const char* fmt : {"binary_little_endian", "binary_big_endian", "ascii"}) {
    const std::string s = build_ply(fmt, odd_layout());
    size_t ok = 0;
    for (size_t n = 0; n < s.size(); ++n) {
      try {
        parse(s.substr(0, n));
        ++ok;
      } catch (const FormatError&) {
      }
    }
    // Ascii may accept a prefix cut inside the last number ("1e10" -> "1e1").
    EXPECT_LE(ok, std::string(fmt) == "ascii" ? 4u : 0u) << fmt;
    try {
      parse(s.substr(0, s.size() - 10), "trunc.ply");
      if (std::string(fmt) != "ascii") ADD_FAILURE();
    } catch (const FormatError& e) {
      EXPECT_NE(std::string(e.what()).find("trunc.ply"), std::string::npos);
      EXPECT_NE(std::string(e.what()).find("truncated"), std::string::npos) << e.what();
    }
  }
}

TEST(Ply, RealFlameSample) {
  CT_REQUIRE_SHARED(p, "data/TimoBolkart+voca/template/FLAME_sample.ply");
  Mesh m = read_ply(p);
  EXPECT_EQ(m.num_vertices(), 5023);
  EXPECT_EQ(m.num_faces(), 9976);
  EXPECT_EQ(*std::max_element(m.faces.begin(), m.faces.end()), 5022);
}

TEST(Ply, RealBiwi) {
  CT_REQUIRE_SHARED(p, "data/Doubiiu+CodeTalker/BIWI/BIWI.ply");
  Mesh m = read_mesh(p);
  EXPECT_EQ(m.num_vertices(), 23370);
  EXPECT_EQ(m.num_faces(), 46068);
}

TEST(Ply, RealVocasetTemplates) {
  CT_REQUIRE_SHARED(dir, "data/tbesnier+ScanTalk/data/vocaset/templates");
  CT_REQUIRE_SHARED(flame_path, "data/TimoBolkart+voca/template/FLAME_sample.ply");
  const Mesh flame = read_ply(flame_path);
  int count = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    if (entry.path().extension() != ".ply") continue;
    // These are ascii (trimesh) FLAME-topology templates: 5023 v / 9976 f.
    const std::string head = [&] {
      std::ifstream f(entry.path());
      std::string l1, l2;
      std::getline(f, l1);
      std::getline(f, l2);
      return l2;
    }();
    EXPECT_EQ(head, "format ascii 1.0") << entry.path();
    Mesh m = read_ply(entry.path().string());
    EXPECT_EQ(m.num_vertices(), 5023) << entry.path();
    EXPECT_EQ(m.num_faces(), 9976) << entry.path();
    EXPECT_EQ(m.faces, flame.faces) << entry.path();
    ++count;
  }
  EXPECT_EQ(count, 12);
}

TEST(Ply, CrossCheckWithNumpyParse) {
  if (!have_numpy()) GTEST_SKIP() << "/usr/bin/python3 with numpy not available";
  CT_REQUIRE_SHARED(flame, "data/TimoBolkart+voca/template/FLAME_sample.ply");
  CT_REQUIRE_SHARED(biwi, "data/Doubiiu+CodeTalker/BIWI/BIWI.ply");
  const std::string dir = codetalker::test::temp_dir("ply_numpy");
  // numpy decodes the fixed binary layouts of these two files independently.
  const std::string script = R"PY(
import numpy as np, sys
out = sys.argv[1]
for tag, path, vt, ct, it in [('flame', sys.argv[2], '<f4', 'u1', '<i4'), ('biwi', sys.argv[3], '<f8', 'u1', '<u2')]:
  raw = open(path, 'rb').read()
  start = raw.index(b'end_header\n') + len(b'end_header\n')
  hdr = raw[:start].decode()
  nv = int(hdr.split('element vertex ')[1].split()[0]); nf = int(hdr.split('element face ')[1].split()[0])
  v = np.frombuffer(raw, dtype=vt, count=nv * 3, offset=start).reshape(nv, 3)
  f = np.frombuffer(raw, dtype=np.dtype([('n', ct), ('i', it, 3)]), count=nf, offset=start + v.nbytes)
  assert (f['n'] == 3).all()
  np.save(out + '/' + tag + '_v.npy', v.astype('<f4'))
  np.save(out + '/' + tag + '_f.npy', f['i'].astype('<i4'))
)PY";
  std::ofstream(dir + "/p.py") << script;
  std::string out;
  ASSERT_EQ(codetalker::test::run_command("/usr/bin/python3 " + dir + "/p.py " + dir + " " + flame + " " + biwi, &out), 0)
      << out;
  for (const auto& [tag, path] : {std::pair<std::string, std::string>{"flame", flame}, {"biwi", biwi}}) {
    Mesh m = read_ply(path);
    EXPECT_EQ(m.vertices, read_npy(dir + "/" + tag + "_v.npy").to_floats()) << tag;
    const std::vector<double> f = read_npy(dir + "/" + tag + "_f.npy").to_doubles();
    EXPECT_EQ(std::vector<int32_t>(f.begin(), f.end()), m.faces) << tag;
  }
}

TEST(Obj, ParsesFormsAndPolygons) {
  const std::string s =
      "# comment\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0 1.0\nv 1 1 0 0.5 0.5 0.5\nvt 0 1\nvn 0 0 1\n"
      "v 0 1 0  # trailing comment\n"
      "f 1 2 3\nf 1/1 2/1 3/1\nf 1//1 3//1 4//1\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -4 -3 -2\n"
      "  g group\r\nusemtl m\nv +2 -3e-1 .5\nf 5 -1 1\ns off\nl 1 2\n";
  Mesh m = read_obj_bytes(reinterpret_cast<const uint8_t*>(s.data()), s.size(), "t.obj");
  EXPECT_EQ(m.num_vertices(), 5);
  EXPECT_EQ(m.vertices[12], 2.0f);
  EXPECT_EQ(m.vertices[13], -0.3f);
  EXPECT_EQ(m.vertices[14], 0.5f);
  EXPECT_EQ(m.faces, (std::vector<int32_t>{0, 1, 2, 0, 1, 2, 0, 2, 3, 0, 1, 2, 0, 2, 3, 0, 1, 2, 4, 4, 0}));
}

TEST(Obj, RejectsBadInput) {
  expect_rejected_file("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "uses vertex 4 but there are only 3", "oor.obj");
  expect_rejected_file("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "bad face vertex '0'", "zero.obj");
  expect_rejected_file("v 0 0 0\nf -1 -2 -3\n", "before the first vertex", "rel.obj");
  expect_rejected_file("v 0 0 0\nv 1 0 0\nf 1 2\n", "need at least 3", "two.obj");
  expect_rejected_file("v 0 0\n", "expected 'v x y z'", "shortv.obj");
  expect_rejected_file("v 0 0 x\n", "line 1", "badv.obj");
  expect_rejected_file("v 0 0 0\nf a b c\n", "bad face vertex 'a'", "badf.obj");
  expect_rejected_file("v 0 0 0\nf 99999999999 1 1\n", "out of range", "big.obj");
}
