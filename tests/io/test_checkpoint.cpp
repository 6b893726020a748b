#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "codetalker/io/checkpoint.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/zip.h"
#include "test_support.h"

using namespace codetalker;
using namespace codetalker::io;
namespace pk = codetalker::io::pickle;
using namespace std::string_literals;

namespace {

const char* kPy = "/usr/bin/python3";

struct PyTensor {
  std::string dtype, shape;
  double sum = 0;
};

void write_text(const std::string& path, const std::string& text) {
  std::ofstream f(path);
  f << text;
}

// Runs python on `body` (which defines `obj`), then prints every tensor in it
// as "name|dtype|shape|sum", flattening dicts/lists with '.'.
std::map<std::string, PyTensor> py_tensors(const std::string& dir, const std::string& body) {
  std::string script = dir + "/summary.py";
  write_text(script, "import torch, collections, argparse\n" + body +
                         "\ndef walk(o, p):\n"
                         "    if isinstance(o, torch.Tensor):\n"
                         "        print('%s|%s|%s|%.17g' % (p, str(o.dtype)[6:], tuple(o.shape), o.double().sum().item()))\n"
                         "    elif isinstance(o, dict):\n"
                         "        for k, v in o.items(): walk(v, (p + '.' if p else '') + str(k))\n"
                         "    elif isinstance(o, (list, tuple)):\n"
                         "        for i, v in enumerate(o): walk(v, (p + '.' if p else '') + str(i))\n"
                         "walk(obj, '')\n");
  std::string out;
  EXPECT_EQ(test::run_command(std::string(kPy) + " " + script, &out), 0) << out;
  std::map<std::string, PyTensor> m;
  std::istringstream is(out);
  std::string line;
  while (std::getline(is, line)) {
    size_t a = line.find('|'), b = line.find('|', a + 1), c = line.find('|', b + 1);
    if (a == std::string::npos || b == std::string::npos || c == std::string::npos) continue;
    m[line.substr(0, a)] = {line.substr(a + 1, b - a - 1), line.substr(b + 1, c - b - 1), std::stod(line.substr(c + 1))};
  }
  return m;
}

double sum_of(const Array& a) {
  double s = 0;
  for (double x : a.to_doubles()) s += x;
  return s;
}

void expect_matches(const TensorMap& ours, const std::map<std::string, PyTensor>& py, const std::string& strip = "") {
  EXPECT_EQ(ours.size(), py.size());
  for (const auto& kv : ours) {
    auto it = py.find(strip + kv.first);
    ASSERT_NE(it, py.end()) << kv.first;
    EXPECT_EQ(it->second.dtype, dtype_name(kv.second.dtype)) << kv.first;
    EXPECT_EQ(it->second.shape, kv.second.shape_str()) << kv.first;
    double s = sum_of(kv.second);
    EXPECT_NEAR(s, it->second.sum, 1e-9 * (1 + std::fabs(s))) << kv.first;
  }
}

const Array* find(const TensorMap& m, const std::string& k) {
  for (const auto& kv : m)
    if (kv.first == k) return &kv.second;
  return nullptr;
}

void expect_error(const std::string& path, const std::string& needle) {
  try {
    read_checkpoint(path);
    ADD_FAILURE() << "no error for " << path << "; expected " << needle;
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

}  // namespace

TEST(Checkpoint, GoldenStage1StateDict) {
  CT_REQUIRE_SHARED(path, "golden/ckpt-tiny-100/vocaset/vocaset_stage1.pth.tar");
  TensorMap t = read_checkpoint(path);
  ASSERT_EQ(t.size(), 59u);
  EXPECT_EQ(t[0].first, "encoder.vertice_mapping.0.weight");
  EXPECT_EQ(t[0].second.shape, (std::vector<int64_t>{64, 300}));
  EXPECT_EQ(t[0].second.dtype, DType::F32);
  EXPECT_NEAR(sum_of(t[0].second), 4.901350635567894, 1e-9);
  EXPECT_NEAR(sum_of(t[1].second), 0.5914088440622436, 1e-9);
  Checkpoint full = read_checkpoint_full(path);
  ASSERT_TRUE(full.root->get("state_dict"));
  EXPECT_EQ(full.tensors.size(), 59u);
  EXPECT_EQ(full.tensors[0].first, "state_dict.encoder.vertice_mapping.0.weight");
  CheckpointOptions o;
  o.key = "state_dict";
  EXPECT_EQ(read_checkpoint(path, o).size(), 59u);
  if (!test::have_python_torch()) GTEST_SKIP() << "no /usr/bin/python3 torch for the cross-check";
  expect_matches(t, py_tensors(test::temp_dir("ckpt_golden1"), "obj = torch.load('" + path + "')['state_dict']"));
}

TEST(Checkpoint, GoldenWav2vecAndGrads) {
  CT_REQUIRE_SHARED(w2v, "golden/ckpt-tiny-100/facebook/wav2vec2-base-960h/pytorch_model.bin");
  CT_REQUIRE_SHARED(grads, "golden/golden-tiny-100/vocaset/stage1_train/grads.pth");
  TensorMap w = read_checkpoint(w2v);
  ASSERT_EQ(w.size(), 51u);
  const Array* g = find(w, "encoder.pos_conv_embed.conv.weight_g");
  const Array* v = find(w, "encoder.pos_conv_embed.conv.weight_v");
  ASSERT_TRUE(g && v);
  EXPECT_EQ(g->shape, (std::vector<int64_t>{1, 1, 128}));
  EXPECT_EQ(v->shape, (std::vector<int64_t>{32, 2, 128}));
  TensorMap gr = read_checkpoint(grads);
  ASSERT_EQ(gr.size(), 57u);
  EXPECT_EQ(gr[0].first, "encoder.vertice_mapping.0.weight");
  if (!test::have_python_torch()) GTEST_SKIP() << "no /usr/bin/python3 torch for the cross-check";
  std::string dir = test::temp_dir("ckpt_golden2");
  expect_matches(w, py_tensors(dir, "obj = torch.load('" + w2v + "')"));
  expect_matches(gr, py_tensors(dir, "obj = torch.load('" + grads + "')"));
}

TEST(Checkpoint, TorchSavedVariety) {
  if (!test::have_python_torch()) GTEST_SKIP() << "no /usr/bin/python3 torch to generate inputs";
  std::string dir = test::temp_dir("ckpt_variety");
  std::string path = dir + "/v.pth";
  std::string gen =
      "t = torch.arange(12, dtype=torch.float32).reshape(3, 4)\n"
      "sd = collections.OrderedDict()\n"
      "sd['module.base'] = t\n"
      "sd['module.tail'] = t[1:]\n"
      "sd['module.tr'] = t.t()\n"
      "sd['module.col'] = t[:, 2]\n"
      "sd['module.h'] = torch.tensor([0.5, -1.25, 65504.0], dtype=torch.float16)\n"
      "sd['module.bf'] = torch.tensor([1.5, -3.0], dtype=torch.bfloat16)\n"
      "sd['module.d'] = torch.tensor([[1e-300, 2.5]], dtype=torch.float64)\n"
      "sd['module.l'] = torch.tensor([-(2**40), 7])\n"
      "sd['module.i8'] = torch.tensor([-3, 4], dtype=torch.int8)\n"
      "sd['module.u8'] = torch.tensor([200, 4], dtype=torch.uint8)\n"
      "sd['module.i32'] = torch.tensor([-3, 4], dtype=torch.int32)\n"
      "sd['module.i16'] = torch.tensor([-3, 4], dtype=torch.int16)\n"
      "sd['module.b'] = torch.tensor([True, False, True])\n"
      "sd['module.s'] = torch.tensor(3.25)\n"
      "sd['module.e'] = torch.zeros(0, 5)\n"
      "sd['module.p'] = torch.nn.Parameter(torch.ones(2, 2))\n"
      "lin = torch.nn.Linear(2, 3).state_dict()\n"
      "obj = {'model': sd, 'epoch': 7, 'args': argparse.Namespace(lr=0.1, name='x'),\n"
      "       'nested': {'a': {'b': torch.ones(2)}, 'lst': [torch.zeros(1), 3]}, 'best': 0.5, 'lin': lin}\n";
  write_text(dir + "/gen.py", "import torch, collections, argparse\n" + gen + "torch.save(obj, '" + path + "')\n");
  std::string out;
  ASSERT_EQ(test::run_command(std::string(kPy) + " " + dir + "/gen.py", &out), 0) << out;
  auto py = py_tensors(dir, "obj = torch.load('" + path + "')['model']");

  TensorMap t = read_checkpoint(path);  // auto: finds 'model'
  expect_matches(t, py);
  ASSERT_TRUE(find(t, "module.tr"));
  CheckpointOptions o;
  o.strip_module_prefix = true;
  TensorMap s = read_checkpoint(path, o);
  expect_matches(s, py, "module.");
  const Array* base = find(s, "base");
  const Array* tail = find(s, "tail");
  const Array* tr = find(s, "tr");
  ASSERT_TRUE(base && tail && tr);
  EXPECT_EQ(base->data.get(), tail->data.get());  // one shared storage
  EXPECT_EQ(base->data.get(), tr->data.get());
  EXPECT_EQ(tail->offset, 4);
  EXPECT_EQ(tr->strides, (std::vector<int64_t>{1, 4}));
  EXPECT_EQ(tr->to_doubles(), (std::vector<double>{0, 4, 8, 1, 5, 9, 2, 6, 10, 3, 7, 11}));
  EXPECT_EQ(find(s, "h")->to_doubles(), (std::vector<double>{0.5, -1.25, 65504.0}));
  EXPECT_EQ(find(s, "bf")->dtype, DType::BF16);
  EXPECT_EQ(find(s, "l")->to_doubles()[0], -std::ldexp(1.0, 40));
  EXPECT_EQ(find(s, "s")->shape.size(), 0u);

  Checkpoint full = read_checkpoint_full(path);
  EXPECT_EQ(full.root->get("epoch")->i, 7);
  EXPECT_DOUBLE_EQ(full.root->get("best")->f, 0.5);
  const pk::Value* args = full.root->get("args");
  ASSERT_TRUE(args);
  EXPECT_EQ(args->kind, pk::Kind::Object);
  EXPECT_EQ(args->text, "argparse.Namespace");
  ASSERT_TRUE(args->state);
  EXPECT_DOUBLE_EQ(args->state->get("lr")->f, 0.1);
  EXPECT_TRUE(find(full.tensors, "nested.a.b"));
  // A module state_dict keeps _metadata as an attribute, not as an item.
  const pk::Value* lin = full.root->get("lin");
  ASSERT_TRUE(lin);
  EXPECT_EQ(lin->entries.size(), 2u);
  ASSERT_TRUE(lin->state);
  EXPECT_TRUE(lin->state->get("_metadata"));
  o = {};
  o.key = "lin";
  TensorMap lt = read_checkpoint(path, o);
  ASSERT_EQ(lt.size(), 2u);
  EXPECT_EQ(lt[0].first, "weight");
  EXPECT_EQ(lt[0].second.shape, (std::vector<int64_t>{3, 2}));
  EXPECT_TRUE(find(full.tensors, "nested.lst.0"));
  o = {};
  o.key = "nested.a";
  EXPECT_EQ(read_checkpoint(path, o).size(), 1u);
  o.key = "nope";
  EXPECT_THROW(read_checkpoint(path, o), FormatError);
}

TEST(Checkpoint, WriteReadByTorch) {
  std::string dir = test::temp_dir("ckpt_write");
  std::string path = dir + "/out.pth.tar";
  TensorMap m;
  Array base = Array::from_doubles({0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11}, {3, 4}, DType::F32);
  m.emplace_back("enc.weight", base);
  Array tail = base;  // a view: rows 1.. of base, sharing its storage
  tail.shape = {2, 4};
  tail.offset = 4;
  m.emplace_back("enc.tail", tail);
  Array tr = base;  // transposed view
  tr.shape = {4, 3};
  tr.strides = {1, 4};
  m.emplace_back("enc.t", tr);
  m.emplace_back("f64", Array::from_doubles({0.1, -2.5}, {2}, DType::F64));
  m.emplace_back("f16", Array::from_doubles({0.5, 3}, {2}, DType::F16));
  m.emplace_back("bf16", Array::from_doubles({1.5, -4}, {1, 2}, DType::BF16));
  m.emplace_back("i64", Array::from_doubles({-12345678901.0, 5}, {2}, DType::I64));
  m.emplace_back("i32", Array::from_doubles({-7}, {1}, DType::I32));
  m.emplace_back("u8", Array::from_doubles({255, 0}, {2}, DType::U8));
  m.emplace_back("i8", Array::from_doubles({-128}, {1}, DType::I8));
  m.emplace_back("b", Array::from_doubles({1, 0, 1}, {3}, DType::Bool));
  m.emplace_back("scalar", Array::from_doubles({2.5}, {}, DType::F32));
  m.emplace_back("empty", Array::zeros(DType::F32, {0, 3}));
  write_checkpoint(path, m, "state_dict", {{"epoch", pk::Value::integer(4)}, {"lr", pk::Value::real(0.25)}});

  // Our reader.
  TensorMap back = read_checkpoint(path);
  ASSERT_EQ(back.size(), m.size());
  for (size_t i = 0; i < m.size(); ++i) {
    EXPECT_EQ(back[i].first, m[i].first);
    EXPECT_EQ(back[i].second.dtype, m[i].second.dtype) << m[i].first;
    EXPECT_EQ(back[i].second.shape, m[i].second.shape) << m[i].first;
    EXPECT_EQ(back[i].second.to_doubles(), m[i].second.to_doubles()) << m[i].first;
  }
  EXPECT_EQ(back[0].second.data.get(), back[1].second.data.get());
  // Layout: 64-byte aligned stored entries, torch-style names, version 3.
  ZipReader z = ZipReader::open(path);
  ASSERT_TRUE(z.find("archive/data.pkl"));
  ASSERT_TRUE(z.find("archive/version"));
  Blob ver = z.read(*z.find("archive/version"));
  EXPECT_EQ(std::string(reinterpret_cast<const char*>(ver.data.get()), ver.size), "3\n");
  for (const auto& e : z.entries()) EXPECT_EQ(e.data_offset % 64, 0u) << e.name;
  EXPECT_TRUE(z.find("archive/data/0"));
  EXPECT_FALSE(z.find("archive/data/1") && z.find("archive/data/1")->size == 48);  // views not duplicated

  if (!test::have_python_torch()) GTEST_SKIP() << "no /usr/bin/python3 torch for the cross-check";
  std::string out;
  write_text(dir + "/check.py",
             "import torch\n"
             "c = torch.load('" + path + "')\n"
             "sd = c['state_dict']\n"
             "print(type(sd).__name__, c['epoch'], c['lr'])\n"
             "print(sd['enc.tail'].data_ptr() - sd['enc.weight'].data_ptr(), sd['enc.t'].stride())\n"
             "for k, v in sd.items(): print(k, str(v.dtype)[6:], tuple(v.shape), v.double().flatten().tolist())\n");
  ASSERT_EQ(test::run_command(std::string(kPy) + " " + dir + "/check.py", &out), 0) << out;
  EXPECT_EQ(out,
            "OrderedDict 4 0.25\n"
            "16 (1, 4)\n"
            "enc.weight float32 (3, 4) [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0]\n"
            "enc.tail float32 (2, 4) [4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0]\n"
            "enc.t float32 (4, 3) [0.0, 4.0, 8.0, 1.0, 5.0, 9.0, 2.0, 6.0, 10.0, 3.0, 7.0, 11.0]\n"
            "f64 float64 (2,) [0.1, -2.5]\n"
            "f16 float16 (2,) [0.5, 3.0]\n"
            "bf16 bfloat16 (1, 2) [1.5, -4.0]\n"
            "i64 int64 (2,) [-12345678901.0, 5.0]\n"
            "i32 int32 (1,) [-7.0]\n"
            "u8 uint8 (2,) [255.0, 0.0]\n"
            "i8 int8 (1,) [-128.0]\n"
            "b bool (3,) [1.0, 0.0, 1.0]\n"
            "scalar float32 () [2.5]\n"
            "empty float32 (0, 3) []\n");
  // Unwrapped form: a bare OrderedDict, like torch.save(model.state_dict()).
  write_checkpoint(path, {{"w", base}}, "");
  ASSERT_EQ(test::run_command(std::string(kPy) + " -c \"import torch; d=torch.load('" + path +
                                  "'); print(type(d).__name__, list(d.keys()), d['w'].sum().item())\"", &out), 0) << out;
  EXPECT_EQ(out, "OrderedDict ['w'] 66.0\n");
}

TEST(Checkpoint, HostileInputs) {
  std::string dir = test::temp_dir("ckpt_hostile");
  write_text(dir + "/notzip.pth", "hello world, this is not a zip archive at all");
  expect_error(dir + "/notzip.pth", "zip");
  // Build a valid checkpoint, then damage copies of it.
  std::string good = dir + "/good.pth";
  write_checkpoint(good, {{"w", Array::from_doubles({1, 2, 3, 4}, {4}, DType::F32)}});
  std::vector<uint8_t> b = read_file(good);
  auto damaged = [&](const std::string& name, const std::function<void(std::vector<uint8_t>&)>& f) {
    std::vector<uint8_t> c = b;
    f(c);
    write_file_atomic(dir + "/" + name, c.data(), c.size());
    return dir + "/" + name;
  };
  expect_error(damaged("trunc.pth", [](std::vector<uint8_t>& c) { c.resize(c.size() / 2); }), "zip");
  // Flip a data byte of the storage: CRC mismatch.
  ZipReader z = ZipReader::open(good);
  uint64_t off = z.find("archive/data/0")->data_offset;
  expect_error(damaged("crc.pth", [&](std::vector<uint8_t>& c) { c[off] ^= 0xFF; }), "CRC");
  // In-memory variant agrees.
  EXPECT_THROW(read_checkpoint_bytes(b.data(), b.size() - 30, "mem"), FormatError);
  EXPECT_EQ(read_checkpoint_bytes(b.data(), b.size(), "mem").size(), 1u);
  // A data.pkl calling os.system.
  {
    std::string evil = "\x80\x02" "cos\nsystem\nX\x04";
    evil += std::string(3, '\0');
    evil += "trueq\x00\x85R.";
    std::string p = dir + "/evil.pth";
    write_file_atomic(p, [&](std::FILE* f) {
      ZipWriter w(f);
      w.add("archive/data.pkl", evil.data(), evil.size());
      w.add("archive/version", "3\n", 2);
      w.finish();
    });
    expect_error(p, "os.system");
  }
  if (!test::have_python_torch()) GTEST_SKIP() << "no /usr/bin/python3 torch for the legacy-format case";
  std::string out;
  ASSERT_EQ(test::run_command(std::string(kPy) + " -c \"import torch; torch.save({'w': torch.ones(2)}, '" + dir +
                                  "/legacy.pth', _use_new_zipfile_serialization=False)\"", &out), 0) << out;
  expect_error(dir + "/legacy.pth", "legacy torch.save format; re-save with torch>=1.6");
}

TEST(Zip, WriterReaderAndPythonDeflate) {
  std::string dir = test::temp_dir("zip_rt");
  std::string path = dir + "/a.zip";
  std::string big(100000, 'x');
  write_file_atomic(path, [&](std::FILE* f) {
    ZipWriter w(f);
    w.add("d/one", "hello", 5);
    w.add("d/empty", "", 0);
    w.add("d/big", big.data(), big.size());
    w.finish();
  });
  ZipReader z = ZipReader::open(path);
  ASSERT_EQ(z.entries().size(), 3u);
  Blob one = z.read(*z.find("d/one"));
  EXPECT_EQ(std::string(reinterpret_cast<const char*>(one.data.get()), one.size), "hello");
  EXPECT_EQ(z.read(*z.find("d/empty")).size, 0u);
  EXPECT_EQ(z.read(*z.find("d/big")).size, big.size());
  if (!test::have_python_torch()) GTEST_SKIP() << "no /usr/bin/python3 for the zipfile cross-check";
  std::string out;
  std::string py = dir + "/z.py";
  write_text(py, "import zipfile\n"
                 "z = zipfile.ZipFile('" + path + "')\n"
                 "assert z.testzip() is None\n"
                 "print(z.read('d/one'), len(z.read('d/big')))\n"
                 "with zipfile.ZipFile('" + dir + "/defl.zip', 'w', zipfile.ZIP_DEFLATED) as o:\n"
                 "    o.writestr('x/data', b'abc' * 1000)\n"
                 "    o.writestr('x/raw', b'', compress_type=zipfile.ZIP_STORED)\n"
                 "with zipfile.ZipFile('" + dir + "/z64.zip', 'w', allowZip64=True) as o:\n"
                 "    with o.open('big', 'w', force_zip64=True) as f: f.write(b'q' * 10)\n");
  ASSERT_EQ(test::run_command(std::string(kPy) + " " + py, &out), 0) << out;
  EXPECT_EQ(out, "b'hello' 100000\n");
  ZipReader d = ZipReader::open(dir + "/defl.zip");
  ASSERT_TRUE(d.find("x/data"));
  EXPECT_EQ(d.find("x/data")->method, 8);
  Blob b = d.read(*d.find("x/data"));
  ASSERT_EQ(b.size, 3000u);
  EXPECT_EQ(std::memcmp(b.data.get(), "abcabc", 6), 0);
  ZipReader z64 = ZipReader::open(dir + "/z64.zip");
  ASSERT_TRUE(z64.find("big"));
  EXPECT_EQ(z64.read(*z64.find("big")).size, 10u);
}

namespace {

void put_le(std::string& s, uint64_t v, int width) {
  for (int i = 0; i < width; ++i) s += static_cast<char>((v >> (8 * i)) & 0xFF);
}

// A one-entry zip whose entry is deflate (method 8) with the stated inflated size and CRC
// given, whatever `payload` holds: the shape of a compression bomb.
std::string deflated_zip(const std::string& name, const std::string& payload, uint64_t stated_size) {
  std::string z;
  put_le(z, 0x04034b50, 4); put_le(z, 20, 2); put_le(z, 0, 2); put_le(z, 8, 2);
  put_le(z, 0, 4); put_le(z, 0, 4);  // time/date, crc
  put_le(z, payload.size(), 4); put_le(z, stated_size, 4);
  put_le(z, name.size(), 2); put_le(z, 0, 2);
  z += name + payload;
  const uint64_t cd = z.size();
  put_le(z, 0x02014b50, 4); put_le(z, 20, 2); put_le(z, 20, 2); put_le(z, 0, 2); put_le(z, 8, 2);
  put_le(z, 0, 4); put_le(z, 0, 4);
  put_le(z, payload.size(), 4); put_le(z, stated_size, 4);
  put_le(z, name.size(), 2); put_le(z, 0, 2); put_le(z, 0, 2); put_le(z, 0, 2); put_le(z, 0, 2);
  put_le(z, 0, 4); put_le(z, 0, 4);
  z += name;
  const uint64_t cd_size = z.size() - cd;
  put_le(z, 0x06054b50, 4); put_le(z, 0, 2); put_le(z, 0, 2); put_le(z, 1, 2); put_le(z, 1, 2);
  put_le(z, cd_size, 4); put_le(z, cd, 4); put_le(z, 0, 2);
  return z;
}

std::string zip_with_pickle(const std::string& pkl) {
  std::string out;
  std::string dir = test::temp_dir("ckpt_zip_with_pickle");
  write_file_atomic(dir + "/z.pth", [&](std::FILE* f) {
    ZipWriter w(f);
    w.add("archive/data.pkl", pkl.data(), pkl.size());
    w.add("archive/version", "3\n", 2);
    w.finish();
  });
  auto b = read_file(dir + "/z.pth");
  return std::string(b.begin(), b.end());
}

}  // namespace

// Zip bombs: a deflated entry that states 1 GiB is refused before anything is allocated.
TEST(Zip, CompressionBombIsRefusedBeforeInflating) {
  std::string payload(1100000, '\0');  // enough compressed bytes for the 1032:1 sanity bound
  const std::string z = deflated_zip("archive/data/0", payload, uint64_t(1) << 30);
  ZipReader r = ZipReader::from_memory(
      std::shared_ptr<const uint8_t>(reinterpret_cast<const uint8_t*>(z.data()), [](const uint8_t*) {}), z.size(),
      "bomb.zip");
  try {
    r.read(*r.find("archive/data/0"));
    FAIL() << "inflated";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("inflate budget"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("bomb.zip"), std::string::npos) << e.what();
  }
}

// A data.pkl that is a DAG of shared dicts (40 levels, 2 references each: 2^40 paths) is
// refused quickly instead of walked for ever.
TEST(Checkpoint, SharedDictDagIsBoundedNotWalked) {
  std::string p = "\x80\x02}q\x00"s;  // EMPTY_DICT, BINPUT 0: the bottom
  p += "X\x01\x00\x00\x00"s + "aK\x01s";  // bottom['a'] = 1
  for (int level = 1; level <= 40; ++level) {
    p += "}";  // a new dict holding the previous one twice
    p += "X\x01\x00\x00\x00"s + "ah" + std::string(1, char(level - 1)) + "s";
    p += "X\x01\x00\x00\x00"s + "bh" + std::string(1, char(level - 1)) + "s";
    p += "q" + std::string(1, char(level));
  }
  p += "}q\x7fX\x0a\x00\x00\x00"s + "state_dicth" + std::string(1, char(40)) + "s.";
  const std::string z = zip_with_pickle(p);
  try {
    read_checkpoint_bytes(reinterpret_cast<const uint8_t*>(z.data()), z.size(), "dag.pth");
    FAIL() << "walked";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("too large to walk"), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).rfind("dag.pth", 0), 0u) << e.what();
  }
}

// bytes() of one memoised 1 MiB blob, called 200 times: refused once the VM's allocation
// budget (64 MiB + 32 x the input) is spent, instead of growing memory without bound.
TEST(Pickle, RepeatedCopiesOfAMemoisedBlobHitTheBudget) {
  std::string p = "\x80\x03"s + "cbuiltins\nbytes\nq\x00"s + "B";
  put_le(p, 1 << 20, 4);
  p += std::string(1 << 20, 'z') + "q\x01](";
  for (int i = 0; i < 200; ++i) p += "h\x00h\x01\x85R"s;
  p += "e.";
  try {
    pk::loads(reinterpret_cast<const uint8_t*>(p.data()), p.size(), "blob.pkl");
    FAIL() << "loaded";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("allocation budget exceeded"), std::string::npos) << e.what();
  }
  // The same pickle with a few calls is fine.
  std::string q = "\x80\x03"s + "cbuiltins\nbytes\nq\x00"s + "B";
  put_le(q, 1 << 20, 4);
  q += std::string(1 << 20, 'z') + "q\x01](";
  for (int i = 0; i < 3; ++i) q += "h\x00h\x01\x85R"s;
  q += "e.";
  auto v = pk::loads(reinterpret_cast<const uint8_t*>(q.data()), q.size(), "blob.pkl");
  ASSERT_EQ(v->items.size(), 3u);
  EXPECT_EQ(v->items[2]->text.size(), size_t(1) << 20);
}

// The entry CRC (libdeflate's CRC-32) is zip's: the check value of "123456789", and a changed
// byte is refused when read.
TEST(Checkpoint, ZipCrcIsZipsAndChecked) {
  const std::string d = test::temp_dir("zip_crc");
  const std::string p = d + "/a.zip";
  std::string payload = "123456789";
  std::string big(3 << 20, '\0');  // past libdeflate's small-input path
  for (size_t i = 0; i < big.size(); ++i) big[i] = static_cast<char>((i * 2654435761u) >> 13);
  write_file_atomic(p, [&](std::FILE* f) {
    ZipWriter z(f);
    z.add("archive/check", payload.data(), payload.size());
    z.add("archive/big", big.data(), big.size());
    z.finish();
  });
  std::vector<uint8_t> bytes = read_file(p);
  auto reader = [&](const std::vector<uint8_t>& b) {
    std::shared_ptr<uint8_t> copy(new uint8_t[b.size()], std::default_delete<uint8_t[]>());
    std::memcpy(copy.get(), b.data(), b.size());
    return ZipReader::from_memory(copy, b.size(), p);
  };
  ZipReader z = reader(bytes);
  ASSERT_NE(z.find("archive/check"), nullptr);
  EXPECT_EQ(z.find("archive/check")->crc32, 0xCBF43926u);
  Blob b = z.read(*z.find("archive/big"));
  ASSERT_EQ(b.size, big.size());
  EXPECT_EQ(std::memcmp(b.data.get(), big.data(), big.size()), 0);
  // One byte of the big entry changed: its CRC no longer matches.
  const uint64_t at = z.find("archive/big")->data_offset + 1234567;
  bytes[at] ^= 0x40;
  ZipReader bad = reader(bytes);
  try {
    bad.read(*bad.find("archive/big"));
    FAIL() << "a corrupted entry was read";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("CRC mismatch in entry 'archive/big'"), std::string::npos) << e.what();
  }
}
