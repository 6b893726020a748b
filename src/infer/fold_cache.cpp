#include "codetalker/infer/fold_cache.h"

#include <torch/torch.h>
#include <xxhash.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <vector>

#include "codetalker/infer/engine.h"
#include "codetalker/io/file.h"

namespace codetalker::infer {

namespace fs = std::filesystem;

namespace {

constexpr char kMagic[8] = {'C', 'T', 'F', 'O', 'L', 'D', '1', '\n'};
constexpr uint64_t kFormatVersion = 1;

// The four tensors the fold is computed from, float32 contiguous on the CPU (else empty).
struct FoldInputs {
  torch::Tensor wm, bm, wr, br;
  bool cacheable = false;
};

FoldInputs fold_inputs(CodeTalker& m) {
  FoldInputs in;
  in.wm = m->vertice_map->weight;
  in.bm = m->vertice_map->bias;
  auto out = m->autoencoder->decoder->output();
  in.wr = out->weight;
  in.br = out->bias;
  in.cacheable = true;
  for (const auto* t : {&in.wm, &in.bm, &in.wr, &in.br})
    if (t->defined() && (!t->device().is_cpu() || t->scalar_type() != torch::kFloat || !t->is_contiguous()))
      in.cacheable = false;
  if (!in.wm.defined() || !in.wr.defined()) in.cacheable = false;
  return in;
}

void hash_tensor(XXH3_state_t* st, const torch::Tensor& t) {
  const int64_t rank = t.defined() ? t.dim() : -1;  // an absent bias hashes as rank -1
  XXH3_128bits_update(st, &rank, sizeof rank);
  if (!t.defined()) return;
  for (int64_t d = 0; d < rank; ++d) {
    const int64_t n = t.size(d);
    XXH3_128bits_update(st, &n, sizeof n);
  }
  XXH3_128bits_update(st, t.data_ptr(), static_cast<size_t>(t.numel()) * t.element_size());
}

std::string key_of(const FoldInputs& in) {
  XXH3_state_t* st = XXH3_createState();
  if (!st) throw std::bad_alloc();
  XXH3_128bits_reset(st);
  const uint64_t header[3] = {kFormatVersion, static_cast<uint64_t>(kFoldBlock), sizeof(float)};
  XXH3_128bits_update(st, header, sizeof header);
  for (const auto* t : {&in.wm, &in.bm, &in.wr, &in.br}) hash_tensor(st, *t);
  const XXH128_hash_t h = XXH3_128bits_digest(st);
  XXH3_freeState(st);
  char hex[33];
  std::snprintf(hex, sizeof hex, "%016llx%016llx", static_cast<unsigned long long>(h.high64),
                static_cast<unsigned long long>(h.low64));
  return hex;
}

// File layout: magic, key (32 hex), F, D (int64), XXH3-64 of the payload, payload = the (F, D)
// matrix then the F bias, float32 little-endian as in memory.
struct Header {
  char magic[8];
  char key[32];
  int64_t rows, cols;
  uint64_t payload_hash;
};

// XXH3-64 of the payload: the (F, D) matrix's bytes, then the bias's.
uint64_t payload_hash(const torch::Tensor& w, const torch::Tensor& b) {
  XXH3_state_t* st = XXH3_createState();
  if (!st) throw std::bad_alloc();
  XXH3_64bits_reset(st);
  XXH3_64bits_update(st, w.data_ptr(), static_cast<size_t>(w.numel()) * sizeof(float));
  XXH3_64bits_update(st, b.data_ptr(), static_cast<size_t>(b.numel()) * sizeof(float));
  const uint64_t h = XXH3_64bits_digest(st);
  XXH3_freeState(st);
  return h;
}

bool read_entry(const std::string& path, const std::string& key, int64_t F, int64_t D, torch::Tensor& w,
                torch::Tensor& b) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return false;
  Header h{};
  if (!f.read(reinterpret_cast<char*>(&h), sizeof h)) return false;
  if (std::memcmp(h.magic, kMagic, sizeof kMagic) != 0 || std::memcmp(h.key, key.data(), 32) != 0 ||
      h.rows != F || h.cols != D)
    return false;
  w = torch::empty({F, D});
  b = torch::empty({F});
  const auto wbytes = static_cast<std::streamsize>(F * D * sizeof(float));
  const auto bbytes = static_cast<std::streamsize>(F * sizeof(float));
  if (!f.read(static_cast<char*>(w.data_ptr()), wbytes) || !f.read(static_cast<char*>(b.data_ptr()), bbytes))
    return false;
  if (f.peek() != std::char_traits<char>::eof()) return false;  // longer than an entry: not ours
  return payload_hash(w, b) == h.payload_hash;
}

void write_entry(const std::string& dir, const std::string& path, const std::string& key, const torch::Tensor& w,
                 const torch::Tensor& b) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return;
  Header h{};
  std::memcpy(h.magic, kMagic, sizeof kMagic);
  std::memcpy(h.key, key.data(), 32);
  h.rows = w.size(0);
  h.cols = w.size(1);
  const size_t wbytes = static_cast<size_t>(w.numel()) * sizeof(float), bbytes = static_cast<size_t>(b.numel()) * sizeof(float);
  h.payload_hash = payload_hash(w, b);
  try {
    io::write_file_atomic(path, [&](std::FILE* f) {
      std::fwrite(&h, sizeof h, 1, f);
      std::fwrite(w.data_ptr(), 1, wbytes, f);
      std::fwrite(b.data_ptr(), 1, bbytes, f);
    });
  } catch (const std::exception&) {
    // A read-only or full cache folder: the fold is computed again next time.
  }
}

}  // namespace

std::string default_cache_dir() {
  if (const char* d = std::getenv("CODETALKER_CACHE_DIR")) return std::string(d) == "off" ? "" : d;
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) return (fs::path(x) / "codetalker").string();
  if (const char* home = std::getenv("HOME"); home && *home) return (fs::path(home) / ".cache" / "codetalker").string();
  return "";
}

std::string fold_cache_key(CodeTalker& m) {
  torch::NoGradGuard ng;
  auto in = fold_inputs(m);
  if (!in.cacheable) return "";
  return key_of(in);
}

std::pair<torch::Tensor, torch::Tensor> cached_folded_feedback(CodeTalker& m, const std::string& dir) {
  torch::NoGradGuard ng;
  auto in = fold_inputs(m);
  if (dir.empty() || !in.cacheable) return folded_feedback(m);
  const std::string key = key_of(in);
  const std::string path = (fs::path(dir) / ("fold-" + key + ".bin")).string();
  const int64_t F = in.wm.size(0), D = in.wr.size(1);
  torch::Tensor w, b;
  if (read_entry(path, key, F, D, w, b)) return {w, b};
  std::tie(w, b) = folded_feedback(m);
  write_entry(dir, path, key, w.contiguous(), b.contiguous());
  return {w, b};
}

}  // namespace codetalker::infer
