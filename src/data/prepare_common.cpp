#include <dirent.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <sstream>

#include "codetalker/io/error.h"
#include "codetalker/io/npy.h"
#include "prepare_internal.h"

namespace codetalker::data {

using detail::add_issue;

int64_t PrepareReport::errors() const {
  return std::count_if(issues.begin(), issues.end(), [](const PrepareIssue& i) {
    return i.severity == PrepareIssue::Severity::Error;
  });
}

std::string PrepareReport::summary() const {
  std::ostringstream o;
  o << "dataset:   " << dataset << "\n";
  o << "subjects:  " << subjects.size();
  if (!subjects.empty()) {
    o << " (";
    for (size_t i = 0; i < subjects.size(); ++i) o << (i ? " " : "") << subjects[i];
    o << ")";
  }
  o << "\n";
  o << "sequences: " << sequences << " (" << written << " written, " << skipped_finished
    << " already finished)\n";
  o << "frames:    " << frames << "\n";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.1f s (%.2f h)", audio_seconds, audio_seconds / 3600.0);
  o << "audio:     " << wavs << " wav files, " << buf << "\n";
  auto list = [&](const char* what, const std::vector<std::string>& v) {
    if (v.empty()) return;
    o << what << " (" << v.size() << "):";
    for (const auto& s : v) o << " " << s;
    o << "\n";
  };
  list("missing audio", missing_audio);
  list("missing frames", missing_frames);
  if (!issues.empty()) {
    o << "issues (" << issues.size() << ", " << errors() << " errors):\n";
    for (const auto& i : issues) {
      o << "  " << (i.severity == PrepareIssue::Severity::Error ? "error" : "warning");
      if (!i.sequence.empty()) o << " [" << i.sequence << "]";
      o << " " << (i.path.empty() ? "" : i.path + ": ") << i.what << "\n";
    }
  }
  return o.str();
}

// ---- scipy.io.wavfile.write, byte for byte ----

namespace {
// Little-endian header writer over a fixed buffer (a RIFF header is at most 58 bytes here).
struct HeaderWriter {
  uint8_t buf[64] = {0};
  size_t n = 0;
  void u16(uint64_t v) {
    for (int i = 0; i < 2; ++i) buf[n++] = uint8_t((v >> (8 * i)) & 0xff);
  }
  void u32(uint64_t v) {
    for (int i = 0; i < 4; ++i) buf[n++] = uint8_t((v >> (8 * i)) & 0xff);
  }
  void tag(const char* t) {
    for (int i = 0; i < 4; ++i) buf[n++] = uint8_t(t[i]);
  }
};
}  // namespace

std::vector<uint8_t> scipy_wav_bytes(const io::Array& samples, int sample_rate) {
  using io::DType;
  const DType t = samples.dtype;
  const bool is_float = t == DType::F32 || t == DType::F64;
  const bool is_int = t == DType::I8 || t == DType::I16 || t == DType::I32 || t == DType::I64 ||
                      t == DType::U8;
  if (!is_float && !is_int)
    throw Error(std::string("wav: unsupported audio dtype ") + io::dtype_name(t));
  if (samples.ndim() != 1 && samples.ndim() != 2)
    throw Error("wav: audio must be 1-D or (samples, channels), got " + samples.shape_str());
  if (sample_rate <= 0) throw Error("wav: sample rate must be positive, got " + std::to_string(sample_rate));
  const uint64_t channels = samples.ndim() == 1 ? 1 : uint64_t(samples.shape[1]);
  const uint64_t frames = uint64_t(samples.shape[0]);
  const uint64_t bytes_per_sample = io::dtype_size(t);
  const uint64_t nbytes = samples.nbytes();
  // As scipy.io.wavfile.write (scipy 1.x): RIFF, fmt (16 bytes for PCM; 18 with
  // cbSize=0 plus a fact chunk for IEEE float), data; no padding byte.
  HeaderWriter h;
  h.tag("RIFF");
  h.u32(0);  // patched below
  h.tag("WAVE");
  h.tag("fmt ");
  h.u32(is_float ? 18 : 16);
  h.u16(is_float ? 3 : 1);
  h.u16(channels);
  h.u32(uint64_t(sample_rate));
  h.u32(uint64_t(sample_rate) * bytes_per_sample * channels);
  h.u16(channels * bytes_per_sample);
  h.u16(bytes_per_sample * 8);
  if (is_float) {
    h.u16(0);
    h.tag("fact");
    h.u32(4);
    h.u32(frames);
  }
  if ((h.n - 8) + (8 + nbytes) > 0xFFFFFFFFull) throw Error("wav: data exceeds the wave file size limit");
  h.tag("data");
  h.u32(nbytes);
  const uint64_t riff = h.n + nbytes - 8;
  for (int i = 0; i < 4; ++i) h.buf[4 + i] = uint8_t((riff >> (8 * i)) & 0xff);
  std::vector<uint8_t> b(h.n + nbytes);
  std::memcpy(b.data(), h.buf, h.n);
  if (nbytes) {
    // Little-endian host assumed, as by the project's npy/ply writers.
    const io::Array c = samples.contiguous();
    std::memcpy(b.data() + h.n, c.bytes(), nbytes);
  }
  return b;
}

namespace detail {

bool is_file(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode);
}

bool is_dir(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}

void make_dirs(const std::string& path) {
  if (path.empty() || is_dir(path)) return;
  const size_t slash = path.find_last_of('/');
  if (slash != std::string::npos && slash > 0) make_dirs(path.substr(0, slash));
  if (::mkdir(path.c_str(), 0777) != 0 && errno != EEXIST)
    throw FormatError(path, std::string("cannot create directory: ") + std::strerror(errno));
}

std::vector<std::string> list_dir(const std::string& path) {
  std::vector<std::string> names;
  DIR* d = ::opendir(path.c_str());
  if (!d) throw FormatError(path, std::string("cannot list directory: ") + std::strerror(errno));
  while (dirent* e = ::readdir(d)) {
    const std::string n = e->d_name;
    if (n != "." && n != "..") names.push_back(n);
  }
  ::closedir(d);
  std::sort(names.begin(), names.end());
  return names;
}

std::string unsafe_name_reason(const std::string& name) {
  if (name.empty()) return "an empty name";
  if (name.size() > 200) return "a name longer than 200 characters";
  if (name[0] == '.') return "'" + name + "' starts with a dot";
  for (char c : name)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '.' || c == '-')) {
      std::string shown;
      for (char d : name) shown += std::isprint(static_cast<unsigned char>(d)) ? std::string(1, d) : std::string("?");
      return "'" + shown + "' has characters outside [A-Za-z0-9_.-]";
    }
  return "";
}

bool npy_has_shape(const std::string& path, const std::vector<int64_t>& shape) {
  if (!is_file(path)) return false;
  try {
    return io::map_npy(path).shape == shape;
  } catch (const Error&) {
    return false;
  }
}

bool file_has_size(const std::string& path, uint64_t size) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode) && uint64_t(st.st_size) == size;
}

void add_issue(PrepareReport& r, PrepareIssue::Severity s, const std::string& seq,
               const std::string& path, const std::string& what) {
  r.issues.push_back(PrepareIssue{s, seq, path, what});
}

std::string describe_gaps(const std::vector<int64_t>& f) {
  std::ostringstream o;
  int shown = 0;
  int64_t missing = 0;
  for (size_t i = 1; i < f.size(); ++i) {
    if (f[i] == f[i - 1] + 1) continue;
    const int64_t a = f[i - 1] + 1, b = f[i] - 1;
    missing += b - a + 1;
    if (shown++ < 5) o << (shown > 1 ? ", " : "") << a << (a == b ? "" : "-" + std::to_string(b));
  }
  if (missing == 0) return "";
  return "frame numbers not consecutive: " + std::to_string(missing) + " missing (" + o.str() +
         (shown > 5 ? ", ..." : "") + ")";
}

}  // namespace detail
}  // namespace codetalker::data
