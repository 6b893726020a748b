// Phoneme -> viseme targets, co-articulation, per-subject style, blinks and brows.
#include <algorithm>
#include <cmath>

#include "codetalker/data/synth.h"
#include "codetalker/io/error.h"
#include "synth_random.h"

namespace codetalker::data::synth {

namespace {

constexpr double kPi = 3.14159265358979323846;

std::string strip_stress(const std::string& p) {
  std::string s;
  for (char ch : p)
    if (ch != '\'' && ch != ',' && ch != '%' && ch != '=') s += ch;
  return s;
}

bool starts(const std::string& s, const char* prefix) { return s.rfind(prefix, 0) == 0; }

// Gaussian smoothing of a uniformly sampled signal, edges clamped.
std::vector<double> smooth(const std::vector<double>& x, double sigma_samples) {
  if (sigma_samples < 0.5 || x.empty()) return x;
  const int r = static_cast<int>(std::ceil(3 * sigma_samples));
  std::vector<double> k(2 * r + 1);
  double sum = 0;
  for (int i = -r; i <= r; ++i) sum += k[i + r] = std::exp(-0.5 * (i / sigma_samples) * (i / sigma_samples));
  for (double& v : k) v /= sum;
  const int n = static_cast<int>(x.size());
  std::vector<double> y(x.size());
  for (int i = 0; i < n; ++i) {
    double acc = 0;
    for (int j = -r; j <= r; ++j) acc += k[j + r] * x[std::clamp(i + j, 0, n - 1)];
    y[i] = acc;
  }
  return y;
}

}  // namespace

bool is_vowel(const std::string& phoneme) {
  const std::string p = strip_stress(phoneme);
  if (p.empty()) return false;
  return std::string("aAeEiIoOuUV@03").find(p[0]) != std::string::npos;
}

Viseme viseme_of(const std::string& phoneme) {
  const std::string p = strip_stress(phoneme);
  Viseme v;
  if (p.empty() || p[0] == '_') return v;  // pause: rest
  if (is_vowel(p)) {
    switch (p[0]) {
      case 'a': case 'A': v.jaw = 0.85f; v.spread = 0.1f; break;
      case 'V': v.jaw = 0.6f; break;
      case '@': case '3': v.jaw = 0.4f; break;
      case 'e': case 'E': v.jaw = 0.55f; v.spread = 0.35f; break;
      case 'i': case 'I': v.jaw = 0.25f; v.spread = 0.7f; break;
      case '0': case 'O': case 'o': v.jaw = 0.6f; v.round = 0.65f; break;
      case 'u': case 'U': v.jaw = 0.25f; v.round = 0.9f; break;
      default: v.jaw = 0.4f;
    }
    if (p.size() >= 2 && (p[1] == 'U' || p[1] == 'u')) v.round = std::max(v.round, 0.35f);  // aU, oU
    return v;
  }
  if (p == "p" || p == "b" || p == "m") { v.close = 1.0f; return v; }
  if (p == "f" || p == "v") { v.jaw = 0.1f; v.close = 0.5f; v.lower_lip = 0.9f; v.upper_lip = 0.2f; return v; }
  if (p == "w") { v.jaw = 0.15f; v.round = 0.9f; return v; }
  if (starts(p, "r")) { v.jaw = 0.2f; v.round = 0.4f; v.upper_lip = 0.3f; return v; }
  if (p == "S" || p == "Z" || p == "tS" || p == "dZ") { v.jaw = 0.2f; v.round = 0.5f; v.upper_lip = 0.6f; return v; }
  if (p == "j") { v.jaw = 0.15f; v.spread = 0.5f; return v; }
  if (p == "k" || p == "g" || p == "N" || p == "h" || p == "x") { v.jaw = 0.3f; return v; }
  if (p == "s" || p == "z" || p == "t" || p == "d" || p == "n" || starts(p, "l") || p == "T" || p == "D" ||
      p == "t#" || p == "?") {
    v.jaw = 0.15f; v.spread = 0.3f; return v;
  }
  v.jaw = 0.2f;
  return v;
}

Style subject_style(uint64_t seed, int index) {
  Rng r(seed, 2000 + static_cast<uint64_t>(index));
  Style s;
  s.amplitude = r.uniform(0.75, 1.25);
  s.smoothing = r.uniform(0.018, 0.035);
  s.lead = r.uniform(0.01, 0.04);
  s.blink_interval = r.uniform(2.5, 4.5);
  s.brow = r.uniform(0.2, 0.6);
  return s;
}

std::vector<std::array<float, kNumChannels>> motion_curves(const std::vector<PhonemeEvent>& phonemes,
                                                           double duration, double fps,
                                                           const Style& style, uint64_t seed) {
  if (!(fps > 0) || !(duration > 0)) throw Error("motion_curves: duration and fps must be positive");
  const int64_t T = std::max<int64_t>(1, static_cast<int64_t>(std::floor(duration * fps)));
  // Targets on a 1 ms grid, looked up `lead` seconds ahead of the audio.
  const double dt = 0.001;
  const size_t n = static_cast<size_t>(std::ceil(duration / dt)) + 1;
  std::vector<double> jaw(n, 0), rnd(n, 0), spr(n, 0), cls(n, 0), upl(n, 0), lol(n, 0);
  size_t k = 0;
  for (size_t i = 0; i < n; ++i) {
    const double t = i * dt + style.lead;
    while (k + 1 < phonemes.size() && phonemes[k + 1].time <= t) ++k;
    if (phonemes.empty() || t < phonemes[k].time || t >= duration) continue;
    const Viseme v = viseme_of(phonemes[k].name);
    jaw[i] = v.jaw, rnd[i] = v.round, spr[i] = v.spread, cls[i] = v.close;
    upl[i] = v.upper_lip, lol[i] = v.lower_lip;
  }
  // Co-articulation: neighbours blend; closures are short and dominant.
  jaw = smooth(jaw, style.smoothing / dt);
  rnd = smooth(rnd, 1.3 * style.smoothing / dt);
  spr = smooth(spr, style.smoothing / dt);
  cls = smooth(cls, 0.4 * style.smoothing / dt);
  upl = smooth(upl, style.smoothing / dt);
  lol = smooth(lol, 0.6 * style.smoothing / dt);

  // Blinks (200 ms, sin^2) and slow brow motion.
  Rng rng(seed, 3);
  std::vector<double> blinks;
  for (double tb = rng.uniform(0.2, style.blink_interval); tb < duration;
       tb += style.blink_interval * rng.uniform(0.6, 1.4))
    blinks.push_back(tb);
  const double f1 = rng.uniform(0.25, 0.6), f2 = rng.uniform(0.8, 1.4);
  const double p1 = rng.uniform(0, 2 * kPi), p2 = rng.uniform(0, 2 * kPi);

  std::vector<std::array<float, kNumChannels>> out(static_cast<size_t>(T));
  const double amp = style.amplitude;
  for (int64_t f = 0; f < T; ++f) {
    const double t = f / fps;
    const size_t i = std::min(n - 1, static_cast<size_t>(std::llround(t / dt)));
    auto& w = out[static_cast<size_t>(f)];
    const double c = std::clamp(cls[i], 0.0, 1.0);
    w[kJaw] = static_cast<float>(amp * jaw[i] * (1.0 - 0.95 * c));
    w[kRound] = static_cast<float>(amp * rnd[i]);
    w[kSpread] = static_cast<float>(amp * spr[i] * (1.0 - 0.5 * std::min(1.0, rnd[i])));
    w[kClose] = static_cast<float>(c);
    w[kUpperLip] = static_cast<float>(amp * upl[i]);
    w[kLowerLip] = static_cast<float>(std::clamp(lol[i], 0.0, 1.0));
    double b = 0;
    for (double tb : blinks)
      if (t >= tb && t < tb + 0.2) b = std::max(b, std::pow(std::sin(kPi * (t - tb) / 0.2), 2.0));
    w[kBlink] = static_cast<float>(b);
    w[kBrow] = static_cast<float>(style.brow * 0.25 *
                                  (2.0 + std::sin(2 * kPi * f1 * t + p1) + std::sin(2 * kPi * f2 * t + p2)));
  }
  return out;
}

io::Array animate(const Face& face, const std::vector<std::array<float, kNumChannels>>& curves) {
  const int64_t V3 = static_cast<int64_t>(face.mesh.vertices.size());
  io::Array a = io::Array::zeros(io::DType::F32, {static_cast<int64_t>(curves.size()), V3});
  float* out = reinterpret_cast<float*>(a.mutable_bytes());
  for (size_t f = 0; f < curves.size(); ++f) deform(face, curves[f], out + static_cast<int64_t>(f) * V3);
  return a;
}

}  // namespace codetalker::data::synth
