#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/pickle.h"
#include "test_support.h"

using namespace codetalker;
using namespace codetalker::io;
namespace pk = codetalker::io::pickle;

namespace {

// A minimal .npy reader for the fixtures (little-endian f4/f8/i8, C order).
Array read_npy_local(const std::string& path) {
  std::vector<uint8_t> b = read_file(path);
  EXPECT_GE(b.size(), 10u);
  EXPECT_EQ(std::memcmp(b.data(), "\x93NUMPY", 6), 0);
  size_t hlen, hstart;
  if (b[6] == 1) { hlen = b[8] | (b[9] << 8); hstart = 10; }
  else { hlen = b[8] | (b[9] << 8) | (size_t(b[10]) << 16) | (size_t(b[11]) << 24); hstart = 12; }
  std::string h(reinterpret_cast<const char*>(b.data() + hstart), hlen);
  DType t = h.find("<f4") != std::string::npos ? DType::F32
            : h.find("<f8") != std::string::npos ? DType::F64 : DType::I64;
  EXPECT_EQ(h.find("'fortran_order': False") != std::string::npos, true);
  size_t s0 = h.find('(', h.find("shape")), s1 = h.find(')', s0);
  std::vector<int64_t> shape;
  std::string dims = h.substr(s0 + 1, s1 - s0 - 1);
  for (size_t i = 0; i < dims.size();) {
    while (i < dims.size() && (dims[i] == ' ' || dims[i] == ',')) ++i;
    if (i >= dims.size()) break;
    shape.push_back(std::stoll(dims.substr(i)));
    while (i < dims.size() && dims[i] != ',') ++i;
  }
  Array a = Array::zeros(t, shape);
  EXPECT_EQ(b.size() - hstart - hlen, a.nbytes());
  std::memcpy(a.mutable_bytes(), b.data() + hstart + hlen, a.nbytes());
  return a;
}

std::string python() { return "/usr/bin/python3"; }

// A string literal that may hold NUL bytes.
#define BIN(lit) std::string(lit, sizeof(lit) - 1)

pk::ValuePtr loads_str(const std::string& s, const pk::LoadOptions& o = {}) {
  return pk::loads(reinterpret_cast<const uint8_t*>(s.data()), s.size(), "<test>", o);
}

void expect_format_error(const std::string& s, const std::string& needle) {
  try {
    loads_str(s);
    ADD_FAILURE() << "no error; expected one mentioning " << needle;
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

}  // namespace

TEST(Pickle, FixturesAllProtocols) {
  for (const char* v : {"p0", "p2", "p4", "p5", "py2style"}) {
    std::string rel = std::string("data/fixtures/templates_small_") + v + ".pkl";
    CT_REQUIRE_SHARED(path, rel);
    auto d = pk::load_array_dict(path);
    ASSERT_EQ(d.size(), 3u) << v;
    for (const char* key : {"FaceTalk_170728_03272_TA", "FaceTalk_170904_00128_TA", "M1"}) {
      CT_REQUIRE_SHARED(npy, std::string("data/fixtures/expected_") + key + ".npy");
      Array want = read_npy_local(npy);
      ASSERT_TRUE(d.count(key)) << v << " " << key;
      const Array& got = d.at(key);
      EXPECT_EQ(got.dtype, want.dtype) << v << " " << key;
      EXPECT_EQ(got.shape, want.shape) << v << " " << key;
      EXPECT_EQ(got.to_doubles(), want.to_doubles()) << v << " " << key;
    }
  }
}

TEST(Pickle, FlameMasksProtocol0) {
  CT_REQUIRE_SHARED(path, "data/psyai-net+SelfTalk_release/vocaset/FLAME_masks.pkl");
  auto d = pk::load_array_dict(path);
  ASSERT_EQ(d.size(), 14u);
  const std::pair<const char*, int64_t> want[] = {
      {"eye_region", 751}, {"neck", 253}, {"left_eyeball", 546}, {"right_eyeball", 546},
      {"right_ear", 588}, {"right_eye_region", 287}, {"forehead", 133}, {"lips", 254},
      {"nose", 379}, {"scalp", 489}, {"boundary", 114}, {"face", 1787}, {"left_ear", 588},
      {"left_eye_region", 287}};
  for (auto& w : want) {
    ASSERT_TRUE(d.count(w.first)) << w.first;
    EXPECT_EQ(d.at(w.first).dtype, DType::I64);
    EXPECT_EQ(d.at(w.first).shape, std::vector<int64_t>{w.second}) << w.first;
  }
  // First lips indices are small non-negative vertex ids.
  EXPECT_GE(d.at("lips").at(0), 0);
  EXPECT_LT(d.at("face").at(1786), 5023);
  if (!test::have_python_torch()) GTEST_SKIP() << "no /usr/bin/python3 numpy for the value cross-check";
  std::string out;
  ASSERT_EQ(test::run_command(python() + " -c \"import pickle; d=pickle.load(open('" + path +
                                  "','rb'),encoding='latin1'); print(int(d['lips'].sum()), int(d['face'].sum()))\"",
                              &out), 0) << out;
  double lips = 0, face = 0;
  for (double x : d.at("lips").to_doubles()) lips += x;
  for (double x : d.at("face").to_doubles()) face += x;
  EXPECT_EQ(out, std::to_string(static_cast<int64_t>(lips)) + " " + std::to_string(static_cast<int64_t>(face)) + "\n");
}

TEST(Pickle, BiwiTemplatesProtocol5) {
  CT_REQUIRE_SHARED(path, "data/FarzanehJafari1987+JambaTalk/BIWI/templates.pkl");
  auto d = pk::load_array_dict(path);
  ASSERT_EQ(d.size(), 14u);
  for (const char* k : {"F1", "F8", "M1", "M6"}) {
    ASSERT_TRUE(d.count(k)) << k;
    EXPECT_EQ(d.at(k).dtype, DType::F32);
    EXPECT_EQ(d.at(k).shape, (std::vector<int64_t>{3895, 3}));
  }
  if (!test::have_python_torch()) GTEST_SKIP() << "no /usr/bin/python3 numpy for the value cross-check";
  std::string out;
  ASSERT_EQ(test::run_command(python() + " -c \"import pickle; d=pickle.load(open('" + path +
                                  "','rb')); print('%.6f' % d['M3'].astype('float64').sum())\"", &out), 0) << out;
  double s = 0;
  for (double x : d.at("M3").to_doubles()) s += x;
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6f\n", s);
  EXPECT_EQ(out, buf);
}

TEST(Pickle, ScalarsAndContainers) {
  // Protocol 2 by hand: {'a': [1, -2, 3.5, True, None], (1, 'x'): 'ü', 'big': 2**40}
  std::string p = BIN("\x80\x02}q\x00(X\x01\x00\x00\x00" "a]q\x01(K\x01J\xfe\xff\xff\xffG@\x0c\x00\x00\x00\x00\x00\x00\x88Ne"
                      "K\x01X\x01\x00\x00\x00" "x\x86X\x02\x00\x00\x00\xc3\xbc"
                      "X\x03\x00\x00\x00" "big\x8a\x06\x00\x00\x00\x00\x00\x01u.");
  auto v = loads_str(p);
  ASSERT_EQ(v->kind, pk::Kind::Dict);
  ASSERT_EQ(v->entries.size(), 3u);
  const pk::Value* a = v->get("a");
  ASSERT_TRUE(a);
  ASSERT_EQ(a->items.size(), 5u);
  EXPECT_EQ(a->items[0]->i, 1);
  EXPECT_EQ(a->items[1]->i, -2);
  EXPECT_DOUBLE_EQ(a->items[2]->f, 3.5);
  EXPECT_TRUE(a->items[3]->b);
  EXPECT_EQ(a->items[4]->kind, pk::Kind::None);
  EXPECT_EQ(v->entries[1].first->kind, pk::Kind::Tuple);
  EXPECT_EQ(v->entries[1].second->text, "\xc3\xbc");
  EXPECT_EQ(v->get("big")->i, int64_t(1) << 40);
  // Protocol 0 text forms.
  auto w = loads_str("(lp0\nI5\naL-12345678901L\naF2.25\naS'a\\x41\\n'\naI01\na.");
  ASSERT_EQ(w->items.size(), 5u);
  EXPECT_EQ(w->items[0]->i, 5);
  EXPECT_EQ(w->items[1]->i, -12345678901LL);
  EXPECT_DOUBLE_EQ(w->items[2]->f, 2.25);
  EXPECT_EQ(w->items[3]->text, "aA\n");
  EXPECT_EQ(w->items[4]->kind, pk::Kind::Bool);
}

TEST(Pickle, RejectsDisallowedGlobalWithoutRunningIt) {
  std::string marker = test::temp_dir("pickle_evil") + "/pwned";
  std::remove(marker.c_str());
  std::string p0 = "cos\nsystem\n(S'touch " + marker + "'\ntR.";
  expect_format_error(p0, "os.system");
  std::string p4 = "\x80\x04\x8c\x05posix\x8c\x06system\x93\x8c\x04true\x85R.";
  expect_format_error(p4, "posix.system");
  expect_format_error("c__builtin__\neval\n(S'1'\ntR.", "builtins.eval");
  std::ifstream f(marker);
  EXPECT_FALSE(f.good());
  // The caller may allow a global as an inert placeholder.
  pk::LoadOptions o;
  o.allowed_globals.insert("argparse.Namespace");
  auto v = loads_str(BIN("\x80\x02" "cargparse\nNamespace\n)R}X\x02\x00\x00\x00" "lrG?\xa0\x00\x00\x00\x00\x00\x00sb."), o);
  EXPECT_EQ(v->kind, pk::Kind::Object);
  EXPECT_EQ(v->text, "argparse.Namespace");
  ASSERT_TRUE(v->state);
  EXPECT_DOUBLE_EQ(v->state->get("lr")->f, 1.0 / 32);
}

TEST(Pickle, HostileStreams) {
  expect_format_error("", "no STOP");
  expect_format_error("\x80\x02K", "truncated");
  expect_format_error("\x80\x02X\xff\xff\xff\x7f", "exceeds");
  expect_format_error("\x80\x04\x8e\xff\xff\xff\xff\xff\xff\xff\xff", "exceeds");
  expect_format_error("\x80\x02h\x07.", "memo index 7");
  expect_format_error(BIN("\x80\x02N\x8a\x09\x00\x00\x00\x00\x00\x00\x00\x00\x01."), "too large");
  expect_format_error("\x80\x02.", "underflow");
  expect_format_error("\x80\x02t.", "MARK");
  expect_format_error("\x80\x02\x82\x01.", "EXT");
  expect_format_error("\x80\x02K\x01Q.", "persistent");
  expect_format_error("\x80\x02\xff", "unknown opcode");
  expect_format_error("\x80\x09N.", "protocol 9");
  // A list holding itself.
  expect_format_error(BIN("\x80\x02]q\x00h\x00" "a."), "recursive");
  // Unhashable key.
  expect_format_error("\x80\x02}]K\x01s.", "unhashable");
  // Deep nesting: 100000 nested lists.
  std::string deep = "\x80\x02";
  for (int i = 0; i < 100000; ++i) deep += "]";
  for (int i = 0; i < 99999; ++i) deep += "a";
  deep += ".";
  expect_format_error(deep, "nesting deeper");
  // Array with wrong byte count.
  std::string bad = BIN("\x80\x02" "cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\nK\x00\x85U\x01" "b\x87R"
                        "(K\x01K\x02\x85" "cnumpy\ndtype\nX\x02\x00\x00\x00" "f4\x89\x88\x87R(K\x03X\x01\x00\x00\x00<NNNJ\xff\xff\xff\xff"
                        "J\xff\xff\xff\xffK\x00tb\x89U\x04" "abcdtb.");
  expect_format_error(bad, "4 data bytes for 2 elements");
}

TEST(Pickle, DictKeySemanticsAndCost) {
  // {1: 'a', True: 'b', 1.0: 'c', (1, 'x'): 'd', (1, 'x'): 'e'} -> two keys, as in Python.
  auto v = loads_str(BIN("\x80\x02}(K\x01X\x01\x00\x00\x00" "a\x88X\x01\x00\x00\x00" "bG?\xf0\x00\x00\x00\x00\x00\x00X\x01\x00\x00\x00"
                         "cK\x01X\x01\x00\x00\x00x\x86X\x01\x00\x00\x00" "dK\x01X\x01\x00\x00\x00x\x86X\x01\x00\x00\x00" "eu."));
  ASSERT_EQ(v->entries.size(), 2u);
  EXPECT_EQ(v->entries[0].second->text, "c");
  EXPECT_EQ(v->entries[1].second->text, "e");
  // A 1 MB key reused through the memo in 200000 dicts must stay cheap.
  std::string p = "\x80\x02X";
  uint32_t n = 1 << 20;
  for (int i = 0; i < 4; ++i) p += static_cast<char>((n >> (8 * i)) & 0xFF);
  p += std::string(n, 'k');
  p += "q\x01]q\x02(";
  for (int i = 0; i < 200000; ++i) p += "}h\x01Ns";
  p += "e.";
  auto t0 = std::chrono::steady_clock::now();
  auto w = loads_str(p);
  double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(w->kind, pk::Kind::List);
  ASSERT_EQ(w->items.size(), 200000u);
  EXPECT_LT(secs, 5.0);
}

TEST(Pickle, WriterRoundTripOwnReader) {
  auto d = pk::Value::dict(true);
  d->set("n", pk::Value::none());
  d->set("i", pk::Value::integer(-(int64_t(1) << 40)));
  d->set("f", pk::Value::real(0.1));
  d->set("s", pk::Value::str("héllo"));
  d->set("b", pk::Value::bytes(std::string("\x00\xff\x80", 3)));
  d->set("t", pk::Value::tuple({pk::Value::integer(1), pk::Value::boolean(false)}));
  d->set("l", pk::Value::list({pk::Value::integer(300), pk::Value::integer(70000)}));
  d->set("a", pk::Value::ndarray(Array::from_doubles({1, 2, 3, 4, 5, 6}, {2, 3}, DType::F32)));
  std::string s = pk::dumps(*d);
  auto v = loads_str(s);
  ASSERT_EQ(v->kind, pk::Kind::Dict);
  EXPECT_TRUE(v->ordered);
  ASSERT_EQ(v->entries.size(), 8u);
  EXPECT_EQ(v->get("i")->i, -(int64_t(1) << 40));
  EXPECT_DOUBLE_EQ(v->get("f")->f, 0.1);
  EXPECT_EQ(v->get("s")->text, "héllo");
  EXPECT_EQ(v->get("b")->text, std::string("\x00\xff\x80", 3));
  EXPECT_EQ(v->get("l")->items[1]->i, 70000);
  const Array& a = v->get("a")->array;
  EXPECT_EQ(a.dtype, DType::F32);
  EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(a.to_doubles(), (std::vector<double>{1, 2, 3, 4, 5, 6}));
}

TEST(Pickle, WriterReadByPython) {
  if (!test::have_python_torch()) GTEST_SKIP() << "no /usr/bin/python3 with numpy";
  std::string dir = test::temp_dir("pickle_writer");
  std::map<std::string, Array> m;
  m["f32"] = Array::from_doubles({1.5, -2, 3, 4, 5, 6}, {3, 2}, DType::F32);
  m["f64"] = Array::from_doubles({0.1, 0.2}, {2}, DType::F64);
  m["i64"] = Array::from_doubles({-7, 9}, {1, 2}, DType::I64);
  m["u8"] = Array::from_doubles({0, 128, 255}, {3}, DType::U8);
  m["bool"] = Array::from_doubles({1, 0}, {2}, DType::Bool);
  m["f16"] = Array::from_doubles({0.5}, {1}, DType::F16);
  std::string path = dir + "/templates.pkl";
  pk::save_array_dict(path, m);
  std::string out;
  for (const char* enc : {"latin1", "ASCII"}) {
    ASSERT_EQ(test::run_command(python() + " -c \"import pickle; d=pickle.load(open('" + path +
                                    "','rb'),encoding='" + enc + "'); print(sorted((k,str(v.dtype),v.shape,v.tolist()) for k,v in d.items()))\"",
                                &out), 0) << out;
    EXPECT_EQ(out,
              "[('bool', 'bool', (2,), [True, False]), ('f16', 'float16', (1,), [0.5]), "
              "('f32', 'float32', (3, 2), [[1.5, -2.0], [3.0, 4.0], [5.0, 6.0]]), "
              "('f64', 'float64', (2,), [0.1, 0.2]), ('i64', 'int64', (1, 2), [[-7, 9]]), "
              "('u8', 'uint8', (3,), [0, 128, 255])]\n");
  }
  // And a general value tree.
  auto d = pk::Value::dict(true);
  d->set("epoch", pk::Value::integer(12));
  d->set("name", pk::Value::str("x"));
  d->set("t", pk::Value::tuple({pk::Value::real(1.25), pk::Value::none(), pk::Value::boolean(true), pk::Value::integer(-5)}));
  std::string p2 = pk::dumps(*d);
  write_file_atomic(dir + "/tree.pkl", p2.data(), p2.size());
  ASSERT_EQ(test::run_command(python() + " -c \"import pickle; d=pickle.load(open('" + dir +
                                  "/tree.pkl','rb')); print(type(d).__name__, list(d.items()))\"", &out), 0) << out;
  EXPECT_EQ(out, "OrderedDict [('epoch', 12), ('name', 'x'), ('t', (1.25, None, True, -5))]\n");
}

TEST(Pickle, PythonGeneratedVariety) {
  if (!test::have_python_torch()) GTEST_SKIP() << "no /usr/bin/python3 with numpy";
  std::string dir = test::temp_dir("pickle_pyvariety");
  std::string script = dir + "/gen.py";
  {
    std::ofstream f(script);
    f << "import pickle, numpy as np, collections\n"
         "d = collections.OrderedDict()\n"
         "d['big'] = 2**62 + 5\n"
         "d['neg'] = -2**63\n"
         "d['set'] = {1, 2}\n"
         "d['fs'] = frozenset([3])\n"
         "d['ba'] = bytearray(b'ab')\n"
         "d['by'] = b'\\x00\\x01'\n"
         "d['sc'] = np.float64(2.5)\n"
         "d['fo'] = np.asfortranarray(np.arange(6, dtype='>i4').reshape(2, 3))\n"
         "d['be'] = np.arange(3, dtype='>f8')\n"
         "d[(1, 'k')] = 'tuplekey'\n"
         "d['u'] = '\\u00e9\\u4e2d\\U0001F600'\n"
         "for p in range(6):\n"
         "    open('" << dir << "/v%d.pkl' % p, 'wb').write(pickle.dumps(d, protocol=p))\n";
  }
  std::string out;
  ASSERT_EQ(test::run_command(python() + " " + script, &out), 0) << out;
  for (int p = 0; p < 6; ++p) {
    SCOPED_TRACE("protocol " + std::to_string(p));
    auto v = pk::load(dir + "/v" + std::to_string(p) + ".pkl");
    ASSERT_EQ(v->kind, pk::Kind::Dict);
    EXPECT_EQ(v->get("big")->i, (int64_t(1) << 62) + 5);
    EXPECT_EQ(v->get("neg")->i, INT64_MIN);
    EXPECT_EQ(v->get("set")->kind, pk::Kind::Set);
    EXPECT_EQ(v->get("set")->items.size(), 2u);
    EXPECT_EQ(v->get("fs")->items.size(), 1u);
    EXPECT_EQ(v->get("ba")->text, "ab");
    EXPECT_EQ(v->get("by")->text, std::string("\x00\x01", 2));
    EXPECT_DOUBLE_EQ(v->get("sc")->as_double(), 2.5);
    const Array& fo = v->get("fo")->array;
    EXPECT_EQ(fo.shape, (std::vector<int64_t>{2, 3}));
    EXPECT_EQ(fo.to_doubles(), (std::vector<double>{0, 1, 2, 3, 4, 5}));
    EXPECT_EQ(v->get("be")->array.to_doubles(), (std::vector<double>{0, 1, 2}));
    EXPECT_EQ(v->get("u")->text, "\xc3\xa9\xe4\xb8\xad\xf0\x9f\x98\x80");
    bool found = false;
    for (auto& e : v->entries)
      if (e.first->kind == pk::Kind::Tuple && e.second->text == "tuplekey") found = true;
    EXPECT_TRUE(found);
  }
}
