#include "codetalker/data/dataset.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <filesystem>

#include "codetalker/io/error.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"

namespace fs = std::filesystem;

namespace codetalker::data {

const char* split_name(Split s) {
  switch (s) {
    case Split::Train: return "train";
    case Split::Val: return "val";
    case Split::Test: return "test";
  }
  return "?";
}

std::string subject_of(const std::string& stem) {
  auto p = stem.rfind('_');
  return p == std::string::npos ? std::string() : stem.substr(0, p);
}

int sentence_of(const std::string& stem) {
  if (stem.size() < 2) return -1;
  const char a = stem[stem.size() - 2], b = stem[stem.size() - 1];
  // Python's int() of the last two characters; a lone digit after '_'/'e' is not a sentence id.
  if (!std::isdigit(static_cast<unsigned char>(b))) return -1;
  if (std::isdigit(static_cast<unsigned char>(a))) return (a - '0') * 10 + (b - '0');
  return -1;
}

bool in_split(const std::string& dataset, Split s, int n) {
  if (dataset == "vocaset") {
    switch (s) {
      case Split::Train: return n >= 1 && n <= 40;
      case Split::Val: case Split::Test: return n >= 21 && n <= 40;
    }
  } else if (dataset == "BIWI") {
    switch (s) {
      case Split::Train: return n >= 1 && n <= 32;
      case Split::Val: return n >= 33 && n <= 36;
      case Split::Test: return n >= 37 && n <= 40;
    }
  }
  throw Error("unknown dataset '" + dataset + "' (expected vocaset or BIWI)");
}

Dataset::Dataset(DatasetSpec spec) : spec_(std::move(spec)) {
  in_split(spec_.dataset, Split::Train, 1);  // validates the dataset name
  const fs::path root(spec_.data_root);
  const fs::path wav_dir = root / spec_.wav_path, vert_dir = root / spec_.vertices_path;
  const std::string tmpl = (root / spec_.template_file).string();
  if (!fs::is_directory(wav_dir)) throw FormatError(wav_dir.string(), "audio folder not found (DATA.wav_path)");
  if (!fs::is_directory(vert_dir))
    throw FormatError(vert_dir.string(), "vertices folder not found (DATA.vertices_path)");
  if (!fs::exists(tmpl)) throw FormatError(tmpl, "template file not found (DATA.template_file)");

  for (auto& kv : io::pickle::load_array_dict(tmpl)) {
    io::Array a = kv.second.astype(io::DType::F32);
    a.shape = {a.numel()};
    a.strides = {1};
    templates_.emplace(kv.first, std::move(a));
  }

  std::vector<Sample> all;
  for (const auto& e : fs::directory_iterator(wav_dir)) {
    if (!e.is_regular_file() || e.path().extension() != ".wav") continue;
    Sample s;
    s.stem = e.path().stem().string();
    s.subject = subject_of(s.stem);
    s.sentence = sentence_of(s.stem);
    s.wav_file = e.path().string();
    s.vertices_file = (vert_dir / (s.stem + ".npy")).string();
    if (!fs::exists(s.vertices_file)) continue;  // as the original: audio without motion is skipped
    all.push_back(std::move(s));
  }
  std::sort(all.begin(), all.end(), [](const Sample& a, const Sample& b) { return a.stem < b.stem; });

  const std::vector<std::string>* subjects[3] = {&spec_.train_subjects, &spec_.val_subjects, &spec_.test_subjects};
  for (const Sample& s : all) {
    for (int k = 0; k < 3; ++k) {
      const auto& list = *subjects[k];
      if (std::find(list.begin(), list.end(), s.subject) == list.end()) continue;
      if (!in_split(spec_.dataset, static_cast<Split>(k), s.sentence)) continue;
      if (!templates_.count(s.subject))
        throw FormatError(tmpl, "no template for subject '" + s.subject + "' (needed by " + s.stem + ")");
      splits_[k].push_back(s);
    }
  }
}

const std::vector<Sample>& Dataset::samples(Split s) const { return splits_[static_cast<int>(s)]; }

io::Array Dataset::load_vertices(const Sample& s) const {
  io::Array a = io::read_npy(s.vertices_file);
  if (a.ndim() != 2 && a.ndim() != 3)
    throw FormatError(s.vertices_file, "expected (T, V*3) or (T, V, 3) vertices, got shape " + a.shape_str());
  const int64_t T = a.shape[0], dim = a.numel() / std::max<int64_t>(T, 1);
  const int64_t expect = template_of(s.subject).numel();
  if (dim != expect)
    throw FormatError(s.vertices_file, "vertex dimension " + std::to_string(dim) + " does not match the template of " +
                                           s.subject + " (" + std::to_string(expect) + ")");
  if (T == 0) throw FormatError(s.vertices_file, "empty sequence (0 frames)");
  io::Array f = a.astype(io::DType::F32);
  const int64_t step = spec_.is_vocaset() ? 2 : 1;  // VOCASET files are 60 fps: keep [::2]
  const int64_t out_t = (T + step - 1) / step;
  io::Array out = io::Array::zeros(io::DType::F32, {out_t, dim});
  const float* src = f.ptr<float>();
  float* dst = reinterpret_cast<float*>(out.mutable_bytes());
  for (int64_t t = 0; t < out_t; ++t) std::copy(src + t * step * dim, src + (t * step + 1) * dim, dst + t * dim);
  for (int64_t i = 0; i < out_t * dim; ++i)
    if (!std::isfinite(dst[i])) throw FormatError(s.vertices_file, "contains NaN or infinite values");
  return out;
}

const io::Array& Dataset::template_of(const std::string& subject) const {
  auto it = templates_.find(subject);
  if (it == templates_.end())
    throw FormatError((fs::path(spec_.data_root) / spec_.template_file).string(), "no template for subject '" + subject + "'");
  return it->second;
}

int64_t Dataset::vertex_dim() const { return templates_.empty() ? 0 : templates_.begin()->second.numel(); }

int Dataset::train_index(const std::string& subject) const {
  auto it = std::find(spec_.train_subjects.begin(), spec_.train_subjects.end(), subject);
  return it == spec_.train_subjects.end() ? -1 : static_cast<int>(it - spec_.train_subjects.begin());
}

std::vector<int> Dataset::conditions_for(const std::string& subject) const {
  int i = train_index(subject);
  if (i >= 0) return {i};
  std::vector<int> all(spec_.train_subjects.size());
  for (size_t k = 0; k < all.size(); ++k) all[k] = static_cast<int>(k);
  return all;
}

std::vector<float> Dataset::one_hot(int train_index) const {
  std::vector<float> v(spec_.train_subjects.size(), 0.0f);
  if (train_index < 0 || train_index >= static_cast<int>(v.size())) throw Error("condition index out of range");
  v[train_index] = 1.0f;
  return v;
}

}  // namespace codetalker::data
