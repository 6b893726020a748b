#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "codetalker/io/array.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/npy.h"
#include "test_support.h"

using namespace codetalker::io;
using codetalker::FormatError;

namespace {

using Bytes = std::vector<uint8_t>;

// An npy file with the given version and header dictionary text (padded with
// spaces and a newline to a multiple of 64 bytes unless `pad` is false).
Bytes make_npy(int major, const std::string& dict, const Bytes& payload, bool pad = true) {
  const size_t prefix = major == 1 ? 10 : 12;
  std::string h = dict;
  if (pad) {
    size_t total = (prefix + h.size() + 1 + 63) / 64 * 64;
    h.append(total - prefix - h.size() - 1, ' ');
    h += '\n';
  }
  Bytes out = {0x93, 'N', 'U', 'M', 'P', 'Y', static_cast<uint8_t>(major), 0};
  for (size_t i = 0; i < prefix - 8; ++i) out.push_back(static_cast<uint8_t>((h.size() >> (8 * i)) & 0xff));
  out.insert(out.end(), h.begin(), h.end());
  out.insert(out.end(), payload.begin(), payload.end());
  return out;
}

template <typename T>
Bytes raw(const std::vector<T>& v, bool big_endian = false) {
  Bytes b(v.size() * sizeof(T));
  std::memcpy(b.data(), v.data(), b.size());
  if (big_endian)
    for (size_t i = 0; i < v.size(); ++i) std::reverse(b.begin() + i * sizeof(T), b.begin() + (i + 1) * sizeof(T));
  return b;
}

std::string save(const std::string& dir, const std::string& name, const Bytes& b) {
  const std::string p = dir + "/" + name;
  write_file_atomic(p, b.data(), b.size());
  return p;
}

// Expects reading `bytes` (as a file) to fail with a FormatError naming the
// file and containing `needle`.
void expect_rejected(const Bytes& bytes, const std::string& needle, const std::string& tag) {
  const std::string dir = codetalker::test::temp_dir("npy_reject");
  const std::string p = save(dir, tag + ".npy", bytes);
  for (int mode = 0; mode < 2; ++mode) {
    try {
      if (mode == 0) read_npy(p);
      else map_npy(p);
      ADD_FAILURE() << tag << ": accepted, expected an error containing '" << needle << "'";
    } catch (const FormatError& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(p), std::string::npos) << tag << ": message lacks path: " << msg;
      EXPECT_NE(msg.find(needle), std::string::npos) << tag << ": message lacks '" << needle << "': " << msg;
    }
  }
}

const std::string kDict2f4 = "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }";

bool have_numpy() {
  static const bool ok = codetalker::test::run_command("/usr/bin/python3 -c 'import numpy' >/dev/null") == 0;
  return ok;
}

}  // namespace

TEST(Npy, RoundTripEveryDtype) {
  const std::string dir = codetalker::test::temp_dir("npy_roundtrip");
  const DType types[] = {DType::Bool, DType::U8,  DType::I8,  DType::U16, DType::I16, DType::U32,
                         DType::I32,  DType::U64, DType::I64, DType::F16, DType::F32, DType::F64};
  const std::vector<std::vector<int64_t>> shapes = {{2, 3}, {6}, {}, {0, 3}, {1, 2, 3}};
  for (DType t : types) {
    for (const auto& shape : shapes) {
      int64_t n = 1;
      for (int64_t d : shape) n *= d;
      std::vector<double> v;
      for (int64_t i = 0; i < n; ++i) v.push_back(t == DType::Bool ? static_cast<double>(i % 2) : (i * 7 % 11) + 1);
      Array a = Array::from_doubles(v, shape, t);
      const std::string p = dir + "/" + dtype_name(t) + "_" + std::to_string(shape.size()) + ".npy";
      write_npy(p, a);
      for (int mode = 0; mode < 2; ++mode) {
        Array b = mode ? map_npy(p) : read_npy(p);
        EXPECT_EQ(b.dtype, t) << p;
        EXPECT_EQ(b.shape, shape) << p;
        EXPECT_TRUE(b.is_contiguous());
        EXPECT_EQ(b.to_doubles(), v) << p << " mode " << mode;
      }
      const Bytes bytes = npy_bytes(a);
      EXPECT_EQ(read_file(p), bytes);
      EXPECT_EQ(bytes.size() % 64, static_cast<size_t>(a.nbytes() % 64)) << "header must pad to 64";
      EXPECT_EQ(read_npy_bytes(bytes.data(), bytes.size(), "mem").to_doubles(), v);
    }
  }
}

TEST(Npy, WritesNonContiguousAndBoolNormalised) {
  Array a = Array::from_doubles({0, 1, 2, 3, 4, 5}, {2, 3}, DType::I32);
  Array t = a;  // transpose view
  t.shape = {3, 2};
  t.strides = {1, 3};
  const Bytes b = npy_bytes(t);
  Array r = read_npy_bytes(b.data(), b.size(), "mem");
  EXPECT_EQ(r.shape, (std::vector<int64_t>{3, 2}));
  EXPECT_EQ(r.to_doubles(), (std::vector<double>{0, 3, 1, 4, 2, 5}));

  Array bad = Array::zeros(DType::Bool, {3});
  bad.mutable_bytes()[1] = 7;
  const Bytes bb = npy_bytes(bad);
  EXPECT_EQ(bb[bb.size() - 2], 1);
}

TEST(Npy, RefusesBfloat16) {
  Array a = Array::zeros(DType::BF16, {2});
  EXPECT_THROW(npy_bytes(a), codetalker::Error);
}

TEST(Npy, LargeHeaderUsesVersion2) {
  Bytes small = npy_bytes(Array::zeros(DType::F32, std::vector<int64_t>(40, 1)));
  EXPECT_EQ(small[6], 1);
  // Only absurd shapes need > 65535 header bytes; the writer switches to 2.0
  // (the reader caps dimensions at 64, so it refuses to read this one back).
  Bytes big = npy_bytes(Array::zeros(DType::F32, std::vector<int64_t>(30000, 1)));
  EXPECT_EQ(big[6], 2);
  EXPECT_EQ((big.size() - 4) % 64, 0u);
  EXPECT_THROW(read_npy_bytes(big.data(), big.size(), "big"), FormatError);
  Bytes v2 = make_npy(2, kDict2f4, raw<float>({1.5f, -2.0f}));
  EXPECT_EQ(read_npy_bytes(v2.data(), v2.size(), "v2").to_doubles(), (std::vector<double>{1.5, -2.0}));
}

TEST(Npy, HandBuiltVersions) {
  for (int major : {1, 2, 3}) {
    Bytes b = make_npy(major, kDict2f4, raw<float>({1.0f, 2.5f}));
    Array a = read_npy_bytes(b.data(), b.size(), "v");
    EXPECT_EQ(a.dtype, DType::F32);
    EXPECT_EQ(a.shape, std::vector<int64_t>{2});
    EXPECT_EQ(a.to_doubles(), (std::vector<double>{1.0, 2.5}));
  }
  // Unpadded header, no trailing newline: still a valid literal.
  Bytes b = make_npy(1, "{'descr':'<i2','fortran_order':False,'shape':(3,)}", raw<int16_t>({-1, 2, 3}), false);
  EXPECT_EQ(read_npy_bytes(b.data(), b.size(), "u").to_doubles(), (std::vector<double>{-1, 2, 3}));
}

TEST(Npy, HeaderSyntaxVariants) {
  const Bytes p6 = raw<int32_t>({1, 2, 3, 4, 5, 6});
  const char* dicts[] = {
      "{'shape': (2, 3), 'fortran_order': False, 'descr': '<i4'}",
      "{\"descr\": \"<i4\", \"fortran_order\": False, \"shape\": (2, 3,),}",
      "{ 'fortran_order' : False ,\n 'descr' : '<i4' , 'shape' : ( 2 , 3 ) , }",
      "{'descr': '<i4', 'fortran_order': False, 'shape': (2L, 3L), }",  // Python 2 longs
      "{'descr': u'<i4', 'fortran_order': False, 'shape': ((2), 3)}",
  };
  for (const char* d : dicts) {
    Bytes b = make_npy(1, d, p6);
    Array a = read_npy_bytes(b.data(), b.size(), "syntax");
    EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 3})) << d;
    EXPECT_EQ(a.to_doubles(), (std::vector<double>{1, 2, 3, 4, 5, 6})) << d;
  }
}

TEST(Npy, BigEndianIsSwapped) {
  Bytes b = make_npy(1, "{'descr': '>i4', 'fortran_order': False, 'shape': (3,), }", raw<int32_t>({1, -2, 300000}, true));
  EXPECT_EQ(read_npy_bytes(b.data(), b.size(), "be").to_doubles(), (std::vector<double>{1, -2, 300000}));
  b = make_npy(1, "{'descr': '>f8', 'fortran_order': False, 'shape': (2,), }", raw<double>({3.25, -1e300}, true));
  EXPECT_EQ(read_npy_bytes(b.data(), b.size(), "be").to_doubles(), (std::vector<double>{3.25, -1e300}));
  b = make_npy(1, "{'descr': '>f2', 'fortran_order': False, 'shape': (2,), }", raw<uint16_t>({0x3c00, 0xc000}, true));
  EXPECT_EQ(read_npy_bytes(b.data(), b.size(), "be").to_doubles(), (std::vector<double>{1.0, -2.0}));
  b = make_npy(1, "{'descr': '>u8', 'fortran_order': False, 'shape': (1,), }", raw<uint64_t>({1ull << 40}, true));
  Array a = read_npy_bytes(b.data(), b.size(), "be");
  EXPECT_EQ(a.ptr<uint64_t>()[0], 1ull << 40);
  // '|' and '=' on multi-byte types mean native order.
  b = make_npy(1, "{'descr': '=u2', 'fortran_order': False, 'shape': (2,), }", raw<uint16_t>({7, 65535}));
  EXPECT_EQ(read_npy_bytes(b.data(), b.size(), "n").to_doubles(), (std::vector<double>{7, 65535}));
  // Big-endian through map_npy takes the copying path.
  const std::string dir = codetalker::test::temp_dir("npy_be");
  const std::string p = save(dir, "be.npy", make_npy(1, "{'descr': '>i2', 'fortran_order': False, 'shape': (2,), }",
                                                      raw<int16_t>({258, -3}, true)));
  EXPECT_EQ(map_npy(p).to_doubles(), (std::vector<double>{258, -3}));
}

TEST(Npy, FortranOrderConvertedToC) {
  // C-order values 0..5 in a (2,3) array, stored column-major: 0 3 1 4 2 5.
  Bytes b = make_npy(1, "{'descr': '<i4', 'fortran_order': True, 'shape': (2, 3), }", raw<int32_t>({0, 3, 1, 4, 2, 5}));
  Array a = read_npy_bytes(b.data(), b.size(), "f");
  EXPECT_TRUE(a.is_contiguous());
  EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(a.to_doubles(), (std::vector<double>{0, 1, 2, 3, 4, 5}));
  // 3-D (2,2,2), big-endian Fortran: element (i,j,k) at i + 2j + 4k.
  std::vector<int16_t> f(8);
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 2; ++j)
      for (int k = 0; k < 2; ++k) f[i + 2 * j + 4 * k] = static_cast<int16_t>(i * 4 + j * 2 + k);
  b = make_npy(1, "{'descr': '>i2', 'fortran_order': True, 'shape': (2, 2, 2), }", raw<int16_t>(f, true));
  const std::string dir = codetalker::test::temp_dir("npy_fortran");
  const std::string p = save(dir, "f3.npy", b);
  for (const Array& r : {read_npy(p), map_npy(p)}) {
    EXPECT_TRUE(r.is_contiguous());
    EXPECT_EQ(r.to_doubles(), (std::vector<double>{0, 1, 2, 3, 4, 5, 6, 7}));
  }
}

TEST(Npy, ScalarsAndEmptyArrays) {
  Bytes b = make_npy(1, "{'descr': '<f8', 'fortran_order': False, 'shape': (), }", raw<double>({42.5}));
  Array a = read_npy_bytes(b.data(), b.size(), "s");
  EXPECT_EQ(a.ndim(), 0);
  EXPECT_EQ(a.numel(), 1);
  EXPECT_EQ(a.at(0), 42.5);
  for (const char* shape : {"(0,)", "(3, 0)", "(0, 4611686018427387904)"}) {
    b = make_npy(1, std::string("{'descr': '<f4', 'fortran_order': True, 'shape': ") + shape + ", }", {});
    a = read_npy_bytes(b.data(), b.size(), "e");
    EXPECT_EQ(a.numel(), 0) << shape;
  }
  b = make_npy(3, "{'descr': '|b1', 'fortran_order': False, 'shape': (4,), }", {0, 1, 2, 0});
  a = read_npy_bytes(b.data(), b.size(), "b");
  EXPECT_EQ(a.dtype, DType::Bool);
  EXPECT_EQ(a.bytes()[2], 1) << "bool bytes are normalised to 0/1";
}

TEST(Npy, RejectsMalformedInput) {
  const Bytes good = make_npy(1, kDict2f4, raw<float>({1, 2}));
  expect_rejected(Bytes(good.begin(), good.end() - 1), "needs 8 bytes but the file has 7", "truncated_data");
  expect_rejected(Bytes(good.begin(), good.begin() + 5), "too short", "tiny");
  expect_rejected(Bytes(good.begin(), good.begin() + 40), "header length", "truncated_header");
  Bytes bad_magic = good;
  bad_magic[1] = 'X';
  expect_rejected(bad_magic, "bad magic", "magic");
  Bytes v4 = good;
  v4[6] = 4;
  expect_rejected(v4, "version 4.0", "version");
  expect_rejected(make_npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296), }", {}),
                  "too large", "oversized");
  expect_rejected(make_npy(1, "{'descr': '<f8', 'fortran_order': False, 'shape': (4611686018427387904,), }", {}),
                  "too large", "bytes_overflow");
  expect_rejected(make_npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000, 1000), }", {}),
                  "needs 4000000000000 bytes", "huge_shape");
  expect_rejected(make_npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999999999999,), }", {}),
                  "integer too large", "int_overflow");
  expect_rejected(make_npy(1, "{'descr': '<U10', 'fortran_order': False, 'shape': (2,), }", Bytes(80)), "'<U10'", "unicode");
  expect_rejected(make_npy(1, "{'descr': '|O', 'fortran_order': False, 'shape': (2,), }", Bytes(16)), "'|O'", "object");
  expect_rejected(make_npy(1, "{'descr': [('a', '<i4')], 'fortran_order': False, 'shape': (2,), }", Bytes(8)),
                  "structured", "structured");
  expect_rejected(make_npy(1, "{'descr': '<c8', 'fortran_order': False, 'shape': (1,), }", Bytes(8)), "'<c8'", "complex");
  expect_rejected(make_npy(1, "{'descr': '<f4', 'shape': (2,), }", raw<float>({1, 2})), "needs keys", "missing_key");
  expect_rejected(make_npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), 'x': 1}", raw<float>({1, 2})),
                  "unexpected key 'x'", "extra_key");
  expect_rejected(make_npy(1, "{'descr': '<f4', 'descr': '<f4', 'fortran_order': False, 'shape': (2,)}", raw<float>({1, 2})),
                  "duplicate key", "dup_key");
  expect_rejected(make_npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (-2,), }", raw<float>({1, 2})),
                  "invalid dimension", "negative");
  expect_rejected(make_npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2), }", raw<float>({1, 2})),
                  "not a tuple", "shape_int");
  expect_rejected(make_npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': [2], }", raw<float>({1, 2})),
                  "not a tuple", "shape_list");
  expect_rejected(make_npy(1, "{'descr': '<f4', 'fortran_order': 0, 'shape': (2,), }", raw<float>({1, 2})),
                  "fortran_order", "fortran_int");
  expect_rejected(make_npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2.0,), }", raw<float>({1, 2})),
                  "number literal", "float_dim");
  expect_rejected(make_npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), } junk", raw<float>({1, 2})),
                  "after the header", "junk");
  expect_rejected(make_npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2,", raw<float>({1, 2})),
                  "bad npy header", "unterminated");
  expect_rejected(make_npy(1, "{'descr': '<f4, 'fortran_order': False}", {}), "bad npy header", "unterminated_str");
  expect_rejected(make_npy(1, std::string(100, '(') + std::string(100, ')'), {}), "nesting too deep", "deep");
  expect_rejected(make_npy(1, "[1, 2]", {}), "not a dictionary", "not_dict");
  expect_rejected(Bytes(), "too short", "empty");
}

TEST(Npy, EveryPrefixOfAValidFileIsRejectedCleanly) {
  const Bytes good = make_npy(1, "{'descr': '>f8', 'fortran_order': True, 'shape': (2, 2), }", raw<double>({1, 2, 3, 4}, true));
  for (size_t n = 0; n < good.size(); ++n) {
    EXPECT_THROW(read_npy_bytes(good.data(), n, "prefix"), FormatError) << n;
  }
  EXPECT_NO_THROW(read_npy_bytes(good.data(), good.size(), "full"));
}

TEST(Npy, MissingFileNamesPath) {
  try {
    read_npy("/nonexistent/dir/x.npy");
    FAIL();
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/dir/x.npy"), std::string::npos);
  }
}

TEST(Npy, RealUpperMask) {
  CT_REQUIRE_SHARED(p, "data/tbesnier+ScanTalk/data/vocaset/masks/upper_mask.npy");
  // numpy reports: int64, shape (2511,), C order, values 16..5022, sum 7963422.
  Array a = read_npy(p);
  EXPECT_EQ(a.dtype, DType::I64);
  EXPECT_EQ(a.shape, std::vector<int64_t>{2511});
  const int64_t* v = a.ptr<int64_t>();
  EXPECT_EQ(v[0], 16);
  EXPECT_EQ(v[3], 27);
  EXPECT_EQ(v[2510], 5022);
  int64_t sum = 0;
  for (int64_t i = 0; i < a.numel(); ++i) sum += v[i];
  EXPECT_EQ(sum, 7963422);
  Array m = map_npy(p);
  EXPECT_EQ(m.dtype, a.dtype);
  EXPECT_EQ(m.shape, a.shape);
  ASSERT_EQ(m.nbytes(), a.nbytes());
  EXPECT_EQ(std::memcmp(m.bytes(), a.bytes(), a.nbytes()), 0);
  EXPECT_EQ(m.to_doubles(), a.to_doubles());
}

TEST(Npy, CrossCheckNumpySaves) {
  if (!have_numpy()) GTEST_SKIP() << "/usr/bin/python3 with numpy not available";
  const std::string dir = codetalker::test::temp_dir("npy_numpy");
  // numpy writes each array and a manifest line: name dtype ndim dims... values...
  const std::string script = R"PY(
import numpy as np, sys
d = sys.argv[1]
arrs = {
 'f32': np.arange(12, dtype='<f4').reshape(3, 4) / 3,
 'f64be': np.linspace(-1, 1, 7).astype('>f8'),
 'f16': np.array([0.5, -2, 65504, 1e-7], dtype='<f2'),
 'f16be': np.array([[1.5, 3]], dtype='>f2'),
 'i16fortran': np.asfortranarray(np.arange(12, dtype='<i2').reshape(3, 4) - 5),
 'i32be_fortran3d': np.asfortranarray((np.arange(24) * 1000 - 7000).astype('>i4').reshape(2, 3, 4)),
 'u16be': np.array([1, 258, 65535], dtype='>u2'),
 'u64': np.array([0, 1 << 40, 12345], dtype='<u8'),
 'i64be': np.array([-(1 << 40), 3], dtype='>i8'),
 'u32': np.array([4000000000, 7], dtype='<u4'),
 'i8': np.array([-128, 0, 127], dtype='i1'),
 'u8': np.arange(5, dtype='u1'),
 'bool': np.array([[True, False], [False, True]]),
 'scalar': np.array(2.75),
 'empty': np.zeros((0, 5), dtype='<f4'),
}
with open(d + '/manifest.txt', 'w') as m:
  for k, a in arrs.items():
    np.save(d + '/' + k + '.npy', a)
    m.write(' '.join([k, str(a.ndim)] + [str(s) for s in a.shape] + [repr(float(x)) for x in a.ravel(order='C')]) + '\n')
for v in [(1, 0), (2, 0), (3, 0)]:
  with open(d + '/ver%d.npy' % v[0], 'wb') as f:
    np.lib.format.write_array(f, np.arange(6, dtype='<i4').reshape(2, 3), version=v)
)PY";
  std::ofstream(dir + "/gen.py") << script;
  std::string out;
  ASSERT_EQ(codetalker::test::run_command("/usr/bin/python3 " + dir + "/gen.py " + dir, &out), 0) << out;
  std::ifstream man(dir + "/manifest.txt");
  std::string line;
  int count = 0;
  while (std::getline(man, line)) {
    std::istringstream is(line);
    std::string name;
    int ndim;
    is >> name >> ndim;
    std::vector<int64_t> shape(ndim);
    for (auto& s : shape) is >> s;
    std::vector<double> values;
    double x;
    while (is >> x) values.push_back(x);
    for (int mode = 0; mode < 2; ++mode) {
      const std::string p = dir + "/" + name + ".npy";
      Array a = mode ? map_npy(p) : read_npy(p);
      EXPECT_EQ(a.shape, shape) << name;
      EXPECT_EQ(a.to_doubles(), values) << name << " mode " << mode;
    }
    ++count;
  }
  EXPECT_EQ(count, 15);
  for (int v = 1; v <= 3; ++v) {
    Array a = read_npy(dir + "/ver" + std::to_string(v) + ".npy");
    EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 3}));
    EXPECT_EQ(a.to_doubles(), (std::vector<double>{0, 1, 2, 3, 4, 5})) << "version " << v;
  }
  EXPECT_EQ(read_npy(dir + "/u64.npy").ptr<uint64_t>()[1], 1ull << 40);
  EXPECT_EQ(read_npy(dir + "/f16.npy").dtype, DType::F16);
  EXPECT_EQ(read_npy(dir + "/bool.npy").dtype, DType::Bool);
}

TEST(Npy, NumpyLoadsOurFiles) {
  if (!have_numpy()) GTEST_SKIP() << "/usr/bin/python3 with numpy not available";
  const std::string dir = codetalker::test::temp_dir("npy_numpy_load");
  write_npy(dir + "/f32.npy", Array::from_doubles({0.25, -1, 3, 4, 5, 6}, {2, 3}, DType::F32));
  write_npy(dir + "/i64.npy", Array::from_doubles({-5, 1099511627776}, {2}, DType::I64));
  write_npy(dir + "/f16.npy", Array::from_doubles({1.5, 2}, {1, 2}, DType::F16));
  write_npy(dir + "/u16.npy", Array::from_doubles({65535}, {}, DType::U16));
  write_npy(dir + "/b.npy", Array::from_doubles({1, 0, 1}, {3}, DType::Bool));
  write_npy(dir + "/e.npy", Array::zeros(DType::I8, {0, 2}));
  const std::string script = R"PY(
import numpy as np, sys
d = sys.argv[1]
for k in ['f32', 'i64', 'f16', 'u16', 'b', 'e']:
  a = np.load(d + '/' + k + '.npy', allow_pickle=False)
  print(k, a.dtype.str, a.shape, a.ravel().tolist())
)PY";
  std::ofstream(dir + "/load.py") << script;
  std::string out;
  ASSERT_EQ(codetalker::test::run_command("/usr/bin/python3 " + dir + "/load.py " + dir, &out), 0) << out;
  EXPECT_EQ(out,
            "f32 <f4 (2, 3) [0.25, -1.0, 3.0, 4.0, 5.0, 6.0]\n"
            "i64 <i8 (2,) [-5, 1099511627776]\n"
            "f16 <f2 (1, 2) [1.5, 2.0]\n"
            "u16 <u2 () [65535]\n"
            "b |b1 (3,) [True, False, True]\n"
            "e |i1 (0, 2) []\n");
}

// Whether `p` lies inside a memory mapping of the file `path` (Linux /proc).
static bool address_maps_file(const void* p, const std::string& path) {
  std::ifstream maps("/proc/self/maps");
  std::string line;
  const auto a = reinterpret_cast<uintptr_t>(p);
  while (std::getline(maps, line)) {
    if (line.size() < path.size() || line.compare(line.size() - path.size(), path.size(), path) != 0) continue;
    uintptr_t lo = 0, hi = 0;
    if (std::sscanf(line.c_str(), "%lx-%lx", &lo, &hi) == 2 && a >= lo && a < hi) return true;
  }
  return false;
}

TEST(Npy, MapIsZeroCopyForLittleEndianCOrder) {
  if (!std::ifstream("/proc/self/maps")) GTEST_SKIP() << "/proc/self/maps not available";
  const std::string dir = codetalker::test::temp_dir("npy_map");
  std::vector<double> v(10000);
  for (size_t i = 0; i < v.size(); ++i) v[i] = static_cast<double>(i) * 0.5;
  const std::string p = std::filesystem::canonical(dir).string() + "/big.npy";
  write_npy(p, Array::from_doubles(v, {100, 100}, DType::F32));
  Array m = map_npy(p);
  EXPECT_TRUE(address_maps_file(m.bytes(), p)) << "map_npy copied the data";
  EXPECT_EQ(m.to_doubles(), v);
  Array r = read_npy(p);
  EXPECT_FALSE(address_maps_file(r.bytes(), p)) << "read_npy should own its data";
  // Big-endian data cannot be used in place.
  const std::string pb = std::filesystem::canonical(dir).string() + "/be.npy";
  save(dir, "be.npy", make_npy(1, "{'descr': '>f4', 'fortran_order': False, 'shape': (2,), }", raw<float>({1, 2}, true)));
  Array b = map_npy(pb);
  EXPECT_FALSE(address_maps_file(b.bytes(), pb));
  EXPECT_EQ(b.to_doubles(), (std::vector<double>{1, 2}));
}
