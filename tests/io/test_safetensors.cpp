#include <gtest/gtest.h>

#include <fstream>
#include <string>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/safetensors.h"
#include "test_support.h"

using namespace codetalker;
using namespace codetalker::io;

namespace {

// A file made of a JSON header and `body`.
std::string st_file(const std::string& header, const std::string& body) {
  std::string s;
  for (int i = 0; i < 8; ++i) s += static_cast<char>((header.size() >> (8 * i)) & 0xFF);
  return s + header + body;
}

void expect_bad(const std::string& bytes, const std::string& needle) {
  try {
    read_safetensors_bytes(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), "t.safetensors");
    ADD_FAILURE() << "no error; expected " << needle;
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

}  // namespace

TEST(Safetensors, RoundTrip) {
  std::string dir = test::temp_dir("safetensors_rt");
  TensorMap m;
  m.emplace_back("a.weight", Array::from_doubles({1, 2, 3, 4, 5, 6}, {2, 3}, DType::F32));
  m.emplace_back("h", Array::from_doubles({0.5, -2}, {2}, DType::F16));
  m.emplace_back("bf", Array::from_doubles({1.5}, {1}, DType::BF16));
  m.emplace_back("d", Array::from_doubles({0.1}, {}, DType::F64));
  m.emplace_back("l", Array::from_doubles({-5, 1e12}, {2}, DType::I64));
  m.emplace_back("u8", Array::from_doubles({255}, {1}, DType::U8));
  m.emplace_back("b", Array::from_doubles({1, 0}, {2}, DType::Bool));
  m.emplace_back("e", Array::zeros(DType::I32, {0}));
  Array t = m[0].second;  // a transposed view is written contiguously
  t.shape = {3, 2};
  t.strides = {1, 3};
  m.emplace_back("t", t);
  std::string path = dir + "/m.safetensors";
  write_safetensors(path, m, {{"format", "pt"}});
  Safetensors s = read_safetensors(path);
  EXPECT_EQ(s.metadata.at("format"), "pt");
  ASSERT_EQ(s.tensors.size(), m.size());
  for (size_t i = 0; i < m.size(); ++i) {
    EXPECT_EQ(s.tensors[i].first, m[i].first);
    EXPECT_EQ(s.tensors[i].second.dtype, m[i].second.dtype);
    EXPECT_EQ(s.tensors[i].second.shape, m[i].second.shape);
    EXPECT_EQ(s.tensors[i].second.to_doubles(), m[i].second.to_doubles()) << m[i].first;
  }
  EXPECT_THROW(write_safetensors(dir + "/dup.safetensors", {m[0], m[0]}), Error);
}

TEST(Safetensors, PythonHandBuiltCrossCheck) {
  if (!test::have_python_torch()) GTEST_SKIP() << "no /usr/bin/python3 numpy for the cross-check";
  std::string dir = test::temp_dir("safetensors_py");
  std::string py = dir + "/gen.py";
  {
    std::ofstream f(py);
    f << "import json, struct, numpy as np\n"
         "a = np.arange(6, dtype='<f4').reshape(2, 3); b = np.array([7, -8], dtype='<i2')\n"
         "body = b.tobytes() + a.tobytes()\n"
         "h = {'__metadata__': {'k': 'v'}, 'a': {'dtype': 'F32', 'shape': [2, 3], 'data_offsets': [4, 28]},\n"
         "     'b': {'dtype': 'I16', 'shape': [2], 'data_offsets': [0, 4]}}\n"
         "hs = json.dumps(h).encode()\n"
         "open('" << dir << "/py.safetensors', 'wb').write(struct.pack('<Q', len(hs)) + hs + body)\n"
         "d = open('" << dir << "/ours.safetensors', 'rb').read()\n"
         "n = struct.unpack('<Q', d[:8])[0]; hh = json.loads(d[8:8 + n])\n"
         "e = hh['x']; o = e['data_offsets']\n"
         "x = np.frombuffer(d[8 + n + o[0]:8 + n + o[1]], dtype='<f8').reshape(e['shape'])\n"
         "print(hh['__metadata__'], e['dtype'], x.tolist())\n";
  }
  write_safetensors(dir + "/ours.safetensors", {{"x", Array::from_doubles({1.25, -3, 4, 5}, {2, 2}, DType::F64)}},
                    {{"who", "codetalker"}});
  std::string out;
  ASSERT_EQ(test::run_command("/usr/bin/python3 " + py, &out), 0) << out;
  EXPECT_EQ(out, "{'who': 'codetalker'} F64 [[1.25, -3.0], [4.0, 5.0]]\n");
  Safetensors s = read_safetensors(dir + "/py.safetensors");
  ASSERT_EQ(s.tensors.size(), 2u);
  EXPECT_EQ(s.tensors[0].first, "b");  // file order
  EXPECT_EQ(s.tensors[0].second.to_doubles(), (std::vector<double>{7, -8}));
  EXPECT_EQ(s.tensors[1].second.to_doubles(), (std::vector<double>{0, 1, 2, 3, 4, 5}));
  EXPECT_EQ(s.metadata.at("k"), "v");
}

TEST(Safetensors, HostileHeaders) {
  std::string body(8, '\0');
  expect_bad("abc", "too small");
  expect_bad(std::string("\xff\xff\xff\xff\xff\xff\xff\x7f", 8), "exceeds");
  expect_bad(st_file("{not json", body), "JSON");
  expect_bad(st_file("[1,2]", body), "not a JSON object");
  expect_bad(st_file(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,9]}})", body), "outside");
  expect_bad(st_file(R"({"a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})", body), "8 bytes for 3");
  expect_bad(st_file(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"b":{"dtype":"F32","shape":[1],"data_offsets":[2,6]}})", body),
             "overlaps");
  expect_bad(st_file(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})", body), "gap");
  expect_bad(st_file(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}})", body), "trailing");
  expect_bad(st_file(R"({"a":{"dtype":"C64","shape":[1],"data_offsets":[0,8]}})", body), "unsupported dtype");
  expect_bad(st_file(R"({"a":{"dtype":"F32","shape":[-1],"data_offsets":[0,8]}})", body), "non-natural");
  expect_bad(st_file(R"({"a":{"dtype":"U8","shape":[4294967296,4294967296,4294967296],"data_offsets":[0,8]}})", body),
             "too large");
  expect_bad(st_file(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[8,0]}})", body), "outside");
  expect_bad(st_file(R"({"a":{"dtype":"F32","shape":[2]}})", body), "lacks");
  expect_bad(st_file(R"({"__metadata__":{"k":1}})", ""), "not a string");
  // A good one for contrast.
  std::string good = st_file(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})", body);
  auto s = read_safetensors_bytes(reinterpret_cast<const uint8_t*>(good.data()), good.size(), "ok");
  ASSERT_EQ(s.tensors.size(), 1u);
  EXPECT_EQ(s.tensors[0].second.to_doubles(), (std::vector<double>{0, 0}));
}
