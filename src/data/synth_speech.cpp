// eSpeak NG speech with phoneme events for the synthetic dataset.
#include <espeak-ng/speak_lib.h>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <mutex>
#include <set>

#include "codetalker/data/synth.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"

namespace codetalker::data::synth {

namespace {

std::mutex g_mutex;
bool g_initialised = false;
int g_rate = 0;

struct Capture {
  std::vector<int16_t> pcm;
  std::vector<std::pair<int64_t, std::string>> events;
};
Capture* g_capture = nullptr;

int callback(short* wav, int n, espeak_EVENT* ev) {
  if (!g_capture) return 0;
  if (wav && n > 0) g_capture->pcm.insert(g_capture->pcm.end(), wav, wav + n);
  for (; ev && ev->type != espeakEVENT_LIST_TERMINATED; ++ev) {
    if (ev->type != espeakEVENT_PHONEME) continue;
    char name[sizeof(ev->id.string) + 1] = {0};
    std::memcpy(name, ev->id.string, sizeof(ev->id.string));
    g_capture->events.emplace_back(ev->sample, name);
  }
  return 0;
}

const std::set<std::string>& variant_names();

// Caller holds g_mutex.
void ensure_engine() {
  if (g_initialised) return;
  const int rate = espeak_Initialize(AUDIO_OUTPUT_SYNCHRONOUS, 0, nullptr,
                                     espeakINITIALIZE_PHONEME_EVENTS | espeakINITIALIZE_DONT_EXIT);
  if (rate <= 0) throw Error("eSpeak NG: initialisation failed (is espeak-ng-data installed?)");
  espeak_SetSynthCallback(callback);
  g_rate = rate;
  g_initialised = true;
  variant_names();  // list once, right after initialisation, so every child sees the same state
}

// Caller holds g_mutex.
const std::set<std::string>& variant_names() {
  static std::set<std::string> names;
  if (names.empty()) {
    espeak_VOICE spec;
    std::memset(&spec, 0, sizeof spec);
    spec.languages = "variant";
    const espeak_VOICE** list = espeak_ListVoices(&spec);
    for (int i = 0; list && list[i]; ++i) {
      std::string id = list[i]->identifier ? list[i]->identifier : "";
      const auto slash = id.rfind('/');
      names.insert(slash == std::string::npos ? id : id.substr(slash + 1));
    }
  }
  return names;
}

// Caller holds g_mutex. Checks what can be checked without selecting the
// voice (which would change the engine state the children inherit).
void validate_voice(const Voice& v) {
  if (v.rate < 80 || v.rate > 449)
    throw Error("voice " + v.name + ": rate " + std::to_string(v.rate) + " outside [80, 449] words per minute");
  if (v.pitch < 0 || v.pitch > 100 || v.range < 0 || v.range > 100)
    throw Error("voice " + v.name + ": pitch and range must be in [0, 100]");
  const auto plus = v.name.find('+');
  const std::string base = v.name.substr(0, plus);
  if (base.empty()) throw Error("voice \"" + v.name + "\": no base voice name");
  if (plus != std::string::npos) {
    const std::string variant = v.name.substr(plus + 1);
    if (!variant_names().count(variant))
      throw Error("unknown eSpeak voice variant \"" + variant + "\" in \"" + v.name +
                  "\" (see `espeak-ng --voices=variant`)");
  }
}

}  // namespace


// eSpeak keeps synthesis state between utterances (the output of a call
// depends on the calls before it in the process), so every utterance is
// synthesised in a child forked from the engine as initialised, which has
// never synthesised: the same text and voice then give the same samples
// whatever ran before. The child sends the PCM and events through a pipe.
namespace {

bool write_all(int fd, const void* p, size_t n) {
  const char* c = static_cast<const char*>(p);
  while (n > 0) {
    const ssize_t w = ::write(fd, c, n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    c += w, n -= static_cast<size_t>(w);
  }
  return true;
}

[[noreturn]] void child_synthesise(int fd, const std::string& text, const Voice& v, bool synth) {
  Capture cap;
  g_capture = &cap;
  int32_t status = 0;
  if (espeak_SetVoiceByName(v.name.c_str()) != EE_OK) {
    status = 1;
  } else if (synth) {
    espeak_SetParameter(espeakRATE, v.rate, 0);
    espeak_SetParameter(espeakPITCH, v.pitch, 0);
    espeak_SetParameter(espeakRANGE, v.range, 0);
    if (espeak_Synth(text.c_str(), text.size() + 1, 0, POS_CHARACTER, 0, espeakCHARS_UTF8, nullptr, nullptr) != EE_OK)
      status = 2;
    espeak_Synchronize();
  }
  const uint64_t np = cap.pcm.size(), ne = cap.events.size();
  bool ok = write_all(fd, &status, sizeof status) && write_all(fd, &np, sizeof np) &&
            write_all(fd, cap.pcm.data(), np * sizeof(int16_t)) && write_all(fd, &ne, sizeof ne);
  for (const auto& [sample, name] : cap.events) {
    char buf[8] = {0};
    std::memcpy(buf, name.data(), std::min<size_t>(8, name.size()));
    ok = ok && write_all(fd, &sample, sizeof sample) && write_all(fd, buf, sizeof buf);
  }
  ::close(fd);
  ::_exit(ok ? 0 : 3);
}

Capture synthesise_in_child(const std::string& text, const Voice& v, bool synth) {
  int fds[2];
  if (::pipe(fds) != 0) throw Error(std::string("eSpeak NG: pipe failed: ") + std::strerror(errno));
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(fds[0]), ::close(fds[1]);
    throw Error(std::string("eSpeak NG: fork failed: ") + std::strerror(errno));
  }
  if (pid == 0) {
    ::close(fds[0]);
    child_synthesise(fds[1], text, v, synth);
  }
  ::close(fds[1]);
  std::string bytes;
  char buf[1 << 16];
  for (;;) {
    const ssize_t r = ::read(fds[0], buf, sizeof buf);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) break;
    bytes.append(buf, static_cast<size_t>(r));
  }
  ::close(fds[0]);
  int wstatus = 0;
  while (::waitpid(pid, &wstatus, 0) < 0 && errno == EINTR) {
  }
  if (!WIFEXITED(wstatus) || WEXITSTATUS(wstatus) != 0)
    throw Error("eSpeak NG: the synthesis process failed for \"" + text + "\"");
  size_t pos = 0;
  auto take = [&](void* out, size_t n) {
    if (pos + n > bytes.size()) throw Error("eSpeak NG: truncated synthesis output for \"" + text + "\"");
    std::memcpy(out, bytes.data() + pos, n);
    pos += n;
  };
  int32_t status = 0;
  uint64_t np = 0, ne = 0;
  take(&status, sizeof status);
  if (status == 1)
    throw Error("unknown eSpeak voice \"" + v.name.substr(0, v.name.find('+')) + "\" (see `espeak-ng --voices`)");
  if (status != 0) throw Error("eSpeak NG: synthesis failed for \"" + text + "\"");
  take(&np, sizeof np);
  Capture cap;
  cap.pcm.resize(np);
  take(cap.pcm.data(), np * sizeof(int16_t));
  take(&ne, sizeof ne);
  for (uint64_t i = 0; i < ne; ++i) {
    int64_t sample = 0;
    char name[9] = {0};
    take(&sample, sizeof sample);
    take(name, 8);
    cap.events.emplace_back(sample, name);
  }
  return cap;
}

}  // namespace

void check_voice(const Voice& v) {
  std::lock_guard<std::mutex> lock(g_mutex);
  ensure_engine();
  validate_voice(v);
  synthesise_in_child("", v, false);
}

Speech synthesize(const std::string& text, const Voice& v) {
  std::lock_guard<std::mutex> lock(g_mutex);
  ensure_engine();
  validate_voice(v);
  const Capture cap = synthesise_in_child(text, v, true);
  if (cap.pcm.empty()) throw Error("eSpeak NG: no audio for \"" + text + "\"");

  std::vector<float> raw(cap.pcm.size());
  for (size_t i = 0; i < raw.size(); ++i) raw[i] = static_cast<float>(cap.pcm[i]) / 32768.0f;
  Speech s;
  s.sample_rate = 16000;
  s.samples = io::resample(raw, g_rate, s.sample_rate);
  const double scale = static_cast<double>(s.sample_rate) / g_rate;
  for (const auto& [sample, name] : cap.events) {
    if (name.empty()) continue;
    PhonemeEvent e;
    e.time = static_cast<double>(sample) / g_rate;
    e.sample = std::min<int64_t>(static_cast<int64_t>(std::llround(static_cast<double>(sample) * scale)),
                                 static_cast<int64_t>(s.samples.size()));
    e.name = name;
    if (!s.phonemes.empty() && e.sample < s.phonemes.back().sample) e.sample = s.phonemes.back().sample;
    s.phonemes.push_back(std::move(e));
  }
  return s;
}

const std::vector<std::string>& sentence_texts() {
  // Written for this project: everyday sentences with a mix of open, rounded
  // and spread vowels and plenty of lip closures (p, b, m) and f/v.
  static const std::vector<std::string> texts = {
      "My brother bought a map of the old harbour.",
      "Please put the blue box on the table.",
      "We walked home through the warm summer rain.",
      "The baby smiled at the bright yellow balloon.",
      "Five big pumpkins were piled by the barn.",
      "She opened the window to hear the birds.",
      "A mouse ran under my bed at midnight.",
      "Father made soup with beans and potatoes.",
      "The music from the park was very loud.",
      "Bring me a cup of hot milk, please.",
      "Our team played well but lost the match.",
      "The moon was bright above the quiet town.",
      "Maybe we should meet before the movie starts.",
      "He painted the boat a deep shade of blue.",
      "Birds flew south when the weather turned cold.",
      "The shop on the corner sells fresh bread.",
      "Mother wrapped the present in purple paper.",
      "I would love a bowl of warm oatmeal.",
      "The pupils opened their books at page nine.",
      "A famous pianist played for the whole village.",
      "Move the lamp a bit closer to the wall.",
      "We saw a whale from the top of the boat.",
      "The old man fed bread to the pigeons.",
      "Pack your bag before the bus arrives.",
      "Her voice was soft and full of warmth.",
      "The puppy slept by the fire all evening.",
      "Bob and Pam built a boat from bamboo.",
      "My phone fell into a puddle of mud.",
      "The farmer moved the sheep up the hill.",
      "You must remember to bolt the back door.",
      "A bumblebee buzzed above the poppies.",
      "We bought apples and plums at the market.",
      "The museum opens at five on Monday.",
      "Put the milk back in the fridge, please.",
      "Every morning she jogs around the pond.",
      "The boy blew bubbles in the bathtub.",
      "Snow covered the mountains before November.",
      "Pour the water slowly into the bowl.",
      "My uncle plays the trumpet in a band.",
      "Big waves broke over the white beach.",
      // Held-out texts (sentences 41..48): spoken by no subject in 1..40.
      "The painter mixed blue and brown paint.",
      "Mum bought new boots for the long walk.",
      "Wipe your feet before you come in.",
      "Please bring more paper for the printer.",
      "A warm bath will help you sleep.",
      "The pilot waved from the small plane.",
      "We heard an owl hooting in the woods.",
      "Bake the bread for twenty more minutes.",
  };
  return texts;
}

}  // namespace codetalker::data::synth
