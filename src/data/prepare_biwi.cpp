// BIWI: faces/<subject>/<sentence>/*.vl (or per-sentence tar archives) +
// rigid_scans/<subject>.obj + videos/<subject>_<sentence>.flv
// -> vertices_npy/, wav/, templates.pkl, BIWI.ply (the released preprocessing).
#include <archive.h>
#include <archive_entry.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <map>
#include <memory>
#include <set>

#include "codetalker/data/prepare.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "codetalker/progress.h"
#include "prepare_internal.h"

namespace codetalker::data {

using detail::add_issue;
using Sev = PrepareIssue::Severity;

// ---- .vl frames ----

VlFrame parse_vl(const uint8_t* data, size_t size, const std::string& name) {
  auto le = [&](int bytes) {
    uint64_t v = 0;
    for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | data[i];
    return v;
  };
  if (size < 4) throw FormatError(name, "too short for a .vl frame (" + std::to_string(size) + " bytes)");
  VlFrame f;
  const uint64_t n32 = le(4);
  const uint64_t n64 = size >= 8 ? le(8) : 0;
  if (n32 <= (size - 4) / 12 && 4 + 12 * n32 == size) {
    f.header_bytes = 4;
    f.num_vertices = int64_t(n32);
  } else if (size >= 8 && n64 <= (size - 8) / 12 && 8 + 12 * n64 == size) {
    f.header_bytes = 8;
    f.num_vertices = int64_t(n64);
  } else {
    throw FormatError(name, "vertex count header (" + std::to_string(n32) + " as 4 bytes" +
                                (size >= 8 ? ", " + std::to_string(n64) + " as 8 bytes" : std::string()) +
                                ") does not match the file size of " + std::to_string(size) +
                                " bytes (expected header + 12 bytes per vertex)");
  }
  if (f.num_vertices == 0) throw FormatError(name, "frame has no vertices");
  f.xyz.resize(size_t(f.num_vertices) * 3);
  std::memcpy(f.xyz.data(), data + f.header_bytes, f.xyz.size() * sizeof(float));
  for (float v : f.xyz)
    if (!std::isfinite(v)) throw FormatError(name, "non-finite vertex coordinate");
  return f;
}

VlFrame read_vl(const std::string& path) {
  const auto bytes = io::read_file(path, uint64_t(1) << 30);
  return parse_vl(bytes.data(), bytes.size(), path);
}

std::vector<uint8_t> vl_bytes(const std::vector<float>& xyz, int header_bytes) {
  if (header_bytes != 4 && header_bytes != 8) throw Error("vl_bytes: header must be 4 or 8 bytes");
  if (xyz.size() % 3) throw Error("vl_bytes: coordinates not a multiple of 3");
  const uint64_t n = xyz.size() / 3;
  std::vector<uint8_t> b(size_t(header_bytes) + xyz.size() * 4);
  for (int i = 0; i < header_bytes; ++i) b[size_t(i)] = uint8_t((n >> (8 * i)) & 0xff);
  std::memcpy(b.data() + header_bytes, xyz.data(), xyz.size() * 4);
  return b;
}

int64_t vl_frame_number(const std::string& filename) {
  std::string stem = filename.substr(filename.find_last_of('/') == std::string::npos ? 0 : filename.find_last_of('/') + 1);
  const size_t dot = stem.find_last_of('.');
  if (dot != std::string::npos) stem = stem.substr(0, dot);
  size_t end = stem.size();
  while (end > 0 && !std::isdigit(static_cast<unsigned char>(stem[end - 1]))) --end;
  if (end == 0) return -1;
  size_t begin = end;
  while (begin > 0 && std::isdigit(static_cast<unsigned char>(stem[begin - 1]))) --begin;
  if (end - begin > 15) return -1;
  return std::stoll(stem.substr(begin, end - begin));
}

// ---- geometry ----

double surface_area(const std::vector<double>& xyz, const std::vector<int32_t>& faces) {
  const int64_t V = int64_t(xyz.size() / 3);
  double area = 0.0;
  for (size_t f = 0; f + 2 < faces.size(); f += 3) {
    const int32_t a = faces[f], b = faces[f + 1], c = faces[f + 2];
    if (a < 0 || b < 0 || c < 0 || a >= V || b >= V || c >= V) throw Error("surface_area: face index out of range");
    const double* p = &xyz[size_t(a) * 3];
    const double* q = &xyz[size_t(b) * 3];
    const double* r = &xyz[size_t(c) * 3];
    const double u[3] = {q[0] - p[0], q[1] - p[1], q[2] - p[2]};
    const double v[3] = {r[0] - p[0], r[1] - p[1], r[2] - p[2]};
    const double n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    area += 0.5 * std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  }
  return area;
}

void normalise_biwi_mesh(std::vector<double>& xyz, const std::vector<int32_t>& faces) {
  const size_t V = xyz.size() / 3;
  if (V == 0) throw Error("normalise_biwi_mesh: empty mesh");
  double mean[3] = {0, 0, 0};
  for (size_t i = 0; i < V; ++i) {
    xyz[3 * i + 1] = -xyz[3 * i + 1];  // rotation by pi about x
    xyz[3 * i + 2] = -xyz[3 * i + 2];
    for (int k = 0; k < 3; ++k) mean[k] += xyz[3 * i + size_t(k)];
  }
  for (double& m : mean) m /= double(V);
  for (size_t i = 0; i < V; ++i)
    for (int k = 0; k < 3; ++k) xyz[3 * i + size_t(k)] -= mean[k];
  const double area = surface_area(xyz, faces);
  if (!(area > 0) || !std::isfinite(area)) throw Error("normalise_biwi_mesh: surface area is zero or not finite");
  const double s = 1.0 / std::sqrt(area);
  for (double& v : xyz) v *= s;
}

namespace {

struct RawFrame {
  int64_t number = -1;
  std::string name;           // path or archive:member, for messages
  std::string path;           // file on disk ("" when bytes holds it)
  std::vector<uint8_t> bytes;
};

bool ends_with(const std::string& s, const std::string& suf) {
  if (s.size() < suf.size()) return false;
  for (size_t i = 0; i < suf.size(); ++i)
    if (std::tolower(static_cast<unsigned char>(s[s.size() - suf.size() + i])) != suf[i]) return false;
  return true;
}

// Archive suffix of `name`, or "".
std::string archive_suffix(const std::string& name) {
  for (const char* s : {".tar.gz", ".tar.bz2", ".tar.xz", ".tgz", ".tar"})
    if (ends_with(name, s) && name.size() > std::strlen(s)) return s;
  return "";
}

struct ArchiveCloser {
  void operator()(archive* a) const { archive_read_free(a); }
};

// A sequence's frames held in memory at once (archive members are inflated before sorting):
// 1 GiB is ~3,800 BIWI frames (23,370 vertices), 150 s at 25 fps.
constexpr uint64_t kMaxArchiveFrameBytes = uint64_t(1) << 30;

// All *.vl members of a tar archive (plain, gzip, bzip2 or xz) whose template has V vertices.
// Only libarchive's built-in decompressors are enabled: a filter it would run as an external
// program (ARCHIVE_WARN) is refused. Each member's stated size must be that of a V-vertex
// frame, and the sum is capped, before anything is inflated.
std::vector<RawFrame> read_archive_frames(const std::string& path, int64_t V) {
  std::unique_ptr<archive, ArchiveCloser> a(archive_read_new());
  const struct {
    const char* name;
    int (*enable)(archive*);
  } filters[] = {{"gzip", archive_read_support_filter_gzip},
                 {"bzip2", archive_read_support_filter_bzip2},
                 {"xz", archive_read_support_filter_xz}};
  for (const auto& f : filters)
    if (f.enable(a.get()) != ARCHIVE_OK)
      throw FormatError(path, std::string("this libarchive has no built-in ") + f.name +
                                  " decompressor (an external program is not run)");
  archive_read_support_format_tar(a.get());
  archive_read_support_format_gnutar(a.get());
  if (archive_read_open_filename(a.get(), path.c_str(), 1 << 16) != ARCHIVE_OK)
    throw FormatError(path, std::string("cannot open archive: ") + archive_error_string(a.get()));
  const la_int64_t frame4 = 4 + 12 * la_int64_t(V), frame8 = 8 + 12 * la_int64_t(V);
  std::vector<RawFrame> frames;
  uint64_t total = 0;
  archive_entry* e = nullptr;
  for (;;) {
    const int r = archive_read_next_header(a.get(), &e);
    if (r == ARCHIVE_EOF) break;
    if (r != ARCHIVE_OK && r != ARCHIVE_WARN)
      throw FormatError(path, std::string("corrupt archive: ") + archive_error_string(a.get()));
    const std::string member = archive_entry_pathname(e) ? archive_entry_pathname(e) : "";
    if (archive_entry_filetype(e) != AE_IFREG || !ends_with(member, ".vl")) continue;
    const la_int64_t size = archive_entry_size(e);
    if (size != frame4 && size != frame8)
      throw FormatError(path + ":" + member, "member of " + std::to_string(size) + " bytes is not a frame of the template's " +
                                                 std::to_string(V) + " vertices (" + std::to_string(frame4) + " or " +
                                                 std::to_string(frame8) + " bytes)");
    total += uint64_t(size);
    if (total > kMaxArchiveFrameBytes)
      throw FormatError(path, "frames inflate to more than " + std::to_string(kMaxArchiveFrameBytes >> 20) +
                                  " MiB (" + std::to_string(frames.size() + 1) + " frames so far); not read");
    RawFrame f;
    f.name = path + ":" + member;
    f.number = vl_frame_number(member);
    f.bytes.resize(size_t(size));
    size_t got = 0;
    while (got < f.bytes.size()) {
      const la_ssize_t n = archive_read_data(a.get(), f.bytes.data() + got, f.bytes.size() - got);
      if (n < 0) throw FormatError(path, "corrupt archive: member " + member + ": " + archive_error_string(a.get()));
      if (n == 0) throw FormatError(path, "corrupt archive: member " + member + " is truncated");
      got += size_t(n);
    }
    frames.push_back(std::move(f));
  }
  return frames;
}

struct BiwiSequence {
  std::string subject, sentence;
  std::string dir, archive;  // one of them
};

}  // namespace

PrepareReport prepare_biwi(const std::string& raw_dir, const std::string& out_dir, const PrepareOptions& opts) {
  PrepareReport rep;
  rep.dataset = "biwi";
  if (opts.biwi_vertex_dtype != io::DType::F32 && opts.biwi_vertex_dtype != io::DType::F64)
    throw Error("prepare biwi: vertex dtype must be float32 or float64");
  const std::string faces_dir = raw_dir + "/faces", scans_dir = raw_dir + "/rigid_scans",
                    video_dir = raw_dir + "/videos";
  if (!detail::is_dir(faces_dir)) throw FormatError(faces_dir, "missing (expected in the raw BIWI folder " + raw_dir + ")");
  if (!detail::is_dir(scans_dir)) throw FormatError(scans_dir, "missing (expected in the raw BIWI folder " + raw_dir + ")");

  // Discover sequences.
  std::vector<BiwiSequence> seqs;
  std::vector<std::string> subject_names;
  for (const auto& subj : detail::list_dir(faces_dir)) {
    const std::string sdir = faces_dir + "/" + subj;
    if (!detail::is_dir(sdir)) continue;
    subject_names.push_back(subj);
    std::map<std::string, BiwiSequence> found;
    for (const auto& n : detail::list_dir(sdir)) {
      const std::string p = sdir + "/" + n;
      if (detail::is_dir(p)) {
        found[n] = BiwiSequence{subj, n, p, ""};
      } else if (const std::string suf = archive_suffix(n); !suf.empty()) {
        const std::string sent = n.substr(0, n.size() - suf.size());
        if (!found.count(sent)) found[sent] = BiwiSequence{subj, sent, "", p};
      }
    }
    for (auto& kv : found) seqs.push_back(kv.second);
  }

  const std::string vdir = out_dir + "/vertices_npy", wdir = out_dir + "/wav";
  detail::make_dirs(vdir);
  detail::make_dirs(wdir);
  io::remove_stale_temporaries(vdir);
  io::remove_stale_temporaries(wdir);
  io::remove_stale_temporaries(out_dir);

  // Templates.
  struct Template {
    io::Mesh mesh;
    std::vector<double> normalised;
  };
  std::map<std::string, Template> templates;
  for (const auto& subj : subject_names) {
    const std::string p = scans_dir + "/" + subj + ".obj";
    if (!detail::is_file(p)) {
      add_issue(rep, Sev::Error, "", p, "missing template: the sequences of " + subj + " are not prepared");
      continue;
    }
    try {
      Template t;
      t.mesh = io::read_obj(p);
      if (t.mesh.num_faces() == 0) throw FormatError(p, "template has no faces (needed for the surface area)");
      t.normalised.assign(t.mesh.vertices.begin(), t.mesh.vertices.end());
      normalise_biwi_mesh(t.normalised, t.mesh.faces);
      templates[subj] = std::move(t);
    } catch (const Error& e) {
      add_issue(rep, Sev::Error, "", p, std::string(e.what()) + " (the sequences of " + subj + " are not prepared)");
    }
  }
  if (!templates.empty()) {
    std::map<std::string, io::Array> arrays;
    for (const auto& [subj, t] : templates)
      arrays[subj] = io::Array::from_doubles(t.normalised, {t.mesh.num_vertices(), 3}, io::DType::F64);
    io::pickle::save_array_dict(out_dir + "/templates.pkl", arrays);
    const auto& first = *templates.begin();
    for (const auto& [subj, t] : templates)
      if (t.mesh.faces != first.second.mesh.faces)
        add_issue(rep, Sev::Warning, "", scans_dir + "/" + subj + ".obj",
                  "faces differ from those of " + first.first + ".obj (BIWI.ply uses " + first.first + "'s)");
    io::Mesh ply;
    ply.vertices.assign(first.second.normalised.begin(), first.second.normalised.end());
    ply.faces = first.second.mesh.faces;
    io::write_ply(out_dir + "/BIWI.ply", ply, true);
  }

  std::set<std::string> done_names, subjects;
  Progress progress("prepare biwi", int64_t(seqs.size()), "sequences", opts.quiet);
  for (const BiwiSequence& q : seqs) {
    const std::string name = q.subject + "_" + q.sentence;
    const std::string src = q.dir.empty() ? q.archive : q.dir;
    if (const std::string why = detail::unsafe_name_reason(q.subject) + detail::unsafe_name_reason(q.sentence);
        !why.empty()) {
      add_issue(rep, Sev::Error, name, src, why + ": not a safe file name; sequence skipped");
      progress.step();
      continue;
    }
    auto tit = templates.find(q.subject);
    bool have_vertices = false;
    if (tit == templates.end()) {
      // reported once with the template
    } else {
      try {
        const Template& t = tit->second;
        const int64_t V = t.mesh.num_vertices();
        std::vector<RawFrame> frames;
        if (!q.dir.empty()) {
          for (const auto& n : detail::list_dir(q.dir)) {
            if (!ends_with(n, ".vl")) continue;
            RawFrame f;
            f.path = f.name = q.dir + "/" + n;
            f.number = vl_frame_number(n);
            frames.push_back(std::move(f));
          }
        } else {
          frames = read_archive_frames(q.archive, V);
        }
        if (frames.empty()) throw FormatError(src, "no .vl frames");
        for (const auto& f : frames)
          if (f.number < 0) throw FormatError(f.name, "no frame number in the file name");
        std::sort(frames.begin(), frames.end(), [](const RawFrame& a, const RawFrame& b) { return a.number < b.number; });
        std::vector<int64_t> nums;
        for (size_t i = 0; i < frames.size(); ++i) {
          if (i && frames[i].number == frames[i - 1].number)
            throw FormatError(frames[i].name, "duplicate frame number " + std::to_string(frames[i].number) +
                                                  " (also " + frames[i - 1].name + ")");
          nums.push_back(frames[i].number);
        }
        const std::string gaps = detail::describe_gaps(nums);
        if (!gaps.empty() && !opts.allow_gaps) throw FormatError(src, gaps + "; not written (--allow-gaps writes it)");
        if (!gaps.empty()) add_issue(rep, Sev::Warning, name, src, gaps);
        const int64_t T = int64_t(frames.size());
        const std::string out = vdir + "/" + name + ".npy";
        if (!opts.force && detail::npy_has_shape(out, {T, V * 3})) {
          ++rep.skipped_finished;
        } else {
          io::Array seq = io::Array::zeros(opts.biwi_vertex_dtype, {T, V * 3});
          std::vector<double> xyz;
          for (int64_t i = 0; i < T; ++i) {
            RawFrame& f = frames[size_t(i)];
            const VlFrame vl = f.path.empty() ? parse_vl(f.bytes.data(), f.bytes.size(), f.name) : read_vl(f.path);
            if (vl.num_vertices != V)
              throw FormatError(f.name, "inconsistent vertex count: frame has " + std::to_string(vl.num_vertices) +
                                            " vertices, template " + q.subject + ".obj has " + std::to_string(V));
            xyz.assign(vl.xyz.begin(), vl.xyz.end());
            normalise_biwi_mesh(xyz, t.mesh.faces);
            if (opts.biwi_vertex_dtype == io::DType::F64) {
              std::memcpy(seq.mutable_bytes() + size_t(i) * xyz.size() * 8, xyz.data(), xyz.size() * 8);
            } else {
              float* dst = reinterpret_cast<float*>(seq.mutable_bytes()) + size_t(i) * xyz.size();
              for (size_t k = 0; k < xyz.size(); ++k) dst[k] = float(xyz[k]);
            }
            std::vector<uint8_t>().swap(f.bytes);
          }
          io::write_npy(out, seq);
          ++rep.written;
        }
        ++rep.sequences;
        rep.frames += T;
        subjects.insert(q.subject);
        have_vertices = true;
      } catch (const FormatError& e) {
        add_issue(rep, Sev::Error, name, e.path(), std::string(e.what()).substr(e.path().empty() ? 0 : e.path().size() + 2));
      } catch (const Error& e) {
        add_issue(rep, Sev::Error, name, src, e.what());
      }
    }
    done_names.insert(name);
    // ---- audio ----
    const std::string video = video_dir + "/" + name + ".flv";
    if (!detail::is_file(video)) {
      if (have_vertices) rep.missing_audio.push_back(name);
    } else {
      const std::string out = wdir + "/" + name + ".wav";
      try {
        bool finished = false;
        if (!opts.force && detail::is_file(out)) {
          try {
            const io::AudioInfo info = io::audio_info(out);
            finished = info.sample_rate == opts.biwi_sample_rate && info.channels == 1 && info.frames > 0;
            if (finished) rep.audio_seconds += double(info.frames) / info.sample_rate;
          } catch (const Error&) {
            finished = false;
          }
        }
        if (!finished) {
          const DecodedAudio a = decode_audio(video, opts.biwi_sample_rate, "flv");
          if (a.samples.empty()) throw FormatError(video, "audio stream decodes to no samples");
          io::Array s = io::Array::zeros(io::DType::I16, {int64_t(a.samples.size())});
          std::memcpy(s.mutable_bytes(), a.samples.data(), a.samples.size() * 2);
          const auto bytes = scipy_wav_bytes(s, a.sample_rate);
          io::write_file_atomic(out, bytes.data(), bytes.size());
          rep.audio_seconds += double(a.samples.size()) / a.sample_rate;
        }
        ++rep.wavs;
      } catch (const FormatError& e) {
        add_issue(rep, Sev::Error, name, e.path(), std::string(e.what()).substr(e.path().empty() ? 0 : e.path().size() + 2));
      } catch (const Error& e) {
        add_issue(rep, Sev::Error, name, video, e.what());
      }
    }
    progress.step();
  }
  progress.finish();
  if (detail::is_dir(video_dir)) {
    for (const auto& n : detail::list_dir(video_dir)) {
      if (!ends_with(n, ".flv")) continue;
      const std::string stem = n.substr(0, n.size() - 4);
      if (!done_names.count(stem)) rep.missing_frames.push_back(stem);
    }
  } else {
    add_issue(rep, Sev::Warning, "", video_dir, "missing: no audio extracted");
  }
  rep.subjects.assign(subjects.begin(), subjects.end());
  return rep;
}

}  // namespace codetalker::data
