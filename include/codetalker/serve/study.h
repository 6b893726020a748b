// A user study (supplement Fig. 3; docs/STUDY.md): pairs of videos of two methods'
// animations of the same clip, judged by participants with A/B questions.
// study.yaml describes it; `make_study` renders the videos and writes it.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace codetalker::serve {

struct StudyVideo {
  std::string method;  // e.g. "CodeTalker"
  std::string video;   // relative to the study folder, e.g. "videos/clip01_a.mp4"
};

struct StudyPair {
  std::string id;  // [A-Za-z0-9_.-], unique
  StudyVideo a, b;
};

struct Study {
  std::string title = "Speech-driven 3D facial animation";
  std::string instructions;
  std::vector<std::string> questions;
  int max_plays = 3;
  std::vector<StudyPair> pairs;
  std::string dir;  // folder of study.yaml (absolute); videos resolve against it
  // Absolute path of a pair's video.
  std::string video_path(const StudyVideo& v) const;
  // Identifies pair ids, methods, videos and questions: a database made for
  // one study refuses to be reused with another.
  std::string fingerprint() const;
};

// 64-bit FNV-1a of `s` as 16 lower-case hex digits (identifiers, not security).
std::string fnv1a_hex(const std::string& s);

// The paper's two questions and instructions (the defaults of make_study).
std::vector<std::string> default_questions();
std::string default_instructions();

// Reads and validates study.yaml: at least one question and one pair; pair
// ids unique and of [A-Za-z0-9_.-]; each pair's two methods differ; video
// paths relative, without "..", naming existing regular files; 1 <= max_plays
// <= 100. FormatError naming the file and the problem otherwise.
Study load_study(const std::string& path);

// Writes study.yaml atomically (the `dir` member is not written).
void write_study(const std::string& path, const Study& study);

struct MakeStudyOptions {
  std::string a_dir, b_dir;      // predictions: <clip>.npy (T, V*3) or (T, V, 3)
  std::string name_a, name_b;    // method names
  std::string mesh;              // template mesh (.ply/.obj) whose faces are drawn
  std::string wav_dir;           // <clip>.wav; "<stem>_condition_<s>.npy" also finds <stem>.wav
  std::string dataset;           // vocaset | BIWI: camera and fps ("" = from the vertex count)
  int clips = 0;                 // 0 = every clip found in both folders, else the first N (sorted)
  int size = 480;                // video size in pixels (square)
  int max_plays = 3;
  std::string title, instructions;          // "" = defaults
  std::vector<std::string> questions;       // empty = the paper's two
  std::string out;               // study folder: study.yaml + videos/
  bool quiet = false;
};

// Renders both methods' animation of each clip that both folders hold (same
// file name) with the clip's speech into <out>/videos/<id>_a.mp4 and _b.mp4
// and writes <out>/study.yaml. Throws codetalker::Error naming the file on bad
// input (missing wav, wrong vertex count, no common clip, ...). Returns the study.
Study make_study(const MakeStudyOptions& options);

}  // namespace codetalker::serve
