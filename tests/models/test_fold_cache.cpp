// The on-disk cache of the folded feedback matrix (issue 21): an entry is used only under the
// content key of the weights it was computed from, and a damaged one is recomputed.
#include <gtest/gtest.h>

#include <torch/torch.h>
#include <xxhash.h>

#include <cstdlib>
#include <filesystem>
#include <cstring>
#include <fstream>
#include <optional>

#include "codetalker/infer/bench.h"
#include "codetalker/infer/engine.h"
#include "codetalker/infer/fold_cache.h"
#include "codetalker/io/file.h"
#include "test_support.h"

using namespace codetalker;
namespace fs = std::filesystem;

namespace {

CodeTalker synth_model() { return infer::random_model(test::source_dir() + "/config/synth/stage2.yaml", 7); }

std::vector<uint8_t> bytes_of(const std::string& path) { return io::read_file(path); }

void put_bytes(const std::string& path, const std::vector<uint8_t>& b) {
  std::ofstream(path, std::ios::binary | std::ios::trunc).write(reinterpret_cast<const char*>(b.data()), b.size());
}

constexpr size_t kHeader = 8 + 32 + 8 + 8 + 8;  // magic, key, rows, cols, payload hash

}  // namespace

TEST(FoldCache, ComputedOnceThenReadUnderItsKey) {
  torch::NoGradGuard ng;
  const std::string dir = test::temp_dir("fold_cache_read");
  CodeTalker m = synth_model();
  auto [w0, b0] = infer::folded_feedback(m);
  const std::string key = infer::fold_cache_key(m);
  ASSERT_EQ(key.size(), 32u);
  auto [w1, b1] = infer::cached_folded_feedback(m, dir);
  EXPECT_TRUE(torch::equal(w0, w1) && torch::equal(b0, b1));
  const std::string entry = dir + "/fold-" + key + ".bin";
  ASSERT_TRUE(fs::exists(entry));
  EXPECT_EQ(fs::file_size(entry), kHeader + sizeof(float) * (w0.numel() + b0.numel()));

  // A valid entry is what is returned: forge one (other values, their own payload hash).
  auto bytes = bytes_of(entry);
  float* payload = reinterpret_cast<float*>(bytes.data() + kHeader);
  const size_t n = static_cast<size_t>(w0.numel() + b0.numel());
  for (size_t i = 0; i < n; ++i) payload[i] = static_cast<float>(i % 7) - 3.f;
  const uint64_t h = XXH3_64bits(payload, n * sizeof(float));
  std::memcpy(bytes.data() + kHeader - 8, &h, 8);
  put_bytes(entry, bytes);
  auto [w2, b2] = infer::cached_folded_feedback(m, dir);
  EXPECT_EQ(w2.flatten()[5].item<float>(), 2.f);
  EXPECT_FALSE(torch::equal(w0, w2));

  // And EngineWeights::prepare goes through the cache named by the environment.
  setenv("CODETALKER_CACHE_DIR", dir.c_str(), 1);
  auto ew = infer::EngineWeights::prepare(m, false);
  unsetenv("CODETALKER_CACHE_DIR");
  EXPECT_TRUE(torch::equal(ew->fold_w, w2));
}

TEST(FoldCache, ChangedWeightsNeverMeetAStaleEntry) {
  torch::NoGradGuard ng;
  const std::string dir = test::temp_dir("fold_cache_stale");
  CodeTalker m = synth_model();
  const std::string k0 = infer::fold_cache_key(m);
  infer::cached_folded_feedback(m, dir);
  // One element of either matrix or either bias changes the key and the result.
  auto out = m->autoencoder->decoder->output();
  for (torch::Tensor t : {out->weight, out->bias, m->vertice_map->weight, m->vertice_map->bias}) {
    const float kept = t.view(-1)[3].item<float>();
    t.view(-1)[3] += 0.25f;
    const std::string k = infer::fold_cache_key(m);
    EXPECT_NE(k, k0);
    auto [w, b] = infer::cached_folded_feedback(m, dir);
    auto [wr, br] = infer::folded_feedback(m);
    EXPECT_TRUE(torch::equal(w, wr) && torch::equal(b, br));
    EXPECT_TRUE(fs::exists(dir + "/fold-" + k + ".bin"));
    t.view(-1)[3] = kept;
  }
  EXPECT_EQ(infer::fold_cache_key(m), k0);  // the same bytes, the same key
}

TEST(FoldCache, DamagedEntriesAreRecomputedAndRewritten) {
  torch::NoGradGuard ng;
  const std::string dir = test::temp_dir("fold_cache_damaged");
  CodeTalker m = synth_model();
  auto [w0, b0] = infer::folded_feedback(m);
  infer::cached_folded_feedback(m, dir);
  const std::string entry = dir + "/fold-" + infer::fold_cache_key(m) + ".bin";
  const auto good = bytes_of(entry);
  auto flipped = good;
  flipped[kHeader + 100] ^= 0x40;  // a payload byte: its hash fails
  auto truncated = std::vector<uint8_t>(good.begin(), good.end() - 4);
  auto longer = good;
  longer.push_back(0);
  auto wrong_key = good;
  wrong_key[8] = wrong_key[8] == 'a' ? 'b' : 'a';
  for (const auto* bad : {&flipped, &truncated, &longer, &wrong_key}) {
    put_bytes(entry, *bad);
    auto [w, b] = infer::cached_folded_feedback(m, dir);
    EXPECT_TRUE(torch::equal(w, w0) && torch::equal(b, b0));
    EXPECT_EQ(bytes_of(entry), good);
  }
}

TEST(FoldCache, NoFolderMeansNoFileAndAnUnwritableOneIsNoError) {
  torch::NoGradGuard ng;
  CodeTalker m = synth_model();
  auto [w0, b0] = infer::folded_feedback(m);
  auto [w1, b1] = infer::cached_folded_feedback(m, "");
  EXPECT_TRUE(torch::equal(w0, w1) && torch::equal(b0, b1));
  const std::string file = test::temp_dir("fold_cache_unwritable") + "/a_file";
  put_bytes(file, {1, 2, 3});
  auto [w2, b2] = infer::cached_folded_feedback(m, file + "/cache");  // a folder under a file
  EXPECT_TRUE(torch::equal(w0, w2) && torch::equal(b0, b2));
}

TEST(FoldCache, FolderFromTheEnvironment) {
  auto keep = [](const char* n) { const char* v = std::getenv(n); return v ? std::optional<std::string>(v) : std::nullopt; };
  const auto ct = keep("CODETALKER_CACHE_DIR"), xdg = keep("XDG_CACHE_HOME"), home = keep("HOME");
  setenv("CODETALKER_CACHE_DIR", "/x/ct", 1);
  setenv("XDG_CACHE_HOME", "/x/xdg", 1);
  setenv("HOME", "/x/home", 1);
  EXPECT_EQ(infer::default_cache_dir(), "/x/ct");
  setenv("CODETALKER_CACHE_DIR", "off", 1);
  EXPECT_EQ(infer::default_cache_dir(), "");
  unsetenv("CODETALKER_CACHE_DIR");
  EXPECT_EQ(infer::default_cache_dir(), "/x/xdg/codetalker");
  unsetenv("XDG_CACHE_HOME");
  EXPECT_EQ(infer::default_cache_dir(), "/x/home/.cache/codetalker");
  unsetenv("HOME");
  EXPECT_EQ(infer::default_cache_dir(), "");
  auto restore = [](const char* n, const std::optional<std::string>& v) { v ? setenv(n, v->c_str(), 1) : unsetenv(n); };
  restore("CODETALKER_CACHE_DIR", ct);
  restore("XDG_CACHE_HOME", xdg);
  restore("HOME", home);
}
