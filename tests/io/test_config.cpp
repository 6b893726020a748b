#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "codetalker/io/config.h"
#include "codetalker/io/error.h"
#include "test_support.h"

using namespace codetalker;
using namespace codetalker::io;

namespace {

const char* kShipped[][2] = {
    {"config/vocaset/stage1.yaml", "reference-configs/vocaset_stage1.yaml"},
    {"config/vocaset/stage2.yaml", "reference-configs/vocaset_stage2.yaml"},
    {"config/vocaset/demo.yaml", "reference-configs/vocaset_demo.yaml"},
    {"config/BIWI/stage1.yaml", "reference-configs/BIWI_stage1.yaml"},
    {"config/BIWI/stage2.yaml", "reference-configs/BIWI_stage2.yaml"},
    {"config/BIWI/demo.yaml", "reference-configs/BIWI_demo.yaml"},
};

Config shipped(const std::string& rel) { return Config::load(test::source_dir() + "/" + rel); }

// Expects `f` to throw a FormatError whose message contains every needle.
template <typename F>
void expect_error(F f, std::vector<std::string> needles) {
  try {
    f();
    ADD_FAILURE() << "no error; expected one mentioning " << needles.front();
  } catch (const FormatError& e) {
    for (const auto& n : needles) EXPECT_NE(std::string(e.what()).find(n), std::string::npos) << e.what() << "\n  missing: " << n;
  }
}

std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

bool python_yaml_available() {
  return test::run_command("/usr/bin/python3 -c 'import yaml' >/dev/null 2>&1") == 0;
}

}  // namespace

TEST(Config, ShippedConfigsMatchReference) {
  for (const auto& pair : kShipped) EXPECT_GT(shipped(pair[0]).keys().size(), 30u) << pair[0];
  for (const auto& pair : kShipped) {
    const Config ours = shipped(pair[0]);
    const std::string ref_path = test::shared_path(pair[1]);
    if (ref_path.empty()) CT_SHARED_ABSENT << "comparison with " << pair[1] << ": shared/ absent";
    const Config ref = Config::load(ref_path);
    EXPECT_EQ(ours.keys(), ref.keys()) << pair[0];
    for (const auto& k : ref.keys()) {
      ASSERT_TRUE(ours.has(k)) << pair[0] << " lacks " << k;
      // As written: paths are made absolute against each file's own folder (see below).
      EXPECT_EQ(ours.as_written(k), ref.as_written(k))
          << pair[0] << ": " << k << " = " << ours.as_written(k).repr() << " vs " << ref.as_written(k).repr();
      EXPECT_EQ(ours.section_of(k), ref.section_of(k)) << k;
    }
  }
}

TEST(Config, TypedValuesOfVocasetStage1) {
  const Config c = shipped("config/vocaset/stage1.yaml");
  EXPECT_EQ(c.get_string("dataset"), "vocaset");
  EXPECT_EQ(c.get_int("hidden_size"), 1024);
  EXPECT_EQ(c.get_double("base_lr"), 0.0001);
  EXPECT_EQ(c.get_double("quant_loss_weight"), 1.0);
  EXPECT_FALSE(c.get_bool("read_audio"));
  EXPECT_TRUE(c.get_bool("StepLR"));
  EXPECT_EQ(c.get_int_list("train_gpu"), std::vector<int64_t>{0});
  EXPECT_EQ(c.get("train_gpu").type, ConfigType::List);
  EXPECT_EQ(c.get_string("dist_backend"), "nccl");
  EXPECT_EQ(c.get_string("dist_url"), "tcp://127.0.0.1:6701");
  EXPECT_TRUE(c.is_null("save_path"));
  EXPECT_TRUE(c.is_null("weight"));
  EXPECT_EQ(c.get("train_subjects").type, ConfigType::String);
  const auto subjects = c.get_string_list("train_subjects");
  ASSERT_EQ(subjects.size(), 8u);
  EXPECT_EQ(subjects[2], "FaceTalk_170725_00137_TA");
  EXPECT_EQ(c.section_of("n_embed"), "VQuantizer");
  EXPECT_EQ(c.get_string("save_path", "fallback"), "fallback");
  EXPECT_EQ(c.get_int("no_such_key", 7), 7);
  expect_error([&] { c.get_int("dataset"); }, {"stage1.yaml", "'dataset'", "integer", "'vocaset'"});
  expect_error([&] { c.get_bool("hiden_size"); }, {"'hiden_size'", "did you mean 'hidden_size'"});
  expect_error([&] { c.get_int("dataset", 3); }, {"'dataset'"});  // wrong type is not "missing"
}

TEST(Config, DemoConfigsHaveDemoSection) {
  const Config v = shipped("config/vocaset/demo.yaml");
  EXPECT_EQ(v.get_string("condition"), "FaceTalk_170725_00137_TA");
  EXPECT_EQ(v.get_int("fps"), 30);
  EXPECT_EQ(v.section_of("fps"), "DEMO");
  const Config b = shipped("config/BIWI/demo.yaml");
  EXPECT_EQ(b.get_int("fps"), 25);
  EXPECT_EQ(b.get_int("mouth_vertice_dim"), 14988);
}

TEST(Config, GoldenConfigsParse) {
  const std::string root = test::shared_path("golden");
  if (root.empty()) CT_SHARED_ABSENT << "shared/golden absent";
  int n = 0;
  for (const char* ck : {"ckpt-tiny-100", "ckpt-tiny-real"}) {
    for (const char* ds : {"vocaset", "BIWI"}) {
      for (const char* st : {"stage1", "stage2", "demo"}) {
        const std::string p = root + "/" + ck + "/config/" + ds + "/" + st + ".yaml";
        if (!std::filesystem::exists(p)) continue;
        const Config c = Config::load(p);
        c.require("in_dim", ConfigType::Int);
        c.require("hidden_size", ConfigType::Int);
        c.require("n_embed", ConfigType::Int);
        c.require("train_subjects", ConfigType::StringList);
        ++n;
      }
    }
  }
  EXPECT_GE(n, 9);
  CT_REQUIRE_SHARED(p, "golden/ckpt-tiny-100/config/vocaset/stage2.yaml");
  const Config c = Config::load(p);
  EXPECT_EQ(c.get_int("hidden_size"), 64);
  EXPECT_EQ(c.get_string_list("train_subjects").size(), 8u);  // folded over three lines
  EXPECT_EQ(c.get_int_list("train_gpu"), std::vector<int64_t>{0});
  EXPECT_TRUE(c.get_bool("read_audio"));  // "true"
  EXPECT_TRUE(c.is_null("save_folder"));  // "null"
}

TEST(Config, MatchesPyYamlFlattening) {
  if (!python_yaml_available()) GTEST_SKIP() << "/usr/bin/python3 with PyYAML absent";
  for (const auto& pair : kShipped) {
    const std::string path = test::source_dir() + "/" + pair[0];
    const std::string cmd =
        "/usr/bin/python3 -c \"import yaml,sys\nd=yaml.safe_load(open(sys.argv[1]))\nfor s in d:\n for k,v in d[s].items():\n"
        "  print(k, type(v).__name__, repr(v), sep='\\t')\" " + path;
    std::string out;
    ASSERT_EQ(test::run_command(cmd, &out), 0) << out;
    const Config c = Config::load(path);
    std::istringstream ss(out);
    std::string line;
    size_t n = 0;
    while (std::getline(ss, line)) {
      std::istringstream ls(line);
      std::string k, type, repr;
      std::getline(ls, k, '\t');
      std::getline(ls, type, '\t');
      std::getline(ls, repr);
      ASSERT_TRUE(c.has(k)) << k;
      const ConfigValue& v = c.as_written(k);  // paths are made absolute after parsing
      EXPECT_EQ(config_type_name(v.type), type) << pair[0] << ": " << k;
      if (v.type == ConfigType::Float) EXPECT_EQ(v.f, std::strtod(repr.c_str(), nullptr)) << k;
      else EXPECT_EQ(v.repr(), repr) << k;
      ++n;
    }
    EXPECT_EQ(n, c.keys().size()) << pair[0];
  }
}

TEST(Config, YamlScalarResolutionFollowsPyYaml) {
  EXPECT_EQ(resolve_yaml_scalar("1e-3").type, ConfigType::String);  // YAML 1.1: no dot -> str
  EXPECT_EQ(resolve_yaml_scalar("1.0e3").type, ConfigType::String);  // the exponent needs a sign
  EXPECT_EQ(resolve_yaml_scalar("1.0e-03").f, 1e-3);
  EXPECT_EQ(resolve_yaml_scalar("0.0001").f, 0.0001);
  EXPECT_EQ(resolve_yaml_scalar("yes").type, ConfigType::Bool);
  EXPECT_FALSE(resolve_yaml_scalar("Off").b);
  EXPECT_TRUE(resolve_yaml_scalar("ON").b);
  EXPECT_EQ(resolve_yaml_scalar("010").i, 8);  // octal
  EXPECT_EQ(resolve_yaml_scalar("0x1F").i, 31);
  EXPECT_EQ(resolve_yaml_scalar("1_000").i, 1000);
  EXPECT_EQ(resolve_yaml_scalar("1:30").i, 90);
  EXPECT_EQ(resolve_yaml_scalar("-7").i, -7);
  EXPECT_EQ(resolve_yaml_scalar("~").type, ConfigType::None);
  EXPECT_EQ(resolve_yaml_scalar("09").type, ConfigType::String);
  EXPECT_TRUE(std::isinf(resolve_yaml_scalar("-.inf").f));
  EXPECT_TRUE(std::isnan(resolve_yaml_scalar(".NaN").f));
}

TEST(Config, FileTypesAndErrors) {
  const Config c = Config::from_string(
      "A:\n  q: 'True'\n  n: ~\n  l: [1, 2.5, x]\n  m: {a: 1}\n  big: 0b101\nB:\n", "mem.yaml");
  EXPECT_EQ(c.get("q").type, ConfigType::String);
  EXPECT_TRUE(c.is_null("n"));
  EXPECT_EQ(c.get("l").list.size(), 3u);
  EXPECT_EQ(c.get("m").type, ConfigType::Map);
  EXPECT_EQ(c.get_int("big"), 5);
  expect_error([] { Config::from_string("A:\n  x: 1\nB:\n  x: 2\n", "dup.yaml"); }, {"dup.yaml", "'x'", "'A'", "'B'"});
  expect_error([] { Config::from_string("A: [1, 2\n", "bad.yaml"); }, {"bad.yaml", "invalid YAML"});
  expect_error([] { Config::from_string("", "empty.yaml"); }, {"empty.yaml", "empty"});
  expect_error([] { Config::from_string("- 1\n- 2\n", "list.yaml"); }, {"list.yaml", "mapping"});
  expect_error([] { Config::from_string("A: 3\n", "scalar.yaml"); }, {"scalar.yaml", "section 'A'"});
  expect_error([] { Config::from_string("A:\n  x: 99999999999999999999\n", "big.yaml"); }, {"big.yaml", "A.x", "64-bit"});
  expect_error([] { Config::from_string(std::string(40, '[') + std::string(40, ']'), "deep.yaml"); }, {"deep.yaml"});
  expect_error([] { Config::from_string("A:\n  x: " + std::string(50, '[') + std::string(50, ']') + "\n", "deep2.yaml"); },
               {"deep2.yaml", "nesting"});
  expect_error([] { Config::load("/nonexistent/dir/x.yaml"); }, {"/nonexistent/dir/x.yaml"});
  // An alias bomb: each level doubles the references; we bound the node count.
  std::string bomb = "a: &a [x, x]\n";
  for (int k = 1; k < 30; ++k) {
    bomb += "b" + std::to_string(k) + ": &b" + std::to_string(k) + " [" + (k == 1 ? "*a" : "*b" + std::to_string(k - 1)) +
            ", " + (k == 1 ? "*a" : "*b" + std::to_string(k - 1)) + "]\n";
  }
  bomb = "S:\n" + [&] {
    std::string s, line;
    std::istringstream in(bomb);
    while (std::getline(in, line)) s += "  " + line + "\n";
    return s;
  }();
  expect_error([&] { Config::from_string(bomb, "bomb.yaml"); }, {"bomb.yaml", "too many nodes"});
}

TEST(Config, RequireReportsFileAndKey) {
  const Config c = Config::from_string("NETWORK:\n  hidden_size: 1e3\n  in_dim: 12\n  names: a b\n", "config/vocaset/stage1.yaml");
  expect_error([&] { c.require("hidden_size", ConfigType::Int); },
               {"config/vocaset/stage1.yaml: key 'hidden_size' must be an integer, got '1e3'"});
  c.require("in_dim", ConfigType::Int);
  c.require("in_dim", ConfigType::Float);  // ints are numbers
  c.require("names", ConfigType::StringList);
  expect_error([&] { c.require("quant_factor", ConfigType::Int); }, {"stage1.yaml", "'quant_factor'", "missing"});
  expect_error([&] { c.require("names", ConfigType::IntList); }, {"'names'", "list of integers"});
}

TEST(Config, OverridesCoerceLikeTheOriginal) {
  Config c = shipped("config/vocaset/stage1.yaml");
  c.merge_overrides({"base_lr", "1e-3", "save_path", "out/", "train_gpu", "(0, 1)", "TRAIN.epochs", "5",
                     "StepLR", "False", "dist_backend", "gloo", "weight", "None", "resume", "'quoted path'"});
  EXPECT_EQ(c.get("base_lr").type, ConfigType::Float);
  EXPECT_EQ(c.get_double("base_lr"), 1e-3);
  // Paths on the command line are relative to the working directory (the path rule below).
  EXPECT_EQ(c.get_string("save_path"), std::filesystem::current_path().string() + "/out/");
  EXPECT_EQ(c.as_written("save_path").s, "out/");
  EXPECT_EQ(c.get_int_list("train_gpu"), (std::vector<int64_t>{0, 1}));
  EXPECT_EQ(c.get_int("epochs"), 5);
  EXPECT_FALSE(c.get_bool("StepLR"));
  EXPECT_EQ(c.get_string("dist_backend"), "gloo");
  EXPECT_TRUE(c.is_null("weight"));
  EXPECT_EQ(c.as_written("resume").s, "quoted path");
  expect_error([&] { c.set("epochs", "1.5"); }, {"epochs", "int", "float"});
  expect_error([&] { c.set("base_lr", "1"); }, {"base_lr", "float", "int"});  // the original refuses int -> float
  expect_error([&] { c.set("StepLR", "true"); }, {"StepLR", "True/False"});
  expect_error([&] { c.set("hidden_size", "None"); }, {"hidden_size", "NoneType"});
  expect_error([&] { c.set("nonexistent", "3"); }, {"nonexistent", "non-existent"});
  expect_error([&] { c.set("base_lrr", "3"); }, {"did you mean 'base_lr'"});
  expect_error([&] { c.merge_overrides({"epochs", "3", "base_lr"}); }, {"pairs", "3 tokens"});
  // save_path was None and is now a string: later overrides must be strings.
  expect_error([&] { c.set("save_path", "3"); }, {"save_path", "str", "int"});
}

TEST(Config, PythonLiteralDecoding) {
  auto lit = [](const std::string& s) { return parse_python_literal(s); };
  EXPECT_EQ(lit("3")->i, 3);
  EXPECT_EQ(lit("-3")->i, -3);
  EXPECT_EQ(lit("0x10")->i, 16);
  EXPECT_EQ(lit("0o17")->i, 15);
  EXPECT_EQ(lit("1_000")->i, 1000);
  EXPECT_FALSE(lit("010"));  // SyntaxError in Python 3 -> kept as a string
  EXPECT_EQ(lit("1e-3")->f, 1e-3);
  EXPECT_EQ(lit(".5")->f, 0.5);
  EXPECT_EQ(lit("5.")->f, 5.0);
  EXPECT_EQ(lit("None")->type, ConfigType::None);
  EXPECT_TRUE(lit("True")->b);
  EXPECT_FALSE(lit("true"));
  EXPECT_FALSE(lit("out/"));
  EXPECT_FALSE(lit("a b"));
  EXPECT_FALSE(lit("[1, x]"));
  EXPECT_FALSE(lit(""));
  EXPECT_EQ(lit("(1)")->i, 1);
  EXPECT_EQ(lit("(1,)")->list.size(), 1u);
  EXPECT_EQ(lit("()")->list.size(), 0u);
  EXPECT_EQ(lit("[1, 'a', [2.5]]")->repr(), "[1, 'a', [2.5]]");
  EXPECT_EQ(lit("'a' \"b\"")->s, "ab");
  EXPECT_EQ(lit("'\\x41\\n'")->s, "A\n");
  EXPECT_EQ(lit("r'\\n'")->s, "\\n");
  EXPECT_EQ(lit("{'a': 1}")->map.at(0).second.i, 1);
  EXPECT_EQ(lit("  7 ")->i, 7);
  EXPECT_THROW(lit("1j"), Error);
  EXPECT_THROW(lit("{1, 2}"), Error);
  EXPECT_THROW(lit("99999999999999999999"), Error);
}

TEST(Config, LiteralDecodingMatchesPython) {
  if (!python_yaml_available()) GTEST_SKIP() << "/usr/bin/python3 absent";
  const std::vector<std::string> cases = {"1e-3", "1.5", "True", "true", "None", "[0, 1]", "(0,1)", "out/", "'q'",
                                          "0x10", "010", "1_000", "-5", "+3.5", "abc", "1 2", ".5", "5.", "1e5",
                                          "[1, 'a']", "()", "(1)", "''", "\"a\" 'b'", "-0", "1.5.3", "--3", "[1,]",
                                          "0b11", "0_0", "00", "1__0", "_1", "1e", "[[]]", "{'k': [1]}", "1,2"};
  for (const auto& s : cases) {
    std::string out;
    const std::string cmd = "/usr/bin/python3 -c \"import ast,sys\ntry: v=ast.literal_eval(sys.argv[1])\nexcept "
                            "(ValueError, SyntaxError): v=sys.argv[1]\nv=list(v) if type(v) is tuple else v\n"
                            "print(type(v).__name__, repr(v), sep='\\t')\" " + shell_quote(s);
    ASSERT_EQ(test::run_command(cmd, &out), 0) << out;
    auto lit = parse_python_literal(s);
    const ConfigValue v = lit ? *lit : ConfigValue::of_string(s);
    const std::string type = out.substr(0, out.find('\t'));
    std::string repr = out.substr(out.find('\t') + 1);
    while (!repr.empty() && repr.back() == '\n') repr.pop_back();
    EXPECT_EQ(config_type_name(v.type), type) << "literal " << s;
    if (v.type == ConfigType::Float) EXPECT_EQ(v.f, std::strtod(repr.c_str(), nullptr)) << s;
    else EXPECT_EQ(v.repr(), repr) << "literal " << s;
  }
}

TEST(Config, DeclaredKeys) {
  Config c = shipped("config/vocaset/stage2.yaml");
  c.declare("max_steps", ConfigType::Int, ConfigValue::of_int(0));
  c.declare("dropout", ConfigType::Float, ConfigValue::of_float(0.1), "NETWORK");
  c.declare("log_dir", ConfigType::String, ConfigValue::none());
  c.declare("hidden_size", ConfigType::Int, ConfigValue::of_int(1));  // present: keeps the file's value
  EXPECT_EQ(c.get_int("hidden_size"), 1024);
  EXPECT_EQ(c.get_int("max_steps"), 0);
  c.merge_overrides({"max_steps", "10", "dropout", "0", "log_dir", "runs/x"});
  EXPECT_EQ(c.get_int("max_steps"), 10);
  EXPECT_EQ(c.get("dropout").type, ConfigType::Float);  // int accepted for a declared float
  EXPECT_EQ(c.get_string("log_dir"), "runs/x");
  Config d = shipped("config/vocaset/stage2.yaml");
  d.declare("log_dir", ConfigType::String, ConfigValue::none());
  expect_error([&] { d.set("log_dir", "5"); }, {"log_dir", "str", "int"});
  expect_error([&] { d.declare("dataset", ConfigType::Int, ConfigValue::of_int(0)); }, {"stage2.yaml", "'dataset'", "integer"});
  EXPECT_THROW(d.declare("z", ConfigType::Int, ConfigValue::of_string("no")), Error);
}

TEST(Config, SaveRoundTrips) {
  const std::string dir = test::temp_dir("config_save");
  for (const auto& pair : kShipped) {
    Config c = shipped(pair[0]);
    c.declare("dropout", ConfigType::Float, ConfigValue::of_float(1e-5), "NETWORK");
    c.set_value("odd", ConfigValue::of_string("yes: #x \"q\"\n"));
    c.set_value("numstr", ConfigValue::of_string("1.0"));
    c.set_value("nested", ConfigValue::of_list({ConfigValue::of_string("a, b"), ConfigValue::of_float(2.0), ConfigValue::none()}));
    const std::string p = dir + "/out.yaml";
    c.save(p);
    const Config r = Config::load(p);
    auto rk = r.keys(), ck = c.keys();
    std::sort(rk.begin(), rk.end());
    std::sort(ck.begin(), ck.end());
    ASSERT_EQ(rk, ck) << pair[0];
    for (const auto& k : c.keys()) {
      EXPECT_EQ(r.get(k), c.get(k)) << pair[0] << ": " << k << " " << c.get(k).repr() << " -> " << r.get(k).repr();
      EXPECT_EQ(r.section_of(k), c.section_of(k)) << k;
    }
  }
  // The sectioned layout comes back.
  const std::string text = shipped("config/vocaset/stage1.yaml").to_yaml();
  EXPECT_EQ(text.rfind("DATA:\n  dataset: vocaset\n", 0), 0u) << text.substr(0, 80);
  EXPECT_NE(text.find("\nTRAIN:\n"), std::string::npos);
  EXPECT_NE(text.find("  train_gpu: [0]\n"), std::string::npos);
}

// One rule for every path a config holds (config.h): relative to the config file's folder,
// or to <root> for the released layout <root>/config/<dataset>/; overrides relative to the
// working directory; a saved config holds absolute paths.
TEST(Config, PathsAreRelativeToTheConfigFileNotTheWorkingDirectory) {
  namespace fs = std::filesystem;
  const std::string d = test::temp_dir("config_paths");
  fs::create_directories(d + "/data/set");
  fs::create_directories(d + "/root/config/synth");
  const std::string yaml =
      "DATA:\n  dataset: vocaset\n  data_root: data/set\n  wav_path: wav\n  template_file: templates.pkl\n"
      "LOSS:\n  laplacian_mesh: data/set/face.ply\n"
      "PREDICTOR:\n  wav2vec2model_path: ../w2v\n  vqvae_pretrained_path: /abs/s1.pth.tar\n"
      "TRAIN:\n  save_path: runs/s1\n  weight:\n  resume: auto\n"
      "DEMO:\n  demo_output_path: demo/output/\n";
  std::ofstream(d + "/stage1.yaml") << yaml;
  std::ofstream(d + "/root/config/synth/stage1.yaml") << yaml;
  const Config c = Config::load(d + "/stage1.yaml");
  EXPECT_EQ(c.get_string("data_root"), d + "/data/set");
  EXPECT_EQ(c.as_written("data_root").s, "data/set");
  EXPECT_EQ(c.get_string("laplacian_mesh"), d + "/data/set/face.ply");
  EXPECT_EQ(c.get_string("wav2vec2model_path"), fs::path(d).parent_path().string() + "/w2v");
  EXPECT_EQ(c.get_string("vqvae_pretrained_path"), "/abs/s1.pth.tar");
  EXPECT_EQ(c.get_string("save_path"), d + "/runs/s1");
  EXPECT_EQ(c.get_string("demo_output_path"), d + "/demo/output/");
  EXPECT_TRUE(c.is_null("weight"));
  EXPECT_EQ(c.get_string("resume"), "auto");         // a word, not a path
  EXPECT_EQ(c.get_string("wav_path"), "wav");        // relative to data_root, as the released loader joins it
  EXPECT_EQ(c.get_string("template_file"), "templates.pkl");
  // The released layout: relative to the folder that holds config/.
  const Config r = Config::load(d + "/root/config/synth/stage1.yaml");
  EXPECT_EQ(r.get_string("data_root"), d + "/root/data/set");
  EXPECT_EQ(Config::path_base(d + "/root/config/synth/stage1.yaml"), d + "/root");
  // Overrides: relative to the working directory.
  Config o = c;
  o.set("save_path", "elsewhere/run");
  EXPECT_EQ(o.get_string("save_path"), (fs::current_path() / "elsewhere/run").string());
  o.set("resume", "auto");
  EXPECT_EQ(o.get_string("resume"), "auto");
  // Saved, the config means the same from anywhere.
  fs::create_directories(d + "/copy");
  o.save(d + "/copy/config.yaml");
  const Config back = Config::load(d + "/copy/config.yaml");
  EXPECT_EQ(back.get_string("data_root"), d + "/data/set");
  EXPECT_EQ(back.get_string("laplacian_mesh"), d + "/data/set/face.ply");
  // A dataset moved elsewhere takes every path inside it along; others stay.
  Config m = c;
  m.rebase_paths(d + "/data/set/", "/tmp/moved");
  EXPECT_EQ(m.get_string("data_root"), "/tmp/moved");
  EXPECT_EQ(m.get_string("laplacian_mesh"), "/tmp/moved/face.ply");
  EXPECT_EQ(m.get_string("save_path"), d + "/runs/s1");
  EXPECT_EQ(m.get_string("vqvae_pretrained_path"), "/abs/s1.pth.tar");
}
