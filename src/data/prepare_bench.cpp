// bench_prepare: a synthetic raw dataset of realistic frame sizes, prepared and timed.
#include <sys/resource.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>

#include "codetalker/data/prepare.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "prepare_internal.h"

namespace codetalker::data {

namespace pk = io::pickle;

namespace {

double peak_rss_mb() {
  rusage u{};
  ::getrusage(RUSAGE_SELF, &u);
  return double(u.ru_maxrss) / 1024.0;
}

void save(const std::string& path, const pk::Value& v) {
  const std::string b = pk::dumps(v);
  io::write_file_atomic(path, b.data(), b.size());
}

// VOCASET-sized: V = 5023, `seqs` sequences of `frames` frames, 4 s of int16 audio at 22 kHz each.
double make_vocaset(const std::string& raw, int seqs, int frames) {
  const int64_t V = 5023, rows = int64_t(seqs) * frames;
  io::Array verts = io::Array::zeros(io::DType::F32, {rows, V, 3});
  float* p = reinterpret_cast<float*>(verts.mutable_bytes());
  for (int64_t i = 0; i < rows * V * 3; ++i) p[i] = float(std::sin(double(i) * 1e-3));
  io::write_npy(raw + "/data_verts.npy", verts);
  auto idx = pk::Value::dict(), audio = pk::Value::dict();
  auto si = pk::Value::dict(), sa = pk::Value::dict();
  for (int s = 0; s < seqs; ++s) {
    char name[32];
    std::snprintf(name, sizeof name, "sentence%02d", s + 1);
    auto fr = pk::Value::dict();
    for (int f = 0; f < frames; ++f) fr->set(pk::Value::integer(f), pk::Value::integer(int64_t(s) * frames + f));
    si->set(name, fr);
    auto e = pk::Value::dict();
    e->set("audio", pk::Value::ndarray(io::Array::zeros(io::DType::I16, {88000})));
    e->set("sample_rate", pk::Value::integer(22000));
    sa->set(name, e);
  }
  idx->set("FaceTalk_bench_TA", si);
  audio->set("FaceTalk_bench_TA", sa);
  save(raw + "/subj_seq_to_idx.pkl", *idx);
  save(raw + "/raw_audio_fixed.pkl", *audio);
  std::map<std::string, io::Array> t;
  t["FaceTalk_bench_TA"] = io::Array::zeros(io::DType::F32, {V, 3});
  pk::save_array_dict(raw + "/templates.pkl", t);
  return double(verts.nbytes()) / 1e6;
}

// BIWI-sized: a 190 x 123 grid (23370 vertices), `seqs` sequences of `frames` .vl frames, 2 s FLV audio each.
double make_biwi(const std::string& raw, int seqs, int frames) {
  const int W = 190, H = 123;
  detail::make_dirs(raw + "/rigid_scans");
  detail::make_dirs(raw + "/videos");
  std::vector<float> base(size_t(W * H * 3));
  {
    std::ofstream o(raw + "/rigid_scans/F1.obj");
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const size_t i = size_t(y * W + x) * 3;
        base[i] = float(x) * 0.01f;
        base[i + 1] = float(y) * 0.01f;
        base[i + 2] = float(std::sin(x * 0.1) * std::cos(y * 0.1)) * 0.05f;
        o << "v " << base[i] << " " << base[i + 1] << " " << base[i + 2] << "\n";
      }
    for (int y = 0; y + 1 < H; ++y)
      for (int x = 0; x + 1 < W; ++x) {
        const int a = y * W + x + 1, b = a + 1, c = a + W, d = c + 1;
        o << "f " << a << " " << b << " " << d << "\nf " << a << " " << d << " " << c << "\n";
      }
  }
  double mb = 0;
  for (int s = 0; s < seqs; ++s) {
    char sent[16];
    std::snprintf(sent, sizeof sent, "e%02d", s + 1);
    const std::string dir = raw + "/faces/F1/" + sent;
    detail::make_dirs(dir);
    for (int f = 0; f < frames; ++f) {
      std::vector<float> v(base);
      for (size_t i = 2; i < v.size(); i += 3) v[i] += 0.001f * float(f);
      const auto b = vl_bytes(v, 4);
      char fn[32];
      std::snprintf(fn, sizeof fn, "/frame_%05d.vl", f);
      io::write_file_atomic(dir + fn, b.data(), b.size());
      mb += double(b.size()) / 1e6;
    }
    std::vector<int16_t> a(88200);
    for (size_t i = 0; i < a.size(); ++i) a[i] = int16_t(8000 * std::sin(double(i) * 0.06));
    write_audio_flv(raw + "/videos/F1_" + sent + ".flv", a, 1, 44100);
  }
  return mb;
}

}  // namespace

std::string bench_prepare(const std::string& dataset, const std::string& work_dir) {
  if (dataset != "vocaset" && dataset != "biwi") throw Error("bench: dataset must be vocaset or biwi");
  const std::string raw = work_dir + "/raw", out = work_dir + "/out";
  detail::make_dirs(raw);
  detail::make_dirs(out);
  const int seqs = dataset == "vocaset" ? 12 : 4, frames = dataset == "vocaset" ? 100 : 50;
  const double mb = dataset == "vocaset" ? make_vocaset(raw, seqs, frames) : make_biwi(raw, seqs, frames);
  PrepareOptions o;
  o.quiet = true;
  o.force = true;
  const auto t0 = std::chrono::steady_clock::now();
  const PrepareReport r = dataset == "vocaset" ? prepare_vocaset(raw, out, o) : prepare_biwi(raw, out, o);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const auto t1 = std::chrono::steady_clock::now();
  o.force = false;
  const PrepareReport again = dataset == "vocaset" ? prepare_vocaset(raw, out, o) : prepare_biwi(raw, out, o);
  const double resume = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
  if (r.errors() || again.skipped_finished != r.sequences) throw Error("bench: unexpected report\n" + r.summary());
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "dataset  sequences  frames  input_MB  seconds  frames/s  MB/s   resume_s  peak_RSS_MB\n"
                "%-8s %9lld %7lld %9.1f %8.3f %9.1f %6.1f %9.3f %12.1f\n",
                dataset.c_str(), (long long)r.sequences, (long long)r.frames, mb, secs, double(r.frames) / secs,
                mb / secs, resume, peak_rss_mb());
  return buf;
}

}  // namespace codetalker::data
