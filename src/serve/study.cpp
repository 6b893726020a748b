#include "codetalker/serve/study.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <map>
#include <set>
#include <sstream>

#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "codetalker/progress.h"
#include "codetalker/render/animation.h"

namespace fs = std::filesystem;

namespace codetalker::serve {

std::vector<std::string> default_questions() {
  return {"Comparing the lips of two faces, which one is more in sync with the audio?",
          "Comparing the two full faces, which one looks more realistic?"};
}

std::string default_instructions() {
  return "Please turn on the sound and use headphones if you can. You will see pairs of animated faces "
         "speaking the same sentence. Play both videos of each pair (each at most a few times), then answer "
         "the questions by choosing the left or the right face. There are no right or wrong answers.";
}

std::string fnv1a_hex(const std::string& s) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

std::string Study::video_path(const StudyVideo& v) const { return (fs::path(dir) / v.video).string(); }

std::string Study::fingerprint() const {
  std::string canon;
  auto add = [&](const std::string& s) {
    canon += std::to_string(s.size());
    canon += ':';
    canon += s;
  };
  for (const auto& q : questions) add(q);
  for (const auto& p : pairs) {
    add(p.id);
    add(p.a.method);
    add(p.a.video);
    add(p.b.method);
    add(p.b.video);
  }
  return fnv1a_hex(canon);
}

namespace {

bool valid_id(const std::string& id) {
  if (id.empty() || id.size() > 128) return false;
  return std::all_of(id.begin(), id.end(), [](unsigned char c) {
    return std::isalnum(c) || c == '_' || c == '-' || c == '.';
  });
}

std::string scalar(const YAML::Node& n, const std::string& path, const std::string& what) {
  if (!n || !n.IsScalar()) throw FormatError(path, what + " must be a string");
  return n.as<std::string>();
}

StudyVideo read_video(const YAML::Node& n, const std::string& path, const std::string& where,
                      const fs::path& dir) {
  if (!n || !n.IsMap()) throw FormatError(path, where + " must be a map {method, video}");
  StudyVideo v{scalar(n["method"], path, where + ".method"), scalar(n["video"], path, where + ".video")};
  if (v.method.empty()) throw FormatError(path, where + ".method is empty");
  const fs::path rel(v.video);
  if (v.video.empty() || rel.is_absolute() || v.video.find('\\') != std::string::npos)
    throw FormatError(path, where + ".video '" + v.video + "' must be a path relative to the study folder");
  for (const auto& part : rel)
    if (part == "..") throw FormatError(path, where + ".video '" + v.video + "' must not contain '..'");
  std::error_code ec;
  if (!fs::is_regular_file(dir / rel, ec))
    throw FormatError(path, where + ".video '" + v.video + "': no such file " + (dir / rel).string());
  return v;
}

}  // namespace

Study load_study(const std::string& path) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw FormatError(path, "cannot read the study file");
  } catch (const YAML::Exception& e) {
    throw FormatError(path, std::string("not valid YAML: ") + e.what());
  }
  if (!root.IsMap()) throw FormatError(path, "a study file is a YAML map (title, instructions, questions, pairs)");
  Study s;
  s.dir = fs::absolute(fs::path(path)).parent_path().lexically_normal().string();
  try {
    if (root["title"]) s.title = scalar(root["title"], path, "title");
    s.instructions = root["instructions"] ? scalar(root["instructions"], path, "instructions") : default_instructions();
    if (root["max_plays"]) s.max_plays = root["max_plays"].as<int>();
  } catch (const YAML::Exception&) {
    throw FormatError(path, "max_plays must be an integer");
  }
  if (s.max_plays < 1 || s.max_plays > 100)
    throw FormatError(path, "max_plays must be between 1 and 100, got " + std::to_string(s.max_plays));
  const YAML::Node q = root["questions"];
  if (!q) {
    s.questions = default_questions();
  } else {
    if (!q.IsSequence() || q.size() == 0) throw FormatError(path, "questions must be a non-empty list of strings");
    for (size_t i = 0; i < q.size(); ++i) s.questions.push_back(scalar(q[i], path, "questions[" + std::to_string(i) + "]"));
  }
  if (s.questions.size() > 20) throw FormatError(path, "at most 20 questions");
  const YAML::Node pairs = root["pairs"];
  if (!pairs || !pairs.IsSequence() || pairs.size() == 0)
    throw FormatError(path, "pairs must be a non-empty list of {id, a: {method, video}, b: {method, video}}");
  std::set<std::string> ids;
  for (size_t i = 0; i < pairs.size(); ++i) {
    const std::string where = "pairs[" + std::to_string(i) + "]";
    const YAML::Node p = pairs[i];
    if (!p.IsMap()) throw FormatError(path, where + " must be a map {id, a, b}");
    StudyPair pair;
    pair.id = scalar(p["id"], path, where + ".id");
    if (!valid_id(pair.id))
      throw FormatError(path, where + ".id '" + pair.id + "' must be 1-128 characters of A-Z a-z 0-9 _ - .");
    if (!ids.insert(pair.id).second) throw FormatError(path, "pair id '" + pair.id + "' appears twice");
    pair.a = read_video(p["a"], path, where + ".a", s.dir);
    pair.b = read_video(p["b"], path, where + ".b", s.dir);
    if (pair.a.method == pair.b.method)
      throw FormatError(path, where + ": both videos are of method '" + pair.a.method + "'");
    if (pair.a.video == pair.b.video) throw FormatError(path, where + ": a and b are the same video");
    s.pairs.push_back(std::move(pair));
  }
  return s;
}

void write_study(const std::string& path, const Study& s) {
  YAML::Emitter e;
  e << YAML::BeginMap;
  e << YAML::Key << "title" << YAML::Value << YAML::DoubleQuoted << s.title;
  e << YAML::Key << "instructions" << YAML::Value << YAML::DoubleQuoted << s.instructions;
  e << YAML::Key << "questions" << YAML::Value << YAML::BeginSeq;
  for (const auto& q : s.questions) e << YAML::DoubleQuoted << q;
  e << YAML::EndSeq;
  e << YAML::Key << "max_plays" << YAML::Value << s.max_plays;
  e << YAML::Key << "pairs" << YAML::Value << YAML::BeginSeq;
  for (const auto& p : s.pairs) {
    e << YAML::Flow << YAML::BeginMap << YAML::Key << "id" << YAML::Value << p.id;
    for (const auto* v : {&p.a, &p.b}) {
      e << YAML::Key << (v == &p.a ? "a" : "b") << YAML::Value << YAML::Flow << YAML::BeginMap;
      e << YAML::Key << "method" << YAML::Value << v->method << YAML::Key << "video" << YAML::Value << v->video;
      e << YAML::EndMap;
    }
    e << YAML::EndMap;
  }
  e << YAML::EndSeq << YAML::EndMap;
  std::string text = std::string(e.c_str()) + "\n";
  io::write_file_atomic(path, text.data(), text.size());
}

namespace {

std::string sanitize_id(const std::string& stem) {
  std::string id;
  for (unsigned char c : stem) id += (std::isalnum(c) || c == '_' || c == '-' || c == '.') ? char(c) : '_';
  if (id.size() > 100) id.resize(100);
  return id.empty() ? "clip" : id;
}

std::string find_wav(const fs::path& wav_dir, const std::string& stem) {
  std::vector<std::string> stems = {stem};
  const size_t c = stem.find("_condition_");
  if (c != std::string::npos) stems.push_back(stem.substr(0, c));
  for (const auto& s : stems)
    for (const char* ext : {".wav", ".flac", ".WAV"}) {
      std::error_code ec;
      fs::path p = wav_dir / (s + ext);
      if (fs::is_regular_file(p, ec)) return p.string();
    }
  throw FormatError((wav_dir / (stem + ".wav")).string(),
                    "no speech for clip '" + stem + "' (looked for " + stems.back() + ".wav in --wav-dir)");
}

}  // namespace

Study make_study(const MakeStudyOptions& o) {
  if (o.name_a.empty() || o.name_b.empty() || o.name_a == o.name_b)
    throw Error("study make: --names needs two different method names A,B");
  if (o.out.empty()) throw Error("study make: --out STUDY folder is required");
  if (o.size < 16 || o.size > 4096 || o.size % 2) throw Error("study make: --size must be even, 16..4096");
  for (const auto* d : {&o.a_dir, &o.b_dir, &o.wav_dir}) {
    std::error_code ec;
    if (!fs::is_directory(*d, ec)) throw FormatError(*d, "not a folder");
  }
  // Clips both methods predicted: the same file name in both folders.
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(o.a_dir)) {
    if (!e.is_regular_file() || e.path().extension() != ".npy") continue;
    std::error_code ec;
    if (fs::is_regular_file(fs::path(o.b_dir) / e.path().filename(), ec)) names.push_back(e.path().filename().string());
  }
  std::sort(names.begin(), names.end());
  if (names.empty())
    throw FormatError(o.a_dir, "no clip (.npy) with the same file name in both --a and --b (" + o.b_dir + ")");
  if (o.clips > 0 && static_cast<size_t>(o.clips) < names.size()) names.resize(static_cast<size_t>(o.clips));

  const io::Mesh mesh = io::read_mesh(o.mesh);
  const render::Dataset d = render::dataset_for_mesh(o.dataset, mesh.num_vertices(), o.mesh);

  Study s;
  if (!o.title.empty()) s.title = o.title;
  s.instructions = o.instructions.empty() ? default_instructions() : o.instructions;
  s.questions = o.questions.empty() ? default_questions() : o.questions;
  s.max_plays = o.max_plays;
  if (s.max_plays < 1 || s.max_plays > 100) throw Error("study make: --max-plays must be 1..100");
  // Every clip's speech found before any video is rendered; the videos and study.yaml are
  // staged and put in place together, so a failure leaves no videos/ and no study.yaml.
  std::vector<std::string> wavs;
  for (const std::string& name : names) wavs.push_back(find_wav(o.wav_dir, fs::path(name).stem().string()));
  const fs::path out(o.out);
  io::OutputSet outputs;
  const fs::path videos = outputs.stage((out / "videos").string());
  const std::string yaml = outputs.stage((out / "study.yaml").string());
  fs::create_directories(videos);
  s.dir = fs::absolute(out).lexically_normal().string();

  std::set<std::string> ids;
  Progress progress("study make", static_cast<int64_t>(names.size()) * 2, "videos", o.quiet);
  for (size_t i = 0; i < names.size(); ++i) {
    const std::string& name = names[i];
    const std::string stem = fs::path(name).stem().string();
    std::string id = sanitize_id(stem);
    for (int k = 2; !ids.insert(id).second; ++k) id = sanitize_id(stem) + "_" + std::to_string(k);
    const io::Audio audio = io::read_audio(wavs[i]);
    StudyPair pair{id, {o.name_a, "videos/" + id + "_a.mp4"}, {o.name_b, "videos/" + id + "_b.mp4"}};
    for (int side = 0; side < 2; ++side) {
      const std::string src = (fs::path(side == 0 ? o.a_dir : o.b_dir) / name).string();
      const render::Animation anim = render::load_animation(src, mesh.num_vertices());
      render::RenderJob job;
      job.faces = mesh.faces;
      job.num_vertices = mesh.num_vertices();
      job.clips.push_back({anim.frames.data(), anim.num_frames, ""});
      job.settings = render::settings_for(d, o.size);
      job.fps = render::dataset_fps(d);
      job.audio = audio.samples;
      job.audio_sample_rate = audio.sample_rate;
      job.video_path = (videos / (id + (side == 0 ? "_a.mp4" : "_b.mp4"))).string();
      job.quiet = true;
      job.log = [](const std::string&) {};
      render::render_animation(job);
      progress.step();
    }
    s.pairs.push_back(std::move(pair));
  }
  progress.finish();
  write_study(yaml, s);
  outputs.commit();
  return s;
}

}  // namespace codetalker::serve
