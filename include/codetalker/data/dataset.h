// The CodeTalker dataset layout, splits and conditioning (the released data loader's):
// <root>/<wav_path>/<subject>_<sentence>.wav, <root>/<vertices_path>/<same>.npy,
// <root>/<template_file> (pickle of subject -> (V,3) array).
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "codetalker/io/array.h"

namespace codetalker::data {

enum class Split { Train, Val, Test };
const char* split_name(Split s);

struct DatasetSpec {
  std::string dataset = "vocaset";  // "vocaset" (60 fps files, [::2] on load) or "BIWI"
  std::string data_root;
  std::string wav_path = "wav";
  std::string vertices_path = "vertices_npy";
  std::string template_file = "templates.pkl";
  bool read_audio = false;
  std::vector<std::string> train_subjects, val_subjects, test_subjects;
  bool is_vocaset() const { return dataset == "vocaset"; }
};

// "FaceTalk_170728_03272_TA_sentence01" -> subject "FaceTalk_170728_03272_TA", sentence 1.
std::string subject_of(const std::string& stem);
int sentence_of(const std::string& stem);  // int of the last two characters; -1 if not digits
// Inclusive sentence ranges of the released splits.
bool in_split(const std::string& dataset, Split s, int sentence);

struct Sample {
  std::string stem;      // file name without extension
  std::string subject;
  int sentence = 0;
  std::string wav_file;       // absolute/relative path
  std::string vertices_file;
};

class Dataset {
 public:
  // Lists the samples of the layout (both the wav and the npy must exist) and
  // loads templates. Throws FormatError naming the folder/file when the layout is wrong.
  explicit Dataset(DatasetSpec spec);

  const DatasetSpec& spec() const { return spec_; }
  // Samples of a split, sorted by stem (the original walks the folder in OS order).
  const std::vector<Sample>& samples(Split s) const;
  // Vertex frames (T, V*3) float32, VOCASET decimated to 30 fps ([::2]).
  io::Array load_vertices(const Sample& s) const;
  // Template of a subject as (V*3) float32.
  const io::Array& template_of(const std::string& subject) const;
  int64_t vertex_dim() const;  // V*3 of the templates

  // Index of a subject in train_subjects, or -1 (unseen subject).
  int train_index(const std::string& subject) const;
  // Conditions for a test/val sequence: itself when seen in training, otherwise every training subject.
  std::vector<int> conditions_for(const std::string& subject) const;
  // One-hot row of length train_subjects.size().
  std::vector<float> one_hot(int train_index) const;

 private:
  DatasetSpec spec_;
  std::map<std::string, io::Array> templates_;
  std::vector<Sample> splits_[3];
};

}  // namespace codetalker::data
