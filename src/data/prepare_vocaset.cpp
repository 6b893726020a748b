// VOCASET: data_verts.npy + raw_audio_fixed.pkl + subj_seq_to_idx.pkl + templates.pkl
// -> vertices_npy/, wav/, templates.pkl (as process_voca_data.py does).
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "codetalker/data/prepare.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "codetalker/progress.h"
#include "prepare_internal.h"

namespace codetalker::data {

namespace pk = io::pickle;
using detail::add_issue;
using Sev = PrepareIssue::Severity;

namespace {

// Whether `p` lies in a mapping of a file (so that MADV_DONTNEED only drops
// clean page-cache pages and never zeroes heap memory).
bool in_file_mapping(const void* p) {
  std::ifstream maps("/proc/self/maps");
  const uintptr_t a = reinterpret_cast<uintptr_t>(p);
  std::string line;
  while (std::getline(maps, line)) {
    unsigned long lo = 0, hi = 0, inode = 0;
    char perms[8] = {0};
    if (std::sscanf(line.c_str(), "%lx-%lx %7s %*s %*s %lu", &lo, &hi, perms, &inode) != 4) continue;
    if (a >= lo && a < hi) return inode != 0;
  }
  return false;
}

void release_pages(const uint8_t* begin, const uint8_t* end) {
  const uintptr_t page = uintptr_t(::sysconf(_SC_PAGESIZE));
  uintptr_t lo = reinterpret_cast<uintptr_t>(begin) & ~(page - 1);
  uintptr_t hi = (reinterpret_cast<uintptr_t>(end) + page - 1) & ~(page - 1);
  if (hi > lo) ::madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_DONTNEED);
}

std::string key_text(const pk::ValuePtr& k, const std::string& file) {
  if (k->is(pk::Kind::Str) || k->is(pk::Kind::Bytes)) return k->text;
  if (k->is(pk::Kind::Int)) return std::to_string(k->i);
  throw FormatError(file, "expected string keys, got " + k->describe());
}

const pk::Value& require_dict(const pk::Value& v, const std::string& file, const std::string& where) {
  if (!v.is(pk::Kind::Dict)) throw FormatError(file, where + ": expected a dict, got " + v.describe());
  return v;
}

struct AudioEntry {
  io::Array samples;
  int sample_rate = 0;
  std::string problem;  // non-empty: malformed entry
};

struct Sequence {
  std::string subject, sentence;
  bool has_frames = false, has_audio = false;
  std::vector<std::pair<int64_t, int64_t>> frames;  // (frame, row), sorted by frame
  std::string frames_problem;
  AudioEntry audio;
};

}  // namespace

PrepareReport prepare_vocaset(const std::string& raw_dir, const std::string& out_dir,
                              const PrepareOptions& opts) {
  PrepareReport rep;
  rep.dataset = "vocaset";
  const std::string verts_path = raw_dir + "/data_verts.npy";
  const std::string audio_path = raw_dir + "/raw_audio_fixed.pkl";
  const std::string index_path = raw_dir + "/subj_seq_to_idx.pkl";
  const std::string templ_path = raw_dir + "/templates.pkl";
  for (const auto& p : {verts_path, audio_path, index_path, templ_path})
    if (!detail::is_file(p)) throw FormatError(p, "missing (expected in the raw VOCASET folder " + raw_dir + ")");

  // data_verts.npy: (n, V, 3), memory-mapped.
  const io::Array verts = io::map_npy(verts_path);
  if (verts.ndim() != 3 || verts.shape[2] != 3 || verts.shape[1] <= 0)
    throw FormatError(verts_path, "expected a (frames, vertices, 3) array, got " + verts.shape_str());
  if (!io::dtype_is_float(verts.dtype))
    throw FormatError(verts_path, std::string("expected float vertices, got ") + io::dtype_name(verts.dtype));
  const int64_t num_rows = verts.shape[0];
  const int64_t V = verts.shape[1];
  const size_t row_bytes = size_t(V) * 3 * io::dtype_size(verts.dtype);
  const bool mapped = num_rows > 0 && in_file_mapping(verts.bytes());

  // subj_seq_to_idx.pkl: subject -> sentence -> {frame: row}
  std::vector<Sequence> seqs;
  std::map<std::pair<std::string, std::string>, size_t> where;
  auto seq_for = [&](const std::string& s, const std::string& t) -> Sequence& {
    auto it = where.find({s, t});
    if (it != where.end()) return seqs[it->second];
    where[{s, t}] = seqs.size();
    seqs.push_back(Sequence{s, t, false, false, {}, "", {}});
    return seqs.back();
  };
  {
    const pk::ValuePtr root = pk::load(index_path);
    require_dict(*root, index_path, "top level");
    for (const auto& [sk, sv] : root->entries) {
      const std::string subj = key_text(sk, index_path);
      require_dict(*sv, index_path, subj);
      for (const auto& [qk, qv] : sv->entries) {
        const std::string sent = key_text(qk, index_path);
        Sequence& q = seq_for(subj, sent);
        q.has_frames = true;
        try {
          require_dict(*qv, index_path, subj + "/" + sent);
          for (const auto& [fk, fv] : qv->entries) q.frames.emplace_back(fk->as_int(), fv->as_int());
        } catch (const Error& e) {
          q.frames_problem = e.what();
        }
        std::sort(q.frames.begin(), q.frames.end());
      }
    }
  }
  // raw_audio_fixed.pkl: subject -> sentence -> {'audio': array, 'sample_rate': int}
  {
    const pk::ValuePtr root = pk::load(audio_path);
    require_dict(*root, audio_path, "top level");
    for (const auto& [sk, sv] : root->entries) {
      const std::string subj = key_text(sk, audio_path);
      require_dict(*sv, audio_path, subj);
      for (const auto& [qk, qv] : sv->entries) {
        const std::string sent = key_text(qk, audio_path);
        Sequence& q = seq_for(subj, sent);
        q.has_audio = true;
        const pk::Value* a = qv->is(pk::Kind::Dict) ? qv->get("audio") : nullptr;
        const pk::Value* r = qv->is(pk::Kind::Dict) ? qv->get("sample_rate") : nullptr;
        if (!a || !r || !a->is(pk::Kind::Array)) {
          q.audio.problem = "entry " + subj + "/" + sent + " is not {'audio': array, 'sample_rate': int}";
          continue;
        }
        try {
          q.audio.samples = a->array;
          const int64_t rate = r->as_int();
          if (rate <= 0 || rate > 10000000) throw Error("sample_rate " + std::to_string(rate) + " out of range");
          q.audio.sample_rate = int(rate);
          const io::DType t = q.audio.samples.dtype;
          if (!(io::dtype_is_float(t) && t != io::DType::F16 && t != io::DType::BF16) && t != io::DType::I16 &&
              t != io::DType::I32 && t != io::DType::I64 && t != io::DType::I8 && t != io::DType::U8)
            throw Error(std::string("audio dtype ") + io::dtype_name(t) + " cannot be written as wav");
          if (q.audio.samples.ndim() != 1 && q.audio.samples.ndim() != 2) throw Error("audio shape " + q.audio.samples.shape_str());
        } catch (const Error& e) {
          q.audio.problem = subj + "/" + sent + ": " + e.what();
        }
      }
    }
  }

  const std::string vdir = out_dir + "/vertices_npy", wdir = out_dir + "/wav";
  detail::make_dirs(vdir);
  detail::make_dirs(wdir);
  io::remove_stale_temporaries(vdir);
  io::remove_stale_temporaries(wdir);
  io::remove_stale_temporaries(out_dir);

  // templates.pkl: validated, then copied (or rewritten as protocol 2).
  {
    const auto templates = pk::load_array_dict(templ_path);
    for (const auto& [name, arr] : templates)
      if (arr.numel() != V * 3)
        add_issue(rep, Sev::Warning, "", templ_path,
                  "template '" + name + "' has shape " + arr.shape_str() + ", not (" + std::to_string(V) + ", 3)");
    const std::string out = out_dir + "/templates.pkl";
    if (opts.normalise_templates) {
      std::map<std::string, io::Array> norm;
      for (const auto& [name, arr] : templates) {
        io::Array c = arr.contiguous();
        if (c.numel() % 3 == 0) {
          c.shape = {c.numel() / 3, 3};
          c.strides = io::contiguous_strides(c.shape);
        }
        norm[name] = c;
      }
      pk::save_array_dict(out, norm);
    } else {
      const auto bytes = io::read_file(templ_path);
      io::write_file_atomic(out, bytes.data(), bytes.size());
    }
    std::set<std::string> seq_subjects;
    for (const auto& q : seqs) seq_subjects.insert(q.subject);
    for (const auto& s : seq_subjects)
      if (!templates.count(s)) add_issue(rep, Sev::Warning, "", templ_path, "no template for subject " + s);
  }

  std::set<std::string> subjects;
  Progress progress("prepare vocaset", int64_t(seqs.size()), "sequences", opts.quiet);
  for (const Sequence& q : seqs) {
    const std::string name = q.subject + "_" + q.sentence;
    // Names come from the pickles: they must not steer output paths (e.g. "../x").
    const std::string bad_name = !detail::unsafe_name_reason(q.subject).empty()
                                     ? "subject " + detail::unsafe_name_reason(q.subject)
                                 : !detail::unsafe_name_reason(q.sentence).empty()
                                     ? "sentence " + detail::unsafe_name_reason(q.sentence)
                                     : "";
    if (!bad_name.empty()) {
      add_issue(rep, Sev::Error, name, q.has_frames ? index_path : audio_path,
                bad_name + ": not a safe file name; sequence skipped");
      progress.step();
      continue;
    }
    // ---- vertices ----
    if (!q.has_frames) {
      rep.missing_frames.push_back(name);
    } else if (!q.frames_problem.empty()) {
      add_issue(rep, Sev::Error, name, index_path, q.frames_problem);
    } else if (q.frames.empty()) {
      add_issue(rep, Sev::Error, name, index_path, "sequence has no frames");
    } else {
      std::vector<int64_t> fnums;
      std::string bad_rows;  // the first offenders: negative or past the end of data_verts.npy
      int64_t n_bad = 0;
      for (const auto& [f, r] : q.frames) {
        fnums.push_back(f);
        if ((r < 0 || r >= num_rows) && n_bad++ < 5)
          bad_rows += (bad_rows.empty() ? "" : ", ") + std::string("frame ") + std::to_string(f) + " -> row " +
                      std::to_string(r);
      }
      const std::string gaps = detail::describe_gaps(fnums);
      const int64_t T = int64_t(q.frames.size());
      const std::string out = vdir + "/" + name + ".npy";
      if (n_bad > 0) {
        add_issue(rep, Sev::Error, name, index_path,
                  std::to_string(n_bad) + " row indices outside data_verts.npy's 0.." + std::to_string(num_rows - 1) +
                      " (" + bad_rows + (n_bad > 5 ? ", ..." : "") + "); not written");
      } else if (!gaps.empty() && !opts.allow_gaps) {
        add_issue(rep, Sev::Error, name, index_path, gaps + "; not written (--allow-gaps writes it)");
      } else {
        if (!gaps.empty()) add_issue(rep, Sev::Warning, name, index_path, gaps);
        if (!opts.force && detail::npy_has_shape(out, {T, V * 3})) {
          ++rep.skipped_finished;
        } else {
          io::Array seq = io::Array::zeros(verts.dtype, {T, V * 3});
          uint8_t* dst = seq.mutable_bytes();
          int64_t lo = num_rows, hi = -1;
          for (const auto& fr : q.frames) {
            std::memcpy(dst, verts.bytes() + size_t(fr.second) * row_bytes, row_bytes);
            dst += row_bytes;
            lo = std::min(lo, fr.second);
            hi = std::max(hi, fr.second);
          }
          io::write_npy(out, seq);
          if (mapped) release_pages(verts.bytes() + size_t(lo) * row_bytes, verts.bytes() + size_t(hi + 1) * row_bytes);
          ++rep.written;
        }
        ++rep.sequences;
        rep.frames += T;
        subjects.insert(q.subject);
      }
    }
    // ---- audio ----
    if (!q.has_audio) {
      if (q.has_frames) rep.missing_audio.push_back(name);
    } else if (!q.audio.problem.empty()) {
      add_issue(rep, Sev::Error, name, audio_path, q.audio.problem);
    } else {
      const std::string out = wdir + "/" + name + ".wav";
      const io::Array& s = q.audio.samples;
      const uint64_t expect = s.nbytes() + (io::dtype_is_float(s.dtype) ? 58 : 44);
      try {
        if (opts.force || !detail::file_has_size(out, expect)) {
          const auto bytes = scipy_wav_bytes(s, q.audio.sample_rate);
          io::write_file_atomic(out, bytes.data(), bytes.size());
        }
        ++rep.wavs;
        rep.audio_seconds += double(s.shape.empty() ? 0 : s.shape[0]) / q.audio.sample_rate;
      } catch (const Error& e) {
        add_issue(rep, Sev::Error, name, audio_path, e.what());
      }
    }
    progress.step();
  }
  progress.finish();
  rep.subjects.assign(subjects.begin(), subjects.end());
  return rep;
}

}  // namespace codetalker::data
